"""The filter with fragments as one job on files: labels in, one shell per fragment out.

Like `filter_task.run_filter_job`, the window runs it in a child process: the fragment labels (and
their table: names, colours) travel as a compressed .npz, the bodies come back as files (one STL a
body, the bodies together as the printed-in-place shell, the segmented models) and as plain arrays.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.surface.pipeline import STAGE_WEIGHTS

BODY_PREFIX = "fragment_"
"""Models named fragment_<label>: the shell of one fragment."""

_STAGE = re.compile(r"fragment (\d+)/(\d+): (.*)")


def body_name(label: int) -> str:
    """The model name of fragment `label`'s shell."""
    return f"{BODY_PREFIX}{int(label)}"


def body_labels(models) -> list[int]:
    """The fragment labels whose shells are among `models` (sorted)."""
    return sorted(int(k[len(BODY_PREFIX) :]) for k in models if re.fullmatch(rf"{BODY_PREFIX}\d+", k))


def write_labels(path: Path, fragments, reference: Volume) -> Path:
    """Store a `FragmentSet` (labels and table) and its grid for `run_fragment_filter_job`."""
    np.savez_compressed(
        path,
        labels=np.asarray(fragments.labels, dtype=np.uint8),
        spacing=np.asarray(reference.spacing),
        origin=np.asarray(reference.origin),
        direction=np.asarray(reference.direction),
        table=np.asarray(json.dumps(fragments.report())),
    )
    return path


def read_labels(path: Path):
    """The `FragmentSet` and an (empty) reference grid written by `write_labels`."""
    from acetadesk.segmentation.fragment_files import fragments_from_labels

    with np.load(path, allow_pickle=False) as d:
        labels = d["labels"]
        ref = Volume(
            np.broadcast_to(np.int16(0), labels.shape),
            tuple(d["spacing"]),
            tuple(d["origin"]),
            d["direction"],
        )
        table = json.loads(str(d["table"]))
    return fragments_from_labels(labels, float(np.prod(ref.spacing)) / 1000.0, table), ref


def whole_job_progress(task: Task) -> Task:
    """The per-body reports of `filter_fragments` ('fragment 2/3: prune', fraction of the stage) as
    one bar over all bodies, never going back."""
    weights = {k: v for k, v in STAGE_WEIGHTS.items() if k != "coverage"}
    total = sum(weights.values())
    starts, acc = {}, 0.0
    for name, w in weights.items():
        starts[name] = acc
        acc += w
    reached = [0.0]

    def progress(stage: str, fraction: float) -> None:
        m = _STAGE.fullmatch(stage)
        if m and m.group(3) in weights:
            i, n, name = int(m.group(1)), int(m.group(2)), m.group(3)
            within = (starts[name] + weights[name] * max(0.0, min(1.0, fraction))) / total
            reached[0] = max(reached[0], 0.9 * ((i - 1) + within) / max(n, 1))
        task.report(stage, reached[0])

    return Task(progress, task.cancel)


def run_fragment_filter_job(
    task: Task, labels_file: str, out_dir: str, parameters: dict, clearance_mm: float
) -> dict:
    """One shell per fragment with the clearance; writes every body, their union, the segmented
    models and a display copy; returns the files and the report."""
    from acetadesk.surface.fragment_shells import filter_fragments
    from acetadesk.surface.mesh import make_mesh, with_normals, write_mesh
    from acetadesk.surface.pipeline import FilterParameters
    from acetadesk.surface.topology import faces_of
    from acetadesk.tasks.filter_task import display_copy, write_coverage, write_model_arrays

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    fragments, ref = read_labels(Path(labels_file))
    params = FilterParameters.from_dict(parameters)
    shells = filter_fragments(fragments, ref, params, clearance_mm, whole_job_progress(task))
    task.report("saving", 0.9)
    combined = shells.combined()
    segs = [b.segmented for b in shells.bodies]
    offsets = np.cumsum([0] + [s.n_points for s in segs[:-1]])
    segmented = make_mesh(
        np.concatenate([np.asarray(s.points) for s in segs]),
        np.concatenate([faces_of(s) + o for s, o in zip(segs, offsets, strict=True)]),
    )
    models = {"shell": combined, "segmentation": segmented}
    files = {"shell": out / "shell.stl", "segmentation": out / "segmentation.stl"}
    for b in shells.bodies:
        models[body_name(b.label)] = b.shell
        files[body_name(b.label)] = out / f"{body_name(b.label)}.stl"
    for name, path in files.items():
        write_mesh(models[name], path)
    write_model_arrays(out / "models.npz", models)
    write_mesh(with_normals(display_copy(combined)), out / "shell_display.vtp")
    if shells.coverage is not None:
        write_coverage(out / "coverage.npz", shells.coverage)
    report = fragment_report(shells, combined)
    report["total_s"] = round(time.perf_counter() - t0, 2)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    task.report("saving", 0.95)  # the window reads the models for the rest
    return {
        "files": {k: str(v) for k, v in files.items()},
        "display": str(out / "shell_display.vtp"),
        "arrays": str(out / "models.npz"),
        "coverage": str(out / "coverage.npz") if shells.coverage is not None else None,
        "report": report,
    }


def fragment_report(shells, combined) -> dict:
    """The filter report of a fragmented shell: the union's statistics, checks true only when every
    body passes, and the bodies themselves (`FragmentShells.report`) under 'fragments'."""
    from acetadesk.surface.mesh import mesh_stats

    bodies = shells.report()
    checks = [b["checks"] or {} for b in bodies["bodies"]]
    agg = {
        k: all(bool(c.get(k)) for c in checks)
        for k in ("watertight", "printable")
        if all(k in c for c in checks)
    }
    timings: dict[str, float] = {}
    for b in shells.bodies:
        for k, v in b.result.timings_s.items():
            timings[k] = round(timings.get(k, 0.0) + v, 3)
    return {
        "shell": mesh_stats(combined),
        "checks": agg,
        "timings_s": timings,
        "fragments": bodies,
        "coverage": bodies.get("coverage"),  # where the single shell's report has it
        "parameters": shells.bodies[0].result.parameters.as_dict() if shells.bodies else {},
    }
