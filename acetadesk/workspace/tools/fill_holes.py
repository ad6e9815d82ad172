"""Fill holes: closed cavities inside the segmentation (pores, marrow pockets) become segmented.

A hole is a piece of the background, face-connected, that does not reach the outside of the
segmentation's bounding box. Only holes up to the size given are filled (0: every hole), so a
marrow cavity the filter should keep hollow is not filled by mistake. One undo step.

This tool is the example of the one-file rule: its algorithm, settings, button and message live
here, and the Segment step shows it under "More tools" from this declaration alone.
"""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap, _bounding_box
from acetadesk.workspace.tools.base import Setting, Tool


def fill_holes(labelmap: LabelMap, max_mm3: float) -> int:
    """Fill the enclosed holes up to `max_mm3` (0: all) as one undo step; the voxels filled."""
    import cc3d

    box = _bounding_box(labelmap.mask)
    if box is None:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    inner = np.pad(labelmap.mask[box], 1)  # a frame of background: what touches it is outside
    labels = cc3d.connected_components(~inner, connectivity=6)
    sizes = np.bincount(labels.ravel())
    outside = np.unique(np.concatenate([f.ravel() for f in _faces(labels)]))
    holes = np.ones(sizes.size, dtype=bool)
    holes[0] = False  # the segmentation itself
    holes[outside] = False
    if max_mm3 > 0:
        holes &= sizes * labelmap.reference.voxel_volume_mm3 <= max_mm3
    filled = holes[labels][1:-1, 1:-1, 1:-1]
    n = int(filled.sum())
    if n:
        labelmap.set_region(box, labelmap.mask[box] | filled, f"Fill holes up to {max_mm3:g} mm3")
    return n


def _faces(a: np.ndarray) -> list[np.ndarray]:
    return [a[0], a[-1], a[:, 0], a[:, -1], a[:, :, 0], a[:, :, -1]]


TOOL = Tool(
    "fill_holes",
    "Fill holes",
    "Fill the closed cavities inside the segmentation up to the size given (0: all).",
    fill_holes,
    lambda p, n: f"Filled {n:,} voxels of holes" if n else "No closed holes to fill",
    button="Fill holes",
    settings={
        "max_mm3": Setting(
            100.0, "Up to", 0.0, 1e6, " mm³", "Holes larger than this stay open (0: fill every hole)", 0
        )
    },
)
