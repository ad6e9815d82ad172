"""What a filter run will cost, known before it starts: refuse only what cannot fit, estimate the rest.

The filter's work grows with the voxel grids its remeshes and the solidify lay over the surface (each
the bounding box of the model at one resolution), with the size of the segmented mesh and, for its
memory, with the shell it makes (faces per area at the shell voxel). All are known before the
first stage.
- **Memory** is compared with what this machine has free now (`base.memory_budget.budget_bytes`):
  a run that cannot fit is refused, with a change that does fit, computed by the same estimate (a
  coarser shell: the final remesh and the shell voxel together), or cropping when none does.
- **Time** is an estimate, shown for the user to accept (the window asks before a long run; the
  CLI's `--max-minutes` refuses beyond it, saying what would fit). The rates are fitted to 001_RI's
  stage times on a quiet 2-core machine (about 10 s for its 34 M-voxel final grid, 2026-12-18;
  bench/bench_filter.py), so the estimate is of wall time there.
Issue 19: a fixed 2 GB ceiling refused a 3.1 GB job on a 24 GB machine, and its advice ("raise the
resolution") could not help, since the shell voxel, which sets most of the memory, stayed 0.5 mm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from acetadesk.base.errors import FilterError
from acetadesk.base.memory_budget import budget_bytes, gib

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
BASELINE_BYTES = 300 * 2**20
"""The libraries, the segmented mesh and its search trees beside the grids."""
COARSER_STEPS_MM = (0.6, 0.7, 0.8, 1.0)
"""Shell voxels (and final remesh) tried, in turn, for a run that does not fit; at most G each."""


@dataclass
class FilterCost:
    """The estimated cost of filtering one model, and where it comes from."""

    seconds: float
    memory_mb: float
    size_mm: tuple[float, float, float]
    fine_voxels: int
    input_faces: int

    @property
    def memory_bytes(self) -> float:
        """The estimated peak memory in bytes."""
        return self.memory_mb * 2**20

    def describe(self) -> str:
        """'about 4 min and 2.1 GiB of memory' (the estimate the user is asked to accept)."""
        return f"about {describe_seconds(self.seconds)} and {gib(self.memory_bytes)} of memory"


def describe_seconds(seconds: float) -> str:
    """'40 s', '4 min', '1 h 20 min'."""
    if seconds < 90:
        return f"{max(1, round(seconds))} s"
    minutes = round(seconds / 60)
    return f"{minutes} min" if minutes < 60 else f"{minutes // 60} h {minutes % 60:02d} min"


def _voxels(size_mm: np.ndarray, spacing_mm: float, margin_mm: float = 0.0) -> float:
    return float(np.prod(np.ceil((size_mm + 2 * margin_mm) / spacing_mm) + 7))


def filter_cost(bounds: np.ndarray, n_faces: int, parameters, area_mm2: float | None = None) -> FilterCost:
    """The cost of filtering a segmented mesh with `bounds` [x0, x1, y0, y1, z0, z1] and `n_faces`."""
    p = parameters
    size = np.asarray(bounds, dtype=float).reshape(3, 2) @ np.array([-1.0, 1.0])
    envelope = (p.iterations_before - 1) * _voxels(size, p.envelope_resolution_mm, p.offset_mm)
    working = p.iterations_after * _voxels(size, p.working_resolution_mm)
    fine = _voxels(size, p.resolution_mm)
    h_shell = min(p.shell_voxel_mm, p.resolution_mm)
    shell = _voxels(size, h_shell, p.thickness_mm + 2.0)
    seconds = (
        S_PER_COARSE_VOXEL * (envelope + working)
        + S_PER_FINE_VOXEL * 0.5 * (fine + shell)
        + S_PER_INPUT_FACE * n_faces
    )
    grids = max(BYTES_PER_FINE_VOXEL * fine, BYTES_PER_SHELL_VOXEL * shell)
    shell_faces = (
        SHELL_FACES_PER_INPUT_FACE * n_faces
        if area_mm2 is None
        else SHELL_FACES_PER_AREA * area_mm2 / h_shell**2
    )
    memory_mb = (BASELINE_BYTES + grids + BYTES_PER_SHELL_FACE * shell_faces) / 2**20
    return FilterCost(
        seconds=seconds,
        memory_mb=memory_mb,
        size_mm=(float(size[0]), float(size[1]), float(size[2])),
        fine_voxels=int(fine),
        input_faces=int(n_faces),
    )


def coarser_fit(bounds: np.ndarray, n_faces: int, parameters, area_mm2: float | None, fits) -> tuple | None:
    """(parameters, cost) of the first coarser shell (`COARSER_STEPS_MM`, at most G) for which
    `fits(cost)` holds, or None."""
    for h in COARSER_STEPS_MM:
        if h <= min(parameters.resolution_mm, parameters.shell_voxel_mm) + 1e-9 or h > parameters.gap_mm:
            continue
        trial = replace(parameters, resolution_mm=h, shell_voxel_mm=h)
        cost = filter_cost(bounds, n_faces, trial, area_mm2)
        if fits(cost):
            return trial, cost
    return None


def _coarser_words(trial, cost: FilterCost) -> str:
    # field names: the CLI turns them into its options, the window into its labels
    return (
        f"a coarser shell fits: resolution_mm and shell_voxel_mm {trial.resolution_mm:g} "
        f"({cost.describe()}; fracture gaps of G and more still open)"
    )


def check_budget(
    bounds: np.ndarray,
    n_faces: int,
    parameters,
    area_mm2: float | None = None,
    max_seconds: float | None = None,
) -> FilterCost:
    """The cost of a run; raises FilterError, before any work, when it cannot fit the memory free now
    or (with `max_seconds`) would take longer; the message says what would fit."""
    cost = filter_cost(bounds, n_faces, parameters, area_mm2)
    free = float(budget_bytes())
    size = " x ".join(f"{v:.0f}" for v in cost.size_mm)
    if cost.memory_bytes > free:
        fit = coarser_fit(bounds, n_faces, parameters, area_mm2, lambda c: c.memory_bytes <= free)
        options = [_coarser_words(*fit)] if fit else []
        options.append("crop the segmentation to the hemipelvis you want to print (crop box or scissors)")
        raise FilterError(
            f"the segmentation spans {size} mm and its filter would need about {gib(cost.memory_bytes)} "
            f"of memory, but {gib(free)} is free now: " + "; or ".join(options) + "; or close other programs"
        )
    if max_seconds is not None and cost.seconds > max_seconds:
        fit = coarser_fit(bounds, n_faces, parameters, area_mm2, lambda c: c.seconds <= max_seconds)
        options = [f"allow it: max_minutes {np.ceil(cost.seconds / 60 * 10) / 10:g}"]
        if fit:
            options.append(_coarser_words(*fit))
        options.append("crop the segmentation to the hemipelvis you want to print")
        raise FilterError(
            f"the segmentation spans {size} mm and its filter would take about "
            f"{describe_seconds(cost.seconds)} (an estimate for 2 cores), more than the "
            f"{describe_seconds(max_seconds)} allowed: " + "; or ".join(options)
        )
    return cost


M_FACES_PER_AREA = 3.2
"""Faces of the segmented model M per (area / M's voxel^2): 001_RI, 425 k faces, 108,554 mm^2 at
0.863 x 0.863 x 1.0 mm."""
ASK_ABOVE_S = 60.0
"""The window asks before a filter estimated to take longer than this."""


def _m_faces(area_mm2: float, spacing_xyz: tuple[float, ...]) -> int:
    """Faces M will have: its voxel is the CT's, cut to at most 1.25 mm (`segmented.fine_factors`)."""
    from acetadesk.surface.segmented import fine_factors

    fine = [float(s) / f for s, f in zip(spacing_xyz, fine_factors(spacing_xyz), strict=True)]
    return int(M_FACES_PER_AREA * area_mm2 / float(np.prod(fine)) ** (2.0 / 3.0))


def estimate_for_segmentation(
    bounds: np.ndarray, area_mm2: float, spacing_xyz: tuple[float, ...], parameters
) -> FilterCost:
    """The cost of filtering a segmentation known by a surface of it (the window's 3D preview): its
    bounds and area, and the CT's voxel."""
    return filter_cost(np.asarray(bounds), _m_faces(area_mm2, spacing_xyz), parameters, area_mm2)


def segmentation_refusal(
    bounds: np.ndarray, area_mm2: float, spacing_xyz: tuple[float, ...], parameters
) -> str | None:
    """Why the filter of that segmentation cannot start now (no memory for it), with what fits; or None."""
    try:
        check_budget(np.asarray(bounds), _m_faces(area_mm2, spacing_xyz), parameters, area_mm2)
    except FilterError as exc:
        return str(exc)
    return None


def window_question(cost: FilterCost) -> str | None:
    """The window's question before a long run ('about 4 min ...: make the shell now?'), or None."""
    if cost.seconds <= ASK_ABOVE_S:
        return None
    return (
        f"The filter will take {cost.describe()} (an estimate for a 2-core machine; "
        f"{gib(budget_bytes())} is free). Make the shell now?"
    )
