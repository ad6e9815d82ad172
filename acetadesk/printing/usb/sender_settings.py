"""The sender's timeouts, limits and head moves: named, typed, with the defaults of an Ultimaker 2+."""

from __future__ import annotations

import re
from dataclasses import dataclass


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
    """Opening the port (or a DTR pulse) resets the board; wait this long for its ``start``."""
    cancel_reset_after_s: float = 7.0
    """A cancel not ended after this long resets the board (heaters, fan and motors off at once)."""
    estop_confirm_s: float = 1.0
    """After M112, how long to wait for the firmware's halt before resetting the board instead."""
    reset_pulse_s: float = 0.1
    """How long DTR is held low to reset the board (an Ultimaker 2+ restarts on its falling edge)."""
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
    """After a firmware error, collect this long the lines that explain it (or the ``Resend:``)."""
    park_lift_mm: float = 10.0
    park_retract_mm: float = 5.0
    """Filament pulled back when pausing, pushed out again when resuming."""
    cancel_retract_mm: float = 2.0
    """Filament pulled back when cancelling (the nozzle cools: less, so that it does not jam)."""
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
