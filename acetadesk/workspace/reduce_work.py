"""The Reduce step's long tasks, without Qt: the reduction and the printable models, each in a child
process (`base/processes.run_in_process` with the functions of `tasks/reduce_task.py`).

The CT goes to the child as a .npy file in the session's scratch folder (written once per CT), the
case's fragments and the Segment step's separation (when it stands, for this side) likewise; the
models come back as files in the scratch folder and as meshes: the workspace keeps them beside the
shell (the Print step can take them; Export writes them where the user chooses).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import ExportError, ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import Reduction
from acetadesk.tasks.reduce_task import ReductionResult
from acetadesk.workspace.reduction import REDUCE_FIRST, STALE


@dataclass
class ReductionInputs:
    """What the reduction job needs, gathered on the UI thread."""

    volume: Volume
    fragments: Any
    side: str
    lower_hu: float
    session: Any
    separation: tuple[np.ndarray, float] | None = None

    @classmethod
    def of(cls, ws: Any) -> ReductionInputs:
        """From the workspace; raises with what to do first."""
        if ws.volume is None:
            raise ReductionError("Load a CT first.")
        fs = ws.fragments.fragments
        ws.reducing.check_ready(fs)
        side = fractured_side(ws)
        sep = ws.separation
        separation = None
        if sep is not None and sep.active(ws.labelmap) and sep.result.side == side:
            separation = (sep.result.labels, float(sep.result.midline_x_mm))
        return cls(ws.volume, fs, side, float(ws.display.lower_hu), ws.reducing, separation)


def fractured_side(ws: Any) -> str:
    """The side the Reduce step offers: the user's (or the result's), else the Segment step's
    separation's, else where the fragments lie."""
    from acetadesk.workspace.reduction import guess_side

    if ws.reducing.side_chosen or ws.reducing.result is not None:
        return str(ws.reducing.side)
    sep = ws.separation
    if sep is not None and sep.active(ws.labelmap):
        return str(sep.result.side)
    fs = ws.fragments.fragments
    if fs is not None and ws.volume is not None:
        return guess_side(fs.labels, ws.volume)
    return ws.reducing.side


def _ct_file(session: Any, volume: Volume, work: Path) -> Path:
    """The CT's file for the child, written once per CT (a new CT brings a new session)."""
    from acetadesk.tasks.reduce_task import write_ct

    path = session.ct_file
    if path is None or not Path(path).is_file():
        work.mkdir(parents=True, exist_ok=True)
        path = write_ct(Path(tempfile.mkdtemp(prefix="ct-", dir=work)) / "ct", volume)
        session.ct_file = path
    return Path(path)


def reduce(inputs: ReductionInputs, work: Path, task: Task) -> ReductionResult:
    """Run the reduction in a child process (the window stays live)."""
    from acetadesk.base.processes import run_in_process
    from acetadesk.tasks.reduce_task import run_reduction_job

    task.report("preparing", 0.0)
    ct_file = _ct_file(inputs.session, inputs.volume, work)
    out = Path(tempfile.mkdtemp(prefix="reduce-", dir=work))
    np.save(out / "fragments.npy", inputs.fragments.labels)
    separation_file = None
    if inputs.separation is not None:
        separation_file = str(out / "separation.npy")
        np.save(separation_file, inputs.separation[0])
    result = run_in_process(
        run_reduction_job,
        task,
        ct_file=str(ct_file),
        fragments_file=str(out / "fragments.npy"),
        side=inputs.side,
        lower_hu=inputs.lower_hu,
        out_dir=str(out / "result"),
        separation_file=separation_file,
        midline_x_mm=None if inputs.separation is None else inputs.separation[1],
    )
    result.ct_file = str(ct_file)
    return result


