"""Slicing a model with a printer profile: load, place, resolve settings, run CuraEngine.

This is what the desktop app and the CLI call. `slice_model` runs in the caller's thread and
reports progress and honours cancellation through a `Task`; the engine itself runs in a child
process. `choose_orientation` tries the promising resting poses and keeps the fastest.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import trimesh

from acetadesk.base.errors import MeshError, PrintingError
from acetadesk.base.files_atomic import atomic_output
from acetadesk.base.progress import Task
from acetadesk.printing.gcode import feature_extrusion_mm, summarize
from acetadesk.printing.slicing import engine as engine_mod
from acetadesk.printing.slicing.cura_resolver import ResolvedSettings
from acetadesk.printing.slicing.placement import (
    CUP_CLEAN_MM2,
    BuildVolume,
    Cup,
    ModelTooLarge,  # noqa: F401  (re-exported: callers catch it from here)
    Orientation,
    PlacedModel,
    candidate_orientations,
    find_cup,
    fit_by_turning,
    paper_orientation,
    place_on_plate,
    score_geometry,
)
from acetadesk.printing.slicing.profiles import PrinterProfile, get_profile
from acetadesk.surface.mesh_files import check_model_geometry, read_model_trimesh

log = logging.getLogger(__name__)

TIME_TIE_FRACTION = 0.02
"""Orientations whose print times differ by less than this share tie; less support then wins."""


@dataclass
class SliceResult:
    """One sliced model: where the G-code is and the engine's real figures."""

    model: str
    gcode_path: Path | None
    """None for a pose an estimate already knew (`choose_orientation`'s ``known``): not sliced again."""
    print_time_s: float
    filament_mm: float
    filament_mm3: float
    layer_count: int | None
    flavor: str
    orientation: str
    size_mm: tuple[float, float, float]
    engine_seconds: float
    engine_version: str
    settings: dict[str, Any] = field(default_factory=dict)
    support_filament_mm: float | None = None
    feature_filament_mm: dict[str, float] = field(default_factory=dict)
    orientation_candidates: list[dict[str, Any]] = field(default_factory=list)
    triangles: int | None = None
    """Triangles of the mesh sliced."""
    warnings: list[str] = field(default_factory=list)
    """What is wrong with the model that the engine prints around (open or non-manifold edges)."""


def load_mesh(source: Path | str | trimesh.Trimesh | Any) -> trimesh.Trimesh:
    """A triangle mesh from a file (STL/OBJ/PLY/3MF...), a trimesh or a pyvista surface, in mm.

    Files are read by the project's one model reader (`surface.mesh_files`) and a pyvista surface
    meets its rules too: a model with no printable volume, a NaN vertex or a damaged STL is refused
    with `MeshError` in one sentence. A trimesh is taken as it is (it comes from this reader).
    """
    if isinstance(source, trimesh.Trimesh):
        mesh = source
    elif isinstance(source, str | os.PathLike):
        mesh = read_model_trimesh(source)
    elif hasattr(source, "faces") and hasattr(source, "points"):  # pyvista.PolyData
        surface = source.triangulate() if hasattr(source, "triangulate") else source
        points = np.asarray(surface.points, dtype=float)
        faces = np.asarray(surface.faces, dtype=np.int64).reshape(-1, 4)[:, 1:]
        check_model_geometry(points, faces, "the model")
        mesh = trimesh.Trimesh(points, faces, process=False)
    else:
        raise MeshError(f"cannot slice a {type(source).__name__}; give a model file or a mesh")
    if len(mesh.faces) == 0:
        raise MeshError("the model holds no triangles; export the model again")
    return mesh


