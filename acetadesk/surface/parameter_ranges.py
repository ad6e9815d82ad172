"""The range every surface-filter parameter may take: the one table the CLI, the window and
`FilterParameters.validate()` share.

The ranges are those of the window's Advanced panel (where they were first chosen): wide enough
for any hemipelvis and printer, narrow enough that no value runs for hours or asks for more memory
than a workstation has (`--offset 1e9` asked for 16 GB; `--iterations 1000000,1` never ended).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParameterRange:
    """Smallest and largest value of one parameter (both allowed), and its unit."""

    minimum: float
    maximum: float
    unit: str = "mm"

    def contains(self, value: float) -> bool:
        """True when `value` lies in the range (NaN never does)."""
        return self.minimum <= value <= self.maximum

    def text(self) -> str:
        """'0.2 to 5 mm', for messages."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.minimum:g} to {self.maximum:g}{unit}"


EDGE_THRESHOLD_OFF_MM = 1e6
"""An edge threshold this long projects no face: the way to switch the projection off."""

PARAMETER_RANGES: dict[str, ParameterRange] = {
    "offset_mm": ParameterRange(0, 50),
    "edge_threshold_mm": ParameterRange(2, EDGE_THRESHOLD_OFF_MM),
    "subdivide_edge_mm": ParameterRange(0.5, 50),
    "projection_min_mm": ParameterRange(0, 100),
    "projection_max_mm": ParameterRange(1, 500),
    "neighbour_distance_mm": ParameterRange(0.1, 20),
    "gap_mm": ParameterRange(0.1, 10),
    "thickness_mm": ParameterRange(0.2, 5),
    "iterations_before": ParameterRange(0, 20, ""),
    "iterations_after": ParameterRange(1, 30, ""),
    "resolution_mm": ParameterRange(0.1, 5),
    "working_resolution_mm": ParameterRange(0.2, 5),
    "envelope_resolution_mm": ParameterRange(0.5, 10),
    "shell_voxel_mm": ParameterRange(0.1, 2),
    "min_opening_mm": ParameterRange(0, 50),
}
"""FilterParameters field -> its range. The Advanced panel's spin boxes may take their limits from
here (`acetadesk/ui/panels/filter_panel.py` still holds a copy; the edge threshold's upper end is
1e6 here, so that a very long E_T can switch the projection off as the tests do)."""
