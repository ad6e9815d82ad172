"""What the bundle leaves out must be provably unused; what it carries must be listed in NOTICE.md.

- VTK: every `vtk.<name>` AcetaDesk uses is defined in a VTK module the bundle carries, and the
  bundle's `vtk` (packaging/shims/vtk.py) exposes the same objects as the stock module;
- no acetadesk module imports a module the spec excludes;
- NOTICE.md lists every Python distribution the program needs (and, with a built bundle, every one
  in it, and the Debian packages of the libraries copied from the build machine).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from tests.packaging.conftest import PACKAGING, ROOT

SOURCES = sorted((ROOT / "acetadesk").rglob("*.py"))


def _vtk_names() -> set[str]:
    names: set[str] = set()
    for path in SOURCES:
        names |= set(re.findall(r"\bvtk\.(vtk\w+)", path.read_text(encoding="utf-8")))
    return names


def test_every_vtk_name_acetadesk_uses_is_in_a_bundled_module(cfg) -> None:
    modules = [importlib.import_module(f"vtkmodules.{m}") for m in cfg.vtk_modules()]
    missing = {n for n in _vtk_names() if not any(n in vars(m) for m in modules)}
    assert not missing, (
        f"{sorted(missing)} come from VTK modules the bundle leaves out: add the module "
        "to VTK_ACETADESK_MODULES in packaging/bundle_config.py"
    )


def test_mesh_formats_have_their_vtk_readers(cfg) -> None:
    from acetadesk.surface.mesh import MESH_SUFFIXES

    kept = set(cfg.vtk_modules())
    readers = {
        ".stl": "vtkIOGeometry",
        ".obj": "vtkIOGeometry",
        ".ply": "vtkIOPLY",
        ".vtp": "vtkIOXML",
        ".vtk": "vtkIOLegacy",
    }
    for suffix in MESH_SUFFIXES:
        if suffix in readers:
            assert readers[suffix] in kept, suffix


def test_pyvista_class_map_is_carried_except_the_listed_drops(cfg) -> None:
    kept = set(cfg.vtk_modules())
    dropped = set(cfg.VTK_DROPPED_MODULES)
    assert set(cfg.pyvista_vtk_modules()) - dropped <= kept | {"vtkIOFLUENTCFF"} - dropped
    assert not kept & dropped


def test_vtk_shim_exposes_the_stock_objects() -> None:
    """Outside a bundle (every VTK module present) the shim is the stock `vtk` name for name."""
    spec = importlib.util.spec_from_file_location("_vtk_shim_under_test", PACKAGING / "shims" / "vtk.py")
    shim = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(shim)
    stock = importlib.import_module("vtkmodules.all")
    names = [k for k in vars(stock) if not k.startswith("_") and k != "absolute_import"]
    assert [k for k in names if getattr(shim, k, None) is not getattr(stock, k)] == []
    assert shim.vtkVersion.GetVTKVersion() and shim.calldata_type and shim.__path__


def test_built_bundle_carries_the_requested_vtk_modules(manifest) -> None:
    assert set(manifest["vtk_modules_requested"]) <= set(manifest["vtk_modules_bundled"])


# ---------------------------------------------------------------------------------------------


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_no_acetadesk_module_imports_an_excluded_module(cfg) -> None:
    excluded = cfg.EXCLUDED_MODULES
    offenders = {}
    for path in SOURCES:
        for name in _imports(path):
            hit = [e for e in excluded if name == e or name.startswith(e + ".")]
            if hit:
                offenders[str(path.relative_to(ROOT))] = name
    assert not offenders, f"imports of modules the bundle leaves out: {offenders}"


def test_every_qt_module_acetadesk_imports_is_bundled(cfg) -> None:
    used = {
        name.split(".")[1]
        for path in SOURCES
        for name in _imports(path)
        if name.startswith("PySide6.") and name.count(".") >= 1
    }
    assert used <= set(cfg.QT_MODULES), f"add to QT_MODULES: {sorted(used - set(cfg.QT_MODULES))}"


# ---------------------------------------------------------------------------------------------
# NOTICE.md


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _notice() -> str:
    return (PACKAGING / "NOTICE.md").read_text(encoding="utf-8")


def _notice_tables() -> tuple[set[str], set[str]]:
    """(distributions in the bundled table, distributions listed as not bundled)."""
    bundled, not_bundled, section = set(), set(), None
    for line in _notice().splitlines():
        if line.startswith("## "):
            section = line[3:].lower()
        m = re.match(r"\|\s*([A-Za-z0-9][\w.\-]*)\s*\|", line)
        if m and section and m.group(1).lower() not in ("distribution", "component", "package"):
            if section.startswith("python distributions in the bundle"):
                bundled.add(_norm(m.group(1)))
            elif section.startswith("installed with acetadesk, not in the bundle"):
                not_bundled.add(_norm(m.group(1)))
    return bundled, not_bundled


def runtime_closure() -> set[str]:
    """AcetaDesk's runtime requirements and theirs (no extras), as installed."""
    seen: set[str] = set()
    todo = ["acetadesk"]
    while todo:
        name = _norm(todo.pop())
        if name in seen:
            continue
        seen.add(name)
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return seen


def test_notice_accounts_for_every_runtime_distribution() -> None:
    bundled, not_bundled = _notice_tables()
    assert bundled, "NOTICE.md has no 'Python distributions in the bundle' table"
    missing = runtime_closure() - bundled - not_bundled - {"acetadesk"}
    assert not missing, f"NOTICE.md does not say whether these are bundled: {sorted(missing)}"


def test_notice_lists_every_distribution_in_the_built_bundle(manifest) -> None:
    bundled, _ = _notice_tables()
    missing = {_norm(d) for d in manifest["distributions"]} - bundled - {"acetadesk"}
    assert not missing, f"in the bundle but not in NOTICE.md's table: {sorted(missing)}"


def test_notice_names_the_debian_packages_of_copied_libraries(manifest) -> None:
    text = _notice()
    packages = {
        e["package"].split(":")[0]
        for e in manifest["engine"] + manifest["system_libraries"]
        if e.get("package") and e["package"] != "python"
    }
    missing = {p for p in packages if f"`{p}`" not in text}
    assert not missing, f"Debian packages with libraries in the bundle, not named in NOTICE.md: {missing}"


def test_notice_states_the_licences_the_issue_names() -> None:
    text = _notice()
    for needle in (
        "CuraEngine",
        "AGPL-3.0",
        "separate process",
        "LGPL-3.0",
        "PySide6",
        "VTK",
        "SimpleITK",
        "Apache-2.0",
        "GPL-3.0",
    ):
        assert needle in text, needle


@pytest.mark.parametrize("name", ["igl.copyleft", "igl.triangle", "readline"])
def test_copyleft_or_non_free_optional_parts_are_excluded(cfg, name: str) -> None:
    assert name in cfg.EXCLUDED_MODULES
