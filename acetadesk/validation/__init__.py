"""Validation of printed models: register the print (CT or scan) to the plan, measure, report.

The entry points, for the CLI and the desktop Validate tab alike (no Qt anywhere here):
`validate(planned, printed, landmarks=..., settings=..., task=...) -> ValidationResult`,
`load_printed(path)`, `read_landmarks(path)`, `write_report(result, folder)`, `write_cohort(...)`.
"""

from acetadesk.validation.geometry import TriangleMesh, load_mesh
from acetadesk.validation.landmarks import Landmarks, read_landmarks, write_landmarks_json
from acetadesk.validation.pipeline import (
    PLA_PRINT_BAND,
    HounsfieldBand,
    ValidationResult,
    ValidationSettings,
    load_printed,
    validate,
)

__all__ = [
    "PLA_PRINT_BAND",
    "HounsfieldBand",
    "Landmarks",
    "TriangleMesh",
    "ValidationResult",
    "ValidationSettings",
    "load_mesh",
    "load_printed",
    "read_landmarks",
    "validate",
    "write_landmarks_json",
]
