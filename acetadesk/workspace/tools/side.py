"""Keep side: the patient's left or right half, at the midline or at the crosshair."""

from __future__ import annotations

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Setting, Tool


def _run(labelmap: LabelMap, side: str, at_cursor: bool, cursor_mm) -> float:
    from acetadesk.segmentation.sides import keep_side

    return keep_side(labelmap, side, float(cursor_mm[0]) if at_cursor else None)


TOOL = Tool(
    "side",
    "Keep side",
    "Keep the patient's left or right half, at the midline or at the crosshair.",
    _run,
    lambda p, x0: f"Kept the patient's {p['side']} side of x = {x0:.1f} mm",
    group="Side",
    settings={
        "at_cursor": Setting(
            False,
            "Cut at the crosshair",
            tip="Cut at the crosshair's x; otherwise at the estimated mid-sagittal plane",
        )
    },
    context=lambda ws: {"cursor_mm": ws.cursor_mm},
    summary=lambda p: {
        "side": p["side"],
        "plane_x_mm": float(p["cursor_mm"][0]) if p["at_cursor"] else None,
    },
    label=lambda p: f"Keep {p.get('side', '')} side",
)
