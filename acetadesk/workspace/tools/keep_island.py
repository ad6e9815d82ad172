"""Keep island: only the connected piece under the click stays."""

from __future__ import annotations

import numpy as np

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, Tool


def _run(labelmap: LabelMap, point_mm) -> int:
    from acetadesk.segmentation.islands import keep_island_at

    return keep_island_at(labelmap, np.asarray(point_mm, dtype=float))


TOOL = Tool(
    "keep_island",
    "Keep island",
    "Click a piece on a slice or in the 3D view: keep only it.",
    _run,
    lambda p, n: f"Kept the piece under the click ({n:,} voxels)",
    gesture=Gesture.CLICK,
    button="Keep piece",
    shortcut="K",
    group="Pieces (islands)",
    in_3d=True,
)