def summary(result: ReductionResult) -> str:
    """One line for the status bar."""
    moved = [f for f in result.reduction.fragments if f.label != min(result.reduction.matrices())]
    parts = ", ".join(f"{f.name} {f.translation_mm:.1f} mm / {f.rotation_deg:.1f}°" for f in moved)
    seconds = sum(
        result.timings_s.get(k, 0.0) for k in ("separation", "symmetry", "surfaces", "registration")
    )
    return f"Reduced in {seconds:.0f} s: {parts}"


def reduction_writer(session: Any):
    """A writer of the case's `reduction.npz` for this session (a save job calls it)."""
    from acetadesk.reduction.saved import write_reduction
    from acetadesk.tasks.filter_task import read_mask

    result, other_mask = session.result, session.other
    reduction = result.reduction

    def write(path: Path) -> Path:
        other = other_mask
        if other is None and result.other_file and Path(result.other_file).is_file():
            other = read_mask(Path(result.other_file))[0]
        return write_reduction(path, reduction, other)

    return write


@dataclass
class ModelInputs:
    """What the models job needs, gathered on the UI thread."""

    volume: Volume
    session: Any
    result: ReductionResult
    reduction: Reduction
    fragments: Any
    mode: str
    clearance_mm: float
    parameters: dict
    work: Path
    made: dict[int, Any]

    @classmethod
    def of(cls, ws: Any, work: Path) -> ModelInputs:
        """From the workspace (nudges applied); raises with what to do first."""
        s = ws.reducing
        if s.result is None or ws.volume is None:
            raise ReductionError(REDUCE_FIRST)
        fs = ws.fragments.fragments
        if s.stale(fs) or fs is None:
            raise ReductionError(STALE)
        from acetadesk.reduction.model import MODES

        if s.mode not in MODES:
            raise ReductionError(f"the reduced model is one of {', '.join(MODES)}, not {s.mode!r}")
        params = ws.filter_parameters.as_dict()
        reduction = s.nudged()
        made = {}
        if s.mode == "apart":
            for label, (at, shell) in made_before(ws, params).items():
                moved = shell.copy()
                m = reduction.fragment(label).matrix @ np.linalg.inv(at)
                moved.points = rigid.apply(m, np.asarray(shell.points))
                made[label] = moved
        return cls(ws.volume, s, s.result, reduction, fs, s.mode, s.clearance_mm, params, Path(work), made)


def made_before(ws: Any, params: dict) -> dict[int, tuple[np.ndarray, Any]]:
    """Shells of the fragments made before at this clearance and with these filter parameters, with
    the motion they lie at: the Filter step's per-fragment bodies (models 'fragment_<k>', in the CT
    position) while its shell is current, then the last apart model's (they win)."""
    s = ws.reducing
    fs = ws.fragments.fragments
    out: dict[int, tuple[np.ndarray, Any]] = {}
    settings = getattr(ws, "fragment_filter", None)
    same_filter = ws.case is not None and (ws.case.filter_report or {}).get("parameters") == params
    same_clearance = settings is not None and abs(float(settings.clearance_mm) - s.clearance_mm) < 1e-9
    if same_clearance and same_filter and not ws.shell_stale and fs is not None:
        for f in fs.fragments:
            body = ws.models.get(f"fragment_{f.label}")
            if body is not None:
                out[f.label] = (np.eye(4), body)
    if s.bodies_key == (s.clearance_mm, repr(sorted(params.items()))):
        out.update(s.bodies)
    return out


