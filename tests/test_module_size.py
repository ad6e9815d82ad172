"""Small modules: none over 600 lines unless its docstring says why, in a line starting `Long because:`."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "acetadesk"
MAX_LINES = 600


def _long_without_reason() -> list[str]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        lines = len(text.splitlines())
        if lines <= MAX_LINES:
            continue
        doc = ast.get_docstring(ast.parse(text)) or ""
        if not any(line.strip().startswith("Long because:") for line in doc.splitlines()):
            found.append(f"{path.relative_to(PACKAGE.parent)} ({lines} lines)")
    return found


def test_no_module_is_long_without_saying_why() -> None:
    found = _long_without_reason()
    assert not found, "split these, or say why in their docstring ('Long because: ...'): " + ", ".join(found)


def test_the_rule_sees_a_long_module(tmp_path, monkeypatch) -> None:
    pkg = tmp_path / "acetadesk"
    pkg.mkdir()
    (pkg / "short.py").write_text('"""Short."""\n')
    (pkg / "long.py").write_text('"""Long."""\n' + "x = 1\n" * MAX_LINES)
    (pkg / "said.py").write_text('"""Long.\n\nLong because: one table.\n"""\n' + "x = 1\n" * MAX_LINES)
    monkeypatch.setattr(__import__(__name__, fromlist=["PACKAGE"]), "PACKAGE", pkg)
    assert _long_without_reason() == [f"acetadesk/long.py ({MAX_LINES + 1} lines)"]