def model_warnings(mesh: trimesh.Trimesh) -> list[str]:
    """What the slicer will have to guess at: open edges (holes) and edges shared by > 2 triangles.

    CuraEngine closes small holes and drops what it cannot close, so such a model prints, but parts
    of it may be missing or filled; the surface filter's shells never have either.
    """
    edges = np.asarray(mesh.edges_sorted, dtype=np.int64)
    if len(edges) == 0:
        return []
    keys = edges[:, 0] * (int(edges.max()) + 1) + edges[:, 1]  # one integer per undirected edge
    _, counts = np.unique(keys, return_counts=True)
    open_edges = int(np.count_nonzero(counts == 1))
    shared = int(np.count_nonzero(counts > 2))
    out = []
    if open_edges:
        out.append(
            f"the model is not closed ({open_edges:,} open edges): the slicer fills or drops "
            "what it cannot close, so the print may lack parts or fill holes; make the model "
            "with AcetaDesk's filter, or repair it (e.g. close the holes) first"
        )
    if shared:
        out.append(
            f"{shared:,} edges are shared by more than two triangles (a non-manifold model): "
            "the slicer may print walls inside it; repair the model first"
        )
    return out


def build_volume(profile: PrinterProfile, resolved: ResolvedSettings) -> BuildVolume:
    """The profile's build volume with the margin its adhesion (brim, skirt, raft) takes."""
    adhesion = str(resolved.global_values.get("adhesion_type", "none"))
    width = float(resolved.extruder_values.get("skirt_brim_line_width", 0.4))
    if adhesion == "brim":
        margin = int(resolved.extruder_values.get("brim_line_count", 0)) * width
    elif adhesion == "skirt":
        margin = (
            float(resolved.extruder_values.get("skirt_gap", 0))
            + int(resolved.extruder_values.get("skirt_line_count", 0)) * width
        )
    elif adhesion == "raft":
        margin = float(resolved.extruder_values.get("raft_margin", 0))
    else:
        margin = 0.0
    w, d, h = profile.build_volume_mm
    return BuildVolume(w, d, h, margin, profile.name)


def _scaled(task: Task, start: float, end: float, prefix: str = "") -> Task:
    """A task whose progress maps into [start, end] of ``task`` and shares its cancel token."""

    def progress(stage: str, fraction: float) -> None:
        task.progress(f"{prefix}{stage}", start + (end - start) * max(0.0, min(1.0, fraction)))

    return Task(progress=progress, cancel=task.cancel)


def slice_placed(
    placed: PlacedModel,
    out: Path,
    resolved: ResolvedSettings,
    *,
    model_name: str,
    task: Task | None = None,
    engine: Path | None = None,
    threads: int | None = None,
    settings_record: Mapping[str, Any] | None = None,
    measure_features: bool = True,
) -> SliceResult:
    """Slice a model already placed on the plate into ``out``.

    The engine writes beside ``out`` under a temporary name, which becomes ``out`` only when the
    G-code is complete (`files_atomic.atomic_output`): a failed, cancelled or killed slice leaves
    nothing half-written there, and a previous file at ``out`` unchanged.
    """
    task = task or Task()
    exe = engine or engine_mod.find_engine()
    version = engine_mod.engine_version(exe)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as partial:
        with tempfile.TemporaryDirectory(prefix=work_prefix("slice")) as tmp:
            folder = Path(tmp)
            stl = folder / "model.stl"
            placed.mesh.export(stl, file_type="stl")
            definition = engine_mod.write_engine_definitions(resolved, folder)
            args = list(engine_mod.iter_engine_arguments(definition, [stl], partial, threads))
            run = engine_mod.run_engine(
                exe, args, env={"CURA_ENGINE_SEARCH_PATH": str(folder)}, task=task, output=partial
            )
        if run.return_code != 0 or not partial.is_file() or partial.stat().st_size == 0:
            detail = "; ".join(run.errors[-3:]) or "; ".join(list(run.tail)[-3:])
            raise engine_mod.SlicingFailed(f"CuraEngine failed (exit {run.return_code}): {detail}")
        elapsed = engine_mod.last_time_elapsed(partial)
        print_time = run.print_time_s if run.print_time_s is not None else elapsed
        if print_time is None:
            raise engine_mod.SlicingFailed("CuraEngine reported no print time; the G-code may be empty")
        diameter = float(resolved.extruder_values.get("material_diameter", 2.85))
        area = np.pi * (diameter / 2) ** 2
        if run.filament_m is not None:
            filament_mm = run.filament_m * 1000.0
            filament_mm3 = filament_mm * area
        elif run.filament_mm3 is not None:
            filament_mm3 = run.filament_mm3
            filament_mm = filament_mm3 / area
        else:
            raise engine_mod.SlicingFailed("CuraEngine reported no filament use")
        engine_mod.fix_gcode_header(partial, run)
        summary = summarize(partial)
        features = feature_extrusion_mm(partial) if measure_features else {}
    support = sum(v for k, v in features.items() if k.startswith("SUPPORT")) if features else None
    return SliceResult(
        model=model_name,
        gcode_path=out,
        print_time_s=float(print_time),
        filament_mm=float(filament_mm),
        filament_mm3=float(filament_mm3),
        layer_count=summary.layer_count,
        flavor=str(resolved.global_values.get("machine_gcode_flavor")),
        orientation=placed.orientation.label,
        size_mm=placed.size_mm,
        engine_seconds=run.seconds,
        engine_version=version,
        settings=dict(settings_record or {}),
        support_filament_mm=support,
        feature_filament_mm=features,
        triangles=len(placed.mesh.faces),
    )


