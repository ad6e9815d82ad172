"""Step 6, Print room: every job of the record, the running job live, and the printer's controls.

The same widget is the whole window of `acetadesk monitor` on the print-room computer.
"""

from __future__ import annotations

import time

import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QGridLayout,
    QHeaderView,
    QLabel,
    QProgressBar,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.ui.widgets import button, group, row

PLOT_INTERVAL_S = 0.5

COLUMNS = (
    ("id", "Job"),
    ("kind", "Kind"),
    ("case_label", "Case"),
    ("outcome", "Outcome"),
    ("started_at", "Started"),
    ("ended_at", "Ended"),
    ("lines", "Lines"),
    ("resends", "Resends"),
    ("model_file", "Model"),
    ("gcode_file", "G-code"),
    ("printer", "Printer"),
)
OUTCOME_COLOURS = {
    "finished": "#1a7f37",
    "failed": "#c00",
    "emergency-stop": "#c00",
    "interrupted": "#b35900",
    "cancelled": "#666",
    "running": "#0b5cad",
}


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class PrintRoomPanel(QWidget):
    """The print room's dashboard."""

    def __init__(self, printing, with_connect: bool = False, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.p = printing
        self.setObjectName("panel_printroom")
        lay = QVBoxLayout(self)

        box, bl = group("Running job")
        grid = QGridLayout()
        self.labels = {}
        for i, (key, title) in enumerate(
            (
                ("state", "Printer"),
                ("layer", "Layer"),
                ("eta", "Time left"),
                ("ready", "Ready at"),
                ("elapsed", "Printing for"),
                ("health", "Connection"),
            )
        ):
            grid.addWidget(QLabel(title + ":"), i // 3, 2 * (i % 3))
            lab = QLabel("–")
            lab.setObjectName(f"room_{key}")
            lab.setStyleSheet("font-weight: bold;")
            grid.addWidget(lab, i // 3, 2 * (i % 3) + 1)
            self.labels[key] = lab
        bl.addLayout(grid)
        self.bar = QProgressBar()
        self.bar.setObjectName("room_progress")
        self.bar.setRange(0, 1000)
        self.bar.setFormat("%p%")
        bl.addWidget(self.bar)
        self.pause = button("Pause", "Park the head and wait; heaters stay on", name="button_pause")
        self.resume = button("Resume", "Go back to where it stopped and go on", name="button_resume")
        self.cancel = button(
            "Cancel job", "Stop safely: heaters and fan off, head parked", name="button_cancel_print"
        )
        self.stop = button(
            "EMERGENCY STOP",
            "M112: halt the printer now (it must be switched off and on)",
            name="button_emergency",
        )
        self.stop.setStyleSheet("QPushButton { background: #c00; color: white; font-weight: bold; }")
        self.pause.clicked.connect(printing.pause)
        self.resume.clicked.connect(printing.resume)
        self.cancel.clicked.connect(printing.cancel_print)
        self.stop.clicked.connect(printing.emergency_stop)
        bl.addWidget(row(self.pause, self.resume, self.cancel, self.stop))
        if with_connect:
            self.port = QComboBox()
            self.port.setEditable(True)
            self.port.setObjectName("room_port")
            for device, _desc in printing.ports():
                self.port.addItem(device)
            connect = button("Connect", "Connect to the printer on this port", name="room_connect")
            connect.clicked.connect(lambda: printing.connect_printer(self.port.currentText().strip()))
            bl.addWidget(row(QLabel("Port"), self.port, connect))
        lay.addWidget(box)

        box, bl = group("Temperatures")
        self.plot = pg.PlotWidget(background="w")
        self.plot.setObjectName("temperature_plot")
        self.plot.setMinimumHeight(160)
        self.plot.setMaximumHeight(300)  # the job list below gets the rest of the window
        self.plot.setXRange(-10.0, 0.0, padding=0.02)  # until readings come: ten minutes, 0-250 °C
        self.plot.setYRange(0.0, 250.0, padding=0)
        self.plot.addLegend(offset=(10, 5))
        self.plot.getAxis("left").setLabel("°C")
        self.plot.getAxis("bottom").setLabel("minutes (0 = now)")
        for axis in ("left", "bottom"):
            self.plot.getAxis(axis).enableAutoSIPrefix(False)
        self.plot.setMouseEnabled(False, False)
        self.hotend = self.plot.plot([], [], pen=pg.mkPen("#d62728", width=2), name="hotend")
        self.bedcurve = self.plot.plot([], [], pen=pg.mkPen("#1f77b4", width=2), name="bed")
        self.temps = QLabel("Hotend – · Bed –")
        self.temps.setObjectName("room_temps")
        bl.addWidget(self.plot)
        bl.addWidget(self.temps)
        lay.addWidget(box, 0)

        box, bl = group("Jobs (the job record)")
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setObjectName("jobs_table")
        self.table.setHorizontalHeaderLabels([t for _, t in COLUMNS])
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.verticalHeader().setVisible(False)  # the Job column numbers them
        self.table.setMinimumHeight(150)
        bl.addWidget(self.table)
        lay.addWidget(box, 1)

        printing.printerState.connect(lambda *_: self.refresh_job())
        printing.printerProgress.connect(lambda *_: self.refresh_job())
        printing.temperatures.connect(self.refresh_temperatures)
        printing.jobsChanged.connect(self.refresh_jobs)
        printing.jobEnded.connect(lambda *_: (self.refresh_job(), self.refresh_jobs()))
        self._last_plot = 0.0
        # Readings arrive about once a second, bursts faster: redraw at most twice a second, but
        # always draw the last reading (a trailing redraw), or the plot lags the label beside it.
        self._plot_timer = QTimer(self)
        self._plot_timer.setSingleShot(True)
        self._plot_timer.timeout.connect(self.refresh_temperatures)
        self.refresh_job()
        self.refresh_jobs()

    def refresh_job(self) -> None:
        """The running job's figures and which controls apply."""
        s = self.p.job_summary()
        state = s["state"]
        firmware = s["firmware"].split(";")[0] if s["firmware"] and state != "disconnected" else ""
        self.labels["state"].setText(f"{state} ({firmware})" if firmware else state)
        layer = "–" if s["layer"] is None else str(s["layer"])
        self.labels["layer"].setText(
            f"{layer} of {s['layers']}" if s["layers"] and s["layer"] is not None else layer
        )
        self.labels["eta"].setText(_clock(s["eta_s"]))
        ready = self.p.expected_ready() if self.p.printing else None
        self.labels["ready"].setText(f"{ready:%H:%M}" if ready else "–")
        self.labels["elapsed"].setText(_clock(s["elapsed_s"]) if self.p.job_progress else "–")
        health = s["resends_per_1000"]
        self.labels["health"].setText(
            "–"
            if state == "disconnected"
            else f"{health:.1f} resends / 1000 lines" + (" (unreliable link)" if health > 100 else "")
        )
        self.bar.setValue(int(s["fraction"] * 1000))
        printing = self.p.printing
        self.pause.setEnabled(state == "printing")
        self.resume.setEnabled(state == "paused")
        self.cancel.setEnabled(printing)
        self.stop.setEnabled(self.p.connection is not None and state != "disconnected")

    def refresh_temperatures(self) -> None:
        """Update the label at once and the plot at most twice a second (the last reading always)."""
        now = time.time()
        log = list(self.p.temperature_log)
        if log:
            _, h, b = log[-1]
            self.temps.setText(
                f"Hotend {h if h is not None else '–'} °C · Bed {b if b is not None else '–'} °C"
            )
        if not log:
            return
        wait = PLOT_INTERVAL_S - (now - self._last_plot)
        if wait > 0:
            if not self._plot_timer.isActive():
                self._plot_timer.start(int(wait * 1000) + 1)
            return
        self._last_plot = now
        t = [(x[0] - now) / 60.0 for x in log]
        hot = [(ti, x[1]) for ti, x in zip(t, log, strict=True) if x[1] is not None]
        bed = [(ti, x[2]) for ti, x in zip(t, log, strict=True) if x[2] is not None]
        for curve, points in ((self.hotend, hot), (self.bedcurve, bed)):
            curve.setData([p[0] for p in points], [p[1] for p in points])
        # The last minutes up to now (at least one), from room temperature to above the hottest value.
        self.plot.setXRange(min(-1.0, t[0]), 0.0, padding=0.02)
        values = [p[1] for p in hot + bed]
        if values:
            self.plot.setYRange(min(0.0, min(values)), max(50.0, max(values)) * 1.1, padding=0)

    def refresh_jobs(self) -> None:
        """Reload the job list from the record."""
        jobs = self.p.list_jobs()
        self.table.setRowCount(len(jobs))
        for r, job in enumerate(jobs):
            for c, (key, _title) in enumerate(COLUMNS):
                if key == "lines":
                    total = job.get("lines_total")
                    text = f"{job.get('lines_acked') or 0}/{total}" if total else ""
                elif key in ("started_at", "ended_at"):
                    text = (job.get(key) or "").replace("T", " ")[:16]
                else:
                    v = job.get(key)
                    text = "" if v is None else str(v)
                item = QTableWidgetItem(text)
                if key == "outcome":
                    item.setForeground(pg.mkColor(OUTCOME_COLOURS.get(text, "#000")))
                    if job.get("message"):
                        item.setToolTip(job["message"])
                item.setTextAlignment(Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft)
                self.table.setItem(r, c, item)
