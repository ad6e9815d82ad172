"""The real fractured pelvis turned on the table or stored on an oblique grid, with its truth.

`turned_case` resamples `001_pelvis_bone_only` (CT, linear) and the three bone masks (one label
image, nearest) with SimpleITK onto a grid of `spacing_mm` voxels. Either the anatomy is rotated
about the bone's centre (`rotation_deg` about the patient's x, y or z axis) onto an axis-aligned
grid, or the anatomy stays where it is and the grid is oblique (`grid_direction`), or both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from acetadesk.imaging.volume import Volume

LEFT, RIGHT, SACRUM = 1, 2, 3


@dataclass
class TurnedCase:
    """A resampled CT and its truth labels (1 left hip bone, 2 right hip bone, 3 sacrum)."""

    volume: Volume
    truth: np.ndarray
    fragments: np.ndarray
    """The left hip bone's fracture fragments (mask labels 1 and 3) on the same grid."""


_SOURCE: dict[str, tuple[sitk.Image, sitk.Image, sitk.Image]] = {}


def _source(folder: Path) -> tuple[sitk.Image, sitk.Image, sitk.Image]:
    key = str(folder)
    if key not in _SOURCE:
        ct = sitk.ReadImage(str(folder / "001_pelvis_bone_only.nii.gz"), sitk.sitkInt16)
        labels = np.zeros(sitk.GetArrayViewFromImage(ct).shape, dtype=np.uint8)
        for lab, name in ((LEFT, "LI"), (RIGHT, "RI"), (SACRUM, "SA")):
            bone = sitk.ReadImage(str(folder / f"001_{name}.nii.gz"))
            labels[sitk.GetArrayViewFromImage(bone) != 0] = lab
        truth = sitk.GetImageFromArray(labels)
        truth.CopyInformation(ct)
        frag = sitk.Cast(sitk.ReadImage(str(folder / "001_LI_mask.nii.gz")), sitk.sitkUInt8)
        frag.CopyInformation(ct)
        _SOURCE[key] = (ct, truth, frag)
    return _SOURCE[key]


def rotation_matrix(axis: str, deg: float) -> np.ndarray:
    """Rotation by `deg` about the patient's x (left), y (posterior) or z (superior) axis."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    r = np.eye(3)
    r[j, j], r[j, k], r[k, j], r[k, k] = c, -s, s, c
    return r


def turned_case(
    folder: Path,
    spacing_mm: float = 1.5,
    rotation: np.ndarray | None = None,
    grid_direction: np.ndarray | None = None,
    margin_mm: float = 12.0,
) -> TurnedCase:
    """The pelvis with its anatomy rotated by `rotation` (about the bone's centre) on a grid whose
    axes are `grid_direction` (columns, LPS); both default to the identity."""
    ct, truth, frag = _source(folder)
    rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    direction = np.eye(3) if grid_direction is None else np.asarray(grid_direction, dtype=float)
    arr = sitk.GetArrayViewFromImage(truth)
    kji = np.argwhere(arr[::4, ::4, ::4] > 0) * 4
    pts = np.array(
        [ct.TransformContinuousIndexToPhysicalPoint(p[::-1].astype(float).tolist()) for p in kji[::50]]
    )
    centre = pts.mean(axis=0)
    lo, hi = pts.min(axis=0) - margin_mm, pts.max(axis=0) + margin_mm
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    turned = (corners - centre) @ rot.T + centre  # where the bone's box lies after the turn
    in_grid = turned @ direction  # coordinates along the grid's axes
    g_lo, g_hi = in_grid.min(axis=0), in_grid.max(axis=0)
    size = [int(np.ceil((b - a) / spacing_mm)) + 1 for a, b in zip(g_lo, g_hi, strict=True)]
    origin = direction @ g_lo
    # output point p samples the source at R^-1 (p - c) + c
    transform = sitk.AffineTransform(3)
    transform.SetMatrix(rot.T.flatten().tolist())
    transform.SetCenter(centre.tolist())
    ref = sitk.Image(size, sitk.sitkUInt8)
    ref.SetSpacing([spacing_mm] * 3)
    ref.SetOrigin(origin.tolist())
    ref.SetDirection(direction.flatten().tolist())
    out_ct = sitk.Resample(ct, ref, transform, sitk.sitkLinear, -1000.0, sitk.sitkInt16)
    out_truth = sitk.Resample(truth, ref, transform, sitk.sitkNearestNeighbor, 0, sitk.sitkUInt8)
    out_frag = sitk.Resample(frag, ref, transform, sitk.sitkNearestNeighbor, 0, sitk.sitkUInt8)
    return TurnedCase(
        Volume.from_sitk(out_ct), sitk.GetArrayFromImage(out_truth), sitk.GetArrayFromImage(out_frag)
    )


def dice(a: np.ndarray, b: np.ndarray) -> float:
    """Dice overlap of two masks."""
    return float(2 * np.count_nonzero(a & b) / max(np.count_nonzero(a) + np.count_nonzero(b), 1))