@dataclass
class OrientationReport:
    """One tried orientation: the mesh's estimate of support, and the engine's figures if sliced."""

    label: str
    rotation: list[list[float]]
    size_mm: tuple[float, float, float]
    support_volume_mm3: float
    print_time_s: float | None = None
    support_filament_mm: float | None = None
    filament_mm: float | None = None
    chosen: bool = False
    cup_overhang_mm2: float | None = None
    """Area of the acetabular cup that overhangs in this pose (None: the model has no cup)."""

    @property
    def cup_clean(self) -> bool:
        """No support (and no sagging) inside the cup: the surgeon's working surface stays clean."""
        return self.cup_overhang_mm2 is None or self.cup_overhang_mm2 <= CUP_CLEAN_MM2

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON and the job record."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["cup_clean"] = self.cup_clean
        return out


def _support_geometry(resolved: ResolvedSettings) -> tuple[float, bool, float]:
    support_on = bool(resolved.global_values.get("support_enable"))
    angle = float(resolved.extruder_values.get("support_angle", 90)) if support_on else 90.0
    everywhere = str(resolved.global_values.get("support_type", "everywhere")) == "everywhere"
    return angle, everywhere, float(resolved.global_values.get("layer_height", 0.2))


def rank_orientations(
    mesh: trimesh.Trimesh,
    profile: PrinterProfile,
    resolved: ResolvedSettings,
    *,
    task: Task | None = None,
    cup: Cup | str | None = "find",
) -> list[tuple[Orientation, OrientationReport]]:
    """Every candidate pose that fits, best first by the mesh alone: a clean cup first, then the
    least support volume, then the lowest. Raises `ModelTooLarge` when none fits."""
    task = task or Task()
    volume = build_volume(profile, resolved)
    angle, everywhere, layer = _support_geometry(resolved)
    found = find_cup(mesh) if cup == "find" else cup
    reports: list[tuple[Orientation, OrientationReport]] = []
    smallest: tuple[float, float, float] | None = None
    candidates = candidate_orientations(mesh, cup=found)  # type: ignore[arg-type]
    for i, cand in enumerate(candidates):
        task.report("placement: comparing orientations", i / max(1, len(candidates)))
        fitted = fit_by_turning(mesh, cand, volume)
        if fitted is None:
            size = tuple(float(v) for v in _extents(mesh, cand.rotation))
            if smallest is None or max(volume.overflow(size)) < max(volume.overflow(smallest)):
                smallest = size  # type: ignore[assignment]
            continue
        score = score_geometry(mesh, fitted, volume, angle, everywhere, layer, cup=found)  # type: ignore[arg-type]
        reports.append(
            (
                fitted,
                OrientationReport(
                    fitted.label,
                    fitted.rotation.round(6).tolist(),
                    score.size_mm,
                    round(score.support_volume_mm3, 1),
                    cup_overhang_mm2=None
                    if score.cup_overhang_mm2 is None
                    else round(score.cup_overhang_mm2, 1),
                ),
            )
        )
    if not reports:
        raise volume.refusal(smallest or tuple(mesh.extents))
    reports.sort(key=lambda r: (not r[1].cup_clean, r[1].support_volume_mm3, r[1].size_mm[2]))
    return reports


