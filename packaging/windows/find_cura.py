"""Find CuraEngine.exe and Cura's resources in an unpacked Cura 4.13 Windows installer.

    python packaging/windows/find_cura.py UNPACKED_FOLDER [GITHUB_ENV_FILE]

Prints the two folders and, given an environment file (GitHub Actions' ``$GITHUB_ENV``), appends
``ACETADESK_CURA_WINDOWS_DIR`` (the folder of CuraEngine.exe and its DLLs, what the spec copies) and
``CURA_RESOURCES_DIR`` (the folder holding ``definitions/fdmprinter.def.json``). Exits 1 with one
line when either is missing, so the build stops before PyInstaller.
"""

from __future__ import annotations

import sys
from pathlib import Path

ENGINE = "CuraEngine.exe"
DEFINITION = Path("definitions") / "fdmprinter.def.json"


def find_cura(root: Path) -> tuple[Path, Path]:
    """(folder of CuraEngine.exe, Cura resources folder) under `root`; the shallowest of each."""
    engines = sorted(root.rglob(ENGINE), key=lambda p: (len(p.parts), str(p)))
    if not engines:
        raise FileNotFoundError(f"no {ENGINE} under {root}: is this an unpacked Cura 4.13 installer?")
    definitions = sorted(root.rglob(DEFINITION.name), key=lambda p: (len(p.parts), str(p)))
    resources = [p.parent.parent for p in definitions if p.parent.name == DEFINITION.parent.name]
    if not resources:
        raise FileNotFoundError(f"no {DEFINITION.as_posix()} under {root}: Cura's resources are missing")
    return engines[0].parent, resources[0]


def main(argv: list[str] | None = None) -> int:
    """Command line: UNPACKED_FOLDER [ENV_FILE]."""
    args = sys.argv[1:] if argv is None else argv
    if not 1 <= len(args) <= 2:
        print("usage: find_cura.py UNPACKED_FOLDER [GITHUB_ENV_FILE]", file=sys.stderr)
        return 2
    try:
        engine_dir, resources = find_cura(Path(args[0]))
    except FileNotFoundError as exc:
        print(f"find_cura: {exc}", file=sys.stderr)
        return 1
    print(f"CuraEngine: {engine_dir / ENGINE}\nCura resources: {resources}")
    if len(args) == 2:
        with open(args[1], "a", encoding="utf-8") as env:
            env.write(f"ACETADESK_CURA_WINDOWS_DIR={engine_dir}\nCURA_RESOURCES_DIR={resources}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
