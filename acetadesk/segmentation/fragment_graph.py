"""The region graph a fragment split works on: the bone cut into lumps at its necks and fracture
lines, and how the lumps merge.

Fragments that touch are one connected piece of a threshold, and their contact runs through
cancellous bone as bright as the rest (measured on 001_LI: the voxel pairs across the true fracture
surface have the same HU as any other pair, median 272 against 253 HU). What tells is the shape
(where two fragments meet, the bone narrows) and, where there is one, the dark line of the gap:
1. the **envelope**: the thresholded bone with its holes filled slice by slice in all three
   directions and in 3D (the marrow inside the cortex, that the threshold leaves out);
2. **regions**: the watershed of the envelope's negative distance map plus a valley term (the HU's
   largest Hessian eigenvalue at 1 mm: high across a dark gap between bright bone), with minima
   shallower than `BASIN_DYNAMICS_MM` merged (SimpleITK's morphological watershed with `level`);
   on 001_LI about 1700 regions, 99.6% of the bone in a region whose majority is its own fragment;
3. **merging**: neighbouring regions merge strongest border first, a border's strength being its
   area (each face weighted down by the valley across it) over the smaller region's volume to the
   power 2/3: a dimensionless neck measure, updated after every merge. Regions holding different
   seeds never merge; without seeds, merging stops at the first border weaker than
   `PROPOSAL_MAX_NECK` (the proposal). The merge order does not depend on where a seed sits inside
   its fragment, so a seed near the surface works as well as one deep inside.
The routes measured against this one are in `docs/fragments.md`.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field

import numpy as np
import SimpleITK as sitk
from scipy import ndimage

from acetadesk.base.progress import Task

BASIN_DYNAMICS_MM = 0.45
"""Relief minima shallower than this merge into their neighbour before the graph is built."""
DISTANCE_CAP_MM = 12.0
PROPOSAL_MAX_NECK = 0.3
"""Without seeds, merging stops at a border weaker than this (001_LI: its fracture merges at 0.20,
the weakest border between intact pieces of 2 cm3 or more at 0.55)."""
PROPOSAL_MIN_CM3 = 3.0
"""A proposed piece smaller than this joins its strongest neighbour (a chip is not a fragment)."""
PAD = 2
VALLEY_WEIGHT_MM = 3.0
"""Relief added (mm of depth) by a valley of 3 x VALLEY_HU_MM2 or more."""
VALLEY_HU_MM2 = 100.0
"""Valley strength that counts as one unit (relief) and divides a face's weight by e (merging)."""
VALLEY_SIGMA_MM = 1.0


def valley_measure(hu: np.ndarray, where: np.ndarray, spacing_zyx) -> np.ndarray:
    """The HU's largest Hessian eigenvalue (HU/mm^2, >= 0) at `where`: high across a dark gap
    between bright bone (a fracture line), about 0 inside bone of even density."""
    a = hu.astype(np.float32)
    s = [VALLEY_SIGMA_MM / sp for sp in spacing_zyx]
    m = np.zeros((int(where.sum()), 3, 3), dtype=np.float32)
    for i in range(3):
        for j in range(i, 3):
            order = [0, 0, 0]
            order[i] += 1
            order[j] += 1
            d = ndimage.gaussian_filter(a, s, order=order)[where] / (spacing_zyx[i] * spacing_zyx[j])
            m[:, i, j] = d
            m[:, j, i] = d
    out = np.zeros(hu.shape, dtype=np.float32)
    out[where] = np.maximum(np.linalg.eigvalsh(m)[:, 2], 0.0)
    return out


FACES = ndimage.generate_binary_structure(3, 1)


def _fill_holes(mask: np.ndarray, axis: int | None) -> np.ndarray:
    """`mask` with its holes filled: in 3D (axis None) or in every slice across `axis`.

    Background pieces that reach the box's border are outside; the rest are holes (one labelling,
    not scipy's iterative fill)."""
    if axis is None:
        structure = FACES
        border_axes: tuple[int, ...] = (0, 1, 2)
    else:
        structure = np.zeros((3, 3, 3), dtype=bool)
        idx: list[slice | int] = [slice(None)] * 3
        idx[axis] = 1
        structure[tuple(idx)] = ndimage.generate_binary_structure(2, 1)
        border_axes = tuple(a for a in (0, 1, 2) if a != axis)
    lab, _n = ndimage.label(~mask, structure=structure)
    outside = set()
    for a in border_axes:
        for end in (0, -1):
            outside.update(np.unique(np.take(lab, end, axis=a)).tolist())
    keep = np.ones(int(lab.max()) + 1, dtype=bool)
    keep[list(outside)] = False
    keep[0] = False
    return mask | keep[lab]


