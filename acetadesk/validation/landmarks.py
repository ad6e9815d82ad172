"""Landmark files: JSON lists of points, 3D Slicer's .fcsv and .mrk.json; all returned in LPS mm.

Slicer keeps RAS internally and writes either RAS or LPS into its files (LPS by default since 4.11);
RAS points are converted to LPS by negating x and y. Points a Slicer file marks as not placed
("undefined"/"missing") stay in the list as NaN so that pairing by position keeps its order.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acetadesk.base.errors import ValidationError

_RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])
_UNITS_TO_MM = {"mm": 1.0, "um": 1e-3, "cm": 10.0, "m": 1000.0}


@dataclass
class Landmarks:
    """Points in LPS mm with their labels, as read from one file."""

    points: np.ndarray
    labels: list[str] = field(default_factory=list)
    source: str = ""

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=float).reshape(-1, 3)
        if not self.labels:
            self.labels = [str(i + 1) for i in range(len(self.points))]

    def __len__(self) -> int:
        return len(self.points)


def _system(value: object, where: str) -> str:
    """Slicer's coordinate system field: 'RAS'/'LPS', or the legacy 0 (RAS) / 1 (LPS)."""
    s = str(value).strip().upper()
    if s in ("RAS", "0"):
        return "RAS"
    if s in ("LPS", "1"):
        return "LPS"
    raise ValidationError(
        f"{where}: coordinate system {value!r} is not RAS or LPS; save it from Slicer again."
    )


def _to_lps(points: np.ndarray, system: str) -> np.ndarray:
    return points * _RAS_TO_LPS if system == "RAS" else points


def read_fcsv(path: Path) -> Landmarks:
    """A Slicer Markups fiducial CSV; files without a CoordinateSystem line are RAS (Slicer < 4.11)."""
    system, columns = "RAS", ["id", "x", "y", "z"]
    pts, labels = [], []
    for line in path.read_text(encoding="utf-8-sig").splitlines():
        if line.startswith("#"):
            key, _, value = line[1:].partition("=")
            key = key.strip().lower()
            if key == "coordinatesystem":
                system = _system(value, path.name)
            elif key == "columns":
                columns = [c.strip().lower() for c in value.split(",")]
            continue
        if not line.strip():
            continue
        row = next(csv.reader([line]))
        try:
            xyz = [float(row[columns.index(c)]) for c in ("x", "y", "z")]
        except (ValueError, IndexError) as exc:
            raise ValidationError(f"{path.name}: cannot read a point from line {line!r}.") from exc
        pts.append(xyz)
        li = columns.index("label") if "label" in columns else -1
        labels.append(row[li] if 0 <= li < len(row) and row[li] else str(len(pts)))
    return Landmarks(_to_lps(np.array(pts, dtype=float).reshape(-1, 3), system), labels, str(path))


def _read_slicer_json(doc: dict, path: Path) -> Landmarks:
    pts, labels = [], []
    for markup in doc.get("markups", []):
        system = _system(markup.get("coordinateSystem", "LPS"), path.name)
        units = str(markup.get("coordinateUnits", "mm")).lower()
        if units not in _UNITS_TO_MM:
            raise ValidationError(f"{path.name}: unknown coordinate units {units!r}; use mm.")
        for cp in markup.get("controlPoints", []):
            status = str(cp.get("positionStatus", "defined")).lower()
            pos = cp.get("position")
            if status in ("undefined", "missing") or pos is None:
                xyz = np.full(3, np.nan)
            else:
                xyz = _to_lps(np.asarray(pos, dtype=float) * _UNITS_TO_MM[units], system)
            pts.append(xyz)
            labels.append(str(cp.get("label") or cp.get("id") or len(pts)))
    if not pts:
        raise ValidationError(f"{path.name}: the markups file holds no control points.")
    return Landmarks(np.array(pts), labels, str(path))


def _read_plain_json(doc: object, path: Path) -> Landmarks:
    system = "LPS"
    items = doc
    if isinstance(doc, dict):
        system = _system(doc.get("coordinate_system", "LPS"), path.name)
        items = doc.get("points")
    if not isinstance(items, list):
        raise ValidationError(
            f"{path.name}: expected a list of [x, y, z] points in mm (or "
            '{"points": [...], "coordinate_system": "LPS"}).'
        )
    pts, labels = [], []
    for i, item in enumerate(items):
        pos, label = item, str(i + 1)
        if isinstance(item, dict):
            pos, label = item.get("position"), str(item.get("label", i + 1))
        try:
            xyz = np.asarray(pos, dtype=float).reshape(3)
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"{path.name}: point {i + 1} is not three numbers in mm.") from exc
        pts.append(xyz)
        labels.append(label)
    return Landmarks(_to_lps(np.array(pts).reshape(-1, 3), system), labels, str(path))


def read_landmarks(path: str | Path) -> Landmarks:
    """Read landmarks from .fcsv, .mrk.json or a plain .json list; points come back in LPS mm."""
    p = Path(path)
    if not p.is_file():
        raise ValidationError(f"No landmark file at {p}; check the path.")
    if p.suffix.lower() == ".fcsv":
        return read_fcsv(p)
    if p.suffix.lower() != ".json":
        raise ValidationError(f"{p.name}: landmark files must be .json, .mrk.json or .fcsv.")
    try:
        doc = json.loads(p.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as exc:
        raise ValidationError(f"{p.name} is not valid JSON ({exc.msg}, line {exc.lineno}).") from exc
    if isinstance(doc, dict) and "markups" in doc:
        return _read_slicer_json(doc, p)
    return _read_plain_json(doc, p)


def write_landmarks_json(path: str | Path, landmarks: Landmarks) -> None:
    """Write landmarks as a plain JSON file (LPS mm) that `read_landmarks` reads back."""
    doc = {
        "coordinate_system": "LPS",
        "points": [
            {"label": lab, "position": [float(v) for v in p]}
            for lab, p in zip(landmarks.labels, landmarks.points, strict=True)
        ],
    }
    Path(path).write_text(json.dumps(doc, indent=1), encoding="utf-8")


def pair_landmarks(planned: Landmarks, printed: Landmarks) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Matched (planned, printed) point arrays: by label when both label sets agree, else by order.

    Pairs where either point was not placed are dropped.
    """
    a, b = planned, printed
    if len(set(a.labels)) == len(a) and set(a.labels) == set(b.labels) and len(b) == len(a):
        order = [b.labels.index(lab) for lab in a.labels]
        pb, labels = b.points[order], list(a.labels)
    elif len(a) == len(b):
        pb, labels = b.points, list(a.labels)
    else:
        raise ValidationError(
            f"The planned model has {len(a)} landmarks and the printed one {len(b)}: place them in "
            "pairs, in the same order (or with the same labels) on both models."
        )
    ok = np.isfinite(a.points).all(axis=1) & np.isfinite(pb).all(axis=1)
    return a.points[ok], pb[ok], [lab for lab, k in zip(labels, ok, strict=True) if k]
