"""Printing over USB: the serial protocol of the Ultimaker 2+ (Marlin), headless, in its own thread.

The sender keeps as many numbered lines in flight as fit in 127 unacknowledged bytes (the
firmware's 128-byte receive buffer drops bytes silently when full), streams the file and keeps only
a bounded resend history. The firmware is the authority on line numbers: every line it executes
passed ``N == last + 1`` and its checksum, so whatever the host's bookkeeping, each line runs once
and in order; the bookkeeping only governs flow:

- ``ok`` acknowledges the oldest line in flight; the ``ok`` that follows ``Resend:`` does not;
- an ``ok T:...`` (the reply to M105) proves that every line before that M105 is done, which
  corrects the count after a lost ``ok``;
- ``Resend: n`` means the firmware flushed its buffer: lines from ``n`` on are lost and are sent
  again after a short quiet time; repeats of the same request meanwhile are stale and ignored;
- silence longer than the timeout of the commands in flight (G28, M109 and M400 are silent for a
  long time; M109 status lines count as alive) re-sends the oldest line, and the firmware's answer
  resynchronises;
- a job is finished only when the final M105 is answered, i.e. every line was acknowledged.

Other threads (the UI, the CLI) call `PrinterConnection`'s controls and follow its events; the
callbacks run in the connection's thread and must return quickly.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import serial
import serial.tools.list_ports

from acetadesk.errors import PrintingError
from acetadesk.printing.gcode import JobLine, frame, iter_job_lines, reset_line_numbers
from acetadesk.printing.gcode_check import JobCheck, check_print_file
from acetadesk.printing.power import SleepInhibitor
from acetadesk.printing.simulator import register_url_handler

log = logging.getLogger(__name__)
register_url_handler()


SAFE_STOP_COMMANDS = ("M104 S0", "M140 S0", "M107", "M84")
"""Heaters off, fan off, motors off: sent on every way a job can end (the printer must never stay hot)."""

SAFE_STOP_BYTES = b"".join(c.encode() + b"\n" for c in SAFE_STOP_COMMANDS)
"""The same unnumbered (Marlin runs a line without ``N`` whatever its line counter says)."""


class PrinterConnectionError(PrintingError):
    """The printer cannot be reached, stopped answering, or the link is unreliable."""


class PrinterBusy(PrintingError):
    """The printer or the connection is doing something else (an SD print, another job)."""


@dataclass
class SenderSettings:
    """Timeouts, limits and moves of the sender; the defaults suit an Ultimaker 2+ on USB."""

    baudrate: int = 250000
    window_bytes: int = 127
    """Most unacknowledged bytes in flight: the receive buffer holds 128 and drops the rest."""
    max_lines_in_flight: int = 16
    read_timeout_s: float = 0.005
    """Granularity of the sender's loop (a blocking read returns as soon as a byte arrives)."""
    write_timeout_s: float = 5.0
    reset_wait_s: float = 4.0
    """Opening the port resets the board; wait this long for its ``start``."""
    handshake_timeout_s: float = 5.0
    move_timeout_s: float = 60.0
    """G0-G3 are acknowledged when queued; with a full planner that waits for a move to finish."""
    default_timeout_s: float = 30.0
    home_timeout_s: float = 180.0
    heat_timeout_s: float = 20.0
    """M109/M190 print a status line every second: this much silence is a real timeout."""
    long_timeout_s: float = 900.0
    """M400 (all moves done), G29: silent until done."""
    max_timeouts: int = 3
    """Timeouts in a row after which the printer is declared unresponsive."""
    resend_settle_s: float = 0.03
    """Quiet time after ``Resend:`` for stale lines still on the wire to arrive and be rejected."""
    max_resends_per_line: int = 10
    max_resend_ratio: float = 0.10
    resend_ratio_window: int = 1000
    min_lines_for_ratio: int = 200
    history_lines: int = 512
    temperature_interval_s: float = 5.0
    progress_interval_s: float = 0.25
    error_grace_s: float = 0.3
    """After a firmware error, collect this long the lines that explain it."""
    park_lift_mm: float = 10.0
    park_retract_mm: float = 5.0
    travel_feed_mm_min: float = 9000.0
    z_feed_mm_min: float = 600.0
    retract_feed_mm_min: float = 1500.0
    keep_awake: bool = True
    close_cancel_timeout_s: float = 30.0
    """``close()`` during a job cancels it safely first and waits this long for the cancel to end."""
    reconnect_timeout_s: float = 6.0
    """After a disconnect, how long to try to reopen the port and switch the heaters off."""

    def timeout_for(self, command: str) -> float:
        """How long the printer may stay silent while ``command`` is in flight."""
        head = command.split(None, 1)[0].upper() if command else ""
        if head in ("G0", "G1", "G2", "G3"):
            return self.move_timeout_s
        if head == "G28":
            return self.home_timeout_s
        if head in ("M109", "M190", "M116"):
            return self.heat_timeout_s
        if head in ("M400", "G29", "M600"):
            return self.long_timeout_s
        if head == "G4":
            m = re.search(r"([PS])(\d+\.?\d*)", command)
            dwell = 0.0 if not m else float(m.group(2)) / (1000.0 if m.group(1) == "P" else 1.0)
            return self.default_timeout_s + dwell
        return self.default_timeout_s


