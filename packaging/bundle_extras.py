"""Build steps the spec runs around PyInstaller: pruning the collected files, CuraEngine with its own
libraries, Cura's definitions, licences, the bundle manifest and the Windows version resource.

Imported by `acetadesk.spec` at build time only (it needs the build machine: ldd, dpkg, patchelf).
"""

from __future__ import annotations

import fnmatch
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import bundle_config as cfg

# ---------------------------------------------------------------------------------------------
# Pruning PyInstaller's table of contents

QT_PLUGIN_KEEP = {
    # Qt plugin folders the program uses; within them every plugin is kept
    "platforms",
    "platformthemes",
    "platforminputcontexts",
    "xcbglintegrations",
    "imageformats",
    "iconengines",
    "styles",
    "egldeviceintegrations",
    "wayland-shell-integration",
    "wayland-decoration-client",
    "wayland-graphics-integration-client",
}
QT_PLATFORM_KEEP = re.compile(r"(libqxcb|libqwayland|libqoffscreen|libqminimal|qwindows|qoffscreen|qminimal)")
QT_TRANSLATION_KEEP = re.compile(r"^qtbase_[\w]+\.qm$")
"""Qt's own strings (file dialogs, message boxes) in every language Qt has; no other Qt module's."""


def _dest(entry) -> str:
    return str(entry[0]).replace("\\", "/")


def _drop(dest: str) -> str | None:
    """Why a collected file is left out, or None to keep it."""
    for pattern in cfg.DATA_EXCLUDE_PATTERNS:
        if fnmatch.fnmatch(dest, pattern) or fnmatch.fnmatch("/" + dest, pattern):
            return f"matches {pattern}"
    m = re.search(r"PySide6/Qt/plugins/([^/]+)/([^/]+)$", dest)
    if m:
        folder, name = m.groups()
        if folder not in QT_PLUGIN_KEEP:
            return f"Qt plugin folder {folder} unused"
        if folder == "platforms" and not QT_PLATFORM_KEEP.search(name):
            return "Qt platform plugin unused"
        if folder == "platformthemes" and "gtk3" in name:
            # loads the system's GTK 3, which must not meet the bundle's copies of cairo/pango/glib;
            # file dialogs then come from the desktop portal (xdgdesktopportal) or Qt's own
            return "GTK 3 theme plugin (would mix the system's GTK with bundled cairo/pango)"
    m = re.search(r"PySide6/Qt/translations/([^/]+)$", dest)
    if m and not QT_TRANSLATION_KEEP.match(m.group(1)):
        return "Qt translation of an unused module"
    if re.search(r"PySide6/(Qt/)?(qml|resources|metatypes|typesystems|glue|support/deprecated)/", dest):
        return "QML / WebEngine / binding-generator data"
    if re.search(
        r"PySide6/(designer|assistant|linguist|lupdate|lrelease|uic|rcc|qmlformat|qmllint|"
        r"qmlls|qmlcachegen|qsb|balsam|balsamui|svgtoqml|androiddeploy|qtpy2cpp)",
        dest,
    ):
        return "Qt developer tool"
    return None


DROPPED: list[tuple[str, str]] = []


def _needed(src: str, cache: dict[str, set[str]]) -> set[str]:
    """Base names of the shared libraries a binary links against (DT_NEEDED)."""
    if src not in cache:
        from PyInstaller.depend import bindepend

        try:
            cache[src] = {Path(name).name for name, _ in bindepend.get_imports(src)}
        except Exception:  # not an ELF/PE file
            cache[src] = set()
    return cache[src]


def _closure(entries, by_name: dict[str, tuple], cache: dict[str, set[str]]) -> set[str]:
    seen: set[str] = set()
    todo = list(entries)
    while todo:
        entry = todo.pop()
        for name in _needed(str(entry[1]), cache):
            if name not in seen and name in by_name:
                seen.add(name)
                todo.append(by_name[name])
    return seen


