"""Crop: a rectangle drawn on a slice sets the crop box; applying it clears what lies outside."""

from __future__ import annotations

from typing import Any

from acetadesk.base.errors import CaseError
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, GestureInput, Tool


def _run(labelmap: LabelMap, box_mm) -> int:
    from acetadesk.segmentation.crop import crop_to_box

    return crop_to_box(labelmap, tuple(float(v) for v in box_mm))  # type: ignore[arg-type]


def _prepare(ws: Any, params: dict[str, Any]) -> dict[str, Any]:
    if params.get("box_mm") is None:
        raise CaseError("There is no crop box: load a CT first.")
    return params


def _set_box(ws: Any, g: GestureInput) -> None:
    """The rectangle sets the box across the slice's two in-plane axes (the third stays)."""
    if ws.crop_box is None or len(g.points_mm) < 2 or g.normal_axis is None:
        return
    p0, p1 = g.points_mm[0], g.points_mm[-1]
    box = list(ws.crop_box)
    for axis in range(3):
        if axis != g.normal_axis:
            box[2 * axis], box[2 * axis + 1] = sorted((float(p0[axis]), float(p1[axis])))
    ws.set_crop_box(box)
    return


TOOL = Tool(
    "crop",
    "Crop",
    "Drag a rectangle on a slice to set the box in that plane, or the box's handles in the 3D view.",
    _run,
    lambda p, n: f"Crop removed {n:,} voxels",
    gesture=Gesture.RECTANGLE,
    button="Crop box",
    shortcut="C",
    group="Crop box",
    context=lambda ws: {"box_mm": ws.crop_box},
    prepare=_prepare,
    on_gesture=_set_box,
)
