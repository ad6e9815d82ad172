"""Printing over USB: the thread that drives `protocol.PrinterProtocol` over a serial port.

`PrinterConnection` opens the port (which resets an Ultimaker 2+), waits for the board, resets the
line numbers and reads M115, then runs one thread that moves bytes between the port and the
protocol, tells it the time, and hands its events to the listeners. The protocol itself (flow
control, resends, timeouts, pause/resume/cancel, the end of a job) has no I/O: see `protocol`.
Other threads (the UI, the CLI) call the controls, which run in the connection's thread; the
listeners run there too and must return quickly.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import serial

from acetadesk.base.errors import PrintingError
from acetadesk.printing.gcode import job_source, sanitize_command
from acetadesk.printing.gcode_check import JobCheck, check_print_file
from acetadesk.printing.usb.handshake import HandshakeError, LineReader, handshake
from acetadesk.printing.usb.head_moves import SAFE_STOP_COMMANDS
from acetadesk.printing.usb.job_progress import JobProgress
from acetadesk.printing.usb.marlin import (
    FirmwareInfo,
    Temperatures,
    classify_line,
    parse_firmware,
    parse_temperatures,
)
from acetadesk.printing.usb.ports import PortInfo, list_ports
from acetadesk.printing.usb.power import SleepInhibitor
from acetadesk.printing.usb.protocol import (
    SAFE_STOP_BYTES,
    JobOutcome,
    PrinterBusy,
    PrinterEvent,
    PrinterProtocol,
    PrinterState,
)
from acetadesk.printing.usb.sender_settings import SenderSettings

__all__ = [
    "SAFE_STOP_COMMANDS",
    "FirmwareInfo",
    "JobOutcome",
    "JobProgress",
    "PortInfo",
    "PrinterBusy",
    "PrinterConnection",
    "PrinterConnectionError",
    "PrinterEvent",
    "PrinterState",
    "SenderSettings",
    "Temperatures",
    "classify_line",
    "list_ports",
    "parse_firmware",
    "parse_temperatures",
]

log = logging.getLogger(__name__)

_in_use: dict[str, PrinterConnection] = {}
_in_use_lock = threading.Lock()


def port_key(port: str) -> str:
    """What names one device: a simulated printer by its name (its options aside), else the port."""
    port = port.strip()
    if port.lower().startswith("um2sim://"):
        return "um2sim://" + port[len("um2sim://") :].split("?", 1)[0].strip("/").lower()
    return port


class PrinterConnectionError(PrintingError):
    """The printer cannot be reached, stopped answering, or the link is unreliable."""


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
        if port.startswith("um2sim://"):
            # kept for callers that do not register the simulator themselves (see simulator.register)
            from acetadesk.printing import simulator

            simulator.register()
        self._factory = serial_factory or serial.serial_for_url
        self._ser: Any = None
        self._listeners: list[Callable[[PrinterEvent], None]] = []
        self._requests: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._closing = False
        self.protocol = PrinterProtocol(self.settings, time.monotonic())
        self.firmware = FirmwareInfo()
        self._job_event = threading.Event()
        self._job_outcome: JobOutcome | None = None
        self._inhibitor: SleepInhibitor | None = None

    # ------------------------------------------------------------------------- what it shows
    @property
    def state(self) -> str:
        """``disconnected``, ``connecting``, ``ready``, ``printing``, ... (a `PrinterState` value)."""
        return self.protocol.state.value

    @property
    def progress(self) -> JobProgress:
        """Where the current (or last) job stands."""
        return self.protocol.progress

    @property
    def temperatures(self) -> Temperatures:
        """The last temperatures the printer reported."""
        return self.protocol.temperatures

    @property
    def parked_position(self) -> dict[str, float]:
        """Where the head was when the job was paused (empty when not known or not paused)."""
        return dict(self.protocol.parked.position) if self.protocol.parked else {}

    @property
    def health_per_1000(self) -> float:
        """Connection health: lines re-sent per 1,000 lines sent in this job."""
        return self.protocol.progress.resends_per_1000

    @property
    def sent_hook(self) -> Callable[[int, str, str], None] | None:
        """Called in the sender thread with (line number, origin, command) for every new line."""
        return self.protocol.sent_hook

    @sent_hook.setter
    def sent_hook(self, hook: Callable[[int, str, str], None] | None) -> None:
        self.protocol.sent_hook = hook

    # -------------------------------------------------------------------------------- events
    def subscribe(self, callback: Callable[[PrinterEvent], None]) -> Callable[[], None]:
        """Follow the connection's events; returns a function that stops following."""
        self._listeners.append(callback)
        return lambda: self._listeners.remove(callback) if callback in self._listeners else None

    def _emit(self, event: PrinterEvent) -> None:
        if event.kind == "job-ended" and self._inhibitor is not None:
            self._inhibitor.stop()
            self._inhibitor = None
        for callback in list(self._listeners):
            try:
                callback(event)
            except Exception:  # a listener's bug must not stop the print
                log.exception("printer event listener failed")
        if event.kind == "job-ended":
            self._job_outcome = event.data
            self._job_event.set()

    def _flush(self) -> None:
        """Write what the protocol has to send and deliver its events."""
        data = self.protocol.data_to_send()
        try:
            if data and self._ser is not None:
                self._ser.write(data)
        finally:
            for event in self.protocol.events():
                self._emit(event)

    # ------------------------------------------------------------------------------ connection
    def connect(self) -> FirmwareInfo:
        """Open the port, wait for the board's reset, reset line numbers, read M115, start the sender."""
        if self._thread is not None:
            raise PrinterBusy("already connected")
        self._hold_port()
        self.protocol.connecting(f"connecting to {self.port}")
        self._flush()
        try:
            self._ser = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._release_port()
            self.protocol.disconnected(str(exc))
            self._flush()
            raise PrinterConnectionError(
                f"cannot open {self.port}: {exc}. Check the cable and that no other program "
                "(Cura, OctoPrint) holds the port"
            ) from exc
        reader = LineReader(self._ser, self._message)
        try:
            reader.wait_for_start(self.settings.reset_wait_s)
            where = f"{self.port} at {self.settings.baudrate} baud"
            self.firmware = handshake(reader, self.settings.handshake_timeout_s, where)
        except BaseException as exc:
            self._close_port()
            self._release_port()
            self.protocol.disconnected("the handshake failed")
            self._flush()
            if isinstance(exc, HandshakeError):
                raise PrinterConnectionError(str(exc)) from exc
            raise
        self._emit(PrinterEvent("firmware", self.firmware.name, self.firmware))
        self.protocol.connected(next_number=2, now=time.monotonic())
        self._flush()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="printer-sender")
        self._thread.start()
        return self.firmware

    def _message(self, line: str) -> None:
        self._emit(PrinterEvent("message", line))

    def _hold_port(self) -> None:
        """One connection per printer in this program: two readers of one port would each take
        half of the printer's replies (issue 19: every resend and timeout of the window came from a
        second Connect on the same port)."""
        key = port_key(self.port)
        with _in_use_lock:
            holder = _in_use.get(key)
            if holder is not None and holder is not self:
                raise PrinterBusy(
                    f"{self.port} is already connected in this program: use that connection, or "
                    "disconnect it first"
                )
            _in_use[key] = self

    def _release_port(self) -> None:
        with _in_use_lock:
            if _in_use.get(port_key(self.port)) is self:
                del _in_use[port_key(self.port)]

    def _open(self) -> Any:
        s = self.settings
        options: dict[str, Any] = {}
        if self._factory is serial.serial_for_url:
            options["exclusive"] = True  # POSIX: a lock, so that no other program reads it too
        return self._factory(
            self.port,
            baudrate=s.baudrate,
            timeout=s.read_timeout_s,
            write_timeout=s.write_timeout_s,
            **options,
        )

    def close(self) -> None:
        """Stop the sender thread and close the port; a running job is first cancelled safely
        (heaters, fan and motors off), and if that does not end in time they are switched off
        unnumbered before the port closes."""
        alive = self._thread is not None and self._thread.is_alive()
        if alive and self.protocol.job_active and self._thread is not threading.current_thread():
            with contextlib.suppress(PrintingError):
                self.cancel()
                self._job_event.wait(self.settings.close_cancel_timeout_s)
        self._closing = True
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._thread = None
        self.protocol.closed_during_job()
        with contextlib.suppress(serial.SerialException, OSError):
            self._flush()
        self._close_port()
        self._release_port()
        self.protocol.disconnected("closed")
        self._flush()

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
        extra = 0 if upload_as is None else (4 if start_after_upload else 2)

        def begin() -> None:
            self._job_outcome = None
            self._job_event.clear()
            self.protocol.start_job(
                job_source(path, upload_as, start_after_upload),
                time.monotonic(),
                expected_lines=checked.commands + extra,
                layer_count=checked.layer_count,
                slicer_total_s=checked.total_time_s,
                upload_as=upload_as,
                name=path.name,
            )
            if self.settings.keep_awake:
                self._inhibitor = SleepInhibitor()
                self._inhibitor.start()

        self._call(begin, wait=True)

    def _call(self, fn: Callable[[], None], wait: bool = False) -> None:
        """Run ``fn`` in the sender thread; with ``wait``, wait for it and raise what it raised."""
        if self._thread is None:
            raise PrinterConnectionError("not connected; connect() first")
        done = threading.Event()
        error: list[BaseException] = []

        def run() -> None:
            try:
                fn()
            except BaseException as exc:
                error.append(exc)
                if not wait:
                    raise
            finally:
                done.set()

        self._requests.put(run)
        if wait:
            if not done.wait(timeout=10):
                raise PrinterConnectionError("the sender thread does not respond")
            if error:
                raise error[0]

    def pause(self) -> None:
        """Stop feeding the job, park the head (Z up, X/Y home); temperatures stay."""
        self._call(lambda: self.protocol.pause(time.monotonic()))

    def resume(self) -> None:
        """Bring the head back to where it was and go on."""
        self._call(lambda: self.protocol.resume(time.monotonic()))

    def cancel(self) -> None:
        """Stop the job safely: heaters and fan off, head parked, motors off."""
        self._call(lambda: self.protocol.cancel(time.monotonic()))

    def emergency_stop(self) -> None:
        """M112 now, past the queue: the firmware halts (it must be reset afterwards)."""
        self._call(lambda: self.protocol.emergency_stop(time.monotonic()))

    def send(self, command: str) -> None:
        """Queue one command (e.g. from a console) when no job is running."""
        cmd = sanitize_command(command)
        if cmd is not None:
            self._call(lambda: self.protocol.send(cmd))

    def wait(self, timeout: float | None = None) -> JobOutcome | None:
        """Wait for the running job to end; its outcome, or None on timeout."""
        if not self._job_event.wait(timeout):
            return None
        return self._job_outcome

    # --------------------------------------------------------------------------- sender thread
    def _loop(self) -> None:
        protocol = self.protocol
        while not self._closing:
            try:
                data = self._ser.read(self._ser.in_waiting or 1)
                if data:
                    protocol.receive_data(data, time.monotonic())
                while not self._requests.empty():
                    self._requests.get_nowait()()
                protocol.tick(time.monotonic())
                self._flush()
                if protocol.reset_wanted:
                    self._pulse_reset()
            except (serial.SerialException, OSError) as exc:
                self._disconnected(exc)
                return
            except Exception as exc:  # a bug must end the job visibly, not hang it
                log.exception("printer sender failed")
                protocol.internal_error(exc)
                with contextlib.suppress(serial.SerialException, OSError):
                    self._flush()
                return

    def _pulse_reset(self) -> None:
        """Reset the board as the protocol asked: DTR low, then high (what opening the port does to
        an Ultimaker 2+). A port without DTR (a network bridge) ignores it; the protocol then finds
        no ``start`` and falls back."""
        try:
            self._ser.dtr = False
            time.sleep(self.settings.reset_pulse_s)
            self._ser.dtr = True
        except (AttributeError, ValueError, NotImplementedError) as exc:
            log.warning("cannot reset the printer through %s: %s", self.port, exc)
        self.protocol.reset_pulsed(time.monotonic())
        self._flush()

    def _disconnected(self, exc: BaseException) -> None:
        self._close_port()
        after = None
        if self.protocol.job_active:
            if self._reconnect_and_stop():
                after = "it was reconnected and its heaters, fan and motors switched off"
            else:
                after = "it could not be reached again and may still be hot: switch it off"
        self.protocol.disconnected(str(exc), after)
        self._flush()

    def _reconnect_and_stop(self) -> bool:
        """Reopen the port once it is back and switch heaters and motors off; True when the printer
        acknowledged. (Reopening resets a UM2, which alone turns its heaters off.)"""
        deadline = time.monotonic() + self.settings.reconnect_timeout_s
        while not self._closing and time.monotonic() < deadline:
            try:
                self._ser = self._open()
            except (serial.SerialException, OSError, ValueError):
                time.sleep(0.2)
                continue
            try:
                reader = LineReader(self._ser, self._message)
                reader.wait_for_start(self.settings.reset_wait_s)
                self._ser.write(SAFE_STOP_BYTES)
                return reader.read_oks(len(SAFE_STOP_COMMANDS), self.settings.handshake_timeout_s)
            except (serial.SerialException, OSError):
                return False
            finally:
                self._close_port()
        return False