def prune_toc(binaries, datas):
    """Remove the collected files `_drop` rejects, and the libraries only they needed (the GTK theme
    plugin alone brings cairo, pango, gdk-pixbuf, ...); remember both for the manifest."""
    kept_bin, dropped_bin = [], []
    for entry in binaries:
        (dropped_bin if _drop(_dest(entry)) else kept_bin).append(entry)
    # a library that only dropped binaries need goes too (linked names resolved within the bundle)
    by_name = {Path(_dest(e)).name: e for e in binaries}
    cache: dict[str, set[str]] = {}
    only_dropped = _closure(dropped_bin, by_name, cache)
    roots = [e for e in kept_bin if Path(_dest(e)).name not in only_dropped]
    needed = _closure(roots, by_name, cache)
    orphans = only_dropped - needed
    DROPPED.extend((_dest(entry), _drop(_dest(entry))) for entry in dropped_bin)
    final_bin = []
    for entry in kept_bin:
        if Path(_dest(entry)).name in orphans:
            DROPPED.append((_dest(entry), "needed only by files left out"))
        else:
            final_bin.append(entry)
    final_data = []
    for entry in datas:
        why = _drop(_dest(entry))
        if why:
            DROPPED.append((_dest(entry), why))
        else:
            final_data.append(entry)
    return final_bin, final_data


def strip_symbols(contents: Path) -> int:
    """`strip --strip-unneeded` the libraries `cfg.STRIP_SYMBOLS` names; return the bytes saved."""
    strip = shutil.which("strip")
    if not strip:
        print("bundle: no strip (binutils): libraries keep their symbol tables")
        return 0
    files = sorted(
        {
            p
            for pattern in cfg.STRIP_SYMBOLS
            for p in contents.glob(pattern)
            if p.is_file() and not p.is_symlink()
        }
    )
    before = sum(p.stat().st_size for p in files)
    for i in range(0, len(files), 50):
        subprocess.run([strip, "--strip-unneeded", *map(str, files[i : i + 50])], check=True)
    saved = before - sum(p.stat().st_size for p in files)
    print(f"bundle: stripped {len(files)} libraries, {saved / 1e6:.0f} MB saved")
    return saved


# ---------------------------------------------------------------------------------------------
# Cura's definitions


def add_cura_resources(dest: Path) -> Path:
    """Copy Cura 4.13's definitions, extruders, variants, qualities and materials into the bundle.

    From ``ACETADESK_CURA_RESOURCES`` or the installed copy (`make setup` puts one into the user's
    data folder); installed from the two pinned Debian packages if there is none.
    """
    sys.path.insert(0, str(cfg.ROOT))
    from acetadesk.printing.slicing import cura_resources as cr

    try:
        source = cr.find_cura_resources()
    except cr.CuraResourcesMissing:
        source = cr.install()
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for folder in cr.RESOURCE_FOLDERS:
        if (source / folder).is_dir():
            shutil.copytree(source / folder, dest / folder)
    manifest = source / cr.MANIFEST
    if manifest.is_file():
        shutil.copy2(manifest, dest / cr.MANIFEST)
    if not cr.is_resources_dir(dest):
        raise SystemExit(f"bundle: {source} holds no Cura definitions")
    print(f"bundle: Cura definitions from {source}")
    return dest


# ---------------------------------------------------------------------------------------------
# CuraEngine


def _ldd(binary: Path) -> list[Path]:
    out = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
    libs = []
    for line in out.splitlines():
        m = re.match(r"\s*(\S+)\s+=>\s+(\S+)", line)
        if m and not cfg.ENGINE_SYSTEM_LIBS.match(m.group(1)) and m.group(2) != "not":
            libs.append(Path(m.group(2)))
        elif "not found" in line:
            raise SystemExit(f"bundle: {binary} needs {line.strip()}")
    return libs


def debian_package_of(path: Path) -> str | None:
    """The Debian package that installed `path` (usr-merged paths tried both ways)."""
    if not shutil.which("dpkg-query"):
        return None
    candidates = [str(path), str(path.resolve())]
    for c in list(candidates):
        if c.startswith("/lib"):
            candidates.append("/usr" + c)
        elif c.startswith("/usr/lib"):
            candidates.append(c[4:])
    for c in candidates:
        proc = subprocess.run(["dpkg-query", "-S", c], capture_output=True, text=True)
        if proc.returncode == 0:
            return proc.stdout.split(":", 1)[0].strip()
    return None


