"""One entry point for opening a CT: a DICOM folder, one DICOM file, or a NIfTI/NRRD/MHA file."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from acetadesk.base.errors import LoadError
from acetadesk.base.files_atomic import may_read, permission_message
from acetadesk.base.progress import Task
from acetadesk.imaging.dicom import DicomScan, SeriesInfo, read_series, scan_folder
from acetadesk.imaging.dicom_header import read_header
from acetadesk.imaging.files import read_volume_file, volume_suffix
from acetadesk.imaging.volume import Volume

log = logging.getLogger(__name__)


def describe_series(series: list[SeriesInfo]) -> str:
    """One line per series: index, modality, description, images and why it is refused."""
    lines = []
    for i, s in enumerate(series):
        state = "usable" if s.is_ct_volume else f"refused: {s.reason or s.not_ct_reason}"
        desc = f' "{s.description}"' if s.description else ""
        lines.append(f"[{i}] {s.modality or '?'}{desc}, {s.n_images} images: {state}")
    return "; ".join(lines)


def choose_series(
    series: list[SeriesInfo], series_uid: str | None = None, where: str = "the folder"
) -> SeriesInfo:
    """The series to load: the one named by UID or listing index, else the CT volume with most
    slices. Raises LoadError naming what was found when none fits."""
    if series_uid is not None:
        wanted = str(series_uid).strip()
        matches = [s for s in series if s.uid and s.uid == wanted]
        if not matches and wanted.isdigit() and int(wanted) < len(series):
            matches = [series[int(wanted)]]
        if not matches:
            raise LoadError(
                f"No series {wanted!r} (UID or index) in {where}. Found: {describe_series(series)}."
            )
        usable = [s for s in matches if s.is_volume]
        if not usable:
            raise LoadError(matches[0].refusal())
        return max(usable, key=lambda s: s.n_images)
    candidates = [s for s in series if s.is_ct_volume]
    if not candidates and len(series) == 1 and not series[0].is_volume:
        raise LoadError(series[0].refusal())
    if not candidates:
        raise LoadError(
            f"No usable CT series in {where}. Found: {describe_series(series)}. "
            "Choose a folder holding an axial CT series, or a NIfTI/NRRD/MHA file."
        )
    return max(candidates, key=lambda s: s.n_images)  # first of the largest on a tie


def _no_dicom_message(folder: Path, scan: DicomScan) -> str:
    if scan.files_seen == 0:
        return (
            f"The folder {folder} is empty. Choose the folder holding the CT's DICOM files, "
            "or a NIfTI/NRRD/MHA file."
        )
    broken = (
        f", {len(scan.unreadable)} damaged DICOM files (e.g. {scan.unreadable[0].name})"
        if scan.unreadable
        else ""
    )
    return (
        f"No DICOM images in {folder} ({scan.files_seen} files: {scan.non_dicom} not DICOM, "
        f"{scan.directory_files} directory files{broken}). Choose the folder holding the CT's "
        "DICOM files, or a NIfTI/NRRD/MHA file."
    )


def load_dicom_folder(
    folder: Path, series_uid: str | None = None, task: Task | None = None, only_file: Path | None = None
) -> Volume:
    """Discover the series in `folder` and read the chosen one."""
    scan = scan_folder(folder, task, recursive=only_file is None)
    if scan.denied:
        more = f" (and {len(scan.denied) - 1} more)" if len(scan.denied) > 1 else ""
        raise LoadError(permission_message(scan.denied[0]) + more)
    if not scan.series:
        raise LoadError(_no_dicom_message(folder, scan))
    damaged = ""
    if scan.unreadable:
        names = ", ".join(p.name for p in scan.unreadable[:5])
        more = ", ..." if len(scan.unreadable) > 5 else ""
        damaged = f"{len(scan.unreadable)} damaged DICOM files were skipped ({names}{more})"
    mine = [s for s in scan.series if only_file in s.files] if only_file is not None else []
    try:
        if mine and series_uid is None:  # the user pointed at one file: its series, any modality
            usable = [s for s in mine if s.is_volume]
            if not usable:
                raise LoadError(mine[0].refusal())
            info = usable[0]
        else:
            info = choose_series(scan.series, series_uid, str(folder))
    except LoadError as exc:
        raise LoadError(f"{exc} {damaged}." if damaged else str(exc)) from None
    others = [s for s in scan.series if s is not info and s.is_ct_volume]
    volume = read_series(info, task)
    if damaged:
        volume.warnings.append(damaged)
    if others and series_uid is None and not mine:
        volume.warnings.append(
            f"{len(others) + 1} usable CT series in the folder; loaded "
            f"{info.label()}, the one with most slices. Name another series "
            "to load it instead."
        )
    log.info("loaded %s: %s voxels", info.label(), "x".join(map(str, volume.shape_ijk)))
    return volume


def _is_dicom_file(path: Path) -> bool:
    try:
        header, _ = read_header(path)
    except Exception:
        return False
    return header is not None


def load_ct(path: str | os.PathLike[str], series_uid: str | None = None, task: Task | None = None) -> Volume:
    """Open a CT from a DICOM folder (searched recursively), a DICOM file or a volume file."""
    path = Path(path).expanduser()
    try:
        path.stat()
    except PermissionError as exc:
        raise LoadError(permission_message(path)) from exc
    except OSError:
        pass
    if not path.exists():
        raise LoadError(f"No such file or folder: {path}. Check the path.")
    if not may_read(path):
        raise LoadError(permission_message(path))
    if path.is_dir():
        return load_dicom_folder(path, series_uid, task)
    if volume_suffix(path):
        return read_volume_file(path, hu=True)
    if _is_dicom_file(path):  # one file of a series: load its series from its folder
        return load_dicom_folder(path.parent, series_uid, task, only_file=path)
    raise LoadError(
        f"{path.name} is neither a DICOM file nor a NIfTI/NRRD/MHA volume (.nii, "
        ".nii.gz, .nrrd, .nhdr, .mha, .mhd); choose a DICOM folder or one of those "
        "files."
    )
