"""Erase: balls of the brush radius along the stroke are taken out of the segmentation."""

from __future__ import annotations

from acetadesk.workspace.tools.base import Gesture, Tool
from acetadesk.workspace.tools.paint import BRUSH_SETTINGS, stroke, summary

TOOL = Tool(
    "erase",
    "Erase",
    "Drag on a slice to remove from the segmentation.",
    lambda labelmap, centres_mm, radius_mm: stroke(labelmap, centres_mm, radius_mm, False),
    lambda p, n: f"Erased {n:,} voxels",
    gesture=Gesture.STROKE,
    button="Erase",
    shortcut="E",
    group="Brush",
    settings=BRUSH_SETTINGS,
    settings_key="brush",
    removes=True,
    summary=summary,
)
