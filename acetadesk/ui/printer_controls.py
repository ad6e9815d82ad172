"""The printer half of `PrintController`: one connection at a time, its events onto the UI thread,
and the user's intents checked against the print room's state before anything is sent.

The state itself (connection, job, progress, temperatures, what may be done and why not) is the
Qt-free `acetadesk.workspace.print_room.PrintRoom` in ``self.room``; this mixin only opens and
closes the connection, forwards intents to it, and feeds the room the events of the connection it
holds, on the UI thread (a queued signal). Events of any other connection (one being replaced, one
closed) are dropped: issue 19's print mixed two connections' states on one screen.
"""

from __future__ import annotations

import contextlib
import logging
import time
import weakref
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from acetadesk.base.errors import AcetaDeskError
from acetadesk.printing.usb.ports import PortChoice, port_choices, port_from_text
from acetadesk.workspace.print_room import PrintRoom

log = logging.getLogger(__name__)


class _Forward:
    """A connection's listener (on its sender thread): hands each event to the controller's queued
    signal, with the connection it came from. Weak both ways: it keeps neither alive."""

    def __init__(self, owner: Any, connection: Any) -> None:
        self._owner = weakref.ref(owner)
        self._connection = weakref.ref(connection)

    def __call__(self, event: Any) -> None:
        owner, connection = self._owner(), self._connection()
        if owner is not None and connection is not None:
            owner.printerEvent.emit(connection, event)


