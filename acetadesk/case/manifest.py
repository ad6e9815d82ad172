"""The case manifest (`case.json`): CT reference, record of steps, all but the voxels and meshes."""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import CaseError
from acetadesk.imaging.volume import Volume

CASE_SUFFIX = ".acetacase"
MANIFEST = "case.json"
SEGMENTATION = "segmentation.npz"
FRAGMENTS = "fragments.nii.gz"
"""The fracture fragments' labels (uint8 on the CT grid; their table is `Case.fragments`)."""
REDUCTION = "reduction.npz"
"""The Reduce step's fragments' motions and surfaces, the template (`reduction/saved.py`); the
nudges, the side and the template's source are `Case.reduction`."""
EMBEDDED_CT = "ct.nrrd"
SCHEMA = 1
GEOMETRY_TOL_MM = 1e-3


def now_iso() -> str:
    """Local time, seconds precision, ISO 8601 with offset."""
    return datetime.now().astimezone().isoformat(timespec="seconds")


@dataclass
class CtReference:
    """Where the case's CT is and the grid it must have when reopened."""

    path: str | None
    series_uid: str | None
    shape_kji: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    direction: list[float]
    embedded: str | None = None  # file name of a de-identified copy inside the case

    @classmethod
    def of(cls, volume: Volume, path: str | os.PathLike[str] | None, series_uid: str | None) -> CtReference:
        """The reference of a loaded CT."""
        return cls(
            path=str(Path(path).expanduser().resolve()) if path else None,
            series_uid=series_uid,
            shape_kji=tuple(int(n) for n in volume.array.shape),  # type: ignore[arg-type]
            spacing=tuple(volume.spacing),  # type: ignore[arg-type]
            origin=tuple(volume.origin),  # type: ignore[arg-type]
            direction=[float(v) for v in np.asarray(volume.direction).ravel()],
        )

    def matches(self, volume: Volume) -> bool:
        """True when `volume` lies on this reference's grid."""
        return (
            tuple(volume.array.shape) == tuple(self.shape_kji)
            and np.allclose(volume.spacing, self.spacing, atol=GEOMETRY_TOL_MM)
            and np.allclose(volume.origin, self.origin, atol=GEOMETRY_TOL_MM)
            and np.allclose(np.ravel(volume.direction), self.direction, atol=1e-5)
        )


@dataclass
class StepRecord:
    """One thing done to the case: which step, with which parameters, how long it took."""

    step: str
    started: str
    duration_s: float
    parameters: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] = field(default_factory=dict)


@dataclass
class Case:
    """Everything about a case except the voxels and the meshes (those live in files beside it)."""

    label: str
    case_id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    created: str = field(default_factory=now_iso)
    modified: str = field(default_factory=now_iso)
    ct: CtReference | None = None
    threshold: dict[str, Any] = field(default_factory=dict)
    filter_parameters: dict[str, Any] = field(default_factory=dict)
    filter_report: dict[str, Any] = field(default_factory=dict)
    models: dict[str, dict[str, Any]] = field(default_factory=dict)
    estimates: dict[str, dict[str, Any]] = field(default_factory=dict)
    jobs: list[dict[str, Any]] = field(default_factory=list)
    record: list[StepRecord] = field(default_factory=list)
    history: list[str] = field(default_factory=list)
    fragments: dict[str, Any] = field(default_factory=dict)
    """The fragment table (names, colours, seeds, volumes; `segmentation.fragments`) and whether
    the labels were made from the saved segmentation ('stale')."""
    reduction: dict[str, Any] = field(default_factory=dict)
    """The Reduce step: side, threshold, template source, per fragment the report's transform (with
    the user's nudge), translation, rotation, residuals; the nudges; whether it is stale."""
    ui_state: dict[str, Any] = field(default_factory=dict)
    # the Validate step: landmark pairs, the printed model (path only when it names no patient),
    # tolerance, ICP refinement, the last result's numbers
    validation: dict[str, Any] = field(default_factory=dict)
    target_time: str | None = None  # when the model is needed (ISO), e.g. the next morning's surgery
    notes: str = ""
    patient: dict[str, str] | None = None  # only when the user asked to keep identity in the case

    def record_step(
        self, step: str, started: float, parameters: dict | None = None, result: dict | None = None
    ) -> StepRecord:
        """Append what was done; `started` is a `time.time()` taken when the step began."""
        rec = StepRecord(
            step,
            datetime.fromtimestamp(started).astimezone().isoformat(timespec="seconds"),
            round(time.time() - started, 3),
            jsonable(parameters or {}),
            jsonable(result or {}),
        )
        self.record.append(rec)
        return rec

    def total_time_s(self, steps: Iterable[str] | None = None) -> float:
        """Seconds spent in the recorded steps (all, or only those named)."""
        wanted = set(steps) if steps is not None else None
        return sum(r.duration_s for r in self.record if wanted is None or r.step in wanted)

    def to_json(self) -> dict[str, Any]:
        """The manifest's content."""
        data = asdict(self)
        data["schema"] = SCHEMA
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Case:
        """A case from its manifest (unknown keys from newer versions are ignored)."""
        if int(data.get("schema", 0)) > SCHEMA:
            raise CaseError("this case was saved by a newer AcetaDesk; update the program to open it")
        ct = data.get("ct")
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        known["ct"] = (
            CtReference(
                **{
                    **ct,
                    "shape_kji": tuple(ct["shape_kji"]),
                    "spacing": tuple(ct["spacing"]),
                    "origin": tuple(ct["origin"]),
                }
            )
            if ct
            else None
        )
        known["record"] = [StepRecord(**r) for r in data.get("record", [])]
        return cls(**known)


def jsonable(value: Any) -> Any:
    """Plain JSON types (numpy scalars and arrays, tuples and paths converted)."""
    return json.loads(json.dumps(value, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    raise TypeError(f"cannot store {type(value).__name__} in a case")
