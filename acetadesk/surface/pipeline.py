"""The surface filter of Weidert, Andress et al. (IJCARS 2020): segmentation mesh in, printable shell out.

Stages (`../shared/method.md`): start sphere, shrinkwrap with offset O, projection into cavities,
shrinkwrap without offset, prune, solidify. Choices where the paper is open:
- Iteration order: each iteration remeshes, then shrinks (the sphere is already even, so the first
  one only shrinks). The offset loop thus ends on a shrink, which is what leaves the long faces over
  the cup that the projection needs; after the last shrinkwrap one final remesh at `resolution_mm`
  restores even vertices, including across the gaps, so that pruning can find them.
- Remesh voxel sizes: the envelope at offset O is smooth, so the offset loop remeshes at
  `envelope_resolution_mm` (2 mm); the shrinkwrap after projection at `working_resolution_mm`
  (1 mm); the final remesh, which decides which gaps open, at `resolution_mm` (0.5 mm by default).
  After pruning, the surviving vertices are snapped onto M, so the outer surface lies on the bone
  whatever the remesh voxel size.
- Projection and solidify: see `projection.py` and `solidify.py`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Collection
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import pyvista as pv

from acetadesk.base.errors import FilterError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.surface.budget import check_budget
from acetadesk.surface.checks import ShellChecks, check_shell
from acetadesk.surface.coverage import Coverage, measure_coverage
from acetadesk.surface.mesh import mesh_stats
from acetadesk.surface.projection import ProjectionStats, project_into_cavities
from acetadesk.surface.prune import PruneStats, prune_and_snap
from acetadesk.surface.queries import ClosestPoints, NearestVertices
from acetadesk.surface.remesh import remesh
from acetadesk.surface.shrinkwrap import shrink
from acetadesk.surface.solidify import solidify
from acetadesk.surface.topology import faces_of


@dataclass
class FilterParameters:
    """Every parameter of the method, with the paper's defaults (units in the names)."""

    offset_mm: float = 15.0
    edge_threshold_mm: float = 20.0
    subdivide_edge_mm: float = 5.0
    projection_min_mm: float = 0.0
    projection_max_mm: float = 100.0
    neighbour_distance_mm: float = 2.0
    gap_mm: float = 1.0
    thickness_mm: float = 0.8
    iterations_before: int = 3
    iterations_after: int = 7
    resolution_mm: float = 0.5
    working_resolution_mm: float = 1.0
    envelope_resolution_mm: float = 2.0
    shell_voxel_mm: float = 0.5
    min_opening_mm: float = 3.0

    def validate(self) -> None:
        """Raise FilterError with a plain reason when a value cannot work.

        Every value must be a finite number inside its range (`PARAMETER_RANGES`), iterations
        whole numbers; then the pairs that depend on each other are checked.
        """
        from acetadesk.surface.parameter_ranges import PARAMETER_RANGES

        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise FilterError(f"{f.name} must be a number (got {value!r})")
            if not math.isfinite(value):
                raise FilterError(f"{f.name} must be a finite number (got {value})")
            if f.name.startswith("iterations") and int(value) != value:
                raise FilterError(f"{f.name} must be a whole number >= 0 (got {value})")
            limits = PARAMETER_RANGES.get(f.name)
            if limits is None:
                if value <= 0:
                    raise FilterError(f"{f.name} must be a positive number (got {value})")
            elif not limits.contains(value):
                if f.name.startswith("iterations") and value < 0:
                    raise FilterError(f"{f.name} must be a whole number >= 0 (got {value})")
                if value < 0 and limits.minimum == 0:
                    raise FilterError(f"{f.name} must not be negative (got {value})")
                if value <= 0 and limits.minimum > 0 and not f.name.startswith("iterations"):
                    raise FilterError(f"{f.name} must be a positive number (got {value})")
                raise FilterError(f"{f.name} must be from {limits.text()} (got {value:g})")
        if self.projection_max_mm <= self.projection_min_mm:
            raise FilterError("the projection maximum must be larger than the minimum")
        if self.subdivide_edge_mm >= self.edge_threshold_mm:
            raise FilterError("the subdivision edge (E_S) must be shorter than the edge threshold (E_T)")
        if self.iterations_after < 1:
            raise FilterError("at least one shrinkwrap iteration after projection is needed")
        if self.resolution_mm > self.gap_mm:
            raise FilterError(
                f"a remesh resolution of {self.resolution_mm:g} mm cannot resolve gaps of "
                f"G = {self.gap_mm:g} mm; use a resolution of at most G (0.5 mm is the default)"
            )

    def as_dict(self) -> dict:
        """Plain dict (for reports and saved cases)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> FilterParameters:
        """Parameters from a dict, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


# each stage's share of the filter's time (001_RI at 250 HU, bench/bench_filter.py, 2026-12-18)
STAGE_WEIGHTS = {
    "prepare": 0.07,
    "envelope": 0.06,
    "projection": 0.01,
    "shrinkwrap": 0.23,
    "prune": 0.18,
    "solidify": 0.23,
    "checks": 0.22,
    "coverage": 0.08,  # only when the segmentation's voxels are given (`SurfaceFilter.run(bone=...)`)
}


