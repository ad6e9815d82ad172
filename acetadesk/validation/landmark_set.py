"""Landmark pairs being placed by hand on the planned and the printed model (the Validate tab's model).

Qt-free. Pair N holds one point on the planned shell and one on the printed model (LPS mm, each in
its own model's coordinates); either may still be missing while the user clicks. A click on a model
fills the first pair that lacks a point on that model, so both orders of work are natural: planned 1,
printed 1, planned 2, ... or all planned points first. Pair N has the same colour on both models.
Files: import one model's points from JSON, Slicer .fcsv or .mrk.json (`read_landmarks`), export
them in any of the three.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acetadesk.base.errors import ValidationError
from acetadesk.validation.geometry import apply_matrix
from acetadesk.validation.landmarks import Landmarks, read_landmarks, write_landmarks_json
from acetadesk.validation.registration import MIN_LANDMARK_PAIRS, check_landmarks

SIDES = ("planned", "printed")
SIDE_NAMES = {"planned": "planned shell", "printed": "printed model"}

# Tab10-like, without its grey (the printed model is grey-blue) and bright enough on a dark view.
PAIR_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.12, 0.47, 0.71),
    (1.00, 0.50, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
    (0.40, 0.40, 0.95),
    (0.95, 0.80, 0.20),
    (0.30, 0.85, 0.55),
)


def pair_colour(index: int) -> tuple[float, float, float]:
    """RGB in 0..1 of pair `index` (0-based); the same on both models, cycling after 12 pairs."""
    return PAIR_COLOURS[index % len(PAIR_COLOURS)]


def pair_colour_hex(index: int) -> str:
    """The pair's colour as #rrggbb (for a table cell)."""
    return "#" + "".join(f"{round(255 * c):02x}" for c in pair_colour(index))


def _side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, not {side!r}")
    return side


def _point(p) -> np.ndarray | None:
    if p is None:
        return None
    a = np.asarray(p, dtype=float).reshape(3)
    return a.copy() if np.isfinite(a).all() else None


@dataclass
class LandmarkPair:
    """One pair: a point on each model (None while not placed) and a label (from a file, or '')."""

    planned: np.ndarray | None = None
    printed: np.ndarray | None = None
    label: str = ""

    def get(self, side: str) -> np.ndarray | None:
        """The point on `side`."""
        return getattr(self, _side(side))

    def set(self, side: str, point) -> None:
        """Place (or clear, with None) the point on `side`."""
        setattr(self, _side(side), _point(point))

    @property
    def complete(self) -> bool:
        """True when both points are placed."""
        return self.planned is not None and self.printed is not None

    @property
    def empty(self) -> bool:
        """True when neither point is placed."""
        return self.planned is None and self.printed is None


