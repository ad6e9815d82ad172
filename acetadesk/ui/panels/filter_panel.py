"""Step 4, Filter: one button with the paper's defaults; the parameters in a collapsed Advanced panel.

The result shows in 3D over the semi-transparent segmentation and on the slices as the paper's
verification view: the segmentation outlined in green, the shell's cross-section in red.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
from PySide6.QtWidgets import (
    QCheckBox,
    QDoubleSpinBox,
    QFormLayout,
    QLabel,
    QProgressBar,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from acetadesk.base.errors import AcetaDeskError
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.ui.widgets import Collapsible, button, group, note, row

# name -> (label, unit, minimum, maximum, step, tooltip); defaults come from FilterParameters
PARAMETERS = {
    "offset_mm": (
        "O: offset of the envelope",
        "mm",
        0,
        50,
        1,
        (
            "How far the first shrinkwrap stops from the bone; the envelope spans cavities such as "
            "the acetabular cup (paper: 15 mm)"
        ),
    ),
    "edge_threshold_mm": (
        "E_T: edge to project",
        "mm",
        2,
        100,
        1,
        "Faces with an edge longer than this span a cavity and are projected into it (paper: 20 mm)",
    ),
    "subdivide_edge_mm": (
        "E_S: subdivision edge",
        "mm",
        0.5,
        50,
        0.5,
        "The spanning faces are subdivided until no edge is longer (paper: 5 mm)",
    ),
    "projection_min_mm": (
        "P_min: shortest projection",
        "mm",
        0,
        100,
        0.5,
        "A ray must travel more than this to move its vertex (paper: 0 mm)",
    ),
    "projection_max_mm": (
        "P_max: longest projection",
        "mm",
        1,
        500,
        5,
        "Rays travelling further than this are ignored (paper: 100 mm)",
    ),
    "neighbour_distance_mm": (
        "D: neighbour distance",
        "mm",
        0.1,
        20,
        0.1,
        (
            "A projected point is kept only if another lies this close: isolated hits "
            "are rays that slipped into fissures (paper: 2 mm)"
        ),
    ),
    "gap_mm": (
        "G: gap to open",
        "mm",
        0.1,
        10,
        0.1,
        "Shell vertices this far or further from the bone are removed: the fracture lines open (paper: 1 mm)",
    ),
    "thickness_mm": (
        "T: shell thickness",
        "mm",
        0.2,
        5,
        0.1,
        "Wall thickness of the printed shell, grown towards the bone (paper: 0.8 mm)",
    ),
    "iterations_before": (
        "Shrinkwraps before projection",
        "",
        0,
        20,
        1,
        "Shrinkwrap iterations with the offset (paper: 3)",
    ),
    "iterations_after": (
        "Shrinkwraps after projection",
        "",
        1,
        30,
        1,
        "Shrinkwrap iterations without offset (paper: 7)",
    ),
    "resolution_mm": (
        "Final remesh voxel",
        "mm",
        0.1,
        5,
        0.05,
        "Sets the accuracy: at most G; 0.5 mm or finer keeps 1 mm fracture gaps",
    ),
    "working_resolution_mm": (
        "Working remesh voxel",
        "mm",
        0.2,
        5,
        0.1,
        "Remesh voxel of the shrinkwrap after projection",
    ),
    "envelope_resolution_mm": (
        "Envelope remesh voxel",
        "mm",
        0.5,
        10,
        0.5,
        "Remesh voxel of the smooth envelope at offset O",
    ),
    "shell_voxel_mm": (
        "Shell voxel",
        "mm",
        0.1,
        2,
        0.05,
        "Voxel of the distance field that gives the shell its thickness",
    ),
    "min_opening_mm": (
        "Smallest opening kept",
        "mm",
        0,
        50,
        0.5,
        "Pruned holes narrower than this are closed again: pores and noise pits, not fracture lines",
    ),
}


def in_words(text: str) -> str:
    """A core message with the parameters' field names ('resolution_mm') as the labels shown here."""
    import re

    def label(m: re.Match) -> str:
        name = m.group(0)
        return f"\u201c{parameter_info(name)[0]}\u201d" if name in PARAMETERS else name

    return re.sub(r"\b\w+_mm\b", label, text)


def parameter_info(name: str) -> tuple[str, str, float, float, float, str]:
    """Label, unit, range, step and tooltip of a parameter (a generic entry for one added later)."""
    if name in PARAMETERS:
        return PARAMETERS[name]
    unit = "mm" if name.endswith("_mm") else ""
    return (
        name.removesuffix("_mm").replace("_", " ").capitalize(),
        unit,
        0,
        1000,
        0.1,
        f"{name} (see the filter's documentation)",
    )


