"""The print room without Qt: the printer's connection, the job, its progress and temperatures, what
can be done now (and why not), in the words the window shows.

`PrintRoom` is fed on one thread, the window's: the controller tells it what it started
(`connect_started`, `connected`, `connect_failed`, `disconnected`, `job_started`), hands it the
`PrinterEvent`s of the connection it holds (`apply`; events of any other connection are the
controller's to drop) and the job record's row (`record_read`). The print panel and the print room
only read its texts and ``can_*`` and forward the user's intents; the controller asks
``why_not_*`` first and shows the sentence instead of acting. Nothing here touches a port: the
rules are tested line by line (`tests/workspace/test_print_room.py`).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from datetime import datetime, timedelta
from typing import Any

from acetadesk.printing.usb.job_progress import JobProgress
from acetadesk.printing.usb.marlin import Temperatures
from acetadesk.printing.usb.sender_settings import SenderSettings

ACTIVE_STATES = ("printing", "pausing", "paused", "resuming", "cancelling")
"""Printer states in which a job belongs to the sender (also while it is being stopped)."""

TEMPERATURE_HISTORY = 900
"""Readings kept for the plot (15 minutes at one a second)."""

RECORD_GRACE_S = 5.0
"""How long after a job ended its record may still say ``running`` (its recorder writing) before the
room writes the outcome itself."""

USB_FLAVOURS = ("marlin", "reprap")


def clock_text(seconds: float | None) -> str:
    """``h:mm:ss``, or a dash when unknown."""
    if seconds is None:
        return "–"
    s = max(0, int(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _degrees(actual: float | None, target: float | None) -> str:
    if actual is None:
        return "–"
    if target is None:
        return f"{actual:.0f} °C"
    if target <= 0:
        return f"{actual:.0f} °C, heater off"
    return f"{actual:.0f} °C → {target:.0f} °C"


@dataclass
class RoomJob:
    """The room's current (or last) job."""

    job_id: int | None
    name: str
    started: float
    """Monotonic seconds at the start."""
    progress: JobProgress
    outcome: str | None = None
    """``finished``, ``cancelled``, ``failed``, ``emergency-stop`` once it ended; None while it runs."""
    message: str = ""
    ended: float | None = None
    record: dict[str, Any] | None = None
    """The job record's row as last read (its resends and lines are what the room shows)."""