def poses_to_slice(
    ranked: list[tuple[Orientation, OrientationReport]], top_k: int
) -> list[tuple[Orientation, OrientationReport]]:
    """The ``top_k`` best-ranked poses; only poses with a clean cup when there are any."""
    clean = [r for r in ranked if r[1].cup_clean]
    return (clean or ranked)[: max(1, top_k)]


def better_pose(a: OrientationReport, b: OrientationReport) -> bool:
    """Whether sliced pose ``a`` beats ``b``: a clean cup first, then the faster (within
    `TIME_TIE_FRACTION` they tie), then less support filament."""
    if a.cup_clean != b.cup_clean:
        return a.cup_clean
    ta, tb = a.print_time_s or float("inf"), b.print_time_s or float("inf")
    if abs(ta - tb) <= TIME_TIE_FRACTION * min(ta, tb):
        return (a.support_filament_mm or 0.0) < (b.support_filament_mm or 0.0)
    return ta < tb


KnownPoses = Sequence[tuple[np.ndarray, SliceResult]]
"""Poses of a mesh already sliced with the same settings: (rotation, the engine's figures)."""

SAME_ROTATION_ATOL = 1e-4
"""Rotations whose entries differ by less than this are the same pose (ranks are rounded to 1e-6)."""


def known_result(known: KnownPoses | None, rotation: np.ndarray, triangles: int) -> SliceResult | None:
    """The figures of a pose already sliced on a mesh of as many triangles (None when unknown)."""
    for rot, result in known or ():
        same = np.allclose(np.asarray(rot, dtype=float), rotation, atol=SAME_ROTATION_ATOL)
        if same and result.triangles == triangles:
            return result
    return None


def choose_orientation(
    mesh: trimesh.Trimesh,
    profile: PrinterProfile,
    resolved: ResolvedSettings,
    *,
    top_k: int = 2,
    task: Task | None = None,
    engine: Path | None = None,
    threads: int | None = None,
    workdir: Path | None = None,
    known: KnownPoses | None = None,
) -> tuple[Orientation, list[OrientationReport], SliceResult | None]:
    """Try resting poses (`rank_orientations`); slice the ``top_k`` best with a clean cup; keep the
    fastest (ties: less support). With ``workdir`` the winner's slice is kept there and returned
    (so it need not be sliced again), else the third item is None. A pose in ``known`` (sliced
    before with these settings) is not sliced again: its figures are used, and when it wins the
    returned result is that known one (no G-code)."""
    task = task or Task()
    ranked = rank_orientations(mesh, profile, resolved, task=_scaled(task, 0.0, 0.2))
    volume = build_volume(profile, resolved)
    trial = poses_to_slice(ranked, top_k)
    best: tuple[Orientation, OrientationReport, SliceResult] | None = None
    with tempfile.TemporaryDirectory(prefix=work_prefix("orient")) as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        for i, (orientation, report) in enumerate(trial):
            sub = _scaled(
                task,
                0.2 + 0.8 * i / len(trial),
                0.2 + 0.8 * (i + 1) / len(trial),
                f"placement {i + 1}/{len(trial)}: ",
            )
            result = known_result(known, np.asarray(orientation.rotation), len(mesh.faces))
            if result is None:
                placed = place_on_plate(mesh, orientation, volume)
                result = slice_placed(
                    placed,
                    folder / f"orientation-{i}.gcode",
                    resolved,
                    model_name="trial",
                    task=sub,
                    engine=engine,
                    threads=threads,
                )
            else:
                result = replace(result, orientation=orientation.label)
                sub.report("known from the first estimate", 1.0)
            report.print_time_s = result.print_time_s
            report.support_filament_mm = round(result.support_filament_mm or 0.0, 1)
            report.filament_mm = round(result.filament_mm, 1)
            if best is None or better_pose(report, best[1]):
                if best is not None and best[2].gcode_path is not None:
                    best[2].gcode_path.unlink(missing_ok=True)
                best = (orientation, report, result)
            elif result.gcode_path is not None:
                result.gcode_path.unlink(missing_ok=True)
        assert best is not None
        best[1].chosen = True
        kept = best[2] if workdir is not None else None
    return best[0], [r for _, r in ranked], kept


_WORK_NAME = re.compile(r"acetadesk-(?:orient|slice|estimate)-(\d+)-")


