"""Coverage: how much of the bone's outer surface the shell covers, and where it does not.

A shell can be closed, manifold and printable and still miss part of the bone (a thin iliac wing on
a coarse CT): the checks cannot see that, this measure does. Its definition (issue 19):
- **outer bone voxels**: voxels of the segmentation next to the outside (6-neighbours), where the
  outside is the background left after a morphological closing of the segmentation with a ball of
  `CLOSING_MM` (3 mm) radius, less the cavities it then encloses. Pores, closed-off marrow and the
  inside of gaps narrower than 6 mm are therefore not "outer"; marrow behind a wider opening is.
- **uncovered**: an outer voxel whose centre lies farther than `UNCOVERED_MM` (2 mm) from the shell
  (the closest point of its triangles); also counted beyond `FAR_MM` (4 mm).
- **area**: each outer voxel's faces towards the outside, times 2/3 (a surface of random
  orientation has 3/2 times its area in voxel faces): an estimate in mm2, not a measurement.

Each uncovered voxel is also told apart by where it lies against the filter's closed wrap (the
surface after its last shrinkwrap, before the prune opens it), which says why it has no shell:
- **opened**: within 2 mm of the wrap: the wrap lay on this bone and the prune took it away (a gap of
  G or more: a fracture line, or bone the user may want to close);
- **inside**: inside the wrap, farther from it: marrow walls behind an opening in the cortex wider
  than the closing, which a shell of the outer surface does not follow;
- **outside**: outside the wrap, farther from it: bone the wrap never reached (a thin wing lost on a
  coarse CT, a piece apart from the rest).

The closing is two Euclidean distance transforms of the segmentation's bounding box (the `edt`
package: several times faster than scipy's, which is the fallback); the shell's distances are exact
where they decide (`queries.SurfaceDistance`). Wording for people is in `coverage_text.py`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyvista as pv

from acetadesk.imaging.volume import Volume
from acetadesk.surface.segmented import PAPER_VOXEL_MM, distance_mm

CLOSING_MM = 3.0
"""Radius of the ball that closes the segmentation before its outside is taken."""
UNCOVERED_MM = 2.0
"""An outer voxel farther than this from the shell is uncovered."""
FAR_MM = 4.0
"""The second, coarser distance the report counts."""
POOR_SHARE = 0.05
"""Above this share of the outer surface uncovered (beyond 2 mm), the shell is not called printable
without saying what is missing."""
MIN_REGION_MM2 = 50.0
"""Uncovered regions smaller than this (0.5 cm2) are counted, not listed."""
MAX_REGIONS = 8
"""The report lists at most this many regions, largest first."""
AREA_FACTOR = 2.0 / 3.0
"""True area per voxel-face area, averaged over orientations (E|n_x| + E|n_y| + E|n_z| = 3/2)."""


@dataclass
class UncoveredRegion:
    """One connected piece of uncovered outer surface."""

    centroid_mm: tuple[float, float, float]
    area_mm2: float
    far_area_mm2: float
    max_distance_mm: float
    where: str
    kind: str = "outside"
    """Most of its voxels are 'opened', 'inside' or 'outside' (see the module's docstring)."""

    def as_dict(self) -> dict:
        """Plain dict for reports."""
        return {
            "centroid_mm": [round(v, 1) for v in self.centroid_mm],
            "area_mm2": round(self.area_mm2, 1),
            "far_area_mm2": round(self.far_area_mm2, 1),
            "max_distance_mm": round(self.max_distance_mm, 1),
            "where": self.where,
            "kind": self.kind,
        }


@dataclass
class Coverage:
    """The shell's coverage of the segmentation's outer bone surface."""

    outer_voxels: int
    uncovered_voxels: int
    far_voxels: int
    outer_area_mm2: float
    uncovered_area_mm2: float
    far_area_mm2: float
    ct_voxel_mm: tuple[float, float, float]
    kind_voxels: dict[str, int] = field(default_factory=dict)
    """Uncovered voxels by kind: 'opened', 'inside', 'outside' (when the wrap was given)."""
    kind_area_mm2: dict[str, float] = field(default_factory=dict)
    regions: list[UncoveredRegion] = field(default_factory=list)
    seconds: float = 0.0
    uncovered_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    """Flat indices (C order, [k, j, i]) of the uncovered voxels on the CT grid: what the slices draw."""
    far_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    """The same for the voxels beyond `FAR_MM`."""
    uncovered_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    """Centres (LPS mm) of the uncovered voxels, in the order of `uncovered_index`."""
    uncovered_far: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)
    """Which of them lie beyond `FAR_MM`."""
    uncovered_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8), repr=False)
    """Their codes in `KINDS` (all 0 when the wrap was not given)."""
    patch: pv.PolyData | None = field(default=None, repr=False)
    """The part of the segmented model M on uncovered voxels (when M was given)."""

    @property
    def uncovered_share(self) -> float:
        """Share (0..1) of the outer bone voxels farther than 2 mm from the shell."""
        return self.uncovered_voxels / self.outer_voxels if self.outer_voxels else 0.0

    @property
    def far_share(self) -> float:
        """Share (0..1) of the outer bone voxels farther than 4 mm from the shell."""
        return self.far_voxels / self.outer_voxels if self.outer_voxels else 0.0

    @property
    def poor(self) -> bool:
        """True when so much is uncovered that "printable" alone would mislead."""
        return self.uncovered_share > POOR_SHARE

    @property
    def coarse_ct(self) -> bool:
        """True when the CT's voxels are coarser than the paper asks for."""
        return max(self.ct_voxel_mm) > PAPER_VOXEL_MM + 1e-6

    def as_dict(self) -> dict:
        """The report's `coverage` entry (`uncovered_share` is the share beyond 2 mm)."""
        return {
            "uncovered_share": round(self.uncovered_share, 4),
            "uncovered_area_mm2": round(self.uncovered_area_mm2, 1),
            "uncovered_share_beyond_4mm": round(self.far_share, 4),
            "uncovered_area_beyond_4mm_mm2": round(self.far_area_mm2, 1),
            "outer_area_mm2": round(self.outer_area_mm2, 1),
            "outer_voxels": self.outer_voxels,
            "uncovered_voxels": self.uncovered_voxels,
            "uncovered_voxels_beyond_4mm": self.far_voxels,
            **{
                f"uncovered_{k}_share": round(n / self.outer_voxels if self.outer_voxels else 0.0, 4)
                for k, n in self.kind_voxels.items()
            },
            **{f"uncovered_{k}_area_mm2": round(a, 1) for k, a in self.kind_area_mm2.items()},
            "definition": (
                f"outer bone voxels: segmentation next to the outside after a {CLOSING_MM:g} mm closing; "
                f"uncovered: farther than {UNCOVERED_MM:g} mm from the shell"
            ),
            "ct_voxel_mm": [round(v, 3) for v in self.ct_voxel_mm],
            "regions": [r.as_dict() for r in self.regions],
            "poor": self.poor,
            "seconds": round(self.seconds, 3),
        }


