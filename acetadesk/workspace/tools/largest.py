"""Keep largest islands: only the largest connected pieces stay."""

from __future__ import annotations

from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.tools.base import Setting, Tool


def _run(labelmap: LabelMap, count: int) -> int:
    from acetadesk.segmentation.islands import keep_largest_islands

    return keep_largest_islands(labelmap, int(count))


TOOL = Tool(
    "largest",
    "Keep largest islands",
    "Keep only the largest piece.",
    _run,
    lambda p, n: "Kept the largest piece" if n == 1 else f"Kept the {n} largest pieces",
    button="Keep largest",
    group="Pieces (islands)",
    settings={"count": Setting(1, "Pieces", 1, 20, "", "How many of the largest pieces to keep", 0)},
)