class LandmarkSet:
    """The pairs, numbered from 1 in order, and which point is selected (for move and delete)."""

    def __init__(self) -> None:
        self.pairs: list[LandmarkPair] = []
        self.selected: tuple[str, int] | None = None
        self.revision = 0  # bumped on every change (a registration remembers the one it used)

    def __len__(self) -> int:
        return len(self.pairs)

    def _changed(self) -> None:
        self.revision += 1
        if self.selected is not None and (
            self.selected[1] >= len(self.pairs) or self.point(*self.selected) is None
        ):
            self.selected = None

    # --- saving with the case ------------------------------------------------------------------------
    def to_json(self) -> list[dict]:
        """The pairs as plain JSON (points in mm, None where not placed), in order."""

        def pt(p: np.ndarray | None) -> list[float] | None:
            return None if p is None else [float(v) for v in p]

        return [
            {"planned": pt(pr.planned), "printed": pt(pr.printed), "label": pr.label} for pr in self.pairs
        ]

    @classmethod
    def from_json(cls, data: list[dict] | None) -> LandmarkSet:
        """The pairs `to_json` wrote; malformed entries are an error, not silently dropped."""
        out = cls()
        for n, item in enumerate(data or [], start=1):
            try:
                pair = LandmarkPair(label=str(item.get("label", "")))
                for side in SIDES:
                    value = item.get(side)
                    if value is not None:
                        point = _point(value)
                        if point is None:
                            raise ValueError("not finite")
                        pair.set(side, point)
            except (AttributeError, TypeError, ValueError) as exc:
                raise ValidationError(
                    f"landmark pair {n} in the case is not readable ({exc}); its landmarks were not restored"
                ) from exc
            if not pair.empty:
                out.pairs.append(pair)
        return out

    # --- editing ---------------------------------------------------------------------------------
    def add(self, side: str, point) -> int:
        """Place a point on `side`: it fills the first pair without one there, else starts a new pair.

        Returns the pair's index (0-based; the user sees index + 1). The new point is selected.
        """
        p = _point(point)
        if p is None:
            raise ValidationError("A landmark must be three finite numbers in mm.")
        _side(side)
        index = next((i for i, pr in enumerate(self.pairs) if pr.get(side) is None), len(self.pairs))
        if index == len(self.pairs):
            self.pairs.append(LandmarkPair())
        self.pairs[index].set(side, p)
        self.selected = (side, index)
        self._changed()
        return index

    def move(self, side: str, index: int, point) -> None:
        """Put the point of pair `index` on `side` somewhere else."""
        p = _point(point)
        if p is None or not 0 <= index < len(self.pairs):
            raise ValidationError(f"There is no landmark {index + 1} to move.")
        self.pairs[index].set(side, p)
        self._changed()

    def remove(self, side: str, index: int) -> None:
        """Delete one point; a pair left with no point at all goes, and later pairs move up."""
        if not 0 <= index < len(self.pairs):
            return
        self.pairs[index].set(side, None)
        if self.pairs[index].empty:
            del self.pairs[index]
        self._changed()

    def remove_pair(self, index: int) -> None:
        """Delete both points of pair `index`; later pairs move up one number."""
        if 0 <= index < len(self.pairs):
            del self.pairs[index]
            self._changed()

    def remove_selected(self) -> bool:
        """Delete the selected point (Del key); False when nothing was selected."""
        if self.selected is None:
            return False
        self.remove(*self.selected)
        self.selected = None
        return True

    def clear(self, side: str | None = None) -> None:
        """Delete every point (of one side, or of both)."""
        if side is None:
            self.pairs = []
        else:
            for pr in self.pairs:
                pr.set(side, None)
            self.pairs = [pr for pr in self.pairs if not pr.empty]
        self.selected = None
        self._changed()

    def select(self, side: str | None, index: int | None = None) -> None:
        """Select a point (None: nothing)."""
        if side is None or index is None or not 0 <= index < len(self.pairs):
            self.selected = None
        else:
            self.selected = (_side(side), index) if self.pairs[index].get(side) is not None else None

    # --- reading -----------------------------------------------------------------------------------
    def point(self, side: str, index: int) -> np.ndarray | None:
        """The point of pair `index` on `side` (None when not placed)."""
        if not 0 <= index < len(self.pairs):
            return None
        return self.pairs[index].get(side)

    def placed(self, side: str) -> list[tuple[int, np.ndarray]]:
        """(index, point) of every placed point on `side`."""
        out: list[tuple[int, np.ndarray]] = []
        for i, pr in enumerate(self.pairs):
            point = pr.get(side)
            if point is not None:
                out.append((i, point))
        return out

    def counts(self) -> dict[str, int]:
        """How many points each side has, and how many pairs are complete."""
        return {
            "planned": sum(pr.planned is not None for pr in self.pairs),
            "printed": sum(pr.printed is not None for pr in self.pairs),
            "complete": sum(pr.complete for pr in self.pairs),
        }

    def complete_pairs(self) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """(planned (K, 3), printed (K, 3), pair indices) of the pairs with both points."""
        idx = [i for i, pr in enumerate(self.pairs) if pr.complete]
        a = np.array([self.pairs[i].planned for i in idx], dtype=float).reshape(-1, 3)
        b = np.array([self.pairs[i].printed for i in idx], dtype=float).reshape(-1, 3)
        return a, b, idx

    def check(self) -> tuple[np.ndarray, np.ndarray]:
        """The complete pairs, or a ValidationError that says what is missing (3+ pairs, not on a line)."""
        a, b, idx = self.complete_pairs()
        missing = [
            f"{i + 1} ({'printed' if pr.printed is None else 'planned'})"
            for i, pr in enumerate(self.pairs)
            if not pr.complete
        ]
        if len(idx) < MIN_LANDMARK_PAIRS:
            text = (
                f"{len(idx)} complete landmark pair(s): registering with landmarks needs at least "
                f"{MIN_LANDMARK_PAIRS} (the paper used 10). Click a point on the planned shell, then "
                "the same point on the printed model; or align automatically."
            )
            if missing:
                text += f" Pairs without their second point: {', '.join(missing)}."
            raise ValidationError(text)
        check_landmarks(a, "planned")
        check_landmarks(b, "printed")
        return a, b

    def residuals(self, printed_to_planned: np.ndarray) -> list[float | None]:
        """Per pair: distance in mm between the planned point and the printed one mapped onto the plan."""
        out: list[float | None] = []
        for pr in self.pairs:
            if not pr.complete or pr.printed is None or pr.planned is None:
                out.append(None)
                continue
            moved = apply_matrix(printed_to_planned, pr.printed[None])[0]
            out.append(float(np.linalg.norm(moved - pr.planned)))
        return out

    # --- files -------------------------------------------------------------------------------------
    def to_landmarks(self, side: str) -> tuple[Landmarks, list[int]]:
        """The placed points of `side` as `Landmarks` labelled by pair number, and the pairs left out."""
        pts = self.placed(side)
        skipped = [i for i, pr in enumerate(self.pairs) if pr.get(side) is None]
        labels = [self.pairs[i].label or str(i + 1) for i, _ in pts]
        return Landmarks(np.array([p for _, p in pts]).reshape(-1, 3), labels, side), skipped

    def set_side(self, side: str, landmarks: Landmarks) -> None:
        """Replace the points of `side` with those of a file.

        Pairing: when the other model's points carry the same set of labels (both from files with
        named points), by label; otherwise by order (file point k goes to pair k). Points a Slicer
        file marks as not placed leave a gap in their pair.
        """
        _side(side)
        labels, pts = list(landmarks.labels), np.asarray(landmarks.points, dtype=float).reshape(-1, 3)
        other = [pr.label for pr in self.pairs if pr.label]
        if (
            other
            and len(other) == len(self.pairs)
            and len(set(labels)) == len(labels)
            and set(labels) == set(other)
        ):
            by_label = dict(zip(labels, pts, strict=True))
            for pr in self.pairs:
                pr.set(side, by_label[pr.label])
        else:
            for pr in self.pairs:
                pr.set(side, None)
            for k, (lab, p) in enumerate(zip(labels, pts, strict=True)):
                if k == len(self.pairs):
                    self.pairs.append(LandmarkPair())
                self.pairs[k].set(side, p)
                if not self.pairs[k].label:
                    self.pairs[k].label = lab
            self.pairs = [pr for pr in self.pairs if not pr.empty]
        self.selected = None
        self._changed()

    def import_file(self, side: str, path: str | Path) -> int:
        """Read one model's landmarks (.json, .fcsv, .mrk.json); returns how many points were placed."""
        lm = read_landmarks(path)
        if len(lm) == 0:
            raise ValidationError(f"{Path(path).name} holds no landmark.")
        self.set_side(side, lm)
        return len(self.placed(side))

    def export_file(self, side: str, path: str | Path) -> list[int]:
        """Write one model's landmarks; the format follows the name (.mrk.json, .fcsv, else JSON).

        Returns the pairs left out because they have no point on that model (0-based).
        """
        lm, skipped = self.to_landmarks(side)
        if len(lm) == 0:
            raise ValidationError(f"There is no landmark on the {SIDE_NAMES[side]} to export.")
        write_landmark_file(path, lm)
        return skipped


