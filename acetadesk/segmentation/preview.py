"""Fast previews of a segmentation on the slices: one slice's threshold and outline, a coarse mask.

The threshold preview works on the displayed slices only, so it follows a slider on a
512 x 512 x 400 CT without lag; applying the threshold to the volume is `threshold.apply_threshold`.
The coarse 3D preview surfaces are `acetadesk.surface.preview`.
"""

from __future__ import annotations

import numpy as np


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
