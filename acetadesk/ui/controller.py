"""The session behind the window: signals and jobs around the Qt-free `Workspace`.

The workspace (`acetadesk.workspace`) holds the open case and its rules; the controller runs its
long calls as jobs off the UI thread (`ui.workers.JobHost`) and tells the views what changed.
Edits of the label map run one at a time on the serial queue (with saves), so the mask never
changes under a running edit; previews (the 3D segmentation surface, the CT's bone) run on a
second queue and are recomputed when they fall behind. Views read the state (the workspace's
fields are readable here by name) and listen to the signals; they never change it directly.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import astuple
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

from acetadesk import case as case_mod
from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.progress import Task
from acetadesk.imaging.slices import WINDOW_PRESETS
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.ui.previews import Previews
from acetadesk.ui.workers import Job, JobHost, weak_callback
from acetadesk.ui.workspace_fields import WorkspaceFields
from acetadesk.workspace import PlannedEdit, Workspace
from acetadesk.workspace import work as ws_work
from acetadesk.workspace.tools import TOOLS, Gesture, GestureInput, tool_title

log = logging.getLogger(__name__)

AUTOSAVE_DELAY_MS = 800
KEPT = "__kept__"  # a separation job's surface of the kept segmentation (shown at once)
WARM_UP_DELAY_MS = 4000  # after the first paint (the bundle shows its window in about 3 s); a load
# that is already running imports them itself

# fmt: off
_EVERYTHING = ("volumeChanged", "maskChanged", "surfaceChanged", "modelsChanged", "sectionsChanged",
               "displayChanged", "cursorChanged", "caseChanged")
# fmt: on


class Controller(WorkspaceFields, QObject):
    """Signals and jobs of one session; the state is `self.ws`, a `Workspace`."""

    volumeChanged = Signal()
    seriesListed = Signal(object, object)  # folder, list[SeriesInfo]
    maskChanged = Signal()
    surfaceChanged = Signal()
    modelsChanged = Signal()
    sectionsChanged = Signal()
    displayChanged = Signal()
    cursorChanged = Signal()
    toolChanged = Signal(str)
    busyChanged = Signal(bool)
    progress = Signal(str, str, float)  # job, stage, fraction
    failed = Signal(str, str, str)  # title, message, details
    info = Signal(str, str)  # title, message (warnings the user should read)
    status = Signal(str)
    caseChanged = Signal()
    stepDone = Signal(str)  # a workflow step finished: 'load', 'segment', 'filter', ...
    partsChanged = Signal()  # the separation's removed parts (or their take-backs) changed
    reductionChanged = Signal()  # the Reduce step's fragments, result or nudges changed
    fragmentsChanged = Signal()  # the fracture fragments (ws.fragments) and their 3D surfaces changed
    saved = Signal(str)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.ws = Workspace()
        self.host = JobHost("acetadesk-session-", self)
        self.jobs = self.host.runner
        self.preview = Previews(self)
        self.previews = self.preview.runner
        self.host.forward_to(self)
        self.ui_state_provider: Callable[[], dict] | None = None  # the window's splitters and tabs
        self.sample_seed_mm: np.ndarray | None = None
        self._parts_shown: list[tuple[str, bool]] = []  # the separation's parts the views show
        self.fragment_surfaces: dict[int, Any] = {}  # label -> coarse 3D surface of each fragment
        self.lock = case_mod.SessionLock()
        self._autosave_timer = QTimer(self, singleShot=True, interval=AUTOSAVE_DELAY_MS)
        self._autosave_timer.timeout.connect(self.autosave)
        # The CT readers (pydicom, SimpleITK) take ~0.3 s to import: do it in the background soon
        # after start-up, so the first "open" neither waits for it nor stalls the window.
        QTimer.singleShot(WARM_UP_DELAY_MS, self, self._warm_up)  # not after this object is gone

    def _warm_up(self) -> None:
        if not self.jobs.busy:  # a running load imports the readers itself
            ws_work.warm_up_readers()

    def _mask_edited(self, _labelmap: LabelMap) -> None:
        self.maskChanged.emit()
        self._parts_maybe_changed()

    def _parts_maybe_changed(self) -> None:
        shown = [(p.name, taken) for p, taken in self.ws.removed_parts()]
        if shown != getattr(self, "_parts_shown", []):
            self._parts_shown = shown
            self.partsChanged.emit()

    # --- jobs -----------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while an edit, a load, the filter or a save runs (editing waits)."""
        return self.host.busy

    @property
    def working(self) -> bool:
        """True while a job the user asked for runs (what the progress bar shows; not autosaves)."""
        return self.host.working

    @property
    def current_job(self) -> Job | None:
        """The last job the user asked for."""
        return self.host.current

    def run_job(self, name: str, fn: Callable[[Task], Any], on_done=None, **options: Any) -> Job:
        """Run `fn(task)` off the UI thread; `on_done(result)` runs on the UI thread."""
        return self.host.run(name, fn, on_done, **options)

    def cancel(self) -> None:
        """Cancel the running long task (the progress bar's Cancel button, Esc)."""
        self.host.cancel()

    def shutdown(self) -> None:
        """Stop background work and release the session lock (the window closes)."""
        self._autosave_timer.stop()
        self.preview.stop()
        self.host.shutdown(30000)
        self.previews.wait(10000)
        self.lock.release()

    # --- loading --------------------------------------------------------------------------------
    def open_path(self, path: str | Path) -> None:
        """Open what the user chose or dropped: a case folder, a DICOM folder or a volume file."""
        path = Path(path)
        if (path / case_mod.MANIFEST).is_file():
            self.open_case(path)
        elif path.is_dir():
            self.run_job(
                "Searching DICOM series",
                lambda task: ws_work.discover(path, task),
                lambda series: self._series_found(path, series),
            )
        else:
            self.load_ct(path)

    def _series_found(self, folder: Path, series: list) -> None:
        self.seriesListed.emit(folder, series)
        usable = [s for s in series if s.is_volume and s.modality == "CT"]
        if len(usable) == 1:
            self.load_ct(folder, usable[0].uid or None)
        elif not usable:
            from acetadesk.imaging.load import choose_series

            choose_series(series, None, str(folder))  # raises the loader's own explanation
        else:
            self.status.emit(f"{len(usable)} CT series in the folder: choose one in the list")

    def load_ct(self, path: str | Path, series_uid: str | None = None) -> None:
        """Load a CT (a DICOM folder with a series, or a volume file) as a new case."""
        path = Path(path)
        started = time.time()

        def read(task: Task) -> Volume:
            from acetadesk.imaging.load import load_ct  # first import (pydicom): not on the UI thread

            return load_ct(path, series_uid, task)

        self.run_job("Loading the CT", read, lambda vol: self.volume_loaded(vol, path, series_uid, started))

    def open_sample(self) -> None:
        """Open the bundled sample case (generated on first use)."""
        from acetadesk.sample import phantom

        def opened(folder: Path) -> None:
            self.sample_seed_mm = np.asarray(phantom.SAMPLE_SEED_MM, dtype=float)
            self.ws.display.lower_hu = float(phantom.SAMPLE_LOWER_HU)
            self.open_path(folder)

        self.run_job("Preparing the sample case", phantom.sample_case_dir, opened)

    def volume_loaded(self, volume: Volume, path: Path, series_uid: str | None, started: float) -> None:
        """A loaded CT becomes the new case (the views all follow)."""
        self.ws.new_case(volume, path, series_uid, started)
        self.ws.labelmap.subscribe(weak_callback(self._mask_edited))  # type: ignore[union-attr]
        self._emit_all()
        self._parts_maybe_changed()
        if volume.warnings:
            self.info.emit("CT loaded with warnings", "\n".join(volume.warnings))
        self.status.emit(f"CT loaded: {ws_work.describe_grid(volume)}")
        self.stepDone.emit("load")
        self.schedule_autosave()
        self.preview.update_ct()

    def _emit_all(self) -> None:
        """Everything changed (a new CT, a reopened case): every view redraws."""
        for name in _EVERYTHING:
            getattr(self, name).emit()

    # --- cases ----------------------------------------------------------------------------------
    def open_case(self, folder: str | Path) -> None:
        """Reopen a saved case exactly as it was left."""
        self.run_job("Opening the case", lambda task: ws_work.read_case(folder, task), self._case_opened)

    def _case_opened(self, r: ws_work.ReopenedCase) -> None:
        self.ws.restore(
            r.opened, r.volume, r.labelmap, r.models, r.sections, r.surface, r.reduction, r.body_sections
        )
        r.labelmap.subscribe(weak_callback(self._mask_edited))
        self.lock.update(self.ws.case_folder)
        self._emit_all()
        self._parts_maybe_changed()
        for warning in self.ws.warnings:
            self.failed.emit("Opening the case", warning, "")
        self.status.emit(f"Opened {r.opened.case.label}")
        self.stepDone.emit("open")
        if r.surface is None:
            self.preview.update_ct()

    def save_case(self, folder: str | Path | None = None, include_patient: bool = False) -> None:
        """Save the case (into `folder` when given: "Save as")."""
        if self.ws.case is None or self.ws.volume is None:
            return
        if folder is not None:
            self.ws.retarget(folder)
        self._save(include_patient=include_patient, explicit=True)

    def schedule_autosave(self) -> None:
        """Autosave shortly (after each step; edits in a row are saved once)."""
        if self.ws.case is not None:
            self._autosave_timer.start()

    def autosave(self) -> None:
        """Save the case now into its folder (or the autosave area when it has none yet)."""
        self._save(include_patient=False, explicit=False)

    def _payload(self, include_patient: bool):
        ui_state = self.ui_state_provider() if self.ui_state_provider is not None else None
        return self.ws.save_payload(include_patient, ui_state)

    def _save(self, include_patient: bool, explicit: bool) -> None:
        if self.ws.case is None or self.ws.volume is None:
            return
        payload = self._payload(include_patient)
        label = self.ws.case.label

        def done(path: Path) -> None:
            self.ws.saved(payload)
            self.lock.update(path)
            self.saved.emit(str(path))
            if explicit:
                self.status.emit(f"Saved {label} in {path}")
            self.caseChanged.emit()

        self.run_job("Saving the case", lambda task: payload.write(), done, quiet=not explicit)

    def save_now(self) -> Path | None:
        """Save synchronously (the window is closing): waits for running edits first."""
        self._autosave_timer.stop()
        self.jobs.wait(30000)
        if self.ws.case is None or self.ws.volume is None:
            return None
        payload = self._payload(False)
        path = payload.write()
        self.ws.saved(payload)
        self.lock.update(path)
        return path

    # --- display, cursor, tools -------------------------------------------------------------------
    def set_window(self, window: float, level: float) -> None:
        """Window width and level (HU) of the slices."""
        self.ws.set_window(window, level)
        self.displayChanged.emit()

    def set_preset(self, name: str) -> None:
        """A window/level preset by name (Bone, Soft tissue, ...)."""
        self.set_window(*WINDOW_PRESETS[name])

    def set_display(self, **changes: Any) -> None:
        """Change display flags (preview, show_outline, show_section, ...)."""
        self.ws.set_display(**changes)
        self.displayChanged.emit()

    def set_threshold(self, lower_hu: float, upper_hu: float) -> None:
        """Move the threshold sliders: the preview follows on the shown slices."""
        self.set_display(lower_hu=float(lower_hu), upper_hu=float(upper_hu))

    def set_cursor(self, point_mm) -> None:
        """Move the linked crosshair (all views follow)."""
        if self.ws.volume is not None:
            self.ws.set_cursor(point_mm)
            self.cursorChanged.emit()

    def slice_index(self, view: str) -> int:
        """The slice of `view` through the cursor."""
        return self.ws.slice_index(view)

    def step_slice(self, view: str, steps: int) -> None:
        """Scroll a view by whole slices (the cursor moves along its normal)."""
        if self.ws.volume is not None:
            self.ws.step_slice(view, steps)
            self.cursorChanged.emit()

    def set_tool(self, tool: str) -> None:
        """The active mouse tool of the slice views."""
        self.ws.set_tool(tool)
        self.toolChanged.emit(tool)

    def set_tool_parameters(self, tool: str, **values: Any) -> None:
        """A segmentation tool's settings (brush radius, scissors mode...), saved with the case."""
        self.ws.set_tool_parameters(tool, **values)
        self.displayChanged.emit()  # the brush outline follows its radius

    def set_crop_box(self, box) -> None:
        """The crop box (x0, x1, y0, y1, z0, z1) in LPS mm, shown on the slices."""
        self.ws.set_crop_box(box)
        self.displayChanged.emit()

    # --- edits ------------------------------------------------------------------------------------
    def edit(self, tool: str, **params: Any) -> Job | None:
        """Apply a segmentation tool (`acetadesk.workspace.tools`) off the UI thread, as one undo step."""
        display = astuple(self.ws.display)
        try:
            planned = self.ws.plan_edit(tool, **params)
        except AcetaDeskError as exc:
            self.failed.emit(tool_title(tool), str(exc), "")
            return None
        if astuple(self.ws.display) != display:  # the threshold moves the sliders to what it applies
            self.displayChanged.emit()
        return self._run_edit(planned)

    def gesture(self, tool: str, gesture: GestureInput) -> Job | None:
        """A gesture on a view with a tool: its edit off the UI thread, or a change of the workspace."""
        box = self.ws.crop_box
        try:
            planned = self.ws.plan_gesture(tool, gesture)
        except AcetaDeskError as exc:
            self.failed.emit(tool_title(tool), str(exc), "")
            return None
        if planned is None:
            if self.ws.crop_box != box:
                self.displayChanged.emit()
            return None
        return self._run_edit(planned)

    def _run_edit(self, planned: PlannedEdit) -> Job:
        volume = self.ws.volume

        def job(task: Task):
            result = planned.run(task)
            if result.removed and volume is not None:  # shown at once in 3D, in their own colours
                result.kept_state.surfaces = ws_work.part_surfaces(result.removed, volume, task)
                lm = planned.labelmap
                result.kept_state.surfaces[KEPT] = (ws_work.kept_surface(lm, volume), lm.revision)
            return result

        def done(result) -> None:
            self.ws.record_edit(planned, result)
            kept = result.kept_state.surfaces.pop(KEPT, None) if result.removed else None
            lm = planned.labelmap
            if kept is not None and self.ws.labelmap is lm and kept[1] == lm.revision:
                self.ws.surface_preview, self.ws.surface_revision = kept
            self._parts_maybe_changed()
            if result.removed:
                self.surfaceChanged.emit()
            self.status.emit(result.message or f"{planned.title}: done")
            self.stepDone.emit("segment")
            self.preview.schedule()
            self.schedule_autosave()

        return self.run_job(planned.title, job, done)

    def undo(self) -> None:
        """Undo the last edit (Ctrl+Z)."""
        if self.ws.labelmap is not None and self.ws.labelmap.can_undo and not self.working:
            self._history_step("Undo", self.ws.undo)

    def redo(self) -> None:
        """Redo the last undone edit (Ctrl+Y)."""
        if self.ws.labelmap is not None and self.ws.labelmap.can_redo and not self.working:
            self._history_step("Redo", self.ws.redo)

    def _history_step(self, title: str, step: Callable[[], Any]) -> None:
        def done(result) -> None:
            self._parts_maybe_changed()
            self.status.emit(result.message)
            self.stepDone.emit("segment")
            self.preview.schedule()
            self.schedule_autosave()

        self.run_job(title, lambda _task: step(), done)

    def separate(self, side: str) -> Job | None:
        """Keep the `side` hemipelvis (one undo step); the removed parts are listed to take back."""
        return self.edit("separate", side=side)

    def take_back(self, part: str) -> Job | None:
        """Add a part the separation removed back to the segmentation (one undo step)."""
        return self.edit("take_back", part=part)

    def pick_piece_3d(self, point_mm, view_direction) -> None:
        """A click on the segmentation in the 3D view with a click tool that picks in 3D: there."""
        from acetadesk.segmentation.islands import first_segmented_along

        t = TOOLS.get(self.ws.tool)
        if self.ws.labelmap is None or t is None or not (t.in_3d and t.gesture is Gesture.CLICK):
            return
        hit = first_segmented_along(self.ws.labelmap, point_mm, view_direction)
        if hit is None:
            self.status.emit("No segmented piece under the click in 3D; click on the bone")
            return
        self.gesture(t.name, GestureInput([hit.tolist()], view_direction=view_direction))

    # --- filter -----------------------------------------------------------------------------------
    def set_filter_parameters(self, params: FilterParameters) -> None:
        """The parameters the next filter run uses (validated first)."""
        self.ws.set_filter_parameters(params)

    def run_filter(self) -> None:
        """Run the surface filter on the segmentation in a child process; the window stays live.
        With fragments (and one body per fragment asked for): one shell per fragment."""
        from acetadesk.workspace.fragment_filter import fragments_for_filter
        from acetadesk.workspace.fragment_work import make_fragment_shells

        try:
            mask, vol, params, revision = self.ws.filter_inputs()
        except AcetaDeskError as exc:
            self.failed.emit("Filter", str(exc), "")
            return
        started, work = time.time(), self.host.folder
        fragments = fragments_for_filter(self.ws)
        clearance = self.ws.fragment_filter.clearance_mm

        def done(made) -> None:
            self.ws.shell_made(
                made.models,
                made.sections,
                made.report,
                made.files,
                revision,
                {**params.as_dict(), **({"clearance_mm": clearance} if fragments is not None else {})},
                started,
                getattr(made, "body_sections", None),
            )
            self.modelsChanged.emit()
            self.sectionsChanged.emit()
            self.displayChanged.emit()
            self.status.emit(made.summary(time.time() - started))
            self.stepDone.emit("filter")
            self.schedule_autosave()

        if fragments is not None:
            self.run_job(
                "Surface filter",
                lambda task: make_fragment_shells(fragments, vol, params, clearance, work, task),
                done,
            )
            return
        self.run_job("Surface filter", lambda task: ws_work.make_shell(mask, vol, params, work, task), done)

    def set_fragment_filter(
        self, per_fragment: bool | None = None, clearance_mm: float | None = None
    ) -> None:
        """One body per fragment or one joined shell, and the clearance between bodies (validated)."""
        if clearance_mm is not None:
            self.ws.fragment_filter.set_clearance(clearance_mm)
        if per_fragment is not None:
            self.ws.fragment_filter.per_fragment = bool(per_fragment)

    def export_fragments(self, path: str | Path) -> None:
        """Write the bodies: .stl -> one STL of all and one per fragment beside it, .3mf -> one
        object per fragment, named and coloured (`workspace.fragment_filter.export_bodies`)."""
        from acetadesk.workspace.fragment_filter import export_bodies

        self.run_job(
            "Exporting the fragments",
            lambda task: export_bodies(self.ws, path),
            lambda files: self.status.emit(f"Wrote {len(files)} file(s): {Path(files[0]).name} ..."),
        )

    def export_model(self, name: str, path: str | Path) -> None:
        """Write a model (shell, segmentation, reduced model...) to a mesh file the user chose
        (`workspace.reduce_work.export_model`: an apart reduced model goes out as its bodies)."""
        from acetadesk.workspace.reduce_work import export_model

        if self.ws.models.get(name) is None:
            self.failed.emit("Export", f"There is no {name} model yet: run the filter first.", "")
            return
        self.run_job(
            f"Exporting the {name}",
            lambda task: export_model(self.ws, name, path),
            lambda files: self.status.emit(
                f"Wrote {files[0]}" + (f" and {len(files) - 1} more" if len(files) > 1 else "")
            ),
        )

    # --- reduce -----------------------------------------------------------------------------------
    def open_fragments(self, path: str | Path) -> None:
        """Fallback: a fragment label file (checked against the CT) becomes the case's fragments."""
        from acetadesk.workspace.reduction import read_fragment_file

        vol = self.ws.volume
        if vol is None:
            self.failed.emit("Fragments", "Load a CT first.", "")
            return

        def done(fs) -> None:
            if self.ws.volume is vol:
                lm = self.ws.labelmap
                self.status.emit(
                    self.ws.fragments.take_file(fs, lm.revision if lm else None, Path(path).name)
                )
                self.fragmentsChanged.emit()
                self.reductionChanged.emit()
                self.schedule_autosave()

        self.run_job("Reading the fragments", lambda task: read_fragment_file(path, vol), done)

    def run_reduction(self) -> None:
        """Register the case's fragments onto the mirrored other side, in a child process."""
        from acetadesk.workspace import reduce_work

        try:
            inputs = reduce_work.ReductionInputs.of(self.ws)
        except AcetaDeskError as exc:
            self.failed.emit("Reduce", str(exc), "")
            return
        session, work = self.ws.reducing, self.host.folder

        def done(result) -> None:
            if self.ws.reducing is session:
                session.side = inputs.side
                session.take(result, inputs.fragments, inputs.lower_hu, inputs.separation is not None)
                self.reductionChanged.emit()
                self.status.emit(reduce_work.summary(result))
                self.stepDone.emit("reduce")
                self.schedule_autosave()

        self.run_job("Reduction", lambda task: reduce_work.reduce(inputs, work, task), done)

    def _reduction_edited(self, message: str | None = None) -> None:
        self.reductionChanged.emit()
        if message:
            self.status.emit(message)
        self.schedule_autosave()

    def nudge_fragment(self, label: int, axis: int, mm: float = 0.0, deg: float = 0.0) -> None:
        """Shift or turn one fragment by hand (one undo step); the table and the 3D view follow."""
        self.ws.reducing.nudge(label, axis, mm, deg)
        self._reduction_edited()

    def reset_nudge(self, label: int | None) -> None:
        """Back to the computed motion of one fragment (or all)."""
        self.ws.reducing.reset(label)
        self._reduction_edited()

    def undo_nudge(self) -> None:
        """Undo the last nudge or reset."""
        self._reduction_edited(self.ws.reducing.undo())

    def make_reduced_model(self) -> None:
        """The printable reduced model and the mirror template through the surface filter; kept in
        the case beside the shell (the Print step can take them, Export writes them)."""
        from acetadesk.workspace import reduce_work

        try:
            inputs = reduce_work.ModelInputs.of(self.ws, self.host.folder)
        except AcetaDeskError as exc:
            self.failed.emit("Reduced model", str(exc), "")
            return

        def done(made: dict) -> None:
            if self.ws.reducing is inputs.session:
                self.status.emit(reduce_work.models_made(self.ws, made, inputs.reduction))
                self.modelsChanged.emit()
                self.reductionChanged.emit()
                self.schedule_autosave()

        self.run_job("Reduced model", lambda task: reduce_work.make_models(inputs, task), done)

    def set_print_model(self, name: str) -> None:
        """What the Print step estimates and slices: the shell, the reduced model or the mirror template."""
        try:
            self.ws.set_print_model(name)
        except AcetaDeskError as exc:
            self.failed.emit("Print", str(exc), "")
            return
        self.modelsChanged.emit()
