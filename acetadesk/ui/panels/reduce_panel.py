"""Step 5, Reduce: the case's fragments put back onto the mirrored healthy side, before and after.

The fragments are the case's (the Segment step's Fragments; a label file opened into the case is
the fallback); the side is the Segment step's separation's. Reduce; the table gives each fragment's
motion and its distance to the template before and after; a fragment chosen in the table can be
nudged (1 mm, 2 degrees about a patient axis through its centre; Undo) and the table follows. Make
the reduced model runs the fragments in their reduced places (joined, or the Filter step's
per-fragment shells apart by the clearance) and the mirror template through the filter; the Print
step can take either, Export writes them. The work runs in the workspace (`workspace/reduction.py`,
`workspace/reduce_work.py`); this panel shows it.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QAbstractButton,
    QButtonGroup,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QLabel,
    QRadioButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.surface.fragment_shells import MAX_CLEARANCE_MM, SLICER_FUSES_BELOW_MM
from acetadesk.ui.widgets import button, group, note, row
from acetadesk.workspace import reduce_work
from acetadesk.workspace.reduction import AXES, NUDGE_DEG, NUDGE_MM
from acetadesk.workspace.state import PRINTABLE

FRAGMENT_FILTER = "Fragment labels (*.nii *.nii.gz *.nrrd *.mha *.mhd);;All files (*)"
MODEL_FILTER = "STL (*.stl);;3MF (*.3mf);;OBJ (*.obj);;PLY (*.ply)"
COLUMNS = ("Fragment", "Moved mm", "Turned °", "Distance mm")
COLUMN_TIPS = (
    "",
    "How far the fragment's centre moves from the CT to its reduced place",
    "How far it turns",
    "Mean distance of its outer surface to the mirror template, in the CT → reduced",
)


class ReducePanel(QWidget):
    """The Reduce step's panel; the 3D view shows its scene while the step is open."""

    def __init__(self, controller, view3d, actions: dict) -> None:
        super().__init__()
        self.c, self.view3d = controller, view3d
        self.session = lambda: controller.ws.reducing
        self._framed = False
        lay = QVBoxLayout(self)
        lay.addWidget(
            note(
                "The other hemipelvis, mirrored across the pelvis's symmetry plane, is the template; "
                "each fragment is registered onto it, the main fragment first. Print the reduced "
                "model to pre-bend the plate on, or the mirror template itself."
            )
        )
        box, bl = group("Fragments", "The case's fragments, from the Segment step")
        self.open_button = button(
            "Open a fragment file instead...",
            "Fallback: a label volume on this CT (1 main fragment, 2..n the others) becomes the "
            "case's fragments",
            name="open_fragments",
        )
        self.open_button.clicked.connect(self.open_dialog)
        self.fragments_label = QLabel("")
        self.fragments_label.setWordWrap(True)
        self.side = QComboBox()
        self.side.setObjectName("reduce_side")
        self.side.addItem("Patient's left", "left")
        self.side.addItem("Patient's right", "right")
        self.side.currentIndexChanged.connect(self._side_chosen)
        self.run = button("Reduce", "Register the fragments onto the mirrored other side", name="run_reduce")
        self.run.clicked.connect(controller.run_reduction)
        actions["reduce"].triggered.connect(controller.run_reduction)
        bl.addWidget(self.fragments_label)
        bl.addWidget(row(QLabel("Fractured side"), self.side, stretch=True))
        bl.addWidget(self.run)
        bl.addWidget(self.open_button)
        lay.addWidget(box)

        box, bl = group("Result")
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setObjectName("reduce_table")
        self.table.setHorizontalHeaderLabels(COLUMNS)
        for j, tip in enumerate(COLUMN_TIPS):
            header = self.table.horizontalHeaderItem(j)
            if header is not None:
                header.setToolTip(tip)
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QTableWidget.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QTableWidget.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setMaximumHeight(150)
        self.table.itemSelectionChanged.connect(self._row_chosen)
        bl.addWidget(self.table)
        self.shown = QButtonGroup(self)
        radios = []
        for key, text in (("before", "Before"), ("after", "After"), ("both", "Both")):
            r = QRadioButton(text)
            r.setObjectName(f"reduce_show_{key}")
            r.setProperty("key", key)
            self.shown.addButton(r)
            radios.append(r)
        radios[2].setChecked(True)
        self.shown.buttonToggled.connect(self._shown_toggled)
        self.colour = QComboBox()
        self.colour.setObjectName("reduce_colour")
        self.colour.addItem("by fragment", "fragments")
        self.colour.addItem("distance to the template", "deviation")
        self.colour.currentIndexChanged.connect(lambda _i: self._display_changed())
        bl.addWidget(row(QLabel("Show"), *radios, stretch=True))
        bl.addWidget(row(QLabel("Colour"), self.colour, stretch=True))
        lay.addWidget(box)

        box, bl = group("Nudge the chosen fragment", "Shift or turn it by hand; the table follows")
        self.axis = QComboBox()
        self.axis.setObjectName("nudge_axis")
        for i, name in enumerate(AXES):
            self.axis.addItem(name, i)
        self.nudges = []
        for text, mm, deg in (
            (f"−{NUDGE_MM:g} mm", -NUDGE_MM, 0.0),
            (f"+{NUDGE_MM:g} mm", NUDGE_MM, 0.0),
            (f"−{NUDGE_DEG:g}°", 0.0, -NUDGE_DEG),
            (f"+{NUDGE_DEG:g}°", 0.0, NUDGE_DEG),
        ):
            b = button(text, "along the axis" if mm else "about the axis, through the fragment's centre")
            b.setObjectName(f"nudge_{'mm' if mm else 'deg'}_{'minus' if (mm or deg) < 0 else 'plus'}")
            b.clicked.connect(lambda _=False, mm=mm, deg=deg: self._nudge(mm, deg))
            self.nudges.append(b)
        self.reset = button("Reset", "Back to the computed motion of this fragment", name="nudge_reset")
        self.reset.clicked.connect(lambda: self.c.reset_nudge(self.session().selected))
        self.undo = button("Undo", "Undo the last nudge or reset", name="nudge_undo")
        self.undo.clicked.connect(controller.undo_nudge)
        bl.addWidget(row(QLabel("Axis"), self.axis, stretch=True))
        bl.addWidget(row(*self.nudges))
        bl.addWidget(row(self.reset, self.undo))
        lay.addWidget(box)

        box, bl = group("Printable model")
        self.mode = QComboBox()
        self.mode.setObjectName("reduce_mode")
        self.mode.addItem("joined where they meet", "joined")
        self.mode.addItem("apart by the clearance", "apart")
        self.mode.currentIndexChanged.connect(lambda _i: self._model_settings())
        self.clearance = QDoubleSpinBox()
        self.clearance.setObjectName("reduce_clearance")
        self.clearance.setRange(SLICER_FUSES_BELOW_MM, MAX_CLEARANCE_MM)
        self.clearance.setSingleStep(0.1)
        self.clearance.setDecimals(2)
        self.clearance.setSuffix(" mm")
        self.clearance.setToolTip(
            "Gap between the bodies (the Filter step's default; CuraEngine fuses below 0.05)"
        )
        self.clearance.setValue(self.session().clearance_mm)
        self.clearance.valueChanged.connect(lambda _v: self._model_settings())
        self.make = button(
            "Make the reduced model",
            "The fragments in their reduced positions through the surface filter, and the mirror template",
            name="make_reduced",
        )
        self.make.clicked.connect(self.make_models)
        actions["reduced_model"].triggered.connect(self.make_models)
        self.model_label = QLabel("")
        self.model_label.setWordWrap(True)
        self.model_label.setObjectName("reduced_model_label")
        self.print_reduced = button(
            "Print it", "The Print step estimates and slices the reduced model", name="print_reduced"
        )
        self.print_reduced.clicked.connect(lambda: self._print("reduced"))
        self.print_mirror = button(
            "Print the mirror template",
            "The Print step estimates and slices the mirror template",
            name="print_mirror",
        )
        self.print_mirror.clicked.connect(lambda: self._print("mirror"))
        self.export = button(
            "Export...", "Write the reduced model and the mirror template (STL, 3MF)", name="export_reduced"
        )
        self.export.clicked.connect(self.export_dialog)
        bl.addWidget(row(QLabel("Fragments"), self.mode, stretch=True))
        bl.addWidget(row(QLabel("Clearance"), self.clearance, stretch=True))
        bl.addWidget(self.make)
        bl.addWidget(self.model_label)
        bl.addWidget(row(self.print_reduced, self.print_mirror))
        bl.addWidget(self.export)
        lay.addWidget(box)
        lay.addStretch(1)
        controller.reductionChanged.connect(self.refresh)
        controller.volumeChanged.connect(self.refresh)
        controller.fragmentsChanged.connect(self.refresh)
        controller.modelsChanged.connect(self.refresh)
        self.refresh()

    # --- intents -----------------------------------------------------------------------------------
    def open_dialog(self) -> None:
        """Choose a fragment label file."""
        path, _ = QFileDialog.getOpenFileName(self, "Open the fragment labels", "", FRAGMENT_FILTER)
        if path:
            self.c.open_fragments(path)

    def _model_settings(self) -> None:
        s = self.session()
        s.mode = self.mode.currentData()
        s.clearance_mm = float(self.clearance.value())
        self.clearance.setEnabled(s.mode == "apart")

    def make_models(self) -> None:
        """Make the reduced model and the mirror template (kept in the case)."""
        self._model_settings()
        self.c.make_reduced_model()

    def _print(self, name: str) -> None:
        self.c.set_print_model(name)
        self.c.status.emit(f"The Print step now takes {PRINTABLE[name]}: Next: Print")

    def export_dialog(self) -> None:
        """Choose where the reduced model goes; the mirror template is written beside it."""
        path, _ = QFileDialog.getSaveFileName(self, "Export the reduced model", "reduced.stl", MODEL_FILTER)
        if path:
            self.export_models(path)

    def export_models(self, path: str) -> None:
        """Write the reduced model to `path` and the mirror template beside it (`NAME_mirror.stl`)."""
        p = Path(path)
        self.c.export_model("reduced", p)
        self.c.export_model("mirror", p.with_name(f"{p.stem}_mirror{p.suffix}"))

    def _side_chosen(self) -> None:
        self.session().side = self.side.currentData()
        self.session().side_chosen = True

    def _row_chosen(self) -> None:
        rows = self.table.selectionModel().selectedRows()
        if rows:
            item = self.table.item(rows[0].row(), 0)
            if item is not None:
                self.session().selected = int(item.data(Qt.ItemDataRole.UserRole))
            self._enable()

    def _nudge(self, mm: float, deg: float) -> None:
        label = self.session().selected
        if label is not None and self.session().result is not None:
            self.c.nudge_fragment(label, int(self.axis.currentData()), mm, deg)

    def _shown_toggled(self, _button: QAbstractButton, on: bool) -> None:
        if on:
            self._display_changed()

    def _display_changed(self) -> None:
        s = self.session()
        checked = self.shown.checkedButton()
        if checked is not None:
            s.shown = checked.property("key")
        s.colour = self.colour.currentData()
        self.show_scene()

    # --- the session's state on screen ---------------------------------------------------------------
    def refresh(self) -> None:
        """Mirror the session: fragments, side, table, buttons; the 3D scene when the step is open."""
        s = self.session()
        ws = self.c.ws
        self.fragments_label.setText(s.summary(ws.fragments.fragments))
        self.model_label.setText(model_text(s.last_model) if "reduced" in ws.models else "")
        self.mode.blockSignals(True)
        self.mode.setCurrentIndex(max(0, self.mode.findData(s.mode)))
        self.mode.blockSignals(False)
        self.clearance.blockSignals(True)
        self.clearance.setValue(s.clearance_mm)
        self.clearance.setEnabled(s.mode == "apart")
        self.clearance.blockSignals(False)
        self.side.blockSignals(True)
        self.side.setCurrentIndex(max(0, self.side.findData(reduce_work.fractured_side(ws))))
        self.side.blockSignals(False)
        rows = s.rows()
        self.table.blockSignals(True)
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            cells = (
                f"{r.name}{' (nudged)' if r.nudged else ''}",
                f"{r.translation_mm:.1f}",
                f"{r.rotation_deg:.1f}",
                f"{r.residual_before_mm:.2f} → {r.residual_mm:.2f}",
            )
            for j, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setData(Qt.ItemDataRole.UserRole, r.label)
                self.table.setItem(i, j, item)
            if r.label == s.selected:
                self.table.selectRow(i)
        self.table.resizeColumnsToContents()
        self.table.blockSignals(False)
        if s.result is None:
            self._framed = False
        self._enable()
        if self.isVisible():
            self.show_scene()

    def _enable(self) -> None:
        s = self.session()
        ws = self.c.ws
        fs = ws.fragments.fragments
        done = s.result is not None
        self.run.setEnabled(fs is not None)
        for w in (*self.nudges, self.reset, self.axis):
            w.setEnabled(done and s.selected is not None)
        self.undo.setEnabled(s.can_undo)
        self.make.setEnabled(done and not s.stale(fs))
        for b, name in ((self.print_reduced, "reduced"), (self.print_mirror, "mirror")):
            b.setEnabled(name in ws.models)
        self.export.setEnabled("reduced" in ws.models and "mirror" in ws.models)

    def show_scene(self) -> None:
        """Before/after (or both) in 3D over the mirror template."""
        s = self.session()
        if s.result is None:
            self.view3d.show_case()
            return
        before, after = s.meshes(reduced=False), s.meshes(reduced=True)
        solid, ghosts = {"before": (before, []), "after": (after, []), "both": (after, before)}[s.shown]
        side = 1.0 if s.side == "left" else -1.0
        frame = None if self._framed else (side, -0.35, 0.15)
        self._framed = True
        self.view3d.show_reduction(
            s.result.reduction.template_mesh(), solid, ghosts, s.colour == "deviation", frame
        )

    def showEvent(self, event) -> None:  # the step opens: its scene
        super().showEvent(event)
        self.show_scene()


def model_text(m: dict | None) -> str:
    """What the last reduced model is: mode, bodies, the smallest gap."""
    if m is None:
        return "The reduced model and the mirror template are in the case."
    bodies = f"{m['bodies']} bod{'y' if m['bodies'] == 1 else 'ies'}"
    gap = f", at least {m['min_gap_mm']:.2f} mm apart" if m.get("min_gap_mm") is not None else ""
    ok = "printable" if m.get("printable") else "check it: not every body passed the checks"
    return f"Made: {m['mode']}, {bodies}{gap}; {ok}."
