"""Step 8, Validate: compare the CT (or a surface scan) of the printed model with the planned shell.

Load the printed model (a CT is thresholded with the PLA band and filtered with this case's
parameters, as the paper did; a surface scan is used as it is), then either place landmark pairs
by clicking on the two models side by side (`ui.views.validate_view`) and "Register with
landmarks" (optionally refined by ICP), or "Align automatically" (principal axes, then ICP). The
result: the paper's Table 2 numbers, pass/fail against a tolerance, the histogram, per-pair
landmark residuals, the planned shell coloured by distance (with a colour bar) and the registered
models overlaid, and the HTML report. Landmarks import from and export to JSON, Slicer .fcsv and
.mrk.json. The work and its state are the workspace's (`workspace.validation_session`: the jobs
it plans run in a child process with progress and cancel, it records the step in the case); this
tab collects its widgets' values, starts the jobs and shows the outcome.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QUrl, Signal
from PySide6.QtGui import QBrush, QColor, QDesktopServices, QKeySequence, QShortcut
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QDoubleSpinBox,
    QFileDialog,
    QGridLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.base.errors import AcetaDeskError
from acetadesk.ui.widgets import button, group, note, row
from acetadesk.workspace.validation_session import summary_lines

LANDMARK_FILTER = "Landmarks (*.json *.mrk.json *.fcsv);;All files (*)"
EXPORT_FILTER = "Slicer markups (*.mrk.json);;Slicer fiducials (*.fcsv);;JSON points (*.json)"
COLUMNS = ("#", "Planned shell (mm)", "Printed model (mm)", "Residual")


def _xyz(p) -> str:
    return "" if p is None else ", ".join(f"{v:.1f}" for v in p)


class ValidatePanel(QWidget):
    """Measure how far the print is from the plan (its state: the workspace's `ValidationState`)."""

    failed = Signal(str, str, str)  # title, message, details
    status = Signal(str)

    def __init__(self, controller, show_validation, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        from acetadesk.ui.views.validate_view import ValidateViews

        self.c = controller
        self.show_validation = show_validation  # the main 3D view's distance colouring
        self.setObjectName("panel_validate")
        self.views = ValidateViews()  # the window shows it in the centre during this step
        self._planned_shown: int | None = None
        self._running = False
        self._restored_case: str | None = None  # the case whose saved landmarks are shown
        self._autosaved_revision = 0

        lay = QVBoxLayout(self)
        box, bl = group(
            "Printed model",
            "Its CT (DICOM folder or volume file: PLA -900..-200 HU, re-filtered "
            "with this case's parameters) or a surface scan (STL, PLY, OBJ)",
        )
        self.path = QLineEdit()
        self.path.setObjectName("validate_path")
        self.path.setPlaceholderText("CT folder, volume file or surface scan of the print")
        pick_file = button("File...", "Choose a volume file or a surface scan")
        pick_dir = button("Folder...", "Choose a DICOM folder")
        pick_file.clicked.connect(self._pick_file)
        pick_dir.clicked.connect(self._pick_dir)
        self.load = button(
            "Load",
            "Show the printed model beside the plan to place landmarks (a CT is segmented "
            "and filtered first)",
            name="button_validate_load",
        )
        self.load.clicked.connect(self.load_printed)
        bl.addWidget(self.path)
        bl.addWidget(row(pick_file, pick_dir, self.load, stretch=True))
        self.printed_info = QLabel("Not loaded.")
        self.printed_info.setObjectName("validate_printed_info")
        self.printed_info.setWordWrap(True)
        bl.addWidget(self.printed_info)
        self.tolerance = QDoubleSpinBox(decimals=2, minimum=0.05, maximum=10, value=1.0, suffix=" mm")
        self.tolerance.setToolTip("The print passes when enough of the surface lies within this distance")
        bl.addWidget(row(QLabel("Tolerance"), self.tolerance, stretch=True))
        lay.addWidget(box)

        box, bl = group("Landmarks", "Pairs of points, one on each model (the paper used 10)")
        bl.addWidget(
            note(
                "Click a point on the planned shell, then the same point on the print (views on "
                "the left); pair N has one colour on both. Drag to move, Del to delete."
            )
        )
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setObjectName("validate_landmarks")
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectItems)
        head = self.table.horizontalHeader()
        head.setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        head.setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        head.setSectionResizeMode(3, QHeaderView.ResizeMode.ResizeToContents)
        self.table.setMinimumHeight(200)
        self.table.setMaximumHeight(260)
        self.table.cellClicked.connect(self._table_clicked)
        sc = QShortcut(QKeySequence(QKeySequence.StandardKey.Delete), self.table)
        sc.setContext(Qt.ShortcutContext.WidgetShortcut)
        sc.activated.connect(self.delete_selected)
        bl.addWidget(self.table)
        self.counts = QLabel("")
        self.counts.setObjectName("validate_landmark_counts")
        bl.addWidget(self.counts)
        self.delete = button("Delete", "Delete the selected landmark (Del)", name="button_landmark_delete")
        self.delete.clicked.connect(self.delete_selected)
        self.delete_pair = button("Delete pair", "Delete both points of the selected pair")
        self.delete_pair.clicked.connect(self._delete_pair)
        self.clear = button("Clear all", "Delete every landmark")
        self.clear.clicked.connect(self._clear_all)
        bl.addWidget(row(self.delete, self.delete_pair, self.clear, stretch=True))
        files = QWidget()
        grid = QGridLayout(files)
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setHorizontalSpacing(4)
        self.file_buttons: dict[tuple[str, str], object] = {}
        for r, (side, title) in enumerate((("planned", "Planned shell"), ("printed", "Printed model"))):
            grid.addWidget(QLabel(title), r, 0)
            for col, (what, tip) in enumerate(
                (
                    ("Import...", "Read this model's landmarks: JSON, Slicer .fcsv or .mrk.json"),
                    ("Export...", "Write this model's landmarks: Slicer .mrk.json, .fcsv or JSON"),
                )
            ):
                b = button(what, tip, name=f"button_landmarks_{what[:6].lower()}_{side}")
                b.clicked.connect(
                    (lambda _=False, s=side: self._import(s))
                    if col == 0
                    else (lambda _=False, s=side: self._export(s))
                )
                grid.addWidget(b, r, col + 1)
                self.file_buttons[(side, what[:6].lower())] = b
        grid.setColumnStretch(3, 1)
        bl.addWidget(files)
        lay.addWidget(box)

        box, bl = group("Register and measure")
        self.refine = QCheckBox("Refine with ICP")
        self.refine.setObjectName("validate_refine")
        self.refine.setChecked(True)
        self.refine.setToolTip(
            "After the landmark transform, fit the surfaces (robust to a leftover support and to "
            "parts missing from the print). Off: the landmark transform alone, as in the paper."
        )
        bl.addWidget(self.refine)
        self.register = button(
            "Register with landmarks",
            "Rigid landmark transform from the pairs (3 or more), then the distances",
            name="button_validate_landmarks",
        )
        self.register.clicked.connect(self.register_with_landmarks)
        self.run = button(
            "Align automatically",
            "Principal axes and ICP, no landmarks needed, then the distance of every planned "
            "vertex to the print",
            name="button_validate",
        )
        self.run.clicked.connect(self._run)
        bl.addWidget(row(self.register, self.run, stretch=True))
        lay.addWidget(box)

        box, bl = group("Result")
        self.verdict = QLabel("Not validated yet.")
        self.verdict.setObjectName("validate_verdict")
        self.verdict.setWordWrap(True)
        bl.addWidget(self.verdict)
        self.numbers = QLabel("")
        self.numbers.setObjectName("validate_numbers")
        self.numbers.setWordWrap(True)
        bl.addWidget(self.numbers)
        self.hist = pg.PlotWidget(background="w")
        self.hist.setMinimumHeight(130)
        self.hist.setMaximumHeight(170)
        self.hist.getAxis("bottom").setLabel("distance (mm)")
        for axis in ("left", "bottom"):
            self.hist.getAxis(axis).enableAutoSIPrefix(False)
        self.hist.setMouseEnabled(False, False)
        bl.addWidget(self.hist)
        self.open_report = button("Open the report", "The HTML report with the Table 2 row and pictures")
        self.open_report.setEnabled(False)
        self.open_report.clicked.connect(self._open_report)
        self.save_report = button(
            "Save the report...",
            "Copy the report folder (HTML, CSV, JSON, pictures, coloured shell) into a folder you choose",
        )
        self.save_report.setEnabled(False)
        self.save_report.clicked.connect(self._save_report)
        bl.addWidget(row(self.open_report, self.save_report, stretch=True))
        lay.addWidget(box)
        lay.addStretch(1)

        v = self.views
        v.picked.connect(self.place_landmark)
        v.grabbed.connect(self.select_landmark)
        v.dragged.connect(self.move_landmark)
        v.deleteRequested.connect(self.delete_selected)
        controller.modelsChanged.connect(self._models_changed)
        self.path.textChanged.connect(self._settings_edited)
        self.tolerance.valueChanged.connect(self._settings_edited)
        self.refine.toggled.connect(self._settings_edited)
        controller.caseChanged.connect(self._restore_from_case)
        self._refresh_landmarks()

    # --- saved with the case: the workspace's ValidationState, which these widgets mirror ------------
    @property
    def state(self):
        """The Validate step's state (`acetadesk.workspace.ValidationState`, saved with the case)."""
        return self.c.validation

    @property
    def session(self):
        """This sitting's work (`acetadesk.workspace.validation_session.ValidationSession`)."""
        return self.c.ws.validating

    @property
    def landmarks(self):
        """The landmark pairs being placed."""
        return self.state.landmarks

    @property
    def result(self) -> dict | None:
        """The last validation's result (shown in this tab)."""
        return self.session.result

    @property
    def printed_surface(self) -> dict | None:
        """The printed model as loaded (what `load_printed_surface` returned), or None."""
        return self.session.printed_surface

    @property
    def printed_path(self) -> str | None:
        """The path the loaded printed model came from."""
        return self.session.printed_path

    def _settings_edited(self, *_args) -> None:
        st = self.state
        st.printed_path = self.path.text().strip() or None
        st.tolerance_mm = float(self.tolerance.value())
        st.refine = self.refine.isChecked()

    def _restore_from_case(self) -> None:
        """On opening a case: its landmarks, printed model and settings, as they were left."""
        case = self.c.case
        if case is None or case.case_id == self._restored_case:
            return
        self._restored_case = case.case_id
        st = self.state
        self._autosaved_revision = st.landmarks.revision
        path = st.printed_path or ""
        for widget in (self.path, self.tolerance, self.refine):
            widget.blockSignals(True)
        self.path.setText(path)
        self.tolerance.setValue(float(st.tolerance_mm))
        self.refine.setChecked(bool(st.refine))
        for widget in (self.path, self.tolerance, self.refine):
            widget.blockSignals(False)
        last = st.last_result
        if last:
            ok = bool(last.get("passed"))
            self.verdict.setText(
                f"Last result (saved with the case): {'PASS' if ok else 'FAIL'}: {last.get('verdict', '')}"
            )
            self.verdict.setStyleSheet(f"font-weight: bold; color: {'#1a7f37' if ok else '#c00'};")
        else:
            self.verdict.setText("Not validated yet.")
            self.verdict.setStyleSheet("")
        self.views.clear_result()
        self._refresh_landmarks()

    # --- the models -------------------------------------------------------------------------------
    def showEvent(self, e) -> None:
        super().showEvent(e)
        self._show_planned()
        # a reopened case: show its printed model again, so that its saved landmarks sit on it
        if (
            self.printed_path
            and self.printed_surface is None
            and not self._running
            and Path(self.printed_path).exists()
        ):
            self.load_printed()

    def _models_changed(self) -> None:
        if self.isVisible():
            self._show_planned()

    def _show_planned(self) -> None:
        shell = self.c.models.get("shell")
        shown = self.c.models.get("display", shell)
        if shown is None or id(shown) == self._planned_shown:
            return
        self._planned_shown = id(shown)
        self.views.set_model("planned", shown)
        self._set_stale()

    def _pick_file(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self,
            "Printed model",
            "",
            "Scans and CTs (*.stl *.ply *.obj *.vtp *.nii *.nii.gz *.nrrd *.mha);;All files (*)",
        )
        if path:
            self.path.setText(path)

    def _pick_dir(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "DICOM folder of the printed model's CT")
        if path:
            self.path.setText(path)

    def _set_busy(self, busy: bool) -> None:
        self._running = busy
        for b in (self.load, self.register, self.run):
            b.setEnabled(not busy)

    def load_printed(self) -> None:
        """Load the printed model (off the UI thread) and show it beside the plan for picking."""
        if self._running:
            return
        c = self.c
        try:
            load = self.session.plan_load(self.path.text(), c.host.scratch, c.filter_parameters.as_dict())
        except AcetaDeskError as exc:
            self.failed.emit("Load the printed model", str(exc), "")
            return
        self._set_busy(True)
        c.run_job(
            "Loading the printed model",
            load.run,
            lambda r: self._loaded(load.printed, r),
            on_fail=lambda: self._set_busy(False),
        )

    def _loaded(self, printed: str, result: tuple) -> None:
        self._set_busy(False)
        self._printed_loaded(printed, *result)

    def _printed_loaded(self, printed: str, info: dict, mesh) -> None:
        message = self.session.loaded(printed, info)
        if message:
            self.status.emit(message)
        kind = "CT, segmented and filtered" if info["source"] == "ct" else "surface scan"
        self.printed_info.setText(f"{info['name']}: {info['vertices']:,} vertices ({kind}).")
        self.views.clear_result()
        self.views.set_model("printed", mesh)
        self._refresh_landmarks()

    # --- landmarks ----------------------------------------------------------------------------------
    def place_landmark(self, side: str, point) -> int:
        """A click on a model's surface (the views' picker calls this): a new landmark, selected."""
        i = self.landmarks.add(side, point)
        self._refresh_landmarks()
        return i

    def select_landmark(self, side: str | None, index: int | None = None) -> None:
        """Select a landmark (a press on it in the views, or a click in the table)."""
        self.landmarks.select(side, index)
        self._refresh_landmarks()

    def move_landmark(self, side: str, index: int, point) -> None:
        """Move a landmark (dragged over its model's surface)."""
        self.landmarks.move(side, index, point)
        self.landmarks.select(side, index)
        self._refresh_landmarks()

    def delete_selected(self) -> None:
        """Delete the selected landmark (Del key, or the Delete button)."""
        if not self.landmarks.remove_selected():
            self.status.emit("Select a landmark first (click it in a view or in the table)")
        self._refresh_landmarks()

    def _delete_pair(self) -> None:
        sel = self.landmarks.selected
        if sel is None:
            r = self.table.currentRow()
            sel = (None, r) if r >= 0 else None
        if sel is not None:
            self.landmarks.remove_pair(sel[1])
        self._refresh_landmarks()

    def _clear_all(self) -> None:
        self.landmarks.clear()
        self._refresh_landmarks()

    def _table_clicked(self, r: int, col: int) -> None:
        side = {1: "planned", 2: "printed"}.get(col)
        if side is None or self.landmarks.point(side, r) is None:
            side = "planned" if self.landmarks.point("planned", r) is not None else "printed"
        self.select_landmark(side, r)

    def _import(self, side: str) -> None:
        path, _ = QFileDialog.getOpenFileName(self, f"Landmarks of the {side} model", "", LANDMARK_FILTER)
        if path:
            self.import_landmarks(side, path)

    def import_landmarks(self, side: str, path: str | Path) -> None:
        """Read one model's landmarks from a file (JSON, .fcsv, .mrk.json)."""
        try:
            n = self.landmarks.import_file(side, path)
        except AcetaDeskError as exc:
            self.failed.emit("Import landmarks", str(exc), "")
            return
        self.status.emit(f"{n} landmarks of the {side} model read from {Path(path).name}")
        self._refresh_landmarks()

    def _export(self, side: str) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, f"Landmarks of the {side} model", f"landmarks_{side}.mrk.json", EXPORT_FILTER
        )
        if path:
            self.export_landmarks(side, path)

    def export_landmarks(self, side: str, path: str | Path) -> None:
        """Write one model's landmarks; the name's ending chooses .mrk.json, .fcsv or JSON."""
        try:
            skipped = self.landmarks.export_file(side, path)
        except AcetaDeskError as exc:
            self.failed.emit("Export landmarks", str(exc), "")
            return
        text = f"Wrote the {side} model's landmarks to {Path(path).name}"
        if skipped:
            text += f" (pairs {', '.join(str(i + 1) for i in skipped)} have no point there)"
        self.status.emit(text)

    def _set_stale(self) -> None:
        self.views.clear_result()

    def _refresh_landmarks(self) -> None:
        """The table, the counts and the markers in the views, from the landmark set."""
        from acetadesk.validation.landmark_set import SIDES, pair_colour, pair_colour_hex

        ls = self.landmarks
        if ls.revision != self._autosaved_revision:  # the pairs are the user's work: keep them
            self._autosaved_revision = ls.revision
            self.c.schedule_autosave()
        res = self.session.current_residuals()
        self.table.setRowCount(len(ls))
        for r, pr in enumerate(ls.pairs):
            num = QTableWidgetItem(str(r + 1))
            num.setTextAlignment(Qt.AlignmentFlag.AlignCenter)
            num.setBackground(QBrush(QColor(pair_colour_hex(r))))
            num.setForeground(QBrush(QColor("white")))
            items = [
                num,
                QTableWidgetItem(_xyz(pr.planned) or "click on the plan"),
                QTableWidgetItem(_xyz(pr.printed) or "click on the print"),
            ]
            for k, side in ((1, "planned"), (2, "printed")):
                if pr.get(side) is None:
                    items[k].setForeground(QBrush(QColor("#999")))
            val = res[r] if res is not None and r < len(res) else None
            items.append(QTableWidgetItem("" if val is None else f"{val:.2f} mm"))
            for c, it in enumerate(items):
                self.table.setItem(r, c, it)
        if ls.selected is not None:
            side, i = ls.selected
            self.table.setCurrentCell(i, 1 + SIDES.index(side))
        else:
            self.table.clearSelection()
        n = ls.counts()
        text = f"{n['complete']} complete pair(s); {n['planned']} on the plan, {n['printed']} on the print"
        if self.session.residuals is not None and res is None:
            text += " · changed since the registration"
        self.counts.setText(text)
        self.delete.setEnabled(ls.selected is not None)
        self.views.show_landmarks(
            {s: [(i, p, pair_colour(i)) for i, p in ls.placed(s)] for s in SIDES}, ls.selected
        )

    # --- registration -------------------------------------------------------------------------------
    def register_with_landmarks(self) -> None:
        """Register with the landmark pairs (refined by ICP when ticked) and measure."""
        try:
            pairs = self.session.landmark_pairs(self.path.text())
        except AcetaDeskError as exc:
            self.failed.emit("Register with landmarks", str(exc), "")
            return
        self._run(pairs)

    def _run(self, pairs: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Register (landmark pairs, or automatically when None) and measure, off the UI thread."""
        c = self.c
        if pairs is not None and not isinstance(pairs, tuple):
            pairs = None  # called from a button's clicked(bool)
        if self._running:
            return
        try:
            planned = self.session.plan_validation(c.ws, self.path.text(), c.host.scratch, pairs)
        except AcetaDeskError as exc:
            self.failed.emit("Validate", str(exc), "")
            return

        def done(res: dict) -> None:
            self._set_busy(False)
            mesh = res.pop("distance_polydata")
            printed_mesh = res.pop("printed_polydata", None)
            if printed_mesh is not None:
                self._printed_loaded(planned.printed, res["surface"], printed_mesh)
            self.session.finished(c.ws, planned, res)
            c.schedule_autosave()
            self.show_result(res)
            clim = self.session.colour_range()
            self.views.show_result(mesh, clim, np.asarray(res["matrix"], dtype=float))
            self.show_validation(mesh, clim)
            self._refresh_landmarks()

        self._set_busy(True)
        c.run_job("Validation", planned.run, done, on_fail=lambda: self._set_busy(False))

    def show_result(self, res: dict) -> None:
        """Show the numbers, the verdict and the histogram."""
        s = res["summary"]
        ok = bool(s.get("passed"))
        self.verdict.setText(("PASS: " if ok else "FAIL: ") + str(s.get("verdict", "")))
        self.verdict.setStyleSheet(f"font-weight: bold; color: {'#1a7f37' if ok else '#c00'};")
        lines = summary_lines(res)
        self.numbers.setText("\n".join(lines))
        h = res["histogram"]
        self.hist.clear()
        edges = h["edges"]
        self.hist.addItem(
            pg.BarGraphItem(x0=edges[:-1], x1=edges[1:], height=h["counts"], brush=pg.mkBrush("#5b8bd6"))
        )
        self.open_report.setEnabled(True)
        self.save_report.setEnabled(True)

    def _open_report(self) -> None:
        if self.result:
            QDesktopServices.openUrl(QUrl.fromLocalFile(self.result["report"]))

    def _save_report(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Save the validation report into")
        if folder:
            self.save_report_to(folder)

    def save_report_to(self, folder: str | Path) -> Path | None:
        """Copy the report folder of the last validation into `folder`; returns the copy."""
        label = self.c.case.label if self.c.case is not None else "case"
        try:
            dest = self.session.save_report(folder, label)
        except AcetaDeskError as exc:
            self.failed.emit("Save the report", str(exc), "")
            return None
        if dest is not None:
            self.status.emit(f"Report saved in {dest}")
        return dest

    def close_plotter(self) -> None:
        """Close the views' plotter (the window closes)."""
        self.views.close_plotter()