@dataclass(frozen=True)
class PortInfo:
    """A serial port the user can pick."""

    device: str
    description: str
    hwid: str
    likely_printer: bool


_PRINTER_VIDS = {0x2341, 0x2A03, 0x0403, 0x1A86, 0x16C0}  # Arduino (UM2's 16U2), FTDI, CH340, Teensy


def list_ports() -> list[PortInfo]:
    """USB serial ports with their names (without opening them: opening resets a printer)."""
    out = []
    for p in serial.tools.list_ports.comports():
        likely = (p.vid in _PRINTER_VIDS) or "ultimaker" in (p.description or "").lower()
        out.append(PortInfo(p.device, p.description or p.device, p.hwid or "", bool(likely)))
    return sorted(out, key=lambda p: (not p.likely_printer, p.device))


@dataclass
class Temperatures:
    """The last temperatures the printer reported (degrees C); targets may be unknown."""

    hotend: float | None = None
    hotend_target: float | None = None
    bed: float | None = None
    bed_target: float | None = None
    at: float = 0.0


_TEMP = re.compile(r"\b(T\d?|B):\s*(-?\d+(?:\.\d+)?)(?:\s*/\s*(-?\d+(?:\.\d+)?))?")


def parse_temperatures(line: str) -> Temperatures | None:
    """Temperatures in ``ok T:200.0 /200.0 B:60.0 /60.0``, ``T:21.3/ 0.0`` or ``T:200.0 E:0 W:?``."""
    found = _TEMP.findall(line)
    if not found:
        return None
    t = Temperatures(at=time.monotonic())
    for sensor, actual, target in found:
        if sensor.startswith("T") and t.hotend is None:
            t.hotend = float(actual)
            t.hotend_target = float(target) if target else None
        elif sensor == "B":
            t.bed = float(actual)
            t.bed_target = float(target) if target else None
    return t


_RECOVERABLE = (
    "checksum mismatch",
    "line number is not last line number",
    "no checksum with line number",
    "no line number with checksum",
    "format error",
    "expected line",
    "line number out of",
)
_FATAL_WORDS = (
    "mintemp",
    "maxtemp",
    "printer stopped",
    "kill() called",
    "printer halted",
    "thermal runaway",
    "heating failed",
    "stopped due to errors",
)


def classify_line(line: str) -> str:
    """What a printer line is: ``ok``, ``resend``, ``recoverable``, ``fatal``, ``start``, ``temperature``,
    ``busy`` or ``info``."""
    low = line.lower().strip()
    if low.startswith("ok"):
        return "ok"
    if low.startswith(("resend:", "rs ")) or low.startswith("rs:"):
        return "resend"
    if low.startswith("error:") or low.startswith("!!"):
        if any(word in low for word in _RECOVERABLE):
            return "recoverable"
        return "fatal"
    if any(word in low for word in _FATAL_WORDS):
        return "fatal"
    if low == "start":
        return "start"
    if low.startswith("echo:busy") or low == "wait":
        return "busy"
    if low.startswith("t:") or " t:" in low[:6]:
        return "temperature"
    return "info"


@dataclass
class FirmwareInfo:
    """The printer's answer to M115."""

    raw: str = ""
    fields: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """FIRMWARE_NAME (e.g. ``Marlin Ultimaker2; ...``)."""
        return self.fields.get("FIRMWARE_NAME", "unknown")


def parse_firmware(line: str) -> FirmwareInfo:
    """Split an M115 reply into its KEY:value fields."""
    keys = list(re.finditer(r"([A-Z_]{4,}):", line))
    fields = {}
    for i, m in enumerate(keys):
        end = keys[i + 1].start() if i + 1 < len(keys) else len(line)
        fields[m.group(1)] = line[m.end() : end].strip()
    return FirmwareInfo(line, fields)


@dataclass
class JobProgress:
    """Where a job stands."""

    lines_total: int = 0
    lines_acked: int = 0
    lines_sent: int = 0
    layer: int | None = None
    layer_count: int | None = None
    slicer_elapsed_s: float | None = None
    slicer_total_s: float | None = None
    elapsed_s: float = 0.0
    eta_s: float | None = None
    resends: int = 0
    resends_per_1000: float = 0.0

    @property
    def fraction(self) -> float:
        """Share of the lines acknowledged."""
        return self.lines_acked / self.lines_total if self.lines_total else 0.0


@dataclass
class JobOutcome:
    """How a job ended."""

    outcome: str
    """``finished``, ``cancelled``, ``failed`` or ``emergency-stop``."""
    message: str
    all_acknowledged: bool
    progress: JobProgress


@dataclass(frozen=True)
class PrinterEvent:
    """Something for a UI or the CLI: ``state``, ``temperature``, ``progress``, ``firmware``,
    ``resend``, ``message`` (a printer line), ``error`` or ``job-ended``."""

    kind: str
    message: str = ""
    data: Any = None


@dataclass
class _Sent:
    number: int
    data: bytes
    command: str
    origin: str  # job, control, poll, sync
    job_line: JobLine | None
    timeout_s: float
    resends: int = 0


