"""The host side of Marlin's line protocol as a state machine without I/O (the sans-IO pattern).

`PrinterProtocol` takes what the printer sent (`receive_data`) and the caller's intents
(`start_job`, `pause`, `resume`, `cancel`, `emergency_stop`, `send`), is told the time (`tick`,
and every call takes ``now``), and gives back the bytes to write (`data_to_send`) and what happened
(`events`). It has no thread, no port and no clock of its own, so it is tested line by line with
scripted firmware replies; `connection.PrinterConnection` is the thin thread that drives it.

Flow control: as many numbered lines in flight as fit in 127 unacknowledged bytes (the firmware's
128-byte receive buffer drops bytes silently when full); a bounded resend history. The firmware is
the authority on line numbers (it runs only ``N == last + 1`` with a good checksum), so each line
runs once and in order; the bookkeeping only governs flow:

- ``ok`` acknowledges the oldest line in flight; the ``ok`` that follows ``Resend:`` does not;
- an ``ok T:...`` (the reply to M105) proves every line before that M105 is done (a lost ``ok``);
- ``Resend: n``: the firmware flushed its buffer; lines from ``n`` on are sent again after a short
  quiet time; the same request repeated meanwhile (stale lines draining) is ignored;
- an ``Error:`` line followed by ``Resend:`` is a transmission error, whatever its words; an
  ``Error:`` without a resend, or one naming a fault (MINTEMP, kill()), stops the job;
- silence longer than the timeout of the commands in flight re-sends the oldest line;
- a job is finished only when the final M105 is answered (every line acknowledged), after which
  heaters, fan and motors are switched off; every other way a job ends switches them off too.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from acetadesk.base.errors import PrintingError
from acetadesk.printing.gcode import JobLine, frame
from acetadesk.printing.usb import head_moves
from acetadesk.printing.usb.head_moves import SAFE_STOP_COMMANDS, ModalState, ParkedHead
from acetadesk.printing.usb.job_progress import JobClock, JobProgress
from acetadesk.printing.usb.marlin import (
    LineKind,
    Temperatures,
    classify_line,
    is_fatal_words,
    parse_position,
    parse_temperatures,
    resend_number,
)
from acetadesk.printing.usb.sender_settings import SenderSettings

log = logging.getLogger(__name__)

SAFE_STOP_BYTES = b"".join(c.encode() + b"\n" for c in SAFE_STOP_COMMANDS)
"""The safe stop unnumbered, past the queue (Marlin runs a line without ``N`` whatever its counter)."""


class PrinterBusy(PrintingError):
    """The printer or the connection is doing something else (an SD print, another job)."""


class PrinterState(enum.StrEnum):
    """Where the printer and its job stand (equal to its lower-case name, as the UI shows it)."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    READY = "ready"
    PRINTING = "printing"
    PAUSING = "pausing"
    PAUSED = "paused"
    RESUMING = "resuming"
    CANCELLING = "cancelling"
    ERROR = "error"


JOB_STATES = (
    PrinterState.PRINTING,
    PrinterState.PAUSING,
    PrinterState.PAUSED,
    PrinterState.RESUMING,
    PrinterState.CANCELLING,
)


@dataclass(frozen=True)
class PrinterEvent:
    """Something for a UI or the CLI: ``state``, ``temperature``, ``progress``, ``firmware``,
    ``resend``, ``message`` (a printer line), ``error`` or ``job-ended``."""

    kind: str
    message: str = ""
    data: Any = None


@dataclass
class JobOutcome:
    """How a job ended."""

    outcome: str
    """``finished``, ``cancelled``, ``failed`` or ``emergency-stop``."""
    message: str
    all_acknowledged: bool
    progress: JobProgress


@dataclass
class _Sent:
    number: int
    data: bytes
    command: str
    origin: str  # job, control, poll, sync
    job_line: JobLine | None
    timeout_s: float
    resends: int = 0


@dataclass
class _Fault:
    """A firmware error being collected (its explaining lines arrive during a grace time)."""

    until: float
    lines: list[str] = field(default_factory=list)
    soft: bool = False
    """An ``Error:`` of unknown words: a ``Resend:`` that follows makes it a transmission error."""


