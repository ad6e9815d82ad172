"""The Windows installer script and the version: what can be checked without Windows.

- every file the Inno Setup script takes from the bundle exists in the Linux bundle under its Linux
  name (with a built bundle), or comes from a file the build copies (without one);
- the version of the installer, the spec, the Windows version resource and About all come from
  `acetadesk.__version__`.
"""

from __future__ import annotations

import re
from pathlib import PurePosixPath, PureWindowsPath

import pytest

from tests.packaging.conftest import PACKAGING, ROOT, load_packaging_module

ISS = PACKAGING / "windows" / "acetadesk.iss"

WINDOWS_TO_LINUX = {
    "AcetaDesk.exe": "acetadesk",
    "acetadesk-cli.exe": "acetadesk",
    "CuraEngine.exe": "CuraEngine",
}
"""Windows file names and their Linux counterparts in the same place of the bundle."""


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r'^#define\s+(\w+)\s+"([^"]*)"', text, re.MULTILINE))


def _expand(value: str, defines: dict[str, str]) -> str:
    return re.sub(r"\{#(\w+)\}", lambda m: defines.get(m.group(1), m.group(0)), value)


def iss_sources() -> list[tuple[str, bool]]:
    """(path inside the bundle in Linux form, is a wildcard folder) for every [Files] source and exclude."""
    text = ISS.read_text(encoding="utf-8")
    defines = _defines(text)
    bundle_prefix = _expand(defines["Bundle"], defines)
    out: list[tuple[str, bool]] = []
    for line in text.splitlines():
        if not line.startswith("Source:"):
            continue
        source = _expand(re.search(r'Source:\s*"([^"]+)"', line).group(1), defines)
        assert source.startswith(bundle_prefix + "\\"), f"{source}: not from the bundle"
        rel = source[len(bundle_prefix) + 1 :]
        excludes = re.search(r'Excludes:\s*"([^"]+)"', line)
        paths = [rel] + ([e.lstrip("\\") for e in excludes.group(1).split(",")] if excludes else [])
        for i, path in enumerate(paths):
            if i > 0:  # an exclude is relative to the source's folder
                path = str(PureWindowsPath(rel).parent / path)
            wildcard = path.endswith("\\*")
            parts = list(PureWindowsPath(path.removesuffix("\\*")).parts)
            parts[-1] = WINDOWS_TO_LINUX.get(parts[-1], parts[-1])
            assert not parts[-1].lower().endswith((".exe", ".dll")), f"{path}: no Linux counterpart known"
            out.append((str(PurePosixPath(*parts)), wildcard))
    return out


def test_iss_takes_the_programs_engine_definitions_and_notice() -> None:
    paths = {p for p, _ in iss_sources()}
    assert {
        "acetadesk",
        "NOTICE.md",
        "_internal/engine/CuraEngine",
        "_internal/resources/cura/definitions/ultimaker2_plus.def.json",
        "_internal/resources/printers/ultimaker2_plus_paper.json",
        "_internal",
    } <= paths


def test_iss_sources_exist_in_the_built_bundle(bundle) -> None:
    for rel, wildcard in iss_sources():
        path = bundle / rel
        found = path.is_dir() if wildcard else path.is_file()
        assert found, f"the installer takes {rel}; the bundle has none"


def test_iss_sources_come_from_files_the_build_copies(cfg) -> None:
    """Without a bundle: each installer source maps to what the build copies into that place."""
    from acetadesk.printing.slicing import cura_resources

    origins = {
        "acetadesk": PACKAGING / "entry.py",
        "NOTICE.md": PACKAGING / "NOTICE.md",
        "_internal": PACKAGING / "acetadesk.spec",
        f"_internal/{cfg.ENGINE_DIRNAME}/CuraEngine": None,  # /usr/bin/CuraEngine on the build machine
        "_internal/bundle-manifest.json": PACKAGING / "bundle_extras.py",
    }
    for rel, _ in iss_sources():
        if rel in origins:
            assert origins[rel] is None or origins[rel].is_file(), rel
        elif rel.startswith("_internal/resources/printers/"):
            assert (ROOT / "resources" / rel.removeprefix("_internal/resources/")).is_file(), rel
        elif rel.startswith(f"_internal/{cfg.CURA_RESOURCES_REL}/"):
            sub = rel.removeprefix(f"_internal/{cfg.CURA_RESOURCES_REL}/")
            assert sub.split("/")[0] in cura_resources.RESOURCE_FOLDERS, rel
            try:
                installed = cura_resources.find_cura_resources()
            except cura_resources.CuraResourcesMissing:
                continue  # the build installs them; nothing to compare here
            assert (installed / sub).is_file(), f"{rel}: not in the Cura resources the build copies"
        else:
            pytest.fail(f"the installer takes {rel}, which the build does not make")


def test_bundle_layout_constants_match_the_finders(cfg) -> None:
    """The folders the build fills are the ones the program searches inside a bundle."""
    from acetadesk.printing.slicing import engine

    assert cfg.ENGINE_DIRNAME == engine.BUNDLE_ENGINE_DIR
    assert cfg.CURA_RESOURCES_REL == "resources/cura"  # acetadesk.base.paths.resources_dir() / "cura"
    spec = (PACKAGING / "acetadesk.spec").read_text(encoding="utf-8")
    assert "contents_directory=cfg.CONTENTS_DIRNAME" in spec


# ---------------------------------------------------------------------------------------------
# One version


def test_version_comes_from_the_package(cfg) -> None:
    import acetadesk
    from acetadesk.tasks.about import versions

    assert cfg.read_version() == acetadesk.__version__ == versions()["AcetaDesk"]


def test_installer_version_is_generated_not_written() -> None:
    text = ISS.read_text(encoding="utf-8")
    assert '#include "build\\version.iss"' in text
    assert "AppVersion={#AppVersion}" in text and "VersionInfoVersion={#AppVersionNumeric}" in text
    code = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(";"))
    assert not re.search(r"\b\d+\.\d+\.\d+\b", code), "a literal version number in the .iss"


def test_write_version_renders_the_package_version(cfg) -> None:
    import acetadesk

    writer = load_packaging_module("write_version")
    text = writer.render(acetadesk.__version__)
    assert f'#define AppVersion "{acetadesk.__version__}"' in text
    numeric = ".".join(map(str, cfg.windows_version_tuple(acetadesk.__version__)))
    assert f'#define AppVersionNumeric "{numeric}"' in text
    assert cfg.windows_version_tuple("1.2") == (1, 2, 0, 0)
    assert cfg.windows_version_tuple("0.10.3rc1") == (0, 10, 3, 1)


def test_spec_reads_the_version_and_compiles() -> None:
    spec = (PACKAGING / "acetadesk.spec").read_text(encoding="utf-8")
    compile(spec, "acetadesk.spec", "exec")
    assert "VERSION = cfg.read_version()" in spec
    assert not re.search(r"""['"]\d+\.\d+\.\d+['"]""", spec)


def test_built_bundle_says_its_version(manifest) -> None:
    import acetadesk

    assert manifest["version"] == acetadesk.__version__
