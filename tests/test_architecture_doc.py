"""docs/architecture.md lists every module of the package, as its docstring describes it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module_map():
    spec = importlib.util.spec_from_file_location("module_map", ROOT / "scripts" / "module_map.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_module_map_is_what_the_code_says():
    mm = _module_map()
    text = mm.DOC.read_text(encoding="utf-8")
    assert mm.rewritten(text) == text, "run: python scripts/module_map.py (then read what changed)"
    listed = {
        line.split("`")[1] for line in text.split(mm.BEGIN)[1].split(mm.END)[0].splitlines() if "| `" in line
    }
    on_disk = {p.name for p in (ROOT / "acetadesk").rglob("*.py")}
    assert on_disk <= listed  # every module has its row


def test_every_module_says_what_it_holds():
    mm = _module_map()
    missing = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "acetadesk").rglob("*.py")
        if p.name != "__init__.py" and not mm._first_line(p)
    ]
    assert missing == []