class PrinterConnection:
    """A USB (or any pyserial URL) connection to a Marlin printer, with a job sender.

    ``connect()`` opens the port (the board resets), resets line numbers and reads M115; the
    sender thread then runs until ``close()``. ``start_job(path)`` streams a G-code file;
    ``pause()``, ``resume()``, ``cancel()``, ``emergency_stop()`` control it; ``wait()`` returns
    its `JobOutcome`; ``subscribe(callback)`` delivers `PrinterEvent` objects.
    """

    def __init__(
        self,
        port: str,
        baudrate: int | None = None,
        settings: SenderSettings | None = None,
        serial_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.port = port
        self.settings = settings or SenderSettings()
        if baudrate:
            self.settings.baudrate = baudrate
        self._factory = serial_factory or serial.serial_for_url
        self._ser: Any = None
        self._listeners: list[Callable[[PrinterEvent], None]] = []
        self._requests: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._closing = False
        self.state = "disconnected"
        self.firmware = FirmwareInfo()
        self.temperatures = Temperatures()
        self.progress = JobProgress()
        self._rxbuf = bytearray()
        self._next_number = 1
        self._inflight: deque[_Sent] = deque()
        self._inflight_bytes = 0
        self._history: deque[_Sent] = deque(maxlen=self.settings.history_lines)
        self._control: deque[tuple[str, str]] = deque()
        self._skip_ok = False
        self._resend_from: int | None = None
        self._resend_not_before = 0.0
        self._resend_log: deque[bool] = deque(maxlen=self.settings.resend_ratio_window)
        self._lines_resent = 0
        self._last_rx = time.monotonic()
        self._timeouts = 0
        self._last_poll = 0.0
        self._last_progress_event = 0.0
        self._job: Iterator[JobLine] | None = None
        self._job_path: Path | None = None
        self._job_upload: str | None = None
        self._job_expected = 0
        self._job_read = 0
        self._job_done_reading = False
        self._job_event = threading.Event()
        self._job_outcome: JobOutcome | None = None
        self._sync_sent: _Sent | None = None
        self._fatal: tuple[str, float] | None = None
        self._fatal_lines: list[str] = []
        self._after_drain: Callable[[], None] | None = None
        self._position_waiter: Callable[[dict[str, float]], None] | None = None
        self._saved: dict[str, Any] = {}
        self._modes = {"relative": False, "relative_e": False, "feed": None}
        self._job_started = 0.0
        self._paused_total = 0.0
        self._paused_at: float | None = None
        self._layer0_wall: float | None = None
        self._layer0_slicer: float | None = None
        self._inhibitor: SleepInhibitor | None = None
        self.sent_hook: Callable[[int, str, str], None] | None = None
        """Called in the sender thread with (line number, origin, command) for every new line."""

    # ---------------------------------------------------------------------------------- events
    def subscribe(self, callback: Callable[[PrinterEvent], None]) -> Callable[[], None]:
        """Follow the connection's events; returns a function that stops following."""
        self._listeners.append(callback)
        return lambda: self._listeners.remove(callback) if callback in self._listeners else None

    def _emit(self, kind: str, message: str = "", data: Any = None) -> None:
        event = PrinterEvent(kind, message, data)
        for callback in list(self._listeners):
            try:
                callback(event)
            except Exception:  # a listener's bug must not stop the print
                log.exception("printer event listener failed")

    def _set_state(self, state: str, message: str = "") -> None:
        if state != self.state:
            self.state = state
            self._emit("state", message or state, state)

    # ------------------------------------------------------------------------------ connection
    def connect(self) -> FirmwareInfo:
        """Open the port, wait for the board's reset, reset line numbers, read M115, start the sender."""
        if self._thread is not None:
            raise PrinterBusy("already connected")
        self._set_state("connecting", f"connecting to {self.port}")
        s = self.settings
        try:
            self._ser = self._factory(
                self.port, baudrate=s.baudrate, timeout=s.read_timeout_s, write_timeout=s.write_timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._set_state("disconnected")
            raise PrinterConnectionError(
                f"cannot open {self.port}: {exc}. Check the cable and that no other program "
                "(Cura, OctoPrint) holds the port"
            ) from exc
        try:
            self._wait_for_start()
            self._handshake()
        except BaseException:
            self._close_port()
            self._set_state("disconnected")
            raise
        self._thread = threading.Thread(target=self._loop, daemon=True, name="printer-sender")
        self._thread.start()
        self._set_state("ready")
        return self.firmware

    def _readline_blocking(self, deadline: float) -> str | None:
        while time.monotonic() < deadline:
            nl = self._rxbuf.find(b"\n")
            if nl >= 0:
                line = self._rxbuf[:nl].decode("ascii", "replace").strip()
                del self._rxbuf[: nl + 1]
                return line
            data = self._ser.read(self._ser.in_waiting or 1)
            if data:
                self._rxbuf += data
        return None

    def _wait_for_start(self) -> None:
        deadline = time.monotonic() + self.settings.reset_wait_s
        while True:
            line = self._readline_blocking(deadline)
            if line is None:
                return  # no reset (a network bridge, or an already running board)
            self._emit("message", line)
            if line.strip().lower() == "start":
                # the firmware prints a few more lines after start; let them pass
                quiet = time.monotonic() + 0.3
                while (more := self._readline_blocking(quiet)) is not None:
                    self._emit("message", more)
                return

    def _handshake(self) -> None:
        deadline = time.monotonic() + self.settings.handshake_timeout_s
        self._ser.write((reset_line_numbers() + "\n").encode())
        while True:
            line = self._readline_blocking(deadline)
            if line is None:
                raise PrinterConnectionError(
                    f"no answer from {self.port} at {self.settings.baudrate} baud; is it the printer, "
                    "switched on, and is the baud rate right (the UM2+ uses 250000)?"
                )
            self._emit("message", line)
            if classify_line(line) == "ok":
                break
        self._next_number = 1
        m115 = frame(1, "M115")
        self._ser.write((m115 + "\n").encode())
        self._next_number = 2
        deadline = time.monotonic() + self.settings.handshake_timeout_s
        while True:
            line = self._readline_blocking(deadline)
            if line is None:
                raise PrinterConnectionError(f"{self.port} did not answer M115 (firmware identity)")
            self._emit("message", line)
            if "FIRMWARE_NAME" in line:
                self.firmware = parse_firmware(line)
                self._emit("firmware", self.firmware.name, self.firmware)
            elif classify_line(line) == "ok":
                break
            elif classify_line(line) in ("resend", "recoverable"):
                raise PrinterConnectionError(f"{self.port}: the printer rejected the handshake ({line})")

    def close(self) -> None:
        """Stop the sender thread and close the port; a running job is first cancelled safely
        (heaters, fan and motors off), and if that does not end in time they are switched off
        unnumbered before the port closes."""
        active = self._job is not None and self._thread is not None and self._thread.is_alive()
        if active and self._thread is not threading.current_thread():
            try:
                self.cancel()
                self._job_event.wait(self.settings.close_cancel_timeout_s)
            except PrintingError:
                pass
        self._closing = True
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._thread = None
        if self._job is not None:
            self._write_safe_stop()
            self._end_job(
                "failed", "the connection was closed during the job; heaters and motors were switched off"
            )
        self._close_port()
        self._set_state("disconnected")

    def _write_safe_stop(self) -> bool:
        """Heaters, fan and motors off, unnumbered, past the queue (best effort: the port may be gone)."""
        if self._ser is None:
            return False
        try:
            if self._job_upload is not None:
                self._ser.write(b"M29\n")  # close the file on the card first, or the lines go into it
            self._ser.write(SAFE_STOP_BYTES)
            with contextlib.suppress(AttributeError):
                self._ser.flush()
            return True
        except (serial.SerialException, OSError):
            return False

    def _close_port(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._ser.close()
            self._ser = None

    # -------------------------------------------------------------------------------- controls
    def start_job(
        self,
        path: Path,
        upload_as: str | None = None,
        start_after_upload: bool = True,
        checked: JobCheck | None = None,
    ) -> None:
        """Stream a G-code file to the printer (RepRap/Marlin flavour) and print it.

        The file must prove it is a complete job first (`gcode_check.check_print_file`; pass its
        result as ``checked`` to skip a second pass over an unchanged file). With ``upload_as`` (an
        8.3 name) the file is written to the printer's SD card instead (M28 ... M29) and, if
        ``start_after_upload``, printed from there (M23, M24); any flavour.
        """
        path = Path(path)
        if checked is None or not checked.still_matches(path):
            checked = check_print_file(path, "usb" if upload_as is None else "sd-upload")
        summary = checked
        done = threading.Event()
        error: list[BaseException] = []

        def begin() -> None:
            try:
                extra = 0 if upload_as is None else (4 if start_after_upload else 2)
                if self.state not in ("ready",):
                    raise PrinterBusy(f"the printer is {self.state}; wait for it to be ready")
                self._job = _job_source(path, upload_as, start_after_upload)
                self._no_polls = upload_as is not None  # an M105 would be written into the file
                self._job_path = path
                self._job_read = 0
                self._job_upload = upload_as
                self._job_expected = summary.commands + extra
                self._job_done_reading = False
                self._job_outcome = None
                self._job_event.clear()
                self._sync_sent = None
                self.progress = JobProgress(
                    lines_total=summary.commands + extra,
                    layer_count=summary.layer_count,
                    slicer_total_s=summary.total_time_s,
                )
                self._lines_resent = 0
                self._resend_log.clear()
                self._job_started = time.monotonic()
                self._paused_total = 0.0
                self._layer0_wall = self._layer0_slicer = None
                self._modes = {"relative": False, "relative_e": False, "feed": None}
                if self.settings.keep_awake:
                    self._inhibitor = SleepInhibitor()
                    self._inhibitor.start()
                self._set_state("printing", f"printing {path.name}")
            except BaseException as exc:
                error.append(exc)
            finally:
                done.set()

        self._call(begin, done)
        if error:
            raise error[0]

    def _call(self, fn: Callable[[], None], done: threading.Event | None = None) -> None:
        if self._thread is None:
            raise PrinterConnectionError("not connected; connect() first")
        self._requests.put(fn)
        if done is not None and not done.wait(timeout=10):
            raise PrinterConnectionError("the sender thread does not respond")

    def pause(self) -> None:
        """Stop feeding the job, park the head (Z up, X/Y home); temperatures stay."""
        self._call(self._do_pause)

    def resume(self) -> None:
        """Bring the head back to where it was and go on."""
        self._call(self._do_resume)

    def cancel(self) -> None:
        """Stop the job safely: heaters and fan off, head parked, motors off."""
        self._call(self._do_cancel)

    def emergency_stop(self) -> None:
        """M112 now, past the queue: the firmware halts (it must be reset afterwards)."""
        self._call(self._do_emergency)

    def send(self, command: str) -> None:
        """Queue one command (e.g. from a console) when no job is running."""
        from acetadesk.printing.gcode import sanitize_command

        cmd = sanitize_command(command)
        if cmd is None:
            return

        def do() -> None:
            if self.state in ("printing", "pausing", "resuming", "cancelling"):
                self._emit("error", "a job is running; pause it before sending commands")
                return
            self._control.append((cmd, "control"))

        self._call(do)

    def wait(self, timeout: float | None = None) -> JobOutcome | None:
        """Wait for the running job to end; its outcome, or None on timeout."""
        if not self._job_event.wait(timeout):
            return None
        return self._job_outcome

    @property
    def health_per_1000(self) -> float:
        """Connection health: lines re-sent per 1,000 lines sent in this job."""
        return self.progress.resends_per_1000

    # --------------------------------------------------------------------------- sender thread
    def _loop(self) -> None:
        while not self._closing:
            try:
                data = self._ser.read(self._ser.in_waiting or 1)
                if data:
                    self._rxbuf += data
                    while (nl := self._rxbuf.find(b"\n")) >= 0:
                        line = self._rxbuf[:nl].decode("ascii", "replace").strip()
                        del self._rxbuf[: nl + 1]
                        if line:
                            self._handle_line(line)
                while not self._requests.empty():
                    self._requests.get_nowait()()
                self._pump()
                self._check_time()
            except (serial.SerialException, OSError) as exc:
                self._disconnected(exc)
                return
            except Exception as exc:  # a bug must end the job visibly, not hang it
                log.exception("printer sender failed")
                self._write_safe_stop()
                self._end_job(
                    "failed", f"internal error in the sender: {exc}; heaters and motors switched off"
                )
                self._set_state("error", str(exc))
                return

    def _disconnected(self, exc: BaseException) -> None:
        where = f" at line {self.progress.lines_acked} of {self.progress.lines_total}" if self._job else ""
        self._close_port()
        if self._job is not None or self.state in ("printing", "pausing", "paused", "resuming", "cancelling"):
            if self._reconnect_and_stop():
                after = "it was reconnected and its heaters, fan and motors switched off"
            else:
                after = "it could not be reached again and may still be hot: switch it off"
            self._end_job(
                "failed", f"the printer was disconnected{where} ({exc}); {after}; the job cannot be resumed"
            )
        self._set_state("disconnected", f"disconnected: {exc}")

    def _reconnect_and_stop(self) -> bool:
        """Reopen the port once it is back and switch heaters and motors off; True when the printer
        acknowledged. (Reopening resets a UM2, which alone turns its heaters off.)"""
        s = self.settings
        deadline = time.monotonic() + s.reconnect_timeout_s
        while not self._closing and time.monotonic() < deadline:
            try:
                self._ser = self._factory(
                    self.port, baudrate=s.baudrate, timeout=s.read_timeout_s, write_timeout=s.write_timeout_s
                )
            except (serial.SerialException, OSError, ValueError):
                time.sleep(0.2)
                continue
            try:
                self._rxbuf.clear()
                self._wait_for_start()
                self._ser.write(SAFE_STOP_BYTES)
                oks = 0
                answer_by = time.monotonic() + s.handshake_timeout_s
                while oks < len(SAFE_STOP_COMMANDS):
                    line = self._readline_blocking(answer_by)
                    if line is None:
                        return False
                    oks += classify_line(line) == "ok"
                return True
            except (serial.SerialException, OSError):
                return False
            finally:
                self._close_port()
        return False

    def _handle_line(self, line: str) -> None:
        self._last_rx = time.monotonic()
        kind = classify_line(line)
        if kind != "ok" or len(line) > 2:
            self._emit("message", line)
        if self._fatal is not None:
            self._fatal_lines.append(line)
            return
        if kind == "ok":
            self._timeouts = 0
            temps = parse_temperatures(line) if "T:" in line else None
            if temps is not None:
                self._set_temperatures(temps)
            if self._skip_ok:
                self._skip_ok = False
                return
            self._ack(temperature_reply=temps is not None)
        elif kind == "resend":
            m = re.search(r"(\d+)", line)
            self._skip_ok = True
            if m:
                self._on_resend(int(m.group(1)))
        elif kind == "temperature":
            temps = parse_temperatures(line)
            if temps is not None:
                self._set_temperatures(temps)
        elif kind == "fatal":
            self._on_fatal(line)
        elif kind == "start":
            self._on_fatal("the printer restarted (it said 'start') and is no longer printing this job")
        elif kind == "recoverable":
            pass  # the Resend that follows (if any) does the work
        elif line.startswith(("X:", "x:")) and self._position_waiter is not None:
            pos = {k: float(v) for k, v in re.findall(r"([XYZE]):\s*(-?\d+\.?\d*)", line.split("Count")[0])}
            waiter, self._position_waiter = self._position_waiter, None
            waiter(pos)

    def _set_temperatures(self, temps: Temperatures) -> None:
        t = self.temperatures
        t.hotend = temps.hotend if temps.hotend is not None else t.hotend
        t.bed = temps.bed if temps.bed is not None else t.bed
        t.hotend_target = temps.hotend_target if temps.hotend_target is not None else t.hotend_target
        t.bed_target = temps.bed_target if temps.bed_target is not None else t.bed_target
        t.at = temps.at
        self._emit("temperature", "", Temperatures(**vars(t)))

    def _pop(self) -> _Sent:
        entry = self._inflight.popleft()
        self._inflight_bytes -= len(entry.data)
        if entry.job_line is not None:
            self._job_line_done(entry.job_line)
        return entry

    def _ack(self, temperature_reply: bool) -> None:
        if not self._inflight:
            return  # a stray ok (e.g. from a line fragment after a flush)
        if temperature_reply:
            index = next((i for i, e in enumerate(self._inflight) if e.command.startswith("M105")), None)
            if index is not None:
                for _ in range(index + 1):
                    entry = self._pop()
                    if entry is self._sync_sent:
                        self._job_finished()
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

    _after_timeout = False

    def _on_resend(self, number: int) -> None:
        now = time.monotonic()
        if self._after_timeout:
            # After a timeout we re-sent lines the firmware may already have run (their ok was
            # lost or slow): it rejects those copies and names the line it wants. Everything
            # before that line has arrived, so the copies in flight are done.
            self._after_timeout = False
            while self._inflight and self._inflight[0].number < number:
                done = self._pop()
                if done is self._sync_sent:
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
            self._on_fatal(f"the printer asked to resend line {number}, which is no longer in the history")
            return
        entry = self._history[number - oldest]
        entry.resends += 1
        if entry.resends > self.settings.max_resends_per_line:
            self._on_fatal(
                f"unreliable link: line {number} was resent {entry.resends - 1} times; check the "
                "USB cable, use a shorter one, and keep it away from the motor cables"
            )
            return
        while self._inflight and self._inflight[-1].number >= number:
            lost = self._inflight.pop()
            self._inflight_bytes -= len(lost.data)
        self._resend_from = number
        self._resend_not_before = now + self.settings.resend_settle_s
        self._emit("resend", f"resend from line {number}", number)

    def _on_fatal(self, line: str) -> None:
        if self._fatal is None:
            self._fatal = (line, time.monotonic() + self.settings.error_grace_s)
            self._fatal_lines = [line]
            self._emit("error", line)

    def _window_has_room(self, size: int) -> bool:
        s = self.settings
        return self._inflight_bytes + size <= s.window_bytes and len(self._inflight) < s.max_lines_in_flight

    def _transmit(self, entry: _Sent, resend: bool) -> None:
        self._ser.write(entry.data)
        self._inflight.append(entry)
        self._inflight_bytes += len(entry.data)
        self._resend_log.append(resend)
        if resend:
            self._lines_resent += 1
        self.progress.lines_sent += 0 if resend else 1

    def _new_line(self, command: str, origin: str, job_line: JobLine | None = None) -> _Sent:
        data = (frame(self._next_number, command) + "\n").encode("ascii", "replace")
        entry = _Sent(self._next_number, data, command, origin, job_line, self.settings.timeout_for(command))
        return entry

    def _pump(self) -> None:
        if self._fatal is not None or self._ser is None:
            return
        now = time.monotonic()
        if self._resend_from is not None:
            if now < self._resend_not_before:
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
        while True:
            if self._control:
                command, origin = self._control[0]
                entry = self._new_line(command, origin)
                if not self._window_has_room(len(entry.data)):
                    return
                self._control.popleft()
            elif self._job is not None and self.state == "printing" and not self._job_done_reading:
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
                self._on_fatal(f"line too long for the printer's buffer: {entry.command[:40]}")
                return
            self._history.append(entry)
            if entry.origin == "sync":
                self._sync_sent = entry
            self._next_number += 1
            if self.sent_hook is not None:
                self.sent_hook(entry.number, entry.origin, entry.command)
            self._transmit(entry, resend=False)
            if entry.job_line is not None:
                self._track_modes(entry.command)
            self._maybe_drained()

    _pending_job: JobLine | None = None
    _no_polls = False

    def _peek_job(self) -> JobLine | None:
        """The next job line, read from the file once and kept until it is sent."""
        if self._pending_job is not None:
            return self._pending_job
        try:
            self._pending_job = next(self._job)  # type: ignore[arg-type]
        except StopIteration:
            self._job_done_reading = True
            if self._job_read != self._job_expected:
                self._on_fatal(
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

    def _track_modes(self, command: str) -> None:
        head = command.split(None, 1)[0]
        if head == "G90":
            self._modes["relative"] = False
        elif head == "G91":
            self._modes["relative"] = True
        elif head == "M82":
            self._modes["relative_e"] = False
        elif head == "M83":
            self._modes["relative_e"] = True
        if head in ("G0", "G1") and "F" in command:
            m = re.search(r"F(\d+\.?\d*)", command)
            if m:
                self._modes["feed"] = float(m.group(1))

    def _check_time(self) -> None:
        now = time.monotonic()
        s = self.settings
        if self._fatal is not None:
            if now >= self._fatal[1]:
                self._finish_fatal()
            return
        if self._inflight:
            limit = max(e.timeout_s for e in self._inflight)
            if now - self._last_rx > limit:
                self._timeouts += 1
                self._last_rx = now
                oldest = self._inflight[0]
                if self._timeouts > s.max_timeouts:
                    self._on_fatal(
                        f"the printer stopped answering: no reply for {limit:.0f} s, "
                        f"{s.max_timeouts} times, while it had '{oldest.command}' to do"
                    )
                    return
                log.warning("no reply for %.0f s; resending line %d", limit, oldest.number)
                self._emit("resend", f"timeout: resending line {oldest.number}", oldest.number)
                while self._inflight:
                    lost = self._inflight.pop()
                    self._inflight_bytes -= len(lost.data)
                self._resend_from = oldest.number
                self._resend_not_before = now
                self._after_timeout = True
        heating = any(e.command.startswith(("M109", "M190")) for e in self._inflight)
        polling_ok = (
            self.state in ("ready", "printing", "paused")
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
            self._update_progress(now)
            self._emit("progress", "", JobProgress(**vars(self.progress)))
        if len(self._resend_log) >= s.min_lines_for_ratio:
            ratio = sum(self._resend_log) / len(self._resend_log)
            if ratio > s.max_resend_ratio:
                self._resend_log.clear()
                self._on_fatal(
                    f"unreliable link: {ratio:.0%} of the last lines had to be resent; check the "
                    "USB cable and keep it away from the motor cables"
                )

    def _job_line_done(self, line: JobLine) -> None:
        p = self.progress
        p.lines_acked = line.index + 1
        if line.layer is not None and line.layer != p.layer:
            p.layer = line.layer
            if line.layer == 0 and self._layer0_wall is None:
                self._layer0_wall = time.monotonic()
                self._layer0_slicer = line.elapsed_s or 0.0
        p.slicer_elapsed_s = line.elapsed_s

    def _update_progress(self, now: float) -> None:
        p = self.progress
        paused = self._paused_total + ((now - self._paused_at) if self._paused_at else 0.0)
        p.elapsed_s = now - self._job_started - paused
        p.resends = self._lines_resent
        p.resends_per_1000 = 1000.0 * self._lines_resent / p.lines_sent if p.lines_sent else 0.0
        total = p.slicer_total_s
        if total is None:
            p.eta_s = None
            return
        done = p.slicer_elapsed_s
        if done is None or self._layer0_wall is None or done <= (self._layer0_slicer or 0.0):
            p.eta_s = total - (done or 0.0)
            return
        wall = now - self._layer0_wall - paused
        ratio = wall / (done - (self._layer0_slicer or 0.0))
        p.eta_s = max(0.0, (total - done) * min(max(ratio, 0.25), 4.0))

    # -------------------------------------------------------------------------------- job end
    def _job_finished(self) -> None:
        """The final M105 was answered: every job line is done. Then heaters, fan and motors off
        (an upload is done: the printer now prints it from its card and must not be touched)."""
        self._update_progress(time.monotonic())
        self.progress.lines_acked = self.progress.lines_total

        def finished() -> None:
            self._end_job("finished", "every line was acknowledged", all_acknowledged=True)
            self._set_state("ready", "job finished")

        if self._job_upload is not None:
            finished()
            return
        for command in SAFE_STOP_COMMANDS:
            self._control.append((command, "control"))
        self._after_drain = finished

    def _end_job(self, outcome: str, message: str, all_acknowledged: bool = False) -> None:
        if self._job is None and self._job_outcome is not None:
            return
        self._update_progress(time.monotonic())
        self._job = None
        self._job_upload = None
        self._pending_job = None
        self._sync_sent = None
        self._job_done_reading = False
        self._no_polls = False
        if self._inhibitor is not None:
            self._inhibitor.stop()
            self._inhibitor = None
        self._job_outcome = JobOutcome(outcome, message, all_acknowledged, JobProgress(**vars(self.progress)))
        self._emit("job-ended", message, self._job_outcome)
        self._job_event.set()

    def _finish_fatal(self) -> None:
        reason = " / ".join(dict.fromkeys(self._fatal_lines))[:500]
        self._fatal = None
        self._inflight.clear()
        self._inflight_bytes = 0
        self._resend_from = None
        self._control.clear()
        # heaters, fan and motors off, best effort: a halted firmware will not answer
        self._write_safe_stop()
        if self._job is not None or self.state in ("printing", "paused", "pausing", "resuming", "cancelling"):
            self._end_job("failed", f"the printer reported an error and the job was stopped: {reason}")
        self._set_state("error", reason)

    # ------------------------------------------------------------------------ pause / resume
    def _do_pause(self) -> None:
        if self.state != "printing":
            self._emit("error", f"cannot pause: the printer is {self.state}")
            return
        self._set_state("pausing")
        self._paused_at = time.monotonic()
        self._control.append(("M400", "control"))
        self._control.append(("M114", "control"))

        def got_position(pos: dict[str, float]) -> None:
            self._saved = {"pos": pos, **self._modes}
            s = self.settings
            for cmd in (
                "G91",
                f"G1 E-{s.park_retract_mm:g} F{s.retract_feed_mm_min:g}",
                f"G1 Z{s.park_lift_mm:g} F{s.z_feed_mm_min:g}",
                "G90",
                "G28 X0 Y0",
            ):
                self._control.append((cmd, "control"))
            self._after_drain = lambda: self._set_state("paused", "paused: head parked, heaters on")

        def no_position() -> None:
            if self._position_waiter is got_position:
                self._position_waiter = None
                log.warning("the printer did not report its position; pausing without parking")
                self._saved = {"pos": {}, **self._modes}
                self._set_state("paused", "paused (position unknown: the head was not parked)")

        self._position_waiter = got_position
        self._after_drain = no_position

    def _do_resume(self) -> None:
        if self.state != "paused":
            self._emit("error", f"cannot resume: the printer is {self.state}")
            return
        s = self.settings
        pos = self._saved.get("pos", {})
        self._set_state("resuming")
        if not pos:  # not parked: go on where it stands
            self._after_drain = lambda: self._set_state("printing", "resumed")
            self._maybe_drained()
            return
        seq = ["G90"]
        if "X" in pos and "Y" in pos:
            seq.append(f"G1 X{pos['X']:.3f} Y{pos['Y']:.3f} F{s.travel_feed_mm_min:g}")
        if "Z" in pos:
            seq.append(f"G1 Z{pos['Z']:.3f} F{s.z_feed_mm_min:g}")
        seq += ["G91", f"G1 E{s.park_retract_mm:g} F{s.retract_feed_mm_min:g}", "G90"]
        if "E" in pos:
            seq.append(f"G92 E{pos['E']:.5f}")
        if self._saved.get("relative_e"):
            seq.append("M83")
        if self._saved.get("relative"):
            seq.append("G91")
        if self._saved.get("feed"):
            seq.append(f"G1 F{self._saved['feed']:g}")
        for cmd in seq:
            self._control.append((cmd, "control"))

        def resumed() -> None:
            if self._paused_at is not None:
                self._paused_total += time.monotonic() - self._paused_at
                self._paused_at = None
            self._set_state("printing", "resumed")

        self._after_drain = resumed

    def _do_cancel(self) -> None:
        if self._job is None:
            return
        self._set_state("cancelling")
        self._job_done_reading = True  # no more job lines
        self._pending_job = None
        self._control.clear()
        self._position_waiter = None
        s = self.settings
        if self._job_upload is not None:
            # close the half-written file on the card and delete it, so that it cannot be printed
            for cmd in ("M29", f"M30 {self._job_upload}", *SAFE_STOP_COMMANDS):
                self._control.append((cmd, "control"))
            self._after_drain = lambda: (
                self._end_job("cancelled", "upload cancelled: the partial file was deleted from the card"),
                self._set_state("ready", "upload cancelled"),
            )
            return
        for cmd in (
            "M104 S0",
            "M140 S0",
            "M107",
            "G91",
            f"G1 E-2 F{s.retract_feed_mm_min:g}",
            f"G1 Z{s.park_lift_mm:g} F{s.z_feed_mm_min:g}",
            "G90",
            "G28 X0 Y0",
            "M84",
        ):
            self._control.append((cmd, "control"))

        def cancelled() -> None:
            self._end_job("cancelled", "cancelled: heaters and fan off, head parked, motors off")
            self._set_state("ready", "job cancelled")

        self._after_drain = cancelled

    def _do_emergency(self) -> None:
        try:
            if self._ser is not None:
                self._ser.write(b"M112\n")  # unnumbered: Marlin acts on it as soon as it reads it
        except (serial.SerialException, OSError):
            pass
        self._control.clear()
        self._inflight.clear()
        self._inflight_bytes = 0
        self._resend_from = None
        self._end_job(
            "emergency-stop",
            "emergency stop (M112): the printer halted; switch it off and on before using it again",
        )
        self._set_state("error", "emergency stop")


def _job_source(path: Path, upload_as: str | None, start: bool) -> Iterator[JobLine]:
    """The job's lines; for an SD upload wrapped in M28/M29 (and M23/M24 to start it)."""
    if upload_as is None:
        yield from iter_job_lines(path)
        return
    index = 0
    yield JobLine(index, 0, f"M28 {upload_as}", None, None)
    for line in iter_job_lines(path):
        index += 1
        yield JobLine(index, line.source_line, line.command, None, None)
    tail = ["M29"] + ([f"M23 {upload_as}", "M24"] if start else [])
    for command in tail:
        index += 1
        yield JobLine(index, 0, command, None, None)