def make_models(inputs: ModelInputs, task: Task) -> dict:
    """The reduced model and the mirror template in a child process, as files in the scratch folder."""
    from acetadesk.base.processes import run_in_process
    from acetadesk.tasks.filter_task import write_mask
    from acetadesk.tasks.reduce_task import run_models_job

    task.report("preparing", 0.0)
    ct_file = _ct_file(inputs.session, inputs.volume, inputs.work)
    out = Path(tempfile.mkdtemp(prefix="models-", dir=inputs.work))
    result = inputs.result
    other_file = result.other_file
    if not other_file or not Path(other_file).is_file():  # a reopened case: its saved mask
        if inputs.session.other is None:
            raise ReductionError("the saved reduction has no mirror template's side; Reduce again")
        other_file = str(write_mask(out / "other_side.npz", inputs.session.other, inputs.volume))
    from acetadesk.segmentation.threshold import threshold_mask

    lower = inputs.session.lower_hu if inputs.session.lower_hu is not None else 250.0
    at_threshold = np.where(threshold_mask(inputs.volume, lower), inputs.fragments.labels, 0)
    np.save(out / "fragments.npy", at_threshold.astype(np.int16))
    table = {f.label: (f.name, tuple(f.colour)) for f in inputs.fragments.fragments}
    return run_in_process(
        run_models_job,
        task,
        ct_file=str(ct_file),
        fragments_file=str(out / "fragments.npy"),
        other_file=other_file,
        reduction=inputs.reduction,
        mode=inputs.mode,
        clearance_mm=inputs.clearance_mm,
        parameters=inputs.parameters,
        out_dir=str(out),
        made=inputs.made,
        table=table,
    )


def models_made(ws: Any, made: dict, reduction: Reduction) -> str:
    """The models job finished: the workspace keeps the models; one line for the status bar."""
    s = ws.reducing
    meshes = {"reduced": made["reduced"], "mirror": made["mirror"]}
    ws.reduced_models_made(meshes, {k: Path(made["files"][k]) for k in meshes})
    if made.get("bodies"):
        s.bodies = {k: (reduction.fragment(k).matrix, shell) for k, shell in made["bodies"].items()}
        s.bodies_key = (s.clearance_mm, repr(sorted(ws.filter_parameters.as_dict().items())))
    s.last_model = made["model"]
    return models_summary(made)


def models_summary(result: dict) -> str:
    """One line for the status bar."""
    m = result["model"]
    bodies = f"{m['bodies']} bod{'y' if m['bodies'] == 1 else 'ies'}"
    gap = f", at least {m['min_gap_mm']:.2f} mm apart" if m.get("min_gap_mm") is not None else ""
    return (
        f"Made the reduced model ({m['mode']}, {bodies}{gap}) and the mirror template: Print or Export them"
    )


def export_model(ws: Any, name: str, path: str | Path) -> list[Path]:
    """Write the case's model `name` where the user asked (the reduced model by `export_reduced`)."""
    from acetadesk.surface.mesh import write_mesh

    if name == "reduced":
        return export_reduced(ws, path)
    mesh = ws.models.get(name)
    if mesh is None:
        raise ExportError(f"There is no {name} model yet: run the filter first.")
    return [write_mesh(mesh, path)]


def export_reduced(ws: Any, path: str | Path) -> list[Path]:
    """Write the reduced model the user exports. An apart model to `.stl` or `.3mf` is written as
    its bodies (`fragment_filter.write_bodies`: one STL of all and one per fragment beside it, or
    one named, coloured 3MF object per fragment, to be printed and handled apart); a joined model,
    or any model to another format, as one mesh."""
    from acetadesk.surface.mesh import write_mesh
    from acetadesk.workspace.fragment_filter import write_bodies

    mesh = ws.models.get("reduced")
    if mesh is None:
        raise ExportError("There is no reduced model yet: make it in the Reduce step first.")
    s = ws.reducing
    path = Path(path)
    fs = ws.fragments.fragments
    apart = (s.last_model or {}).get("mode") == "apart" and bool(s.bodies) and fs is not None
    if not apart or path.suffix.lower() not in (".stl", ".3mf"):
        return [write_mesh(mesh, path)]
    table = {f.label: (f.name, tuple(f.colour)) for f in fs.fragments}
    entries = [
        (k, *table.get(k, (f"fragment {k}", (200, 200, 200))), shell)
        for k, (_at, shell) in sorted(s.bodies.items())
    ]
    return write_bodies(entries, mesh, path)
