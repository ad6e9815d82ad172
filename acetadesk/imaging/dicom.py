"""DICOM series discovery (headers only) and reading one series into a `Volume` in HU.

Discovery walks a folder recursively, ignores non-DICOM files and directory files (DICOMDIR,
Philips DIRFILE), groups images by SeriesInstanceUID and splits a series whose images differ in size
or orientation. Each series says whether it is a usable volume and, if not, why. Reading sorts the
slices along their normal (never by file name or InstanceNumber), applies RescaleSlope/Intercept
and PixelPaddingValue, decodes compressed transfer syntaxes, and resamples tilted or unevenly spaced
stacks onto a regular grid with a warning.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pydicom
from pydicom.uid import UID

from acetadesk.base.errors import Cancelled, LoadError
from acetadesk.base.files_atomic import TEMP_PREFIX, may_read
from acetadesk.base.progress import Task
from acetadesk.imaging import incomplete
from acetadesk.imaging.dicom_header import SliceHeader, has_preamble, looks_like_dicom, read_header
from acetadesk.imaging.geometry import (
    StackGeometry,
    StackRefusal,
    analyse_stack,
    orientation_difference_deg,
    unit_orientation,
)
from acetadesk.imaging.resample import regular_grid
from acetadesk.imaging.volume import PatientInfo, Volume

log = logging.getLogger(__name__)

AIR_HU = -1000
"""Value given to padding pixels and to voxels outside every slice after resampling."""

SPLIT_ORIENTATION_DEG = 1.0
"""Images of one series whose orientations differ by more than this form separate stacks."""

SECONDARY_CAPTURE_PREFIX = "1.2.840.10008.5.1.4.1.1.7"  # SC and multi-frame SC image storage


@dataclass
class SeriesInfo:
    """One series (or one stack of a split series) found by discovery."""

    uid: str
    modality: str
    description: str
    series_number: int | None
    files: list[Path]
    headers: list[SliceHeader] = field(repr=False)
    rows: int = 0
    columns: int = 0
    pixel_spacing: tuple[float, float] | None = None  # (dx, dy) mm
    slice_step: float | None = None  # median step along the normal, mm
    slice_thickness: float | None = None
    image_type: tuple[str, ...] = ()
    sop_class_uid: str = ""
    transfer_syntax: str = ""
    is_volume: bool = False
    reason: str = ""  # why the series is not a usable volume ("" when it is)
    warnings: list[str] = field(default_factory=list)  # what reading it will warn about
    part: str = ""  # e.g. "stack 2 of 3 (orientation differs)" for a split series
    patient: PatientInfo = field(default_factory=PatientInfo, repr=False)

    @property
    def n_images(self) -> int:
        """Number of image files in the series."""
        return len(self.files)

    @property
    def is_ct_volume(self) -> bool:
        """A usable volume of CT images (values in HU): the only kind chosen without being named."""
        return self.is_volume and self.modality == "CT"

    @property
    def not_ct_reason(self) -> str:
        """Why a readable volume is still not usable as a CT, e.g. 'PT, not a CT'; '' for CT."""
        if not self.is_volume or self.modality == "CT":
            return ""
        return f"{self.modality or 'modality not recorded'}, not a CT"

    @property
    def sop_class_name(self) -> str:
        """Readable SOP class, e.g. 'CT Image Storage'."""
        return UID(self.sop_class_uid).name if self.sop_class_uid else "unknown SOP class"

    def label(self) -> str:
        """How messages name the series: number, description, modality, count (no identity)."""
        number = f"series {self.series_number}" if self.series_number is not None else "series"
        desc = f' "{self.description}"' if self.description else ""
        part = f", {self.part}" if self.part else ""
        uid = f", UID …{self.uid[-12:]}" if self.uid else ", no SeriesInstanceUID"
        return f"{number}{desc} ({self.modality or '?'}, {self.n_images} images{part}{uid})"

    def refusal(self) -> str:
        """The message for refusing this series: which, what is wrong, what to do."""
        return (
            f"Cannot load {self.label()} as a CT volume: {self.reason}. To load another "
            "series, `acetadesk series FOLDER` lists them."
        )


@dataclass
class DicomScan:
    """Everything discovery saw in a folder."""

    series: list[SeriesInfo]
    files_seen: int = 0
    non_dicom: int = 0
    directory_files: int = 0
    unreadable: list[Path] = field(default_factory=list)
    denied: list[Path] = field(default_factory=list)  # files or folders this user may not read


# ---------------------------------------------------------------------------------------------
# discovery


def _walk(folder: Path, recursive: bool, denied: list[Path] | None = None) -> list[Path]:
    """Files under `folder`; folders that cannot be listed go to `denied` (never silently skipped)."""
    denied = denied if denied is not None else []
    if not recursive:
        try:
            return sorted(p for p in folder.iterdir() if p.is_file())
        except PermissionError:
            denied.append(folder)
            return []
    files: list[Path] = []

    def on_error(exc: OSError) -> None:
        if isinstance(exc, PermissionError):
            denied.append(Path(exc.filename) if exc.filename else folder)
        else:  # a path too long or too deep to open, a vanished folder: never silently skipped
            raise LoadError(
                f"Cannot open the folder {exc.filename or folder}: {exc.strerror or exc}. Move the "
                "DICOM files to a shorter path and choose that folder."
            ) from exc

    for root, dirs, names in os.walk(folder, onerror=on_error):
        dirs.sort()
        files.extend(Path(root) / n for n in sorted(names))
    return files


def scan_folder(
    folder: str | os.PathLike[str], task: Task | None = None, recursive: bool = True
) -> DicomScan:
    """Discover the DICOM series in `folder` (and its subfolders), reading headers only."""
    task = task or Task()
    folder = Path(folder)
    denied: list[Path] = []
    paths = _walk(folder, recursive, denied)
    scan = DicomScan(series=[], files_seen=len(paths), denied=denied)
    groups: dict[str, list[SliceHeader]] = {}
    patients: dict[str, PatientInfo] = {}
    for i, path in enumerate(paths):
        if i % 16 == 0:
            task.report("Searching DICOM files", i / max(1, len(paths)))
        if path.name.upper() == "DICOMDIR":
            scan.directory_files += 1
            continue
        if path.name == incomplete.MARKER or path.name.startswith(TEMP_PREFIX):
            continue  # the mark of a series still arriving (checked per series), a file being written
        if not may_read(path):
            scan.denied.append(path)
            continue
        if not looks_like_dicom(path):
            scan.non_dicom += 1
            continue
        try:
            header, patient = read_header(path)
        except Cancelled:
            raise
        except Exception:  # a damaged file must not stop the listing of the others
            scan.unreadable.append(path)
            continue
        if header is None:
            scan.directory_files += 1
            continue
        groups.setdefault(header.series_key, []).append(header)
        patients.setdefault(header.series_key, patient)  # type: ignore[arg-type]
    task.report("Searching DICOM files", 1.0)

    for key, headers in groups.items():
        scan.series.extend(_series_from_headers(headers, patients[key]))
    _refuse_incomplete(scan.series)
    scan.series.sort(
        key=lambda s: (s.series_number if s.series_number is not None else 1 << 30, s.description, s.uid)
    )  # stable: a series' parts in order
    log.info(
        "found %d series in %d files (%d not DICOM, %d unreadable)",
        len(scan.series),
        len(paths),
        scan.non_dicom,
        len(scan.unreadable),
    )
    return scan


def _refuse_incomplete(series: list[SeriesInfo]) -> None:
    """A series with images in a folder marked incomplete (a retrieve that stopped) is refused."""
    marked: dict[Path, bool] = {}
    for s in series:
        folders = {p.parent for p in s.files}
        hit = next((f for f in sorted(folders) if marked.setdefault(f, incomplete.is_marked(f))), None)
        if hit is not None:
            s.is_volume = False
            s.reason = incomplete.reason(hit, sum(1 for p in s.files if p.parent == hit))


def discover_series(folder: str | os.PathLike[str], task: Task | None = None) -> list[SeriesInfo]:
    """The DICOM series under `folder`, searched recursively, in listing order."""
    return scan_folder(folder, task).series


def _dedupe(headers: list[SliceHeader]) -> list[SliceHeader]:
    """Drop second copies of one SOP instance (a folder copied twice into the tree)."""
    seen: set[str] = set()
    kept = []
    for h in headers:
        if h.sop_instance_uid and h.sop_instance_uid in seen:
            continue
        seen.add(h.sop_instance_uid)
        kept.append(h)
    return kept


def _image_problem(h: SliceHeader) -> str:
    """Why this image cannot be a slice of a CT volume, or ''."""
    if h.sop_class_uid.startswith(SECONDARY_CAPTURE_PREFIX):
        return "these are secondary captures (screenshots, dose or summary pages), not a CT volume"
    if "LOCALIZER" in h.image_type:
        return "these are localizer (scout) images, not a CT volume"
    if h.samples_per_pixel != 1:
        return "colour images, not a CT volume"
    if h.orientation is not None:
        try:
            unit_orientation(h.orientation)
        except StackRefusal as exc:
            return f"{exc}: the slices cannot be placed in space; export the series again"
    if h.frames > 1:
        return (
            "multi-frame (enhanced) images are not supported; export the series as classic "
            "single-frame CT images"
        )
    return ""


def _split(headers: list[SliceHeader]) -> list[tuple[list[SliceHeader], str]]:
    """Split by image size and orientation; returns (headers, why split) per stack."""
    stacks: list[list[SliceHeader]] = []
    for h in headers:
        for stack in stacks:
            ref = stack[0]
            if (ref.rows, ref.columns) != (h.rows, h.columns):
                continue
            if (ref.orientation is None) != (h.orientation is None):
                continue
            if ref.orientation is not None and h.orientation is not None:
                try:
                    if orientation_difference_deg(ref.orientation, h.orientation) > SPLIT_ORIENTATION_DEG:
                        continue
                except StackRefusal:
                    continue
            stack.append(h)
            break
        else:
            stacks.append([h])
    if len(stacks) == 1:
        return [(stacks[0], "")]
    sizes = {(s[0].rows, s[0].columns) for s in stacks}
    why = "size or orientation" if len(sizes) > 1 else "orientation"
    stacks.sort(key=len, reverse=True)
    return [
        (s, f"stack {i + 1} of {len(stacks)} ({s[0].columns}x{s[0].rows}; the series mixes image {why}s)")
        for i, s in enumerate(stacks)
    ]


def _series_info(headers: list[SliceHeader], patient: PatientInfo, part: str) -> SeriesInfo:
    h0 = headers[0]
    return SeriesInfo(
        uid=h0.series_uid,
        modality=h0.modality,
        description=h0.description,
        series_number=h0.series_number,
        files=[h.path for h in headers],
        headers=headers,
        rows=h0.rows,
        columns=h0.columns,
        pixel_spacing=h0.pixel_spacing,
        slice_thickness=h0.slice_thickness,
        image_type=h0.image_type,
        sop_class_uid=h0.sop_class_uid,
        transfer_syntax=h0.transfer_syntax,
        part=part,
        patient=patient,
    )


def _series_from_headers(headers: list[SliceHeader], patient: PatientInfo) -> list[SeriesInfo]:
    headers = _dedupe(headers)
    images = [h for h in headers if h.is_image]
    if not images:
        info = _series_info(headers, patient, "")
        sop = info.sop_class_name if info.sop_class_uid else "no SOP class"
        info.reason = f"no images in this series ({sop})"
        return [info]
    # Images that can never be slices (a scout or a screenshot inside a CT series) are listed
    # apart, each kind as one refused entry, so that they do not spoil the slices beside them.
    refused: dict[str, list[SliceHeader]] = {}
    slices = []
    for h in images:
        problem = _image_problem(h)
        if problem:
            refused.setdefault(problem, []).append(h)
        else:
            slices.append(h)
    infos = []
    for stack, part in _split(slices) if slices else []:
        info = _series_info(stack, patient, part)
        try:
            geom = _analyse(stack)
        except StackRefusal as exc:
            info.reason = str(exc)
        else:
            info.is_volume = True
            too_large = _too_large(stack)
            if too_large:
                info.is_volume, info.reason = False, too_large
            info.files = [stack[i].path for i in geom.order]
            info.headers = [stack[i] for i in geom.order]
            info.slice_step = float(np.median(np.diff(geom.offsets_mm)))
            info.warnings = list(geom.warnings)
        infos.append(info)
    for problem, group in refused.items():
        part = f"{len(group)} of {len(images)} images" if len(group) < len(images) else ""
        info = _series_info(group, patient, part)
        info.reason = problem
        infos.append(info)
    return infos


def _too_large(headers: Sequence[SliceHeader]) -> str:
    """Why a stack's declared size cannot be read on this machine now, or ''."""
    from acetadesk.base.memory_budget import budget_bytes, gib
    from acetadesk.imaging.volume_headers import READ_COPIES

    h0 = headers[0]
    per_slice = h0.rows * h0.columns
    needed = per_slice * len(headers) * 2 * READ_COPIES + per_slice * 8 * 2  # int16 stack + one HU slice
    budget = budget_bytes()
    if needed <= budget:
        return ""
    return (
        f"the images declare {h0.columns} x {h0.rows} pixels x {len(headers)} slices, which needs about "
        f"{gib(needed)} of memory to read, but {gib(budget)} is free (if the size is real, export a "
        "smaller region; otherwise the headers are damaged)"
    )