class PrinterControls:
    """Connect, send, pause, resume, cancel, emergency stop; the print room's state in ``room``.

    Mixed into `PrintController` (a QObject with the signals ``printerEvent``, ``printerState``,
    ``printerProgress``, ``temperatures``, ``jobEnded``, ``jobsChanged``, ``failed``, ``status``).
    """

    room: PrintRoom
    connection: Any
    printerEvent: Any
    printerState: Any
    printerProgress: Any
    temperatures: Any
    jobEnded: Any
    jobsChanged: Any
    failed: Any
    status: Any
    host: Any
    sliced: dict | None
    session: Any

    # --- provided by the class this is mixed into (`PrintController`) ----------------------------
    @property
    def record(self) -> Any:
        """The job record (`acetadesk.printing.jobs.JobRecord`)."""
        raise NotImplementedError

    def print_time_s(self) -> float | None:
        """The shell's print time, if sliced or estimated."""
        raise NotImplementedError

    def _label(self) -> str:
        raise NotImplementedError

    def _init_printer(self, printer_jobs: Any) -> None:
        self.room = PrintRoom()
        self.connection = None
        self._pending: Any = None
        self._recorders: list[Any] = []
        self._choices: list[PortChoice] = []
        self.printer_jobs = printer_jobs  # its own queue: connecting never waits for a slice
        self.job_started: datetime | None = None
        self.printerEvent.connect(self._on_printer_event)

    # --- what the panels and tests read ------------------------------------------------------------
    @property
    def port(self) -> str:
        """The port of the connection (or of the last one)."""
        return self.room.port

    @property
    def printer_state(self) -> str:
        """``disconnected``, ``connecting``, ``ready``, ``printing``, ... as the room knows it."""
        return self.room.state

    @property
    def firmware(self) -> str:
        """The connected printer's firmware name."""
        return self.room.firmware

    @property
    def job_progress(self):
        """The current (or last) job's progress."""
        return self.room.progress

    @property
    def temperature_log(self):
        """(time, hot end, bed) readings for the plot."""
        return self.room.temperature_log

    @property
    def job_id(self) -> int | None:
        """The job record's id of the current (or last) print."""
        return self.room.job.job_id if self.room.job is not None else None

    @property
    def printing(self) -> bool:
        """True while the sender has a job (printing, paused, being cancelled)."""
        return self.room.job_active

    def ports(self) -> list[tuple[str, str]]:
        """(label, description) of the ports to offer: serial ports, then the simulated printer."""
        self._choices = port_choices()
        return [(c.label, c.description) for c in self._choices]

    def expected_ready(self) -> datetime | None:
        """When the model will be ready: the running job's ETA, else if started now."""
        ready = self.room.ready_at()
        if ready is not None:
            return ready
        t = self.print_time_s()
        return datetime.now() + timedelta(seconds=float(t)) if t is not None else None

    # --- connection ---------------------------------------------------------------------------------
    def connect_printer(self, port: str, settings=None) -> None:
        """Open the port (the board resets), handshake, and follow the printer's events."""
        from acetadesk.printing.usb.connection import PrinterConnection

        device = port_from_text(port, self._choices or port_choices())
        why = self.room.why_not_connect(device)
        if why:
            self.failed.emit("Connect", why, "")
            return
        if self.connection is not None:
            self.disconnect_printer()
        conn = PrinterConnection(device, settings=settings)
        conn.subscribe(_Forward(self, conn))
        self._pending = conn
        self.room.connect_started(device)
        self._state_changed()

        def done(firmware) -> None:
            if self._pending is not conn:
                return
            self._pending = None
            self.connection = conn
            self.room.connected_to(firmware.name)
            self._state_changed()

        def failed(message: str, _details: str) -> None:
            if self._pending is conn:
                self._pending = None
                self.room.connect_failed(message)
                self._state_changed()

        job = self.host.run(
            "Connecting to the printer",
            lambda task: conn.connect(),
            done,
            runner=self.printer_jobs,
            quiet=True,
        )
        job.signals.failed.connect(failed)

    def disconnect_printer(self) -> None:
        """Close the connection (a running job is cancelled safely first by the connection)."""
        conn, self.connection = self.connection, None
        if conn is not None:
            conn.close()
        self.room.disconnected("disconnected")
        self._state_changed()

    def _state_changed(self) -> None:
        self.printerState.emit(self.room.state, self.room.message)

    def _on_printer_event(self, conn: Any, event: Any) -> None:
        """A connection's event, on the UI thread: into the room, then the signals the panels follow."""
        if conn is not self.connection and conn is not self._pending:
            return  # a connection closed or replaced: its last words are not this printer's state
        if conn is self._pending and event.kind == "state":
            return  # the handshake's own states: done() or failed() says how it went
        self.room.apply(event)
        kind = event.kind
        if kind == "state":
            self._state_changed()
        elif kind == "progress":
            self.printerProgress.emit(event.data)
        elif kind == "temperature":
            self.temperatures.emit()
        elif kind == "job-ended":
            self.printerProgress.emit(event.data.progress)
            self.jobEnded.emit(event.data.outcome, event.data.message)
            self.jobsChanged.emit()
        elif kind == "error" or (kind == "message" and event.message.startswith("resetting the printer")):
            self.status.emit(f"Printer: {event.message}")

    # --- printing -----------------------------------------------------------------------------------
    def send_to_printer(self) -> None:
        """Check the sliced G-code is a complete job (off the UI thread), then start printing it."""
        from acetadesk.printing.gcode_check import check_print_file

        why = self.room.why_not_send(self.sliced)
        if why:
            self.failed.emit("Print", why, "")
            return
        assert self.sliced is not None
        gcode = Path(self.sliced["gcode"])
        # Reading a 30 MB file takes seconds: never on the UI thread. Nothing is recorded and no
        # line is sent until the whole file has proved to be a complete job.
        self.host.run(
            "Print",
            lambda task: check_print_file(gcode),
            lambda checked: self._start_print(gcode, checked),
            runner=self.printer_jobs,
        )

    def _start_print(self, gcode: Path, checked) -> None:
        from acetadesk.printing.jobs import JobRecord, PrintJobRecorder

        conn = self.connection
        if conn is None or self.room.why_not_send(self.sliced):
            self.failed.emit("Print", self.room.why_not_send(self.sliced) or "The printer is gone.", "")
            return
        jid: int | None = None
        sliced = self.sliced or {}
        try:
            jid = self.record.start(
                "print",
                self._label(),
                gcode=gcode,
                printer=sliced.get("printer", ""),
                port=self.room.port,
                estimate={"print_time_s": sliced["print_time_s"]} if sliced else {},
            )
            for unsubscribe in self._recorders:  # the jobs before have ended: their recorders go
                unsubscribe()
            self._recorders = [conn.subscribe(PrintJobRecorder(JobRecord(), jid, close_when_done=True))]
            self.room.job_started(jid, gcode.name)
            conn.start_job(gcode, checked=checked)
        except AcetaDeskError as exc:
            if jid is not None:  # recorded, but not one line sent: not "running" nor "interrupted"
                self.record.finish(jid, "failed", str(exc))
            self.room.job_not_started(str(exc))
            self.failed.emit("Print", str(exc), "")
            self._state_changed()
            return
        self.job_started = datetime.now()
        if self.session is not None and self.session.case is not None:
            self.session.case.jobs.append(
                {
                    "kind": "print",
                    "job_id": jid,
                    "port": self.room.port,
                    "started": self.job_started.isoformat(timespec="seconds"),
                }
            )
            self.session.schedule_autosave()
        self.jobsChanged.emit()

    def check_record(self) -> None:
        """Read the room's job from the record; write its outcome if the record still says running
        after the job ended (a recorder that could not write), so it never stays ``running``."""
        job = self.room.job
        if job is None or job.job_id is None:
            return
        try:
            row = self.record.get(job.job_id)
            outcome = self.room.record_read(row)
            if outcome is not None:
                log.warning("job %s ended %s but its record said running; recorded now", job.job_id, outcome)
                self.record.finish(job.job_id, outcome, job.message)
                self.room.record_read(self.record.get(job.job_id))
        except AcetaDeskError as exc:
            self.status.emit(str(exc))

    # --- controls -----------------------------------------------------------------------------------
    def cancel_and_wait(self, timeout_s: float = 15.0) -> None:
        """Cancel the print safely and keep the window alive until it has stopped (before closing)."""
        from PySide6.QtCore import QCoreApplication

        self.cancel_print()
        deadline = time.monotonic() + timeout_s
        while self.printing and time.monotonic() < deadline:
            QCoreApplication.processEvents()
            time.sleep(0.02)

    def pause(self) -> None:
        """Pause the print (head parked, heaters on)."""
        if self.room.can_pause:
            self._control("pause")

    def resume(self) -> None:
        """Resume the paused print."""
        if self.room.can_resume:
            self._control("resume")

    def cancel_print(self) -> None:
        """Stop the print safely (heaters and fan off, head parked, motors off)."""
        if self.room.can_cancel:
            self._control("cancel", "cancel")

    def emergency_stop(self) -> None:
        """M112: the printer halts at once (reset if it does not read it)."""
        self._control("emergency_stop", "emergency")

    def _control(self, what: str, stop: str = "") -> None:
        if self.connection is None:
            self.failed.emit("Printer", "No printer is connected.", "")
            return
        try:
            getattr(self.connection, what)()
        except AcetaDeskError as exc:
            self.failed.emit("Printer", str(exc), "")
            return
        if stop:  # shown at once; the printer's own state follows
            self.room.stop_sent(stop)
            self._state_changed()

    def close_printer(self) -> None:
        """Close the connection at shutdown (a running job is cancelled safely first)."""
        self._pending = None
        conn, self.connection = self.connection, None
        if conn is not None:
            with contextlib.suppress(AcetaDeskError):
                conn.close()
