"""Volume files (NIfTI, NRRD, MetaImage) read and written through SimpleITK, geometry in LPS.

SimpleITK converts NIfTI's RAS sform/qform to LPS itself, so directions come out in the program's
patient coordinates; a file's direction matrix is kept as it is, never reset to identity.
"""

from __future__ import annotations

import errno
import gzip
import logging
import math
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from acetadesk.base.errors import ExportError, LoadError
from acetadesk.base.files_atomic import atomic_output, may_read, permission_message
from acetadesk.base.library_logs import quiet_itk
from acetadesk.imaging.volume import Volume
from acetadesk.imaging.volume_headers import check_declared_volume, check_spacing

log = logging.getLogger(__name__)

VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd")


def volume_suffix(path: str | os.PathLike[str]) -> str:
    """The volume-file suffix of `path` ('.nii.gz', '.nrrd', ...), or '' if it has none we know."""
    name = Path(path).name.lower()
    return next((s for s in VOLUME_SUFFIXES if name.endswith(s)), "")


def _nifti_size(header: bytes) -> int | None:
    """Bytes a single-file NIfTI-1/2 needs (header + voxels), or None if the header is unknown."""
    for e in "<>":
        size = struct.unpack(e + "i", header[:4])[0] if len(header) >= 4 else 0
        if size == 348 and len(header) >= 348:
            dims = struct.unpack(e + "8h", header[40:56])
            bitpix = struct.unpack(e + "h", header[72:74])[0]
            offset = max(352, int(struct.unpack(e + "f", header[108:112])[0]))
            break
        if size == 540 and len(header) >= 540:
            dims = struct.unpack(e + "8q", header[16:80])
            bitpix = struct.unpack(e + "h", header[14:16])[0]
            offset = max(544, struct.unpack(e + "q", header[168:176])[0])
            break
    else:
        return None
    if not 1 <= dims[0] <= 7 or bitpix <= 0:
        return None
    return offset + math.prod(max(1, d) for d in dims[1 : dims[0] + 1]) * bitpix // 8


def _gzip_length(path: Path) -> int:
    """Uncompressed length, decompressing as a stream; a cut-short stream ends early."""
    inflater, total = zlib.decompressobj(zlib.MAX_WBITS | 16), 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            total += len(inflater.decompress(chunk))
            while inflater.eof and inflater.unused_data:  # further gzip members
                rest = inflater.unused_data
                inflater = zlib.decompressobj(zlib.MAX_WBITS | 16)
                total += len(inflater.decompress(rest))
    return total if inflater.eof else -1


def _check_nifti_complete(path: Path) -> None:
    """SimpleITK zero-fills a cut-short NIfTI without a word: refuse it instead."""
    compressed = path.name.lower().endswith(".gz")
    try:
        with gzip.open(path, "rb") if compressed else open(path, "rb") as fh:
            needed = _nifti_size(fh.read(540))
    except (OSError, EOFError, zlib.error):
        needed = None
    if needed is None:
        return  # no header we know: leave the verdict to SimpleITK
    try:
        if compressed:
            with open(path, "rb") as fh:
                fh.seek(-4, os.SEEK_END)
                isize = struct.unpack("<I", fh.read(4))[0]  # length mod 2**32, O(1) to read
            # A whole file's trailer states its length exactly; anything else gets the slow count.
            have = needed if isize == needed % 2**32 else _gzip_length(path)
        else:
            have = path.stat().st_size
    except (OSError, EOFError, zlib.error, struct.error):
        have = -1
    if have < needed:
        raise LoadError(
            f"Cannot read {path.name}: the file is cut short or damaged (its header "
            "promises more voxels than it holds). Copy or export it again."
        )