def _patchelf() -> str:
    exe = shutil.which("patchelf") or str(Path(sys.executable).with_name("patchelf"))
    if not Path(exe).is_file():
        raise SystemExit("bundle: patchelf is missing (pip install patchelf; it is in the bundle extra)")
    return exe


def add_engine(dest: Path) -> list[dict]:
    """Copy CuraEngine and the libraries it needs (all but glibc) into ``dest``; return what was copied.

    Linux: ``/usr/bin/CuraEngine`` (``ACETADESK_BUNDLE_CURAENGINE`` overrides), its libraries into
    ``dest/lib``, and an RPATH (``$ORIGIN/lib``, DT_RPATH so it wins over any LD_LIBRARY_PATH) so it
    finds them there. Windows: CuraEngine.exe and the DLLs beside it in the Cura 4.13 folder given by
    ``ACETADESK_CURA_WINDOWS_DIR`` (see packaging/README.md).
    """
    if dest.exists():
        shutil.rmtree(dest)
    (dest / "lib").mkdir(parents=True)
    copied: list[dict] = []
    if sys.platform == "win32":
        cura = Path(os.environ.get("ACETADESK_CURA_WINDOWS_DIR", r"C:\Program Files\Ultimaker Cura 4.13.1"))
        engine = cura / "CuraEngine.exe"
        if not engine.is_file():
            raise SystemExit(f"bundle: no CuraEngine.exe in {cura}; set ACETADESK_CURA_WINDOWS_DIR")
        shutil.copy2(engine, dest / engine.name)
        copied.append({"file": engine.name, "from": str(engine), "package": "Ultimaker Cura 4.13"})
        # the DLLs it imports that Cura installed beside it (not Windows' own), transitively;
        # Windows finds them in the executable's folder
        from PyInstaller.depend import bindepend

        todo, seen = [engine], set()
        while todo:
            for name, _ in bindepend.get_imports(str(todo.pop())):
                local = cura / Path(name).name
                if local.is_file() and local.name.lower() not in seen:
                    seen.add(local.name.lower())
                    shutil.copy2(local, dest / local.name)
                    copied.append({"file": local.name, "from": str(local), "package": "Ultimaker Cura 4.13"})
                    todo.append(local)
        return copied
    engine = Path(os.environ.get("ACETADESK_BUNDLE_CURAENGINE", cfg.ENGINE_SOURCE))
    if not engine.is_file():
        raise SystemExit(f"bundle: {engine} is missing (apt-get install cura-engine)")
    target = dest / "CuraEngine"
    shutil.copy2(engine, target)
    copied.append({"file": "CuraEngine", "from": str(engine), "package": debian_package_of(engine)})
    for lib in _ldd(engine):
        shutil.copy2(lib.resolve(), dest / "lib" / lib.name)
        copied.append({"file": f"lib/{lib.name}", "from": str(lib), "package": debian_package_of(lib)})
    pe = _patchelf()
    subprocess.run([pe, "--force-rpath", "--set-rpath", "$ORIGIN/lib", str(target)], check=True)
    for lib in (dest / "lib").iterdir():
        subprocess.run([pe, "--force-rpath", "--set-rpath", "$ORIGIN", str(lib)], check=True)
    # the copy must run on its own: with an empty library path and nothing else on PATH
    proc = subprocess.run(
        [str(target), "help"],
        capture_output=True,
        text=True,
        env={"PATH": "/nonexistent", "LD_LIBRARY_PATH": ""},
    )
    if "version" not in (proc.stdout + proc.stderr).lower():
        raise SystemExit(f"bundle: the bundled CuraEngine does not run: {proc.stderr[:400]}")
    print(f"bundle: CuraEngine from {engine} with {len(copied) - 1} libraries")
    return copied