def work_prefix(kind: str) -> str:
    """``acetadesk-<kind>-<pid>-``: the process id lets a later run remove what a killed one left."""
    return f"acetadesk-{kind}-{os.getpid()}-"


def sweep_stale_work(folder: Path) -> int:
    """Remove the working folders of slices whose process is gone (killed); return how many."""
    removed = 0
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return 0
    for entry in entries:
        m = _WORK_NAME.match(entry.name)
        if m is None or not entry.is_dir() or int(m.group(1)) == os.getpid():
            continue
        if psutil.pid_exists(int(m.group(1))):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        removed += not entry.exists()
    return removed


def _extents(mesh: trimesh.Trimesh, rotation: np.ndarray) -> np.ndarray:
    pts = (rotation @ mesh.vertices.T).T
    return pts.max(axis=0) - pts.min(axis=0)


def slice_model(
    model: Path | str | trimesh.Trimesh | Any,
    out: Path,
    profile: PrinterProfile | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    flavor: str | None = None,
    orientation: Orientation | str | None = None,
    task: Task | None = None,
    engine: Path | None = None,
    threads: int | None = None,
    top_k: int = 2,
    model_name: str | None = None,
    known: KnownPoses | None = None,
) -> SliceResult:
    """Slice a model into ``out`` with a profile (default: Ultimaker 2+, paper settings).

    ``orientation``: None or ``"asis"`` keeps the model as loaded (laid on the plate and centred),
    ``"auto"`` tries resting poses and keeps the fastest with a clean cup (`choose_orientation`),
    ``"paper"`` is the paper's pose (`placement.paper_orientation`), an `Orientation` is a manual choice.
    ``known`` (estimates only, with ``"auto"``): poses sliced before are not sliced again; when one
    of them wins, nothing is written to ``out`` and the result's ``gcode_path`` is None.
    Raises `ModelTooLarge` with the overflow when it does not fit, `Cancelled` when cancelled.
    """
    task = task or Task()
    profile = profile or get_profile()
    overrides = dict(overrides or {})
    sweep_stale_work(Path(tempfile.gettempdir()))
    sweep_stale_work(Path(out).parent)
    mesh = load_mesh(model)
    warnings = model_warnings(mesh)
    name = model_name or (Path(model).name if isinstance(model, str | os.PathLike) else "model")
    resolved = profile.resolve(overrides, flavor)
    volume = build_volume(profile, resolved)
    if orientation == "auto":
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=work_prefix("orient"), dir=out.parent) as work:
            _, reports, kept = choose_orientation(
                mesh,
                profile,
                resolved,
                top_k=top_k,
                task=task,
                engine=engine,
                threads=threads,
                workdir=Path(work),
                known=known,
            )
            assert kept is not None
            if kept.gcode_path is not None:
                with atomic_output(out) as partial:  # the winner's slice is the result: no second slice
                    os.replace(kept.gcode_path, partial)
                kept.gcode_path = out
        kept.model = name
        kept.settings = {
            **profile.settings,
            **overrides,
            "machine_gcode_flavor": resolved.global_values.get("machine_gcode_flavor"),
        }
        kept.orientation_candidates = [r.as_dict() for r in reports]
        kept.warnings = warnings
        return kept
    if orientation == "paper":
        chosen = paper_orientation(mesh) or Orientation(np.eye(3), "as loaded (no cup: no paper pose)")
        chosen = fit_by_turning(mesh, chosen, volume) or chosen
        slice_task = task
    elif orientation in (None, "asis"):
        chosen = Orientation(np.eye(3), "as loaded")
        slice_task = task
    elif isinstance(orientation, Orientation):
        chosen = orientation
        slice_task = task
    else:
        raise PrintingError(
            f"orientation must be 'auto', 'paper', 'asis' or an Orientation, not {orientation!r}"
        )
    placed = place_on_plate(mesh, chosen, volume)
    record = {
        **profile.settings,
        **overrides,
        "machine_gcode_flavor": resolved.global_values.get("machine_gcode_flavor"),
    }
    result = slice_placed(
        placed,
        Path(out),
        resolved,
        model_name=name,
        task=slice_task,
        engine=engine,
        threads=threads,
        settings_record=record,
    )
    result.warnings = warnings
    return result
