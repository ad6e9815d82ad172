"""Fragment seed: a click on a fragment (on a slice or on the bone in 3D) gives it a seed of its own.

The seeds split the segmentation into fracture fragments (`segmentation.fragments`); the colours
follow at once. The fragments have their own undo history (`workspace.fragments`), so this tool
leaves the segmentation itself unchanged. The first seed analyses the segmentation (seconds: a
job); the next ones re-split in a fraction of a second.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, Tool


def _run(labelmap: LabelMap, session, point_mm, task=None) -> str:
    return session.add_seed(labelmap, tuple(float(v) for v in np.asarray(point_mm, dtype=float)), task)


def _context(ws) -> dict[str, Any]:
    return {"session": ws.fragments}


TOOL = Tool(
    "fragment_seed",
    "Fragment seed",
    "Click each fracture fragment on a slice or in the 3D view: each click seeds one fragment.",
    _run,
    lambda p, msg: msg,
    gesture=Gesture.CLICK,
    button="Seed fragments",
    shortcut="G",
    group="Fragments",
    in_3d=True,
    context=_context,
    summary=lambda p: {"point_mm": [round(float(v), 2) for v in p["point_mm"]]},
    long=True,
)
