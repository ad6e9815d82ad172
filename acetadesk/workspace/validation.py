"""The Validate step's state, without Qt: landmark pairs, the printed model, tolerance, ICP, the last result.

The Validate tab mirrors a `ValidationState` (its widgets write their values here as the user
changes them); the workspace saves it with the case (`to_json`) and restores it (`from_json`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from acetadesk.validation.landmark_set import LandmarkSet

DEFAULT_TOLERANCE_MM = 1.0


@dataclass
class ValidationState:
    """What the case keeps of its validation."""

    landmarks: LandmarkSet = field(default_factory=LandmarkSet)
    printed_path: str | None = None  # the printed model's CT or scan, as the user chose it
    tolerance_mm: float = DEFAULT_TOLERANCE_MM
    refine: bool = True  # refine the landmark registration with ICP
    last_result: dict[str, Any] | None = None  # the summary of the last validation

    def to_json(self, patient: Any = None) -> dict[str, Any]:
        """The case's `validation` entry; a printed path that names `patient` is left out."""
        from acetadesk.case import path_reveals_identity

        path = self.printed_path or None
        if path and patient is not None and path_reveals_identity(path, patient):
            path = None  # the user picks it again rather than the case naming the patient
        return {
            "landmarks": self.landmarks.to_json(),
            "printed_path": path,
            "tolerance_mm": float(self.tolerance_mm),
            "refine": bool(self.refine),
            "last_result": self.last_result,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> ValidationState:
        """The state a case saved (damaged landmarks raise the landmark set's own error)."""
        data = data or {}
        return cls(
            landmarks=LandmarkSet.from_json(data.get("landmarks")),
            printed_path=data.get("printed_path") or None,
            tolerance_mm=float(data.get("tolerance_mm", DEFAULT_TOLERANCE_MM)),
            refine=bool(data.get("refine", True)),
            last_result=data.get("last_result") or None,
        )