@dataclass
class FilterResult:
    """The shell and everything known about how it was made."""

    shell: pv.PolyData
    surface: pv.PolyData
    parameters: FilterParameters
    intermediates: dict[str, pv.PolyData] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)  # user + sys of all threads, per stage
    projection: ProjectionStats = field(default_factory=ProjectionStats)
    prune: PruneStats = field(default_factory=PruneStats)
    checks: ShellChecks | None = None
    peak_memory_mb: float = 0.0
    coverage: Coverage | None = None
    """How much of the segmentation's outer bone surface the shell covers (when its voxels were given)."""

    def report(self) -> dict:
        """A JSON-ready summary: parameters, stage timings, mesh statistics, checks."""
        return {
            "parameters": self.parameters.as_dict(),
            "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()},
            "projection": asdict(self.projection),
            "prune": asdict(self.prune),
            "surface": mesh_stats(self.surface),
            "shell": mesh_stats(self.shell),
            "checks": self.checks.as_dict() if self.checks else None,
            "coverage": self.coverage.as_dict() if self.coverage else None,
            "peak_memory_mb": round(self.peak_memory_mb, 1),
        }


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far, in MiB."""
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except ImportError:  # Windows
        import psutil

        return psutil.Process().memory_info().peak_wset / 2**20


def enclosing_sphere(mesh: pv.PolyData, clearance_mm: float, edge_mm: float) -> pv.PolyData:
    """An icosphere around the mesh's bounding box, `clearance_mm` clear of it."""
    b = np.asarray(mesh.bounds).reshape(3, 2)
    centre = b.mean(axis=1)
    radius = 0.5 * float(np.linalg.norm(b[:, 1] - b[:, 0])) + clearance_mm
    nsub = int(np.clip(np.ceil(np.log2(1.1 * radius / max(edge_mm, 1e-3))), 2, 7))
    return pv.Icosphere(radius=radius, center=centre, nsub=nsub)


class SurfaceFilter:
    """Runs the method's six steps on a segmented model M, with progress and cancellation."""

    def __init__(
        self,
        parameters: FilterParameters | None = None,
        keep_intermediates: bool | Collection[str] = True,
        max_seconds: float | None = None,
    ):
        self.parameters = parameters or FilterParameters()
        self.keep_intermediates = keep_intermediates
        self.max_seconds = max_seconds
        """Refuse, before any stage, a run estimated to take longer (None: any length)."""

    def run(
        self,
        segmented: pv.PolyData,
        task: Task | None = None,
        strict: bool = True,
        bone: tuple[np.ndarray, Volume] | None = None,
    ) -> FilterResult:
        """Filter the closed surface M of a segmentation (LPS mm) into a printable shell.

        With `strict`, a shell that fails its checks raises FilterError; otherwise the result
        carries the failed checks (for debugging). With `bone` (the segmentation's mask and its
        grid), the result says how much of the bone's outer surface the shell covers, and where not.
        """
        p = self.parameters
        p.validate()
        task = task or Task()
        _check_input(segmented, p, self.max_seconds)
        timings: dict[str, float] = {}
        inter: dict[str, pv.PolyData] = {}

        cpu: dict[str, float] = {}

        def stage(name: str):
            start = time.perf_counter()
            start_cpu = time.process_time()

            def report(frac: float) -> None:
                task.report(name, frac)

            def finish() -> None:
                timings[name] = time.perf_counter() - start
                cpu[name] = time.process_time() - start_cpu

            return report, finish

        report, finish = stage("prepare")
        target = ClosestPoints(segmented)
        rays = target  # its AABB tree casts the filter's rays too (`ClosestPoints.first_hit`)
        report(1.0)
        finish()

        report, finish = stage("envelope")
        # the envelope keeps O = 15 mm from M (see `_envelope_target`); the start sphere needs
        # only a few vertices (the first remesh evens them out)
        s = enclosing_sphere(segmented, p.offset_mm + 5.0, 4 * p.envelope_resolution_mm)
        for i in range(p.iterations_before):
            if i > 0:
                s = remesh(s, p.envelope_resolution_mm)
            s = shrink(s, _envelope_target(segmented, target, p, i), p.offset_mm)
            report((i + 1) / max(1, p.iterations_before))
        inter["envelope"] = s
        finish()

        report, finish = stage("projection")
        s, proj_stats = project_into_cavities(
            s,
            rays,
            p.edge_threshold_mm,
            p.subdivide_edge_mm,
            p.projection_min_mm,
            p.projection_max_mm,
            p.neighbour_distance_mm,
        )
        inter["projected"] = s
        report(1.0)
        finish()

        report, finish = stage("shrinkwrap")
        for i in range(p.iterations_after):
            s = remesh(s, p.working_resolution_mm)
            moved: list[np.ndarray] = []
            # the first shrink after the projection starts up to O from M, where a search is slow
            # (the candidates within O grow as O^2): one vertex of M per cell of twice the working
            # resolution answers it, as the envelope's 2 mm cells do; the following shrinks, exact,
            # settle the surface (0.12% of the shell's vertices end up more than 0.1 mm elsewhere
            # than with 1 mm cells, which took 0.3-0.5 s longer on 001_RI)
            first = (
                NearestVertices(segmented, 2 * p.working_resolution_mm)
                if i == 0 and i < p.iterations_after - 1
                else target
            )
            s = shrink(s, first, 0.0, moved)
            _check_settling(moved[0], i, p)
            report((i + 1) / p.iterations_after)
        inter["wrapped"] = wrapped = s  # closed, before the prune opens it: what coverage compares with
        finish()

        report, finish = stage("prune")
        s = remesh(s, p.resolution_mm)
        report(0.5)
        surface, prune_stats = prune_and_snap(s, target, rays, p.gap_mm, p.resolution_mm, p.min_opening_mm)
        inter["pruned"] = surface
        # M's search structures and the remeshed surface are done with: free them before the
        # shell's grid is allocated (the peak of a large case is in solidify and the checks)
        del target, rays, s
        finish()

        report, finish = stage("solidify")
        shell = solidify(
            surface,
            p.thickness_mm,
            min(p.shell_voxel_mm, p.resolution_mm),
            Task(lambda _s, f: report(f), task.cancel),
        )
        finish()

        report, finish = stage("checks")
        report(0.0)
        checks = check_shell(shell)
        report(1.0)
        finish()
        if strict and not checks.printable:
            raise FilterError(
                "the shell failed its checks ("
                + "; ".join(checks.failures())
                + "); try a finer resolution, or report this case"
            )
        coverage = None
        if bone is not None:
            report, finish = stage("coverage")
            report(0.0)
            coverage = measure_coverage(bone[0], bone[1], shell, segmented, wrapped)
            report(1.0)
            finish()
        return FilterResult(
            shell=shell,
            surface=surface,
            parameters=p,
            intermediates=_kept(inter, self.keep_intermediates),
            timings_s=timings,
            cpu_s=cpu,
            projection=proj_stats,
            prune=prune_stats,
            checks=checks,
            peak_memory_mb=peak_memory_mb(),
            coverage=coverage,
        )


