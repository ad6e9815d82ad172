"""The mark of a series folder whose images are still arriving or stopped arriving half-way.

A retrieve from a PACS (and a listener while a sender pushes) writes `MARKER` into the series
folder before the first image and removes it once every image is there. A folder that keeps its
marker holds part of a series: discovery refuses that series with `reason()`, so it is never
opened as a whole CT (a CT missing slices would be resampled across the hole without a word).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

MARKER = ".acetadesk-incomplete"
"""The marker's file name inside the series folder."""


def mark(folder: Path, expected: int | None, source: str) -> None:
    """Mark `folder` as holding part of a series (`expected` images in all when known)."""
    from acetadesk.base.files_atomic import atomic_write

    payload = {"expected": expected, "source": source}
    atomic_write(folder / MARKER, json.dumps(payload))
    os.chmod(folder / MARKER, 0o600)


def clear(folder: Path) -> None:
    """The series in `folder` is whole: remove its marker."""
    (folder / MARKER).unlink(missing_ok=True)


def is_marked(folder: Path) -> bool:
    """True when `folder` carries the marker."""
    return (folder / MARKER).is_file()


def expected_images(folder: Path) -> int | None:
    """How many images the marked series has in all, when the marker says."""
    try:
        value = json.loads((folder / MARKER).read_text()).get("expected")
    except (OSError, ValueError, AttributeError):
        return None
    return int(value) if isinstance(value, int) else None


def reason(folder: Path, present: int) -> str:
    """Why the series in the marked `folder` is not loaded, with what to do."""
    try:
        source = str(json.loads((folder / MARKER).read_text()).get("source") or "")
    except (OSError, ValueError, AttributeError):
        source = ""
    expected = expected_images(folder)
    of = f" of {expected}" if expected else ""
    origin = f" from {source}" if source else ""
    return (
        f"the series is incomplete: its transfer{origin} stopped with {present}{of} images here; "
        "retrieve it again to fetch the rest (the images already here are kept)"
    )