def _analyse(headers: Sequence[SliceHeader]) -> StackGeometry:
    tilts = [h.gantry_tilt for h in headers if h.gantry_tilt]
    return analyse_stack([h.placement() for h in headers], tilts[0] if tilts else None)


# ---------------------------------------------------------------------------------------------
# reading


def _hu_slice(pixels: np.ndarray, header: SliceHeader) -> np.ndarray:
    """Stored values to HU (float64 or int64), padding to air."""
    hu: np.ndarray
    if float(header.slope).is_integer() and float(header.intercept).is_integer():
        hu = pixels.astype(np.int64) * int(header.slope) + int(header.intercept)
    else:
        hu = pixels.astype(np.float64) * header.slope + header.intercept
    if header.padding is not None:
        lo, hi = header.padding
        hu[(pixels >= lo) & (pixels <= hi)] = AIR_HU
    return hu


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """A library's (often multi-line) error text as one line of at most `limit` characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _read_pixels(header: SliceHeader, info: SeriesInfo) -> np.ndarray:
    try:
        ds = pydicom.dcmread(header.path, force=not has_preamble(header.path))
        pixels = ds.pixel_array
    except PermissionError as exc:
        from acetadesk.base.files_atomic import permission_message

        raise LoadError(permission_message(header.path)) from exc
    except MemoryError as exc:
        raise LoadError(
            f"The pixels of {header.path.name} in {info.label()} do not fit the memory free now "
            f"({header.columns} x {header.rows} declared); export a smaller region."
        ) from exc
    except Exception as exc:
        name = header.path.name
        ts = UID(header.transfer_syntax).name if header.transfer_syntax else "unknown"
        raise LoadError(
            f"Cannot read the pixels of {name} in {info.label()}: {type(exc).__name__}: {_one_line(exc)} "
            f"(transfer syntax: {ts}). The file may be truncated or damaged, or its compression "
            "needs a decoder that is not installed (pylibjpeg-openjpeg, pylibjpeg-libjpeg)."
        ) from exc
    if pixels.shape != (header.rows, header.columns):
        raise LoadError(
            f"{header.path.name} in {info.label()} holds pixels of shape "
            f"{pixels.shape}, not {header.rows}x{header.columns}: the file is damaged."
        )
    return pixels


def read_series(info: SeriesInfo, task: Task | None = None) -> Volume:
    """Read a discovered series into a Volume in HU, sorted along the normal, on a regular grid."""
    task = task or Task()
    if not info.is_volume:
        raise LoadError(info.refusal())
    try:
        geom = _analyse(info.headers)
    except StackRefusal as exc:
        raise LoadError(f"Cannot load {info.label()} as a CT volume: {exc}.") from exc
    from acetadesk.imaging.volume_headers import check_spacing

    check_spacing((*geom.pixel_spacing, geom.step_mm), info.label())  # the rule of every format
    headers = [info.headers[i] for i in geom.order]
    n = len(headers)
    stack = np.empty((n, info.rows, info.columns), dtype=np.int16)
    for s, header in enumerate(headers):
        task.report("Reading slices", s / n)
        hu = _hu_slice(_read_pixels(header, info), header)
        if stack.dtype == np.int16 and (hu.dtype.kind == "f" or hu.min() < -32768 or hu.max() > 32767):
            stack = stack.astype(np.float32)
        stack[s] = hu
    task.report("Reading slices", 1.0)

    warnings = list(geom.warnings)
    if info.modality != "CT":
        warnings.append(f"modality is {info.modality or 'unknown'}, not CT: values are not HU")
    if geom.regular:
        x0, y0, z0 = (float(v) for v in geom.first_position)
        array, origin = stack, (x0, y0, z0)
        spacing = (geom.pixel_spacing[0], geom.pixel_spacing[1], geom.step_mm)
    else:
        array, origin, spacing = regular_grid(stack, geom, AIR_HU, task)
    for text in warnings:
        log.warning("%s: %s", info.label(), text)
    patient = info.patient
    return Volume(
        array,
        spacing,
        origin,
        geom.direction,
        patient=patient,
        warnings=warnings,
        source=f"DICOM {info.label()} in {headers[0].path.parent}",
    )
