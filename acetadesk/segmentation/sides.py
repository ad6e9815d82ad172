"""Left/right: keep one hemipelvis by cutting at the mid-sagittal plane (x = const in LPS)."""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap


def midsagittal_x_mm(labelmap: LabelMap) -> float:
    """The x (LPS, mm) of the mid-sagittal plane, estimated as the centre of the segmented bone."""
    kji = np.argwhere(labelmap.mask[::2, ::2, ::2]) * 2
    if kji.size == 0:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    pts = labelmap.reference.index_to_physical(kji[:, ::-1].astype(float))
    lo, hi = np.percentile(pts[:, 0], [1, 99])
    return float((lo + hi) / 2)


def keep_side(labelmap: LabelMap, side: str, plane_x_mm: float | None = None) -> float:
    """Keep the patient's 'left' or 'right' half; returns the plane x used (LPS: +x is left)."""
    side = side.lower()
    if side not in ("left", "right"):
        raise SegmentationError(f"side must be 'left' or 'right', not {side!r}")
    x0 = midsagittal_x_mm(labelmap) if plane_x_mm is None else float(plane_x_mm)
    ref = labelmap.reference
    ni, nj, nk = ref.shape_ijk
    jj, ii = np.meshgrid(np.arange(nj), np.arange(ni), indexing="ij")
    plane = np.stack([ii.ravel(), jj.ravel(), np.zeros(ii.size)], axis=1).astype(float)
    first_x = ref.index_to_physical(plane)[:, 0].reshape(nj, ni)
    step_x = ref.direction[0, 2] * ref.spacing[2]
    new = labelmap.mask.copy()
    for k in range(nk):
        x = first_x + k * step_x
        new[k] &= (x > x0) if side == "left" else (x < x0)
    if not new.any():
        raise SegmentationError(f"nothing segmented on the {side} side of x = {x0:.1f} mm")
    labelmap.set_mask(new, f"Keep {side} side")
    return x0