NEIGHBOURS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""The six face neighbours, [k, j, i]."""


def _exposed_area(idx: np.ndarray, outside: np.ndarray, spacing_kji: np.ndarray) -> np.ndarray:
    """Area (mm2 of voxel faces) of each voxel `idx` ([k, j, i] rows) facing `outside`."""
    face = np.array(
        [spacing_kji[1] * spacing_kji[2], spacing_kji[0] * spacing_kji[2], spacing_kji[0] * spacing_kji[1]]
    )
    area = np.zeros(len(idx))
    for step in NEIGHBOURS:
        n = idx + step
        area += outside[n[:, 0], n[:, 1], n[:, 2]] * face[int(np.flatnonzero(step)[0])]
    return area


def bone_box(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(first, last + 1) [k, j, i] of the mask's voxels, from its projections (no argwhere of a CT);
    None for an empty mask."""
    slab = np.any(mask, axis=(1, 2))
    used_k = np.flatnonzero(slab)
    if used_k.size == 0:
        return None
    k0, k1 = int(used_k[0]), int(used_k[-1]) + 1
    plane = np.any(mask[k0:k1], axis=0)  # one pass over the slabs that hold bone
    used_j, used_i = np.flatnonzero(np.any(plane, axis=1)), np.flatnonzero(np.any(plane, axis=0))
    lo = np.array([k0, int(used_j[0]), int(used_i[0])])
    hi = np.array([k1, int(used_j[-1]) + 1, int(used_i[-1]) + 1])
    return lo, hi


