"""The working grid of `separate` turned into the pelvis's own frame, and the way back to the CT.

`separate` pools the CT (seen in patient axes) into blocks of about 1.6 mm. When the pelvis's
mirror plane is tilted in that grid (a patient turned on the table, an oblique CT), the pooled
arrays are resampled onto a grid of the same voxel size whose x axis is the plane's normal, so
that every anatomical rule (lateral of the midline, above the hip, behind the pubis) holds as on
a straight pelvis; the labels found there are read back at every segmented voxel of the CT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

MARGIN_VOXELS = 2


@dataclass(frozen=True)
class TurnedGrid:
    """A grid in the pelvis frame: working voxel w lies at pooled-grid mm p = centre + R (origin + w s).

    Pooled-grid mm are the pooled voxel's index times its size (z, y, x); R's columns are the
    frame's z, y and x axes in those coordinates."""

    rotation: np.ndarray
    centre_mm: np.ndarray
    origin_mm: np.ndarray
    spacing: np.ndarray
    shape: tuple[int, int, int]
    pooled_spacing: np.ndarray

    def resample(self, pooled: np.ndarray, order: int = 1, cval: float = 0.0) -> np.ndarray:
        """A pooled-grid array on this grid (trilinear for `order` 1)."""
        matrix = (self.rotation * self.spacing[None, :]) / self.pooled_spacing[:, None]
        offset = (self.centre_mm + self.rotation @ self.origin_mm) / self.pooled_spacing
        return ndimage.affine_transform(
            pooled, matrix, offset, output_shape=self.shape, order=order, mode="constant", cval=cval
        )

    def pooled_mm(self, work_zyx: np.ndarray) -> np.ndarray:
        """Working indices (..., 3) to pooled-grid mm."""
        q = self.origin_mm + np.asarray(work_zyx, dtype=float) * self.spacing
        return self.centre_mm + q @ self.rotation.T

    def work_index(self, pooled_mm: np.ndarray) -> np.ndarray:
        """Pooled-grid mm (..., 3) to continuous working indices."""
        q = (np.asarray(pooled_mm, dtype=float) - self.centre_mm) @ self.rotation
        return (q - self.origin_mm) / self.spacing


def turned_grid(
    bone: np.ndarray, pooled_spacing: np.ndarray, rotation: np.ndarray, spacing: np.ndarray | None = None
) -> TurnedGrid:
    """The smallest grid in the frame `rotation`, of `spacing` voxels (default: the pooled grid's),
    that holds all of `bone` (pooled grid, bool)."""
    sp = np.asarray(pooled_spacing, dtype=float)
    out = sp.copy() if spacing is None else np.asarray(spacing, dtype=float)
    # bounds from the bone itself (every other voxel), not from its turned box: a tighter grid
    pts = np.argwhere(bone[::2, ::2, ::2]) * 2.0 * sp
    lo, hi = pts.min(axis=0), pts.max(axis=0) + 2.0 * sp
    centre = 0.5 * (lo + hi)
    q = (pts - centre) @ rotation
    q_lo = q.min(axis=0) - MARGIN_VOXELS * out - 2.0 * sp.max()
    q_hi = q.max(axis=0) + MARGIN_VOXELS * out + 2.0 * sp.max()
    shape = tuple(int(np.ceil((b - a) / s)) + 1 for a, b, s in zip(q_lo, q_hi, out, strict=True))
    return TurnedGrid(np.asarray(rotation, dtype=float), centre, q_lo, out, shape, sp.copy())  # type: ignore[arg-type]


def splat_share(grid: TurnedGrid, m_crop: np.ndarray, factors: tuple[int, int, int]) -> np.ndarray:
    """The share of each working voxel that the CT's segmented voxels fill (float32).

    Each CT voxel is spread over its 8 nearest working voxels (trilinear weights) and the sums are
    divided by the CT voxels one working voxel holds: a sharper resample than interpolating the
    pooled grid again (a joint space of one CT voxel stays visible)."""
    shape = np.asarray(grid.shape)
    total = np.zeros(int(np.prod(shape)), dtype=np.float64)
    kji = np.argwhere(m_crop)
    f = np.asarray(factors, dtype=float)
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    for start in range(0, len(kji), 2_000_000):
        part = kji[start : start + 2_000_000]
        w = grid.work_index(((part + 0.5) / f - 0.5) * grid.pooled_spacing)
        i0 = np.floor(w).astype(np.intp)
        frac = w - i0
        for corner in range(8):
            bits = np.array([(corner >> a) & 1 for a in range(3)])
            idx = i0 + bits
            ok = np.all((idx >= 0) & (idx < shape), axis=1)
            wt = np.prod(np.where(bits, frac, 1.0 - frac), axis=1)
            total += np.bincount(idx[ok] @ strides, weights=wt[ok], minlength=total.size)
    per_voxel = float(np.prod(grid.spacing / grid.pooled_spacing) * np.prod(f))
    return (total / per_voxel).reshape(grid.shape).astype(np.float32)


def labels_back(
    grid: TurnedGrid, labels: np.ndarray, m_crop: np.ndarray, factors: tuple[int, int, int]
) -> np.ndarray:
    """Working labels (every voxel filled) read at each segmented voxel of the CT crop (uint8)."""
    out = np.zeros(m_crop.shape, dtype=np.uint8)
    kji = np.argwhere(m_crop)
    if not len(kji):
        return out
    f = np.asarray(factors, dtype=float)
    shape = np.asarray(labels.shape)
    for start in range(0, len(kji), 2_000_000):  # in chunks: a few float copies per voxel
        part = kji[start : start + 2_000_000]
        pooled_idx = (part + 0.5) / f - 0.5
        w = np.rint(grid.work_index(pooled_idx * grid.pooled_spacing)).astype(np.intp)
        np.clip(w, 0, shape - 1, out=w)
        out[part[:, 0], part[:, 1], part[:, 2]] = labels[w[:, 0], w[:, 1], w[:, 2]]
    return out
