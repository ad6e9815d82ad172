"""Scissors: cut away what a closed polygon drawn in a view encloses, extruded along the view."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.path import Path

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.labelmap import LabelMap


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def scissors_cut(
    labelmap: LabelMap,
    polygon_mm: Sequence[Sequence[float]],
    view_direction: Sequence[float],
    erase_inside: bool = True,
    eye_mm: Sequence[float] | None = None,
) -> int:
    """Erase the segmented voxels inside (or outside) the extruded polygon; returns voxels removed.

    `polygon_mm` are the polygon's corners in patient mm, drawn on a plane facing `view_direction`.
    Without `eye_mm` the extrusion is a prism along the view (a slice view, or a parallel 3D
    projection); with it, a pyramid from the camera at `eye_mm` (a perspective 3D view).
    """
    poly = np.asarray(polygon_mm, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 3 or len(poly) < 3:
        raise SegmentationError("draw a closed shape with at least three corners to cut")
    normal = np.asarray(view_direction, dtype=float)
    if np.linalg.norm(normal) == 0:
        raise SegmentationError("the view direction is undefined")
    normal /= np.linalg.norm(normal)
    u, v = _plane_basis(normal)
    origin = poly.mean(axis=0)
    poly2d = np.stack([(poly - origin) @ u, (poly - origin) @ v], axis=1)
    area = 0.5 * abs(
        np.dot(poly2d[:, 0], np.roll(poly2d[:, 1], 1)) - np.dot(poly2d[:, 1], np.roll(poly2d[:, 0], 1))
    )
    if area < 1e-6:
        raise SegmentationError("the drawn shape encloses no area; draw a closed outline")
    path = Path(np.vstack([poly2d, poly2d[:1]]), closed=True)

    kji = np.argwhere(labelmap.mask)  # only segmented voxels can be cut
    if kji.size == 0:
        raise SegmentationError("the segmentation is empty; nothing to cut")
    pts = labelmap.reference.index_to_physical(kji[:, ::-1].astype(float))
    rel = pts - origin
    if eye_mm is not None:
        eye = np.asarray(eye_mm, dtype=float)
        depth_plane = float((origin - eye) @ normal)
        depth = (pts - eye) @ normal
        ahead = depth > 1e-6
        scale = np.where(ahead, depth_plane / np.where(ahead, depth, 1.0), 0.0)
        rel = (eye - origin) + (pts - eye) * scale[:, None]
    else:
        ahead = np.ones(len(pts), dtype=bool)
    inside = path.contains_points(np.stack([rel @ u, rel @ v], axis=1)) & ahead
    remove = inside if erase_inside else ~inside
    if not remove.any():
        return 0
    new = labelmap.mask.copy()
    gone = kji[remove]
    new[gone[:, 0], gone[:, 1], gone[:, 2]] = False
    labelmap.set_mask(new, "Scissors" + ("" if erase_inside else " (keep inside)"))
    return int(remove.sum())
