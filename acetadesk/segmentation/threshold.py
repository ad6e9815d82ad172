"""Threshold a CT into bone (the paper: lower cut-off 200-350 HU, chosen per patient)."""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap

BONE_LOWER_HU = 250.0
BONE_UPPER_HU = 3071.0


def threshold_mask(volume: Volume, lower_hu: float, upper_hu: float | None = None) -> np.ndarray:
    """Voxels with lower_hu <= HU <= upper_hu (no upper limit when None), as a bool array [k,j,i]."""
    if upper_hu is not None and upper_hu < lower_hu:
        raise SegmentationError(
            f"the upper threshold ({upper_hu:g} HU) is below the lower one ({lower_hu:g} HU); "
            "swap them or raise the upper threshold"
        )
    arr = volume.array
    mask = arr >= lower_hu
    if upper_hu is not None:
        mask &= arr <= upper_hu
    return mask


def apply_threshold(labelmap: LabelMap, lower_hu: float, upper_hu: float | None = None) -> int:
    """Replace the segmentation by a threshold of its CT; returns the segmented voxel count."""
    mask = threshold_mask(labelmap.reference, lower_hu, upper_hu)
    upper = "" if upper_hu is None else f"..{upper_hu:g}"
    labelmap.set_mask(mask, f"Threshold {lower_hu:g}{upper} HU")
    return int(mask.sum())
