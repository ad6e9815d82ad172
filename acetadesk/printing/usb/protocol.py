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
  quiet time; the same request repeated meanwhile (stale lines draining) is ignored, and so is a
  request for a line the printer has already shown it has (a reply to an older line, never a reason
  to send lines it ran again);
- an ``Error:`` line followed by ``Resend:`` is a transmission error, whatever its words; an
  ``Error:`` without a resend, or one naming a fault (MINTEMP, kill()), stops the job;
- silence longer than the timeout of the commands in flight re-sends the oldest line; any line is a
  sign of life (the ``T:... E:0 W:?`` lines of a heat-up, ``busy:``), so a heat-up is never silence;
- the firmware reads nothing while it heats up (M109/M190) or homes: a cancel then resets the board
  (`reset_wanted`: the driver pulses DTR, which restarts an Ultimaker 2+ with its heaters, fan and
  motors off), as does a cancel that has not ended in ``cancel_reset_after_s`` and an emergency stop
  the firmware did not confirm; the board's ``start`` ends the cancel, and the line numbers are reset
  (``N0 M110``) at once;
- a job is finished only when the final M105 is answered (every line acknowledged), after which
  heaters, fan and motors are switched off; every other way a job ends switches them off too.

Long because: one state machine (flow control, resends, timeouts, pause, resume, cancel, the board
reset) whose parts all read and change the same queue of lines in flight and its history; split in
two, each half would reach into the other's privates.
"""

from __future__ import annotations

import enum
import logging
import re
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from acetadesk.base.errors import PrintingError
from acetadesk.printing.gcode import JobLine, frame, reset_line_numbers
from acetadesk.printing.usb import head_moves
from acetadesk.printing.usb.head_moves import SAFE_STOP_COMMANDS, ModalState, ParkedHead
from acetadesk.printing.usb.job_progress import JobClock, JobProgress
from acetadesk.printing.usb.marlin import (
    LineKind,
    Temperatures,
    classify_line,
    command_head,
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


HEAT_WAITS = ("M109", "M190", "M116")
"""Commands during which the firmware waits for a heater and reads nothing else (Marlin 1.x)."""


@dataclass
class _Reset:
    """A board reset the protocol asked for (a DTR pulse), and where it stands."""

    reason: str
    """``cancel``, ``emergency`` or ``fault``: what to finish once the board is back."""
    why: str
    pulse_at: float
    """When to pulse (an emergency stop first gives M112 a moment to be confirmed)."""
    pulsed_at: float | None = None
    started_at: float | None = None
    """When the board said ``start``."""
    numbered: bool = False
    """``N0 M110 N0`` sent: its ``ok`` completes the reset."""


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
        self._printer_has = 0
        """The highest line number the printer has shown it received (an ``ok``, a ``Resend:``)."""
        self._reset: _Reset | None = None
        self._reset_failed = False
        self._cancel_started: float | None = None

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

    @property
    def reset_wanted(self) -> bool:
        """True when the driver should reset the board now (pulse DTR) and then call `reset_pulsed`."""
        r = self._reset
        return r is not None and r.pulsed_at is None and self._now >= r.pulse_at

    @property
    def resetting(self) -> bool:
        """True from a reset's request until the board is back with its line numbers reset."""
        return self._reset is not None

    @property
    def heating_up(self) -> bool:
        """True while the firmware waits for a heater (M109/M190): it reads nothing else meanwhile."""
        return bool(self._inflight) and command_head(self._inflight[0].command) in HEAT_WAITS

    # ---------------------------------------------------------------------------- connection
    def connected(self, next_number: int, now: float) -> None:
        """The handshake is done (line numbers reset, M115 read): ready for jobs."""
        self._now = now
        self._next_number = next_number
        self._printer_has = next_number - 1
        self._last_rx = now
        self._set_state(PrinterState.READY)

    def connecting(self, message: str) -> None:
        """The port is being opened."""
        self._set_state(PrinterState.CONNECTING, message)

    def disconnected(self, reason: str, after: str | None = None) -> None:
        """The port is gone; ``after`` says what was done about a running job (reconnected?)."""
        p = self.progress
        self._reset = None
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
        """Stop the job safely: heaters and fan off, head parked, motors off. During a heat-up (the
        firmware reads nothing until it is hot) the board is reset instead, which stops it at once."""
        self._now = now
        if self._job is None or self.state == PrinterState.CANCELLING:
            return
        heating = self.heating_up
        self._set_state(PrinterState.CANCELLING)
        self._cancel_started = now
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
        elif heating:
            self._request_reset("cancel", "it was heating up, and reads nothing until it is hot")
        else:
            self._queue_cancel_moves()
        self._pump()

    def _queue_cancel_moves(self) -> None:
        for cmd in head_moves.cancel_moves(self.settings):
            self._control.append((cmd, "control"))

        def cancelled() -> None:
            self._end_job("cancelled", "cancelled: heaters and fan off, head parked, motors off")
            self._set_state(PrinterState.READY, "job cancelled")

        self._after_drain = cancelled

    def emergency_stop(self, now: float) -> None:
        """M112 now, unnumbered, past the queue: the firmware halts (it must be reset afterwards).
        A firmware busy heating up reads nothing, M112 included: unless it confirms the halt at once,
        the board is reset (heaters, fan and motors off)."""
        self._now = now
        heating = self.heating_up
        self._out += b"M112\n"  # Marlin acts on it as soon as it reads it
        self._control.clear()
        self._drop_inflight()
        self._resend_from = None
        self._after_drain = None
        self._end_job(
            "emergency-stop",
            "emergency stop (M112): the printer halted; switch it off and on before using it again",
        )
        self._set_state(PrinterState.ERROR, "emergency stop")
        if self._job_upload is None:
            delay = 0.0 if heating else self.settings.estop_confirm_s
            why = "it was heating up and could not read M112" if heating else "it did not confirm M112"
            self._request_reset("emergency", why, delay)

    # ------------------------------------------------------------------------------ board reset
    def _request_reset(self, reason: str, why: str, delay: float = 0.0) -> None:
        if self._reset is None or self._reset.reason == "emergency":
            self._reset = _Reset(reason, why, self._now + delay)
            log.warning("resetting the printer: %s", why)

    def reset_pulsed(self, now: float) -> None:
        """The driver pulsed DTR (the board restarts, and says ``start`` when it is back)."""
        self._now = now
        if self._reset is not None:
            self._reset.pulsed_at = now
            self._emit("message", f"resetting the printer: {self._reset.why}")

    def _board_started(self) -> None:
        """The board restarted as asked: what was in flight is gone, its heaters, fan and motors are
        off (a cancel has ended); its line numbers are reset at once (its start-up lines pass)."""
        r = self._reset
        assert r is not None
        r.started_at = self._now
        self._inflight.clear()
        self._inflight_bytes = 0
        self._history.clear()
        self._control.clear()
        self._resend_from = None
        self._skip_ok = False
        self._fault = None
        self._sync_sent = None
        self._after_drain = None
        self._timeouts = 0
        off = Temperatures(hotend_target=0.0, bed_target=0.0, at=self._now)
        self._set_temperatures(off)
        if r.reason == "cancel":
            self._end_job(
                "cancelled",
                f"cancelled: heaters, fan and motors off (the printer was reset to stop at once: "
                f"{r.why}; the head was not parked)",
            )
        self._number_after_reset()

    def _number_after_reset(self) -> None:
        r = self._reset
        assert r is not None
        r.numbered = True
        entry = _Sent(
            0,
            (reset_line_numbers() + "\n").encode(),
            "M110 N0",
            "reset",
            None,
            self.settings.default_timeout_s,
        )
        self._next_number = 1
        self._printer_has = 0
        self._history.clear()
        self._history.append(entry)
        self._transmit(entry, resend=False)
        self.progress.lines_sent -= 1  # not a line of the job

    def _reset_done(self) -> None:
        """The board is back and numbered from 1: finish what asked for the reset."""
        r, self._reset = self._reset, None
        assert r is not None
        self._history.clear()
        if r.reason == "cancel":
            self._set_state(PrinterState.READY, "job cancelled (the printer was reset)")
        elif r.reason == "emergency":
            self._emit(
                "state",
                "emergency stop: the printer was reset (heaters, fan and motors off); check it, then "
                "connect again",
                self.state.value,
            )
        else:
            self._emit("state", "the printer was reset (heaters, fan and motors off)", self.state.value)

    def _reset_timed_out(self) -> None:
        """No ``start`` after the pulse: this port cannot reset the board (a network bridge, a
        board without auto-reset). Fall back to the numbered stop, which runs once it reads again."""
        r, self._reset = self._reset, None
        assert r is not None
        self._reset_failed = True
        message = (
            "the printer could not be reset from here; it stops as soon as it reads again (after "
            "its heat-up): switch it off to stop it now"
        )
        self._emit("error", message)
        if r.reason == "cancel" and self._job is not None:
            self._queue_cancel_moves()

    # ----------------------------------------------------------------------------- receiving
    def _handle_line(self, line: str) -> None:
        self._last_rx = self._now
        kind = classify_line(line)
        if kind != LineKind.OK or len(line) > 2:
            self._emit("message", line)
        if kind in (LineKind.TEMPERATURE, LineKind.BUSY):
            self._timeouts = 0  # a heat-up's report, "busy: processing": alive, only slow
        r = self._reset
        if r is not None:
            if r.pulsed_at is not None and r.started_at is None and kind == LineKind.START:
                self._board_started()
                return
            if r.started_at is not None and kind != LineKind.OK:
                return  # what the board prints while it starts
            if r.reason == "emergency" and r.pulsed_at is None and kind == LineKind.FATAL:
                self._reset = None  # the firmware read M112 and halted: no reset needed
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

    def _note_target(self, command: str) -> None:
        """A heater's new target as it is sent (the reports of a heat-up carry none)."""
        head = command_head(command)
        if head not in ("M104", "M109", "M140", "M190"):
            return
        m = re.search(r"\b[SR](-?\d+(?:\.\d+)?)", command)
        target = float(m.group(1)) if m else 0.0 if head in ("M104", "M140") else None
        if target is None:
            return
        hot = head in ("M104", "M109")
        t = Temperatures(
            hotend_target=target if hot else None, bed_target=None if hot else target, at=self._now
        )
        self.temperatures = self.temperatures.merged(t)
        self._emit("temperature", "", Temperatures(**vars(self.temperatures)))

    def _set_temperatures(self, temps: Temperatures) -> None:
        self.temperatures = self.temperatures.merged(temps)
        self._emit("temperature", "", Temperatures(**vars(self.temperatures)))

    def _pop(self) -> _Sent:
        entry = self._inflight.popleft()
        self._inflight_bytes -= len(entry.data)
        self._printer_has = max(self._printer_has, entry.number)
        if entry.job_line is not None:
            self._clock.line_done(entry.job_line, self._now)
        if entry.origin == "reset" and self._reset is not None:
            self._reset_done()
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
        if number <= self._printer_has:
            # The printer asks for the line after the last one it has; it has shown it has a later
            # one, so this answers an older line (a copy sent after a timeout, a reply delayed on
            # the wire): sending lines it already ran again would only draw more of these.
            log.info(
                "ignored a stale resend request for line %d: the printer has every line up to %d",
                number,
                self._printer_has,
            )
            return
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
        self._printer_has = max(self._printer_has, number - 1)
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
        if (
            self._fault is not None
            or self._reset is not None
            or self.state in (PrinterState.DISCONNECTED, PrinterState.CONNECTING)
        ):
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
            self._note_target(entry.command)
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
        r = self._reset
        if r is not None and not r.numbered:
            if r.pulsed_at is not None and now - r.pulsed_at > s.reset_wait_s:
                self._reset_timed_out()
            return
        if (
            self.state == PrinterState.CANCELLING
            and self._reset is None
            and not self._reset_failed
            and self._job_upload is None
            and self._cancel_started is not None
            and now - self._cancel_started > s.cancel_reset_after_s
        ):
            self._request_reset("cancel", f"the stop had not ended after {s.cancel_reset_after_s:.0f} s")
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
        heating = self.heating_up
        self._drop_inflight()
        self._resend_from = None
        self._control.clear()
        # heaters, fan and motors off, best effort: a halted firmware will not answer
        self._out += self._safe_stop_bytes()
        if self._job is not None or self.state in JOB_STATES:
            self._end_job("failed", f"the printer reported an error and the job was stopped: {reason}")
        self._set_state(PrinterState.ERROR, reason)
        if heating and not any(is_fatal_words(line) for line in fault.lines):
            # a firmware still heating up reads none of the stop: restart it (heaters off)
            self._request_reset("fault", "the printer was heating up when it failed")

    # -------------------------------------------------------------------------------- events
    def _emit(self, kind: str, message: str = "", data: Any = None) -> None:
        self._events.append(PrinterEvent(kind, message, data))

    def _set_state(self, state: PrinterState, message: str = "") -> None:
        if state != self.state:
            self.state = state
            self._emit("state", message or state.value, state.value)
