"""A rough estimate of the memory a surface-filter job needs, made before it allocates anything.

The filter's largest arrays are its voxel grids: the remesh grids over the envelope (at the
envelope, working and final resolutions) and the distance field that gives the shell its
thickness. Their sizes follow from the model's bounding box and the parameters alone.
"""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import FilterError
from acetadesk.base.memory_budget import budget_bytes, gib
from acetadesk.surface.pipeline import FilterParameters

BYTES_PER_GRID_VOXEL = 16
"""Bytes per voxel of a grid with the arrays that work on it (toggles, labels, float fields);
a deliberately generous figure, since the estimate only has to catch what cannot fit."""

BASELINE_BYTES = 300 * 2**20
"""Meshes, spatial indices and libraries beside the grids."""


def grid_voxels(extent_mm: np.ndarray, margin_mm: float, voxel_mm: float) -> float:
    """Voxels of a grid over `extent_mm` (x, y, z) plus `margin_mm` on every side."""
    return float(np.prod(np.ceil((np.asarray(extent_mm, float) + 2 * margin_mm) / voxel_mm) + 1))


def estimate_filter_bytes(bounds: tuple[float, ...] | np.ndarray, params: FilterParameters) -> float:
    """Bytes the filter will need at most on a model with these bounds (xmin, xmax, ymin, ...)."""
    b = np.asarray(bounds, float).reshape(3, 2)
    extent = b[:, 1] - b[:, 0]
    grids = [
        grid_voxels(
            extent, params.offset_mm + 3 * params.envelope_resolution_mm, params.envelope_resolution_mm
        ),
        grid_voxels(extent, 3 * params.working_resolution_mm, params.working_resolution_mm),
        grid_voxels(extent, 3 * params.resolution_mm, params.resolution_mm),
        grid_voxels(extent, params.thickness_mm + 2 * params.shell_voxel_mm, params.shell_voxel_mm),
    ]
    return BASELINE_BYTES + BYTES_PER_GRID_VOXEL * max(grids)


def check_filter_memory(bounds: tuple[float, ...] | np.ndarray, params: FilterParameters) -> float:
    """Refuse a job that cannot fit the memory available now (FilterError saying what to change)."""
    needed = estimate_filter_bytes(bounds, params)
    budget = budget_bytes()
    if needed > budget:
        b = np.asarray(bounds, float).reshape(3, 2)
        size = " x ".join(f"{e:.0f}" for e in b[:, 1] - b[:, 0])
        raise FilterError(
            f"the filter would need about {gib(needed)} of memory for a model of {size} mm at these "
            f"settings, but {gib(budget)} is free; crop the segmentation to one hemipelvis, or coarsen "
            "the resolution or shell voxel, or close other programs"
        )
    return needed
