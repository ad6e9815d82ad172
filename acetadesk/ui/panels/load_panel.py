"""Step 1, Load: open a DICOM folder, a volume file or a case; choose a series; the sample case.

The patient's name, ID and dates are shown here, on screen only: they are never logged, and a
saved case keeps them only when the user asks.
"""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QFormLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QListWidget,
    QTableWidget,
    QTableWidgetItem,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from acetadesk.ui.widgets import button, group, note


class LoadPanel(QWidget):
    """Where a case starts."""

    recentChosen = Signal(str)

    def __init__(self, controller, actions: dict, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.setObjectName("panel_load")
        lay = QVBoxLayout(self)

        box, bl = group("Open")
        for key in ("open_folder", "open_pacs", "open_file", "open_case", "open_sample"):
            tb = QToolButton()
            tb.setDefaultAction(actions[key])
            tb.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            tb.setSizePolicy(tb.sizePolicy().horizontalPolicy().Expanding, tb.sizePolicy().verticalPolicy())
            tb.setObjectName(f"button_{key}")
            bl.addWidget(tb)
        bl.addWidget(note("Or drop a DICOM folder, a NIfTI/NRRD file or a case folder on the window."))
        lay.addWidget(box)

        box, bl = group("Series in the folder", "Every series found; only CT volumes can be loaded")
        self.series = QTableWidget(0, 5)
        self.series.setObjectName("series_table")
        # what decides the choice first (usable or why not), the free-text description last, stretched
        self.series.setHorizontalHeaderLabels(["Modality", "State", "Images", "Spacing (mm)", "Description"])
        header = self.series.horizontalHeader()
        for col in range(4):
            header.setSectionResizeMode(col, QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(4, QHeaderView.ResizeMode.Stretch)
        self.series.verticalHeader().setVisible(False)
        self.series.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.series.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.series.setMaximumHeight(150)
        self.series.doubleClicked.connect(self._load_selected)
        bl.addWidget(self.series)
        self.load_series = button(
            "Load the selected series", "Load the series chosen in the list", name="button_load_series"
        )
        self.load_series.clicked.connect(self._load_selected)
        bl.addWidget(self.load_series)
        lay.addWidget(box)

        box, bl = group(
            "Patient (on screen only)",
            "From the DICOM header. Never logged; a saved case is de-identified unless "
            "you ask to keep these.",
        )
        form = QFormLayout()
        self.patient = {k: QLabel("–") for k in ("name", "patient_id", "birth_date", "study_date")}
        for key, title in (
            ("name", "Name"),
            ("patient_id", "ID"),
            ("birth_date", "Born"),
            ("study_date", "Study date"),
        ):
            self.patient[key].setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
            form.addRow(title, self.patient[key])
        bl.addLayout(form)
        self.ct_info = QLabel("No CT loaded")
        self.ct_info.setWordWrap(True)
        bl.addWidget(self.ct_info)
        self.coarse = QLabel("")  # said when the CT is coarser than the paper's 1.25 mm
        self.coarse.setObjectName("ct_coarse_note")
        self.coarse.setWordWrap(True)
        self.coarse.setStyleSheet("color: #b9770e;")
        self.coarse.setVisible(False)
        bl.addWidget(self.coarse)
        lay.addWidget(box)

        box, bl = group("Case", "The label names the case in files and the print room (no names)")
        self.label = QLineEdit()
        self.label.setObjectName("case_label")
        self.label.setPlaceholderText("Case label (no patient name)")
        self.label.setToolTip("A de-identified label, e.g. 'Case 2026-12-14 0715' or a study number")
        self.label.editingFinished.connect(self._label_edited)
        bl.addWidget(self.label)
        lay.addWidget(box)

        box, bl = group("Recent")
        self.recent = QListWidget()
        self.recent.setObjectName("recent_list")
        self.recent.setMaximumHeight(120)
        self.recent.itemActivated.connect(
            lambda it: self.recentChosen.emit(it.data(Qt.ItemDataRole.UserRole))
        )
        bl.addWidget(self.recent)
        lay.addWidget(box)
        lay.addStretch(1)

        self._series_info: list = []
        self._folder = None
        controller.seriesListed.connect(self.show_series)
        controller.volumeChanged.connect(self.refresh)
        controller.caseChanged.connect(self.refresh)

    def set_recent(self, items: list[str]) -> None:
        """The recent cases and CTs, newest first."""
        from pathlib import Path

        from acetadesk.case import case_label_of

        self.recent.clear()
        for path in items:
            label = case_label_of(path)  # a case by its label, a CT by its file or folder name
            self.recent.addItem(label or f"{Path(path).name}  ({Path(path).parent.name})")
            it = self.recent.item(self.recent.count() - 1)
            it.setData(Qt.ItemDataRole.UserRole, path)
            it.setToolTip(path)

    def show_series(self, folder, series: list) -> None:
        """List the series found in a folder."""
        self._folder, self._series_info = folder, list(series)
        self.series.setRowCount(len(series))
        for r, s in enumerate(series):
            spacing = ""
            if s.pixel_spacing:
                step = f" x {s.slice_step:.2f}" if s.slice_step else ""
                spacing = f"{s.pixel_spacing[0]:.2f} x {s.pixel_spacing[1]:.2f}{step}"
            if s.is_ct_volume:
                state = "usable"
            elif s.is_volume:  # readable, but not in Hounsfield units: loaded only when chosen
                state = f"not used: {s.not_ct_reason}"
            else:
                state = f"refused: {s.reason}"
            description = s.description or "(no description)"
            summary = f"{s.modality or '?'}, {description}, {s.n_images} images, {spacing or '?'} mm: {state}"
            for col, text in enumerate((s.modality or "?", state, str(s.n_images), spacing, description)):
                item = QTableWidgetItem(text)
                item.setToolTip(summary)
                self.series.setItem(r, col, item)
        usable = [i for i, s in enumerate(series) if s.is_ct_volume]
        if usable:
            self.series.selectRow(usable[0])

    def _load_selected(self, *_args) -> None:
        rows = self.series.selectionModel().selectedRows()
        if not rows or self._folder is None:
            return
        info = self._series_info[rows[0].row()]
        self.c.load_ct(self._folder, info.uid or str(rows[0].row()))

    def _label_edited(self) -> None:
        if self.c.case is not None and self.label.text().strip():
            self.c.case.label = self.label.text().strip()
            self.c.schedule_autosave()

    def refresh(self) -> None:
        """Mirror the loaded CT and case."""
        vol = self.c.volume
        if vol is None:
            return
        p = vol.patient
        for key, lab in self.patient.items():
            lab.setText(getattr(p, key, "") or "–")
        i, j, k = vol.shape_ijk
        sx, sy, sz = vol.spacing
        source = self.c.ct_path.name if self.c.ct_path is not None else ""  # on screen only
        if len(source) > 40:  # a retrieved series' folder is its UID: one long word the label cannot wrap
            source = "…" + source[-24:]
        self.ct_info.setText(
            (f"{source}: " if source else "")
            + f"{i} x {j} x {k} voxels, {sx:.2f} x {sy:.2f} x {sz:.2f} mm"
            + (f"\n{len(vol.warnings)} warning(s): " + "; ".join(vol.warnings) if vol.warnings else "")
        )
        from acetadesk.surface.segmented import describe_coarse

        coarse = describe_coarse(vol.spacing)
        self.coarse.setText(coarse or "")
        self.coarse.setVisible(coarse is not None)
        if self.c.case is not None and not self.label.hasFocus():
            self.label.setText(self.c.case.label)