class FilterPanel(QWidget):
    """Run the surface filter and look at its result."""

    def __init__(self, controller, actions: dict, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.setObjectName("panel_filter")
        lay = QVBoxLayout(self)

        box, bl = group(
            "Surface filter",
            "Weidert, Andress et al. (IJCARS 2020): an even 0.8 mm shell of the "
            "outer surface, open where the fracture gaps are",
        )
        self.run = button(
            "Make the shell",
            "Run the surface filter with the parameters below (Ctrl+R)",
            name="button_run_filter",
        )
        self.run.setMinimumHeight(36)
        self.run.clicked.connect(self._run)
        bl.addWidget(self.run)
        self.stage = QLabel("")
        self.stage.setObjectName("filter_stage")
        self.bar = QProgressBar()
        self.bar.setObjectName("filter_progress")
        self.bar.setRange(0, 1000)
        self.bar.setVisible(False)
        self.cancel = button(
            "Cancel", "Stop the filter; nothing is changed (Esc)", name="button_cancel_filter"
        )
        self.cancel.clicked.connect(controller.cancel)
        self.cancel.setVisible(False)
        bl.addWidget(self.stage)
        bl.addWidget(row(self.bar, self.cancel))
        lay.addWidget(box)
        lay.addWidget(self._fragments_box(controller, actions))

        form_widget = QWidget()
        form = QFormLayout(form_widget)
        self.spins: dict[str, QDoubleSpinBox | QSpinBox] = {}
        defaults = FilterParameters()
        for f in fields(FilterParameters):
            label, unit, lo, hi, step, tip = parameter_info(f.name)
            if f.type in (int, "int"):
                spin: QDoubleSpinBox | QSpinBox = QSpinBox(minimum=int(lo), maximum=int(hi))
            else:
                spin = QDoubleSpinBox(decimals=2, minimum=lo, maximum=hi, singleStep=step)
            if unit:
                spin.setSuffix(f" {unit}")
            spin.setValue(getattr(defaults, f.name))
            spin.setToolTip(
                f"{tip}. Range {lo:g}-{hi:g}{(' ' + unit) if unit else ''}; "
                f"default {getattr(defaults, f.name):g}."
            )
            spin.setObjectName(f"param_{f.name}")
            spin.valueChanged.connect(self._edited)
            lab = QLabel(label)
            lab.setToolTip(tip)
            form.addRow(lab, spin)
            self.spins[f.name] = spin
        self.restore = button(
            "Restore defaults", "Back to the paper's values", name="button_restore_defaults"
        )
        self.restore.clicked.connect(self.restore_defaults)
        form.addRow(self.restore)
        self.param_error = QLabel("")
        self.param_error.setStyleSheet("color: #b00;")
        self.param_error.setWordWrap(True)
        form.addRow(self.param_error)
        self.advanced = Collapsible("Advanced", form_widget, expanded=False)
        lay.addWidget(self.advanced)

        box, bl = group("Result")
        self.result = QLabel("No shell yet.")
        self.result.setObjectName("filter_result")
        self.result.setWordWrap(True)
        bl.addWidget(self.result)
        self.coverage = QLabel("")
        self.coverage.setObjectName("filter_coverage")
        self.coverage.setWordWrap(True)
        self.coverage.setToolTip(
            "How much of the segmentation's outer bone surface (bone next to the outside after a 3 mm "
            "closing) lies within 2 mm of the shell; what does not is drawn in magenta"
        )
        bl.addWidget(self.coverage)
        self.verify = QCheckBox("Verification view on the slices")
        self.verify.setToolTip(
            "The paper's check: the segmentation outlined in green, the shell's cross-section in red, "
            "the outer bone the shell does not cover in magenta"
        )
        self.verify.setObjectName("verification_view")
        self.verify.toggled.connect(lambda on: controller.set_display(show_outline=on, show_section=on))
        bl.addWidget(self.verify)
        export = button("Export shell (STL)...", "Write the shell to an STL file", name="button_export_shell")
        export.clicked.connect(actions["export_shell"].trigger)
        bl.addWidget(export)
        bl.addWidget(
            note(
                "Filter defaults served 11 of 12 patients in the paper; change them only for a "
                "reason (e.g. a thinner shell)."
            )
        )
        lay.addWidget(box)
        lay.addStretch(1)

        controller.progress.connect(self._progress)
        controller.busyChanged.connect(self._busy)
        controller.modelsChanged.connect(self.refresh)
        controller.maskChanged.connect(self.refresh)
        controller.displayChanged.connect(self._mirror_display)
        controller.caseChanged.connect(self._mirror_parameters)

    def _fragments_box(self, controller, actions: dict) -> QWidget:
        """With fragments split in the Segment step: one body per fragment or one joined shell, the
        clearance between the bodies, and their export."""
        from acetadesk.surface.fragment_shells import MAX_CLEARANCE_MM, SLICER_FUSES_BELOW_MM

        box, bl = group(
            "Fragments",
            "The bone is split into fracture fragments (Segment step): one shell per fragment, "
            "printed as separate pieces",
        )
        box.setObjectName("filter_fragments")
        self.per_fragment = QCheckBox("One shell per fragment")
        self.per_fragment.setObjectName("fragment_bodies")
        self.per_fragment.setToolTip(
            "Checked: one watertight shell per fragment, the clearance apart (they come off the bed as "
            "separate pieces). Unchecked: one joined shell of the whole bone, as without fragments"
        )
        self.per_fragment.toggled.connect(lambda on: self._set_fragment_filter(per_fragment=on))
        bl.addWidget(self.per_fragment)
        self.clearance = QDoubleSpinBox(
            decimals=2, minimum=SLICER_FUSES_BELOW_MM, maximum=MAX_CLEARANCE_MM, singleStep=0.05
        )
        self.clearance.setSuffix(" mm")
        self.clearance.setObjectName("fragment_clearance")
        self.clearance.setToolTip(
            "Air between neighbouring bodies where the fragments touch. Default 0.4 mm: a full "
            f"line width on the UM2+ (CuraEngine fuses bodies closer than {SLICER_FUSES_BELOW_MM:g} mm)"
        )
        self.clearance.valueChanged.connect(lambda v: self._set_fragment_filter(clearance_mm=v))
        bl.addWidget(row(QLabel("Clearance between bodies"), self.clearance))
        self.export_bodies = button(
            "Export fragments...",
            "One STL holding every body and one per fragment, a folder of one STL per fragment, or a "
            "3MF with each fragment its own named, coloured object",
            name="button_export_fragments",
        )
        self.export_bodies.clicked.connect(actions["export_fragments"].trigger)
        bl.addWidget(self.export_bodies)
        box.setVisible(False)
        controller.fragmentsChanged.connect(self._mirror_fragments)
        controller.caseChanged.connect(self._mirror_fragments)
        controller.modelsChanged.connect(self._mirror_fragments)
        return box

    def _set_fragment_filter(self, **changes) -> None:
        try:
            self.c.set_fragment_filter(**changes)
        except AcetaDeskError as exc:
            self.param_error.setText(str(exc))

    def _mirror_fragments(self) -> None:
        from acetadesk.workspace.fragment_filter import bodies

        fs = self.c.ws.fragments.fragments
        has = fs is not None and fs.count >= 2
        made = bool(bodies(self.c.ws))
        box = self.findChild(QWidget, "filter_fragments")
        if box is not None:
            box.setVisible(has or made)
        settings = self.c.fragment_filter
        for w, v in ((self.per_fragment, settings.per_fragment), (self.clearance, settings.clearance_mm)):
            w.blockSignals(True)
            w.setChecked(v) if isinstance(w, QCheckBox) else w.setValue(v)
            w.blockSignals(False)
        self.clearance.setEnabled(settings.per_fragment)
        self.export_bodies.setEnabled(made)
        stale = has and self.c.ws.fragments.stale(self.c.labelmap)
        self.per_fragment.setText(
            "One shell per fragment" + (" (split again: the segmentation changed)" if stale else "")
        )

    def parameters(self) -> FilterParameters:
        """The parameters the spin boxes show."""
        values: dict[str, Any] = {
            k: (int(s.value()) if isinstance(s, QSpinBox) else float(s.value()))
            for k, s in self.spins.items()
        }
        return FilterParameters(**values)

    def set_parameters(self, p: FilterParameters) -> None:
        """Show `p` (without treating it as an edit)."""
        for k, s in self.spins.items():
            s.blockSignals(True)
            s.setValue(getattr(p, k))
            s.blockSignals(False)
        self._edited()

    def restore_defaults(self) -> None:
        """The paper's parameters."""
        self.set_parameters(FilterParameters())

    def _edited(self, *_args) -> None:
        p = self.parameters()
        try:
            self.c.set_filter_parameters(p)
        except AcetaDeskError as exc:
            self.param_error.setText(str(exc))
            self.run.setEnabled(False)
            return
        self.param_error.setText("")
        self.run.setEnabled(not self.c.working)
        changed = [
            parameter_info(k)[0].split(":")[0]
            for k, v in p.as_dict().items()
            if v != getattr(FilterParameters(), k)
        ]
        self.advanced.toggle.setText("Advanced" + (f" ({len(changed)} changed)" if changed else ""))
        self.advanced.toggle.setToolTip(
            "Changed from the paper's defaults: " + ", ".join(changed) if changed else "The paper's defaults"
        )

    def _run(self) -> None:
        self._edited()
        if self.param_error.text() or not self._budget_allows():
            return
        self.c.run_filter()

    def _budget_allows(self) -> bool:
        """Before the job: refuse what cannot fit the memory free now (saying what fits), and ask
        before a long run ("about 4 min ...: make the shell now?"). Known from the 3D preview of
        the segmentation; without one the job itself checks."""
        from acetadesk.surface.budget import estimate_for_segmentation, segmentation_refusal, window_question

        preview, volume = self.c.surface_preview, self.c.volume
        if preview is None or not preview.n_points or volume is None:
            return True
        p = self.parameters()
        args = (np.asarray(preview.bounds), float(preview.area), volume.spacing, p)
        window = self.window()
        refusal = segmentation_refusal(*args)
        if refusal:
            if hasattr(window, "show_error"):
                words = in_words(refusal[0].upper() + refusal[1:]) + "."
                if words != refusal[0].upper() + refusal[1:] + ".":
                    words += " (The parameters are under Advanced.)"
                window.show_error("Filter", words)
            return False
        question = window_question(estimate_for_segmentation(*args))
        if question is None or not hasattr(window, "confirm"):
            return True
        return bool(window.confirm("Make the shell", question))

    def _progress(self, job: str, stage: str, fraction: float) -> None:
        if job != "Surface filter":
            return
        self.stage.setText(f"Filter: {stage}")  # the bar beside it shows how far the whole job is
        self.bar.setValue(int(fraction * 1000))

    def _busy(self, busy: bool) -> None:
        running = (
            self.c.working and self.c.current_job is not None and self.c.current_job.name == "Surface filter"
        )
        self.bar.setVisible(running)
        self.cancel.setVisible(running)
        self.run.setEnabled(not self.c.working and not self.param_error.text())
        if not running and self.stage.text().startswith("Filter:"):
            self.stage.setText("")

    def _mirror_display(self) -> None:
        d = self.c.display
        self.verify.blockSignals(True)
        self.verify.setChecked(d.show_outline and d.show_section)
        self.verify.blockSignals(False)

    def _mirror_parameters(self) -> None:
        self.set_parameters(self.c.filter_parameters)

    def refresh(self) -> None:
        """Describe the shell (or say it is stale)."""
        case = self.c.case
        if "shell" not in self.c.models or case is None:
            self.result.setText("No shell yet.")
            self._show_coverage(None)
            return
        rep = case.filter_report or {}
        s = rep.get("shell", {})
        checks = rep.get("checks") or {}
        stages = sum((rep.get("timings_s") or {}).values())
        runs = [r for r in case.record if r.step == "filter"]
        # from the click to the shell on screen, as the status bar says; else the child's own total
        whole = runs[-1].duration_s if runs else rep.get("total_s")
        took = (
            f"made in {whole:.0f}\u00a0s (the filter {stages:.0f}\u00a0s)"
            if whole
            else f"filter {stages:.0f}\u00a0s"
        )
        nb = "\u00a0"
        text = (
            f"Shell: {s.get('vertices', 0):,} vertices, {s.get('faces', 0):,} triangles, "
            f"{s.get('volume_mm3', 0) / 1000:.1f}{nb}cm³; {took}."
        )
        if checks:
            ok = checks.get("printable", checks.get("watertight"))
            text += (
                " Closed and printable."
                if ok
                else " Checks: " + ", ".join(k for k, v in checks.items() if v is False)
            )
        coverage = rep.get("coverage")
        if checks and coverage and coverage.get("poor") and checks.get("printable"):
            # closed and manifold, but "printable" alone would hide what is missing
            text = text.replace(" Closed and printable.", " Closed, but it does not cover the whole bone:")
        if self.c.shell_stale:
            text += "\nThe segmentation changed after this shell was made: make the shell again."
        from acetadesk.workspace.fragment_filter import bodies, result_text

        if bodies(self.c.ws):
            text = result_text(rep) + "\n" + text
        self.result.setText(text)
        self._show_coverage(coverage)

    def _show_coverage(self, coverage: dict | None) -> None:
        """The coverage line, and what is missing with what to do when it is poor (in red)."""
        from acetadesk.surface.coverage_text import coverage_advice, coverage_line

        if not coverage:
            self.coverage.setText("")
            return
        line = coverage_line(coverage)
        advice = coverage_advice(coverage, drawn=True)
        advice = advice.replace("\n", "\n\u2022 ") if advice else None
        self.coverage.setText(line[0].upper() + line[1:] + "." + (f"\n{advice}" if advice else ""))
        self.coverage.setStyleSheet("color: #c0392b;" if advice else "")
