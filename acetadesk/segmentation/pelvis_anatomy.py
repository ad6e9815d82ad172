"""Landmarks of a bony pelvis found by classical image analysis: mid-sagittal plane, femoral heads.

Everything here works on the coarse working grid of `separate` (arrays [z, y, x] in the patient
frame, x towards the patient's left) and returns positions in that grid's voxel indices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

log = logging.getLogger(__name__)

SYMMETRY_MIN_SCORE = 0.45
"""Overlap of the bone with its mirror image below which the image is taken to hold one side only."""
BILATERAL_BALANCE = 0.7
"""The shorter half of a whole pelvis reaches at least this share as far from the midline."""
BILATERAL_MIN_REACH_MM = 85.0
"""Each half of a whole pelvis reaches this far from its midline (a pelvis is 190 mm wide or more;
a lone hip bone, about 160 mm wide, mirrors onto itself about its own middle)."""
HEAD_MIN_RADIUS_MM = 17.0
HEAD_MAX_RADIUS_MM = 34.0
HEAD_MIN_SOLID_MM = 12.0
"""A femoral head (marrow filled) is at least this deep at its centre."""
SMALL_HOLE_CM2 = 25.0
"""Holes in an axial slice up to this area are marrow (a femoral head's is about 15 cm2)."""
HEAD_MIN_GAP_RAYS = 0.25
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
    cup_centre_zyx: np.ndarray | None = None
    """Centre (working indices) and radius (mm) of the cup's surface, fitted where a joint space shows."""
    cup_radius_mm: float = 0.0


def find_midline(bone: np.ndarray, spacing_zyx: np.ndarray) -> Midline:
    """The mid-sagittal plane of the bone by mirror symmetry in 3D (not the image centre)."""
    step = [max(1, round(3.0 / s)) for s in spacing_zyx]
    coarse = bone[:: step[0], :: step[1], :]
    tolerant = ndimage.binary_dilation(coarse, iterations=2).astype(np.float32)
    coarse = coarse.astype(np.float32)
    nx = bone.shape[2]
    cols = np.flatnonzero(coarse.any(axis=(0, 1)))
    if cols.size == 0:
        return Midline(nx / 2.0, 0.0, False)
    lo, hi = cols[0], cols[-1]
    total = float(coarse.sum())
    # overlap with the mirror about every plane at once: a correlation along x (by FFT)
    n = 2 * nx
    spectrum = (np.fft.rfft(coarse, n=n, axis=2) * np.fft.rfft(tolerant, n=n, axis=2)).sum(axis=(0, 1))
    overlap = np.fft.irfft(spectrum, n=n)
    span = hi - lo
    first, last = max(0, int(lo + hi - 0.6 * span)), min(n - 1, int(lo + hi + 0.6 * span))
    best_s = first + int(np.argmax(overlap[first : last + 1]))
    best = float(overlap[best_s])
    symmetry = best / max(total, 1.0)
    x0 = best_s / 2.0
    # both halves must reach as far out: a lone hemipelvis mirrors onto itself about its own cup
    reach_left, reach_right = (hi - x0) * spacing_zyx[2], (x0 - lo) * spacing_zyx[2]
    balanced = min(reach_left, reach_right) >= BILATERAL_BALANCE * max(reach_left, reach_right)
    bilateral = (
        symmetry >= SYMMETRY_MIN_SCORE and balanced and min(reach_left, reach_right) >= BILATERAL_MIN_REACH_MM
    )
    return Midline(x0, symmetry, bilateral)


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


def _gap_runs(prof: np.ndarray, radii: np.ndarray, lo: float, hi: float, max_gap_mm: float):
    """Per ray, the runs of non-bone between two stretches of bone: list of (start, end) radii."""
    out = []
    for p in prof:
        edges = np.flatnonzero(np.diff(p.astype(np.int8)))
        runs = []
        for e in edges:
            if p[e] and not p[e + 1]:  # bone ends at radii[e + 1]
                back = np.flatnonzero(p[e + 1 :])
                if back.size:
                    r0, r1 = radii[e + 1], radii[e + 1 + back[0]]
                    if lo <= r0 <= hi and r1 - r0 <= max_gap_mm:
                        runs.append((r0, r1))
        out.append(runs)
    return out


def _joint_at(runs, radius_mm: float, tol_mm: float):
    """Per ray the gap nearest `radius_mm` (within `tol_mm`): exit and entry radii (nan: none)."""
    exit_r = np.full(len(runs), np.nan)
    entry_r = np.full(len(runs), np.nan)
    for i, rr in enumerate(runs):
        if rr:
            r0, r1 = min(rr, key=lambda g: abs(g[0] - radius_mm))
            if abs(r0 - radius_mm) <= tol_mm:
                exit_r[i], entry_r[i] = r0, r1
    return exit_r, entry_r


def _mode_radius(runs, step: float) -> float:
    starts = np.array([g[0] for rr in runs for g in rr])
    if starts.size == 0:
        return float("nan")
    hist, edges = np.histogram(starts, bins=np.arange(starts.min(), starts.max() + 2 * step, 2 * step))
    smooth = np.convolve(hist, [1, 2, 1], mode="same")
    i = int(np.argmax(smooth))
    return float(0.5 * (edges[i] + edges[i + 1]))


def find_femoral_head(
    bone: np.ndarray,
    solid_edt_mm: np.ndarray,
    spacing_zyx: np.ndarray,
    region: np.ndarray,
    medial_x: float = 1.0,
    min_gap_share: float = HEAD_MIN_GAP_RAYS,
) -> FemoralHead | None:
    """The femoral head inside `region`: the thickest bone there, kept only if a joint space surrounds it.

    The sphere is fitted to where the head's bone ends along rays from the thickest point; a hip is
    accepted when enough rays cross a thin gap back into bone (the cup) at a consistent radius.
    """
    spacing = np.asarray(spacing_zyx, dtype=float)
    edt = np.where(region, solid_edt_mm, 0.0)
    flat = int(np.argmax(edt))
    r0 = float(edt.flat[flat])
    log.debug("head search: thickest bone %.1f mm", r0)
    if r0 < HEAD_MIN_SOLID_MM:
        return None
    c = np.asarray(np.unravel_index(flat, edt.shape), dtype=float) * spacing
    dirs = _fibonacci_sphere(300)
    step = 0.5 * float(spacing.min())
    radii = np.arange(0.0, HEAD_MAX_RADIUS_MM * 1.6, step)
    max_gap = max(6.0, 2.5 * float(spacing.max()))
    tol = max(3.0, 1.5 * float(spacing.max()))
    radius = float("nan")
    for _ in range(4):
        prof = _ray_profiles(bone, c, spacing, radii, dirs)
        runs = _gap_runs(prof, radii, 0.4 * HEAD_MIN_RADIUS_MM, 1.4 * HEAD_MAX_RADIUS_MM, max_gap)
        guess = _mode_radius(runs, step) if not np.isfinite(radius) else radius
        exit_r, entry_r = _joint_at(runs, guess, tol)
        gap = np.isfinite(exit_r)
        if gap.sum() < 12:
            log.debug("head search: %d rays cross a gap", int(gap.sum()))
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
    runs = _gap_runs(prof, radii, 0.4 * HEAD_MIN_RADIUS_MM, 1.4 * HEAD_MAX_RADIUS_MM, max_gap)
    exit_r, entry_r = _joint_at(runs, radius, tol)
    gap = np.isfinite(exit_r)
    share = float(gap.mean())
    residual = float(np.median(np.abs(exit_r[gap] - radius))) if gap.any() else np.inf
    log.debug("head candidate r0 %.1f radius %.1f share %.2f residual %.2f", r0, radius, share, residual)
    if not (HEAD_MIN_RADIUS_MM <= radius <= HEAD_MAX_RADIUS_MM) or share < min_gap_share:
        return None
    if residual > HEAD_MAX_RESIDUAL_MM:
        return None
    centre_idx = c / spacing
    if not np.all((centre_idx >= 0) & (centre_idx < np.asarray(bone.shape))):
        return None
    widths = entry_r[gap] - exit_r[gap]
    split = radius + 0.5 * float(np.median(widths))
    dome = _dome(dirs[gap], _towards_cup(bone, c, spacing, split), medial_x)
    angles = np.degrees(np.arccos(np.clip(dirs[gap] @ dome, -1, 1)))
    coverage = float(np.percentile(angles, 95)) + 8.0
    cup_pts = c + entry_r[gap, None] * dirs[gap]
    cup_c, cup_r = _fit_sphere(cup_pts)
    if np.linalg.norm(cup_c - c) > 8.0 or not (radius < cup_r < radius + 8.0):
        cup_c, cup_r = c, split + 0.5 * float(np.median(widths))
    return FemoralHead(
        centre_idx, float(radius), split, dome, min(coverage, 100.0), share, cup_c / spacing, float(cup_r)
    )


DOME_PRIOR_ZYX = np.array([0.65, 0.2, 0.73])
"""The cup's dome seen from the head: superior, a little posterior, medial (x sign per side)."""
DOME_MAX_OFF_DEG = 50.0


def _dome(gap_dirs: np.ndarray, mass_dir: np.ndarray | None, medial_x: float) -> np.ndarray:
    """The direction of the cup's dome: from the rays that cross the joint space, else from the
    bone around the head, else the anatomical prior; each must agree with the prior."""
    prior = DOME_PRIOR_ZYX * np.array([1.0, 1.0, medial_x])
    prior /= np.linalg.norm(prior)
    rays = gap_dirs.mean(axis=0)
    rays /= np.linalg.norm(rays) + 1e-9
    for v in (rays, mass_dir):
        if v is not None and np.degrees(np.arccos(np.clip(v @ prior, -1, 1))) <= DOME_MAX_OFF_DEG:
            return v
    return prior


def _towards_cup(
    bone: np.ndarray, c_mm: np.ndarray, spacing: np.ndarray, split_mm: float
) -> np.ndarray | None:
    """Unit vector from the head's centre to the cup: the mean direction of the bone just outside the
    head (the cup's shell holds far more bone than the neck does)."""
    reach = split_mm + 15.0
    lo = np.maximum(np.floor((c_mm - reach) / spacing).astype(int), 0)
    hi = np.minimum(np.ceil((c_mm + reach) / spacing).astype(int) + 1, np.asarray(bone.shape))
    sub = bone[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    pts = (np.argwhere(sub) + lo) * spacing - c_mm
    r = np.linalg.norm(pts, axis=1)
    shell = (r > split_mm + 1.0) & (r < reach)
    if shell.sum() < 10:
        return None
    v = (pts[shell] / r[shell, None]).mean(axis=0)
    return v / (np.linalg.norm(v) + 1e-9)


def solid_bone_edt(bone: np.ndarray, spacing_zyx: np.ndarray) -> np.ndarray:
    """Distance (mm) to the outside of the bone with its marrow filled: thick bones stand out.

    Marrow is a hole of an axial slice smaller than `SMALL_HOLE_CM2` (the pelvic ring is larger).
    """
    solid = bone.copy()
    pixel_cm2 = spacing_zyx[1] * spacing_zyx[2] / 100.0
    for k in range(bone.shape[0]):
        if not bone[k].any():
            continue
        holes, n = ndimage.label(~bone[k])
        if n < 2:
            continue
        sizes = np.bincount(holes.ravel())
        border = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
        small = sizes * pixel_cm2 <= SMALL_HOLE_CM2
        small[0] = False
        small[border] = False
        solid[k] |= small[holes]
    return ndimage.distance_transform_edt(solid, sampling=spacing_zyx).astype(np.float32)
