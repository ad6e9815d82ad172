"""Crop box: keep only what lies inside an axis-aligned box in patient coordinates (LPS mm)."""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap

BoxMM = tuple[float, float, float, float, float, float]


def parse_box(text: str) -> BoxMM:
    """Parse 'X0:X1,Y0:Y1,Z0:Z1' (mm) into (xmin, xmax, ymin, ymax, zmin, zmax)."""
    try:
        parts = [p.split(":") for p in text.split(",")]
        values = [float(v) for pair in parts for v in pair]
    except ValueError:
        values = []
    if len(values) != 6:
        raise SegmentationError(f"crop box {text!r} is not of the form X0:X1,Y0:Y1,Z0:Z1 (mm)")
    x0, x1, y0, y1, z0, z1 = values
    return (min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1), min(z0, z1), max(z0, z1))


def box_mask(labelmap: LabelMap, box: BoxMM) -> np.ndarray:
    """True for the voxels whose centres lie inside `box` (any grid orientation)."""
    ref = labelmap.reference
    ni, nj, nk = ref.shape_ijk
    lo = np.array(box[0::2])
    hi = np.array(box[1::2])
    out = np.zeros(ref.array.shape, dtype=bool)
    jj, ii = np.meshgrid(np.arange(nj), np.arange(ni), indexing="ij")
    plane = np.stack([ii.ravel(), jj.ravel(), np.zeros(ii.size)], axis=1).astype(float)
    step = ref.direction[:, 2] * ref.spacing[2]
    first = ref.index_to_physical(plane)
    for k in range(nk):  # one slice at a time keeps memory flat
        p = first + k * step
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        out[k] = inside.reshape(nj, ni)
    return out


def crop_to_box(labelmap: LabelMap, box: BoxMM) -> int:
    """Clear everything outside `box`; returns the voxels removed."""
    keep = box_mask(labelmap, box)
    before = labelmap.voxel_count
    new = labelmap.mask & keep
    if not new.any():
        raise SegmentationError("the crop box holds none of the segmentation; move or enlarge it")
    labelmap.set_mask(new, "Crop to box")
    return before - int(new.sum())
