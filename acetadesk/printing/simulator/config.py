"""The simulated printer's settings, its identity and the queue items of its firmware model."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

FIRMWARE_IDENTITY = (
    "FIRMWARE_NAME:Marlin Ultimaker2; Sprinter/grbl mashup for gen6 "
    "FIRMWARE_URL:https://github.com/Ultimaker/Ultimaker2Marlin PROTOCOL_VERSION:1.0 "
    "MACHINE_TYPE:Ultimaker2+ (simulated) EXTRUDER_COUNT:1"
)
MAX_CMD_SIZE = 96


@dataclass
class SimulatorConfig:
    """How the simulated printer behaves; the fault sets hold line numbers (the ``N`` of a line)."""

    rx_buffer_bytes: int = 128
    command_buffer: int = 4
    planner_blocks: int = 16
    baudrate: int = 250000
    reply_latency_s: float = 0.0
    """Added before every reply reaches the host (USB and firmware turn-around)."""
    time_scale: float = 1.0
    """Real seconds per simulated second for moves, homing, heating, dwell and the reset."""
    move_time_s: float | None = None
    """Fixed duration of every move; None computes it from distance and feed rate."""
    home_time_s: float = 6.0
    hotend_rate_c_s: float = 4.0
    bed_rate_c_s: float = 0.6
    ambient_c: float = 21.0
    reset_time_s: float = 1.8
    checksum_errors: set[int] = field(default_factory=set)
    checksum_error_line: str = "Error:checksum mismatch, Last Line: {last}"
    """How the firmware words a bad checksum (``{last}``: the last good line); families differ."""
    corrupt_always: set[int] = field(default_factory=set)
    """Lines whose checksum fails every time (a link that cannot carry them)."""
    lost_oks: set[int] = field(default_factory=set)
    disconnect_at: int | None = None
    reconnectable: bool = False
    """After ``disconnect_at`` the port can be opened again (a cable pulled and plugged back)."""
    firmware_error_at: int | None = None
    firmware_error_lines: tuple[str, ...] = (
        "Error:0",
        ": Extruder switched off. MINTEMP triggered !",
        "Error:Printer halted. kill() called!",
    )
    reset_at: int | None = None
    sd_files: dict[str, list[str]] = field(default_factory=dict)
    record_executed: bool = True
    """Keep every executed command in `executed` (off for million-line benches: count and digest only)."""


class Executed(NamedTuple):
    """A command the firmware carried out: its line number (None: unnumbered or from the card)."""

    number: int | None
    command: str


@dataclass
class _Chunk:
    """Bytes on the wire, arriving at ``at`` (monotonic seconds)."""

    at: float
    data: bytes


@dataclass(frozen=True)
class _Command:
    n: int | None
    text: str
    args: dict[str, float]
    from_sd: bool


@dataclass
class _Move:
    """A move waiting for room in the planner (acknowledged when queued)."""

    n: int | None
    duration_s: float
    from_sd: bool


@dataclass
class _Wait:
    """A command that waits for the planner to empty, then ``duration_s`` more (G28, G4, M400)."""

    n: int | None
    duration_s: float
    until: float | None
    from_sd: bool


@dataclass
class _Heat:
    """M109/M190: waiting for a heater, with a status line every simulated second."""

    n: int | None
    which: str
    last_report: float
    from_sd: bool


@dataclass
class _Upload:
    """A file being written to the card (M28 ... M29)."""

    name: str
    lines: list[str]


@dataclass
class _Heater:
    current: float
    target: float = 0.0
    rate: float = 1.0
    at: float = 0.0
    ambient: float = 21.0

    def update(self, now_sim: float) -> float:
        dt = max(0.0, now_sim - self.at)
        self.at = now_sim
        goal = max(self.target, self.ambient)
        step = self.rate * dt
        if self.current < goal:
            self.current = min(goal, self.current + step)
        else:
            self.current = max(goal, self.current - step)
        return self.current
