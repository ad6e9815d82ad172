"""Where received and retrieved series live, what is there, and deleting a patient's images.

By default `<user data>/pacs/<SeriesInstanceUID>/`, folder mode 0700, files 0600: the listener
writes there, and the window retrieves there (so a C-MOVE answered into a running listener lands
in the same folder). Listing reads one header per series (its patient for the screen only).
`delete_patient` removes every series of one patient when the case is done.
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import pydicom

from acetadesk.base.errors import PacsError
from acetadesk.imaging import incomplete
from acetadesk.imaging.volume import PatientInfo
from acetadesk.pacs.store import private_folder, valid_uid

log = logging.getLogger(__name__)

CACHE_FOLDER = "pacs"
_HEADER_TAGS = [
    "PatientName",
    "PatientID",
    "PatientBirthDate",
    "StudyDate",
    "StudyDescription",
    "StudyInstanceUID",
    "SeriesInstanceUID",
    "SeriesDescription",
    "SeriesNumber",
    "Modality",
    "AccessionNumber",
]


def cache_root() -> Path:
    """The folder of received and retrieved series (made owner-only)."""
    from acetadesk.base.paths import user_data_dir

    return private_folder(user_data_dir() / CACHE_FOLDER)


def series_folder(root: Path, series_uid: str) -> Path:
    """The folder of one series under `root` (not created)."""
    if not valid_uid(series_uid):
        raise PacsError(f"{series_uid!r} is not a series UID.")
    return Path(root) / series_uid


@dataclass(repr=False)
class CachedSeries:
    """One series folder under the cache root."""

    folder: Path
    series_uid: str
    images: int
    complete: bool
    modality: str = ""
    description: str = ""
    series_number: int | None = None
    study_uid: str = ""
    study_description: str = ""
    accession: str = ""
    modified: float = 0.0
    patient: PatientInfo = field(default_factory=PatientInfo)

    def __repr__(self) -> str:
        return f"CachedSeries(…{self.series_uid[-12:]}, {self.images} images, complete={self.complete})"

    @property
    def patient_key(self) -> tuple[str, str]:
        """(patient ID, name): what `delete_patient` matches."""
        return (self.patient.patient_id, self.patient.name)

    def when(self) -> str:
        """When its last image arrived, 'YYYY-MM-DD HH:MM'."""
        return time.strftime("%Y-%m-%d %H:%M", time.localtime(self.modified))


def _header(path: Path) -> pydicom.Dataset | None:
    try:
        return pydicom.dcmread(path, stop_before_pixels=True, specific_tags=_HEADER_TAGS)
    except Exception:
        return None


def read_series_folder(folder: Path) -> CachedSeries | None:
    """What one series folder holds, or None when it holds no image."""
    try:
        files = sorted(p for p in folder.iterdir() if p.suffix == ".dcm" and p.is_file())
    except OSError:
        return None
    if not files:
        return None
    ds = next((h for h in (_header(p) for p in files[:3]) if h is not None), None)
    modified = max(p.stat().st_mtime for p in files[-3:])
    info = CachedSeries(folder, folder.name, len(files), not incomplete.is_marked(folder), modified=modified)
    if ds is not None:
        info.series_uid = str(ds.get("SeriesInstanceUID", folder.name))
        info.modality = str(ds.get("Modality", ""))
        info.description = str(ds.get("SeriesDescription", ""))
        try:
            info.series_number = int(ds.get("SeriesNumber", ""))
        except (TypeError, ValueError):
            info.series_number = None
        info.study_uid = str(ds.get("StudyInstanceUID", ""))
        info.study_description = str(ds.get("StudyDescription", ""))
        info.accession = str(ds.get("AccessionNumber", ""))
        info.patient = PatientInfo(
            name=str(ds.get("PatientName", "")),
            patient_id=str(ds.get("PatientID", "")),
            birth_date=str(ds.get("PatientBirthDate", "")),
            study_date=str(ds.get("StudyDate", "")),
            study_description=info.study_description,
            series_description=info.description,
            modality=info.modality,
        )
    return info


def list_series(root: Path | None = None) -> list[CachedSeries]:
    """Every series under `root` (default: the cache), newest first."""
    root = Path(root) if root is not None else cache_root()
    try:
        folders = [p for p in root.iterdir() if p.is_dir() and not p.is_symlink()]
    except OSError:
        return []
    found = [s for s in (read_series_folder(f) for f in folders) if s is not None]
    return sorted(found, key=lambda s: s.modified, reverse=True)


def _inside(root: Path, folder: Path) -> bool:
    try:
        return folder.resolve().parent == root.resolve() and not folder.is_symlink()
    except OSError:
        return False


def delete_series(root: Path, folder: Path) -> int:
    """Remove one series folder under `root`; the number of files removed."""
    root, folder = Path(root), Path(folder)
    if not _inside(root, folder):
        raise PacsError(f"{folder} is not a series folder of {root}; nothing was deleted.")
    count = sum(1 for _ in folder.iterdir())
    shutil.rmtree(folder)
    return count


def delete_patient(root: Path | None, patient_id: str, patient_name: str | None = None) -> tuple[int, int]:
    """Delete every series of the patient with this ID (and name, when given) under `root`.

    Returns (series, files) removed. Matching is exact: a patient with no ID is matched by name.
    """
    root = Path(root) if root is not None else cache_root()
    if not patient_id and not patient_name:
        raise PacsError("Say whose images to delete: give the patient ID.")
    series = files = 0
    for s in list_series(root):
        pid, name = s.patient_key
        if pid != patient_id or (patient_name is not None and name != patient_name):
            continue
        files += delete_series(root, s.folder)
        series += 1
    log.info("deleted %d received series (%d files) of one patient", series, files)
    return series, files
