"""Resample a tilted or unevenly spaced slice stack onto a regular orthonormal grid.

Each slice is a plane perpendicular to the common normal, but its origin may drift in-plane (gantry
tilt) and the planes may be unevenly spaced. The output grid has the slices' row and column
directions and the normal as axes, the pixel spacing in-plane, and the median step along the
normal. Every output voxel is interpolated from the two slices that bracket it along the normal,
each sampled at the voxel's true in-plane position (bilinear), then blended linearly along the
normal: the anatomy keeps its place in patient space instead of being sheared.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from acetadesk.base.progress import Task
from acetadesk.imaging.geometry import StackGeometry

STAGE = "Resampling slices"


def regular_grid(
    stack: np.ndarray, geom: StackGeometry, fill: float, task: Task | None = None
) -> tuple[np.ndarray, tuple[float, float, float], tuple[float, float, float]]:
    """Resample `stack` [slice, row, col] (sorted as in `geom`) to a regular grid.

    Returns (array [k, j, i], origin, spacing); the direction is `geom.direction`.
    Voxels outside every slice's footprint get `fill`.
    """
    task = task or Task()
    n, rows, cols = stack.shape
    dx, dy = geom.pixel_spacing
    u, v = geom.inplane_mm[:, 0], geom.inplane_mm[:, 1]
    u0, v0 = float(u.min()), float(v.min())
    cols_out = cols + math.ceil((float(u.max()) - u0) / dx - 1e-6)
    rows_out = rows + math.ceil((float(v.max()) - v0) / dy - 1e-6)
    offsets = geom.offsets_mm
    step = geom.step_mm
    k_out = math.floor(offsets[-1] / step + 1e-6) + 1

    out = np.empty((k_out, rows_out, cols_out), dtype=stack.dtype)
    integer = np.issubdtype(stack.dtype, np.integer)
    cache: dict[int, np.ndarray] = {}

    def plane(s: int) -> np.ndarray:
        """Slice s sampled on the output in-plane grid."""
        if s not in cache:
            shift = ((v0 - v[s]) / dy, (u0 - u[s]) / dx)
            cache[s] = ndimage.affine_transform(
                stack[s].astype(np.float32),
                np.ones(2),
                offset=shift,
                output_shape=(rows_out, cols_out),
                order=1,
                mode="constant",
                cval=fill,
                prefilter=False,
            )
        return cache[s]

    for k in range(k_out):
        task.report(STAGE, k / k_out)
        w = k * step
        s = int(np.clip(np.searchsorted(offsets, w, side="right") - 1, 0, n - 2))
        t = float(np.clip((w - offsets[s]) / (offsets[s + 1] - offsets[s]), 0.0, 1.0))
        for old in [key for key in cache if key < s]:
            del cache[old]
        if t < 1e-6:
            value = plane(s)
        elif t > 1 - 1e-6:
            value = plane(s + 1)
        else:
            value = (1.0 - t) * plane(s) + t * plane(s + 1)
        out[k] = np.rint(value) if integer else value
    task.report(STAGE, 1.0)

    origin = geom.first_position + u0 * geom.row_dir + v0 * geom.col_dir
    return out, tuple(float(o) for o in origin), (dx, dy, step)  # type: ignore[return-value]