def _as_hu_image(img: sitk.Image) -> sitk.Image:
    """int16 when the values fit it exactly, else float32; cast in SimpleITK before any copy."""
    if img.GetPixelID() in (sitk.sitkInt16, sitk.sitkFloat32):
        return img
    integer = img.GetPixelID() in (
        sitk.sitkInt8,
        sitk.sitkUInt8,
        sitk.sitkUInt16,
        sitk.sitkInt32,
        sitk.sitkUInt32,
        sitk.sitkInt64,
        sitk.sitkUInt64,
    )
    if integer:
        stats = sitk.MinimumMaximumImageFilter()
        stats.Execute(img)
        if stats.GetMinimum() >= -32768 and stats.GetMaximum() <= 32767:
            return sitk.Cast(img, sitk.sitkInt16)
    return sitk.Cast(img, sitk.sitkFloat32)


def read_volume_file(path: str | os.PathLike[str], hu: bool = False) -> Volume:
    """Read a NIfTI, NRRD or MHA/MHD file into a Volume.

    The pixel type is kept as stored, unless `hu` asks for a CT's int16 (where exact) or float32.
    """
    path = Path(path)
    if not path.is_file():
        raise LoadError(f"No such file: {path}.")
    if not may_read(path):
        raise LoadError(permission_message(path))
    check_declared_volume(path)
    if volume_suffix(path) in (".nii", ".nii.gz"):
        _check_nifti_complete(path)
    try:
        with quiet_itk():
            img = sitk.ReadImage(str(path))
    except MemoryError as exc:
        raise LoadError(f"{path.name} is too large to read into the memory free now; crop it first.") from exc
    except RuntimeError as exc:
        log.debug("SimpleITK could not read %s: %s", path.name, exc)
        raise LoadError(
            f"Cannot read {path.name}: the file is damaged, cut short, or not a NIfTI/NRRD/MHA volume."
        ) from exc
    if img.GetNumberOfComponentsPerPixel() != 1:
        raise LoadError(
            f"{path.name} holds {img.GetNumberOfComponentsPerPixel()} values per voxel "
            "(a colour or vector image), not a CT volume."
        )
    if img.GetDimension() == 4 and img.GetSize()[3] == 1:
        img = img[:, :, :, 0]
    if img.GetDimension() != 3:
        raise LoadError(
            f"{path.name} is a {img.GetDimension()}D image of size {img.GetSize()}; a CT volume is 3D."
        )
    check_spacing(img.GetSpacing(), path.name)
    volume = Volume.from_sitk(_as_hu_image(img) if hu else img, source=str(path))
    if not np.allclose(volume.direction.T @ volume.direction, np.eye(3), atol=1e-4):
        raise LoadError(f"{path.name} has a non-orthonormal direction matrix (sheared grid).")
    return volume


def write_volume_file(volume: Volume, path: str | os.PathLike[str]) -> Path:
    """Write a Volume as NIfTI (.nii, .nii.gz), NRRD (.nrrd) or MetaImage (.mha, .mhd)."""
    path = Path(path)
    suffix = volume_suffix(path)
    if suffix not in (".nii", ".nii.gz", ".nrrd", ".mha", ".mhd"):
        raise ExportError(f"Cannot write {path.name}: use .nii, .nii.gz, .nrrd, .mha or .mhd.")
    if not path.parent.is_dir():
        raise ExportError(f"Cannot write {path.name}: the folder {path.parent} does not exist.")
    compress = suffix in (".nii.gz", ".nrrd", ".mha")
    if suffix == ".mhd":  # the voxels go to a .raw file beside it, which a rename would orphan
        try:
            with quiet_itk():
                sitk.WriteImage(volume.to_sitk(), str(path), useCompression=compress)
        except RuntimeError as exc:
            raise ExportError(f"Cannot write {path}: {str(exc).strip().splitlines()[-1][:200]}") from exc
        return path
    try:
        with atomic_output(path) as tmp, quiet_itk():
            try:
                sitk.WriteImage(volume.to_sitk(), str(tmp), useCompression=compress)
            except RuntimeError as exc:  # ITK's text names the hidden temporary file: say the target
                log.debug("ITK could not write %s: %s", tmp.name, exc)
                raise OSError(errno.EIO, "the image writer failed") from exc
    except RuntimeError as exc:
        raise ExportError(f"Cannot write {path}: {str(exc).strip().splitlines()[-1][:200]}") from exc
    return path
