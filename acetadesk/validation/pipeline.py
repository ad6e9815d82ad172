"""One validation: printed model (CT or surface scan) against the planned shell, as plain data.

This is what the CLI and the desktop Validate tab call: `validate(...)` with a `Task` for progress
and cancel, returning a `ValidationResult` of numbers, arrays and meshes (no Qt, no files).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyvista as pv

from acetadesk.base.errors import ValidationError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.distance import (
    DEFAULT_MIN_FRACTION_WITHIN,
    DEFAULT_TOLERANCE_MM,
    DeviationRegion,
    DistanceStatistics,
    deviation_regions,
    distance_statistics,
    printed_distances,
    verdict,
)
from acetadesk.validation.geometry import MESH_SUFFIXES, TriangleMesh, apply_matrix, load_mesh
from acetadesk.validation.landmarks import Landmarks, pair_landmarks
from acetadesk.validation.pairing import check_printed_near_plan, check_sizes_match
from acetadesk.validation.registration import IcpSettings, RegistrationResult, register


@dataclass(frozen=True)
class HounsfieldBand:
    """A named threshold band for segmenting a CT."""

    name: str
    lower_hu: float
    upper_hu: float | None


PLA_PRINT_BAND = HounsfieldBand("PLA print (paper)", lower_hu=-900.0, upper_hu=-200.0)
"""The paper's band for its printed models. A 0.8 mm PLA wall scanned at 0.75 mm slices reads far
below bulk PLA through partial volume; if your prints read above -200 HU, raise `upper_hu`."""


@dataclass
class ValidationSettings:
    """Everything that decides a validation besides its inputs."""

    tolerance_mm: float = DEFAULT_TOLERANCE_MM
    min_fraction_within: float = DEFAULT_MIN_FRACTION_WITHIN
    refine: bool = True
    allow_scaling: bool = False
    band: HounsfieldBand = PLA_PRINT_BAND
    refilter_ct: bool = True  # run the case's SurfaceFilter on the printed CT, as the paper did
    icp: IcpSettings = field(default_factory=IcpSettings)

    def to_dict(self) -> dict:
        """Plain JSON-ready data."""
        return asdict(self)


@dataclass
class ValidationResult:
    """The outcome of one validation. Meshes are in planned (LPS mm) coordinates."""

    registration: RegistrationResult
    statistics: DistanceStatistics
    regions: list[DeviationRegion]
    passed: bool
    verdict: str
    distances_mm: np.ndarray  # one per planned vertex, signed when `statistics.signed`
    planned: TriangleMesh
    printed: TriangleMesh  # registered onto the plan
    printed_source: str  # "mesh" or "ct"
    settings: ValidationSettings
    filter_parameters: dict | None = None
    timings_s: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The numbers of the CLI's --json: Table 2 row, percentiles, tolerance and verdict."""
        s, r = self.statistics, self.registration
        return {
            "registration_rms_mm": r.rms_mm,
            "method": r.method,
            "n": s.n,
            "mad_mm": s.mad_mm,
            "std_mm": s.std_mm,
            "max_mm": s.max_mm,
            "p95_mm": s.p95_mm,
            "p99_mm": s.p99_mm,
            "tolerance_mm": s.tolerance_mm,
            "within_tolerance": s.within_tolerance,
            "passed": self.passed,
            "verdict": self.verdict,
            "signed": s.signed,
            "mean_signed_mm": s.mean_signed_mm,
            "landmark_rms_mm": r.landmark_rms_mm,
            "icp_rms_mm": r.icp_rms_mm,
            "printed_source": self.printed_source,
        }

    def to_dict(self) -> dict:
        """Everything but the arrays and meshes, JSON-ready."""
        return {
            "summary": self.summary(),
            "statistics": self.statistics.to_dict(),
            "registration": self.registration.to_dict(),
            "regions": [g.to_dict() for g in self.regions],
            "settings": self.settings.to_dict(),
            "filter_parameters": self.filter_parameters,
            "timings_s": self.timings_s,
        }

    def planned_polydata(self) -> pv.PolyData:
        """The planned shell with point data 'distance_mm' (for a 3D view or a .vtp export)."""
        pd = self.planned.to_polydata()
        pd.point_data["distance_mm"] = self.distances_mm
        return pd


def _as_mesh(obj: TriangleMesh | pv.PolyData, what: str) -> TriangleMesh:
    mesh = obj if isinstance(obj, TriangleMesh) else TriangleMesh.from_polydata(obj)
    if len(mesh.faces) == 0:
        raise ValidationError(f"The {what} model has no faces.")
    return mesh.oriented_outward()


def _filter_parameters(params: Any) -> Any:
    from acetadesk.surface.pipeline import FilterParameters

    if params is None:
        return FilterParameters()
    if isinstance(params, dict):
        try:
            return FilterParameters(**params)
        except TypeError as exc:
            raise ValidationError(f"Unknown filter parameter: {exc}.") from exc
    return params


