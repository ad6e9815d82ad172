"""The state of one open case, without Qt: what the window shows and the rules that keep it consistent.

A `Workspace` holds the CT, the label map, the parameters of the filter and of every segmentation
tool, the shell and its models, the crop box, the crosshair and what is stale. Its rules: the
crosshair is clamped to the CT, the crop box is normalised, a new CT resets what belonged to the
old one, a save gathers its payload here and a reopened case is restored here. Edits go through
`edit(tool, **params)` (one module per tool in `workspace.tools`), `undo()` and `redo()`. The Qt
`Controller` runs these calls in jobs and turns their outcome into signals; the CLI and the tests
call them directly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk import case as case_mod
from acetadesk.base.errors import AcetaDeskError, CaseError, SegmentationError
from acetadesk.base.progress import Task
from acetadesk.imaging.slices import VIEWS, WINDOW_PRESETS, SliceGeometry
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.segmentation.threshold import BONE_LOWER_HU, BONE_UPPER_HU
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.workspace.fragment_filter import FragmentFilterSettings, stale_body_entries
from acetadesk.workspace.fragments import FragmentSession
from acetadesk.workspace.reduction import ReductionSession
from acetadesk.workspace.separation import RemovedPart, Separation, preset_side
from acetadesk.workspace.tools import (
    TOOLS,
    EditResult,
    GestureInput,
    Tool,
    default_parameters,
    mouse_tools,
    tool,
)
from acetadesk.workspace.validation import ValidationState
from acetadesk.workspace.validation_session import ValidationSession

VIEW_TOOLS = ("navigate", "measure")  # the views' own mouse modes; the rest are segmentation tools
MODEL_NAMES = ("shell", "segmentation", "surface")  # the filter's models a case keeps on disk
REDUCED_MODELS = ("reduced", "mirror")  # the Reduce step's, kept on disk too
PRINTABLE = {"shell": "the shell", "reduced": "the reduced model", "mirror": "the mirror template"}
"""The models the Print step can take, and how it names them."""
# ... and, for a shell made from fragments, one body per fragment: fragment_<label>


def saved_model_names(models: dict[str, Any]) -> list[str]:
    """The models of `models` that a case keeps on disk (the fixed ones, then the bodies)."""
    from acetadesk.tasks.fragment_filter_task import body_labels, body_name

    return [*MODEL_NAMES, *REDUCED_MODELS, *(body_name(k) for k in body_labels(models))]


Box = tuple[float, float, float, float, float, float]


@dataclass
class Display:
    """How the slices are shown (the views mirror it)."""

    window: float = WINDOW_PRESETS["Bone"][0]
    level: float = WINDOW_PRESETS["Bone"][1]
    lower_hu: float = BONE_LOWER_HU
    upper_hu: float = BONE_UPPER_HU
    preview: bool = False  # threshold preview instead of the segmentation fill
    show_mask: bool = True
    show_outline: bool = False  # verification view: segmentation outline in green
    show_section: bool = False  # verification view: the shell's cross-section in red
    show_crosshair: bool = True
    mask_opacity: float = 0.45


SAVED_DISPLAY = ("window", "level", "lower_hu", "upper_hu")


@dataclass
class PlannedEdit:
    """One edit with its parameters resolved (on the UI thread), ready to run (anywhere)."""

    tool: Tool
    params: dict[str, Any]
    labelmap: LabelMap
    started: float = field(default_factory=time.time)

    @property
    def title(self) -> str:
        """What the job and the case history call this edit."""
        return self.tool.title_for(self.params)

    def run(self, task: Task | None = None) -> EditResult:
        """Apply the tool to the label map (a job thread may call this; long tools report to `task`)."""
        return self.tool.apply(self.labelmap, task, **self.params)


@dataclass
class SavePayload:
    """What a save writes, gathered at one moment: `write()` may then run on a job thread."""

    folder: Path
    case: case_mod.Case
    labelmap: LabelMap | None  # None: unchanged since the last save
    meshes: dict[str, Any]
    volume: Volume
    revision: int | None
    include_patient: bool
    fragments: Any = None  # a FragmentSet, "cleared", or None (unchanged)
    fragments_stale: bool = False
    reduction: Any = None  # (manifest dict, writer of reduction.npz), or None (unchanged)
    reduction_key: Any = None

    def write(self) -> Path:
        """Write the case folder; returns it."""
        return case_mod.save_case(
            self.folder,
            self.case,
            self.labelmap,
            self.meshes,
            ct_volume=self.volume,
            include_patient=self.include_patient,
            fragments=self.fragments,
            fragments_stale=self.fragments_stale,
            reduction=self.reduction,
        )


class Workspace:
    """One open case: its data, its parameters, its view state and the rules between them."""

    def __init__(self) -> None:
        self.display = Display()
        self.filter_parameters = FilterParameters()
        self.tool_parameters: dict[str, dict[str, Any]] = default_parameters()
        self.validation = ValidationState()
        self.validating = ValidationSession(self.validation)
        self.tool = "navigate"  # the slice views' mouse tool
        self.volume: Volume | None = None
        self.ct_path: Path | None = None
        self.series_uid: str | None = None
        self.labelmap: LabelMap | None = None
        self.case: case_mod.Case | None = None
        self.case_folder: Path | None = None  # the user's folder, or None (the autosave area)
        self.geometries: dict[str, SliceGeometry] = {}
        self.cursor_mm = np.zeros(3)
        self.crop_box: Box | None = None
        self.models: dict[str, Any] = {}  # shell, segmentation, surface, display (meshes)
        self.sections = None  # MeshSections of the shell
        self.body_sections: dict[int, Any] = {}  # MeshSections of each fragment's body (label ->)
        self.fragment_filter = FragmentFilterSettings()  # one body per fragment? the clearance
        self.filter_revision: int | None = None  # label map revision the shell was made from
        self.surface_preview = None  # coarse surface of the segmentation for the 3D view
        self.surface_revision: int | None = None  # label map revision of that surface
        self.ct_preview = None  # coarse surface of the CT's bone, until a segmentation exists
        self.ct_preview_hu: float | None = None
        self.saved_revision: int | None = None
        self.unsaved_models: dict[str, Any] = {}  # meshes (or files) not yet in the case folder
        self.warnings: list[str] = []  # what the last restore could not take over (shown once)
        self.separation: Separation | None = None  # the last one-click separation (not saved)
        self.reducing = ReductionSession()  # the Reduce step (saved with the case)
        self.fragments = FragmentSession()  # fracture fragments: seeds, labels, their own undo
        self._saved_fragments: object = None  # the FragmentSet last saved (saved again when changed)
        self._saved_reduction: Any = None  # (session, revision, stale) last saved
        self.print_model = "shell"  # what the Print step estimates and slices (PRINTABLE)

    # --- a new CT, a reopened case -------------------------------------------------------------
    def _reset_for(self, volume: Volume) -> None:
        """What belongs to the previous CT goes; the crosshair centres, the crop box is the CT."""
        self.volume = volume
        self.geometries = {v: SliceGeometry.of(volume, v) for v in VIEWS}
        centre = np.array(volume.array.shape, dtype=float)[::-1] / 2.0
        self.cursor_mm = volume.index_to_physical(np.floor(centre))
        self.models = {}
        self.sections = None
        self.body_sections = {}
        self.surface_preview = None
        self.surface_revision = None
        self.ct_preview = None
        self.ct_preview_hu = None
        self.filter_revision = None
        self.unsaved_models = {}
        self.separation = None
        self.reducing = ReductionSession()
        self.fragments.clear()
        self._saved_fragments = None
        self._saved_reduction = None
        self.print_model = "shell"
        self.crop_box = tuple(float(v) for v in volume.physical_bounds())  # type: ignore[assignment]

    def new_case(self, volume: Volume, path: Path, series_uid: str | None, started: float) -> None:
        """A freshly loaded CT becomes a new, unsaved case with an empty segmentation."""
        self._reset_for(volume)
        self.ct_path, self.series_uid = Path(path), series_uid
        self.labelmap = LabelMap(volume)
        self.validation = ValidationState()
        self.validating = ValidationSession(self.validation)
        self.case = case_mod.Case(
            label=case_mod.default_label(),
            ct=case_mod.CtReference.of(volume, path, series_uid),
            filter_parameters=self.filter_parameters.as_dict(),
        )
        self.case_folder = None
        self.saved_revision = None
        self.case.record_step(
            "load",
            started,
            {"series_uid": series_uid},
            {"shape_ijk": list(volume.shape_ijk), "spacing_mm": list(volume.spacing)},
        )

    def restore(
        self,
        opened: case_mod.OpenedCase,
        volume: Volume,
        labelmap: LabelMap,
        models: dict[str, Any],
        sections: Any = None,
        surface: Any = None,
        reduction: Any = None,
        body_sections: dict[int, Any] | None = None,
    ) -> None:
        """A reopened case exactly as it was left (display, crosshair, parameters, staleness);
        `reduction`: (manifest dict, Reduction, other side's mask) read from the case, or None."""
        self._reset_for(volume)
        self.warnings = []
        c = opened.case
        self.case, self.case_folder = c, opened.folder
        self.ct_path = Path(c.ct.path) if c.ct and c.ct.path else opened.folder
        self.series_uid = c.ct.series_uid if c.ct else None
        self.labelmap = labelmap
        self.saved_revision = labelmap.revision
        self.models = {k: v for k, v in models.items() if v is not None}
        st = c.ui_state
        if "shell" in self.models:
            self.filter_revision = labelmap.revision if not st.get("shell_stale") else -1
        self.sections = sections
        self.body_sections = dict(body_sections or {})
        self.fragment_filter = FragmentFilterSettings.from_json(st.get("fragment_filter"))
        self.surface_preview = surface
        self.surface_revision = labelmap.revision
        try:
            saved = opened.fragments(volume)
        except AcetaDeskError as exc:
            saved = None
            self.warnings.append(str(exc))
        stale = bool((c.fragments or {}).get("stale"))
        self.fragments.restore(saved, None if stale else labelmap.revision)
        self._saved_fragments = saved
        if reduction is not None:
            from acetadesk.workspace.reduction import restore_session

            data, red, other = reduction
            self.reducing = restore_session(data, red, other, saved)
            self._saved_reduction = self._reduction_key()
        if st.get("print_model") in self.printable_models():
            self.print_model = st["print_model"]
        self.filter_parameters = FilterParameters.from_dict(c.filter_parameters or {})
        for name in SAVED_DISPLAY:
            setattr(self.display, name, float(st.get(name, getattr(self.display, name))))
        if "cursor_mm" in st:
            self.set_cursor(st["cursor_mm"])
        self.tool_parameters = default_parameters()
        for name, values in (st.get("tool_parameters") or {}).items():
            if name in self.tool_parameters and isinstance(values, dict):
                known = {k: v for k, v in values.items() if k in self.tool_parameters[name]}
                self.tool_parameters[name].update(known)
        try:
            self.validation = ValidationState.from_json(c.validation or {})
            self.validating = ValidationSession(self.validation)
        except AcetaDeskError as exc:  # damaged landmarks: the rest of the case still opens
            self.validation = ValidationState.from_json({**(c.validation or {}), "landmarks": None})
            self.validating = ValidationSession(self.validation)
            self.warnings.append(str(exc))

    # --- view state -----------------------------------------------------------------------------
    def set_cursor(self, point_mm) -> None:
        """Move the crosshair, clamped to the CT's voxel centres."""
        if self.volume is None:
            return
        p = np.asarray(point_mm, dtype=float)
        ijk = np.clip(self.volume.physical_to_index(p), 0, np.array(self.volume.shape_ijk) - 1)
        self.cursor_mm = self.volume.index_to_physical(ijk)

    def slice_index(self, view: str) -> int:
        """The slice of `view` through the crosshair."""
        if self.volume is None:
            return 0
        g = self.geometries[view]
        idx = float(g.screen_of_mm(self.volume, self.cursor_mm)[0])
        return int(np.clip(round(idx), 0, g.n_slices - 1))

    def step_slice(self, view: str, steps: int) -> None:
        """Scroll a view by whole slices (the crosshair moves along its normal)."""
        if self.volume is None:
            return
        g = self.geometries[view]
        idx, col, row = g.screen_of_mm(self.volume, self.cursor_mm)
        new = float(np.clip(round(idx) + steps, 0, g.n_slices - 1))
        self.set_cursor(g.mm(self.volume, new, col, row))

    def set_crop_box(self, box) -> None:
        """The crop box (x0, x1, y0, y1, z0, z1) in LPS mm, each axis in increasing order."""
        x0, x1, y0, y1, z0, z1 = (float(v) for v in box)
        self.crop_box = (min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1), min(z0, z1), max(z0, z1))

    def set_window(self, window: float, level: float) -> None:
        """Window width (at least 1 HU) and level of the slices."""
        self.display.window, self.display.level = max(1.0, float(window)), float(level)

    def set_display(self, **changes: Any) -> None:
        """Change display settings by name (an unknown name is an AttributeError)."""
        for k in changes:
            if not hasattr(self.display, k):
                raise AttributeError(k)
        for k, v in changes.items():
            setattr(self.display, k, v)

    def set_tool(self, name: str) -> None:
        """The views' mouse tool: navigate, measure, or a segmentation tool applied by a gesture."""
        known = [*VIEW_TOOLS, *(t.name for t in mouse_tools())]
        if name not in known:
            raise ValueError(f"no mouse tool {name!r}; known: {', '.join(known)}")
        self.tool = name

    def set_tool_parameters(self, name: str, **values: Any) -> None:
        """The user's settings of a segmentation tool (saved with the case; by tool or settings key)."""
        known = self.tool_parameters.get(TOOLS[name].key if name in TOOLS else name)
        if known is None:
            raise ValueError(f"the tool {name!r} has no settings")
        unknown = set(values) - set(known)
        if unknown:
            raise ValueError(f"the tool {name!r} has no setting {', '.join(sorted(unknown))}")
        known.update(values)

    # --- edits -----------------------------------------------------------------------------------
    def plan_edit(self, name: str, **params: Any) -> PlannedEdit:
        """Resolve an edit's parameters: given ones (remembered), then saved settings, then context."""
        t = tool(name)
        if self.labelmap is None:
            raise CaseError("Load a CT first.")
        settings = self.tool_parameters.get(t.key)
        if settings is not None:
            settings.update({k: v for k, v in params.items() if k in settings})
        resolved = {**(t.context(self) if t.context else {}), **(settings or {}), **params}
        if t.prepare is not None:
            resolved = t.prepare(self, resolved)
        return PlannedEdit(t, resolved, self.labelmap)

    def plan_gesture(self, name: str, gesture: GestureInput) -> PlannedEdit | None:
        """What a gesture with a tool does: an edit to run, or None (it changed the workspace only)."""
        params = tool(name).gesture_params(self, gesture)
        return None if params is None else self.plan_edit(name, **params)

    def undo(self) -> EditResult:
        """Undo the last edit of the segmentation (not a step of the case history)."""
        if self.labelmap is None or not self.labelmap.can_undo:
            return EditResult("undo", None, "Nothing to undo")
        return EditResult("undo", done := self.labelmap.undo(), f"Undid: {done}")

    def redo(self) -> EditResult:
        """Redo the last undone edit of the segmentation."""
        if self.labelmap is None or not self.labelmap.can_redo:
            return EditResult("redo", None, "Nothing to redo")
        return EditResult("redo", done := self.labelmap.redo(), f"Redid: {done}")

    def record_edit(self, edit: PlannedEdit, result: EditResult) -> None:
        """Note a finished edit in the case history (undo and redo are not steps); a separation's
        removed parts are kept for taking back."""
        if isinstance(result.kept_state, Separation):
            self.separation = result.kept_state
        if self.case is None or not edit.tool.record:
            return
        figure = result.value if isinstance(result.value, int | float | str) else None
        outcome: dict[str, Any] = {"result": figure, "voxels": edit.labelmap.voxel_count}
        if result.removed:
            outcome["removed_cm3"] = {
                name: round(float(getattr(p, "volume_cm3", 0.0)), 1) for name, p in result.removed.items()
            }
        self.case.record_step(
            "segment", edit.started, {"edit": edit.title, **edit.tool.history_entry(edit.params)}, outcome
        )

    def separation_side(self) -> str:
        """The side the separate button offers (the user's last choice, else the crosshair's side)."""
        return preset_side(self.tool_parameters["separate"].get("side"), self.cursor_mm, self.volume)

    def removed_parts(self) -> list[tuple[RemovedPart, bool]]:
        """The last separation's removed parts (True: taken back); empty once it was undone."""
        return [] if self.separation is None else self.separation.state(self.labelmap)

    def edit(self, name: str, **params: Any) -> EditResult:
        """Apply a segmentation tool now, as one undo step, and record it (the CLI and the tests)."""
        planned = self.plan_edit(name, **params)
        result = planned.run()
        self.record_edit(planned, result)
        return result

    # --- the shell -------------------------------------------------------------------------------
    @property
    def shell_stale(self) -> bool:
        """True when the segmentation changed after the shell was made."""
        return "shell" in self.models and (
            self.labelmap is None or self.filter_revision != self.labelmap.revision
        )

    def filter_inputs(self) -> tuple[np.ndarray, Volume, FilterParameters, int]:
        """What a filter run takes (mask, CT, parameters, revision); refuses an empty segmentation."""
        lm, vol = self.labelmap, self.volume
        if lm is None or vol is None or lm.voxel_count == 0:
            raise SegmentationError("The segmentation is empty: threshold the CT and keep the bone first.")
        self.filter_parameters.validate()
        return np.asarray(lm.mask), vol, self.filter_parameters, lm.revision

    def set_filter_parameters(self, params: FilterParameters) -> None:
        """The parameters the next filter run uses (validated first)."""
        params.validate()
        self.filter_parameters = params

    def shell_made(
        self,
        models: dict[str, Any],
        sections: Any,
        report: dict,
        files: dict[str, Path],
        revision: int,
        parameters: dict,
        started: float,
        body_sections: dict[int, Any] | None = None,
    ) -> None:
        """A filter run finished: its models replace the old ones (a fragmented shell's bodies
        too: `body_sections`); estimates made before go."""
        self.models = {**{k: v for k, v in self.models.items() if k in REDUCED_MODELS}, **models}
        self.sections = sections
        self.body_sections = dict(body_sections or {})
        for name in [k for k in self.unsaved_models if k not in models]:
            self.unsaved_models.pop(name)  # the bodies of an earlier fragmented shell
        self.filter_revision = revision
        self.unsaved_models.update(files)  # written by the filter: saving only copies files
        self.display.show_outline = True
        self.display.show_section = True
        if self.case is not None:
            for name in stale_body_entries(self.case.models, models):
                del self.case.models[name]  # not reopened with the new shell
            self.case.filter_report = report
            self.case.estimates = {}
            self.case.record_step(
                "filter",
                started,
                parameters,
                {
                    "shell": report.get("shell"),
                    "timings_s": report.get("timings_s"),
                    "checks": report.get("checks"),
                },
            )

    # --- saving ----------------------------------------------------------------------------------
    def retarget(self, folder: str | Path) -> Path:
        """ "Save as": the case moves to `folder` (.acetacase added); saved meshes are copied there."""
        target = Path(folder)
        if target.suffix != case_mod.CASE_SUFFIX:
            target = target.with_name(target.name + case_mod.CASE_SUFFIX)
        if self.case is None:
            return target
        old = self.case_folder or case_mod.autosave_folder(self.case)
        if old.is_dir() and old.resolve() != target.resolve():
            self.saved_revision = None  # write everything into the new place
            self._saved_fragments = None  # the fragments and the reduction too
            self._saved_reduction = None
            for name in saved_model_names(self.models):
                if name in self.unsaved_models:
                    continue
                info = self.case.models.get(name)
                saved = old / info["file"] if info else None
                if saved is not None and saved.is_file():
                    self.unsaved_models[name] = saved  # copied, not re-meshed
                elif name in self.models:
                    self.unsaved_models[name] = self.models[name]
        self.case_folder = target
        return target

    def save_payload(self, include_patient: bool = False, ui_state: dict | None = None) -> SavePayload:
        """Gather what a save writes into the case (view state, parameters, validation) now."""
        if self.case is None or self.volume is None:
            raise CaseError("There is no case to save: load a CT first.")
        case = self.case
        lm = self.labelmap
        changed = lm if (lm is not None and lm.revision != self.saved_revision) else None
        if ui_state:
            case.ui_state.update(ui_state)
        case.ui_state.update({name: getattr(self.display, name) for name in SAVED_DISPLAY})
        case.ui_state.update(
            {
                "cursor_mm": [float(v) for v in self.cursor_mm],
                "shell_stale": self.shell_stale,
                "fragment_filter": self.fragment_filter.to_json(),
                "tool_parameters": {k: dict(v) for k, v in self.tool_parameters.items()},
                "print_model": self.print_model,
            }
        )
        case.validation = self.validation.to_json(getattr(self.volume, "patient", None))
        case.filter_parameters = self.filter_parameters.as_dict()
        current = self.fragments.fragments
        fragments: Any = None
        if current is not self._saved_fragments:
            fragments = current if current is not None else "cleared"
        return SavePayload(
            folder=self.case_folder or case_mod.autosave_folder(case),
            case=case,
            labelmap=changed,
            meshes=dict(self.unsaved_models),
            volume=self.volume,
            revision=lm.revision if lm is not None else None,
            include_patient=include_patient,
            fragments=fragments,
            fragments_stale=self.fragments.stale(lm),
            reduction=self._reduction_payload(),
            reduction_key=self._reduction_key(),
        )

    def saved(self, payload: SavePayload) -> None:
        """A save finished: what it wrote is no longer unsaved."""
        self.saved_revision = payload.revision
        if payload.fragments is not None:
            self._saved_fragments = None if payload.fragments == "cleared" else payload.fragments
        if payload.reduction is not None:
            self._saved_reduction = payload.reduction_key
        for k in payload.meshes:
            self.unsaved_models.pop(k, None)

    # --- the Reduce step's models and the Print step's choice --------------------------------------
    def _reduction_key(self) -> tuple:
        r = self.reducing
        return (id(r), id(r.result), r.revision, r.stale(self.fragments.fragments))

    def _reduction_payload(self) -> Any:
        """What a save writes of the Reduce step (None: nothing new since the last save); the file
        only when the result itself is new (a nudge changes the manifest alone)."""
        from acetadesk.workspace.reduce_work import reduction_writer
        from acetadesk.workspace.reduction import saved_json

        r = self.reducing
        key, saved = self._reduction_key(), self._saved_reduction
        if r.result is None or key == saved:
            return None
        same_result = saved is not None and saved[:2] == key[:2]
        return saved_json(r, r.stale(self.fragments.fragments)), None if same_result else reduction_writer(r)

    def reduced_models_made(self, meshes: dict[str, Any], files: dict[str, Any]) -> None:
        """The Reduce step made its printable models: kept (and saved) beside the shell."""
        self.models.update(meshes)
        self.unsaved_models.update(files)
        if self.case is not None:
            self.case.estimates = {}

    def printable_models(self) -> list[str]:
        """The models the Print step can take now (PRINTABLE order)."""
        return [n for n in PRINTABLE if n in self.models]

    def set_print_model(self, name: str) -> None:
        """What the Print step estimates and slices from now on (its estimates start again)."""
        if name not in self.printable_models():
            known = ", ".join(PRINTABLE[n] for n in self.printable_models()) or "none yet"
            what = PRINTABLE.get(name, name)
            raise CaseError(f"{what[0].upper()}{what[1:]} is not made yet; made so far: {known}.")
        if name != self.print_model and self.case is not None:
            self.case.estimates = {}
        self.print_model = name

    def print_meshes(self) -> dict[str, Any]:
        """The Print step's models: the chosen one as 'shell' (and the unfiltered segmentation to
        compare with, for the shell itself)."""
        name = self.print_model if self.print_model in self.models else "shell"
        out = {"shell": self.models[name]} if name in self.models else {}
        if name == "shell" and "segmentation" in self.models:
            out["segmentation"] = self.models["segmentation"]
        return out