def bone_envelope(mask: np.ndarray) -> np.ndarray:
    """The solid bone around a threshold: its holes filled in every slice (three directions) and in 3D.

    No closing: a closing by one voxel bridges a 1 mm fracture gap at 1 mm voxels (the phantom)."""
    out = mask.copy()
    for axis in range(3):
        out |= _fill_holes(mask, axis)
    return _fill_holes(out, None)


@dataclass
class RegionGraph:
    """Lumps of the bone envelope (on a crop of the CT grid) and the borders between them."""

    box: tuple[slice, slice, slice]
    """Where the crop lies in the CT grid ([k, j, i])."""
    mask: np.ndarray
    """The segmentation inside the crop (bool)."""
    regions: np.ndarray
    """int32 on the crop: 0 outside the envelope, 1..n the regions."""
    volume_mm3: np.ndarray
    edge_a: np.ndarray
    edge_b: np.ndarray
    area_mm2: np.ndarray
    spacing_zyx: tuple[float, float, float]
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def n_regions(self) -> int:
        """Number of regions (labels 1..n)."""
        return len(self.volume_mm3) - 1

    def envelope(self) -> np.ndarray:
        """The bone envelope on the crop."""
        return self.regions > 0


def crop_box(mask: np.ndarray, pad: int = PAD) -> tuple[slice, slice, slice] | None:
    """The mask's bounding box grown by `pad` voxels (within the grid); None for an empty mask."""
    box = []
    for axis in range(3):
        other = tuple(a for a in range(3) if a != axis)
        hit = np.flatnonzero(mask.any(axis=other))
        if hit.size == 0:
            return None
        box.append(slice(max(0, int(hit[0]) - pad), min(mask.shape[axis], int(hit[-1]) + 1 + pad)))
    return tuple(box)  # type: ignore[return-value]


def build_envelope(mask: np.ndarray) -> tuple[tuple[slice, slice, slice], np.ndarray, np.ndarray]:
    """(crop box, mask inside it, envelope inside it) of a non-empty mask."""
    box = crop_box(mask)
    assert box is not None
    crop = np.ascontiguousarray(mask[box], dtype=bool)
    return box, crop, bone_envelope(crop)


def build_regions(
    box: tuple[slice, slice, slice],
    crop: np.ndarray,
    envelope: np.ndarray,
    spacing_zyx: tuple[float, float, float],
    task: Task | None = None,
    hu: np.ndarray | None = None,
) -> RegionGraph:
    """Cut the envelope into regions at its necks and measure the borders between them."""
    task = task or Task()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    dist = ndimage.distance_transform_edt(envelope, sampling=spacing_zyx).astype(np.float32)
    np.minimum(dist, DISTANCE_CAP_MM, out=dist)
    relief = -dist
    del dist
    valley = None
    if VALLEY_WEIGHT_MM > 0 and hu is not None:
        valley = valley_measure(hu, envelope, spacing_zyx)
        relief += VALLEY_WEIGHT_MM * np.minimum(valley / VALLEY_HU_MM2, 3.0)
    relief[~envelope] = 1.0
    timings["distance"] = time.perf_counter() - t0
    task.report("fragments", 0.35)
    t0 = time.perf_counter()
    img = sitk.GetImageFromArray(relief)
    img.SetSpacing(tuple(float(s) for s in spacing_zyx[::-1]))
    ws = sitk.MorphologicalWatershed(
        img, level=BASIN_DYNAMICS_MM, markWatershedLine=False, fullyConnected=False
    )
    del img, relief
    raw = sitk.GetArrayFromImage(ws).astype(np.int32, copy=False)
    raw[~envelope] = 0
    used, inverse = np.unique(raw, return_inverse=True)
    regions = inverse.reshape(raw.shape).astype(np.int32)
    if used[0] != 0:
        regions += 1
    del raw, inverse
    timings["regions"] = time.perf_counter() - t0
    task.report("fragments", 0.7)
    t0 = time.perf_counter()
    n = int(regions.max()) + 1
    voxel_mm3 = float(np.prod(spacing_zyx))
    volume = np.bincount(regions.ravel(), minlength=n).astype(float) * voxel_mm3
    conductance = None if valley is None else np.exp(-valley / VALLEY_HU_MM2)
    edge_a, edge_b, area = _borders(regions, spacing_zyx, conductance)
    timings["graph"] = time.perf_counter() - t0
    return RegionGraph(box, crop, regions, volume, edge_a, edge_b, area, spacing_zyx, timings)


