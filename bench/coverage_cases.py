"""The coverage cases of issue 19 and a second, independent measure of coverage (bench and tests).

Cases (each the segmentation the filter gets, with its grid):
- `totalseg_right`: the TotalSegmentator example CT (3 mm voxels) at 250 HU, the right hemipelvis
  separated (`acetadesk filter ... --side right`, small islands removed as the CLI does);
- `ri_full`: 001_RI (0.86 x 0.86 x 1.0 mm) at 250 HU;
- `ri_3mm`: 001_RI with 3 mm slices: every three 1 mm slices averaged into one (a thick-slice
  reconstruction of the same scan), then 250 HU.

The independent measure shares no code with `acetadesk.surface.coverage`: the outer voxels by
scipy's own morphology (binary closing with a ball of 3 mm, fill holes, bone with a face neighbour
outside), the distances from a dense point sampling of the shell's triangles (corners, edge
midpoints, centroids: no point of a triangle is farther than a quarter of its longest edge from one)
by a k-d tree, instead of nearest vertices refined to exact triangle distances.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
TOTALSEG = SHARED / "totalseg-example" / "example_ct.nii.gz"
RI = SHARED / "pelvic-fracture-001" / "001_RI.nii.gz"
CASES = ("totalseg_right", "ri_3mm", "ri_full")


def thick_slices(volume, per_slice: int = 3):
    """The CT with every `per_slice` slices (k) averaged into one, as a thick-slice reconstruction."""
    from acetadesk.imaging.volume import Volume

    a = np.asarray(volume.array, dtype=np.float32)
    n = a.shape[0] // per_slice
    thick = a[: n * per_slice].reshape(n, per_slice, *a.shape[1:]).mean(axis=1)
    sx, sy, sz = volume.spacing
    # the slab's centre: the middle of its slices
    origin = np.asarray(volume.origin) + volume.direction[:, 2] * sz * (per_slice - 1) / 2
    return Volume(
        np.rint(thick).astype(np.int16),
        (sx, sy, sz * per_slice),
        (float(origin[0]), float(origin[1]), float(origin[2])),
        volume.direction.copy(),
    )


def case_segmentation(name: str):
    """(mask, CT volume) of a case, segmented as the filter gets it."""
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.tasks.headless import SegmentationOptions, segment

    if name == "totalseg_right":
        volume = read_volume_file(TOTALSEG)
        options = SegmentationOptions(lower_hu=250.0, side="right")
    elif name in ("ri_full", "ri_3mm"):
        volume = read_volume_file(RI)
        if name == "ri_3mm":
            volume = thick_slices(volume)
        options = SegmentationOptions(lower_hu=250.0)
    else:
        raise ValueError(f"unknown case {name!r}")
    labelmap, _ = segment(volume, options)
    return np.asarray(labelmap.mask, dtype=bool), volume


def independent_outer_voxels(mask: np.ndarray, spacing_xyz, closing_mm: float = 3.0) -> np.ndarray:
    """[k, j, i] rows of the outer bone voxels, by scipy's morphology on a padded crop."""
    from scipy import ndimage

    sp = np.asarray(spacing_xyz, dtype=float)[::-1]
    r = np.ceil(closing_mm / sp).astype(int)
    g = np.mgrid[-r[0] : r[0] + 1, -r[1] : r[1] + 1, -r[2] : r[2] + 1].astype(float)
    ball = ((g[0] * sp[0]) ** 2 + (g[1] * sp[1]) ** 2 + (g[2] * sp[2]) ** 2) <= closing_mm**2 * (1 + 1e-6)
    kji = np.argwhere(mask)
    lo, hi = kji.min(axis=0), kji.max(axis=0) + 1
    pad = r + 2
    sub = np.pad(mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]], [(p, p) for p in pad])
    closed = ndimage.binary_fill_holes(ndimage.binary_closing(sub, structure=ball))
    outer = sub & ndimage.binary_dilation(~closed)
    return np.argwhere(outer) + lo - pad


def shell_samples(shell) -> np.ndarray:
    """Points on the shell: its corners, edge midpoints and face centroids."""
    pts = np.asarray(shell.points, dtype=float)
    f = np.asarray(shell.faces).reshape(-1, 4)[:, 1:]
    a, b, c = pts[f[:, 0]], pts[f[:, 1]], pts[f[:, 2]]
    return np.vstack([pts, (a + b) / 2, (b + c) / 2, (c + a) / 2, (a + b + c) / 3])


def independent_coverage(mask: np.ndarray, volume, shell) -> dict:
    """Shares of the outer bone voxels farther than 2 mm and 4 mm from the shell, measured apart."""
    from scipy.spatial import cKDTree

    kji = independent_outer_voxels(mask, volume.spacing)
    centres = volume.index_to_physical(kji[:, ::-1].astype(float))
    dist, _ = cKDTree(shell_samples(shell)).query(centres, workers=-1)
    return {
        "outer_voxels": len(kji),
        "uncovered_share": float(np.mean(dist > 2.0)),
        "uncovered_share_beyond_4mm": float(np.mean(dist > 4.0)),
    }