def printed_surface_from_ct(
    volume: Volume,
    band: HounsfieldBand = PLA_PRINT_BAND,
    filter_parameters: Any = None,
    refilter: bool = True,
    task: Task | None = None,
) -> tuple[TriangleMesh, dict | None]:
    """Threshold the printed CT with `band`, extract its surface and run the case's filter on it.

    Returns the printed shell and the filter parameters used (None when not filtered).
    """
    from acetadesk.segmentation.threshold import threshold_mask
    from acetadesk.surface.mesh import extract_surface

    task = task or Task()
    task.report("Segmenting the print", 0.0)
    mask = threshold_mask(volume, band.lower_hu, band.upper_hu)
    if not np.any(mask):
        raise ValidationError(
            f"No voxel of the printed CT lies in {band.lower_hu:g}..{band.upper_hu} HU "
            f"({band.name}); check the scan or adjust the PLA band."
        )
    task.report("Extracting the printed surface", 0.0)
    surface = extract_surface(mask, volume)
    if not refilter:
        return _as_mesh(surface, "printed"), None
    from acetadesk.surface.pipeline import SurfaceFilter

    params = _filter_parameters(filter_parameters)
    shell = SurfaceFilter(params).run(surface, task=task).shell
    used = asdict(params) if is_dataclass(params) and not isinstance(params, type) else dict(vars(params))
    return _as_mesh(shell, "printed"), used


def load_printed(path: str | Path, task: Task | None = None) -> Volume | TriangleMesh:
    """A printed model from disk: a surface scan (STL/PLY/OBJ/VTP/VTK) or a CT (folder or file)."""
    p = Path(path)
    if p.is_file() and p.suffix.lower() in MESH_SUFFIXES:
        return load_mesh(p)
    if not p.exists():
        raise ValidationError(f"Nothing at {p}: give the printed model's CT or surface file.")
    from acetadesk.imaging.load import load_ct

    return load_ct(str(p), task=task)


def validate(
    planned: TriangleMesh | pv.PolyData,
    printed: Volume | TriangleMesh | pv.PolyData,
    *,
    landmarks: tuple[Landmarks, Landmarks] | tuple[np.ndarray, np.ndarray] | None = None,
    settings: ValidationSettings | None = None,
    filter_parameters: Any = None,
    task: Task | None = None,
) -> ValidationResult:
    """Register the printed model to the planned shell and measure every planned vertex.

    `landmarks` = (planned, printed) pairs; without them the alignment is automatic. A CT is
    segmented with `settings.band` and (by default) filtered with `filter_parameters`, the case's
    own (paper defaults when None); a mesh is used as it is.
    """
    settings = settings or ValidationSettings()
    task = task or Task()
    timings: dict[str, float] = {}
    plan = _as_mesh(planned, "planned")
    t0 = time.perf_counter()
    used_params = None
    if isinstance(printed, Volume):
        print_mesh, used_params = printed_surface_from_ct(
            printed, settings.band, filter_parameters, settings.refilter_ct, task
        )
        source = "ct"
    else:
        print_mesh, source = _as_mesh(printed, "printed"), "mesh"
    timings["printed_surface_s"] = time.perf_counter() - t0

    pairs = None
    if landmarks is not None:
        a, b = landmarks
        if isinstance(a, Landmarks) and isinstance(b, Landmarks):
            pa, pb, _ = pair_landmarks(a, b)
        else:
            pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        pairs = (pa, pb)

    check_sizes_match(plan, print_mesh)
    t0 = time.perf_counter()
    locator = SurfaceLocator(print_mesh)
    reg = register(plan, locator, pairs, settings.refine, settings.allow_scaling, settings.icp, task)
    timings["registration_s"] = time.perf_counter() - t0
    check_printed_near_plan(plan, print_mesh, np.linalg.inv(reg.matrix), settings.tolerance_mm)

    t0 = time.perf_counter()
    task.report("Measuring distances", 0.0)
    signed = print_mesh.is_closed()
    to_printed = np.linalg.inv(reg.matrix)
    d = printed_distances(apply_matrix(to_printed, plan.vertices), locator, signed) * reg.scale
    stats = distance_statistics(d, plan.vertex_areas(), settings.tolerance_mm, signed)
    regions = deviation_regions(plan, d, settings.tolerance_mm, signed)
    passed, text = verdict(stats, regions, settings.min_fraction_within)
    task.report("Measuring distances", 1.0)
    timings["distance_s"] = time.perf_counter() - t0
    return ValidationResult(
        registration=reg,
        statistics=stats,
        regions=regions,
        passed=passed,
        verdict=text,
        distances_mm=d,
        planned=plan,
        printed=print_mesh.transformed(reg.matrix),
        printed_source=source,
        settings=settings,
        filter_parameters=used_params,
        timings_s=timings,
    )
