"""Fast previews of a segmentation for a viewer: one slice's threshold and outline, a coarse 3D surface.

The threshold preview works on the displayed slices only, so it follows a slider on a
512 x 512 x 400 CT without lag; applying the threshold to the volume is `threshold.apply_threshold`.
"""

from __future__ import annotations

import numpy as np

from acetadesk.imaging.volume import Volume

PREVIEW_MAX_VOXELS = 6_000_000
"""A 3D preview surface is extracted from a mask of at most this many voxels (block-reduced)."""


def threshold_slice(image: np.ndarray, lower_hu: float, upper_hu: float | None) -> np.ndarray:
    """Pixels of a slice inside the threshold band (the same rule as `threshold_mask`)."""
    out = image >= lower_hu
    if upper_hu is not None:
        out &= image <= upper_hu
    return out


def outline(mask2d: np.ndarray) -> np.ndarray:
    """Pixels of a 2D mask that touch the outside (4-neighbourhood): its one-pixel outline."""
    m = np.asarray(mask2d, dtype=bool)
    inner = m.copy()
    inner[1:, :] &= m[:-1, :]
    inner[:-1, :] &= m[1:, :]
    inner[:, 1:] &= m[:, :-1]
    inner[:, :-1] &= m[:, 1:]
    inner[0, :] = inner[-1, :] = False
    inner[:, 0] = inner[:, -1] = False
    return m & ~inner


def rgba(mask2d: np.ndarray, color: tuple[int, int, int], alpha: int) -> np.ndarray:
    """An RGBA image (h, w, 4) painting `color` at `alpha` where the mask is set, clear elsewhere."""
    m = np.asarray(mask2d, dtype=bool)
    out = np.zeros((*m.shape, 4), dtype=np.uint8)
    out[m] = (*color, alpha)
    return out


def block_reduce_any(mask: np.ndarray, factor: int) -> np.ndarray:
    """A mask `factor` times coarser per axis; a block is set when any voxel in it is."""
    if factor <= 1:
        return np.asarray(mask, dtype=bool)
    k, j, i = (-(-n // factor) * factor for n in mask.shape)
    padded = np.zeros((k, j, i), dtype=bool)
    padded[: mask.shape[0], : mask.shape[1], : mask.shape[2]] = mask
    blocks = padded.reshape(k // factor, factor, j // factor, factor, i // factor, factor)
    return np.asarray(blocks.any(axis=(1, 3, 5)))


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
    from acetadesk.surface.mesh import extract_surface, with_normals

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
    from acetadesk.surface.mesh import extract_surface, with_normals

    return with_normals(extract_surface(small, coarse_reference(volume, factor, small.shape)))
