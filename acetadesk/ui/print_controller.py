"""Printing state of the window: estimates, placement on the bed, slicing, the printer and its jobs.

Slicing runs CuraEngine in a child process (`acetadesk.tasks.print_tasks`); the printer half (one
`PrinterConnection`, its events on the UI thread, the Qt-free `PrintRoom` state the panels show)
is `printer_controls.PrinterControls`. The job record is the shared SQLite file, so the print-room
monitor shows the same jobs.
"""

from __future__ import annotations

import contextlib
import logging
import re
import tempfile
import time
from datetime import datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING

from PySide6.QtCore import QObject, QTimer, Signal

from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.progress import Task
from acetadesk.tasks import print_tasks
from acetadesk.ui.printer_controls import PrinterControls
from acetadesk.ui.workers import Job, JobHost, JobRunner

if TYPE_CHECKING:
    import pyvista as pv

    from acetadesk.printing.jobs import JobRecord

log = logging.getLogger(__name__)


def record_label(label: str) -> str:
    """A case label the job record accepts (letters, digits, _ . -; at most 40)."""
    out = re.sub(r"[^A-Za-z0-9_.\-]+", "_", label.strip()).strip("_.-") or "case"
    return out[:40]


def ready_at(print_time_s: float, start: datetime | None = None) -> datetime:
    """When a print started now (or at `start`) will be done."""
    return (start or datetime.now()) + timedelta(seconds=float(print_time_s))


def default_target(now: datetime | None = None, hour: int = 7, minute: int = 30) -> datetime:
    """The next morning's surgery: the next 07:30 at least 8 hours away."""
    now = now or datetime.now()
    target = now.replace(hour=hour, minute=minute, second=0, microsecond=0)
    return target if target - now > timedelta(hours=8) else target + timedelta(days=1)


