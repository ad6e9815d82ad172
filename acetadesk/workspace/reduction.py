"""The Reduce step's state, without Qt: the case's fragments, the reduction, the user's nudges.

The step reduces the fragments of the open case (`Workspace.fragments`, made in the Segment step, or
a fragment label file opened into it as a fallback) with the Segment step's separation when it is
there. A nudge (a shift along, or a turn about, a patient axis through the fragment's reduced
centre) is composed after the computed motion, one undo step each; the table and the deviation from
the template follow at once (the template's exact distances, computed here). The printable models
are made from the nudged motions. Everything is saved with the case (`reduction.npz` and the
manifest's `reduction`: `to_json`, `restore`), so a reopened case shows the step as it was left.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import AcetaDeskError, ReductionError
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.model import CLEARANCE_MM
from acetadesk.reduction.reduce import FragmentMotion, Reduction, fragment_name
from acetadesk.reduction.surfaces import Surface
from acetadesk.tasks.reduce_task import ReductionResult

NUDGE_MM = 1.0
NUDGE_DEG = 2.0
AXES = ("x (left)", "y (posterior)", "z (superior)")
FRAGMENTS_FIRST = (
    "Split the bone into its fragments first: in step 3 Segment, Fragments, one click on each "
    "fragment (or Propose); or open a fragment label file (File > Open fragment labels...)."
)
OPEN_FRAGMENTS_FIRST = FRAGMENTS_FIRST
REDUCE_FIRST = "Reduce the fragments first (Reduce)."
STALE = "The fragments changed after this reduction: Reduce again."
MAX_UNDO = 100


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
    """The reduction of the open case's fragments and the user's nudges (saved with the case)."""

    side: str = "left"
    side_chosen: bool = False
    """True once the user chose the side (else the separation's, or where the fragments lie)."""
    result: ReductionResult | None = None
    fragments_ref: Any = None
    """The `FragmentSet` the result was made from (a newer one makes the result stale)."""
    names: dict[int, str] = field(default_factory=dict)
    nudges: dict[int, np.ndarray] = field(default_factory=dict)
    selected: int | None = None
    shown: str = "both"
    """What the 3D view shows: 'before', 'after' or 'both' (before as a ghost)."""
    colour: str = "fragments"
    """'fragments' (one colour each) or 'deviation' (distance to the template)."""
    mode: str = "joined"
    clearance_mm: float = CLEARANCE_MM
    lower_hu: float | None = None
    """The threshold the result was made at."""
    used_separation: bool = False
    """True when the result took the Segment step's separation (not made again)."""
    other: np.ndarray | None = None
    """The other hemipelvis's mask, when restored from a case (else in `result.other_file`)."""
    bodies: dict[int, tuple[np.ndarray, Any]] = field(default_factory=dict)
    """The last apart model's shells: label -> (the motion they were made at, shell)."""
    bodies_key: tuple = ()
    last_model: dict | None = None
    """The last reduced model's report (mode, bodies, gaps)."""
    revision: int = 0
    """Counts changes (a save writes the reduction again when it moved on)."""
    ct_file: Path | None = None
    """The CT written for the child processes (`reduce_work`), once per CT."""
    _undo: list[dict[int, np.ndarray]] = field(default_factory=list)
    _closest: Any = None

    # --- the fragments -----------------------------------------------------------------------------
    def summary(self, fragments: Any) -> str:
        """'2 fragments: main fragment 124 cm3, fragment 2 44 cm3' (or what to do)."""
        if fragments is None:
            return FRAGMENTS_FIRST
        parts = ", ".join(f"{f.name} {f.volume_cm3:.0f} cm³" for f in fragments.fragments)
        text = f"{fragments.count} fragment{'s' if fragments.count != 1 else ''}: {parts}"
        return f"{text}. {STALE}" if self.stale(fragments) else text

    def check_ready(self, fragments: Any) -> None:
        """Raise with what to do when the reduction cannot run yet."""
        if fragments is None or fragments.count < 1:
            raise ReductionError(FRAGMENTS_FIRST)

    def stale(self, fragments: Any) -> bool:
        """True when the case's fragments are not the ones the result was made from."""
        return self.result is not None and fragments is not self.fragments_ref

    def take(self, result: ReductionResult, fragments: Any, lower_hu: float, used_separation: bool) -> None:
        """A finished reduction of `fragments`: nudges start again from it."""
        self.result, self.fragments_ref, self.nudges, self._closest = result, fragments, {}, None
        self.names = {f.label: f.name for f in fragments.fragments} if fragments is not None else {}
        self.lower_hu, self.used_separation, self.other = float(lower_hu), used_separation, None
        self._undo, self.bodies, self.bodies_key = [], {}, ()
        labels = [f.label for f in result.reduction.fragments]
        if self.selected not in labels:
            self.selected = min(labels)
        self.revision += 1

    def name(self, label: int) -> str:
        """The fragment's name in the case's table (else 'main fragment', 'fragment k')."""
        return self.names.get(label) or fragment_name(label)

    def template_source(self) -> str:
        """Where the template comes from, in words (the report and the case say it)."""
        other = "right" if self.side == "left" else "left"
        plane = (self.result.reduction.plane or {}) if self.result is not None else {}
        tilt = f", tilted {plane['tilt_deg']:.1f}° from sagittal" if "tilt_deg" in plane else ""
        return f"the patient's {other} hemipelvis mirrored across the pelvis's symmetry plane{tilt}"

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
        self._remember()
        self.nudges[label] = delta @ self.nudges.get(label, np.eye(4))

    def reset(self, label: int | None = None) -> None:
        """Drop the nudge of one fragment (or of all)."""
        self._remember()
        if label is None:
            self.nudges.clear()
        else:
            self.nudges.pop(label, None)

    def _remember(self) -> None:
        self._undo.append({k: m.copy() for k, m in self.nudges.items()})
        del self._undo[:-MAX_UNDO]
        self.revision += 1

    @property
    def can_undo(self) -> bool:
        """True when there is a nudge (or reset) to undo."""
        return bool(self._undo)

    def undo(self) -> str:
        """Undo the last nudge or reset; what happened."""
        if not self._undo:
            return "No nudge to undo"
        self.nudges = self._undo.pop()
        self.revision += 1
        return "Undid the last nudge"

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
                    self.name(f.label),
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


def read_fragment_file(path: str | Path, volume: Volume) -> Any:
    """A fragment label file (1 the main fragment, 2..n the others, on this CT's grid; its table
    beside it when there is one) as a `FragmentSet`, checked; a job may call this."""
    import json

    from acetadesk.imaging.files import read_volume_file
    from acetadesk.reduction.pipeline import check_fragment_file
    from acetadesk.segmentation.fragment_files import fragments_from_labels, table_path

    labels = np.asarray(check_fragment_file(read_volume_file(path), volume))
    table = None
    beside = table_path(path)
    if beside.is_file():
        try:
            table = json.loads(beside.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            table = None
    try:
        return fragments_from_labels(labels, volume.voxel_volume_mm3, table)
    except AcetaDeskError as exc:
        raise ReductionError(str(exc)) from exc


def guess_side(labels: np.ndarray, volume: Volume) -> str:
    """The patient's side the fragments lie on, from their centre and the CT's (LPS: +x is left)."""
    kji = np.argwhere(labels[::4, ::4, ::4] > 0) * 4
    if len(kji) == 0:
        return "left"
    centre = volume.index_to_physical(kji[:, ::-1].mean(axis=0))
    middle = volume.physical_bounds().reshape(3, 2).mean(axis=1)
    return "left" if centre[0] > middle[0] else "right"


def saved_json(session: ReductionSession, stale: bool) -> dict:
    """The manifest's `reduction`: the side, the threshold, the template's source, each fragment's
    motion with its nudge (the report's definitions) and the nudges themselves."""
    from acetadesk.reduction.report import reduction_report

    assert session.result is not None
    report = reduction_report(session.nudged())
    for row in report["fragments"]:
        row["name"] = session.name(row["label"])
    return {
        "side": session.side,
        "lower_hu": session.lower_hu,
        "template_source": session.template_source(),
        "used_separation": session.used_separation,
        "symmetry_residual_mm": round(float(session.result.symmetry_score_mm), 3),
        "mode": session.mode,
        "clearance_mm": session.clearance_mm,
        "nudges": {str(k): [[float(v) for v in row] for row in m] for k, m in session.nudges.items()},
        "reduced_model": session.last_model,
        "stale": bool(stale),
        **report,
    }


def restore_session(data: dict, reduction: Any, other: np.ndarray | None, fragments: Any) -> ReductionSession:
    """The Reduce step of a reopened case (`fragments`: the case's, when the result is not stale)."""
    s = ReductionSession(side=str(data.get("side", "left")))
    result = ReductionResult(
        reduction, float(data.get("symmetry_residual_mm", 0.0)), dict(reduction.timings_s), "", ""
    )
    s.take(result, fragments, float(data.get("lower_hu") or 0.0), bool(data.get("used_separation")))
    if data.get("stale") or fragments is None:
        s.fragments_ref = None
    for row in data.get("fragments", []):
        s.names[int(row["label"])] = str(row.get("name") or fragment_name(int(row["label"])))
    s.nudges = {int(k): np.asarray(m, dtype=float) for k, m in (data.get("nudges") or {}).items()}
    s.mode = str(data.get("mode", s.mode))
    s.clearance_mm = float(data.get("clearance_mm", s.clearance_mm))
    s.other = other
    s.last_model = data.get("reduced_model")
    return s
