"""Threshold: every voxel between the lower and upper HU becomes the segmentation."""

from __future__ import annotations

from typing import Any

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Tool


def _run(labelmap: LabelMap, lower_hu: float, upper_hu: float) -> int:
    from acetadesk.segmentation.threshold import apply_threshold

    return apply_threshold(labelmap, float(lower_hu), float(upper_hu))


def _prepare(ws: Any, params: dict[str, Any]) -> dict[str, Any]:
    # the sliders show what was applied; the preview gives way to it
    ws.display.lower_hu = float(params["lower_hu"])
    ws.display.upper_hu = float(params["upper_hu"])
    ws.display.preview = False
    return params


TOOL = Tool(
    "threshold",
    "Threshold",
    "Segment every voxel between the lower and upper HU (replaces the segmentation).",
    _run,
    lambda p, n: f"Threshold {p['lower_hu']:g}..{p['upper_hu']:g} HU: {n:,} voxels",
    button="Apply threshold",
    group="Threshold",
    context=lambda ws: {"lower_hu": ws.display.lower_hu, "upper_hu": ws.display.upper_hu},
    prepare=_prepare,
)