class PrintController(PrinterControls, QObject):
    """Estimates, bed, slicing, printer connection and job list for the window and the monitor."""

    estimatesChanged = Signal()
    placementChanged = Signal()
    slicedChanged = Signal()
    printerState = Signal(str, str)  # state, message
    printerProgress = Signal(object)  # JobProgress
    temperatures = Signal()
    jobsChanged = Signal()
    jobEnded = Signal(str, str)  # outcome, message
    progress = Signal(str, str, float)
    failed = Signal(str, str, str)
    status = Signal(str)
    busyChanged = Signal(bool)
    comparisonProgress = Signal(float)  # the unfiltered estimate running in the background; -1 when none
    poseProgress = Signal(float)  # the shell's other poses tried in the background; -1 when none
    printerEvent = Signal(object, object)  # (connection, event) from its sender thread, queued

    def __init__(self, session=None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.session = session  # the main Controller (None in the print-room monitor)
        self.host = JobHost("acetadesk-print-", self)
        self.jobs = self.host.runner
        self.host.forward_to(self)
        # the unfiltered comparison runs apart: it never holds up slicing or sending
        self.comparison_jobs = JobRunner(serial=True, parent=self)
        self.comparison_job: Job | None = None
        self.pose_job: Job | None = None
        self._estimate_round = 0  # a comparison finishing after a newer estimate began is dropped
        self.profile_id: str | None = None
        self.estimates: dict[str, dict] = {}
        self.refusals: dict[str, str] = {}
        self.placement: dict | None = None
        self.placed_mesh: pv.PolyData | None = None
        self.sliced: dict | None = None
        self.layout = "in_place"  # a shell made from fragments: print it in place, or laid apart
        self.laid_apart_model: str | None = None  # the bodies laid apart, as one STL
        self.laid_apart_placement: dict | None = None  # ... on the bed (the bed view's)
        self.in_place_placement: dict | None = None
        self.target_time: datetime = default_target()
        self._record: JobRecord | None = None
        self._init_printer(JobRunner(serial=True, parent=self))
        self._refresh = QTimer(self, interval=2000)
        self._refresh.timeout.connect(self._refresh_jobs)
        self._refresh.start()
        if hasattr(session, "modelsChanged"):  # the main Controller (tests hand a plain holder)
            session.modelsChanged.connect(self._models_changed)

    def _refresh_jobs(self) -> None:
        self.check_record()
        self.jobsChanged.emit()

    # --- jobs --------------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while estimating or slicing."""
        return self.jobs.busy

    @property
    def current_job(self) -> Job | None:
        """The last estimate, slice or connection job."""
        return self.host.current

    def _run(self, name: str, fn, on_done) -> Job:
        return self.host.run(name, fn, on_done)

    def cancel(self) -> None:
        """Cancel the running estimate or slice."""
        self.host.cancel()

    @property
    def record(self) -> JobRecord:
        """The job record (opened on first use)."""
        if self._record is None:
            from acetadesk.printing.jobs import JobRecord

            self._record = JobRecord()
        return self._record

    def list_jobs(self, limit: int = 200) -> list[dict]:
        """Jobs of the record, newest first ([] when it cannot be read)."""
        try:
            return self.record.list(limit)
        except AcetaDeskError as exc:
            self.status.emit(str(exc))
            return []

    def _label(self) -> str:
        case = self.session.case if self.session is not None else None
        return record_label(case.label if case is not None else "case")

    def _model_files(self, folder: Path | None = None) -> dict[str, str]:
        """The shell and the unfiltered segmentation as STL files (in the scratch folder or `folder`)."""
        from acetadesk.surface.mesh import write_mesh

        s = self.session
        meshes = s.ws.print_meshes() if s is not None else {}
        if "shell" not in meshes:
            raise AcetaDeskError("There is no shell yet: run the filter first.")
        self._for_model = s.ws.print_model
        out = {}
        for name, mesh in meshes.items():  # the chosen model goes as 'shell' (workspace.print_meshes)
            path = Path(folder or self.host.folder) / f"{name}.stl"
            write_mesh(mesh, path)
            out[name] = str(path)
        return out

    def _body_files(self, folder: Path) -> list[str]:
        """A shell made from fragments: each body as an STL file ([] for a single shell)."""
        from acetadesk.surface.mesh import write_mesh
        from acetadesk.workspace.fragment_filter import bodies

        s = self.session
        if s is None:
            return []
        out = []
        for b in bodies(s.ws):
            path = folder / f"body_{b.label}.stl"
            write_mesh(b.mesh, path)
            out.append(str(path))
        return out

    def set_layout(self, layout: str) -> None:
        """Which the Slice button makes: the bodies 'in_place' (one piece of G-code, the relative
        positions kept) or 'laid_apart' (each on a flat side, apart on the bed)."""
        if layout not in ("in_place", print_tasks.LAID_APART):
            raise ValueError(f"unknown layout {layout!r}")
        if layout != self.layout:
            laid = layout == print_tasks.LAID_APART
            chosen = self.laid_apart_placement if laid else self.in_place_placement
            self.layout = layout
            if chosen is not None:  # the bed shows what the Slice button makes
                self._set_placement(chosen)
        self.estimatesChanged.emit()

    def _estimate_laid_apart(self, bodies: list[str], out: str, profile_id: str | None) -> None:
        """The bodies laid apart on the bed, estimated in the background after the shell."""
        from acetadesk.base.processes import run_in_process

        round_ = self._estimate_round

        def job(task: Task) -> dict:
            return run_in_process(
                print_tasks.estimate_laid_apart, task, bodies=bodies, profile_id=profile_id, out_dir=out
            )

        def done(res: dict) -> None:
            if round_ != self._estimate_round:
                return
            self.laid_apart_model = res["model"]
            self.laid_apart_placement = res["placement"]
            if self.layout == print_tasks.LAID_APART and res["placement"] is not None:
                self._set_placement(res["placement"])
            self.estimates.update(res["estimates"])
            self.refusals.update(res["refusals"])
            self._keep_case_estimates()
            self.estimatesChanged.emit()

        self.host.run("Laid apart", job, done, runner=self.comparison_jobs, quiet=True)

    def _models_changed(self) -> None:
        """Another model chosen for printing: the estimates and the slice of the old one go."""
        s = self.session
        if s is not None and getattr(self, "_for_model", None) not in (None, s.ws.print_model):
            self.cancel_comparison()
            self.estimates, self.refusals, self.sliced, self._for_model = {}, {}, None, None
            self.estimatesChanged.emit()
            self.slicedChanged.emit()

    # --- estimate, placement, slice ---------------------------------------------------------------
    def estimate(self) -> None:
        """Estimate the shell on its best-ranked pose (and place it); then, in the background, its
        other poses (`_refine_pose`) and the unfiltered segmentation (`_estimate_comparison`)."""
        from acetadesk.base.processes import run_in_process

        out = tempfile.mkdtemp(prefix="estimate-", dir=self.host.folder)
        try:  # this estimate's own files: the background jobs read them while a slice writes its own
            models = self._model_files(Path(out))
            bodies = self._body_files(Path(out))
        except AcetaDeskError as exc:
            self.failed.emit("Estimate", str(exc), "")
            return
        self.cancel_comparison()
        self._estimate_round += 1
        compare = {k: v for k, v in models.items() if k == "segmentation" and len(models) > 1}
        models = {k: v for k, v in models.items() if k not in compare}
        profile_id = self.profile_id
        started = time.time()

        def job(task: Task) -> dict:
            return run_in_process(
                print_tasks.estimate_case,
                task,
                models=models,
                profile_id=profile_id,
                out_dir=out,
            )

        def done(res: dict) -> None:
            self.estimates = dict(res["estimates"])
            self.refusals = dict(res["refusals"])
            self.laid_apart_model = self.laid_apart_placement = None
            self.in_place_placement = res["placement"]
            self._set_placement(res["placement"])
            self.sliced = None
            if self.session is not None and self.session.case is not None:
                case = self.session.case
                case.estimates = {
                    k: {kk: vv for kk, vv in v.items() if kk != "settings"} for k, v in self.estimates.items()
                }
                case.record_step(
                    "estimate",
                    started,
                    {"profile": profile_id or "default"},
                    {
                        k: {"print_time_s": v["print_time_s"], "filament_g": v["filament_g"]}
                        for k, v in self.estimates.items()
                    },
                )
                self.session.schedule_autosave()
            self.estimatesChanged.emit()
            self.slicedChanged.emit()
            if self.refusals:
                self.failed.emit("Estimate", " ".join(self.refusals.values()), "")
            else:
                from acetadesk.printing.slicing.estimate_copy import copy_note

                note = self.estimates.get("shell", {}).get("sliced_copy")
                self.status.emit(
                    "Shell estimate ready"
                    + (f" ({copy_note(note)})" if note else "")
                    + "; trying its other poses in the background"
                )
            if "shell" in self.estimates:
                self._refine_pose(models["shell"], out, profile_id)
            if compare:
                self._estimate_comparison(compare, out, profile_id)
            if bodies:
                self._estimate_laid_apart(bodies, out, profile_id)

        self._run("Estimate", job, done)

    def _keep_case_estimates(self) -> None:
        if self.session is not None and self.session.case is not None:
            self.session.case.estimates = {
                k: {kk: vv for kk, vv in v.items() if kk != "settings"} for k, v in self.estimates.items()
            }
            self.session.schedule_autosave()

    def _refine_pose(self, model: str, out: str, profile_id: str | None) -> None:
        """The shell's next poses in the background (the first one's slice is reused); a faster one
        replaces the estimate and the placement. A slice made before keeps the pose known then."""
        from acetadesk.base.processes import run_in_process
        from acetadesk.printing.slicing.estimate import format_duration

        round_ = self._estimate_round
        known = dict(self.estimates["shell"])

        def job(task: Task) -> dict:
            return run_in_process(
                print_tasks.refine_pose,
                task,
                model=model,
                name="shell",
                profile_id=profile_id,
                out_dir=out,
                known=known,
            )

        def done(res: dict) -> None:
            self.poseProgress.emit(-1.0)
            if round_ != self._estimate_round:
                return
            before = self.estimates.get("shell", known)
            self.estimates["shell"] = res["estimate"]
            self._keep_case_estimates()
            if res["changed"]:
                self.in_place_placement = res["placement"]
                if self.layout != print_tasks.LAID_APART:
                    self._set_placement(res["placement"])
                text = (
                    f"Faster pose found: {format_duration(before['print_time_s'])} -> "
                    f"{format_duration(res['estimate']['print_time_s'])} ({res['estimate']['orientation']})"
                )
                if self.sliced is not None:
                    text += "; the G-code sliced before keeps the earlier pose: slice again to use it"
                self.status.emit(text)
            else:
                self.status.emit("Other poses tried: the first one stays the fastest")
            self.estimatesChanged.emit()

        refine = self.host.run(
            "Other poses",
            job,
            done,
            runner=self.comparison_jobs,
            quiet=True,
            on_fail=lambda: self.poseProgress.emit(-1.0),
        )
        refine.signals.progress.connect(lambda _st, f: self.poseProgress.emit(f))
        self.pose_job = refine
        self.poseProgress.emit(0.0)

    def _estimate_comparison(self, models: dict[str, str], out: str, profile_id: str | None) -> None:
        """The unfiltered segmentation's estimate, after the shell's, in the background."""
        from acetadesk.base.processes import run_in_process

        round_ = self._estimate_round

        def job(task: Task) -> dict:
            return run_in_process(
                print_tasks.estimate_case,
                task,
                models=models,
                profile_id=profile_id,
                out_dir=out,
                place=False,
            )

        def done(res: dict) -> None:
            self.comparisonProgress.emit(-1.0)
            if round_ != self._estimate_round:
                return
            self.estimates.update(res["estimates"])
            self.refusals.update(res["refusals"])
            self._keep_case_estimates()
            self.estimatesChanged.emit()
            self.status.emit("Estimates ready")

        comparison = self.host.run(
            "Comparison",
            job,
            done,
            runner=self.comparison_jobs,
            quiet=True,
            on_fail=lambda: self.comparisonProgress.emit(-1.0),
        )
        comparison.signals.progress.connect(lambda _st, f: self.comparisonProgress.emit(f))
        self.comparison_job = comparison
        self.comparisonProgress.emit(0.0)

    def cancel_comparison(self) -> None:
        """Stop the unfiltered comparison if it is running (its result is not needed now)."""
        if self.comparison_jobs.busy:  # queued or running
            self.comparison_jobs.cancel_all()
            self.comparisonProgress.emit(-1.0)
            self.poseProgress.emit(-1.0)

    def _set_placement(self, placement: dict) -> None:
        import pyvista as pv

        self.placement = placement
        self.placed_mesh = pv.PolyData(placement["placed"])  # an STL; keeps the normals the child computed
        self.placementChanged.emit()

    def reduction_percent(self) -> float | None:
        """How much less time the shell takes than the unfiltered segmentation."""
        from acetadesk.printing.slicing.estimate import reduction_percent

        if "shell" in self.estimates and "segmentation" in self.estimates:
            return reduction_percent(
                self.estimates["segmentation"]["print_time_s"], self.estimates["shell"]["print_time_s"]
            )
        return None

    def slice(self, flavor: str = "marlin") -> None:
        """Slice the shell for printing (Marlin for USB, UltiGCode for the printer's own SD menu)."""
        from acetadesk.base.processes import run_in_process
        from acetadesk.tasks.print_tasks import chosen_rotation

        try:
            model = self._model_files()["shell"]
        except AcetaDeskError as exc:
            self.failed.emit("Slice", str(exc), "")
            return
        laid_apart = self.layout == print_tasks.LAID_APART
        if laid_apart and self.laid_apart_model is None:
            self.failed.emit(
                "Slice",
                self.refusals.get(print_tasks.LAID_APART)
                or "Estimate first: the bodies are laid apart on the bed by the estimate.",
                "",
            )
            return
        if not laid_apart and self.placement is not None and not self.placement["fits"]:
            self.failed.emit("Slice", self.placement["message"], "")
            return
        # the pose known now: a faster one the background finds later is for the next slice
        rot = chosen_rotation(self.estimates.get("shell", {}))
        rotation = None if rot is None else rot.tolist()
        if laid_apart:  # as laid out: each body on its flat side, apart
            assert self.laid_apart_model is not None
            model, rotation = self.laid_apart_model, [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
        label = self._label()
        out = str(self.host.folder / f"{label}_{flavor}.gcode")
        profile_id = self.profile_id
        started = time.time()

        def job(task: Task) -> dict:
            res = run_in_process(
                print_tasks.slice_for_print,
                task,
                model=model,
                out=out,
                profile_id=profile_id,
                flavor=flavor,
                rotation=rotation,
            )
            from acetadesk.printing.jobs import JobRecord

            with JobRecord() as rec:  # this thread's own connection
                jid = rec.start(
                    "slice",
                    label,
                    model=Path(model),
                    gcode=Path(res["gcode"]),
                    printer=res["printer"],
                    settings=res["settings"],
                    estimate={"print_time_s": res["print_time_s"], "filament_mm": res["filament_mm"]},
                )
                rec.finish(jid, "finished", f"sliced ({res['flavor']})")
            return res

        def done(res: dict) -> None:
            self.sliced = res
            if self.session is not None and self.session.case is not None:
                from acetadesk import case as case_mod

                folder = self.session.case_folder or case_mod.autosave_folder(self.session.case)
                with contextlib.suppress(OSError):  # the G-code stays usable where it is
                    res["case_file"] = case_mod.copy_file_into(folder, res["gcode"], "gcode")
                self.session.case.jobs.append(
                    {
                        "kind": "slice",
                        "flavor": flavor,
                        "gcode": res.get("case_file"),
                        "print_time_s": res["print_time_s"],
                    }
                )
                self.session.case.record_step(
                    "slice",
                    started,
                    {"flavor": flavor, "layout": "laid_apart" if laid_apart else "in_place"},
                    {"print_time_s": res["print_time_s"], "layers": res["layer_count"]},
                )
                self.session.schedule_autosave()
            self.slicedChanged.emit()
            self.jobsChanged.emit()
            self.status.emit(
                f"Sliced: {res['layer_count']} layers, ready at "
                f"{ready_at(res['print_time_s']):%H:%M} if started now"
            )

        self._run("Slice", job, done)

    def print_time_s(self) -> float | None:
        """The shell's print time: from the slice, else the estimate."""
        if self.sliced:
            return float(self.sliced["print_time_s"])
        chosen = print_tasks.LAID_APART if self.layout == print_tasks.LAID_APART else "shell"
        if chosen in self.estimates:
            return float(self.estimates[chosen]["print_time_s"])
        return None

    def save_to_card(self, drive: str | Path) -> None:
        """Write the sliced G-code to an SD card (8.3 name)."""
        from acetadesk.printing.sdcard import write_to_card

        sliced = self.sliced  # the job's own: a new slice may replace (or clear) self.sliced meanwhile
        if not sliced:
            self.failed.emit("SD card", "Slice the shell first.", "")
            return
        gcode = Path(sliced["gcode"])
        label = self._label()

        def job(task: Task) -> Path:
            target = write_to_card(gcode, Path(drive))
            from acetadesk.printing.jobs import JobRecord

            with JobRecord() as rec:
                jid = rec.start(
                    "sd-card",
                    label,
                    gcode=gcode,
                    printer=sliced.get("printer", ""),
                    estimate={"print_time_s": sliced["print_time_s"]},
                )
                rec.finish(jid, "finished", f"written to {target.name}")
            return target

        def done(target: Path) -> None:
            self.status.emit(f"Wrote {target}: put the card in the printer and choose it in its Print menu")
            self.jobsChanged.emit()

        self._run("Write to the SD card", job, done)

    def shutdown(self) -> None:
        """Stop slicing and close the printer connection."""
        self._refresh.stop()
        self.comparison_jobs.cancel_all()
        self.jobs.cancel_all()
        self.jobs.wait(20000)  # the scratch folder goes last, after the connection is closed
        self.comparison_jobs.wait(20000)
        self.printer_jobs.wait(20000)
        self.close_printer()
        if self._record is not None:
            self._record.close()
            self._record = None
        self.host.shutdown(0)