def _kept(inter: dict[str, pv.PolyData], keep: bool | Collection[str]) -> dict[str, pv.PolyData]:
    """The intermediate surfaces a run hands back: all, none, or those named."""
    if isinstance(keep, bool):
        return inter if keep else {}
    return {k: v for k, v in inter.items() if k in keep}


def _envelope_target(
    segmented: pv.PolyData, exact: ClosestPoints, p: FilterParameters, iteration: int
) -> ClosestPoints | NearestVertices:
    """What the envelope's shrink number `iteration` asks for M's closest points.

    At offset O, M's nearest vertex (within half an edge of the closest point) answers at once
    where an exact search from far away visits many boxes; the first shrinks from the start
    sphere only need to land roughly, so they ask one vertex per 4 mm, then per 2 mm cell.
    """
    if p.offset_mm <= 0:
        return exact
    if iteration == p.iterations_before - 1:
        return NearestVertices(segmented)
    return NearestVertices(segmented, 2.0 ** (2 - iteration) * p.envelope_resolution_mm / 2)


def _check_settling(distances: np.ndarray, iteration: int, p: FilterParameters) -> None:
    """Refuse early when the wrap does not settle onto M (several bones, big enclosed cavities)."""
    if iteration < 2 or distances.size == 0:
        return
    median = float(np.median(distances))
    if median > max(2.0 * p.gap_mm, 4.0 * p.working_resolution_mm):
        raise FilterError(
            f"the surface did not settle on the segmentation (half of it is still {median:.1f} mm "
            "away after several shrinkwraps). This happens when the segmentation holds more than one "
            "bone or large enclosed cavities (a whole pelvis, the spine, ribs): separate the "
            "hemipelvis first (side, scissors, crop, keep island), or raise the edge threshold E_T"
        )


def _check_input(segmented: pv.PolyData, p: FilterParameters, max_seconds: float | None = None) -> None:
    if segmented is None or segmented.n_points == 0 or len(faces_of(segmented)) == 0:
        raise FilterError("the segmentation is empty; threshold the CT and keep the bone first")
    b = np.asarray(segmented.bounds).reshape(3, 2)
    size = b[:, 1] - b[:, 0]
    if np.min(size) < 2 * p.resolution_mm:
        raise FilterError(
            f"the segmentation is only {np.min(size):.1f} mm thick in one direction, too small for a "
            f"{p.resolution_mm:g} mm resolution; check the threshold and the kept pieces"
        )
    if np.max(size) > 600:
        raise FilterError(
            f"the segmentation is {np.max(size):.0f} mm long: more than a pelvis; crop it to the "
            "hemipelvis to print"
        )
    check_budget(b.ravel(), len(faces_of(segmented)), p, float(segmented.area), max_seconds)
