"""Remove island: the connected piece under the click goes."""

from __future__ import annotations

import numpy as np

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, Tool


def _run(labelmap: LabelMap, point_mm) -> int:
    from acetadesk.segmentation.islands import remove_island_at

    return remove_island_at(labelmap, np.asarray(point_mm, dtype=float))


TOOL = Tool(
    "remove_island",
    "Remove island",
    "Click a piece on a slice or in the 3D view: remove it.",
    _run,
    lambda p, n: f"Removed a piece of {n:,} voxels",
    gesture=Gesture.CLICK,
    button="Remove piece",
    group="Pieces (islands)",
    in_3d=True,
    removes=True,
)
