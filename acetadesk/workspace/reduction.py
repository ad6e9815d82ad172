"""The Reduce step's state, without Qt: the fragment file, the reduction, the user's nudges.

The window opens a fragment label file (label 1 the main fragment, 2..n the others, on the CT's
grid: what `acetadesk fragments` writes), runs the reduction in a job, and shows each fragment's
motion in a table. A nudge (a shift along, or a turn about, a patient axis through the fragment's
reduced centre) is composed after the computed motion; the table and the deviation from the
template follow at once (the template's exact distances, computed here). The printable models are
made from the nudged motions.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import ReductionError
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.model import CLEARANCE_MM
from acetadesk.reduction.reduce import FragmentMotion, Reduction, fragment_labels, fragment_name
from acetadesk.reduction.surfaces import Surface
from acetadesk.tasks.reduce_task import ReductionResult

NUDGE_MM = 1.0
NUDGE_DEG = 2.0
AXES = ("x (left)", "y (posterior)", "z (superior)")
OPEN_FRAGMENTS_FIRST = (
    "Open the fragment labels first (Open fragments...): a label volume on this CT, "
    "1 = main fragment, 2..n the others, as `acetadesk fragments` writes it."
)
REDUCE_FIRST = "Reduce the fragments first (Reduce)."


@dataclass
class FragmentRow:
    """One row of the Reduce step's table."""

    label: int
    name: str
    volume_cm3: float
    translation_mm: float
    rotation_deg: float
    residual_before_mm: float
    residual_mm: float
    nudged: bool


