"""The header facts of one DICOM file, read without its pixels; no patient identity in them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pydicom
from pydicom.uid import UID

from acetadesk.imaging.geometry import SlicePlacement
from acetadesk.imaging.volume import PatientInfo

DIRECTORY_SOP_CLASS = "1.2.840.10008.1.3.10"  # DICOMDIR and Philips DIRFILE


@dataclass(frozen=True)
class SliceHeader:
    """The header facts of one DICOM image file (no patient identity)."""

    path: Path
    series_key: str
    series_uid: str
    sop_instance_uid: str
    sop_class_uid: str
    transfer_syntax: str
    modality: str
    description: str
    series_number: int | None
    instance_number: int | None
    image_type: tuple[str, ...]
    rows: int
    columns: int
    samples_per_pixel: int
    frames: int
    position: np.ndarray | None
    orientation: np.ndarray | None
    pixel_spacing: tuple[float, float] | None  # (dx between columns, dy between rows)
    slice_thickness: float | None
    gantry_tilt: float | None
    slope: float
    intercept: float
    padding: tuple[float, float] | None  # PixelPaddingValue .. PixelPaddingRangeLimit (stored)

    @property
    def is_image(self) -> bool:
        """True when the file holds pixels (Rows and Columns set)."""
        return self.rows > 0 and self.columns > 0

    def placement(self) -> SlicePlacement:
        """The slice geometry for `analyse_stack`."""
        return SlicePlacement(
            self.position, self.orientation, self.pixel_spacing, self.rows, self.columns, self.instance_number
        )


def _float_list(value: object, n: int) -> np.ndarray | None:
    try:
        arr = np.array([float(v) for v in value], dtype=np.float64)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return None
    return arr if arr.shape == (n,) and np.all(np.isfinite(arr)) else None


def _opt_float(value: object) -> float | None:
    try:
        return float(value) if value not in (None, "") else None  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def _opt_int(value: object) -> int | None:
    try:
        return int(value) if value not in (None, "") else None  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return None


def looks_like_dicom(path: Path) -> bool:
    """Preamble + 'DICM', or (for files without preamble) a first tag in group 0x0002/0x0008."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    if len(head) >= 132 and head[128:132] == b"DICM":
        return True
    return len(head) >= 8 and head[:2] in (b"\x02\x00", b"\x08\x00")  # little endian group


def header_from_dataset(ds: pydicom.Dataset, path: Path) -> SliceHeader | None:
    """The header facts of a dataset; None for directory files and non-image objects."""
    meta = getattr(ds, "file_meta", None)
    meta_sop = str(meta.get("MediaStorageSOPClassUID", "")) if meta is not None else ""
    if meta_sop == DIRECTORY_SOP_CLASS or "DirectoryRecordSequence" in ds:
        return None
    sop = str(ds.get("SOPClassUID", "") or meta_sop)
    series_uid = str(ds.get("SeriesInstanceUID", "") or "")
    rows, columns = _opt_int(ds.get("Rows")) or 0, _opt_int(ds.get("Columns")) or 0
    if not series_uid and not rows and not sop:
        return None
    description = str(ds.get("SeriesDescription", "") or "").strip()
    series_number = _opt_int(ds.get("SeriesNumber"))
    if series_uid:
        key = series_uid
    else:  # some exports blank the UIDs: fall back on what else names a series
        key = "|".join(
            [
                "no-uid",
                str(path.parent),
                str(series_number),
                description,
                str(ds.get("FrameOfReferenceUID", "")),
            ]
        )
    ps = _float_list(ds.get("PixelSpacing"), 2)
    padding = None
    if "PixelPaddingValue" in ds and ds.PixelPaddingValue is not None:
        ppv = float(ds.PixelPaddingValue)
        limit = _opt_float(ds.get("PixelPaddingRangeLimit"))
        padding = (min(ppv, limit), max(ppv, limit)) if limit is not None else (ppv, ppv)
    slope = _opt_float(ds.get("RescaleSlope"))
    intercept = _opt_float(ds.get("RescaleIntercept"))
    return SliceHeader(
        path=path,
        series_key=key,
        series_uid=series_uid,
        sop_instance_uid=str(ds.get("SOPInstanceUID", "") or ""),
        sop_class_uid=sop,
        transfer_syntax=str(meta.get("TransferSyntaxUID", "")) if meta is not None else "",
        modality=str(ds.get("Modality", "") or "").upper(),
        description=description,
        series_number=series_number,
        instance_number=_opt_int(ds.get("InstanceNumber")),
        image_type=tuple(str(v).upper() for v in (ds.get("ImageType") or ())),
        rows=rows,
        columns=columns,
        samples_per_pixel=_opt_int(ds.get("SamplesPerPixel")) or 1,
        frames=_opt_int(ds.get("NumberOfFrames")) or 1,
        position=_float_list(ds.get("ImagePositionPatient"), 3),
        orientation=_float_list(ds.get("ImageOrientationPatient"), 6),
        pixel_spacing=(float(ps[1]), float(ps[0])) if ps is not None else None,
        slice_thickness=_opt_float(ds.get("SliceThickness")),
        gantry_tilt=_opt_float(ds.get("GantryDetectorTilt")),
        slope=slope if slope not in (None, 0.0) else 1.0,
        intercept=intercept if intercept is not None else 0.0,
        padding=padding,
    )