def outer_voxels(
    mask: np.ndarray,
    spacing_kji: np.ndarray,
    closing_mm: float = CLOSING_MM,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(outer bone voxels, outside) on a crop of `mask`, and the crop's first voxel [k, j, i] in `mask`.

    The crop is the segmentation's bounding box with a margin wider than the closing, so that its
    border is outside (the crop may reach past the CT's edge: beyond it is outside too). The closing
    is two distance transforms: the balls of `closing_mm` that fit in the background are centred
    where the distance to bone exceeds it, and the background they sweep is what is left after the
    closing.
    """
    box = box or bone_box(mask)
    if box is None:
        raise ValueError("the mask is empty")
    first, last = box
    pad = np.ceil(closing_mm / spacing_kji).astype(int) + 2
    lo, hi = first - pad, last + pad
    sub = np.zeros(tuple(hi - lo), dtype=bool)
    src_lo, src_hi = np.maximum(lo, 0), np.minimum(hi, mask.shape)
    dst = tuple(slice(int(a - b), int(c - b)) for a, b, c in zip(src_lo, lo, src_hi, strict=True))
    sub[dst] = mask[tuple(slice(int(a), int(c)) for a, c in zip(src_lo, src_hi, strict=True))]
    tol = 1e-4 * closing_mm  # a voxel exactly `closing_mm` away belongs to the ball
    away = distance_mm(~sub, spacing_kji) > closing_mm + tol
    opened = distance_mm(~away, spacing_kji) <= closing_mm + tol
    del away
    outside = _border_component(opened)
    del opened
    near = np.zeros_like(outside)  # a face neighbour outside (the crop's border is outside, no bone)
    near[1:] |= outside[:-1]
    near[:-1] |= outside[1:]
    near[:, 1:] |= outside[:, :-1]
    near[:, :-1] |= outside[:, 1:]
    near[:, :, 1:] |= outside[:, :, :-1]
    near[:, :, :-1] |= outside[:, :, 1:]
    return sub & near, outside, lo


def _border_component(free: np.ndarray) -> np.ndarray:
    """The 6-connected piece of `free` that holds the corner voxel (the crop's border is in it)."""
    from acetadesk.surface.remesh import label_pieces

    labels, _ = label_pieces(free)
    return labels == labels[0, 0, 0]


def measure_coverage(
    mask: np.ndarray,
    reference: Volume,
    shell: pv.PolyData,
    segmented: pv.PolyData | None = None,
    wrap: pv.PolyData | None = None,
    closing_mm: float = CLOSING_MM,
) -> Coverage:
    """How much of the outer bone surface of `mask` (on `reference`'s grid) lies near the shell.

    With the segmented model M (`segmented`), the result also holds the part of M that lies on
    uncovered voxels (`patch`), for the 3D view; with the filter's closed wrap before the prune
    (`wrap`), why each uncovered voxel has no shell (its kind: opened, inside, outside).
    """
    from acetadesk.surface.queries import SurfaceDistance

    start = time.perf_counter()
    spacing_kji = np.asarray(reference.spacing, dtype=float)[::-1]
    voxel = tuple(float(s) for s in reference.spacing)
    mask = np.asarray(mask, dtype=bool)
    box = bone_box(mask)
    if box is None:
        return Coverage(0, 0, 0, 0.0, 0.0, 0.0, voxel)  # type: ignore[arg-type]
    outer, outside, lo = outer_voxels(mask, spacing_kji, closing_mm, box)
    idx = np.argwhere(outer)  # [k, j, i] in the crop (never on its border: that is outside)
    area = _exposed_area(idx, outside, spacing_kji) * AREA_FACTOR
    del outside
    full = idx + lo
    points = reference.index_to_physical(full[:, ::-1].astype(float))
    # exact where it decides: between 2 mm and 4 mm (and the nearest-vertex answer is never short)
    dist = SurfaceDistance(shell).distance(points, exact_at=(UNCOVERED_MM, FAR_MM))
    unc = dist > UNCOVERED_MM
    far = dist > FAR_MM
    flat = np.ravel_multi_index(tuple(full.T), mask.shape)
    kinds = None
    if wrap is not None and wrap.n_points:
        kinds = np.zeros(len(points), dtype=np.int8)
        kinds[unc] = kind_against_wrap(wrap, points[unc])
    regions = _regions(outer.shape, idx, unc, far, area, dist, points, kinds)
    cov = Coverage(
        outer_voxels=len(idx),
        uncovered_voxels=int(unc.sum()),
        far_voxels=int(far.sum()),
        outer_area_mm2=float(area.sum()),
        uncovered_area_mm2=float(area[unc].sum()),
        far_area_mm2=float(area[far].sum()),
        ct_voxel_mm=voxel,  # type: ignore[arg-type]
        regions=regions,
        uncovered_index=flat[unc],
        far_index=flat[far],
        uncovered_mm=points[unc],
        uncovered_far=far[unc],
        uncovered_kind=kinds[unc] if kinds is not None else np.zeros(int(unc.sum()), dtype=np.int8),
        kind_voxels=_by_kind(kinds, unc, np.ones(len(points), dtype=np.int64)),
        kind_area_mm2=_by_kind(kinds, unc, area),
    )
    if segmented is not None:
        cov.patch = uncovered_patch(segmented, full[unc], reference)
    cov.seconds = time.perf_counter() - start
    return cov


def _by_kind(kinds: np.ndarray | None, unc: np.ndarray, weight: np.ndarray) -> dict:
    """The uncovered voxels' `weight` summed by kind (empty without kinds)."""
    if kinds is None:
        return {}
    sums = np.bincount(kinds[unc], weights=weight[unc], minlength=len(KINDS))
    whole = weight.dtype.kind != "f"
    return {k: (int(np.rint(sums[n])) if whole else float(sums[n])) for n, k in enumerate(KINDS)}


KINDS = ("outside", "opened", "inside")
"""Why an uncovered voxel has no shell (its index in this tuple is its code)."""


def kind_against_wrap(wrap: pv.PolyData, points: np.ndarray) -> np.ndarray:
    """For each point: 1 (opened) within `UNCOVERED_MM` of the closed wrap's vertices, else 2 (inside)
    behind the tangent plane of its nearest vertex, or 0 (outside). For telling people why bone is
    uncovered, not for the shares: the nearest vertex is within half a wrap edge (0.5 mm) of the
    closest point, and 2 mm away from a smooth closed surface its normal says the side."""
    from scipy.spatial import cKDTree

    from acetadesk.surface.topology import face_normals, faces_of

    out = np.zeros(len(points), dtype=np.int8)
    if len(points) == 0:
        return out
    vertices = np.asarray(wrap.points, dtype=float)
    dist, nearest = cKDTree(vertices, balanced_tree=False, compact_nodes=False).query(points, workers=-1)
    out[dist <= UNCOVERED_MM] = 1
    faces = faces_of(wrap)
    wanted = np.zeros(len(vertices), dtype=bool)
    wanted[nearest] = True
    around = faces[wanted[faces].any(axis=1)]  # area-weighted normals of only those vertices
    fn = face_normals(vertices, around)
    normals = np.zeros((len(vertices), 3))
    for corner in range(3):
        np.add.at(normals, around[:, corner], fn)
    behind = np.einsum("ij,ij->i", points - vertices[nearest], normals[nearest]) < 0
    out[(out == 0) & behind] = 2
    return out


def uncovered_patch(segmented: pv.PolyData, voxels_kji: np.ndarray, reference: Volume) -> pv.PolyData:
    """The faces of M whose corners all lie in, or next to, an uncovered voxel (the 3D view's warning)."""
    from acetadesk.surface.mesh import make_mesh
    from acetadesk.surface.topology import compact, faces_of

    faces = faces_of(segmented)
    if len(voxels_kji) == 0 or len(faces) == 0:
        return make_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    shape = np.asarray(reference.array.shape)
    steps = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    near = (voxels_kji[:, None, :] + steps[None]).reshape(-1, 3)
    near = near[np.all((near >= 0) & (near < shape), axis=1)]
    flagged = np.unique(np.ravel_multi_index(tuple(near.T), tuple(shape)))
    # index = (x - origin) D^-1^T / spacing, column by column (a BLAS product is slower on a busy machine)
    rel = np.asarray(segmented.points, dtype=float) - np.asarray(reference.origin)
    inv = np.linalg.inv(reference.direction)
    ijk = np.stack(
        [
            (rel[:, 0] * inv[a, 0] + rel[:, 1] * inv[a, 1] + rel[:, 2] * inv[a, 2]) / reference.spacing[a]
            for a in range(3)
        ],
        axis=1,
    )
    ijk = np.rint(ijk).astype(np.int64)
    kji = np.clip(ijk[:, ::-1], 0, shape - 1)
    at = np.ravel_multi_index(tuple(kji.T), tuple(shape))
    pos = np.clip(np.searchsorted(flagged, at), 0, len(flagged) - 1)
    on = flagged[pos] == at
    keep = on[faces].all(axis=1)
    if not keep.any():
        return make_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    return make_mesh(*compact(np.asarray(segmented.points, dtype=float), faces[keep]))


def _regions(
    shape: tuple[int, ...],
    idx: np.ndarray,
    unc: np.ndarray,
    far: np.ndarray,
    area: np.ndarray,
    dist: np.ndarray,
    points: np.ndarray,
    kinds: np.ndarray | None,
) -> list[UncoveredRegion]:
    """The uncovered voxels' 26-connected pieces over `MIN_REGION_MM2`, largest first (`kinds`: each
    voxel's code in `KINDS`, when known)."""
    if not unc.any():
        return []
    import cc3d

    from acetadesk.surface.coverage_text import where_words

    grid = np.zeros(shape, dtype=bool)
    u = idx[unc]
    grid[u[:, 0], u[:, 1], u[:, 2]] = True
    labels = cc3d.connected_components(grid, connectivity=26)
    lab = labels[u[:, 0], u[:, 1], u[:, 2]].astype(np.int64)
    del labels, grid
    n = int(lab.max()) + 1
    a = area[unc]
    sizes = np.bincount(lab, weights=a, minlength=n)
    far_sizes = np.bincount(lab, weights=a * far[unc], minlength=n)
    order = [int(i) for i in np.argsort(-sizes) if i > 0 and sizes[i] >= MIN_REGION_MM2][:MAX_REGIONS]
    p = points[unc]
    d = dist[unc]
    kind = kinds[unc] if kinds is not None else np.zeros(len(p), dtype=np.int8)
    bounds = np.stack([points.min(axis=0), points.max(axis=0)], axis=1)
    out = []
    for i in order:
        sel = lab == i
        c = (p[sel] * a[sel, None]).sum(axis=0) / max(float(a[sel].sum()), 1e-12)
        out.append(
            UncoveredRegion(
                centroid_mm=(float(c[0]), float(c[1]), float(c[2])),
                area_mm2=float(sizes[i]),
                far_area_mm2=float(far_sizes[i]),
                max_distance_mm=float(np.min([d[sel].max(), 1e9])),
                where=where_words(c, bounds),
                kind=KINDS[int(np.bincount(kind[sel], minlength=len(KINDS)).argmax())],
            )
        )
    return out
