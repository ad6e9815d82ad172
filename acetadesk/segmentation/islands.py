"""Islands: connected pieces of the segmentation (keep the one under a seed, drop small ones).

Pieces are face-connected (6-connectivity): fragments that touch only at an edge or a corner stay
apart, which is what a fracture needs.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap

FACE_CONNECTIVITY = ndimage.generate_binary_structure(3, 1)


def label_islands(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Label the pieces of `mask`: (labels int32 [k,j,i], voxel count per label; label 0 = background)."""
    labels, n = ndimage.label(mask, structure=FACE_CONNECTIVITY)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    return labels.astype(np.int32, copy=False), sizes


def _cropped(mask: np.ndarray) -> tuple[tuple[slice, slice, slice], np.ndarray]:
    """The mask's bounding box and the mask inside it (labelling a crop saves memory)."""
    from acetadesk.segmentation.labelmap import _bounding_box

    box = _bounding_box(mask)
    if box is None:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    return box, mask[box]


def _expand(box: tuple[slice, slice, slice], inner: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    full = np.zeros(shape, dtype=bool)
    full[box] = inner
    return full


def _index_of(labelmap: LabelMap, point_mm: np.ndarray) -> tuple[int, int, int]:
    ijk = np.rint(labelmap.reference.physical_to_index(np.asarray(point_mm, float))).astype(int)
    i, j, k = (int(v) for v in ijk)
    ni, nj, nk = labelmap.reference.shape_ijk
    if not (0 <= i < ni and 0 <= j < nj and 0 <= k < nk):
        raise SegmentationError("the seed point lies outside the CT; click inside the image")
    return k, j, i


def _nearest_label(labels: np.ndarray, kji: tuple[int, int, int], radius: int = 3) -> int:
    """Label at `kji`, or the most common label within a few voxels (a click just off the bone)."""
    if labels[kji]:
        return int(labels[kji])
    box = tuple(slice(max(0, c - radius), c + radius + 1) for c in kji)
    near = labels[box]
    near = near[near > 0]
    return int(np.bincount(near).argmax()) if near.size else 0


def keep_island_at(labelmap: LabelMap, point_mm: np.ndarray) -> int:
    """Keep only the piece containing (or next to) `point_mm`; returns its voxel count."""
    kji = _index_of(labelmap, point_mm)
    box, inner = _cropped(labelmap.mask)
    local = tuple(int(np.clip(c - b.start, 0, b.stop - b.start - 1)) for c, b in zip(kji, box, strict=True))
    near = all(b.start - 3 <= c < b.stop + 3 for c, b in zip(kji, box, strict=True))
    labels, sizes = label_islands(inner)
    label = _nearest_label(labels, local) if near else 0  # type: ignore[arg-type]
    if label == 0:
        raise SegmentationError("no segmented piece at the seed point; click on the bone to keep")
    labelmap.set_mask(_expand(box, labels == label, labelmap.mask.shape), "Keep island")
    return int(sizes[label])


def remove_island_at(labelmap: LabelMap, point_mm: np.ndarray) -> int:
    """Remove the piece containing (or next to) `point_mm`; returns the voxels removed."""
    labels, sizes = label_islands(labelmap.mask)
    label = _nearest_label(labels, _index_of(labelmap, point_mm))
    if label == 0:
        raise SegmentationError("no segmented piece at that point; click on the piece to remove")
    labelmap.set_mask(labelmap.mask & (labels != label), "Remove island")
    return int(sizes[label])


def remove_small_islands(labelmap: LabelMap, min_volume_mm3: float) -> int:
    """Drop every piece smaller than `min_volume_mm3`; returns how many pieces were dropped."""
    box, inner = _cropped(labelmap.mask)
    labels, sizes = label_islands(inner)
    min_voxels = min_volume_mm3 / labelmap.reference.voxel_volume_mm3
    small = (sizes < min_voxels) & (sizes > 0)
    if not small.any():
        return 0
    keep = ~small
    keep[0] = False
    new = keep[labels]
    if not new.any():
        raise SegmentationError(
            f"every piece is smaller than {min_volume_mm3:g} mm^3; lower the minimum island size"
        )
    labelmap.set_mask(_expand(box, new, labelmap.mask.shape), f"Remove islands < {min_volume_mm3:g} mm3")
    return int(small.sum())


def keep_largest_islands(labelmap: LabelMap, count: int = 1) -> int:
    """Keep the `count` largest pieces; returns the number of pieces kept."""
    if count < 1:
        raise SegmentationError("keep at least one piece")
    labels, sizes = label_islands(labelmap.mask)
    order = np.argsort(sizes[1:])[::-1][:count] + 1
    order = order[sizes[order] > 0]
    if order.size == 0:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    keep = np.zeros(sizes.shape, dtype=bool)
    keep[order] = True
    what = "Keep the largest piece" if count == 1 else f"Keep the {count} largest pieces"
    labelmap.set_mask(keep[labels], what)
    return int(order.size)


def first_segmented_along(labelmap: LabelMap, start_mm, direction, max_mm: float = 10.0) -> np.ndarray | None:
    """The first segmented point on the line from `start_mm` along `direction`, within `max_mm`.

    A click in the 3D view lands on the coarse preview surface, which lies up to a few millimetres
    outside the bone; looking on along the line of sight finds the piece the user clicked. None when
    the line meets no segmented voxel that close.
    """
    start = np.asarray(start_mm, dtype=float).reshape(3)
    d = np.asarray(direction, dtype=float).reshape(3)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0 or not np.all(np.isfinite(start)):
        return None
    ref = labelmap.reference
    step = 0.5 * float(min(ref.spacing))
    pts = start + np.outer(np.arange(int(max_mm / step) + 1) * step, d / norm)
    ijk = np.rint(ref.physical_to_index(pts)).astype(int)
    ni, nj, nk = ref.shape_ijk
    inside = (ijk >= 0).all(axis=1) & (ijk < np.array([ni, nj, nk])).all(axis=1)
    hits = np.zeros(len(pts), dtype=bool)
    i, j, k = ijk[inside].T
    hits[inside] = labelmap.mask[k, j, i]
    first = np.flatnonzero(hits)
    return pts[first[0]] if first.size else None
