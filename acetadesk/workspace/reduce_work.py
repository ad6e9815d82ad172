"""The Reduce step's long tasks, without Qt: the reduction and the printable models, each in a child
process (`base/processes.run_in_process` with the functions of `tasks/reduce_task.py`).

The CT goes to the child as a .npy file in the session's scratch folder (written once per CT),
the fragments likewise; the models come back as files the user chose.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction.reduce import Reduction
from acetadesk.tasks.reduce_task import ReductionResult


@dataclass
class ReductionInputs:
    """What the reduction job needs, gathered on the UI thread."""

    volume: Volume
    labels: np.ndarray
    side: str
    lower_hu: float
    session: Any

    @classmethod
    def of(cls, ws: Any) -> ReductionInputs:
        """From the workspace; raises with what to do first."""
        if ws.volume is None:
            raise ReductionError("Load a CT first.")
        ws.reducing.check_ready()
        return cls(ws.volume, ws.reducing.labels, ws.reducing.side, float(ws.display.lower_hu), ws.reducing)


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
    np.save(out / "fragments.npy", inputs.labels)
    result = run_in_process(
        run_reduction_job,
        task,
        ct_file=str(ct_file),
        fragments_file=str(out / "fragments.npy"),
        side=inputs.side,
        lower_hu=inputs.lower_hu,
        out_dir=str(out / "result"),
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


@dataclass
class ModelInputs:
    """What the models job needs, gathered on the UI thread."""

    volume: Volume
    result: ReductionResult
    reduction: Reduction
    mode: str
    clearance_mm: float
    parameters: dict
    out: Path
    template_out: Path | None

    @classmethod
    def of(cls, ws: Any, out: str | Path, template_out: str | Path | None) -> ModelInputs:
        """From the workspace (nudges applied); the output files are checked now, before the work."""
        from acetadesk.base.files_atomic import check_writable
        from acetadesk.surface.mesh import MESH_SUFFIXES

        s = ws.reducing
        if s.result is None or ws.volume is None:
            raise ReductionError("Reduce the fragments first (Reduce).")
        for p in (out, template_out):
            if p is not None and Path(p).suffix.lower() not in MESH_SUFFIXES:
                raise ReductionError(f"cannot write {Path(p).name}: use one of {', '.join(MESH_SUFFIXES)}")
            if p is not None:
                check_writable(p, "the model file")
        return cls(
            ws.volume,
            s.result,
            s.nudged(),
            s.mode,
            s.clearance_mm,
            ws.filter_parameters.as_dict(),
            Path(out),
            Path(template_out) if template_out else None,
        )


def make_models(inputs: ModelInputs, task: Task) -> dict:
    """The reduced model (and the mirror template) in a child process, written to the chosen files."""
    from acetadesk.base.processes import run_in_process
    from acetadesk.tasks.reduce_task import run_models_job

    return run_in_process(
        run_models_job,
        task,
        ct_file=inputs.result.ct_file,
        result=inputs.result,
        reduction=inputs.reduction,
        mode=inputs.mode,
        clearance_mm=inputs.clearance_mm,
        parameters=inputs.parameters,
        out=str(inputs.out),
        template_out=str(inputs.template_out) if inputs.template_out else None,
    )


def models_summary(result: dict) -> str:
    """One line for the status bar."""
    m = result["model"]
    bodies = f"{m['bodies']} bod{'y' if m['bodies'] == 1 else 'ies'}"
    also = (
        f" and the mirror template {Path(result['template_out']).name}" if result.get("template_out") else ""
    )
    return f"Wrote the reduced model {Path(result['out']).name} ({m['mode']}, {bodies}){also}"
