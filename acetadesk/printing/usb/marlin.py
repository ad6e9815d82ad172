"""What a Marlin printer says: the kinds of its lines, temperatures, firmware identity, positions.

Pure functions of one line of text. Firmware families word the same thing differently (Marlin
1.0/1.1/2.x, the UM2's Ultimaker2Marlin, Prusa, Repetier); the words below are theirs. An
``Error:`` line with words not listed here is `LineKind.ERROR`: the protocol treats it as a
transmission error when a ``Resend:`` follows it, and as a firmware fault otherwise.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field


class LineKind(enum.StrEnum):
    """What one printer line is."""

    OK = "ok"
    RESEND = "resend"
    RECOVERABLE = "recoverable"
    """An error about the line just received (checksum, line number): a ``Resend:`` follows."""
    ERROR = "error"
    """An ``Error:`` of unknown words: recoverable if a ``Resend:`` follows, else a fault."""
    FATAL = "fatal"
    START = "start"
    TEMPERATURE = "temperature"
    BUSY = "busy"
    POSITION = "position"
    INFO = "info"


RECOVERABLE_WORDS = (
    "checksum mismatch",  # Marlin 1.x/2.x, Prusa
    "wrong checksum",  # Repetier
    "missing checksum",  # Repetier, some Marlin forks
    "checksum missing",
    "no checksum with line number",  # Marlin
    "no line number with checksum",  # Marlin
    "line number is not last line number",  # Marlin ("... Last Line Number+1")
    "expected line",  # Repetier ("expected line 5 got 6")
    "line number out of",  # "line number out of sequence"
    "format error",  # Repetier
)
"""Errors about the transmission of one line, whatever the firmware."""

FATAL_WORDS = (
    "mintemp",
    "maxtemp",
    "printer stopped",
    "kill() called",
    "printer halted",
    "thermal runaway",
    "heating failed",
    "stopped due to errors",
    "heater decoupled",
)
"""Faults after which the firmware stops (and must be reset): never recovered by a resend."""


def classify_line(line: str) -> LineKind:
    """The kind of a printer line (see `LineKind`)."""
    low = line.lower().strip()
    if low.startswith("ok"):
        return LineKind.OK
    if low.startswith(("resend:", "rs ", "rs:")):
        return LineKind.RESEND
    if any(word in low for word in FATAL_WORDS):
        return LineKind.FATAL
    if low.startswith(("error:", "!!")):
        if any(word in low for word in RECOVERABLE_WORDS):
            return LineKind.RECOVERABLE
        return LineKind.ERROR if low.startswith("error:") else LineKind.FATAL
    if low == "start":
        return LineKind.START
    if low.startswith("echo:busy") or low == "wait":
        return LineKind.BUSY
    if low.startswith("t:") or " t:" in low[:6]:
        return LineKind.TEMPERATURE
    if low.startswith("x:"):
        return LineKind.POSITION
    return LineKind.INFO


def command_head(command: str) -> str:
    """The G/M code of a command, upper case (``M109`` of ``m109 S200``; "" for an empty one)."""
    return command.split(None, 1)[0].upper() if command.strip() else ""


def is_fatal_words(line: str) -> bool:
    """True when ``line`` names a firmware fault (MINTEMP, kill(), ...)."""
    low = line.lower()
    return any(word in low for word in FATAL_WORDS)


def resend_number(line: str) -> int | None:
    """The line number a ``Resend: n`` / ``rs n`` asks for."""
    m = re.search(r"(\d+)", line)
    return int(m.group(1)) if m else None


@dataclass
class Temperatures:
    """The last temperatures the printer reported (degrees C); targets may be unknown."""

    hotend: float | None = None
    hotend_target: float | None = None
    bed: float | None = None
    bed_target: float | None = None
    at: float = 0.0

    def merged(self, newer: Temperatures) -> Temperatures:
        """These temperatures updated with what ``newer`` knows."""
        return Temperatures(
            newer.hotend if newer.hotend is not None else self.hotend,
            newer.hotend_target if newer.hotend_target is not None else self.hotend_target,
            newer.bed if newer.bed is not None else self.bed,
            newer.bed_target if newer.bed_target is not None else self.bed_target,
            newer.at,
        )


_TEMP = re.compile(r"\b(T\d?|B):\s*(-?\d+(?:\.\d+)?)(?:\s*/\s*(-?\d+(?:\.\d+)?))?")


def parse_temperatures(line: str, at: float = 0.0) -> Temperatures | None:
    """Temperatures in ``ok T:200.0 /200.0 B:60.0 /60.0``, ``T:21.3/ 0.0`` or ``T:200.0 E:0 W:?``."""
    found = _TEMP.findall(line)
    if not found:
        return None
    t = Temperatures(at=at)
    for sensor, actual, target in found:
        if sensor.startswith("T") and t.hotend is None:
            t.hotend = float(actual)
            t.hotend_target = float(target) if target else None
        elif sensor == "B":
            t.bed = float(actual)
            t.bed_target = float(target) if target else None
    return t


def parse_position(line: str) -> dict[str, float]:
    """The axes of an M114 reply ``X:10.00 Y:20.00 Z:0.30 E:5.00 Count X: ...`` (before ``Count``)."""
    head = line.split("Count")[0]
    return {k: float(v) for k, v in re.findall(r"([XYZE]):\s*(-?\d+\.?\d*)", head)}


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
