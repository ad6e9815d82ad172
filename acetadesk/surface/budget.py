"""What a filter run will cost, known before it starts: refuse work that cannot finish in time.

The filter's work grows with the voxel grids its remeshes and the solidify lay over the surface
(each the bounding box of the model at one resolution) and with the size of the segmented mesh.
Both are known before the first stage, so a model that would take more than `MAX_FILTER_S` (or more
memory than `MAX_FILTER_MB`) is refused with its size and what to crop, instead of running for an
hour. The rates are fitted to 001_RI's stage times on a quiet 2-core machine (about 10 s for its
34 M-voxel final grid, 2026-12-18; 19 s before that day's speed-ups; bench/bench_filter.py), so the
estimate is of wall time there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acetadesk.base.errors import FilterError

MAX_FILTER_S = 120.0
"""Longest filter the program starts on a 2-core machine (the issue's bound: two minutes)."""
MAX_FILTER_MB = 2048.0
"""Most memory the filter's grids may take."""

S_PER_COARSE_VOXEL = 0.085e-6
"""One remesh voxel at the envelope or working resolution (scan conversion, blur, contour, wrap)."""
S_PER_FINE_VOXEL = 0.2e-6
"""One voxel of the final remesh plus the solidify grid and the checks of the shell it gives."""
S_PER_INPUT_FACE = 0.55e-6
"""One face of the segmented mesh (its search tree, the envelope's k-d tree)."""
BYTES_PER_FINE_VOXEL = 14.0
"""Peak bytes per voxel of the final remesh's grid (mask, two labellings, blurred field)."""
BYTES_PER_SHELL_VOXEL = 5.0
"""Peak bytes per voxel of the solidify grid (one float32 field and the narrow band)."""
SHELL_FACES_PER_INPUT_FACE = 3.2
"""Faces of the shell per face of the segmented mesh (001_RI: 425 k in, 1.36 M out), when its area
is not given."""
SHELL_FACES_PER_AREA = 3.1
"""Faces of the shell per (area of the segmented mesh / shell voxel^2): 001_RI, 108,554 mm^2 at 0.5 mm."""
BYTES_PER_SHELL_FACE = 800.0
"""Peak bytes per shell face while it is made and checked (mesh, edges, ray scene): 001_RI's checks
took 1.1 GB for 1.36 M faces; a pelvis with both femurs (1.15 M faces in) peaked at 3.5 GB."""


@dataclass
class FilterCost:
    """The estimated cost of filtering one model, and where it comes from."""

    seconds: float
    memory_mb: float
    size_mm: tuple[float, float, float]
    fine_voxels: int
    input_faces: int

    def refusal(self) -> str | None:
        """Why the run is refused (one sentence with what to do), or None when it may start."""
        size = " x ".join(f"{v:.0f}" for v in self.size_mm)
        if self.seconds <= MAX_FILTER_S and self.memory_mb <= MAX_FILTER_MB:
            return None
        what = (
            f"about {self.seconds / 60:.0f} minutes"
            if self.seconds > MAX_FILTER_S
            else f"about {self.memory_mb / 1024:.1f} GB of memory"
        )
        return (
            f"the segmentation spans {size} mm and would take {what} to filter: crop it to the "
            "hemipelvis you want to print (crop box or scissors, then keep the island), or raise "
            "the resolution"
        )


def _voxels(size_mm: np.ndarray, spacing_mm: float, margin_mm: float = 0.0) -> float:
    return float(np.prod(np.ceil((size_mm + 2 * margin_mm) / spacing_mm) + 7))


def filter_cost(bounds: np.ndarray, n_faces: int, parameters, area_mm2: float | None = None) -> FilterCost:
    """The cost of filtering a segmented mesh with `bounds` [x0, x1, y0, y1, z0, z1] and `n_faces`."""
    p = parameters
    size = np.asarray(bounds, dtype=float).reshape(3, 2) @ np.array([-1.0, 1.0])
    envelope = (p.iterations_before - 1) * _voxels(size, p.envelope_resolution_mm, p.offset_mm)
    working = p.iterations_after * _voxels(size, p.working_resolution_mm)
    fine = _voxels(size, p.resolution_mm)
    shell = _voxels(size, min(p.shell_voxel_mm, p.resolution_mm), p.thickness_mm + 2.0)
    seconds = (
        S_PER_COARSE_VOXEL * (envelope + working)
        + S_PER_FINE_VOXEL * 0.5 * (fine + shell)
        + S_PER_INPUT_FACE * n_faces
    )
    grids = max(BYTES_PER_FINE_VOXEL * fine, BYTES_PER_SHELL_VOXEL * shell)
    h_shell = min(p.shell_voxel_mm, p.resolution_mm)
    shell_faces = (
        SHELL_FACES_PER_INPUT_FACE * n_faces
        if area_mm2 is None
        else SHELL_FACES_PER_AREA * area_mm2 / h_shell**2
    )
    memory_mb = (grids + BYTES_PER_SHELL_FACE * shell_faces) / 2**20
    return FilterCost(
        seconds=seconds,
        memory_mb=memory_mb,
        size_mm=(float(size[0]), float(size[1]), float(size[2])),
        fine_voxels=int(fine),
        input_faces=int(n_faces),
    )


def check_budget(bounds: np.ndarray, n_faces: int, parameters, area_mm2: float | None = None) -> FilterCost:
    """The cost of a run; raises FilterError, before any work, when it is too long or too big."""
    cost = filter_cost(bounds, n_faces, parameters, area_mm2)
    reason = cost.refusal()
    if reason:
        raise FilterError(reason)
    return cost
