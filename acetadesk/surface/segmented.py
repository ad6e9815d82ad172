"""The segmented model M: the segmentation's closed surface, from a grid fine enough for the filter.

At the paper's resolution (voxels of at most `PAPER_VOXEL_MM` = 1.25 mm) M is
`mesh.extract_surface` of the mask as it is. A coarser CT (trauma CTs are often reconstructed at
2-3 mm) is resampled first, because M's light blur is in voxels: at 3 mm voxels it rounds a one or
two voxel thin iliac wing away, and what survives is thinner than the filter's 1 mm working grid can
hold, so the wrap lets go of it and the shell misses it (issue 19: the TotalSegmentator CT's
separated right hemipelvis, 3 mm voxels, had 34% of its outer bone surface more than 2 mm from the
shell, 22% more than 4 mm).

The resampling is shape-based: the mask's signed distance (the Euclidean distance transforms of the
bone and of the background, between voxel centres) is interpolated linearly onto a grid each of
whose axes is cut into whole parts of at most 1.25 mm, and the bone is where it is positive. A
voxel's bone thus keeps its width (a one-voxel wing stays 3 mm thick, its faces halfway to the next
voxel centre), and M follows the voxels' union with its steps rounded. Measured against the other way
(scaling M's blur to 0.45 mm on the coarse grid, so that thin bone is not rounded away there): on
that hemipelvis 11% beyond 2 mm / 3.1% beyond 4 mm against 16% / 5.8%; on 001_RI resampled to 3 mm
voxels 17% / 6.1% against 18% / 7.0% (bench/bench_coverage.py).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from scipy import ndimage

from acetadesk.imaging.volume import Volume
from acetadesk.surface.mesh import extract_surface

PAPER_VOXEL_MM = 1.25
"""The coarsest CT voxel the paper's method asks for (0.5-1.25 mm slices); coarser grids are resampled."""


def fine_factors(spacing_xyz: tuple[float, ...]) -> tuple[int, int, int]:
    """Whole parts each axis (x, y, z) is cut into so that none is longer than `PAPER_VOXEL_MM`."""
    f = [max(1, int(np.ceil(float(s) / PAPER_VOXEL_MM - 1e-6))) for s in spacing_xyz]
    return f[0], f[1], f[2]


def is_coarse(spacing_xyz: tuple[float, ...]) -> bool:
    """True when some axis of the CT is coarser than the paper's 1.25 mm."""
    return max(fine_factors(spacing_xyz)) > 1


def distance_mm(inside: np.ndarray, spacing_kji: np.ndarray) -> np.ndarray:
    """Euclidean distance (mm, float32) of every True voxel's centre to the nearest False one's (0 on
    False); no False voxel beyond the array's border is assumed."""
    try:
        import edt

        return edt.edt(
            np.ascontiguousarray(inside, dtype=np.uint8),
            anisotropy=tuple(float(s) for s in spacing_kji),
            black_border=False,
            parallel=0,
        )
    except ImportError:  # pragma: no cover - edt is a dependency; scipy gives the same field
        from scipy import ndimage

        return ndimage.distance_transform_edt(inside, sampling=spacing_kji)


def _signed_distance(mask: np.ndarray, spacing_kji: np.ndarray) -> np.ndarray:
    """Distance (mm) to the other side, positive in the bone, negative outside (float32)."""
    inside = distance_mm(mask, spacing_kji)
    inside -= distance_mm(~mask, spacing_kji)
    return inside.astype(np.float32, copy=False)


def fine_mask(mask: np.ndarray, reference: Volume) -> tuple[np.ndarray, Volume]:
    """The mask on a grid of at most 1.25 mm (cropped to the bone with a margin) and that grid.

    Returns the inputs unchanged when the CT is already that fine.
    """
    factors = fine_factors(reference.spacing)
    if max(factors) == 1 or not np.any(mask):
        return mask, reference
    f_kji = np.array(factors[::-1])
    spacing_kji = np.asarray(reference.spacing, dtype=float)[::-1]
    kji = np.argwhere(mask)
    pad = 2  # voxels of background all round: the distance field's outside is whole
    lo = kji.min(axis=0) - pad
    hi = kji.max(axis=0) + 1 + pad
    sub = np.zeros(tuple(hi - lo), dtype=bool)
    src_lo, src_hi = np.maximum(lo, 0), np.minimum(hi, mask.shape)
    sub[tuple(slice(a - b, c - b) for a, b, c in zip(src_lo, lo, src_hi, strict=True))] = mask[
        tuple(slice(a, c) for a, c in zip(src_lo, src_hi, strict=True))
    ]
    phi = _signed_distance(sub, spacing_kji)
    # grid_mode: the coarse voxel is an area cut into f parts, the fine voxels' centres inside it
    fine = ndimage.zoom(phi, tuple(f_kji), order=1, grid_mode=True, mode="nearest") > 0
    # fine voxel m lies at coarse index lo + (m + 0.5) / f - 0.5
    first = (lo + 0.5 / f_kji - 0.5)[::-1].astype(float)
    origin = reference.index_to_physical(first[None, :])[0]
    spacing = tuple(float(s) / f for s, f in zip(reference.spacing, factors, strict=True))
    grid = Volume(
        np.broadcast_to(np.int16(0), fine.shape),
        spacing,  # type: ignore[arg-type]
        (float(origin[0]), float(origin[1]), float(origin[2])),
        reference.direction.copy(),
    )
    return fine, grid


def segmented_model(mask: np.ndarray, reference: Volume) -> pv.PolyData:
    """M for the filter: `extract_surface` of the mask, resampled first when the CT is coarse."""
    fine, grid = fine_mask(mask, reference)
    return extract_surface(fine, grid)


def describe_coarse(spacing_xyz: tuple[float, ...]) -> str | None:
    """What a coarse CT means for the model (the Load step's note), or None at the paper's resolution."""
    if not is_coarse(spacing_xyz):
        return None
    worst = max(float(s) for s in spacing_xyz)
    return (
        f"This CT's voxels are up to {worst:.1f} mm; the paper asks for at most {PAPER_VOXEL_MM:g} mm. "
        "Bone thinner than about two voxels (the iliac wing, the pubic rami) may be missing from the "
        "segmentation or only a voxel thick, and fracture gaps narrower than a voxel do not show. "
        "The filter resamples the segmentation to 1 mm first and reports how much of the bone the "
        "shell covers; load a thinner reconstruction of the same scan if there is one."
    )
