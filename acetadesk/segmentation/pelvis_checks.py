"""Is this a pelvis, is the chosen side in view, does the kept bone make sense? Said before "kept".

`separate` keeps a hemipelvis only when these agree; otherwise it refuses in one sentence that says
what was found (which side is in view, what the bone looks like) and what to do. Arrays are the
working grid of `separate` ([z, y, x] in the pelvis frame, x towards the patient's left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from acetadesk.base.errors import SegmentationError
from acetadesk.segmentation.pelvis_anatomy import _fit_sphere

MIN_SPACING_MM, MAX_SPACING_MM = 0.1, 6.0
"""Voxel sizes the separation works with (a pelvis CT is 0.5-5 mm)."""
MAX_BOX_SHARE = 0.5
"""Bone fills at most this share of its bounding box; a solid block is no skeleton."""
HEMIPELVIS_CM3 = (80.0, 400.0)
"""A hemipelvis is about this much bone above 250 HU (the shared cases: 100-160 cm3)."""
CUP_RADIUS_MM = (18.0, 34.0)
CUP_MIN_COVER = 0.30
"""An empty acetabulum: from its centre, this share of directions meets bone at the cup's radius."""
CUP_MAX_SPREAD_MM = 4.0
CUP_CANDIDATES = 16
"""Distinct hollows tried as a cup's centre, most bone round them first."""
COARSE_MM = 4.5
"""Candidates for a cup's centre are looked for on a grid this coarse; rays check them on the fine one."""


@dataclass(frozen=True)
class Cup:
    """An acetabulum without its femoral head: centre (working indices), radius, the dome direction
    (unit, z y x: from the centre into the bone) and the share of directions it covers."""

    centre_zyx: np.ndarray
    radius_mm: float
    dome_zyx: np.ndarray
    cover: float


def check_grid(spacing_xyz) -> None:
    """Refuse voxel sizes no pelvis CT has (the separation's working grid needs 0.1-6 mm)."""
    for s in spacing_xyz:
        if not (MIN_SPACING_MM <= float(s) <= MAX_SPACING_MM):
            shown = " x ".join(f"{float(v):g}" for v in spacing_xyz)
            raise SegmentationError(
                f"this CT's voxels are {shown} mm: the separation needs voxels of "
                f"{MIN_SPACING_MM:g}-{MAX_SPACING_MM:g} mm (a pelvis CT); check the file's spacing"
            )


def check_solid_block(mask: np.ndarray) -> None:
    """Refuse a segmentation that fills its box (a threshold below bone, or a block of one value)."""
    nz = [np.flatnonzero(mask.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
    box = tuple(slice(int(n[0]), int(n[-1]) + 1) for n in nz)
    share = float(np.count_nonzero(mask[box])) / float(np.prod([b.stop - b.start for b in box]))
    if share > MAX_BOX_SHARE:
        raise SegmentationError(
            f"the segmentation fills {share:.0%} of its box: a solid block, not a skeleton; threshold "
            "the bone (200-350 HU) of a pelvis CT"
        )


def looks_like_skull(bone: np.ndarray, spacing: np.ndarray) -> bool:
    """A skull: bone surrounding a large enclosed space in most axial slices."""
    enclosed = 0
    step = max(1, round(float(3.0 / spacing[0])))  # every 3 mm is enough to tell
    slices = [k for k in range(0, bone.shape[0], step) if bone[k].any()]
    for k in slices:
        filled = ndimage.binary_fill_holes(bone[k])
        if (filled & ~bone[k]).sum() > 0.5 * filled.sum():
            enclosed += 1
    return enclosed > 0.5 * max(len(slices), 1)


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(phi), np.sin(phi) * np.sin(theta), np.sin(phi) * np.cos(theta)], axis=1)


