"""The open case's long tasks, without Qt: reopen a case, make the shell, the shell's section tables.

Each takes a `Task` (progress and cancel) and returns plain objects; the window runs them in jobs,
the tests call them directly.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk import case as case_mod
from acetadesk.base.progress import Task
from acetadesk.imaging.slices import VIEWS, SliceGeometry
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.workspace.state import MODEL_NAMES, saved_model_names

log = logging.getLogger(__name__)


@dataclass
class ReopenedCase:
    """Everything `Workspace.restore` needs, read off the UI thread."""

    opened: case_mod.OpenedCase
    volume: Volume
    labelmap: LabelMap
    models: dict[str, Any]
    sections: Any
    surface: Any
    reduction: Any = None
    """(manifest dict, Reduction, other side's mask) of the saved Reduce step, or None."""
    body_sections: dict[int, Any] | None = None


@dataclass
class MadeShell:
    """A filter run's outcome: the models, their section tables, the report, the files written."""

    models: dict[str, Any]
    sections: Any
    report: dict
    files: dict[str, Path]

    def summary(self, seconds: float) -> str:
        """One line for the status bar."""
        s = self.report.get("shell", {})
        coverage = self.report.get("coverage") or {}
        missing = (
            f"; it does not cover {100 * coverage['uncovered_share']:.0f}% of the bone (see the Filter step)"
            if coverage.get("poor")
            else ""
        )
        return (
            f"Shell ready: {s.get('vertices', 0):,} vertices, "
            f"{s.get('volume_mm3', 0) / 1000:.1f} cm³ in {seconds:.0f} s{missing}"
        )


def read_case(folder: str | Path, task: Task) -> ReopenedCase:
    """Read a saved case: its CT, segmentation, models, the shell's sections and a 3D preview."""
    from acetadesk.surface.preview import preview_surface

    opened = case_mod.open_case(folder)
    volume = opened.load_ct(task)
    saved = opened.segmentation()
    lm = saved.labelmap(volume) if saved else LabelMap(volume)
    models = {n: opened.read_model(n) for n in saved_model_names(opened.case.models) if opened.model_path(n)}
    sections = sections_for(models.get("shell"), volume)
    surface = preview_surface(np.asarray(lm.mask), volume)
    bodies = sections_of_bodies(models, volume)
    return ReopenedCase(opened, volume, lm, models, sections, surface, saved_reduction(opened), bodies)


def saved_reduction(opened: case_mod.OpenedCase) -> Any:
    """The saved Reduce step (manifest dict, Reduction, other side) or None; a damaged file is
    logged and left out (the rest of the case opens)."""
    from acetadesk.base.errors import AcetaDeskError
    from acetadesk.reduction.saved import read_reduction

    path = opened.reduction_path()
    if path is None:
        return None
    try:
        reduction, other = read_reduction(path)
    except AcetaDeskError as exc:
        log.warning("%s", exc)
        return None
    return opened.case.reduction, reduction, other


def make_shell(
    mask: np.ndarray, volume: Volume, params: FilterParameters, work: Path, task: Task
) -> MadeShell:
    """Run the surface filter on `mask` in a child process (files under `work`); read its models."""
    from acetadesk.base.processes import run_in_process
    from acetadesk.base.progress import staged
    from acetadesk.surface.mesh import read_mesh
    from acetadesk.tasks.filter_task import (
        JOB_STAGE_WEIGHTS,
        read_coverage,
        read_model_arrays,
        run_filter_job,
        write_mask,
    )

    out = Path(tempfile.mkdtemp(prefix="filter-", dir=work))
    task = staged(task, JOB_STAGE_WEIGHTS)  # one bar over the whole job, never going back
    task.report("preparing", 0.0)
    mask_file = write_mask(out / "mask.npz", mask, volume)
    res = run_in_process(
        run_filter_job,
        task,
        mask_file=str(mask_file),
        out_dir=str(out / "result"),
        parameters=params.as_dict(),
    )
    task.report("loading the shell", 0.0)
    models = {**read_model_arrays(Path(res["arrays"])), "display": read_mesh(res["display"])}
    if res.get("coverage"):  # the uncovered voxels and the part of M on them: drawn, not saved
        models.update(read_coverage(Path(res["coverage"])))
    files = {k: Path(res[k]) for k in MODEL_NAMES}
    task.report("loading the shell", 0.6)
    sections = sections_for(models["shell"], volume)
    task.report("loading the shell", 1.0)
    return MadeShell(models, sections, res["report"], files)


def part_surfaces(parts: dict[str, Any], volume: Volume, task: Task) -> dict[str, Any]:
    """Coarse 3D surfaces of a separation's removed parts, by name (progress only: the label map
    has already changed, so a cancel here would leave it changed without its parts shown)."""
    from acetadesk.surface.preview import preview_surface

    out = {}
    for n, (name, part) in enumerate(parts.items()):
        task.progress("3D view of the removed parts", n / max(len(parts), 1))
        out[name] = preview_surface(part.mask, volume)
    return out


def kept_surface(labelmap: LabelMap, volume: Volume):
    """The coarse 3D surface of the segmentation as it is now."""
    from acetadesk.surface.preview import preview_surface

    return preview_surface(np.array(labelmap.mask), volume)


def sections_for(shell, volume: Volume):
    """Section tables of the shell for the three slice normals (None without a shell)."""
    if shell is None:
        return None
    from acetadesk.surface.sections import MeshSections

    sec = MeshSections(shell)
    sec.prepare([SliceGeometry.of(volume, v).plane(volume, 0)[1] for v in VIEWS])
    return sec


def sections_of_bodies(models: dict[str, Any], volume: Volume) -> dict[int, Any]:
    """Each body's section tables (its contour over the slices, drawn in its fragment's colour)."""
    from acetadesk.tasks.fragment_filter_task import body_labels, body_name

    return {k: sections_for(models[body_name(k)], volume) for k in body_labels(models)}


def discover(folder: Path, task: Task) -> list:
    """The DICOM series in `folder` (the readers are imported here, off the UI thread)."""
    from acetadesk.imaging.dicom import discover_series

    return discover_series(folder, task)


def describe_grid(volume: Volume) -> str:
    """'512 x 512 x 300 voxels, 0.70 x 0.70 x 1.00 mm' (no patient data)."""
    shape = " x ".join(map(str, volume.shape_ijk))
    spacing = " x ".join(f"{s:.2f}" for s in volume.spacing)
    return f"{shape} voxels, {spacing} mm"


def warm_up_readers() -> None:
    """Import the CT readers in a daemon thread (imports are thread-safe; a failure is only logged)."""
    import threading

    def run() -> None:
        try:
            import acetadesk.imaging.load  # noqa: F401
        except Exception:  # the real import, when it is needed, reports the problem
            log.exception("warming up the CT readers failed")

    threading.Thread(target=run, name="acetadesk-warm-up", daemon=True).start()
