"""Scissors: what a closed outline encloses is cut (or kept) through the whole volume."""

from __future__ import annotations

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, Setting, Tool


def _run(labelmap: LabelMap, polygon_mm, view_direction, erase_inside: bool, eye_mm=None) -> int:
    from acetadesk.segmentation.scissors import scissors_cut

    return scissors_cut(labelmap, polygon_mm, view_direction, bool(erase_inside), eye_mm)


TOOL = Tool(
    "scissors",
    "Scissors",
    "Drag a closed outline on a slice: cut through the whole volume.",
    _run,
    lambda p, n: f"Scissors removed {n:,} voxels",
    gesture=Gesture.OUTLINE,
    button="Scissors",
    shortcut="S",
    group="Scissors",
    in_3d=True,
    settings={"erase_inside": Setting(True, "Erase inside", tip="Off: keep only what is inside")},
    summary=lambda p: {"corners": len(p["polygon_mm"]), "erase_inside": bool(p["erase_inside"])},
)