def write_landmark_file(path: str | Path, landmarks: Landmarks) -> Path:
    """Write landmarks in LPS mm as Slicer .mrk.json, Slicer .fcsv, or plain JSON (by the file name)."""
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".mrk.json"):
        _write_mrk_json(p, landmarks)
    elif name.endswith(".fcsv"):
        _write_fcsv(p, landmarks)
    elif name.endswith(".json"):
        write_landmarks_json(p, landmarks)
    else:
        raise ValidationError(f"{p.name}: landmark files are .json, .mrk.json or .fcsv.")
    return p


def _write_fcsv(path: Path, lm: Landmarks) -> None:
    lines = [
        "# Markups fiducial file version = 4.11",
        "# CoordinateSystem = LPS",
        "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID",
    ]
    for k, (lab, q) in enumerate(zip(lm.labels, lm.points, strict=True)):
        label = str(lab).replace(",", " ")
        lines.append(f"{k + 1},{q[0]:.4f},{q[1]:.4f},{q[2]:.4f},0,0,0,1,1,1,0,{label},,")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_mrk_json(path: Path, lm: Landmarks) -> None:
    points = []
    for k, (lab, q) in enumerate(zip(lm.labels, lm.points, strict=True)):
        ok = bool(np.isfinite(q).all())
        points.append(
            {
                "id": str(k + 1),
                "label": str(lab),
                "position": [float(v) for v in q] if ok else [0.0, 0.0, 0.0],
                "positionStatus": "defined" if ok else "undefined",
            }
        )
    doc = {
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
        "Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [
            {
                "type": "Fiducial",
                "coordinateSystem": "LPS",
                "coordinateUnits": "mm",
                "controlPoints": points,
            }
        ],
    }
    path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
