"""The Filter step's run with fragments, without Qt: one shell per fragment in a child process.

See `fragment_filter` for the settings and the bodies kept; the job is `tasks.fragment_filter_task`.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.surface.fragment_shells import check_clearance
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.workspace.work import sections_for, sections_of_bodies


@dataclass
class MadeFragmentShells:
    """A fragment filter run's outcome (like `work.MadeShell`)."""

    models: dict[str, Any]
    sections: Any
    report: dict
    files: dict[str, Path]
    body_sections: dict[int, Any]

    def summary(self, seconds: float) -> str:
        """One line for the status bar."""
        frag = self.report.get("fragments") or {}
        n = len(frag.get("bodies", []))
        gap = frag.get("min_gap_mm")
        gap_text = f", at least {gap:.2f} mm apart" if gap is not None else ""
        return f"Shell ready: {n} bodies (one per fragment){gap_text} in {seconds:.0f} s"


def make_fragment_shells(
    fragments: Any, volume: Volume, params: FilterParameters, clearance_mm: float, work: Path, task: Task
) -> MadeFragmentShells:
    """One shell per fragment in a child process (files under `work`); read its models."""
    from acetadesk.base.processes import run_in_process
    from acetadesk.surface.mesh import read_mesh
    from acetadesk.tasks.filter_task import read_coverage, read_model_arrays
    from acetadesk.tasks.fragment_filter_task import run_fragment_filter_job, write_labels

    check_clearance(clearance_mm)
    out = Path(tempfile.mkdtemp(prefix="filter-fragments-", dir=work))
    task.report("preparing", 0.0)
    labels_file = write_labels(out / "labels.npz", fragments, volume)
    res = run_in_process(
        run_fragment_filter_job,
        task,
        labels_file=str(labels_file),
        out_dir=str(out / "result"),
        parameters=params.as_dict(),
        clearance_mm=float(clearance_mm),
    )
    task.report("loading the shells", 0.96)
    models = {**read_model_arrays(Path(res["arrays"])), "display": read_mesh(res["display"])}
    if res.get("coverage"):  # the uncovered voxels and the part of M on them: drawn, not saved
        models.update(read_coverage(Path(res["coverage"])))
    files = {k: Path(v) for k, v in res["files"].items()}
    sections = sections_for(models["shell"], volume)
    task.report("loading the shells", 1.0)
    return MadeFragmentShells(models, sections, res["report"], files, sections_of_bodies(models, volume))
