"""The pelvis's own frame: its mirror plane found by a search over rotation as well as position.

A patient turned on the table (or a CT stored on an oblique grid) shows the pelvis rotated in the
scanner's axes; `separate` reasons in the patient's axes (lateral, posterior, superior), so it first
finds the plane the bone mirrors best about. The bone is sampled as points on a coarse grid; the
cost of a plane is the mean distance (capped) from each mirrored point to the nearest bone, read
off one distance map. Normals within `MAX_TILT_DEG` of the grid's x axis are searched on a grid of
yaw and roll, the position for each from the points' projection, then the best few are refined.
The frame's other axes keep the scanner's posterior direction as nearly as they can (pitch about
the left-right axis changes nothing the separation needs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

COARSE_MM = 3.5
"""Voxel size of the grid the plane is searched on."""
MAX_TILT_DEG = 45.0
"""The search covers normals this far from the grid's x axis (beyond, the nearest axis is another)."""
CAP_MM = 15.0
MAX_POINTS = 4000
SAME_FRAME_DEG = 3.0
"""A plane this close to the grid's own x axis is taken as that axis: no resampling (the anatomy
rules hold a few degrees off, and a 3 mm CT keeps its one-voxel joint spaces unblended)."""


@dataclass(frozen=True)
class SymmetryPlane:
    """A mirror plane in a grid's mm coordinates (z, y, x): unit `normal_zyx` (x component > 0),
    points p with normal . p = offset_mm; `cost_mm` the mean capped mirror distance."""

    normal_zyx: np.ndarray
    offset_mm: float
    cost_mm: float

    @property
    def tilt_deg(self) -> float:
        """Angle between the normal and the grid's x axis."""
        return float(np.degrees(np.arccos(np.clip(abs(self.normal_zyx[2]), 0.0, 1.0))))


def _normal(yaw_deg: float, roll_deg: float) -> np.ndarray:
    """Unit normal (z, y, x) turned from +x by yaw (towards y) and roll (towards z)."""
    y, r = np.radians(yaw_deg), np.radians(roll_deg)
    return np.array([np.sin(r), np.sin(y) * np.cos(r), np.cos(y) * np.cos(r)])


def _coarse(bone: np.ndarray, spacing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = [max(1, round(float(COARSE_MM / s))) for s in spacing]
    pad = [(0, (-n) % k) for n, k in zip(bone.shape, f, strict=True)]
    b = np.pad(bone, pad) if any(p[1] for p in pad) else bone
    z, y, x = (n // k for n, k in zip(b.shape, f, strict=True))
    pooled = b.reshape(z, f[0], y, f[1], x, f[2]).mean(axis=(1, 3, 5), dtype=np.float32) >= 0.25
    return pooled, spacing * np.asarray(f)


def _best_offset(proj: np.ndarray, step: float) -> float:
    """The offset d whose mirror (2d - s) best matches the projections s (a 1D self-correlation)."""
    lo = float(proj.min())
    hist = np.bincount(((proj - lo) / step).astype(int)).astype(float)
    hist = np.convolve(hist, [0.25, 0.5, 0.25], mode="same")
    n = len(hist)
    corr = np.fft.irfft(np.fft.rfft(hist, 2 * n) ** 2, 2 * n)[: 2 * n - 1]
    span = n - 1
    first, last = int(0.2 * span), int(1.8 * span)  # mirror planes inside the bone's middle
    k = first + int(np.argmax(corr[first : last + 1]))
    return lo + 0.5 * k * step + 0.5 * step


def find_symmetry_plane(bone: np.ndarray, spacing_zyx) -> SymmetryPlane | None:
    """The bone's best mirror plane (grid mm coordinates), or None when there is too little bone."""
    spacing = np.asarray(spacing_zyx, dtype=float)
    coarse, cs = _coarse(bone, spacing)
    idx = np.argwhere(coarse)
    if len(idx) < 50:
        return None
    if len(idx) > MAX_POINTS:
        idx = idx[np.random.default_rng(0).choice(len(idx), MAX_POINTS, replace=False)]
    pts = (idx + 0.5) * cs  # mm, (z, y, x) of the coarse voxel centres
    dist = np.minimum(ndimage.distance_transform_edt(~coarse, sampling=cs), CAP_MM).astype(np.float32)

    padded = np.pad(dist, 1, constant_values=CAP_MM)
    flat = padded.ravel()
    strides = np.array([padded.shape[1] * padded.shape[2], padded.shape[2], 1])
    top = np.asarray(padded.shape) - 2.0

    def cost(normal: np.ndarray, offset: float) -> float:
        s = pts @ normal - offset
        g = (pts - 2.0 * s[:, None] * normal[None, :]) / cs + 0.5  # +1 for the pad, -0.5 for centres
        g = np.clip(g, 0.0, top - 1e-3)
        i0 = g.astype(np.intp)
        w = g - i0
        base = i0 @ strides
        total = np.zeros(len(g))
        for corner in range(8):  # trilinear, by hand (map_coordinates costs 10x more per call)
            bits = [(corner >> a) & 1 for a in range(3)]
            wt = np.prod([w[:, a] if b else 1.0 - w[:, a] for a, b in enumerate(bits)], axis=0)
            total += wt * flat[base + int(np.dot(bits, strides))]
        return float(total.mean())

    step = float(cs.min())
    candidates = []
    angles = np.arange(-MAX_TILT_DEG, MAX_TILT_DEG + 1e-6, 9.0)
    for yaw in angles:
        for roll in angles:
            n = _normal(yaw, roll)
            d = _best_offset(pts @ n, step)
            candidates.append((cost(n, d), yaw, roll, d))
    candidates.sort()
    best = (np.inf, np.zeros(3))
    for _, yaw, roll, d in candidates[:2]:
        value, v = _compass(lambda v: cost(_normal(v[0], v[1]), v[2]), np.array([yaw, roll, d]))
        if value < best[0]:
            best = (value, v)
    yaw, roll, d = best[1]
    return SymmetryPlane(_normal(yaw, roll), float(d), float(best[0]))


def _compass(fun, x: np.ndarray, steps=(4.0, 4.0, 4.0), smallest: float = 0.2) -> tuple[float, np.ndarray]:
    """Compass search: try a step either way along each parameter; halve the steps when none helps."""
    step = np.asarray(steps, dtype=float)
    value = fun(x)
    while step.max() >= smallest:
        moved = False
        for i in range(len(x)):
            for sign in (1.0, -1.0):
                trial = x.copy()
                trial[i] += sign * step[i]
                v = fun(trial)
                if v < value:
                    value, x, moved = v, trial, True
                    break
        if not moved:
            step = step / 2.0
    return value, x


def frame_rotation(plane: SymmetryPlane) -> np.ndarray:
    """Rotation (3x3, z, y, x rows/columns) whose columns are the pelvis frame's z, y, x axes in the
    grid: x the plane's normal, y the grid's posterior direction made perpendicular to it."""
    ex = plane.normal_zyx / np.linalg.norm(plane.normal_zyx)
    ey = np.array([0.0, 1.0, 0.0]) - ex[1] * ex
    ey /= np.linalg.norm(ey)
    # (x, y, z) right-handed: z = x cross y, computed in (x, y, z) order then written as (z, y, x)
    ez_xyz = np.cross(ex[::-1], ey[::-1])
    ez = ez_xyz[::-1]
    return np.stack([ez, ey, ex], axis=1)
