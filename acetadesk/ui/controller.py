"""The session behind the window: the CT, the segmentation, the models and the case on disk.

The controller holds state and forwards the user's intents to the core; every long call runs as a
`Job` off the UI thread. Edits of the label map run one at a time on a serial runner (with saves),
so the mask never changes under a running edit; previews (the 3D segmentation surface, the shell's
section tables) run on a second runner and are recomputed when they fall behind. Views read the
state and listen to the signals; they never change it directly.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

from acetadesk import case as case_mod
from acetadesk.errors import AcetaDeskError
from acetadesk.imaging.slices import VIEWS, WINDOW_PRESETS, SliceGeometry
from acetadesk.imaging.volume import Volume
from acetadesk.progress import Task
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.ui.workers import Job, JobRunner, weak_callback

log = logging.getLogger(__name__)

AUTOSAVE_DELAY_MS = 800
WARM_UP_DELAY_MS = 4000  # after the first paint (the bundle shows its window in about 3 s); a load
# that is already running imports them itself
SURFACE_PREVIEW_DELAY_MS = 300
TOOLS = ("navigate", "measure", "keep", "remove", "scissors", "paint", "erase", "crop")


@dataclass
class Display:
    """How the slices are shown (the views mirror it)."""

    window: float = WINDOW_PRESETS["Bone"][0]
    level: float = WINDOW_PRESETS["Bone"][1]
    lower_hu: float = 250.0
    upper_hu: float = 3071.0
    preview: bool = False  # threshold preview instead of the segmentation fill
    show_mask: bool = True
    show_outline: bool = False  # verification view: segmentation outline in green
    show_section: bool = False  # verification view: the shell's cross-section in red
    show_crosshair: bool = True
    mask_opacity: float = 0.45


class Controller(QObject):
    """State of one session and the intents the views forward to the core."""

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
    saved = Signal(str)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.jobs = JobRunner(serial=True, parent=self)
        self.previews = JobRunner(serial=True, parent=self)
        self.jobs.changed.connect(self._jobs_changed)
        self.display = Display()
        self.filter_parameters = FilterParameters()
        self.volume: Volume | None = None
        self.ct_path: Path | None = None
        self.series_uid: str | None = None
        self.labelmap: LabelMap | None = None
        self.surface_preview = None  # coarse PolyData of the segmentation for the 3D view
        self.ct_preview = None  # coarse surface of the CT's bone, shown in 3D until a segmentation exists
        self.ct_preview_hu: float | None = None
        self.models: dict[str, Any] = {}  # shell, segmentation, surface, display (PolyData)
        self.sections = None  # MeshSections of the shell
        self.filter_revision: int | None = None  # label map revision the shell was made from
        self.cursor_mm = np.zeros(3)
        self.tool = "navigate"
        self.brush_radius_mm = 3.0
        self.scissors_erase_inside = True
        self.crop_box: tuple[float, float, float, float, float, float] | None = None
        self.geometries: dict[str, SliceGeometry] = {}
        self.case: case_mod.Case | None = None
        self.case_folder: Path | None = None  # the user's folder, or None (autosave area)
        self.ui_state_provider: Callable[[], dict] | None = None
        self.validation_state_provider: Callable[[], dict] | None = None  # the Validate step's work
        self.sample_seed_mm: np.ndarray | None = None
        self.lock = case_mod.SessionLock()
        self._saved_revision: int | None = None
        self._unsaved_models: dict[str, Any] = {}
        self._surface_revision: int | None = None
        self._work = Path(tempfile.mkdtemp(prefix="acetadesk-session-"))
        # removed at shutdown, and in any case when this object goes or the program exits (the folder
        # holds meshes made from the patient's CT)
        self._work_cleanup = weakref.finalize(self, shutil.rmtree, str(self._work), True)
        self._autosave_timer = QTimer(self, singleShot=True, interval=AUTOSAVE_DELAY_MS)
        self._autosave_timer.timeout.connect(self.autosave)
        self._surface_timer = QTimer(self, singleShot=True, interval=SURFACE_PREVIEW_DELAY_MS)
        self._surface_timer.timeout.connect(self._update_surface_preview)
        self.current_job: Job | None = None
        self._loud: set[Job] = set()
        # The CT readers (pydicom, SimpleITK) take ~0.3 s to import: do it in the background soon
        # after start-up, so the first "open" neither waits for it nor stalls the window.
        QTimer.singleShot(WARM_UP_DELAY_MS, self, self._warm_up)  # not after this object is gone

    def _jobs_changed(self) -> None:
        self.busyChanged.emit(self.busy)

    def _mask_edited(self, _labelmap: LabelMap) -> None:
        self.maskChanged.emit()

    def _warm_up(self) -> None:
        if not self.jobs.busy:  # a running load imports the readers itself
            _warm_up_imports()

    # --- jobs -----------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while an edit, a load, the filter or a save runs (editing waits)."""
        return self.jobs.busy

    @property
    def working(self) -> bool:
        """True while a job the user asked for runs (what the progress bar shows; not autosaves)."""
        return bool(self._loud)

    def run_job(
        self,
        name: str,
        fn: Callable[[Task], Any],
        on_done: Callable[[Any], None] | None = None,
        runner: JobRunner | None = None,
        quiet: bool = False,
        on_fail: Callable[[], None] | None = None,
    ) -> Job:
        """Run `fn(task)` off the UI thread; `on_done(result)` runs on the UI thread."""
        job = Job(name, fn)
        runner = runner or self.jobs
        if not quiet:
            self.current_job = job
            self._loud.add(job)
            job.signals.progress.connect(lambda stage, f: self.progress.emit(name, stage, f))
            job.signals.finished.connect(lambda: self._loud.discard(job))
        if on_done is not None:
            job.signals.done.connect(lambda result: self._guarded(on_done, result, name))

        def failed(message: str, details: str) -> None:
            if details:
                log.error("%s failed: %s\n%s", name, message, details)
            self.failed.emit(name, message, details)
            if on_fail is not None:
                on_fail()

        job.signals.failed.connect(failed)
        job.signals.cancelled.connect(
            lambda: (
                self.status.emit(f"{name}: cancelled; nothing was changed"),
                on_fail() if on_fail else None,
            )
        )
        runner.start(job)
        return job

    def _guarded(self, fn: Callable[[Any], None], result: Any, name: str) -> None:
        try:
            fn(result)
        except AcetaDeskError as exc:
            self.failed.emit(name, str(exc), "")

    def cancel(self) -> None:
        """Cancel the running long task (the progress bar's Cancel button, Esc)."""
        if self.current_job is not None and self.current_job.running:
            self.current_job.cancel()
            self.status.emit(f"Cancelling {self.current_job.name}...")

    def shutdown(self) -> None:
        """Stop background work and release the session lock (the window closes)."""
        self._autosave_timer.stop()
        self._surface_timer.stop()
        self.jobs.cancel_all()
        self.previews.cancel_all()
        self.jobs.wait(30000)
        self.previews.wait(10000)
        self.lock.release()
        self._work_cleanup()  # once: the finalizer then has nothing left to do

    # --- loading --------------------------------------------------------------------------------
    def open_path(self, path: str | Path) -> None:
        """Open what the user chose or dropped: a case folder, a DICOM folder or a volume file."""
        path = Path(path)
        if (path / case_mod.MANIFEST).is_file():
            self.open_case(path)
        elif path.is_dir():
            self.run_job(
                "Searching DICOM series",
                lambda task: _discover(path, task),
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

        self.run_job("Loading the CT", read, lambda vol: self._volume_loaded(vol, path, series_uid, started))

    def open_sample(self) -> None:
        """Open the bundled sample case (generated on first use)."""
        from acetadesk import phantom

        def make(task: Task) -> Path:
            return phantom.sample_case_dir(task)

        def opened(folder: Path) -> None:
            self.sample_seed_mm = np.asarray(phantom.SAMPLE_SEED_MM, dtype=float)
            self.display.lower_hu = float(phantom.SAMPLE_LOWER_HU)
            self.open_path(folder)

        self.run_job("Preparing the sample case", make, opened)

    def _set_volume(self, volume: Volume) -> None:
        self.volume = volume
        self.geometries = {v: SliceGeometry.of(volume, v) for v in VIEWS}
        centre = np.array(volume.array.shape, dtype=float)[::-1] / 2.0
        self.cursor_mm = volume.index_to_physical(np.floor(centre))
        self.models = {}
        self.sections = None
        self.surface_preview = None
        self.ct_preview = None
        self.ct_preview_hu = None
        self.filter_revision = None
        self._unsaved_models = {}
        self.crop_box = tuple(float(v) for v in volume.physical_bounds())  # type: ignore[assignment]

    def _volume_loaded(self, volume: Volume, path: Path, series_uid: str | None, started: float) -> None:
        self._set_volume(volume)
        self.ct_path, self.series_uid = path, series_uid
        self.labelmap = LabelMap(volume)
        self.labelmap.subscribe(weak_callback(self._mask_edited))
        self.case = case_mod.Case(
            label=case_mod.default_label(),
            ct=case_mod.CtReference.of(volume, path, series_uid),
            filter_parameters=self.filter_parameters.as_dict(),
        )
        self.case_folder = None
        self._saved_revision = None
        self.case.record_step(
            "load",
            started,
            {"series_uid": series_uid},
            {"shape_ijk": list(volume.shape_ijk), "spacing_mm": list(volume.spacing)},
        )
        self.volumeChanged.emit()
        self.maskChanged.emit()
        self.modelsChanged.emit()
        self.caseChanged.emit()
        self.cursorChanged.emit()
        if volume.warnings:
            self.info.emit("CT loaded with warnings", "\n".join(volume.warnings))
        self.status.emit(
            f"CT loaded: {' x '.join(map(str, volume.shape_ijk))} voxels, "
            f"{' x '.join(f'{s:.2f}' for s in volume.spacing)} mm"
        )
        self.stepDone.emit("load")
        self.schedule_autosave()
        self._update_ct_preview()

    # --- cases ----------------------------------------------------------------------------------
    def open_case(self, folder: str | Path) -> None:
        """Reopen a saved case exactly as it was left."""
        folder = Path(folder)

        def read(task: Task):
            opened = case_mod.open_case(folder)
            volume = opened.load_ct(task)
            saved = opened.segmentation()
            lm = saved.labelmap(volume) if saved else LabelMap(volume)
            models = {
                n: opened.read_model(n) for n in ("shell", "segmentation", "surface") if opened.model_path(n)
            }
            sections = _sections_for(models.get("shell"), volume)
            from acetadesk.segmentation.preview import preview_surface

            surface = preview_surface(np.asarray(lm.mask), volume)
            return opened, volume, lm, models, sections, surface

        self.run_job("Opening the case", read, self._case_opened)

    def _case_opened(self, bundle) -> None:
        opened, volume, lm, models, sections, surface = bundle
        self._set_volume(volume)
        c = opened.case
        self.case, self.case_folder = c, opened.folder
        self.ct_path = Path(c.ct.path) if c.ct and c.ct.path else opened.folder
        self.series_uid = c.ct.series_uid if c.ct else None
        self.labelmap = lm
        lm.subscribe(weak_callback(self._mask_edited))
        self._saved_revision = lm.revision
        self.models = {k: v for k, v in models.items() if v is not None}
        if "shell" in self.models:
            self.filter_revision = lm.revision if not c.ui_state.get("shell_stale") else -1
        self.sections = sections
        self.surface_preview = surface
        self._surface_revision = lm.revision
        self.filter_parameters = FilterParameters.from_dict(c.filter_parameters or {})
        st = c.ui_state
        self.display.window = float(st.get("window", self.display.window))
        self.display.level = float(st.get("level", self.display.level))
        self.display.lower_hu = float(st.get("lower_hu", self.display.lower_hu))
        self.display.upper_hu = float(st.get("upper_hu", self.display.upper_hu))
        if "cursor_mm" in st:
            self.cursor_mm = np.asarray(st["cursor_mm"], dtype=float)
        self.lock.update(self.case_folder)
        for sig in (
            self.volumeChanged,
            self.maskChanged,
            self.surfaceChanged,
            self.modelsChanged,
            self.sectionsChanged,
            self.displayChanged,
            self.cursorChanged,
            self.caseChanged,
        ):
            sig.emit()
        self.status.emit(f"Opened {c.label}")
        self.stepDone.emit("open")
        if surface is None:
            self._update_ct_preview()

    def save_case(self, folder: str | Path | None = None, include_patient: bool = False) -> None:
        """Save the case (into `folder` when given: "Save as")."""
        if self.case is None or self.volume is None:
            return
        if folder is not None:
            target = Path(folder)
            if target.suffix != case_mod.CASE_SUFFIX:
                target = target.with_name(target.name + case_mod.CASE_SUFFIX)
            old = self.case_folder or case_mod.autosave_folder(self.case)
            if old.is_dir() and old.resolve() != target.resolve():
                self._saved_revision = None  # write everything into the new place
                for name in ("shell", "segmentation", "surface"):
                    info = self.case.models.get(name)
                    saved = old / info["file"] if info else None
                    if name in self._unsaved_models:
                        continue
                    if saved is not None and saved.is_file():
                        self._unsaved_models[name] = saved  # copied, not re-meshed
                    elif name in self.models:
                        self._unsaved_models[name] = self.models[name]
            self.case_folder = target
        self._save(include_patient=include_patient, explicit=True)

    def schedule_autosave(self) -> None:
        """Autosave shortly (after each step; edits in a row are saved once)."""
        if self.case is not None:
            self._autosave_timer.start()

    def autosave(self) -> None:
        """Save the case now into its folder (or the autosave area when it has none yet)."""
        self._save(include_patient=False, explicit=False)

    def _payload(self, include_patient: bool):
        """What a save writes, gathered on the UI thread: (writer, revision, meshes)."""
        case = self.case
        folder = self.case_folder or case_mod.autosave_folder(case)
        lm = (
            self.labelmap
            if (self.labelmap is not None and self.labelmap.revision != self._saved_revision)
            else None
        )
        meshes = dict(self._unsaved_models)
        if self.ui_state_provider is not None:
            case.ui_state.update(self.ui_state_provider())
        if self.validation_state_provider is not None:
            case.validation = self.validation_state_provider()
        case.ui_state.update(
            {
                "window": self.display.window,
                "level": self.display.level,
                "lower_hu": self.display.lower_hu,
                "upper_hu": self.display.upper_hu,
                "cursor_mm": [float(v) for v in self.cursor_mm],
                "shell_stale": self.shell_stale,
            }
        )
        case.filter_parameters = self.filter_parameters.as_dict()
        revision = self.labelmap.revision if self.labelmap is not None else None
        volume = self.volume

        def write() -> Path:
            return case_mod.save_case(
                folder, case, lm, meshes, ct_volume=volume, include_patient=include_patient
            )

        return write, revision, meshes

    def _saved_ok(self, path: Path, revision, meshes: dict) -> None:
        self._saved_revision = revision
        for k in meshes:
            self._unsaved_models.pop(k, None)
        self.lock.update(path)

    def _save(self, include_patient: bool, explicit: bool) -> None:
        if self.case is None or self.volume is None:
            return
        write, revision, meshes = self._payload(include_patient)
        label = self.case.label

        def done(path: Path) -> None:
            self._saved_ok(path, revision, meshes)
            self.saved.emit(str(path))
            if explicit:
                self.status.emit(f"Saved {label} in {path}")
            self.caseChanged.emit()

        self.run_job("Saving the case", lambda task: write(), done, quiet=not explicit)

    def save_now(self) -> Path | None:
        """Save synchronously (the window is closing): waits for running edits first."""
        self._autosave_timer.stop()
        self.jobs.wait(30000)
        if self.case is None or self.volume is None:
            return None
        write, revision, meshes = self._payload(False)
        path = write()
        self._saved_ok(path, revision, meshes)
        return path

    # --- display and cursor -----------------------------------------------------------------------
    def set_window(self, window: float, level: float) -> None:
        """Window width and level (HU) of the slices."""
        self.display.window, self.display.level = max(1.0, float(window)), float(level)
        self.displayChanged.emit()

    def set_preset(self, name: str) -> None:
        """A window/level preset by name (Bone, Soft tissue, ...)."""
        self.set_window(*WINDOW_PRESETS[name])

    def set_display(self, **changes: Any) -> None:
        """Change display flags (preview, show_outline, show_section, ...)."""
        for k, v in changes.items():
            if not hasattr(self.display, k):
                raise AttributeError(k)
            setattr(self.display, k, v)
        self.displayChanged.emit()

    def set_threshold(self, lower_hu: float, upper_hu: float) -> None:
        """Move the threshold sliders: the preview follows on the shown slices."""
        self.display.lower_hu, self.display.upper_hu = float(lower_hu), float(upper_hu)
        self.displayChanged.emit()

    def set_cursor(self, point_mm) -> None:
        """Move the linked crosshair (all views follow)."""
        if self.volume is None:
            return
        p = np.asarray(point_mm, dtype=float)
        ijk = np.clip(self.volume.physical_to_index(p), 0, np.array(self.volume.shape_ijk) - 1)
        self.cursor_mm = self.volume.index_to_physical(ijk)
        self.cursorChanged.emit()

    def slice_index(self, view: str) -> int:
        """The slice of `view` through the cursor."""
        g = self.geometries[view]
        return int(np.clip(round(float(g.screen_of_mm(self.volume, self.cursor_mm)[0])), 0, g.n_slices - 1))

    def step_slice(self, view: str, steps: int) -> None:
        """Scroll a view by whole slices (the cursor moves along its normal)."""
        if self.volume is None:
            return
        g = self.geometries[view]
        idx, col, row = g.screen_of_mm(self.volume, self.cursor_mm)
        new = float(np.clip(round(idx) + steps, 0, g.n_slices - 1))
        self.set_cursor(g.mm(self.volume, new, col, row))

    def set_tool(self, tool: str) -> None:
        """The active mouse tool of the slice views."""
        if tool not in TOOLS:
            raise ValueError(tool)
        self.tool = tool
        self.toolChanged.emit(tool)

    def set_crop_box(self, box) -> None:
        """The crop box (x0, x1, y0, y1, z0, z1) in LPS mm, shown on the slices."""
        x0, x1, y0, y1, z0, z1 = (float(v) for v in box)
        self.crop_box = (min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1), min(z0, z1), max(z0, z1))
        self.displayChanged.emit()

    # --- edits ------------------------------------------------------------------------------------
    def _edit(
        self,
        name: str,
        fn: Callable[[LabelMap], Any],
        params: dict | None = None,
        message: Callable[[Any], str] | None = None,
        record: bool = True,
    ) -> None:
        lm = self.labelmap
        if lm is None:
            self.failed.emit(name, "Load a CT first.", "")
            return
        started = time.time()

        def done(result: Any) -> None:
            if self.case is not None and record:
                self.case.record_step(
                    "segment",
                    started,
                    {"edit": name, **(params or {})},
                    {
                        "result": result if isinstance(result, int | float | str) else None,
                        "voxels": lm.voxel_count,
                    },
                )
            self.status.emit(message(result) if message else f"{name}: done")
            self.stepDone.emit("segment")
            self.schedule_surface_preview()
            self.schedule_autosave()

        self.run_job(name, lambda task: fn(lm), done)

    def apply_threshold(self, lower_hu: float | None = None, upper_hu: float | None = None) -> None:
        """Threshold the whole CT into the segmentation (one undo step)."""
        from acetadesk.segmentation.threshold import apply_threshold

        lo = self.display.lower_hu if lower_hu is None else float(lower_hu)
        hi = self.display.upper_hu if upper_hu is None else float(upper_hu)
        self.set_threshold(lo, hi)
        self.display.preview = False
        self.displayChanged.emit()
        self._edit(
            "Threshold",
            lambda lm: apply_threshold(lm, lo, hi),
            {"lower_hu": lo, "upper_hu": hi},
            lambda n: f"Threshold {lo:g}..{hi:g} HU: {n:,} voxels",
        )

    def keep_island(self, point_mm) -> None:
        """Keep only the piece under the click."""
        from acetadesk.segmentation.islands import keep_island_at

        p = np.asarray(point_mm, dtype=float)
        self._edit(
            "Keep island",
            lambda lm: keep_island_at(lm, p),
            {"point_mm": p.tolist()},
            lambda n: f"Kept the piece under the click ({n:,} voxels)",
        )

    def remove_island(self, point_mm) -> None:
        """Remove the piece under the click."""
        from acetadesk.segmentation.islands import remove_island_at

        p = np.asarray(point_mm, dtype=float)
        self._edit(
            "Remove island",
            lambda lm: remove_island_at(lm, p),
            {"point_mm": p.tolist()},
            lambda n: f"Removed a piece of {n:,} voxels",
        )

    def pick_piece_3d(self, point_mm, view_direction) -> None:
        """A click on the segmentation in the 3D view with the keep or remove tool: that piece."""
        from acetadesk.segmentation.islands import first_segmented_along

        if self.labelmap is None or self.tool not in ("keep", "remove"):
            return
        hit = first_segmented_along(self.labelmap, point_mm, view_direction)
        if hit is None:
            self.status.emit("No segmented piece under the click in 3D; click on the bone")
            return
        (self.keep_island if self.tool == "keep" else self.remove_island)(hit)

    def remove_small_islands(self, min_mm3: float) -> None:
        """Drop every piece smaller than `min_mm3`."""
        from acetadesk.segmentation.islands import remove_small_islands

        self._edit(
            "Remove small islands",
            lambda lm: remove_small_islands(lm, min_mm3),
            {"min_mm3": min_mm3},
            lambda n: f"Removed {n} piece{'' if n == 1 else 's'} under {min_mm3:g} mm³",
        )

    def keep_largest(self, count: int = 1) -> None:
        """Keep the `count` largest pieces."""
        from acetadesk.segmentation.islands import keep_largest_islands

        self._edit(
            "Keep largest islands",
            lambda lm: keep_largest_islands(lm, count),
            {"count": count},
            lambda n: "Kept the largest piece" if n == 1 else f"Kept the {n} largest pieces",
        )

    def scissors(self, polygon_mm, view_direction, eye_mm=None) -> None:
        """Cut what the drawn outline encloses (or keep only that), through the whole volume."""
        from acetadesk.segmentation.scissors import scissors_cut

        poly = np.asarray(polygon_mm, dtype=float)
        inside = self.scissors_erase_inside
        self._edit(
            "Scissors",
            lambda lm: scissors_cut(lm, poly, view_direction, inside, eye_mm),
            {"corners": len(poly), "erase_inside": inside},
            lambda n: f"Scissors removed {n:,} voxels",
        )

    def brush(self, centres_mm, paint: bool) -> None:
        """One paint or erase stroke."""
        from acetadesk.segmentation.brush import brush_stroke

        centres = np.asarray(centres_mm, dtype=float)
        r = self.brush_radius_mm
        self._edit(
            "Paint" if paint else "Erase",
            lambda lm: brush_stroke(lm, centres, r, paint),
            {"radius_mm": r, "dabs": len(centres)},
            lambda n: f"{'Painted' if paint else 'Erased'} {n:,} voxels",
        )

    def crop(self) -> None:
        """Clear everything outside the crop box."""
        from acetadesk.segmentation.crop import crop_to_box

        box = self.crop_box
        if box is None:
            return
        self._edit(
            "Crop",
            lambda lm: crop_to_box(lm, box),
            {"box_mm": list(box)},
            lambda n: f"Crop removed {n:,} voxels",
        )

    def keep_side(self, side: str, at_cursor: bool = False) -> None:
        """Keep the patient's left or right half (at the midline, or at the crosshair)."""
        from acetadesk.segmentation.sides import keep_side

        x = float(self.cursor_mm[0]) if at_cursor else None
        self._edit(
            f"Keep {side} side",
            lambda lm: keep_side(lm, side, x),
            {"side": side, "plane_x_mm": x},
            lambda x0: f"Kept the patient's {side} side of x = {x0:.1f} mm",
        )

    def undo(self) -> None:
        """Undo the last edit (Ctrl+Z)."""
        if self.labelmap is not None and self.labelmap.can_undo and not self.working:
            self._edit("Undo", lambda lm: lm.undo(), message=lambda d: f"Undid: {d}", record=False)

    def redo(self) -> None:
        """Redo the last undone edit (Ctrl+Y)."""
        if self.labelmap is not None and self.labelmap.can_redo and not self.working:
            self._edit("Redo", lambda lm: lm.redo(), message=lambda d: f"Redid: {d}", record=False)

    # --- 3D preview of the CT and of the segmentation ----------------------------------------------
    def _update_ct_preview(self) -> None:
        """Compute the CT's bone surface (at the lower threshold) for the 3D view, off the UI thread."""
        from acetadesk.segmentation.preview import ct_bone_preview

        vol, lower = self.volume, self.display.lower_hu
        if vol is None:
            return

        def done(mesh) -> None:
            if self.volume is vol:  # not a CT that was replaced meanwhile
                self.ct_preview, self.ct_preview_hu = mesh, lower
                self.surfaceChanged.emit()

        self.run_job(
            "3D view of the CT",
            lambda task: ct_bone_preview(vol, lower),
            done,
            runner=self.previews,
            quiet=True,
        )

    def schedule_surface_preview(self) -> None:
        """Recompute the 3D segmentation surface soon."""
        self._surface_timer.start()

    def _update_surface_preview(self) -> None:
        from acetadesk.segmentation.preview import preview_surface

        lm, vol = self.labelmap, self.volume
        if lm is None or vol is None or self.previews.busy:
            if lm is not None and self.previews.busy:
                self._surface_timer.start()  # one is running: try again after it
            return
        revision = lm.revision

        def done(mesh) -> None:
            self.surface_preview = mesh
            self._surface_revision = revision
            self.surfaceChanged.emit()
            if self.labelmap is not None and self.labelmap.revision != revision:
                self.schedule_surface_preview()

        self.run_job(
            "3D preview",
            lambda task: preview_surface(np.array(lm.mask), vol),
            done,
            runner=self.previews,
            quiet=True,
        )

    # --- filter -----------------------------------------------------------------------------------
    @property
    def shell_stale(self) -> bool:
        """True when the segmentation changed after the shell was made."""
        return "shell" in self.models and (
            self.labelmap is None or self.filter_revision != self.labelmap.revision
        )

    def set_filter_parameters(self, params: FilterParameters) -> None:
        """The parameters the next filter run uses (validated first)."""
        params.validate()
        self.filter_parameters = params

    def run_filter(self) -> None:
        """Run the surface filter on the segmentation in a child process; the window stays live."""
        from acetadesk.processes import run_in_process
        from acetadesk.progress import staged
        from acetadesk.surface.filter_job import JOB_STAGE_WEIGHTS, write_mask

        lm, vol = self.labelmap, self.volume
        if lm is None or vol is None or lm.voxel_count == 0:
            self.failed.emit(
                "Filter", "The segmentation is empty: threshold the CT and keep the bone first.", ""
            )
            return
        params = self.filter_parameters
        try:
            params.validate()
        except AcetaDeskError as exc:
            self.failed.emit("Filter parameters", str(exc), "")
            return
        revision = lm.revision
        started = time.time()
        out = Path(tempfile.mkdtemp(prefix="filter-", dir=self._work))

        def job(task: Task):
            task = staged(task, JOB_STAGE_WEIGHTS)  # one bar over the whole job, never going back
            task.report("preparing", 0.0)
            mask_file = write_mask(out / "mask.npz", np.asarray(lm.mask), vol)
            res = run_in_process(
                "acetadesk.surface.filter_job:run_filter_job",
                task,
                mask_file=str(mask_file),
                out_dir=str(out / "result"),
                parameters=params.as_dict(),
            )
            task.report("loading the shell", 0.0)
            from acetadesk.surface.mesh import read_mesh

            models = {
                "shell": read_mesh(res["shell"]),
                "segmentation": read_mesh(res["segmentation"]),
                "surface": read_mesh(res["surface"]),
                "display": read_mesh(res["display"]),
            }
            files = {k: Path(res[k]) for k in ("shell", "segmentation", "surface")}
            task.report("loading the shell", 0.6)
            sections = _sections_for(models["shell"], vol)
            task.report("loading the shell", 1.0)
            return models, sections, res["report"], files

        def done(bundle) -> None:
            models, sections, report, files = bundle
            self.models = models
            self.sections = sections
            self.filter_revision = revision
            self._unsaved_models.update(files)  # the child wrote them: saving only copies files
            if self.case is not None:
                self.case.filter_report = report
                self.case.estimates = {}
                self.case.record_step(
                    "filter",
                    started,
                    params.as_dict(),
                    {
                        "shell": report.get("shell"),
                        "timings_s": report.get("timings_s"),
                        "checks": report.get("checks"),
                    },
                )
            self.display.show_outline = True
            self.display.show_section = True
            self.modelsChanged.emit()
            self.sectionsChanged.emit()
            self.displayChanged.emit()
            s = report.get("shell", {})
            self.status.emit(
                f"Shell ready: {s.get('vertices', 0):,} vertices, "
                f"{s.get('volume_mm3', 0) / 1000:.1f} cm³ in {time.time() - started:.0f} s"
            )
            self.stepDone.emit("filter")
            self.schedule_autosave()

        self.run_job("Surface filter", job, done)

    def export_model(self, name: str, path: str | Path) -> None:
        """Write a model (shell, segmentation) to a mesh file the user chose."""
        from acetadesk.surface.mesh import write_mesh

        mesh = self.models.get(name)
        if mesh is None:
            self.failed.emit("Export", f"There is no {name} model yet: run the filter first.", "")
            return
        self.run_job(
            f"Exporting the {name}",
            lambda task: write_mesh(mesh, path),
            lambda p: self.status.emit(f"Wrote {p}"),
        )


def _warm_up_imports() -> None:
    """Import the CT readers in a daemon thread (imports are thread-safe; a failure is only logged)."""
    import threading

    def run() -> None:
        try:
            import acetadesk.imaging.load  # noqa: F401
        except Exception:  # the real import, when it is needed, reports the problem
            log.exception("warming up the CT readers failed")

    threading.Thread(target=run, name="acetadesk-warm-up", daemon=True).start()


def _discover(folder: Path, task: Task) -> list:
    from acetadesk.imaging.dicom import discover_series

    return discover_series(folder, task)


def _sections_for(shell, volume: Volume):
    """Section tables of the shell for the three slice normals (None without a shell)."""
    if shell is None:
        return None
    from acetadesk.surface.sections import MeshSections

    sec = MeshSections(shell)
    sec.prepare([SliceGeometry.of(volume, v).plane(volume, 0)[1] for v in VIEWS])
    return sec
