"""The reduction as one job: CT and fragments in; the reduction, reduced model and mirror template out.

`acetadesk reduce` calls `run_reduction` and `write_reduction_outputs`; the window runs
`run_reduction_job` and `run_models_job` in a child process (`base/processes.run_in_process`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acetadesk import __version__
from acetadesk.base.files_atomic import atomic_write
from acetadesk.base.progress import Task, staged
from acetadesk.imaging.volume import Volume
from acetadesk.reduction.mirror import template_model
from acetadesk.reduction.model import (
    CLEARANCE_MM,
    ReducedModel,
    reduced_labels,
    reduced_model,
    template_shell,
)
from acetadesk.reduction.pipeline import CtReduction, reduce_ct
from acetadesk.reduction.reduce import Reduction, part
from acetadesk.reduction.report import reduction_report
from acetadesk.surface.mesh_files import write_model
from acetadesk.surface.pipeline import FilterParameters, FilterResult, peak_memory_mb

STAGES = {"separate": 0.2, "symmetry": 0.1, "reduce": 0.2, "reduced model": 0.3, "mirror template": 0.2}


@dataclass
class ReductionOutcome:
    """What one reduction produced."""

    ct: CtReduction
    model: ReducedModel | None = None
    template: FilterResult | None = None
    timings_s: dict[str, float] = field(default_factory=dict)


@dataclass
class ReductionResult:
    """What the window's reduction job hands back: the reduction and the files the models job needs."""

    reduction: Reduction
    symmetry_score_mm: float
    timings_s: dict[str, float]
    fragments_file: str
    """The fragments at the threshold (labels on the CT grid, .npy)."""
    other_file: str
    """The other hemipelvis (bit-packed mask, `tasks.filter_task.write_mask`)."""
    ct_file: str = ""
    """The CT the job read (`write_ct`), for the models job."""


def write_ct(path: Path, volume: Volume) -> Path:
    """The CT's voxels (.npy beside a .json of its grid) for a child process."""
    np.save(path.with_suffix(".npy"), volume.array)
    grid = {"spacing": volume.spacing, "origin": volume.origin, "direction": volume.direction.tolist()}
    path.with_suffix(".json").write_text(json.dumps(grid))
    return path.with_suffix(".npy")


def read_ct(path: str | Path) -> Volume:
    """The CT written by `write_ct` (its voxels mapped from the file, not copied)."""
    p = Path(path)
    grid = json.loads(p.with_suffix(".json").read_text())
    return Volume(np.load(p, mmap_mode="r"), grid["spacing"], grid["origin"], np.asarray(grid["direction"]))


def run_reduction_job(
    task: Task,
    ct_file: str,
    fragments_file: str,
    side: str,
    lower_hu: float,
    out_dir: str,
    separation_file: str | None = None,
    midline_x_mm: float | None = None,
) -> ReductionResult:
    """The window's reduction (a child process): separation (unless given), symmetry plane,
    registration."""
    from acetadesk.tasks.filter_task import write_mask

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ct = read_ct(ct_file)
    labels = np.load(fragments_file)
    separation = None
    if separation_file is not None and midline_x_mm is not None:
        separation = (np.load(separation_file), float(midline_x_mm))
    stages = staged(task, {k: STAGES[k] for k in ("separate", "symmetry", "reduce")})
    red = reduce_ct(ct, labels, side, lower_hu, stages, separation)
    frag_file = out / "fragments_at_threshold.npy"
    np.save(frag_file, red.fragments)
    other_file = write_mask(out / "other_side.npz", red.other, ct)
    timings = {**red.timings_s, **red.reduction.timings_s}
    return ReductionResult(red.reduction, red.symmetry_score_mm, timings, str(frag_file), str(other_file))


def run_models_job(
    task: Task,
    ct_file: str,
    fragments_file: str,
    other_file: str,
    reduction: Reduction,
    mode: str,
    clearance_mm: float,
    parameters: dict,
    out_dir: str,
    made: dict | None = None,
    table: dict | None = None,
) -> dict:
    """The window's printable models (a child process): the reduced model and the mirror template,
    written as STL files in `out_dir` and handed back as meshes."""
    from acetadesk.tasks.filter_task import read_mask

    ct = read_ct(ct_file)
    fragments = np.load(fragments_file)
    other, _ = read_mask(Path(other_file))
    params = FilterParameters.from_dict(parameters)
    model, shell, timings = make_models(
        ct, fragments, other, reduction, mode, clearance_mm, params, True, task, made, table
    )
    assert shell is not None
    files = {"reduced": Path(out_dir) / "reduced.stl", "mirror": Path(out_dir) / "mirror.stl"}
    write_model(model.shell, files["reduced"])
    write_model(shell.shell, files["mirror"])
    bodies = {b.label: b.shell for b in model.shells.bodies} if model.shells is not None else {}
    return {
        "model": model.report(),
        "template": shell.report()["checks"],
        "timings_s": timings,
        "reduced": model.shell,
        "mirror": shell.shell,
        "bodies": bodies,
        "files": {k: str(v) for k, v in files.items()},
    }