def add_mesa(dest: Path) -> list[dict]:
    """Windows: Mesa's software OpenGL (llvmpipe) from ``ACETADESK_MESA_DIR`` (mesa-dist-win's x64
    folder: opengl32.dll and the DLLs it loads) into ``dest``; see packaging/README.md."""
    source = Path(os.environ.get("ACETADESK_MESA_DIR", ""))
    if not (source / "opengl32.dll").is_file():
        print("bundle: no ACETADESK_MESA_DIR with opengl32.dll: no software OpenGL fallback in this bundle")
        return []
    dest.mkdir(parents=True, exist_ok=True)
    copied = []
    for dll in sorted(source.glob("*.dll")):
        shutil.copy2(dll, dest / dll.name)
        copied.append(
            {"file": f"../{dest.name}/{dll.name}", "from": str(dll), "package": "Mesa (mesa-dist-win)"}
        )
    return copied


# ---------------------------------------------------------------------------------------------
# Licences and the manifest


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _distribution_index() -> dict[str, str]:
    """Top-level import name or `<dist>.libs` folder -> distribution name, for installed distributions."""
    index: dict[str, str] = {}
    for dist in metadata.distributions():
        name = dist.metadata["Name"]
        tops = set()
        for f in dist.files or []:
            parts = Path(str(f)).parts
            if not parts or parts[0].endswith((".dist-info", ".egg-info")) or parts[0] == "..":
                continue
            top = parts[0]
            tops.add(top.split(".")[0] if top.endswith((".py", ".so", ".pyd")) else top)
        for top in tops:
            index.setdefault(top, name)
        index.setdefault(f"{_norm(name)}.libs", name)
    return index


def bundled_distributions(contents: Path) -> list[str]:
    """The Python distributions with at least one file or module in the bundle."""
    index = _distribution_index()
    found: set[str] = set()
    for entry in contents.iterdir():
        name = entry.name
        dist = index.get(name) or index.get(name.split(".")[0]) or index.get(_norm(name))
        if dist and not name.endswith((".dist-info", ".egg-info")):
            found.add(dist)
    # pure-Python modules live in the PYZ archive: PyInstaller lists them in the analysis
    for module in _pure_modules():
        dist = index.get(module.split(".")[0])
        if dist:
            found.add(dist)
    found.discard("pyinstaller")
    found.discard("pyinstaller-hooks-contrib")
    return sorted(found, key=str.lower)


_PURE: list[str] = []
_BINARIES: list[tuple[str, str]] = []


def remember(pure_toc, binaries_toc) -> None:
    """Keep the PYZ's module names and the binaries' sources (called by the spec after the analysis)."""
    _PURE[:] = [str(entry[0]) for entry in pure_toc]
    _BINARIES[:] = [(_dest(entry), str(entry[1])) for entry in binaries_toc]


def _pure_modules() -> list[str]:
    return list(_PURE)


def _license_files(dist: metadata.Distribution) -> list[tuple[Path, Path]]:
    """(file, path to keep it under) for the licence files in a distribution's .dist-info."""
    out = []
    for f in dist.files or []:
        parts = Path(str(f)).parts
        if not parts or not parts[0].endswith(".dist-info"):
            continue
        rel = Path(*parts[1:])
        name = rel.name.upper()
        if rel.parts[0] == "licenses" or name.startswith(("LICEN", "COPYING", "NOTICE", "AUTHORS")):
            source = Path(dist.locate_file(f))
            if source.is_file():
                out.append((source, Path(*rel.parts[1:]) if rel.parts[0] == "licenses" else rel))
    return out


def system_libraries(contents: Path) -> list[dict]:
    """Shared libraries PyInstaller copied from the build machine's system (not from a wheel or Python)."""
    venv = str(Path(sys.prefix).resolve())
    base = str(Path(sys.base_prefix).resolve())
    out = []
    for dest, src in _BINARIES:
        real = str(Path(src).resolve())
        if real.startswith((venv, base)) or not (contents / dest).exists():
            continue
        out.append({"file": dest, "from": src, "package": debian_package_of(Path(src))})
    return sorted(out, key=lambda e: e["file"])