@dataclass
class ReductionSession:
    """The fragments, the reduction and the nudges of the open case (not saved with the case yet)."""

    fragments_path: Path | None = None
    labels: np.ndarray | None = None
    volumes_cm3: dict[int, float] = field(default_factory=dict)
    side: str = "left"
    result: ReductionResult | None = None
    nudges: dict[int, np.ndarray] = field(default_factory=dict)
    selected: int | None = None
    shown: str = "both"
    """What the 3D view shows: 'before', 'after' or 'both' (before as a ghost)."""
    colour: str = "fragments"
    """'fragments' (one colour each) or 'deviation' (distance to the template)."""
    mode: str = "joined"
    clearance_mm: float = CLEARANCE_MM
    ct_file: Path | None = None
    """The CT written for the child processes (`reduce_work`), once per CT."""
    _closest: Any = None

    # --- the fragment file ---------------------------------------------------------------------
    @staticmethod
    def read_fragments(path: str | Path, volume: Volume) -> np.ndarray:
        """Read and check a fragment label file against the CT (a job may call this)."""
        from acetadesk.imaging.files import read_volume_file
        from acetadesk.reduction.pipeline import check_fragment_file

        return np.asarray(check_fragment_file(read_volume_file(path), volume))

    def fragments_opened(self, labels: np.ndarray, path: str | Path, volume: Volume) -> None:
        """Take a checked fragment label volume; the previous reduction is dropped."""
        counts = fragment_labels(labels)
        self.fragments_path = Path(path)
        self.labels = labels
        self.volumes_cm3 = {k: n * volume.voxel_volume_mm3 / 1000.0 for k, n in counts.items()}
        self.side = guess_side(labels, volume)
        self.result, self.nudges, self.selected, self._closest = None, {}, min(counts), None

    def summary(self) -> str:
        """'2 fragments: main fragment 124 cm3, fragment 3 44 cm3' (or what to do)."""
        if self.labels is None:
            return OPEN_FRAGMENTS_FIRST
        parts = ", ".join(f"{fragment_name(k)} {v:.0f} cm³" for k, v in self.volumes_cm3.items())
        return f"{len(self.volumes_cm3)} fragments: {parts}"

    def check_ready(self) -> None:
        """Raise with what to do when the reduction cannot run yet."""
        if self.labels is None:
            raise ReductionError(OPEN_FRAGMENTS_FIRST)
        if len(self.volumes_cm3) < 1:
            raise ReductionError(OPEN_FRAGMENTS_FIRST)

    def take(self, result: ReductionResult) -> None:
        """A finished reduction: nudges start again from it."""
        self.result, self.nudges, self._closest = result, {}, None
        if self.selected not in self.volumes_cm3:
            self.selected = min(self.volumes_cm3)

    # --- motions and nudges ----------------------------------------------------------------------
    def _fragment(self, label: int) -> FragmentMotion:
        if self.result is None:
            raise ReductionError(REDUCE_FIRST)
        return self.result.reduction.fragment(label)

    def matrix(self, label: int) -> np.ndarray:
        """The fragment's motion, CT position to reduced position, with the user's nudge."""
        return self.nudges.get(label, np.eye(4)) @ self._fragment(label).matrix

    def nudge(self, label: int, axis: int, mm: float = 0.0, deg: float = 0.0) -> None:
        """Shift the fragment `mm` along patient axis `axis` (0 x, 1 y, 2 z), or turn it `deg` about
        that axis through its reduced centre."""
        if axis not in (0, 1, 2):
            raise ReductionError(f"axis must be 0, 1 or 2 (x, y, z), not {axis}")
        f = self._fragment(label)
        centre = rigid.apply(self.matrix(label), f.centre_mm[None])[0]
        v = np.zeros(3)
        v[axis] = 1.0
        delta = rigid.motion(rigid.rotation(v * np.radians(deg)), v * mm, centre)
        self.nudges[label] = delta @ self.nudges.get(label, np.eye(4))

    def reset(self, label: int | None = None) -> None:
        """Drop the nudge of one fragment (or of all)."""
        if label is None:
            self.nudges.clear()
        else:
            self.nudges.pop(label, None)

    def nudged(self) -> Reduction:
        """The reduction with the nudges applied (what the models are made from)."""
        if self.result is None:
            raise ReductionError(REDUCE_FIRST)
        red = self.result.reduction
        frags = [dataclasses.replace(f, matrix=self.matrix(f.label)) for f in red.fragments]
        return dataclasses.replace(red, fragments=frags)

    # --- what the step shows ---------------------------------------------------------------------
    def _template(self):
        if self._closest is None:
            from acetadesk.surface.queries import ClosestPoints

            assert self.result is not None
            self._closest = ClosestPoints(self.result.reduction.template_mesh())
        return self._closest

    def deviation(self, label: int, reduced: bool = True) -> np.ndarray:
        """Distance (mm) of each vertex of the fragment's working surface to the template."""
        f = self._fragment(label)
        m = self.matrix(label) if reduced else np.eye(4)
        return self._template().distance(rigid.apply(m, f.surface_points))

    def residual(self, label: int, reduced: bool = True) -> float:
        """The fragment's residual to the template (the report's definition), with its nudge."""
        from acetadesk.reduction.reduce import residual

        f = self._fragment(label)
        surf = Surface(f.surface(reduced=False), np.zeros_like(f.surface_points), f.surface_fit)
        return residual(surf, self._template(), self.matrix(label) if reduced else np.eye(4))

    def rows(self) -> list[FragmentRow]:
        """The table: each fragment's motion and its residual before and after."""
        if self.result is None:
            return []
        out = []
        for f in self.result.reduction.fragments:
            m = self.matrix(f.label)
            c = f.centre_mm
            nudged = f.label in self.nudges
            out.append(
                FragmentRow(
                    f.label,
                    f.name,
                    f.volume_cm3,
                    float(np.linalg.norm(rigid.apply(m, c[None])[0] - c)),
                    rigid.angle_deg(m),
                    f.residual_before_mm,
                    self.residual(f.label) if nudged else f.residual_mm,
                    nudged,
                )
            )
        return out

    def meshes(self, reduced: bool) -> list[tuple[int, Any]]:
        """(label, working surface) of every fragment, before or after, with 'deviation_mm' scalars."""
        if self.result is None:
            return []
        out: list[tuple[int, Any]] = []
        for f in self.result.reduction.fragments:
            mesh = f.surface(reduced=False)
            m = self.matrix(f.label) if reduced else np.eye(4)
            mesh.points = rigid.apply(m, f.surface_points)
            mesh.point_data["deviation_mm"] = self.deviation(f.label, reduced)
            out.append((f.label, mesh))
        return out


def guess_side(labels: np.ndarray, volume: Volume) -> str:
    """The patient's side the fragments lie on, from their centre and the CT's (LPS: +x is left)."""
    kji = np.argwhere(labels[::4, ::4, ::4] > 0) * 4
    if len(kji) == 0:
        return "left"
    centre = volume.index_to_physical(kji[:, ::-1].mean(axis=0))
    middle = volume.physical_bounds().reshape(3, 2).mean(axis=1)
    return "left" if centre[0] > middle[0] else "right"