def make_models(
    ct: Volume,
    fragments: np.ndarray,
    other: np.ndarray,
    reduction: Reduction,
    mode: str = "joined",
    clearance_mm: float = CLEARANCE_MM,
    parameters: FilterParameters | None = None,
    template: bool = True,
    task: Task | None = None,
    made: dict | None = None,
    table: dict | None = None,
) -> tuple[ReducedModel, FilterResult | None, dict[str, float]]:
    """The reduced model (fragments in their reduced positions) and the mirror template's shell;
    `made`: apart shells made before, in their reduced places; `table`: label -> (name, colour)."""
    task = task or Task()
    timings = {}
    t0 = time.perf_counter()
    reduced = reduced_labels(
        fragments, ct, reduction.matrices(), reduction.order(), part(task, "reduced model", 0.0, 0.1)
    )
    model = reduced_model(
        reduced, mode, clearance_mm, parameters, part(task, "reduced model", 0.1, 1.0), made, table
    )
    timings["reduced_model"] = time.perf_counter() - t0
    shell = None
    if template:
        t0 = time.perf_counter()
        m = template_model(other, ct, reduction.template_matrix)
        shell = template_shell(m, parameters, part(task, "mirror template", 0.0, 1.0))
        timings["mirror_template"] = time.perf_counter() - t0
    return model, shell, timings


def run_reduction(
    ct: Volume,
    fragments: np.ndarray,
    side: str,
    lower_hu: float,
    mode: str = "joined",
    clearance_mm: float = CLEARANCE_MM,
    parameters: FilterParameters | None = None,
    template: bool = True,
    task: Task | None = None,
) -> ReductionOutcome:
    """Reduce the fragments onto the mirrored other side, then make the printable models."""
    task = staged(task or Task(), STAGES)
    t0 = time.perf_counter()
    red = reduce_ct(ct, fragments, side, lower_hu, task)
    model, shell, timings = make_models(
        ct, red.fragments, red.other, red.reduction, mode, clearance_mm, parameters, template, task
    )
    timings = {**red.timings_s, **timings, "total": time.perf_counter() - t0}
    return ReductionOutcome(red, model, shell, timings)


def write_reduced(model: ReducedModel, out: Path) -> list[Path]:
    """Write the reduced model: an apart model to `.stl` or `.3mf` as its bodies (one STL of all
    and one per fragment beside it, or one named, coloured 3MF object per fragment); otherwise one
    mesh. Returns the files."""
    if model.shells is not None and out.suffix.lower() in (".stl", ".3mf"):
        from acetadesk.surface.fragment_shells import write_fragment_models

        return write_fragment_models(model.shells, out)
    return [write_model(model.shell, out)]


def write_reduction_outputs(
    outcome: ReductionOutcome, out: Path, template_out: Path | None, report_path: Path | None, source: dict
) -> dict:
    """Write the reduced model, the mirror template and the JSON report (each atomically)."""
    written = write_reduced(outcome.model, out) if outcome.model is not None else []
    if template_out is not None and outcome.template is not None:
        write_model(outcome.template.shell, template_out)
    red = outcome.ct
    report = {
        "acetadesk_version": __version__,
        "source": source,
        "side": red.side,
        "lower_hu": red.lower_hu,
        **reduction_report(red.reduction),
        "symmetry_residual_mm": round(red.symmetry_score_mm, 3),
        "reduced_model": outcome.model.report() if outcome.model is not None else None,
        "mirror_template": outcome.template.report()["checks"] if outcome.template is not None else None,
        "timings_s": {k: round(v, 2) for k, v in outcome.timings_s.items()},
        "peak_memory_mb": round(peak_memory_mb(), 1),
        "outputs": {
            "reduced": str(out),
            "reduced_files": [str(f) for f in written],
            "template": str(template_out) if template_out else None,
        },
    }
    if report_path is not None:
        atomic_write(report_path, json.dumps(report, indent=2))
    return report