class PrintRoom:
    """The printer, its job and what the user may do now (see the module's description)."""

    def __init__(self, sender: SenderSettings | None = None) -> None:
        self.sender = sender or SenderSettings()
        self.port = ""
        self.state = "disconnected"
        self.message = "not connected"
        self.firmware = ""
        self.connecting = False
        self.connected = False
        self.job: RoomJob | None = None
        self.job_active = False
        self.stopping = ""
        """``cancel`` or ``emergency`` from the moment the user asked until the printer answered."""
        self.last_error = ""
        self.temperatures = Temperatures()
        self.temperature_log: deque[tuple[float, float | None, float | None]] = deque(
            maxlen=TEMPERATURE_HISTORY
        )

    # ------------------------------------------------------------------------------ intents
    def why_not_connect(self, port: str) -> str | None:
        """None when Connect may open ``port`` now; else the sentence that says why not."""
        if not port.strip():
            return "Choose the printer's port first (or the simulated printer to try the program)."
        if self.connecting:
            return f"Already connecting to {self.port}: wait for it to answer."
        if self.job_active:
            return f"A print is running on {self.port}: stop it in the Print room first."
        return None

    def why_not_send(self, sliced: dict[str, Any] | None) -> str | None:
        """None when the sliced G-code may be sent now; else the sentence that says why not."""
        if self.job_active:
            return f"A print is already running on {self.port}."
        if self.connecting:
            return f"Still connecting to {self.port}: wait for it to answer."
        if not self.connected:
            return "Connect to the printer first (choose its port)."
        if not sliced:
            return "Slice the shell first."
        if not str(sliced.get("flavor", "")).lower().startswith(USB_FLAVOURS):
            return "This G-code is for the printer's own SD menu (UltiGCode): slice for USB to send it."
        if self.state == "error":
            return "The printer stopped on an error (see its message): connect again before printing."
        if self.state != "ready":
            return f"The printer is {self.state}: wait until it is ready."
        return None

    @property
    def can_pause(self) -> bool:
        """Pause applies now."""
        return self.state == "printing" and not self.stopping

    @property
    def can_resume(self) -> bool:
        """Resume applies now."""
        return self.state == "paused" and not self.stopping

    @property
    def can_cancel(self) -> bool:
        """Cancel applies now (not twice: a cancel under way shows as ``cancelling``)."""
        return self.job_active and self.state != "cancelling" and not self.stopping

    @property
    def can_emergency_stop(self) -> bool:
        """The emergency stop applies whenever a printer is connected."""
        return self.connected

    # ---------------------------------------------------------------------------- transitions
    def stop_sent(self, kind: str) -> None:
        """The user pressed Cancel (``cancel``) or EMERGENCY STOP (``emergency``): the room says so
        at once and offers no other control; the printer's own answer follows."""
        self.stopping = kind
        self.message = (
            "EMERGENCY STOP sent (M112): halting the printer…"
            if kind == "emergency"
            else "cancelling: switching heaters, fan and motors off…"
        )

    def connect_started(self, port: str) -> None:
        """The controller is opening ``port`` (the printer resets and answers in a few seconds)."""
        self.port = port
        self.connecting = True
        self.connected = False
        self.firmware = ""
        self.stopping = ""
        self.state = "connecting"
        self.message = f"connecting to {port}…"

    def connected_to(self, firmware: str) -> None:
        """The handshake is done: the printer is ready."""
        self.connecting = False
        self.connected = True
        self.firmware = firmware
        self.state = "ready"
        self.message = f"connected: {firmware}"

    def connect_failed(self, message: str) -> None:
        """Opening the port or the handshake failed."""
        self.connecting = False
        self.connected = False
        self.state = "disconnected"
        self.message = f"not connected: {message}"

    def disconnected(self, message: str = "disconnected") -> None:
        """The controller closed the connection."""
        self.connecting = False
        self.connected = False
        self.state = "disconnected"
        self.message = message

    def job_started(self, job_id: int | None, name: str, now: float | None = None) -> None:
        """A print began (its record's id, the G-code's name)."""
        self.job = RoomJob(job_id, name, time.monotonic() if now is None else now, JobProgress())
        self.job_active = True
        self.temperature_log.clear()

    def job_not_started(self, message: str) -> None:
        """The print was refused before its first line (the printer busy, the file changed)."""
        if self.job is not None:
            self.job.outcome = "failed"
            self.job.message = message
            self.job.ended = time.monotonic()
        self.job_active = False

    def apply(self, event: Any, now: float | None = None) -> None:
        """One `PrinterEvent` of the connection the controller holds."""
        now = time.monotonic() if now is None else now
        kind = event.kind
        if kind == "state":
            self.state = str(event.data)
            self.message = event.message or self.state
            if self.state in ("disconnected", "error", "ready"):
                self.stopping = ""  # the printer has answered
            if self.state == "disconnected":
                self.connected = self.connecting = False
            elif self.state in ACTIVE_STATES and not self.job_active:
                self._job_seen(now)  # a job started on the connection itself (the monitor)
        elif kind == "progress":
            if not self.job_active:
                self._job_seen(now)
            assert self.job is not None
            self.job.progress = event.data
        elif kind == "temperature":
            t = event.data
            self.temperatures = replace(t)
            self.temperature_log.append((time.time(), t.hotend, t.bed))
        elif kind == "job-ended":
            out = event.data
            if self.job is None:
                self.job = RoomJob(None, "", now, out.progress)
            self.job.progress = out.progress
            self.job.outcome = out.outcome
            self.job.message = out.message
            self.job.ended = now
            self.job_active = False
            self.stopping = ""
        elif kind == "error":
            self.last_error = event.message
        elif kind == "firmware":
            self.firmware = event.message

    def _job_seen(self, now: float) -> None:
        self.job = RoomJob(None, "", now, JobProgress())
        self.job_active = True

    def record_read(self, row: dict[str, Any] | None, now: float | None = None) -> str | None:
        """The job record's row of the room's job. Returns the outcome to write when the record still
        says ``running`` although the job ended a while ago (its recorder failed), else None."""
        job = self.job
        if row is None or job is None or row.get("id") != job.job_id:
            return None
        job.record = row
        now = time.monotonic() if now is None else now
        if (
            row.get("outcome") == "running"
            and job.outcome is not None
            and job.ended is not None
            and now - job.ended > RECORD_GRACE_S
        ):
            return job.outcome
        return None

    # ----------------------------------------------------------------------------- what it shows
    @property
    def progress(self) -> JobProgress | None:
        """The current (or last) job's progress."""
        return self.job.progress if self.job is not None else None

    def state_text(self) -> str:
        """The printer's state with its firmware's name (``printing (Marlin Ultimaker2)``)."""
        if self.stopping == "emergency":
            return "EMERGENCY STOP sent"
        name = self.firmware.split(";")[0].strip() if self.firmware and self.connected else ""
        return f"{self.state} ({name})" if name else self.state

    def job_text(self) -> str:
        """What the job is doing, or how it ended, in a sentence."""
        job = self.job
        if job is None:
            return "no job yet"
        if job.outcome is not None:
            if not job.message or job.message.startswith(job.outcome.replace("-", " ")):
                return job.message or job.outcome
            return f"{job.outcome}: {job.message}"
        if self.stopping or self.state == "cancelling":
            return self.message if self.stopping else "cancelling: heaters, fan and motors off…"
        if self.heating_up():
            return f"{self.state} {job.name}: heating up".strip()
        return f"{self.state} {job.name}".strip()

    def heating_up(self) -> bool:
        """True while the job has not reached its first layer and a heater is below its target."""
        if not self.job_active or self.job is None or self.job.progress.layer is not None:
            return False
        t = self.temperatures
        return any(
            actual is not None and target is not None and target > 0 and actual < target - 2
            for actual, target in ((t.hotend, t.hotend_target), (t.bed, t.bed_target))
        )

    def layer_text(self) -> str:
        """``3 of 110``; before the first layer a dash, saying when it is heating up."""
        p = self.progress
        if p is None or p.layer is None:
            return "– (heating up)" if self.heating_up() else "–"
        return f"{p.layer} of {p.layer_count}" if p.layer_count else str(p.layer)

    def eta_text(self) -> str:
        """Time left of the running job."""
        p = self.progress
        return clock_text(p.eta_s) if p is not None and self.job_active else "–"

    def elapsed_text(self) -> str:
        """How long the job has been printing (pauses aside)."""
        p = self.progress
        return clock_text(p.elapsed_s) if p is not None and self.job is not None else "–"

    def ready_at(self, now: datetime | None = None) -> datetime | None:
        """When the running job will be done."""
        p = self.progress
        if not self.job_active or p is None or p.eta_s is None:
            return None
        return (now or datetime.now()) + timedelta(seconds=p.eta_s)

    def resends(self) -> tuple[int, int]:
        """(lines resent, lines done) of the job: the job record's figures once it has them."""
        job = self.job
        if job is None:
            return 0, 0
        row = job.record
        if row is not None and row.get("resends") is not None:
            return int(row["resends"]), int(row.get("lines_acked") or 0)
        return job.progress.resends, job.progress.lines_acked

    def health_text(self) -> str:
        """The link's health as the job record counts it: ``19 resends in 1,234 lines``; an
        unreliable link only over enough lines and more resent than the sender tolerates."""
        if self.job is None:
            return "–" if not self.connected else "no job yet"
        resent, lines = self.resends()
        text = f"{resent} resend{'s' if resent != 1 else ''} in {lines:,} lines"
        s = self.sender
        if lines >= s.min_lines_for_ratio and resent > s.max_resend_ratio * lines:
            text += " (unreliable link: check the USB cable)"
        return text

    def temperature_text(self) -> str:
        """``Hot end 150 °C → 210 °C · Bed 45 °C, heater off``."""
        t = self.temperatures
        return f"Hot end {_degrees(t.hotend, t.hotend_target)} · Bed {_degrees(t.bed, t.bed_target)}"

    @property
    def fraction(self) -> float:
        """Share of the job's lines done."""
        p = self.progress
        return p.fraction if p is not None else 0.0
