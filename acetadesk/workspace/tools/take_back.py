"""Take back: a part the separation removed goes back into the segmentation."""

from __future__ import annotations

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Tool


def _run(labelmap: LabelMap, part: str, separation) -> int:
    from acetadesk.workspace.separation import run_take_back

    return run_take_back(labelmap, part, separation)


TOOL = Tool(
    "take_back",
    "Take back",
    "Add a part the separation removed back to the segmentation.",
    _run,
    lambda p, n: f"Took back the {p['part']} ({n:,} voxels)",
    group="Separate (one click)",
    context=lambda ws: {"separation": ws.separation},
    summary=lambda p: {"part": p["part"]},
    label=lambda p: f"Take back the {p.get('part', '')}",
)
