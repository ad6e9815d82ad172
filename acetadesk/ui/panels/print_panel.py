"""Step 6, Print: estimates side by side (table and bar chart), the bed, slicing, USB or SD card.

The finish time is shown as a clock time against the surgeon's target (the next morning's
surgery), which persists in the settings.
"""

from __future__ import annotations

from datetime import datetime

import pyqtgraph as pg
from PySide6.QtCore import QDateTime
from PySide6.QtWidgets import (
    QComboBox,
    QDateTimeEdit,
    QFileDialog,
    QHeaderView,
    QLabel,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.ui.status_label import StatusLabel
from acetadesk.ui.widgets import button, group, note, row
from acetadesk.workspace.state import PRINTABLE

ROWS = ("Print time", "Filament", "Weight", "Material cost", "Layers")
COLUMNS = ("shell", "segmentation", "laid_apart")
"""The estimates side by side; a shell made from fragments is the bodies printed in place, and
laid apart on the bed in the last column (hidden for a single shell)."""


def _duration(seconds: float) -> str:
    from acetadesk.printing.slicing.estimate import format_duration

    return format_duration(seconds)


def first_column_heading(chosen: str, fragmented: bool) -> str:
    """The estimate table's first column: the model the Print step takes ("Reduced model", ...)."""
    if chosen != "shell":
        return PRINTABLE[chosen].removeprefix("the ").capitalize()
    return "Shell (in place)" if fragmented else "Shell"


class PrintPanel(QWidget):
    """From shell to G-code to the printer."""

    def __init__(self, printing, show_bed, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.p = printing
        self.show_bed = show_bed
        self.setObjectName("panel_print")
        lay = QVBoxLayout(self)

        box, bl = group("Estimate", "CuraEngine with the printer profile (paper: UM2+, 0.2 mm, 100% infill)")
        self.model = QComboBox()  # the shell, or the Reduce step's reduced model / mirror template
        self.model.setObjectName("print_model")
        self.model.activated.connect(lambda _i: printing.session.set_print_model(self.model.currentData()))
        self.model_row = row(QLabel("Model"), self.model, stretch=True)
        bl.addWidget(self.model_row)
        self.estimate = button(
            "Estimate shell and segmentation", "Slice both to compare (Ctrl+E)", name="button_estimate"
        )
        self.estimate.clicked.connect(printing.estimate)
        bl.addWidget(self.estimate)
        self.table = QTableWidget(len(ROWS), len(COLUMNS))
        self.table.setObjectName("estimate_table")
        self.table.setHorizontalHeaderLabels(["Shell", "Unfiltered", "Fragments laid apart"])
        self.table.setVerticalHeaderLabels(list(ROWS))
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.table.setMaximumHeight(170)
        bl.addWidget(self.table)
        # Status lines keep their height whatever they say: the buttons below never move under the mouse.
        self.reduction = StatusLabel(2, "reduction_label")
        self.reduction.setStyleSheet("font-weight: bold;")
        bl.addWidget(self.reduction)
        self.estimate_note = StatusLabel(2, "estimate_note")  # the copy estimated, other poses tried
        bl.addWidget(self.estimate_note)
        self._pose_fraction = -1.0
        self.chart = pg.PlotWidget(background="w")
        self.chart.setObjectName("estimate_chart")
        self.chart.setMaximumHeight(150)
        self.chart.setMinimumHeight(120)
        self.chart.setMouseEnabled(False, False)
        self.chart.hideButtons()
        self.chart.getAxis("left").setLabel("hours")
        self.chart.getAxis("left").enableAutoSIPrefix(False)
        self.chart.getAxis("bottom").setTicks([[(0, "Shell"), (1, "Unfiltered")]])
        bl.addWidget(self.chart)
        lay.addWidget(box)

        box, bl = group("On the bed", "Placement chosen by the estimate (least print time)")
        self.bed = button(
            "Show on the bed", "Show the shell on the printer's bed in the 3D view", name="button_show_bed"
        )
        self.bed.clicked.connect(self.refresh_bed)
        bl.addWidget(self.bed)
        self.fit = StatusLabel(2, "fit_label")
        self.fit.setText("Estimate first to place the model.")
        bl.addWidget(self.fit)
        lay.addWidget(box)

        box, bl = group("Slice and print")
        self.flavor = QComboBox()
        self.flavor.addItem("USB (RepRap/Marlin G-code)", "marlin")
        self.flavor.addItem("SD card, printer's menu (UltiGCode)", "ultigcode")
        self.flavor.setToolTip(
            "Over USB the G-code must heat and prime itself (Marlin); the UM2's own "
            "menu prints UltiGCode with its material settings"
        )
        self.layout_choice = QComboBox()
        self.layout_choice.setObjectName("print_layout")
        self.layout_choice.addItem("Fragments in place (relative positions kept)", "in_place")
        self.layout_choice.addItem("Fragments laid apart on the bed (each on a flat side)", "laid_apart")
        self.layout_choice.setToolTip(
            "A shell made from fragments: slice the bodies where they are (they come off the bed as "
            "separate pieces) or laid apart on the bed, each on a flat side, 10 mm apart"
        )
        self.layout_choice.currentIndexChanged.connect(
            lambda _i: printing.set_layout(self.layout_choice.currentData())
        )
        bl.addWidget(self.layout_choice)
        self.slice = button("Slice", "Make the G-code of the shell", name="button_slice")
        self.slice.clicked.connect(lambda: printing.slice(self.flavor.currentData()))
        bl.addWidget(row(self.flavor, self.slice))
        self.target = QDateTimeEdit()
        self.target.setObjectName("target_time")
        self.target.setDisplayFormat("ddd dd.MM. HH:mm")
        self.target.setCalendarPopup(True)
        self.target.setToolTip("When the surgeon needs the model (the next morning's surgery)")
        self.target.setDateTime(QDateTime(printing.target_time))
        self.target.dateTimeChanged.connect(self._target_changed)
        bl.addWidget(row(QLabel("Needed by"), self.target))
        self.ready = StatusLabel(2, "ready_label")
        self.ready.setStyleSheet("font-size: 14px; font-weight: bold;")
        bl.addWidget(self.ready)

        self.port = QComboBox()
        self.port.setObjectName("port_combo")
        self.port.setEditable(True)
        self.port.setToolTip(
            "The printer's USB port, a pyserial URL (socket://host:port), or the simulated printer"
        )
        refresh = button("Ports", "List the serial ports again")
        refresh.clicked.connect(self.refresh_ports)
        self.connect_button = button(
            "Connect", "Open the port (the printer resets) and read its firmware", name="button_connect"
        )
        self.connect_button.clicked.connect(lambda: printing.connect_printer(self.port.currentText()))
        bl.addWidget(self.port)
        bl.addWidget(row(refresh, self.connect_button))
        self.send = button(
            "Send to printer", "Print over USB; the laptop must stay on and connected", name="button_send"
        )
        self.send.clicked.connect(printing.send_to_printer)
        self.sd = button(
            "Save to SD card...",
            "Write the G-code to a card for the printer's own menu",
            name="button_save_sd",
        )
        self.sd.clicked.connect(self._save_sd)
        bl.addWidget(row(self.send, self.sd))
        self.printer = StatusLabel(3, "printer_label")
        self.printer.setText("Printer: not connected")
        bl.addWidget(self.printer)
        bl.addWidget(
            note(
                "A 10-hour print over USB needs the laptop awake and plugged in all night; "
                "the SD card frees it."
            )
        )
        lay.addWidget(box)
        lay.addStretch(1)

        printing.estimatesChanged.connect(self.refresh)
        printing.placementChanged.connect(self.refresh)
        printing.slicedChanged.connect(self.refresh)
        printing.printerState.connect(self._printer_state)
        printing.busyChanged.connect(lambda _b: self.refresh())
        printing.comparisonProgress.connect(self._comparison_progress)
        printing.poseProgress.connect(self._pose_progress)
        printing.printerProgress.connect(lambda _p: self._ready_text())
        if printing.session is not None:
            printing.session.modelsChanged.connect(self.refresh)
            printing.session.busyChanged.connect(lambda _b: self.refresh())
        self.refresh_ports()
        self.refresh()

    def refresh_ports(self) -> None:
        """Fill the port chooser (keeps what the user typed)."""
        current = self.port.currentText()
        self.port.clear()
        try:
            for label, desc in self.p.ports():
                self.port.addItem(label)
                self.port.setItemData(self.port.count() - 1, desc, 3)  # tooltip role
        except Exception as exc:  # listing ports must never break the panel
            self.p.status.emit(f"Cannot list serial ports: {exc}")
        if current:
            self.port.setEditText(current)

    def refresh_bed(self) -> None:
        """Show the placed model on the bed in the 3D view (once the estimate has placed it)."""
        if self.p.placed_mesh is not None:
            pl = self.p.placement
            self.show_bed(self.p.placed_mesh, tuple(pl["build_mm"]), pl["fits"])

    def _save_sd(self) -> None:
        from acetadesk.printing.sdcard import removable_drives

        drives = removable_drives()
        start = str(drives[0]) if drives else ""
        folder = QFileDialog.getExistingDirectory(self, "Choose the SD card", start)
        if folder:
            self.p.save_to_card(folder)

    def _target_changed(self, dt: QDateTime) -> None:
        self.p.target_time = dt.toPython()
        self._ready_text()

    def _printer_state(self, state: str, message: str) -> None:
        self.printer.setText(f"Printer: {message or state}")
        self.refresh()

    def _ready_text(self) -> None:
        ready = self.p.expected_ready()
        if ready is None:
            self.ready.setText("")
            return
        target = self.p.target_time
        margin_h = (target - ready).total_seconds() / 3600.0
        when = f"{ready:%H:%M}" if ready.date() == datetime.now().date() else f"{ready:%a %H:%M}"
        started = "" if self.p.printing else " if started now"
        if margin_h >= 0:
            self.ready.setText(f"Ready at {when}{started}: {margin_h:.1f} h before {target:%H:%M}")
            self.ready.setStyleSheet("font-size: 14px; font-weight: bold; color: #1a7f37;")
        else:
            self.ready.setText(f"Ready at {when}{started}: {-margin_h:.1f} h AFTER the target {target:%H:%M}")
            self.ready.setStyleSheet("font-size: 14px; font-weight: bold; color: #c00;")

    def _comparison_progress(self, fraction: float) -> None:
        """The unfiltered estimate's own progress, in its column while it runs in the background."""
        if fraction < 0 or "segmentation" in self.p.estimates:
            self.refresh()
            return
        self.table.setItem(0, 1, QTableWidgetItem(f"estimating… {100 * fraction:.0f}%"))

    def _pose_progress(self, fraction: float) -> None:
        """The shell's other poses, tried in the background after its first estimate."""
        self._pose_fraction = fraction
        self._note_text()

    def _note_text(self) -> None:
        from acetadesk.printing.slicing.estimate_copy import copy_note

        parts = []
        note = copy_note(self.p.estimates.get("shell", {}).get("sliced_copy"))
        if note:
            parts.append(f"Shell {note}.")
        if self._pose_fraction >= 0:
            parts.append(f"Trying the shell's other poses… {100 * self._pose_fraction:.0f}%")
        self.estimate_note.setText(" ".join(parts))

    def refresh(self) -> None:
        """Mirror the printing state."""
        p = self.p
        busy = p.busy or (p.session is not None and p.session.working)
        has_shell = p.session is not None and "shell" in p.session.ws.print_meshes()
        chosen = "shell"
        if p.session is not None:
            ws = p.session.ws
            self.model.blockSignals(True)
            self.model.clear()
            for name in ws.printable_models():
                self.model.addItem(PRINTABLE[name].capitalize(), name)
            self.model.setCurrentIndex(max(0, self.model.findData(ws.print_model)))
            self.model.blockSignals(False)
            self.model_row.setVisible(self.model.count() > 1)
            chosen = ws.print_model if ws.print_model in ws.models else "shell"
            self.estimate.setText(
                "Estimate shell and segmentation" if chosen == "shell" else f"Estimate {PRINTABLE[chosen]}"
            )
        self.estimate.setEnabled(has_shell and not busy)
        self.slice.setEnabled(has_shell and not busy)
        room = p.room
        why_not = room.why_not_send(p.sliced)
        self.send.setEnabled(why_not is None)
        self.send.setToolTip(why_not or "Print over USB; the laptop must stay on and connected")
        self.sd.setEnabled(bool(p.sliced) and not busy)
        connect = "Connecting…" if room.connecting else "Reconnect" if room.connected else "Connect"
        self.connect_button.setText(connect)
        self.connect_button.setEnabled(not room.connecting and not room.job_active)
        from acetadesk.workspace.fragment_filter import bodies

        fragmented = p.session is not None and bool(bodies(p.session.ws))
        self.table.setColumnHidden(2, not fragmented or chosen != "shell")
        self.table.setColumnHidden(1, chosen != "shell")  # the unfiltered comparison is the shell's
        heading = first_column_heading(chosen, fragmented)
        header = self.table.horizontalHeaderItem(0)
        if header is not None:
            header.setText(heading)
        self.chart.getAxis("bottom").setTicks([[(0, heading), (1, "Unfiltered")]])
        self.layout_choice.setVisible(fragmented)
        self.layout_choice.blockSignals(True)
        self.layout_choice.setCurrentIndex(max(0, self.layout_choice.findData(p.layout)))
        self.layout_choice.blockSignals(False)
        for col, name in enumerate(COLUMNS):
            est = p.estimates.get(name)
            values = (
                ("–",) * len(ROWS)
                if est is None
                else (
                    _duration(est["print_time_s"]),
                    f"{est['filament_mm'] / 1000:.1f} m",
                    f"{est['filament_g']:.0f} g",
                    f"{est['cost']:.2f} {est['currency']}",
                    str(est.get("layer_count") or "–"),
                )
            )
            if est is None and name in p.refusals:
                values = ("does not fit",) + ("–",) * (len(ROWS) - 1)
            for r, text in enumerate(values):
                self.table.setItem(r, col, QTableWidgetItem(text))
        red = p.reduction_percent()
        self.reduction.setText(
            f"The shell prints {red:.0f}% faster than the unfiltered segmentation (paper: 65%)"
            if red is not None
            else ""
        )
        self.chart.clear()
        hours = [
            p.estimates[n]["print_time_s"] / 3600 if n in p.estimates else 0
            for n in ("shell", "segmentation")
        ]
        if any(hours):
            self.chart.addItem(
                pg.BarGraphItem(
                    x=[0, 1], height=hours, width=0.6, brushes=[pg.mkBrush("#d65c3d"), pg.mkBrush("#9aa5b1")]
                )
            )
            self.chart.setYRange(0, max(hours) * 1.15)
            self.chart.setXRange(-0.6, 1.6)
        pl = p.placement
        if pl is None:
            self.fit.setText("Estimate first to place the model.")
        elif pl["fits"]:
            sx, sy, sz = pl["size_mm"]
            self.fit.setText(
                f"Fits {pl['printer']}: {sx:.0f} x {sy:.0f} x {sz:.0f} mm of "
                f"{' x '.join(f'{v:.0f}' for v in pl['build_mm'])} mm."
            )
            self.fit.setStyleSheet("color: #1a7f37;")
        else:
            self.fit.setText("Does not fit: " + pl["message"])
            self.fit.setStyleSheet("color: #c00; font-weight: bold;")
        self._note_text()
        self._ready_text()
