"""The core and `acetadesk.printing` import and work with Qt unavailable (napari's model/view split)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

BLOCKER = textwrap.dedent("""
    import importlib.abc, pkgutil, sys
    BLOCKED = ("PySide6", "shiboken6", "pyvistaqt", "pyqtgraph", "PyQt5", "PyQt6", "qtpy")

    class NoQt(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is blocked: the core must not need Qt")
            return None

    sys.meta_path.insert(0, NoQt())
    import acetadesk
    failed, imported = [], 0
    for info in pkgutil.walk_packages(acetadesk.__path__, "acetadesk."):
        if info.name.startswith("acetadesk.ui") or info.name.endswith(".__main__"):
            continue  # the Qt layer; and a __main__ would run its program
        try:
            __import__(info.name)
            imported += 1
        except Exception as exc:
            failed.append(f"{info.name}: {type(exc).__name__}: {exc}")
    assert not [m for m in sys.modules if m.split(".")[0] in BLOCKED], "a Qt module was imported"
    from acetadesk.cli import main
    print("GUI_EXIT", main(["gui"]))
    print("IMPORTED", imported)
    print("FAILED", *failed, sep="\\n")
""")


def test_every_core_module_imports_without_qt():
    out = subprocess.run([sys.executable, "-c", BLOCKER], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    imported = int(next(line for line in lines if line.startswith("IMPORTED")).split()[1])
    failed = lines[lines.index("FAILED") + 1 :]
    assert imported >= 40, out.stdout
    assert failed == [], failed
    # `acetadesk gui` without Qt is a one-line message, not a traceback
    assert "GUI_EXIT 2" in lines
    assert "needs Qt (PySide6)" in out.stderr and "Traceback" not in out.stderr


def test_the_no_qt_contract_names_every_package_but_ui():
    """One forbidden-Qt contract covers all of acetadesk but ui: a new package must join it."""
    import tomllib
    from pathlib import Path

    import acetadesk

    root = Path(acetadesk.__file__).parent
    config = tomllib.loads((root.parent / "pyproject.toml").read_text(encoding="utf-8"))
    contract = next(
        c for c in config["tool"]["importlinter"]["contracts"] if c["name"] == "The core never imports Qt"
    )
    packages = {f"acetadesk.{p.name}" for p in root.iterdir() if (p / "__init__.py").is_file()}
    assert set(contract["source_modules"]) == (packages - {"acetadesk.ui"}) | {"acetadesk.cli"}
    # the root holds only packages, __init__, __main__ and cli
    modules = {p.name for p in root.glob("*.py")}
    assert modules == {"__init__.py", "__main__.py", "cli.py"}
