"""Threshold a CT into bone (the paper: lower cut-off 200-350 HU, chosen per patient)."""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap

BONE_LOWER_HU = 250.0
BONE_UPPER_HU = 3071.0


def nan_share(volume: Volume) -> float:
    """The share of the CT's voxels that are NaN (not a number); 0 for integer voxels."""
    arr = volume.array
    if not np.issubdtype(arr.dtype, np.floating) or arr.size == 0:
        return 0.0
    return float(np.count_nonzero(np.isnan(arr))) / arr.size


def nan_sentence(share: float) -> str:
    """What NaN voxels mean for the user, in one clause."""
    return (
        f"{share:.1%} of the CT's voxels are NaN (not a number), not Hounsfield units: the file's voxel "
        "values are damaged; export the CT again"
    )


def nothing_above_message(volume: Volume, lower_hu: float, name: str = "the CT") -> str:
    """Why a threshold found nothing: NaN voxels said as NaN, else the usual advice."""
    share = nan_share(volume)
    if share > 0:
        return f"nothing in {name} lies above {lower_hu:g} HU and " + nan_sentence(share)
    return (
        f"nothing in {name} lies above {lower_hu:g} HU; lower the threshold or check that the image "
        "is in Hounsfield units"
    )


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