def patient_from_dataset(ds: pydicom.Dataset) -> PatientInfo:
    """Who the scan belongs to, for display only."""
    return PatientInfo(
        name=str(ds.get("PatientName", "") or ""),
        patient_id=str(ds.get("PatientID", "") or ""),
        birth_date=str(ds.get("PatientBirthDate", "") or ""),
        study_date=str(ds.get("StudyDate", "") or ""),
        study_description=str(ds.get("StudyDescription", "") or ""),
        series_description=str(ds.get("SeriesDescription", "") or ""),
        modality=str(ds.get("Modality", "") or ""),
    )


class DamagedFile(Exception):
    """A file that claims to be DICOM but whose header or pixel data is cut short or unreadable."""


def _native_pixel_bytes(ds: pydicom.Dataset) -> int | None:
    """Bytes of uncompressed pixel data the header promises, None for compressed syntaxes."""
    meta = getattr(ds, "file_meta", None)
    ts = UID(str(meta.get("TransferSyntaxUID", ""))) if meta is not None else None
    if not ts or ts.is_compressed:
        return None
    rows, cols = _opt_int(ds.get("Rows")) or 0, _opt_int(ds.get("Columns")) or 0
    bits = _opt_int(ds.get("BitsAllocated")) or 0
    count = (
        rows * cols * (_opt_int(ds.get("SamplesPerPixel")) or 1) * (_opt_int(ds.get("NumberOfFrames")) or 1)
    )
    return (count * bits + 7) // 8


def read_header(path: Path) -> tuple[SliceHeader | None, PatientInfo | None]:
    """Header of one file without its pixels; (None, None) when it is not a DICOM image file.

    Raises DamagedFile (or a pydicom/OS error) for a file that cannot be read or is cut short.
    """
    with open(path, "rb") as fh:
        preamble = fh.read(132)[128:132] == b"DICM"
        fh.seek(0)
        ds = pydicom.dcmread(fh, stop_before_pixels=True, defer_size="4 KB", force=not preamble)
        remaining = path.stat().st_size - fh.tell()  # the pixel data element starts here
    header = header_from_dataset(ds, path)
    if header is None:
        return None, None
    if not header.is_image and "Image Storage" in UID(header.sop_class_uid).name:
        raise DamagedFile(f"{path.name}: an image file without image attributes (cut short?)")
    if header.is_image:
        needed = _native_pixel_bytes(ds)
        if remaining <= 8 or (needed is not None and remaining < needed):
            raise DamagedFile(f"{path.name}: pixel data cut short ({max(0, remaining)} bytes)")
    return header, patient_from_dataset(ds)


def has_preamble(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(132)
    return head[128:132] == b"DICM"
