"""Step 7, Print room: every job of the record, the running job live, and the printer's controls.

It shows the Qt-free `PrintRoom` (``printing.room``: state, job, texts, which controls apply) and
forwards the buttons to the controller. The same widget is the whole window of `acetadesk monitor`
on the print-room computer.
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

from acetadesk.ui.status_label import StatusLabel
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


class PrintRoomPanel(QWidget):
    """The print room's dashboard."""

    def __init__(self, printing, with_connect: bool = False, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.p = printing
        self.setObjectName("panel_printroom")
        lay = QVBoxLayout(self)

        box, bl = group("Running job")
        self.job = StatusLabel(2, "room_job")
        self.job.setStyleSheet("font-weight: bold; font-size: 14px;")
        bl.addWidget(self.job)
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
            for label, desc in printing.ports():
                self.port.addItem(label)
                self.port.setItemData(self.port.count() - 1, desc, 3)  # tooltip role
            connect = button("Connect", "Connect to the printer on this port", name="room_connect")
            connect.clicked.connect(lambda: printing.connect_printer(self.port.currentText()))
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
        self.temps = QLabel("Hot end – · Bed –")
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
        printing.jobsChanged.connect(self.refresh_job)  # the record's resends and lines
        printing.jobEnded.connect(self._job_ended)
        self._last_plot = 0.0
        # Readings arrive about once a second, bursts faster: redraw at most twice a second, but
        # always draw the last reading (a trailing redraw), or the plot lags the label beside it.
        self._plot_timer = QTimer(self)
        self._plot_timer.setSingleShot(True)
        self._plot_timer.timeout.connect(self.refresh_temperatures)
        self.refresh_job()
        self.refresh_jobs()

    def refresh_job(self) -> None:
        """The running job's figures and which controls apply, as the print room knows them."""
        room = self.p.room
        self.job.setText(room.job_text())
        outcome = room.job.outcome if room.job is not None else None
        colour = OUTCOME_COLOURS.get(outcome or ("running" if room.job_active else ""), "#000")
        self.job.setStyleSheet(f"font-weight: bold; font-size: 14px; color: {colour};")
        self.labels["state"].setText(room.state_text())
        self.labels["state"].setToolTip(room.message)
        self.labels["layer"].setText(room.layer_text())
        self.labels["eta"].setText(room.eta_text())
        ready = room.ready_at()
        self.labels["ready"].setText(f"{ready:%H:%M}" if ready else "–")
        self.labels["elapsed"].setText(room.elapsed_text())
        self.labels["health"].setText(room.health_text())
        self.bar.setValue(int(room.fraction * 1000))
        self.pause.setEnabled(room.can_pause)
        self.resume.setEnabled(room.can_resume)
        self.cancel.setEnabled(room.can_cancel)
        self.stop.setEnabled(room.can_emergency_stop)
        self.temps.setText(room.temperature_text())

    def refresh_temperatures(self) -> None:
        """Update the label at once and the plot at most twice a second (the last reading always)."""
        now = time.time()
        log = list(self.p.temperature_log)
        self.temps.setText(self.p.room.temperature_text())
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

    def _job_ended(self, *_args: object) -> None:
        self.refresh_job()
        self.refresh_jobs()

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
