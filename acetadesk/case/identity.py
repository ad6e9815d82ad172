"""De-identification: labels and folder names that name no patient, and paths that would."""

from __future__ import annotations

import os
import re
from datetime import datetime

from acetadesk.case.manifest import CASE_SUFFIX
from acetadesk.imaging.volume import PatientInfo


def default_label() -> str:
    """A de-identified label: 'Case 2026-12-14 0715'."""
    return "Case " + datetime.now().strftime("%Y-%m-%d %H%M")


def case_folder_name(label: str) -> str:
    """A file-system-safe folder name for a label."""
    safe = re.sub(r"[^A-Za-z0-9._ -]+", "_", label).strip(" .") or "case"
    return safe + CASE_SUFFIX


def identity_tokens(patient: PatientInfo) -> list[str]:
    """Pieces of a patient's name and ID long enough to recognise in a path (case-insensitive)."""
    parts = re.split(r"[\^\s,]+", f"{patient.name} {patient.patient_id}")
    return [p.lower() for p in parts if len(p) >= 3]


def path_reveals_identity(path: str | os.PathLike[str] | None, patient: PatientInfo) -> bool:
    """True when a file path contains part of the patient's name or ID."""
    if not path:
        return False
    text = str(path).lower()
    return any(tok in text for tok in identity_tokens(patient))


def patient_fields(p: PatientInfo) -> dict[str, str]:
    """The patient fields a case keeps when the user asks to keep identity."""
    return {
        "name": p.name,
        "patient_id": p.patient_id,
        "birth_date": p.birth_date,
        "study_date": p.study_date,
    }
