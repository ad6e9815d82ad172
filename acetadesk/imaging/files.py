"""Volume files (NIfTI, NRRD, MetaImage) read and written through SimpleITK, geometry in LPS.

SimpleITK converts NIfTI's RAS sform/qform to LPS itself, so directions come out in the program's
patient coordinates; a file's direction matrix is kept as it is, never reset to identity.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from acetadesk.errors import ExportError, LoadError
from acetadesk.imaging.volume import Volume

VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd")


def volume_suffix(path: str | os.PathLike[str]) -> str:
    """The volume-file suffix of `path` ('.nii.gz', '.nrrd', ...), or '' if it has none we know."""
    name = Path(path).name.lower()
    return next((s for s in VOLUME_SUFFIXES if name.endswith(s)), "")


def read_volume_file(path: str | os.PathLike[str]) -> Volume:
    """Read a NIfTI, NRRD or MHA/MHD file into a Volume (pixel type kept as stored)."""
    path = Path(path)
    if not path.is_file():
        raise LoadError(f"No such file: {path}.")
    try:
        img = sitk.ReadImage(str(path))
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
        raise LoadError(f"Cannot read {path.name}: the file is damaged or not a NIfTI/NRRD/MHA "
                        f"volume ({first[:200]}).") from exc
    if img.GetNumberOfComponentsPerPixel() != 1:
        raise LoadError(f"{path.name} holds {img.GetNumberOfComponentsPerPixel()} values per voxel "
                        "(a colour or vector image), not a CT volume.")
    if img.GetDimension() == 4 and img.GetSize()[3] == 1:
        img = img[:, :, :, 0]
    if img.GetDimension() != 3:
        raise LoadError(f"{path.name} is a {img.GetDimension()}D image of size {img.GetSize()}; "
                        "a CT volume is 3D.")
    volume = Volume.from_sitk(img, source=str(path))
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
    try:
        sitk.WriteImage(volume.to_sitk(), str(path), useCompression=compress)
    except RuntimeError as exc:
        raise ExportError(f"Cannot write {path}: {str(exc).strip().splitlines()[-1][:200]}") \
            from exc
    return path
