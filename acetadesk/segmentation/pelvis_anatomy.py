"""Landmarks of a bony pelvis found by classical image analysis: mid-sagittal plane, femoral heads.

Everything here works on the coarse working grid of `separate` (arrays [z, y, x] in the patient
frame, x towards the patient's left) and returns positions in that grid's voxel indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

SYMMETRY_MIN_SCORE = 0.45
"""Overlap of the bone with its mirror image below which the image is taken to hold one side only."""
HEAD_MIN_RADIUS_MM = 15.0
HEAD_MAX_RADIUS_MM = 34.0
HEAD_MIN_GAP_RAYS = 0.18
"""Share of rays from the centre that must cross a joint space (bone, gap, bone) to call it a hip."""
HEAD_MAX_RESIDUAL_MM = 2.5


@dataclass(frozen=True)
class Midline:
    """The mid-sagittal plane x = `x_index` (working-grid columns) and how well the bone mirrors."""

    x_index: float
    symmetry: float
    bilateral: bool


@dataclass(frozen=True)
class FemoralHead:
    """A femoral head in its cup: sphere centre (working indices z, y, x), radii in mm."""

    centre_zyx: np.ndarray
    radius_mm: float
    split_radius_mm: float
    """Radius of the middle of the joint space: inside is femur, outside acetabulum."""
    dome_zyx: np.ndarray
    """Unit vector (in mm space, z, y, x) from the centre to the middle of the cup's dome."""
    coverage_deg: float
    """Angle from `dome_zyx` within which the cup covers the head."""
    gap_share: float


def find_midline(bone: np.ndarray, spacing_zyx: np.ndarray) -> Midline:
    """The mid-sagittal plane of the bone by mirror symmetry of its two projections (not the image centre)."""
    pzx = bone.sum(axis=1).astype(np.float32)
    pyx = bone.sum(axis=0).astype(np.float32)
    nx = bone.shape[2]
    cols = np.flatnonzero(pzx.sum(axis=0))
    if cols.size == 0:
        return Midline(nx / 2.0, 0.0, False)
    lo, hi = cols[0], cols[-1]
    total = float(pzx.sum() + pyx.sum())
    best, best_s = 0.0, lo + hi
    span = hi - lo
    for s in range(int(lo + hi - 0.6 * span), int(lo + hi + 0.6 * span) + 1):
        x = np.arange(max(0, s - nx + 1), min(nx, s + 1))
        if x.size == 0:
            continue
        score = float(np.minimum(pzx[:, x], pzx[:, s - x]).sum() + np.minimum(pyx[:, x], pyx[:, s - x]).sum())
        if score > best:
            best, best_s = score, s
    symmetry = best / max(total, 1.0)
    return Midline(best_s / 2.0, symmetry, symmetry >= SYMMETRY_MIN_SCORE)


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(phi), np.sin(phi) * np.sin(theta), np.sin(phi) * np.cos(theta)], axis=1)


