"""Paint and erase with a sphere brush; a stroke of several dabs is one undo step."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap


def _sphere_region(labelmap: LabelMap, centres_mm: np.ndarray, radius_mm: float):
    """Box (slices) around all dabs and the boolean ball mask inside it."""
    ref = labelmap.reference
    ijk = ref.physical_to_index(centres_mm)
    # index-space half-widths of the ball along i, j, k (direction may be oblique: be generous)
    reach = radius_mm / np.asarray(ref.spacing) + 1
    lo = np.floor(ijk.min(axis=0) - reach).astype(int)
    hi = np.ceil(ijk.max(axis=0) + reach).astype(int) + 1
    shape_ijk = np.array(ref.shape_ijk)
    lo = np.clip(lo, 0, shape_ijk)
    hi = np.clip(hi, 0, shape_ijk)
    if np.any(hi <= lo):
        raise SegmentationError("the brush lies outside the CT")
    box = (slice(lo[2], hi[2]), slice(lo[1], hi[1]), slice(lo[0], hi[0]))
    kk, jj, ii = np.meshgrid(
        np.arange(lo[2], hi[2]), np.arange(lo[1], hi[1]), np.arange(lo[0], hi[0]), indexing="ij"
    )
    pts = ref.index_to_physical(np.stack([ii, jj, kk], axis=-1).reshape(-1, 3))
    ball = np.zeros(len(pts), dtype=bool)
    r2 = radius_mm * radius_mm
    for c in centres_mm:  # one vectorised pass per dab of the stroke
        ball |= np.sum((pts - c) ** 2, axis=1) <= r2
    return box, ball.reshape(kk.shape)


def brush_stroke(
    labelmap: LabelMap, centres_mm: Sequence[Sequence[float]], radius_mm: float, paint: bool
) -> int:
    """Paint (paint=True) or erase spheres at each centre as one edit; returns voxels changed."""
    if radius_mm <= 0:
        raise SegmentationError("the brush radius must be positive")
    centres = np.atleast_2d(np.asarray(centres_mm, dtype=float))
    box, ball = _sphere_region(labelmap, centres, radius_mm)
    old = labelmap.mask[box]
    new = old | ball if paint else old & ~ball
    change = labelmap.set_region(box, new, ("Paint" if paint else "Erase") + f" {radius_mm:g} mm")
    return 0 if change is None else change.flipped
