"""Copy the README's screenshots from the last GUI test run (tests/_artifacts/screenshots) into
docs/screenshots, reduced to 256 colours so that the repository stays small.

    .venv/bin/python -m pytest -q tests/ui      # writes tests/_artifacts/screenshots/*.png
    .venv/bin/python scripts/update_screenshots.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "tests" / "_artifacts" / "screenshots"
TARGET = ROOT / "docs" / "screenshots"
SHOWN = (
    "01_load",
    "03_threshold_preview",
    "07_filter_verification",
    "08_estimate_bed",
    "10_print_room_paused",
    "18_validate_registered",
)


def main() -> int:
    missing = [n for n in SHOWN if not (SOURCE / f"{n}.png").is_file()]
    if missing:
        print(
            f"not in {SOURCE}: {', '.join(missing)}; run the GUI tests first (pytest tests/ui)",
            file=sys.stderr,
        )
        return 1
    TARGET.mkdir(parents=True, exist_ok=True)
    for name in SHOWN:
        image = Image.open(SOURCE / f"{name}.png").convert("RGB")
        small = image.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        small.save(TARGET / f"{name}.png", optimize=True)
        print(f"{name}.png: {(TARGET / f'{name}.png').stat().st_size // 1024} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
