"""Known-motion ground truth for the reduction: an unbroken bone broken by planes, each piece moved.

The pieces are the bone's voxels on either side of planes through its centre; each piece is then
moved by its own rigid motion (a turn about its centre, then a shift) and resampled onto the CT grid.
Registering the moved pieces onto the unbroken bone must then undo the motions between the pieces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk

from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid


@dataclass
class BrokenBone:
    """Pieces of a bone moved by known motions."""

    labels: np.ndarray
    """The moved pieces on the CT grid (label k = piece k, 0 elsewhere)."""
    motions: dict[int, np.ndarray]
    """Label to the 4x4 motion that took the piece from its place in the bone to where it lies now."""
    pieces: dict[int, np.ndarray]
    """Label to a sample of the piece's bone (voxel centres, mm) in its place in the bone."""


def cut_by_planes(mask: np.ndarray, volume: Volume, normals: list[np.ndarray]) -> np.ndarray:
    """Labels 1..n: the bone cut by planes through its centre, the largest piece labelled 1.

    One plane gives two pieces; two planes give up to four sectors, of which the two on one side of
    the first plane stay together, so two planes give three pieces.
    """
    kji = np.argwhere(mask)
    xyz = volume.index_to_physical(kji[:, ::-1].astype(float))
    centre = xyz.mean(axis=0)
    side = [(xyz - centre) @ (np.asarray(n) / np.linalg.norm(n)) > 0 for n in normals]
    code = side[0].astype(np.int32)
    if len(side) > 1:
        code = np.where(side[0], 1 + side[1].astype(np.int32), 0)
    counts = np.bincount(code)
    order = np.argsort(-counts)
    relabel = np.zeros(len(counts), dtype=np.int16)
    relabel[order] = np.arange(1, len(counts) + 1)
    out = np.zeros(mask.shape, dtype=np.int16)
    out[tuple(kji.T)] = relabel[code]
    return out


def random_motion(
    rng: np.random.Generator, centre: np.ndarray, mm=(2.0, 10.0), deg=(2.0, 10.0)
) -> np.ndarray:
    """A turn of `deg` degrees about a random axis through `centre`, then a shift of `mm` mm."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift /= np.linalg.norm(shift)
    angle = np.radians(rng.uniform(*deg))
    return rigid.motion(rigid.rotation(axis * angle), shift * rng.uniform(*mm), centre)


def move_piece(
    piece: np.ndarray, volume: Volume, m: np.ndarray, margin_mm: float = 25.0
) -> tuple[tuple[slice, ...], np.ndarray]:
    """The piece moved by `m`, resampled (linear, half-share) on a crop of the CT grid: (crop, mask)."""
    nz = [np.flatnonzero(piece.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
    spacing_kji = np.asarray(volume.spacing[::-1])
    box = tuple(
        slice(max(0, int(n[0]) - int(margin_mm / s)), min(size, int(n[-1]) + 1 + int(margin_mm / s)))
        for n, s, size in zip(nz, spacing_kji, piece.shape, strict=True)
    )
    sub = piece[box].astype(np.float32)
    lo_ijk = np.array([b.start for b in box][::-1], dtype=float)
    img = sitk.GetImageFromArray(sub)
    img.SetSpacing(volume.spacing)
    img.SetOrigin(tuple(volume.index_to_physical(lo_ijk)))
    img.SetDirection(tuple(volume.direction.flatten()))
    inv = np.linalg.inv(m)
    t = sitk.AffineTransform(3)
    t.SetMatrix(tuple(inv[:3, :3].flatten()))
    t.SetTranslation(tuple(inv[:3, 3]))
    out = sitk.Resample(img, img, t, sitk.sitkLinear, 0.0, sitk.sitkFloat32)
    return box, sitk.GetArrayFromImage(out) >= 0.5


def broken_bone(
    mask: np.ndarray, volume: Volume, normals: list[np.ndarray], seed: int, sample: int = 4000
) -> BrokenBone:
    """`mask` cut by planes through its centre (`cut_by_planes`), each piece moved by a random
    motion of 2-10 mm and 2-10 degrees (`random_motion`, seeded)."""
    rng = np.random.default_rng(seed)
    cut = cut_by_planes(mask, volume, normals)
    out = np.zeros(mask.shape, dtype=np.int16)
    motions, pieces = {}, {}
    for k in range(1, int(cut.max()) + 1):
        piece = cut == k
        kji = np.argwhere(piece)
        xyz = volume.index_to_physical(kji[:, ::-1].astype(float))
        m = random_motion(rng, xyz.mean(axis=0))
        box, moved = move_piece(piece, volume, m)
        region = out[box]
        region[moved & (region == 0)] = k
        motions[k] = m
        pick = rng.choice(len(xyz), min(sample, len(xyz)), replace=False)
        pieces[k] = xyz[pick]
    return BrokenBone(out, motions, pieces)


def motion_errors(
    recovered: dict[int, np.ndarray], broken: BrokenBone, main: int = 1
) -> dict[int, tuple[float, float]]:
    """Per piece: (mean error over its bone in mm, error angle in degrees) of its motion relative to
    the main piece: recovered r_k after true m_k should equal r_main after m_main."""
    ref = recovered[main] @ broken.motions[main]
    out = {}
    for k, m_true in broken.motions.items():
        e = rigid.relative(ref, recovered[k] @ m_true)
        out[k] = (rigid.displacement_mm(e, broken.pieces[k]), rigid.angle_deg(e))
    return out