def find_empty_cup(bone: np.ndarray, spacing: np.ndarray) -> Cup | None:
    """The deepest bony cup of acetabular size in the bone (no femoral head in it), or None.

    Candidates are air points as far from bone as a cup's radius with the most bone in a shell
    around them; a cup is kept when rays from its centre meet bone at one radius over a wide angle.
    """
    f = [max(1, round(float(COARSE_MM / s))) for s in spacing]
    pad = [(0, (-n) % k) for n, k in zip(bone.shape, f, strict=True)]
    b = np.pad(bone, pad) if any(p[1] for p in pad) else bone
    z, y, x = (n // k for n, k in zip(b.shape, f, strict=True))
    coarse = b.reshape(z, f[0], y, f[1], x, f[2]).mean(axis=(1, 3, 5), dtype=np.float32) >= 0.2
    cs = spacing * np.asarray(f)
    if coarse.sum() < 100:
        return None
    air = ndimage.distance_transform_edt(~coarse, sampling=cs)
    lo, hi = CUP_RADIUS_MM
    ok = (air >= lo - 2.0) & (air <= hi)
    if not ok.any():
        return None
    # bone in a shell of the cup's size around each point (FFT correlation with a shell)
    r = int(np.ceil((hi + 6.0) / cs.min()))
    zz, yy, xx = np.meshgrid(*[np.arange(-r, r + 1) * s for s in cs], indexing="ij")
    dist = np.sqrt(zz**2 + yy**2 + xx**2)
    shell = ((dist >= lo) & (dist <= hi + 6.0)).astype(np.float32)
    count = _correlate(coarse.astype(np.float32), shell)
    score = np.where(ok, count, 0.0)
    dirs = _fibonacci(240)
    fine_of = np.asarray(f, dtype=float)
    best: Cup | None = None
    tried: list[np.ndarray] = []
    for flat in np.argsort(score.ravel())[::-1][:4000]:
        if score.flat[flat] <= 0 or len(tried) >= CUP_CANDIDATES:
            break
        at = np.asarray(np.unravel_index(flat, score.shape), dtype=float)
        if any(np.linalg.norm((at - t) * cs) < CUP_RADIUS_MM[0] for t in tried):
            continue  # one candidate per hollow: the next ones elsewhere (both acetabula, not one twice)
        tried.append(at)
        c = (at + 0.5) * fine_of - 0.5
        cup = _cup_at(bone, spacing, c, float(air.flat[flat]), dirs)
        if cup is not None and (best is None or cup.cover > best.cover):
            best = cup
    return best


def _correlate(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The sum of `image` under the (symmetric, odd-sized) `kernel` centred at each voxel, by FFT
    (numpy's: scipy.signal alone takes seconds to import)."""
    shape = [n + k - 1 for n, k in zip(image.shape, kernel.shape, strict=True)]
    axes = (0, 1, 2)
    spectrum = np.fft.rfftn(image, shape, axes) * np.fft.rfftn(kernel, shape, axes)
    full = np.fft.irfftn(spectrum, shape, axes)
    start = [k // 2 for k in kernel.shape]
    return full[tuple(slice(a, a + n) for a, n in zip(start, image.shape, strict=True))]


def _first_hits(bone: np.ndarray, cs: np.ndarray, c: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Per ray from `c` (working indices) the distance (mm) to the first bone, NaN when none."""
    step = 0.5 * float(cs.min())
    radii = np.arange(step, CUP_RADIUS_MM[1] + 12.0, step)
    pts = c[None, None, :] * cs + radii[None, :, None] * dirs[:, None, :]
    idx = np.rint(pts / cs).astype(int)
    inside = np.all((idx >= 0) & (idx < np.asarray(bone.shape)), axis=-1)
    idx = np.clip(idx, 0, np.asarray(bone.shape) - 1)
    prof = bone[idx[..., 0], idx[..., 1], idx[..., 2]] & inside
    return np.where(prof.any(axis=1), radii[np.argmax(prof, axis=1)], np.nan)


def _cup_at(bone: np.ndarray, cs: np.ndarray, c: np.ndarray, depth_mm: float, dirs: np.ndarray) -> Cup | None:
    """The cup round `c` (working indices, spacing `cs`): a sphere fitted to where rays first meet
    bone, moved to its centre a few times; kept when bone lies at that radius over a wide angle."""
    spread = max(CUP_MAX_SPREAD_MM, 1.5 * float(cs.max()))
    radius = depth_mm
    for _ in range(5):
        first = _first_hits(bone, cs, c, dirs)
        hit = np.isfinite(first)
        if hit.sum() < 20:
            return None
        med = float(np.median(first[hit]))
        keep = hit & (np.abs(first - med) <= 2.0 * spread)
        if keep.sum() < 20:
            return None
        centre_mm, radius = _fit_sphere(c * cs + first[keep, None] * dirs[keep])
        if not (np.isfinite(radius) and CUP_RADIUS_MM[0] - 6.0 <= radius <= CUP_RADIUS_MM[1] + 6.0):
            return None
        moved = float(np.linalg.norm(centre_mm - c * cs))
        c = centre_mm / cs
        if not np.all((c >= 0) & (c < np.asarray(bone.shape))):
            return None
        if moved < 0.5 * float(cs.min()):
            break
    margin = 0.5 * radius / cs  # half the sphere out of the CT is no cup that can be judged
    if np.any(c < margin) or np.any(c > np.asarray(bone.shape) - 1 - margin):
        return None
    first = _first_hits(bone, cs, c, dirs)
    near = np.isfinite(first) & (np.abs(first - radius) <= spread)
    cover = float(near.mean())
    if cover < CUP_MIN_COVER or not (CUP_RADIUS_MM[0] <= radius <= CUP_RADIUS_MM[1]):
        return None
    dome = dirs[near].mean(axis=0)
    norm = float(np.linalg.norm(dome))
    if norm < 0.3:  # bone all round: an enclosed space (a skull, a canal), not a cup open to one side
        return None
    return Cup(c, float(radius), dome / norm, cover)


def side_in_view(cup_dome_x: float) -> str:
    """The side a lone hemipelvis belongs to, from its acetabulum: the cup's dome points medially."""
    return "right" if cup_dome_x > 0 else "left"


def refuse_other_side(lone: str, side: str, found: str) -> None:
    """One hemipelvis in view and it is not the chosen one: say which is."""
    if lone != side:
        raise SegmentationError(
            f"only the patient's {lone} hemipelvis is in this CT ({found}); there is no {side} one to "
            f"keep: choose the {lone} side or load a CT with both"
        )


def check_kept(kept_cm3: float, centroid_lateral_mm: float | None, side: str) -> None:
    """Refuse a kept 'hemipelvis' of no hemipelvis's size, or one on the wrong side of the midline."""
    lo, hi = HEMIPELVIS_CM3
    if not (lo <= kept_cm3 <= hi):
        what = "too little" if kept_cm3 < lo else "too much"
        raise SegmentationError(
            f"the {side} hemipelvis found holds {kept_cm3:,.0f} cm3 of bone, {what} for a hemipelvis "
            f"({lo:.0f}-{hi:.0f} cm3): this is not a pelvis CT, or check the threshold"
        )
    if centroid_lateral_mm is not None and centroid_lateral_mm < 20.0:
        raise SegmentationError(
            f"the bone kept as the {side} hemipelvis does not lie on the patient's {side} "
            f"({centroid_lateral_mm:.0f} mm from the midline): check the CT's orientation"
        )