def _fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points (mm): centre and radius."""
    a = np.hstack([2 * points, np.ones((len(points), 1))])
    b = (points**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = sol[:3]
    return centre, float(np.sqrt(max(sol[3] + centre @ centre, 0.0)))


def _ray_profiles(bone: np.ndarray, centre_mm: np.ndarray, spacing: np.ndarray, radii: np.ndarray, dirs):
    pts = centre_mm[None, None, :] + radii[None, :, None] * dirs[:, None, :]
    idx = np.rint(pts / spacing).astype(int)
    inside = np.all((idx >= 0) & (idx < np.asarray(bone.shape)), axis=-1)
    idx = np.clip(idx, 0, np.asarray(bone.shape) - 1)
    return bone[idx[..., 0], idx[..., 1], idx[..., 2]] & inside


def _crossings(prof: np.ndarray, radii: np.ndarray, start: float, max_gap_mm: float):
    """Per ray: radius where bone ends after `start`, and where bone starts again within `max_gap_mm`."""
    n = prof.shape[0]
    exit_r = np.full(n, np.nan)
    entry_r = np.full(n, np.nan)
    begin = int(np.searchsorted(radii, start))
    for r in range(n):
        p = prof[r]
        seen = np.flatnonzero(p[begin:]) + begin
        if seen.size == 0:
            continue
        after = np.flatnonzero(~p[seen[0] :]) + seen[0]
        if after.size == 0:
            continue
        e = after[0]
        exit_r[r] = radii[e]
        back = np.flatnonzero(p[e:]) + e
        if back.size and radii[back[0]] - radii[e] <= max_gap_mm:
            entry_r[r] = radii[back[0]]
    return exit_r, entry_r


def find_femoral_head(
    bone: np.ndarray, solid_edt_mm: np.ndarray, spacing_zyx: np.ndarray, region: np.ndarray
) -> FemoralHead | None:
    """The femoral head inside `region`: the thickest bone there, kept only if a joint space surrounds it.

    The sphere is fitted to where the head's bone ends along rays from the thickest point; a hip is
    accepted when enough rays cross a thin gap back into bone (the cup) at a consistent radius.
    """
    spacing = np.asarray(spacing_zyx, dtype=float)
    edt = np.where(region, solid_edt_mm, 0.0)
    flat = int(np.argmax(edt))
    r0 = float(edt.flat[flat])
    if r0 < 0.55 * HEAD_MIN_RADIUS_MM:
        return None
    c = np.asarray(np.unravel_index(flat, edt.shape), dtype=float) * spacing
    dirs = _fibonacci_sphere(300)
    step = 0.5 * float(spacing.min())
    radii = np.arange(0.0, HEAD_MAX_RADIUS_MM * 1.6, step)
    max_gap = max(6.0, 2.5 * float(spacing.max()))
    for _ in range(3):
        prof = _ray_profiles(bone, c, spacing, radii, dirs)
        exit_r, entry_r = _crossings(prof, radii, 0.45 * r0, max_gap)
        ok = np.isfinite(exit_r) & (exit_r <= HEAD_MAX_RADIUS_MM * 1.3)
        gap = ok & np.isfinite(entry_r)
        if gap.sum() < 12:
            return None
        pts = c + exit_r[gap, None] * dirs[gap]
        centre, radius = _fit_sphere(pts)
        res = np.abs(np.linalg.norm(pts - centre, axis=1) - radius)
        keep = res < max(2.0, 1.5 * float(np.median(res)) + spacing.max())
        if keep.sum() >= 12:
            centre, radius = _fit_sphere(pts[keep])
        moved = float(np.linalg.norm(centre - c))
        c = centre
        if moved < 0.5 * float(spacing.min()):
            break
    prof = _ray_profiles(bone, c, spacing, radii, dirs)
    exit_r, entry_r = _crossings(prof, radii, 0.6 * radius, max_gap)
    near = np.isfinite(exit_r) & (np.abs(exit_r - radius) < max(3.0, 1.5 * spacing.max()))
    gap = near & np.isfinite(entry_r)
    share = float(gap.mean())
    residual = float(np.median(np.abs(exit_r[near] - radius))) if near.any() else np.inf
    if not (HEAD_MIN_RADIUS_MM <= radius <= HEAD_MAX_RADIUS_MM) or share < HEAD_MIN_GAP_RAYS:
        return None
    if residual > HEAD_MAX_RESIDUAL_MM:
        return None
    centre_idx = c / spacing
    if not np.all((centre_idx >= 0) & (centre_idx < np.asarray(bone.shape))):
        return None
    widths = entry_r[gap] - exit_r[gap]
    split = radius + 0.5 * float(np.median(widths))
    dome = dirs[gap].mean(axis=0)
    dome /= np.linalg.norm(dome) + 1e-9
    angles = np.degrees(np.arccos(np.clip(dirs[gap] @ dome, -1, 1)))
    coverage = float(np.percentile(angles, 95)) + 8.0
    return FemoralHead(centre_idx, float(radius), split, dome, min(coverage, 110.0), share)


def solid_bone_edt(bone: np.ndarray, spacing_zyx: np.ndarray) -> np.ndarray:
    """Distance (mm) to the outside of the bone with its marrow filled: thick bones stand out."""
    closed = ndimage.binary_closing(bone, ndimage.generate_binary_structure(3, 1), iterations=1)
    solid = ndimage.binary_fill_holes(closed | bone)
    return ndimage.distance_transform_edt(solid, sampling=spacing_zyx).astype(np.float32)
