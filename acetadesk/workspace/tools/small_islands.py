"""Remove small islands: every piece under a volume goes."""

from __future__ import annotations

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Setting, Tool, plural


def _run(labelmap: LabelMap, min_mm3: float) -> int:
    from acetadesk.segmentation.islands import remove_small_islands

    return remove_small_islands(labelmap, float(min_mm3))


TOOL = Tool(
    "small_islands",
    "Remove small islands",
    "Remove every piece smaller than the size given.",
    _run,
    lambda p, n: f"Removed {plural(n, 'piece')} under {p['min_mm3']:g} mm³",
    button="Remove smaller",
    group="Pieces (islands)",
    settings={
        "min_mm3": Setting(1000.0, "Size", 1, 1e6, " mm³", "Pieces smaller than this are removed", decimals=0)
    },
)