def write_licenses(contents: Path, engine_libs: list[dict]) -> None:
    """Licence texts into ``licenses/``: per distribution, per Debian package, the common licences."""
    lic = contents / "licenses"
    if lic.exists():
        shutil.rmtree(lic)
    lic.mkdir()
    for dist_name in bundled_distributions(contents):
        dist = metadata.distribution(dist_name)
        folder = lic / "python" / f"{dist.metadata['Name']}-{dist.version}"
        folder.mkdir(parents=True, exist_ok=True)
        files = _license_files(dist)
        for source, rel in files:
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, folder / rel)
        if not files:  # no licence file in the wheel: its metadata says which
            text = dist.metadata.get("License-Expression") or dist.metadata.get("License") or ""
            classifiers = [c for c in dist.metadata.get_all("Classifier") or [] if c.startswith("License")]
            (folder / "LICENSE-METADATA.txt").write_text(
                f"{dist.metadata['Name']} {dist.version}\nLicense: {text}\n" + "\n".join(classifiers) + "\n",
                encoding="utf-8",
            )
    packages = {e.get("package") for e in engine_libs + system_libraries(contents)} - {None, "python"}
    for pkg in sorted(packages):
        copyright_file = Path("/usr/share/doc") / pkg.split(":")[0] / "copyright"
        if copyright_file.is_file():
            (lic / "debian").mkdir(exist_ok=True)
            shutil.copy2(copyright_file, lic / "debian" / f"{pkg.split(':')[0]}.copyright")
    for copyright_file in sorted((cfg.PACKAGING / "licenses").glob("*.copyright")):
        # Cura's definitions and materials: their Debian copyright files, kept in the repository
        (lic / "debian").mkdir(exist_ok=True)
        shutil.copy2(copyright_file, lic / "debian" / copyright_file.name)
    # the full texts the short licence names refer to (from Debian's common-licenses, kept in the
    # repository so a Windows build ships them too)
    shutil.copytree(cfg.PACKAGING / "licenses" / "common", lic / "common")
    stdlib = f"python{sys.version_info.major}.{sys.version_info.minor}"
    python_license = Path(sys.base_prefix) / "lib" / stdlib / "LICENSE.txt"
    if python_license.is_file():
        (lic / "python" / f"Python-{platform.python_version()}").mkdir(parents=True, exist_ok=True)
        shutil.copy2(python_license, lic / "python" / f"Python-{platform.python_version()}" / "LICENSE.txt")
    notice = cfg.PACKAGING / "NOTICE.md"
    shutil.copy2(notice, contents / "NOTICE.md")
    shutil.copy2(notice, contents.parent / "NOTICE.md")


def write_manifest(contents: Path, version: str, vtk_modules: list[str], engine_libs: list[dict]) -> Path:
    """`bundle-manifest.json`: what is in this bundle (read by tests/packaging and docs)."""
    present_vtk = sorted(
        p.name.split(".")[0] for p in (contents / "vtkmodules").glob("vtk*.*") if p.suffix in (".so", ".pyd")
    )
    doc = {
        "version": version,
        "platform": sys.platform,
        "python": platform.python_version(),
        "distributions": {d: metadata.version(d) for d in bundled_distributions(contents)},
        "vtk_modules_requested": vtk_modules,
        "vtk_modules_bundled": present_vtk,
        "engine": engine_libs,
        "system_libraries": system_libraries(contents),
        "dropped": [{"file": f, "why": w} for f, w in DROPPED],
    }
    path = contents / "bundle-manifest.json"
    path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return path


def windows_version_file(version: str, folder: Path) -> str:
    """A PyInstaller version-resource file for the Windows executable, from `acetadesk.__version__`."""
    v = cfg.windows_version_tuple(version)
    text = f"""VSVersionInfo(
  ffi=FixedFileInfo(filevers={v}, prodvers={v}, mask=0x3f, flags=0x0, OS=0x40004, fileType=0x1,
                    subtype=0x0, date=(0, 0)),
  kids=[StringFileInfo([StringTable('040904B0', [
      StringStruct('CompanyName', 'AcetaDesk'), StringStruct('FileDescription', 'AcetaDesk'),
      StringStruct('FileVersion', '{version}'), StringStruct('ProductName', 'AcetaDesk'),
      StringStruct('ProductVersion', '{version}'), StringStruct('OriginalFilename', 'acetadesk.exe')])]),
        VarFileInfo([VarStruct('Translation', [1033, 1200])])])
"""
    out = Path(folder) / "build" / "version_info.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return str(out)
