"""Blocking line I/O on an open port for the moments before the sender runs: the board's reset,
the handshake (line numbers reset, M115), and the safe stop after a reconnect."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from acetadesk.base.errors import PrintingError
from acetadesk.printing.gcode import frame, reset_line_numbers
from acetadesk.printing.usb.marlin import FirmwareInfo, LineKind, classify_line, parse_firmware

START_QUIET_S = 0.3
"""After ``start`` the firmware prints a few more lines; they pass during this quiet time."""


class HandshakeError(PrintingError):
    """The printer did not answer the handshake, or rejected it."""


class LineReader:
    """Whole lines from a pyserial-like port, each read waiting at most until a deadline."""

    def __init__(self, port: Any, on_line: Callable[[str], None] = lambda line: None) -> None:
        self.port = port
        self.on_line = on_line
        self._buf = bytearray()

    def readline(self, deadline: float) -> str | None:
        """The next line (stripped), or None when ``deadline`` (monotonic seconds) passes first."""
        while time.monotonic() < deadline:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = self._buf[:nl].decode("ascii", "replace").strip()
                del self._buf[: nl + 1]
                self.on_line(line)
                return line
            data = self.port.read(self.port.in_waiting or 1)
            if data:
                self._buf += data
        return None

    def wait_for_start(self, wait_s: float) -> bool:
        """Wait for the board's ``start`` after a reset; False when none came (no reset: a network
        bridge, or a board already running)."""
        deadline = time.monotonic() + wait_s
        while (line := self.readline(deadline)) is not None:
            if line.lower() == "start":
                quiet = time.monotonic() + START_QUIET_S
                while self.readline(quiet) is not None:
                    pass
                return True
        return False

    def read_oks(self, count: int, timeout_s: float) -> bool:
        """True when ``count`` ``ok`` lines arrive within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while count > 0:
            line = self.readline(deadline)
            if line is None:
                return False
            count -= classify_line(line) == LineKind.OK
        return True


def handshake(reader: LineReader, timeout_s: float, where: str) -> FirmwareInfo:
    """Reset the line numbers (``N0 M110 N0``) and read the identity (``N1 M115``); the next line
    number is then 2. Raises `HandshakeError` saying what to check."""
    reader.port.write((reset_line_numbers() + "\n").encode())
    _until_ok(
        reader,
        timeout_s,
        f"no answer from {where}; is it the printer, switched on, and is the baud rate right "
        "(the UM2+ uses 250000)?",
        where,
    )
    reader.port.write((frame(1, "M115") + "\n").encode())
    return _until_ok(reader, timeout_s, f"{where} did not answer M115 (firmware identity)", where)


def _until_ok(reader: LineReader, timeout_s: float, silent: str, where: str) -> FirmwareInfo:
    deadline = time.monotonic() + timeout_s
    firmware = FirmwareInfo()
    while True:
        line = reader.readline(deadline)
        if line is None:
            raise HandshakeError(silent)
        kind = classify_line(line)
        if "FIRMWARE_NAME" in line:
            firmware = parse_firmware(line)
        elif kind == LineKind.OK:
            return firmware
        elif kind in (LineKind.RESEND, LineKind.RECOVERABLE, LineKind.ERROR):
            raise HandshakeError(f"{where}: the printer rejected the handshake ({line})")