def _borders(regions: np.ndarray, spacing_zyx, conductance=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of touching regions (a < b) and the area (mm^2) of the faces between them."""
    n = int(regions.max()) + 1
    keys, areas = [], []
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        a = regions[tuple(lo)]
        b = regions[tuple(hi)]
        cross = (a != b) & (a > 0) & (b > 0)
        x, y = a[cross].astype(np.int64), b[cross].astype(np.int64)
        keys.append(np.minimum(x, y) * n + np.maximum(x, y))
        face = float(np.prod([s for i, s in enumerate(spacing_zyx) if i != axis]))
        if conductance is None:
            areas.append(np.full(keys[-1].shape, face))
        else:
            c = np.minimum(conductance[tuple(lo)][cross], conductance[tuple(hi)][cross])
            areas.append(face * c)
    key = np.concatenate(keys)
    if key.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    unique, inverse = np.unique(key, return_inverse=True)
    area = np.bincount(inverse, weights=np.concatenate(areas))
    return unique // n, unique % n, area


def merge_regions(
    graph: RegionGraph,
    seed_regions: list[int] | None = None,
    max_neck: float | None = None,
    min_volume_mm3: float = 0.0,
) -> np.ndarray:
    """Group label per region (index 0 unused), merging the strongest borders first.

    With `seed_regions`, the group of seed k is k + 1 and different seeds never merge; regions no
    seed reaches get 0. Without, merging stops below `max_neck` (then pieces under `min_volume_mm3`
    still join their strongest neighbour) and groups are numbered by volume, largest first.
    """
    n = graph.n_regions + 1
    vol = graph.volume_mm3.copy()
    neighbours: list[dict[int, float]] = [{} for _ in range(n)]
    for a, b, w in zip(graph.edge_a.tolist(), graph.edge_b.tolist(), graph.area_mm2.tolist(), strict=True):
        neighbours[a][b] = w
        neighbours[b][a] = w
    parent = np.arange(n)
    seed = np.zeros(n, dtype=np.int32)
    for k, r in enumerate(seed_regions or []):
        seed[r] = k + 1

    def strength(a: int, b: int, w: float) -> float:
        return w / min(vol[a], vol[b]) ** (2.0 / 3.0)

    heap = [(-strength(a, b, w), a, b) for a in range(n) for b, w in neighbours[a].items() if a < b]
    heapq.heapify(heap)
    deferred: list[tuple[float, int, int]] = []
    while heap:
        s, a, b = heapq.heappop(heap)
        if parent[a] != a or parent[b] != b or b not in neighbours[a]:
            continue
        if abs(-s - strength(a, b, neighbours[a][b])) > 1e-9 * max(1.0, -s):
            continue  # stale: the border changed since it was queued
        if seed[a] and seed[b]:
            continue
        if max_neck is not None and -s < max_neck:
            deferred.append((s, a, b))
            continue
        _join(a, b, parent, seed, vol, neighbours, heap, strength)
    if max_neck is not None and min_volume_mm3 > 0:
        _absorb_small(parent, seed, vol, neighbours, strength, min_volume_mm3)
    root = np.arange(n)
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        root[i] = r
    if seed_regions is not None:
        return seed[root]
    roots = np.unique(root[1:][graph.volume_mm3[1:] > 0]) if n > 1 else np.zeros(0, dtype=int)
    # pieces still too small have no neighbour to join (loose chips): they go to the nearest fragment
    order = sorted((r for r in roots.tolist() if vol[r] >= min_volume_mm3), key=lambda r: -vol[r])
    number = np.zeros(n, dtype=np.int32)
    for k, r in enumerate(order):
        number[r] = k + 1
    out = number[root]
    out[0] = 0
    return out


def _join(a, b, parent, seed, vol, neighbours, heap, strength) -> None:
    """Merge region b into a (or a into b when only b holds a seed), updating the borders."""
    if seed[b] and not seed[a]:
        a, b = b, a
    parent[b] = a
    vol[a] += vol[b]
    for c, w in neighbours[b].items():
        if c == a:
            continue
        del neighbours[c][b]
        neighbours[a][c] = neighbours[a].get(c, 0.0) + w
        neighbours[c][a] = neighbours[a][c]
    neighbours[a].pop(b, None)
    neighbours[b] = {}
    if heap is not None:
        for c, w in neighbours[a].items():
            heapq.heappush(heap, (-strength(a, c, w), min(a, c), max(a, c)))


def _absorb_small(parent, seed, vol, neighbours, strength, min_volume_mm3: float) -> None:
    """Pieces under `min_volume_mm3` join their strongest neighbour, smallest first."""
    while True:
        small = [r for r in range(1, len(parent)) if parent[r] == r and 0 < vol[r] < min_volume_mm3]
        small = [r for r in small if neighbours[r]]
        if not small:
            return
        r = min(small, key=lambda x: vol[x])
        c = max(neighbours[r], key=lambda x: strength(r, x, neighbours[r][x]))
        _join(c, r, parent, seed, vol, neighbours, None, strength)
