"""The Windows CI workflow and the steps it calls, checked where they can be: on Linux.

- every download in .github/workflows/windows.yml names its version, has a SHA-256 and goes through
  packaging/windows/fetch.py, which refuses a wrong or missing hash; actions are pinned by commit;
- the workflow calls the build in the documented order, with the files and variables the spec, the
  bundle steps and the .iss actually use;
- the spec's Windows branch (two executables, the version resource, Mesa) and the Windows branch of
  the engine copy (CuraEngine.exe and the DLLs it imports, transitively), run with PyInstaller's
  objects stood in for;
- fetch.py and find_cura.py themselves.
"""

from __future__ import annotations

import hashlib
import re
import sys
import types
from pathlib import Path
from typing import ClassVar

import pytest

from tests.packaging.conftest import PACKAGING, ROOT, load_packaging_module

yaml = pytest.importorskip("yaml")

WORKFLOW = ROOT / ".github" / "workflows" / "windows.yml"
SHA_PIN = re.compile(r"^[\w.-]+/[\w.-]+@[0-9a-f]{40}$")


@pytest.fixture(scope="module")
def workflow() -> dict:
    return yaml.safe_load(WORKFLOW.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def steps(workflow) -> list[dict]:
    (job,) = workflow["jobs"].values()
    return job["steps"]


def _run_text(steps: list[dict]) -> str:
    return "\n".join(s.get("run", "") for s in steps)


def test_runs_on_a_hosted_windows_runner_with_python_311_x64(workflow, steps) -> None:
    (job,) = workflow["jobs"].values()
    assert job["runs-on"].startswith("windows-")
    python = next(s for s in steps if s.get("uses", "").startswith("actions/setup-python@"))
    assert python["with"] == {"python-version": "3.11", "architecture": "x64"}
    assert workflow["permissions"] == {"contents": "read"}


def test_every_action_is_pinned_by_commit(steps) -> None:
    used = [s["uses"] for s in steps if "uses" in s]
    assert len(used) >= 3
    for ref in used:
        assert SHA_PIN.match(ref), f"{ref}: pin actions by their 40-digit commit, not a tag"


def test_every_download_is_pinned_by_version_and_sha256(steps) -> None:
    fetch = load_packaging_module("windows/fetch")
    downloads = [s for s in steps if "DOWNLOAD_URL" in s.get("env", {})]
    names = {s["env"]["DOWNLOAD_URL"].rsplit("/", 1)[1] for s in downloads}
    assert {n.split("-")[0].lower() for n in names} == {"ultimaker_cura", "mesa3d", "innosetup"}
    for s in downloads:
        env = s["env"]
        version, url, sha = str(env["DOWNLOAD_VERSION"]), env["DOWNLOAD_URL"], str(env["DOWNLOAD_SHA256"])
        assert re.fullmatch(r"\d+(\.\d+)+", version), f"{s['name']}: no exact version"
        assert url.startswith("https://"), url
        assert url.rsplit("/", 1)[1].count(version) == 1, f"{url}: the file name must carry {version}"
        assert version in s["name"]
        assert fetch.is_pinned_sha256(sha), f"{s['name']}: SHA-256 {sha!r} is not pinned"
        assert sha == sha.lower()
        run = s["run"]
        assert run.startswith("python packaging\\windows\\fetch.py $env:DOWNLOAD_URL $env:DOWNLOAD_SHA256 ")
        assert "$env:DOWNLOAD_VERSION" in run  # the saved file carries the version the later steps name
    assert len({s["env"]["DOWNLOAD_SHA256"] for s in downloads}) == len(downloads)


def test_nothing_else_is_downloaded(steps) -> None:
    """No URL or download command outside the pinned steps (PyPI through pip aside)."""
    for s in steps:
        if "DOWNLOAD_URL" in s.get("env", {}):
            continue
        run = s.get("run", "")
        assert not re.search(r"https?://", run), f"{s.get('name')}: a download that is not pinned"
        downloader = r"\b(curl|wget|Invoke-WebRequest|iwr|Start-BitsTransfer|choco)\b"
        assert not re.search(downloader, run, re.IGNORECASE), s.get("name")


def test_the_build_runs_in_the_documented_order(steps) -> None:
    text = _run_text(steps)
    wanted = [
        'pip install -e ".[bundle]"',
        "fetch.py",
        "find_cura.py build\\cura $env:GITHUB_ENV",
        'cura_resources --install --from "$env:CURA_RESOURCES_DIR"',
        "ACETADESK_MESA_DIR=$PWD\\build\\mesa\\x64",
        "PyInstaller --noconfirm --distpath dist --workpath build\\pyinstaller packaging\\acetadesk.spec",
        "packaging\\write_version.py",
        "ISCC.exe packaging\\windows\\acetadesk.iss",
        'acetadesk-cli.exe" --version',
        'acetadesk-cli.exe" --self-test',
    ]
    at = [text.find(w) for w in wanted]
    assert -1 not in at, [w for w, i in zip(wanted, at, strict=True) if i < 0]
    assert at == sorted(at)
    for rel in re.findall(r"packaging\\[\w\\]+\.(?:py|spec|iss)", text):
        assert (ROOT / rel.replace("\\", "/")).is_file(), rel


def test_workflow_names_match_the_build_files(steps, cfg) -> None:
    """The variables, file names and folders the workflow uses are the ones the build reads and writes."""
    text = _run_text(steps)
    extras = (PACKAGING / "bundle_extras.py").read_text(encoding="utf-8")
    for var in ("ACETADESK_CURA_WINDOWS_DIR", "ACETADESK_MESA_DIR"):
        assert f'os.environ.get("{var}"' in extras
    find_cura = (PACKAGING / "windows" / "find_cura.py").read_text(encoding="utf-8")
    assert "ACETADESK_CURA_WINDOWS_DIR=" in find_cura and "CURA_RESOURCES_DIR=" in find_cura
    iss = (PACKAGING / "windows" / "acetadesk.iss").read_text(encoding="utf-8")
    assert "OutputDir=..\\..\\dist" in iss
    base = re.search(r"^OutputBaseFilename=(.+)$", iss, re.MULTILINE).group(1).replace("{#AppVersion}", "*")
    assert f"dist\\{base}.exe" in text
    upload = next(s for s in steps if s.get("uses", "").startswith("actions/upload-artifact@"))
    assert f"dist/{base}.exe" in upload["with"]["path"]
    assert f"{cfg.WINDOWS_CLI_EXE}.exe" in text
    assert re.search(r'#define CliExe "' + re.escape(cfg.WINDOWS_CLI_EXE) + r'\.exe"', iss)
    # the installed program is where a per-user install puts it ({autopf} = %LOCALAPPDATA%\Programs)
    assert "PrivilegesRequired=lowest" in iss and "DefaultDirName={autopf}\\{#AppName}" in iss
    assert "$env:LOCALAPPDATA\\Programs\\AcetaDesk" in text and "/CURRENTUSER" in text
    # the self-test checks it used the bundle's own engine, in the folder the spec fills
    assert f"_internal\\\\{cfg.ENGINE_DIRNAME}\\\\CuraEngine.exe" in text


# ---------------------------------------------------------------------------------------------
# fetch.py and find_cura.py


@pytest.fixture
def published(tmp_path) -> tuple[str, str]:
    """A file standing in for a release download: (file:// URL, its SHA-256)."""
    path = tmp_path / "server" / "tool-1.2.3.exe"
    path.parent.mkdir()
    path.write_bytes(b"MZ" + bytes(range(256)) * 50)
    return path.as_uri(), hashlib.sha256(path.read_bytes()).hexdigest()


def test_fetch_keeps_a_file_whose_hash_matches(published, tmp_path, capsys) -> None:
    fetch = load_packaging_module("windows/fetch")
    url, sha = published
    out = tmp_path / "downloads" / "tool.exe"
    assert fetch.main([url, sha.upper(), str(out)]) == 0
    assert hashlib.sha256(out.read_bytes()).hexdigest() == sha
    assert f"SHA-256 {sha} (pinned, matches)" in capsys.readouterr().out


def test_fetch_refuses_a_changed_file(published, tmp_path, capsys) -> None:
    fetch = load_packaging_module("windows/fetch")
    url, sha = published
    out = tmp_path / "downloads" / "tool.exe"
    wrong = ("0" if sha[0] != "0" else "1") + sha[1:]
    assert fetch.main([url, wrong, str(out)]) == 1
    err = capsys.readouterr().err
    assert f"SHA-256 is {sha}, pinned {wrong}: refused" in err and err.count("\n") == 1
    assert not out.exists() and not list(out.parent.iterdir())  # nothing half-written left behind


@pytest.mark.parametrize("pin", ["UNPINNED", "", "abc123"])
def test_fetch_fails_closed_without_a_pinned_hash_and_prints_it(published, tmp_path, capsys, pin) -> None:
    fetch = load_packaging_module("windows/fetch")
    url, sha = published
    out = tmp_path / "downloads" / "tool.exe"
    assert fetch.main([url, pin, str(out)]) == 1
    err = capsys.readouterr().err
    assert "no SHA-256 pinned" in err and f"downloaded with SHA-256 {sha}" in err
    assert not out.exists()


def test_fetch_names_an_unreachable_url(tmp_path, capsys) -> None:
    fetch = load_packaging_module("windows/fetch")
    missing = (tmp_path / "nothing-1.0.exe").as_uri()
    assert fetch.main([missing, "0" * 64, str(tmp_path / "x.exe")]) == 1
    assert capsys.readouterr().err.startswith("fetch: ")


def _unpacked_cura(root: Path) -> Path:
    """The shape of an unpacked Cura 4.13 installer: engine and DLLs at the top, resources below."""
    (root / "$PLUGINSDIR").mkdir(parents=True)
    (root / "CuraEngine.exe").write_bytes(b"MZ")
    (root / "Arcus.dll").write_bytes(b"MZ")
    definitions = root / "resources" / "definitions"
    definitions.mkdir(parents=True)
    (definitions / "fdmprinter.def.json").write_text("{}")
    plugin = root / "plugins" / "Something" / "resources" / "definitions"
    plugin.mkdir(parents=True)
    (plugin / "fdmprinter.def.json").write_text("{}")  # a deeper copy must not win
    return root


def test_find_cura_writes_the_folders_for_the_build(tmp_path, capsys) -> None:
    find = load_packaging_module("windows/find_cura")
    root = _unpacked_cura(tmp_path / "cura")
    env = tmp_path / "github_env"
    env.write_text("EARLIER=1\n")
    assert find.main([str(root), str(env)]) == 0
    lines = env.read_text().splitlines()
    resources = root / "resources"
    assert lines == ["EARLIER=1", f"ACETADESK_CURA_WINDOWS_DIR={root}", f"CURA_RESOURCES_DIR={resources}"]
    assert f"CuraEngine: {root / 'CuraEngine.exe'}" in capsys.readouterr().out


@pytest.mark.parametrize("remove", ["CuraEngine.exe", "resources"])
def test_find_cura_stops_the_build_when_a_part_is_missing(tmp_path, capsys, remove) -> None:
    import shutil

    find = load_packaging_module("windows/find_cura")
    root = _unpacked_cura(tmp_path / "cura")
    shutil.rmtree(root / "plugins")
    target = root / remove
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    assert find.main([str(root), str(tmp_path / "env")]) == 1
    assert capsys.readouterr().err.startswith("find_cura: no ")
    assert not (tmp_path / "env").exists()


# ---------------------------------------------------------------------------------------------
# The Windows branches of the spec and of the engine copy, with PyInstaller stood in for


class _Recorder:
    """Stands in for PyInstaller's spec objects; remembers how it was called."""

    calls: ClassVar[list[tuple[str, tuple, dict]]] = []

    def __init__(self, kind: str):
        self.kind = kind

    def __call__(self, *args, **kwargs):
        _Recorder.calls.append((self.kind, args, kwargs))
        made = {"pure": [], "binaries": [], "datas": [], "scripts": []}
        return types.SimpleNamespace(kind=self.kind, kwargs=kwargs, **made)


def test_spec_windows_branch_builds_two_programs_and_adds_mesa(monkeypatch, tmp_path) -> None:
    hooks = types.ModuleType("PyInstaller.utils.hooks")
    hooks.collect_data_files = lambda *a, **k: []
    hooks.copy_metadata = lambda *a, **k: []
    for name in ("PyInstaller", "PyInstaller.utils"):
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    monkeypatch.setitem(sys.modules, "PyInstaller.utils.hooks", hooks)
    monkeypatch.syspath_prepend(str(PACKAGING))
    import bundle_config
    import bundle_extras

    monkeypatch.setattr(bundle_config, "vtk_modules", lambda: ["vtkCommonCore"])
    done: list[str] = []
    for name in ("remember", "strip_symbols", "add_cura_resources", "write_licenses", "write_manifest"):
        monkeypatch.setattr(bundle_extras, name, lambda *a, _n=name, **k: done.append(_n))
    monkeypatch.setattr(bundle_extras, "prune_toc", lambda b, d: (b, d))
    monkeypatch.setattr(bundle_extras, "add_engine", lambda dest: done.append(f"engine:{dest.name}") or [])
    monkeypatch.setattr(bundle_extras, "add_mesa", lambda dest: done.append(f"mesa:{dest.name}") or [])

    def version_file(version: str, folder: Path) -> str:
        return f"{folder.name}/version_info({version})"

    monkeypatch.setattr(bundle_extras, "windows_version_file", version_file)
    monkeypatch.setattr(sys, "platform", "win32")
    _Recorder.calls = []
    names = {k: _Recorder(k) for k in ("Analysis", "PYZ", "EXE", "COLLECT")}
    spec = PACKAGING / "acetadesk.spec"
    code = compile(spec.read_text(encoding="utf-8"), str(spec), "exec")
    exec(code, {"SPECPATH": str(PACKAGING), "DISTPATH": str(tmp_path), "__file__": str(spec), **names})

    exes = [k for kind, _, k in _Recorder.calls if kind == "EXE"]
    assert [(e["name"], e["console"]) for e in exes] == [
        (bundle_config.WINDOWS_GUI_EXE, False),
        (bundle_config.WINDOWS_CLI_EXE, True),
    ]
    version = bundle_config.read_version()
    assert all(e["version"] == f"windows/version_info({version})" for e in exes)
    assert all(e["contents_directory"] == bundle_config.CONTENTS_DIRNAME for e in exes)
    (collect,) = [a for kind, a, _ in _Recorder.calls if kind == "COLLECT"]
    programs = [bundle_config.WINDOWS_GUI_EXE, bundle_config.WINDOWS_CLI_EXE]
    assert [x.kwargs["name"] for x in collect[:2]] == programs
    assert "strip_symbols" not in done  # no ELF stripping on Windows
    assert f"engine:{bundle_config.ENGINE_DIRNAME}" in done and f"mesa:{bundle_config.MESA_DIRNAME}" in done
    assert done.index("write_licenses") > done.index(f"mesa:{bundle_config.MESA_DIRNAME}")


def test_engine_copy_on_windows_takes_the_dlls_it_imports_transitively(monkeypatch, tmp_path) -> None:
    cura = tmp_path / "Ultimaker Cura 4.13.1"
    cura.mkdir()
    for name in ("CuraEngine.exe", "Arcus.dll", "libprotobuf.dll", "polyclipping.dll", "Qt5Core.dll"):
        (cura / name).write_bytes(b"MZ" + name.encode())
    imports = {
        "CuraEngine.exe": ["KERNEL32.dll", "Arcus.dll", "polyclipping.dll", "VCRUNTIME140.dll"],
        "Arcus.dll": ["libprotobuf.dll", "KERNEL32.dll"],
        "libprotobuf.dll": ["Arcus.dll"],  # a cycle must not loop
        "polyclipping.dll": [],
    }
    bindepend = types.ModuleType("PyInstaller.depend.bindepend")
    bindepend.get_imports = lambda path: [(n, None) for n in imports[Path(path).name]]
    depend = types.ModuleType("PyInstaller.depend")
    depend.bindepend = bindepend
    monkeypatch.setitem(sys.modules, "PyInstaller", types.ModuleType("PyInstaller"))
    monkeypatch.setitem(sys.modules, "PyInstaller.depend", depend)
    monkeypatch.setitem(sys.modules, "PyInstaller.depend.bindepend", bindepend)
    monkeypatch.syspath_prepend(str(PACKAGING))
    import bundle_extras

    monkeypatch.setattr(sys, "platform", "win32")
    monkeypatch.setenv("ACETADESK_CURA_WINDOWS_DIR", str(cura))
    dest = tmp_path / "bundle" / "_internal" / "engine"
    copied = bundle_extras.add_engine(dest)
    wanted = ["Arcus.dll", "CuraEngine.exe", "libprotobuf.dll", "polyclipping.dll"]
    assert sorted(c["file"] for c in copied) == wanted
    assert sorted(p.name for p in dest.iterdir() if p.is_file()) == sorted(c["file"] for c in copied)
    assert (dest / "CuraEngine.exe").read_bytes() == b"MZCuraEngine.exe"
    assert not (dest / "Qt5Core.dll").exists()  # Cura's own GUI libraries stay out

    monkeypatch.setenv("ACETADESK_CURA_WINDOWS_DIR", str(tmp_path / "no-cura"))
    with pytest.raises(SystemExit, match=r"no CuraEngine\.exe in .*set ACETADESK_CURA_WINDOWS_DIR"):
        bundle_extras.add_engine(dest)
