"""Write the module map of docs/architecture.md from the code: every module, its docstring's first line.

`python scripts/module_map.py` rewrites the part between the map's markers; `--check` exits 1 when
the document is not what the code says (tests/test_architecture_doc.py runs the same comparison).
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
BEGIN = "<!-- module map: begin (scripts/module_map.py writes this part) -->"
END = "<!-- module map: end -->"


def _first_line(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    line = " ".join(doc.strip().split("\n\n")[0].split())
    return line.replace("|", "\\|")


def module_map() -> str:
    """The map as markdown: one table per package, a row per module."""
    package = ROOT / "acetadesk"
    out: list[str] = []
    folders = sorted({p.parent for p in package.rglob("*.py")}, key=lambda d: d.relative_to(ROOT).parts)
    for folder in folders:
        rel = folder.relative_to(ROOT).as_posix()
        out += ["", f"### `{rel}/`", "", "| module | what it holds |", "|---|---|"]
        for path in sorted(folder.glob("*.py")):
            out.append(f"| `{path.name}` | {_first_line(path)} |")
    return "\n".join(out).lstrip("\n")


def rewritten(text: str) -> str:
    """The document with its map replaced by the code's."""
    head, sep, rest = text.partition(BEGIN)
    if not sep or END not in rest:
        raise SystemExit(f"{DOC}: the module map's markers are missing")
    return head + BEGIN + "\n" + module_map() + "\n" + END + rest.split(END, 1)[1]


def main(argv: list[str] | None = None) -> int:
    """Rewrite the map, or check it (--check)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the document is out of date")
    args = parser.parse_args(argv)
    text = DOC.read_text(encoding="utf-8")
    new = rewritten(text)
    if args.check:
        if new != text:
            print("docs/architecture.md's module map is out of date: run python scripts/module_map.py")
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
