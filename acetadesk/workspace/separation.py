"""The one-click separation in the workspace: the tool's run, its removed parts and their state.

`separate` keeps one hemipelvis (the core's `separate_hemipelvis`) as one undo step and returns
the parts it took out, named, with their volumes. The workspace keeps them as a `Separation` so
that the user can take any part back (one undo step each). Whether the separation and each take-back
still stand is read off the label map's undo history (the very `Change` objects), so that undo and
redo move the list with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.base.progress import Task
from acetadesk.segmentation.labelmap import Change, LabelMap
from acetadesk.workspace.edit_result import EditResult

SIDES = ("right", "left")
PART_COLOURS = {
    2: (0.30, 0.55, 0.95),  # femoral head: blue
    3: (0.35, 0.80, 0.45),  # sacrum: green
    4: (0.75, 0.45, 0.90),  # other hemipelvis: violet
    5: (0.95, 0.80, 0.25),  # other: yellow
}
"""RGB of each removed part in the 3D view (all far from the bone colour of the kept model)."""


@dataclass(frozen=True)
class RemovedPart:
    """One part a separation took out: its name, label, size; its mask is computed when asked."""

    name: str
    label: int
    voxels: int
    volume_cm3: float
    labels: np.ndarray = field(repr=False, compare=False)  # the separation's label map (shared)

    @property
    def mask(self) -> np.ndarray:
        """The part's voxels on the CT grid."""
        return self.labels == self.label

    def describe(self) -> str:
        """'femoral head 312 cm³'."""
        return f"{self.name} {self.volume_cm3:,.0f} cm³"


def _in_history(labelmap: LabelMap, change: Change | None) -> bool:
    return change is not None and any(c is change for c in labelmap.changes())


@dataclass
class Separation:
    """The last separation of this case: what it removed and which parts were taken back."""

    result: Any  # acetadesk.segmentation.separate.SeparationResult
    change: Change | None  # the label map's undo step of the separation
    parts: dict[str, RemovedPart]
    taken_back: dict[str, Change] = field(default_factory=dict)
    surfaces: dict[str, Any] = field(default_factory=dict)  # coarse 3D surfaces of the parts (meshes)

    def active(self, labelmap: LabelMap | None) -> bool:
        """True while the separation stands (undone: its list and parts go)."""
        return labelmap is not None and _in_history(labelmap, self.change)

    def is_taken_back(self, labelmap: LabelMap, name: str) -> bool:
        """True while the take-back of `name` stands."""
        return _in_history(labelmap, self.taken_back.get(name))

    def state(self, labelmap: LabelMap | None) -> list[tuple[RemovedPart, bool]]:
        """Each removed part with True when it was taken back; empty when the separation was undone."""
        if labelmap is None or not self.active(labelmap):
            return []
        return [(p, self.is_taken_back(labelmap, p.name)) for p in self.parts.values()]


def run_separate(labelmap: LabelMap, side: str, task: Task | None = None):
    """Keep the `side` hemipelvis as one undo step; an EditResult with the removed parts."""
    from acetadesk.segmentation.separate import apply_separation, separate_hemipelvis

    if side not in SIDES:
        raise SegmentationError(f"Choose the side to keep (left or right), not {side!r}.")
    result = separate_hemipelvis(labelmap.reference, np.asarray(labelmap.mask), side, task=task)
    before = labelmap.revision
    kept = apply_separation(labelmap, result)
    change = labelmap.changes()[-1] if labelmap.revision != before and labelmap.changes() else None
    parts = {
        p.name: RemovedPart(p.name, p.label, p.voxels, p.volume_cm3, result.labels) for p in result.removed()
    }
    gone = ", ".join(f"{p.describe()} removed" for p in parts.values()) or "nothing removed"
    message = f"Kept the {side} hemipelvis ({kept:,} voxels); {gone}"
    if result.warnings:
        message += "; " + "; ".join(result.warnings)
    return EditResult("separate", kept, message, dict(parts), kept_state=Separation(result, change, parts))


def run_take_back(labelmap: LabelMap, part: str, separation: Separation | None) -> int:
    """Add the removed `part` back to the segmentation as one undo step; returns the voxels added."""
    if separation is None or not separation.active(labelmap) or part not in separation.parts:
        raise SegmentationError(f"There is no removed part '{part}' to take back: separate first.")
    removed = separation.parts[part]
    mask = removed.mask
    added = int(np.count_nonzero(mask & ~labelmap.mask))
    before = labelmap.revision
    labelmap.set_mask(labelmap.mask | mask, f"Take back the {part}")
    if labelmap.revision != before:
        separation.taken_back[part] = labelmap.changes()[-1]
    return added


def preset_side(saved: str | None, cursor_mm, volume) -> str:
    """The side the separate button offers: the one the user last chose, else the side of the CT's
    middle the crosshair is on (where the user looked at the fracture), else right."""
    if saved in SIDES:
        return str(saved)
    if volume is None:
        return "right"
    x0, x1 = volume.physical_bounds()[:2]
    return "left" if float(cursor_mm[0]) > (x0 + x1) / 2.0 else "right"  # LPS: +x is the patient's left
