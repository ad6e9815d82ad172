"""Coarse 3D preview surfaces for the views: a segmentation, or the CT's bone before any segmentation.

Extracted from a block-reduced mask on big grids, so the 3D view follows an edit in well under a
second; the printable surfaces are `surface.mesh.extract_surface` at full resolution.
"""

from __future__ import annotations

import numpy as np

from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.preview import block_reduce_any
from acetadesk.surface.mesh import extract_surface, with_normals

PREVIEW_MAX_VOXELS = 6_000_000
"""A 3D preview surface is extracted from a mask of at most this many voxels (block-reduced)."""


def coarse_reference(reference: Volume, factor: int, shape: tuple[int, int, int]) -> Volume:
    """The grid of a `block_reduce_any` mask: block centres, `factor` times the spacing (no voxels)."""
    centre = reference.index_to_physical(np.full(3, (factor - 1) / 2.0))
    empty = np.broadcast_to(np.int16(0), shape)
    sx, sy, sz = (float(s) * factor for s in reference.spacing)
    cx, cy, cz = (float(c) for c in centre)
    return Volume(empty, (sx, sy, sz), (cx, cy, cz), reference.direction.copy())


def preview_factor(shape: tuple[int, ...], max_voxels: int = PREVIEW_MAX_VOXELS) -> int:
    """The smallest whole reduction that brings a grid of `shape` under `max_voxels`."""
    n = float(np.prod(shape))
    return max(1, int(np.ceil((n / max_voxels) ** (1 / 3) - 1e-9)))


def preview_surface(mask: np.ndarray, reference: Volume, max_voxels: int = PREVIEW_MAX_VOXELS):
    """A quick closed surface of the mask for the 3D view (coarser on big grids), LPS mm; None if empty.

    It carries point normals, so the view shades it smoothly without computing them on the UI thread.
    """
    if not mask.any():
        return None
    factor = preview_factor(mask.shape, max_voxels)
    if factor == 1:
        return with_normals(extract_surface(mask, reference))
    small = block_reduce_any(mask, factor)
    return with_normals(extract_surface(small, coarse_reference(reference, factor, small.shape)))


def ct_bone_preview(volume: Volume, lower_hu: float, max_voxels: int = PREVIEW_MAX_VOXELS):
    """A coarse surface of everything in the CT at or above `lower_hu`, for the 3D view before any
    segmentation exists (the fracture seen in 3D right after loading); LPS mm; None if nothing is.

    The CT is thresholded on the coarse grid a block at a time (a block is bone when any of its
    voxels is), so no full-size mask is made.
    """
    arr = volume.array
    factor = preview_factor(arr.shape, max_voxels)
    if factor == 1:
        return preview_surface(arr >= lower_hu, volume, max_voxels)
    nk = -(-arr.shape[0] // factor)
    small = np.zeros((nk, -(-arr.shape[1] // factor), -(-arr.shape[2] // factor)), bool)
    for k in range(nk):
        slab = arr[k * factor : (k + 1) * factor] >= lower_hu
        small[k] = block_reduce_any(slab, factor)[0]
    if not small.any():
        return None
    return with_normals(extract_surface(small, coarse_reference(volume, factor, small.shape)))
