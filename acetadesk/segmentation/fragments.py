"""Split the bone into its fracture fragments: one seed per fragment, or a proposal without seeds.

A `FragmentSet` is what the rest of the program (the filter, the case, the window, a reduction
planner) uses: labels 1..n on the CT grid (0 = not bone), each fragment with a name, a colour, its
seed (patient LPS mm) and its volume. `FragmentSplitter` keeps the seed-independent analysis of one
segmentation (`fragment_graph`), so that a seed added, moved or deleted re-splits in milliseconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from acetadesk.base.errors import SegmentationError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation import fragment_graph as fg

MAX_FRAGMENTS = 20
SEED_SNAP_MM = 3.0
"""A seed this close to the bone counts as on it (a click beside a thin cortex)."""
COLOURS: tuple[tuple[int, int, int], ...] = (
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (204, 121, 167),
    (240, 228, 66),
    (0, 114, 178),
    (213, 94, 0),
    (150, 150, 150),
    (140, 86, 75),
    (148, 103, 189),
    (188, 189, 34),
    (23, 190, 207),
    (255, 127, 127),
    (127, 201, 127),
    (190, 174, 212),
    (253, 192, 134),
    (56, 108, 176),
    (240, 2, 127),
    (191, 91, 23),
    (102, 102, 102),
)
"""One colour per fragment label (1-based: COLOURS[label - 1]); the first seven are Okabe-Ito."""

Point = tuple[float, float, float]


def fragment_name(label: int) -> str:
    """The default name of fragment `label`: 'main fragment', 'fragment 2', ..."""
    return "main fragment" if label == 1 else f"fragment {label}"


def fragment_colour(label: int) -> tuple[int, int, int]:
    """The default colour (RGB 0-255) of fragment `label`."""
    return COLOURS[(label - 1) % len(COLOURS)]


@dataclass(frozen=True)
class Fragment:
    """One fragment: label (1..n), name, colour (RGB 0-255), seed (LPS mm or None) and size."""

    label: int
    name: str
    colour: tuple[int, int, int]
    seed_mm: Point | None
    voxels: int
    volume_cm3: float

    def to_json(self) -> dict:
        """Plain data (no patient data) for a case file or a report."""
        return {
            "label": self.label,
            "name": self.name,
            "colour": list(self.colour),
            "seed_mm": None if self.seed_mm is None else [round(float(v), 2) for v in self.seed_mm],
            "voxels": self.voxels,
            "volume_cm3": round(self.volume_cm3, 3),
        }

    @classmethod
    def from_json(cls, data: dict) -> Fragment:
        """The fragment `to_json` wrote."""
        seed = data.get("seed_mm")
        return cls(
            int(data["label"]),
            str(data["name"]),
            tuple(int(c) for c in data["colour"]),  # type: ignore[arg-type]
            None if seed is None else tuple(float(v) for v in seed),  # type: ignore[arg-type]
            int(data.get("voxels", 0)),
            float(data.get("volume_cm3", 0.0)),
        )


@dataclass
class FragmentSet:
    """Fragment labels on the CT grid (uint8 [k, j, i]: 0 not bone, k fragment k) and their table."""

    labels: np.ndarray
    fragments: list[Fragment]
    method: str = "seeds"
    """'seeds' (one per fragment, in seed order) or 'proposal' (numbered by volume)."""
    timings_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.labels.dtype != np.uint8:
            self.labels = self.labels.astype(np.uint8)

    @property
    def count(self) -> int:
        """Number of fragments."""
        return len(self.fragments)

    def mask(self, label: int) -> np.ndarray:
        """Fragment `label` as a bool mask on the CT grid."""
        return self.labels == label

    def fragment(self, label: int) -> Fragment:
        """The fragment with this label."""
        return next(f for f in self.fragments if f.label == label)

    def seeds_mm(self) -> list[Point]:
        """The seeds in label order (fragments without a seed are left out)."""
        return [f.seed_mm for f in self.fragments if f.seed_mm is not None]

    def table(self) -> list[dict]:
        """The fragments as plain data, label order."""
        return [f.to_json() for f in self.fragments]

    def report(self) -> dict:
        """The set as plain data for a JSON report (no patient data)."""
        return {
            "method": self.method,
            "fragments": self.table(),
            "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()},
        }

    def summary(self) -> str:
        """One line: the fragments and their volumes."""
        return "; ".join(f"{f.label} {f.name} {f.volume_cm3:.1f} cm3" for f in self.fragments)

    def renamed(self, label: int, name: str) -> FragmentSet:
        """A copy with fragment `label` renamed."""
        frs = [replace(f, name=name) if f.label == label else f for f in self.fragments]
        return FragmentSet(self.labels, frs, self.method, dict(self.timings_s))


def _table(labels: np.ndarray, seeds: list[Point | None], voxel_mm3: float, names=None, colours=None):
    counts = np.bincount(labels.ravel(), minlength=len(seeds) + 1)
    out = []
    for k, seed in enumerate(seeds, start=1):
        name = names[k - 1] if names else fragment_name(k)
        colour = colours[k - 1] if colours else fragment_colour(k)
        out.append(Fragment(k, name, colour, seed, int(counts[k]), counts[k] * voxel_mm3 / 1000.0))
    return out


def check_mask(volume: Volume, mask: np.ndarray) -> None:
    """Refuse a segmentation that cannot be split (wrong grid, empty)."""
    if mask.shape != volume.array.shape:
        raise SegmentationError(
            f"the segmentation grid {mask.shape} differs from the CT {volume.array.shape}; "
            "segment this CT (or give its own mask)"
        )
    if not mask.any():
        raise SegmentationError(
            "the segmentation is empty: there is no bone to split; threshold the CT first "
            "(lower the threshold?)"
        )


def check_seed_count(seeds_mm: list) -> None:
    """Refuse more seeds than fragments a case can hold."""
    if len(seeds_mm) > MAX_FRAGMENTS:
        raise SegmentationError(
            f"{len(seeds_mm)} seeds given: at most {MAX_FRAGMENTS} fragments can be split; "
            "give one seed per fragment"
        )


def seed_index(volume: Volume, point_mm, number: int) -> tuple[int, int, int]:
    """The voxel [k, j, i] of seed `number` (1-based), refused when it lies outside the CT."""
    ijk = np.rint(volume.physical_to_index(np.asarray(point_mm, dtype=float))).astype(int)
    i, j, k = (int(v) for v in ijk)
    ni, nj, nk = volume.shape_ijk
    if not (0 <= i < ni and 0 <= j < nj and 0 <= k < nk):
        raise SegmentationError(
            f"seed {number} ({_fmt(point_mm)} mm) lies outside the CT; put it on the bone of a fragment"
        )
    return k, j, i


def _fmt(p) -> str:
    return ", ".join(f"{float(v):.1f}" for v in p)


class FragmentSplitter:
    """The fragment analysis of one segmentation: build once, then split by seeds or propose."""

    def __init__(
        self, volume: Volume, mask: np.ndarray, task: Task | None = None, seeds_mm: list | None = None
    ) -> None:
        """Analyse `mask`; `seeds_mm` given here are checked to lie on the bone before the long part."""
        task = task or Task()
        check_mask(volume, mask)
        check_seed_count(list(seeds_mm or []))
        t0 = time.perf_counter()
        self.volume = volume
        self.shape = mask.shape
        self.spacing_zyx: tuple[float, float, float] = tuple(float(s) for s in volume.spacing[::-1])  # type: ignore[assignment]
        box, crop, envelope = fg.build_envelope(mask)
        for n, p in enumerate(seeds_mm or [], start=1):
            self._snap(p, n, box, envelope.view(np.uint8))
        t_env = time.perf_counter() - t0
        task.report("fragments", 0.2)
        self.graph = fg.build_regions(box, crop, envelope, self.spacing_zyx, task, volume.array[box])
        self.graph.timings_s["envelope"] = t_env
        self.timings_s = dict(self.graph.timings_s)
        self._nearest: np.ndarray | None = None

    # --- seeds ---------------------------------------------------------------------------------
    def seed_region(self, point_mm, number: int = 1) -> int:
        """The region under seed `number`, the nearest one within SEED_SNAP_MM; refused off the bone."""
        return self._snap(point_mm, number, self.graph.box, self.graph.regions)

    def _snap(self, point_mm, number: int, box, labels: np.ndarray) -> int:
        """The non-zero value of `labels` (a crop at `box`) at the seed or nearest to it."""
        k, j, i = seed_index(self.volume, point_mm, number)
        local = (k - box[0].start, j - box[1].start, i - box[2].start)
        shape = labels.shape
        if all(0 <= c < n for c, n in zip(local, shape, strict=True)) and labels[local]:
            return int(labels[local])
        reach = [int(np.ceil(SEED_SNAP_MM / s)) for s in self.spacing_zyx]
        lo = [max(0, c - r) for c, r in zip(local, reach, strict=True)]
        hi = [min(n, c + r + 1) for c, n, r in zip(local, shape, reach, strict=True)]
        if all(a < b for a, b in zip(lo, hi, strict=True)):
            near = labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            hit = np.argwhere(near > 0)
            if hit.size:
                d = np.linalg.norm(
                    (hit + np.asarray(lo) - np.asarray(local)) * np.asarray(self.spacing_zyx), axis=1
                )
                best = int(np.argmin(d))
                if d[best] <= SEED_SNAP_MM:
                    return int(near[tuple(hit[best])])
        raise SegmentationError(
            f"seed {number} ({_fmt(point_mm)} mm) is not on the bone; put it inside a fragment "
            "(check the threshold if the bone there is not segmented)"
        )

    def seed_regions(self, seeds_mm: list) -> list[int]:
        """The region of every seed, refused when two share one piece with no neck between them."""
        check_seed_count(seeds_mm)
        regions = [self.seed_region(p, n) for n, p in enumerate(seeds_mm, start=1)]
        first: dict[int, int] = {}
        for n, r in enumerate(regions, start=1):
            if r in first:
                raise SegmentationError(
                    f"seeds {first[r]} and {n} lie in one piece of bone with no fracture between them; "
                    "move one onto its own fragment or delete it"
                )
            first[r] = n
        return regions

    # --- splitting -----------------------------------------------------------------------------
    def split(self, seeds_mm: list, task: Task | None = None) -> FragmentSet:
        """One fragment per seed (label k = the k-th seed's fragment), every bone voxel labelled."""
        task = task or Task()
        if not seeds_mm:
            raise SegmentationError("give one seed per fragment (or ask for a proposal)")
        t0 = time.perf_counter()
        regions = self.seed_regions(list(seeds_mm))
        groups = fg.merge_regions(self.graph, regions)
        labels = self._labels(groups)
        seeds = [tuple(float(v) for v in p) for p in seeds_mm]
        timings = dict(self.timings_s, split=time.perf_counter() - t0)
        task.report("fragments", 1.0)
        return FragmentSet(labels, _table(labels, seeds, self._voxel_mm3()), "seeds", timings)  # type: ignore[arg-type]

    def propose(self, task: Task | None = None) -> FragmentSet:
        """Pieces that only thin necks join, largest first (at most MAX_FRAGMENTS)."""
        task = task or Task()
        t0 = time.perf_counter()
        groups = fg.merge_regions(
            self.graph, None, max_neck=fg.PROPOSAL_MAX_NECK, min_volume_mm3=fg.PROPOSAL_MIN_CM3 * 1000.0
        )
        if groups.max(initial=0) > MAX_FRAGMENTS:  # the smallest beyond the limit go to their neighbour
            groups[groups > MAX_FRAGMENTS] = 0
        labels = self._labels(groups)
        n = int(labels.max())
        timings = dict(self.timings_s, propose=time.perf_counter() - t0)
        task.report("fragments", 1.0)
        return FragmentSet(labels, _table(labels, [None] * n, self._voxel_mm3()), "proposal", timings)

    def _nearest_foreign(self) -> np.ndarray:
        """For every region, the nearest region of another piece of the bone (made once): where the
        voxels of a piece no seed reaches go."""
        if self._nearest is not None:
            return self._nearest
        g = self.graph
        n = g.n_regions + 1
        adjacency = coo_matrix((np.ones(len(g.edge_a)), (g.edge_a, g.edge_b)), shape=(n, n))
        _, piece = connected_components(adjacency, directed=False)
        rim = g.regions * (g.envelope() & ~ndimage.binary_erosion(g.envelope(), fg.FACES))
        at = np.argwhere(rim)
        region_at = rim[tuple(at.T)]
        scale = np.asarray(self.spacing_zyx)
        nearest = np.arange(n)
        sizes = np.bincount(piece[region_at], minlength=piece.max() + 1)
        main = int(np.argmax(sizes))
        others = piece[region_at] != main
        if others.any():
            tree = cKDTree(at[~others] * scale)  # the largest piece's rim
            d, hit = tree.query(at[others] * scale)
            best: dict[int, tuple[float, int]] = {}
            for r, dist, h in zip(region_at[others].tolist(), d.tolist(), hit.tolist(), strict=True):
                if r not in best or dist < best[r][0]:
                    best[r] = (dist, int(region_at[~others][h]))
            for r, (_d, target) in best.items():
                nearest[r] = target
        self._nearest = nearest
        return nearest

    def _voxel_mm3(self) -> float:
        return float(np.prod(self.spacing_zyx))

    def _labels(self, groups: np.ndarray) -> np.ndarray:
        """Group labels per region onto the segmented voxels of the CT grid; bone no seed reached
        (a loose chip) goes whole to the fragment of the nearest other piece."""
        g = self.graph
        groups = groups.astype(np.uint8)
        if (groups[1:] == 0).any() and groups.any():
            nearest = self._nearest_foreign()
            for _ in range(len(groups)):  # follow "nearest other piece" until a fragment is reached
                lost = np.flatnonzero(groups == 0)
                lost = lost[lost > 0]
                if lost.size == 0:
                    break
                found = groups[nearest[lost]]
                if not found.any():
                    break
                groups[lost] = found
        crop = groups[g.regions]
        crop[~g.mask] = 0
        full = np.zeros(self.shape, dtype=np.uint8)
        full[g.box] = crop
        return full


def split_fragments(
    volume: Volume, mask: np.ndarray, seeds_mm: list, task: Task | None = None
) -> FragmentSet:
    """Split the segmented bone `mask` into one fragment per seed (patient LPS mm)."""
    check_mask(volume, mask)
    check_seed_count(list(seeds_mm))
    for n, p in enumerate(seeds_mm, start=1):
        seed_index(volume, p, n)
    if not seeds_mm:
        raise SegmentationError("give one seed per fragment (or ask for a proposal)")
    return FragmentSplitter(volume, mask, task, seeds_mm).split(seeds_mm, task)


def propose_fragments(volume: Volume, mask: np.ndarray, task: Task | None = None) -> FragmentSet:
    """Propose fragments without seeds: pieces of the bone that only thin necks join."""
    return FragmentSplitter(volume, mask, task).propose(task)


def merge_fragments(fragments: FragmentSet, keep: int, other: int) -> FragmentSet:
    """Fragment `other` merged into `keep`; the labels above `other` move down by one."""
    if keep == other or keep < 1 or other < 1 or max(keep, other) > fragments.count:
        raise SegmentationError(f"cannot merge fragment {other} into {keep}: choose two different fragments")
    lut = np.arange(256, dtype=np.uint8)
    lut[other] = keep
    lut[other + 1 : fragments.count + 1] -= 1
    labels = lut[fragments.labels]
    kept = [f for f in fragments.fragments if f.label != other]
    voxel = 0.0
    frs = []
    for f in kept:
        n = lut[f.label]
        if f.label == keep:
            o = fragments.fragment(other)
            voxel = f.volume_cm3 / f.voxels if f.voxels else 0.0
            f = replace(f, voxels=f.voxels + o.voxels, volume_cm3=(f.voxels + o.voxels) * voxel)
        name = fragment_name(int(n)) if f.name == fragment_name(f.label) else f.name
        frs.append(replace(f, label=int(n), name=name))
    return FragmentSet(labels, frs, fragments.method, dict(fragments.timings_s))
