"""Distances from the planned shell to the printed surface, their statistics, and where they fail.

Sign (only when the printed surface is closed): negative where a planned vertex lies inside the
printed material (the print has material beyond the plan there, e.g. a leftover support), positive
where it lies outside it (material missing or the printed surface sunk in).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components

from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.geometry import TriangleMesh

DEFAULT_TOLERANCE_MM = 1.0
DEFAULT_MIN_FRACTION_WITHIN = 0.95  # pass when at least this share of the surface is in tolerance


@dataclass
class DistanceStatistics:
    """The paper's Table 2 numbers (but the RMS) plus percentiles and the tolerance check.

    MAD, STD, MAX and the percentiles are of the absolute distances, as in the paper.
    """

    n: int
    mad_mm: float
    std_mm: float
    max_mm: float
    p95_mm: float
    p99_mm: float
    rms_mm: float
    mean_signed_mm: float | None
    tolerance_mm: float
    within_tolerance: float  # share of the surface area
    within_tolerance_vertices: float  # share of the vertices
    signed: bool

    def to_dict(self) -> dict:
        """Plain JSON-ready data."""
        return asdict(self)


@dataclass
class DeviationRegion:
    """One connected patch of the planned shell beyond tolerance."""

    n_vertices: int
    area_mm2: float
    centroid_mm: list[float]
    bounds_min_mm: list[float]
    bounds_max_mm: list[float]
    max_abs_mm: float
    mean_signed_mm: float | None
    kind: str
    where: str

    def describe(self) -> str:
        """One line for people: where, how big, how far, which way."""
        c = ", ".join(f"{v:.1f}" for v in self.centroid_mm)
        ext = np.subtract(self.bounds_max_mm, self.bounds_min_mm)
        return (
            f"{self.area_mm2:.0f} mm2 on the {self.where} part around ({c}) mm LPS, "
            f"{ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm, up to {self.max_abs_mm:.2f} mm "
            f"({self.kind})"
        )

    def to_dict(self) -> dict:
        """Plain JSON-ready data."""
        d = asdict(self)
        d["description"] = self.describe()
        return d


def printed_distances(points: np.ndarray, printed: SurfaceLocator, signed: bool) -> np.ndarray:
    """Point-to-surface distance of every point to the printed surface (signed if asked)."""
    if signed:
        return printed.signed_distances(points)
    return printed.query(points).distances


def distance_statistics(
    distances: np.ndarray, vertex_areas: np.ndarray, tolerance_mm: float, signed: bool
) -> DistanceStatistics:
    """Statistics of the per-vertex distances; tolerance shares weighted by area and by count."""
    a = np.abs(distances)
    w = vertex_areas / max(vertex_areas.sum(), 1e-12)
    inside = a <= tolerance_mm
    return DistanceStatistics(
        n=len(a),
        mad_mm=float(a.mean()),
        std_mm=float(a.std()),
        max_mm=float(a.max()),
        p95_mm=float(np.percentile(a, 95)),
        p99_mm=float(np.percentile(a, 99)),
        rms_mm=float(np.sqrt(np.mean(a**2))),
        mean_signed_mm=float(distances.mean()) if signed else None,
        tolerance_mm=float(tolerance_mm),
        within_tolerance=float(w[inside].sum()),
        within_tolerance_vertices=float(inside.mean()),
        signed=signed,
    )


def _where(centroid: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Anatomical words (LPS: +x left, +y posterior, +z superior) for a point within a box."""
    rel = (centroid - (lo + hi) / 2) / np.maximum((hi - lo) / 2, 1e-9)
    words = []
    for axis, (neg, pos) in (
        (2, ("inferior", "superior")),
        (1, ("anterior", "posterior")),
        (0, ("right", "left")),
    ):
        if abs(rel[axis]) > 0.33:
            words.append(pos if rel[axis] > 0 else neg)
    return "-".join(words) if words else "central"


def deviation_regions(
    mesh: TriangleMesh,
    distances: np.ndarray,
    tolerance_mm: float,
    signed: bool,
    max_regions: int = 5,
) -> list[DeviationRegion]:
    """The largest connected patches of vertices beyond tolerance, largest area first."""
    out_mask = np.abs(distances) > tolerance_mm
    if not out_mask.any():
        return []
    idx = np.flatnonzero(out_mask)
    adj = mesh.vertex_adjacency()[idx][:, idx]
    n_comp, labels = connected_components(adj, directed=False)
    areas = mesh.vertex_areas()[idx]
    comp_area = np.bincount(labels, weights=areas, minlength=n_comp)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    regions = []
    for comp in np.argsort(comp_area)[::-1][:max_regions]:
        members = idx[labels == comp]
        pts = mesh.vertices[members]
        d = distances[members]
        w = areas[labels == comp]
        centroid = (pts * w[:, None]).sum(axis=0) / max(w.sum(), 1e-12)
        mean_signed = float(d.mean()) if signed else None
        if not signed:
            kind = "deviation"
        elif mean_signed is not None and mean_signed < 0:
            kind = "excess: printed material beyond the planned surface"
        else:
            kind = (
                "missing: the planned surface lies outside the printed material (material "
                "missing, or the print's surface runs elsewhere, e.g. over a leftover support)"
            )
        regions.append(
            DeviationRegion(
                n_vertices=len(members),
                area_mm2=float(comp_area[comp]),
                centroid_mm=[float(v) for v in centroid],
                bounds_min_mm=[float(v) for v in pts.min(axis=0)],
                bounds_max_mm=[float(v) for v in pts.max(axis=0)],
                max_abs_mm=float(np.abs(d).max()),
                mean_signed_mm=mean_signed,
                kind=kind,
                where=_where(centroid, lo, hi),
            )
        )
    return regions


def verdict(
    stats: DistanceStatistics, regions: list[DeviationRegion], min_fraction_within: float
) -> tuple[bool, str]:
    """Pass when at least `min_fraction_within` of the surface is within tolerance; say where not."""
    share = 100 * stats.within_tolerance
    passed = stats.within_tolerance >= min_fraction_within
    head = (
        f"{share:.1f}% of the planned surface is within {stats.tolerance_mm:g} mm of the print "
        f"(required {100 * min_fraction_within:.0f}%)"
    )
    if not regions:
        return passed, f"{'Passed' if passed else 'Failed'}: {head}."
    tail = "; largest region beyond tolerance: " + regions[0].describe()
    if len(regions) > 1:
        tail += f"; {len(regions) - 1} more region(s)"
    return passed, f"{'Passed' if passed else 'Failed'}: {head}{tail}."
