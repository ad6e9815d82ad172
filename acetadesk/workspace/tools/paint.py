"""Paint: balls of the brush radius along the stroke are added to the segmentation."""

from __future__ import annotations

from typing import Any

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Gesture, Setting, Tool

BRUSH_SETTINGS = {
    "radius_mm": Setting(3.0, "Radius", 0.5, 30.0, " mm", "Radius of the ball the brush paints or erases")
}
"""Paint and erase share these (`settings_key="brush"`): one radius for both."""


def stroke(labelmap: LabelMap, centres_mm, radius_mm: float, paint: bool) -> int:
    """Paint (or erase) the stroke's balls as one undo step; the voxels changed."""
    from acetadesk.segmentation.brush import brush_stroke

    return brush_stroke(labelmap, centres_mm, float(radius_mm), paint)


def summary(p: dict[str, Any]) -> dict[str, Any]:
    """What the case history keeps of a stroke."""
    return {"radius_mm": float(p["radius_mm"]), "dabs": len(p["centres_mm"])}


TOOL = Tool(
    "paint",
    "Paint",
    "Drag on a slice to add to the segmentation.",
    lambda labelmap, centres_mm, radius_mm: stroke(labelmap, centres_mm, radius_mm, True),
    lambda p, n: f"Painted {n:,} voxels",
    gesture=Gesture.STROKE,
    button="Paint",
    shortcut="P",
    group="Brush",
    settings=BRUSH_SETTINGS,
    settings_key="brush",
    summary=summary,
)