class PrinterProtocol:
    """Marlin's line protocol, host side, without I/O (see the module's description).

    ``settings``: timeouts, window, limits and head moves (`SenderSettings`).
    """

    def __init__(self, settings: SenderSettings, now: float = 0.0) -> None:
        self.settings = settings
        self.state = PrinterState.DISCONNECTED
        self.temperatures = Temperatures()
        self.progress = JobProgress()
        self.outcome: JobOutcome | None = None
        self.parked: ParkedHead | None = None
        self.sent_hook: Callable[[int, str, str], None] | None = None
        """Called with (line number, origin, command) for every new numbered line."""
        self._now = now
        self._out = bytearray()
        self._events: list[PrinterEvent] = []
        self._rxbuf = bytearray()
        self._next_number = 1
        self._inflight: deque[_Sent] = deque()
        self._inflight_bytes = 0
        self._history: deque[_Sent] = deque(maxlen=settings.history_lines)
        self._control: deque[tuple[str, str]] = deque()
        self._skip_ok = False
        self._resend_from: int | None = None
        self._resend_not_before = 0.0
        self._resend_log: deque[bool] = deque(maxlen=settings.resend_ratio_window)
        self._lines_resent = 0
        self._after_timeout = False
        self._last_rx = now
        self._timeouts = 0
        self._last_poll = 0.0
        self._last_progress_event = 0.0
        self._job: Iterator[JobLine] | None = None
        self._pending_job: JobLine | None = None
        self._job_upload: str | None = None
        self._job_expected = 0
        self._job_read = 0
        self._job_done_reading = False
        self._no_polls = False
        self._sync_sent: _Sent | None = None
        self._fault: _Fault | None = None
        self._after_drain: Callable[[], None] | None = None
        self._position_waiter: Callable[[dict[str, float]], None] | None = None
        self._modes = ModalState()
        self._clock = JobClock(self.progress, now)
        self._framed: _Sent | None = None

    # ------------------------------------------------------------------------------ I/O ends
    def data_to_send(self) -> bytes:
        """The bytes to write to the printer now (and forget)."""
        data, self._out = bytes(self._out), bytearray()
        return data

    def events(self) -> list[PrinterEvent]:
        """What happened since the last call (and forget)."""
        out, self._events = self._events, []
        return out

    def receive_data(self, data: bytes, now: float) -> None:
        """Bytes from the printer; whole lines are handled at once."""
        self._now = now
        self._rxbuf += data
        while (nl := self._rxbuf.find(b"\n")) >= 0:
            line = self._rxbuf[:nl].decode("ascii", "replace").strip()
            del self._rxbuf[: nl + 1]
            if line:
                self._handle_line(line)
        self._pump()

    def tick(self, now: float) -> None:
        """Let time pass: timeouts, polls, progress, the end of a fault's grace time; send what fits."""
        self._now = now
        self._check_time()
        self._pump()

    @property
    def job_active(self) -> bool:
        """True while a job is streaming, paused or being stopped."""
        return self._job is not None

    @property
    def lines_in_flight(self) -> int:
        """Lines sent and not yet acknowledged."""
        return len(self._inflight)

    # ---------------------------------------------------------------------------- connection
    def connected(self, next_number: int, now: float) -> None:
        """The handshake is done (line numbers reset, M115 read): ready for jobs."""
        self._now = now
        self._next_number = next_number
        self._last_rx = now
        self._set_state(PrinterState.READY)

    def connecting(self, message: str) -> None:
        """The port is being opened."""
        self._set_state(PrinterState.CONNECTING, message)

    def disconnected(self, reason: str, after: str | None = None) -> None:
        """The port is gone; ``after`` says what was done about a running job (reconnected?)."""
        p = self.progress
        if self._job is not None or self.state in JOB_STATES:
            where = f" at line {p.lines_acked} of {p.lines_total}" if self._job is not None else ""
            self._end_job(
                "failed",
                f"the printer was disconnected{where} ({reason}); {after or 'it may still be hot'}; "
                "the job cannot be resumed",
            )
        self._set_state(PrinterState.DISCONNECTED, f"disconnected: {reason}")

    def internal_error(self, exc: BaseException) -> None:
        """A bug in the driver or a listener ended the sender: stop safely and say so."""
        self._out += self._safe_stop_bytes()
        self._end_job("failed", f"internal error in the sender: {exc}; heaters and motors switched off")
        self._set_state(PrinterState.ERROR, str(exc))

    def closed_during_job(self) -> None:
        """The connection is being closed while a job still runs (its cancel did not end in time)."""
        if self._job is None:
            return
        self._out += self._safe_stop_bytes()
        self._end_job(
            "failed", "the connection was closed during the job; heaters and motors were switched off"
        )

    def _safe_stop_bytes(self) -> bytes:
        # during an upload the file on the card is closed first, or the lines would go into it
        return (b"M29\n" if self._job_upload is not None else b"") + SAFE_STOP_BYTES

    # ---------------------------------------------------------------------------------- intents
    def start_job(
        self,
        lines: Iterator[JobLine],
        now: float,
        *,
        expected_lines: int,
        layer_count: int | None = None,
        slicer_total_s: float | None = None,
        upload_as: str | None = None,
        name: str = "",
    ) -> None:
        """Stream ``lines`` (exactly ``expected_lines`` of them: fewer means the file changed)."""
        self._now = now
        if self.state != PrinterState.READY:
            raise PrinterBusy(f"the printer is {self.state}; wait for it to be ready")
        self._job = lines
        self._pending_job = None
        self._job_upload = upload_as
        self._job_expected = expected_lines
        self._job_read = 0
        self._no_polls = upload_as is not None  # an M105 would be written into the file
        self._job_done_reading = False
        self.outcome = None
        self._sync_sent = None
        self.progress = JobProgress(
            lines_total=expected_lines, layer_count=layer_count, slicer_total_s=slicer_total_s
        )
        self._clock = JobClock(self.progress, now)
        self._lines_resent = 0
        self._resend_log.clear()
        self._modes = ModalState()
        self.parked = None
        self._set_state(PrinterState.PRINTING, f"printing {name}".strip())
        self._pump()

    def send(self, command: str) -> None:
        """Queue one command (from a console) when no job is running."""
        if self.state in JOB_STATES:
            self._emit("error", "a job is running; pause it before sending commands")
            return
        self._control.append((command, "control"))
        self._pump()

    def pause(self, now: float) -> None:
        """Stop feeding the job, wait for the moves, read the position, park the head."""
        self._now = now
        if self.state != PrinterState.PRINTING:
            self._emit("error", f"cannot pause: the printer is {self.state}")
            return
        self._set_state(PrinterState.PAUSING)
        self._clock.pause(now)
        self._control.append(("M400", "control"))
        self._control.append(("M114", "control"))

        def got_position(pos: dict[str, float]) -> None:
            self.parked = ParkedHead(pos, self._modes)
            for cmd in head_moves.park_moves(self.settings):
                self._control.append((cmd, "control"))
            self._after_drain = lambda: self._set_state(
                PrinterState.PAUSED, "paused: head parked, heaters on"
            )

        def no_position() -> None:
            if self._position_waiter is got_position:
                self._position_waiter = None
                log.warning("the printer did not report its position; pausing without parking")
                self.parked = ParkedHead({}, self._modes)
                self._set_state(PrinterState.PAUSED, "paused (position unknown: the head was not parked)")

        self._position_waiter = got_position
        self._after_drain = no_position
        self._pump()

    def resume(self, now: float) -> None:
        """Bring the head back to where it was, restore the modes and go on."""
        self._now = now
        if self.state != PrinterState.PAUSED:
            self._emit("error", f"cannot resume: the printer is {self.state}")
            return
        parked = self.parked or ParkedHead({}, self._modes)
        self._set_state(PrinterState.RESUMING)

        def resumed() -> None:
            self._clock.resume(self._now)
            self._set_state(PrinterState.PRINTING, "resumed")

        if parked.position:
            for cmd in head_moves.resume_moves(parked, self.settings):
                self._control.append((cmd, "control"))
        self._after_drain = resumed
        self._maybe_drained()
        self._pump()

    def cancel(self, now: float) -> None:
        """Stop the job safely: heaters and fan off, head parked, motors off."""
        self._now = now
        if self._job is None:
            return
        self._set_state(PrinterState.CANCELLING)
        self._job_done_reading = True  # no more job lines
        self._pending_job = None
        self._control.clear()
        self._position_waiter = None
        if self._job_upload is not None:
            for cmd in head_moves.cancel_upload_commands(self._job_upload):
                self._control.append((cmd, "control"))

            def upload_cancelled() -> None:
                self._end_job("cancelled", "upload cancelled: the partial file was deleted from the card")
                self._set_state(PrinterState.READY, "upload cancelled")

            self._after_drain = upload_cancelled
        else:
            for cmd in head_moves.cancel_moves(self.settings):
                self._control.append((cmd, "control"))

            def cancelled() -> None:
                self._end_job("cancelled", "cancelled: heaters and fan off, head parked, motors off")
                self._set_state(PrinterState.READY, "job cancelled")

            self._after_drain = cancelled
        self._pump()

    def emergency_stop(self, now: float) -> None:
        """M112 now, unnumbered, past the queue: the firmware halts (it must be reset afterwards)."""
        self._now = now
        self._out += b"M112\n"  # Marlin acts on it as soon as it reads it
        self._control.clear()
        self._drop_inflight()
        self._resend_from = None
        self._end_job(
            "emergency-stop",
            "emergency stop (M112): the printer halted; switch it off and on before using it again",
        )
        self._set_state(PrinterState.ERROR, "emergency stop")

    # ----------------------------------------------------------------------------- receiving
    def _handle_line(self, line: str) -> None:
        self._last_rx = self._now
        kind = classify_line(line)
        if kind != LineKind.OK or len(line) > 2:
            self._emit("message", line)
        if self._fault is not None:
            if kind == LineKind.RESEND and self._fault.soft:
                # "Error:<any words>" then "Resend:": the line was garbled on the way; recover
                log.info("transmission error (%s); resending", " / ".join(self._fault.lines))
                self._fault = None
            else:
                self._fault.lines.append(line)
                if kind in (LineKind.FATAL, LineKind.START) or is_fatal_words(line):
                    self._fault.soft = False
                return
        if kind == LineKind.OK:
            self._timeouts = 0
            temps = parse_temperatures(line, self._now) if "T:" in line else None
            if temps is not None:
                self._set_temperatures(temps)
            if self._skip_ok:
                self._skip_ok = False
                return
            self._ack(temperature_reply=temps is not None)
        elif kind == LineKind.RESEND:
            self._skip_ok = True
            number = resend_number(line)
            if number is not None:
                self._on_resend(number)
        elif kind == LineKind.TEMPERATURE:
            temps = parse_temperatures(line, self._now)
            if temps is not None:
                self._set_temperatures(temps)
        elif kind == LineKind.FATAL:
            self._on_fault(line)
        elif kind == LineKind.ERROR:
            self._on_fault(line, soft=True)
        elif kind == LineKind.START:
            self._on_fault("the printer restarted (it said 'start') and is no longer printing this job")
        elif kind == LineKind.RECOVERABLE:
            pass  # the Resend that follows does the work
        elif kind == LineKind.POSITION and self._position_waiter is not None:
            waiter, self._position_waiter = self._position_waiter, None
            waiter(parse_position(line))

    def _set_temperatures(self, temps: Temperatures) -> None:
        self.temperatures = self.temperatures.merged(temps)
        self._emit("temperature", "", Temperatures(**vars(self.temperatures)))

    def _pop(self) -> _Sent:
        entry = self._inflight.popleft()
        self._inflight_bytes -= len(entry.data)
        if entry.job_line is not None:
            self._clock.line_done(entry.job_line, self._now)
        return entry

    def _drop_inflight(self, from_number: int | None = None) -> None:
        while self._inflight and (from_number is None or self._inflight[-1].number >= from_number):
            lost = self._inflight.pop()
            self._inflight_bytes -= len(lost.data)

    def _ack(self, temperature_reply: bool) -> None:
        if not self._inflight:
            return  # a stray ok (e.g. from a line fragment after a flush)
        if temperature_reply:
            index = next((i for i, e in enumerate(self._inflight) if e.command.startswith("M105")), None)
            if index is not None:
                for _ in range(index + 1):
                    if self._pop() is self._sync_sent:
                        self._job_finished()
                self._maybe_drained()
                return
        if self._inflight[0] is self._sync_sent:
            return  # only the M105's own "ok T:" proves the end of the job
        self._pop()
        self._maybe_drained()

    def _maybe_drained(self) -> None:
        if (
            self._after_drain is not None
            and not self._inflight
            and not self._control
            and self._resend_from is None
        ):
            action, self._after_drain = self._after_drain, None
            action()

    def _on_resend(self, number: int) -> None:
        now = self._now
        if self._after_timeout:
            # After a timeout we re-sent lines the firmware may already have run (their ok was
            # lost or slow): it rejects those copies and names the line it wants. Everything
            # before that line has arrived, so the copies in flight are done.
            self._after_timeout = False
            while self._inflight and self._inflight[0].number < number:
                if self._pop() is self._sync_sent:
                    self._sync_sent = None
                    self._send_sync()  # a fresh M105 proves the end
        if self._resend_from == number and now < self._resend_not_before:
            return  # a repeat from stale lines already on the wire
        if number >= self._next_number:
            if self._resend_from is not None and self._resend_from >= number:
                self._resend_from = None
            log.info("the printer has every line up to %d", number - 1)
            return
        oldest = self._history[0].number if self._history else self._next_number
        if number < oldest:
            self._on_fault(f"the printer asked to resend line {number}, which is no longer in the history")
            return
        entry = self._history[number - oldest]
        entry.resends += 1
        if entry.resends > self.settings.max_resends_per_line:
            self._on_fault(
                f"unreliable link: line {number} was resent {entry.resends - 1} times; check the "
                "USB cable, use a shorter one, and keep it away from the motor cables"
            )
            return
        self._drop_inflight(number)
        self._resend_from = number
        self._resend_not_before = now + self.settings.resend_settle_s
        self._emit("resend", f"resend from line {number}", number)

    def _on_fault(self, line: str, soft: bool = False) -> None:
        if self._fault is None:
            self._fault = _Fault(self._now + self.settings.error_grace_s, [line], soft)

    # ------------------------------------------------------------------------------- sending
    def _window_has_room(self, size: int) -> bool:
        s = self.settings
        return self._inflight_bytes + size <= s.window_bytes and len(self._inflight) < s.max_lines_in_flight

    def _transmit(self, entry: _Sent, resend: bool) -> None:
        self._out += entry.data
        self._inflight.append(entry)
        self._inflight_bytes += len(entry.data)
        self._resend_log.append(resend)
        if resend:
            self._lines_resent += 1
        else:
            self.progress.lines_sent += 1

    def _new_line(self, command: str, origin: str, job_line: JobLine | None = None) -> _Sent:
        # the line that waits for room is framed once, not on every look at the window
        cached = self._framed
        if (
            cached is not None
            and cached.number == self._next_number
            and cached.command == command
            and cached.origin == origin
            and cached.job_line is job_line
        ):
            return cached
        data = (frame(self._next_number, command) + "\n").encode("ascii", "replace")
        self._framed = _Sent(
            self._next_number, data, command, origin, job_line, self.settings.timeout_for(command)
        )
        return self._framed

    def _pump(self) -> None:
        if self._fault is not None or self.state in (PrinterState.DISCONNECTED, PrinterState.CONNECTING):
            return
        if self._resend_from is not None:
            if self._now < self._resend_not_before:
                return
            oldest = self._history[0].number
            while self._resend_from is not None:
                entry = self._history[self._resend_from - oldest]
                if not self._window_has_room(len(entry.data)):
                    return
                self._transmit(entry, resend=True)
                self._resend_from += 1
                if self._resend_from >= self._next_number:
                    self._resend_from = None
            self._maybe_drained()
        while self._fault is None:
            if self._control:
                command, origin = self._control[0]
                entry = self._new_line(command, origin)
                if not self._window_has_room(len(entry.data)):
                    return
                self._control.popleft()
            elif self._job is not None and self.state == PrinterState.PRINTING and not self._job_done_reading:
                line = self._peek_job()
                if line is None:
                    continue
                entry = self._new_line(line.command, "job", line)
                if not self._window_has_room(len(entry.data)):
                    return
                self._pending_job = None
            else:
                return
            if len(entry.data) > self.settings.window_bytes:
                self._on_fault(f"line too long for the printer's buffer: {entry.command[:40]}")
                return
            self._history.append(entry)
            if entry.origin == "sync":
                self._sync_sent = entry
            self._next_number += 1
            if self.sent_hook is not None:
                self.sent_hook(entry.number, entry.origin, entry.command)
            self._transmit(entry, resend=False)
            if entry.job_line is not None:
                self._modes = self._modes.after(entry.command)
            self._maybe_drained()

    def _peek_job(self) -> JobLine | None:
        """The next job line, read once and kept until it is sent."""
        if self._pending_job is not None:
            return self._pending_job
        try:
            self._pending_job = next(self._job)  # type: ignore[arg-type]
        except StopIteration:
            self._job_done_reading = True
            if self._job_read != self._job_expected:
                self._on_fault(
                    f"the G-code file changed while it was printed ({self._job_read} commands read, "
                    f"{self._job_expected} checked before the start): the job was stopped"
                )
                return None
            self._send_sync()
            return None
        self._job_read += 1
        return self._pending_job

    def _send_sync(self) -> None:
        """The final M105: its ``ok T:`` proves every line before it was done."""
        self._control.append(("M105", "sync"))

    # ---------------------------------------------------------------------------------- time
    def _check_time(self) -> None:
        now = self._now
        s = self.settings
        if self._fault is not None:
            if now >= self._fault.until:
                self._finish_fault()
            return
        if self._inflight:
            limit = max(e.timeout_s for e in self._inflight)
            if now - self._last_rx > limit:
                self._timeouts += 1
                self._last_rx = now
                oldest = self._inflight[0]
                if self._timeouts > s.max_timeouts:
                    self._on_fault(
                        f"the printer stopped answering: no reply for {limit:.0f} s, "
                        f"{s.max_timeouts} times, while it had '{oldest.command}' to do"
                    )
                    return
                log.warning("no reply for %.0f s; resending line %d", limit, oldest.number)
                self._emit("resend", f"timeout: resending line {oldest.number}", oldest.number)
                self._drop_inflight()
                self._resend_from = oldest.number
                self._resend_not_before = now
                self._after_timeout = True
        heating = any(e.command.startswith(("M109", "M190")) for e in self._inflight)
        polling_ok = (
            self.state in (PrinterState.READY, PrinterState.PRINTING, PrinterState.PAUSED)
            and not heating
            and not self._no_polls
            and not self._job_done_reading
            and self._resend_from is None
            and not any(e.command.startswith("M105") for e in self._inflight)
            and not any(c == "M105" for c, _ in self._control)
        )
        if polling_ok and now - self._last_poll >= s.temperature_interval_s:
            self._last_poll = now
            self._control.append(("M105", "poll"))
        if self._job is not None and now - self._last_progress_event >= s.progress_interval_s:
            self._last_progress_event = now
            self._emit("progress", "", self._clock.update(now, self._lines_resent).copy())
        if len(self._resend_log) >= s.min_lines_for_ratio:
            ratio = sum(self._resend_log) / len(self._resend_log)
            if ratio > s.max_resend_ratio:
                self._resend_log.clear()
                self._on_fault(
                    f"unreliable link: {ratio:.0%} of the last lines had to be resent; check the "
                    "USB cable and keep it away from the motor cables"
                )

    # ------------------------------------------------------------------------------- job end
    def _job_finished(self) -> None:
        """The final M105 was answered: every job line is done. Then heaters, fan and motors off
        (an upload is done: the printer now prints it from its card and must not be touched)."""
        self.progress.lines_acked = self.progress.lines_total

        def finished() -> None:
            self._end_job("finished", "every line was acknowledged", all_acknowledged=True)
            self._set_state(PrinterState.READY, "job finished")

        if self._job_upload is not None:
            finished()
            return
        for command in SAFE_STOP_COMMANDS:
            self._control.append((command, "control"))
        self._after_drain = finished

    def _end_job(self, outcome: str, message: str, all_acknowledged: bool = False) -> None:
        if self._job is None and self.outcome is not None:
            return
        self._clock.update(self._now, self._lines_resent)
        self._job = None
        self._job_upload = None
        self._pending_job = None
        self._sync_sent = None
        self._job_done_reading = False
        self._no_polls = False
        self.outcome = JobOutcome(outcome, message, all_acknowledged, self.progress.copy())
        self._emit("job-ended", message, self.outcome)

    def _finish_fault(self) -> None:
        fault, self._fault = self._fault, None
        assert fault is not None
        reason = " / ".join(dict.fromkeys(fault.lines))[:500]
        self._emit("error", reason)
        self._drop_inflight()
        self._resend_from = None
        self._control.clear()
        # heaters, fan and motors off, best effort: a halted firmware will not answer
        self._out += self._safe_stop_bytes()
        if self._job is not None or self.state in JOB_STATES:
            self._end_job("failed", f"the printer reported an error and the job was stopped: {reason}")
        self._set_state(PrinterState.ERROR, reason)

    # -------------------------------------------------------------------------------- events
    def _emit(self, kind: str, message: str = "", data: Any = None) -> None:
        self._events.append(PrinterEvent(kind, message, data))

    def _set_state(self, state: PrinterState, message: str = "") -> None:
        if state != self.state:
            self.state = state
            self._emit("state", message or state.value, state.value)
