"""The head moves of pause, resume and cancel: pure functions of the job's modal state and settings.

The protocol follows the modes the job set (absolute/relative moves and extrusion, the last feed
rate) in a `ModalState`; parking saves the position the printer reports (M114) with those modes,
and resuming restores both, so that the job's next line means what it meant before the pause.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Protocol

SAFE_STOP_COMMANDS = ("M104 S0", "M140 S0", "M107", "M84")
"""Heaters off, fan off, motors off: sent on every way a job can end (the printer must never stay hot)."""


class MoveSettings(Protocol):
    """The distances and speeds the moves use (`connection.SenderSettings` has them)."""

    park_lift_mm: float
    park_retract_mm: float
    cancel_retract_mm: float
    travel_feed_mm_min: float
    z_feed_mm_min: float
    retract_feed_mm_min: float


@dataclass(frozen=True)
class ModalState:
    """The modes a job has set so far."""

    relative: bool = False
    relative_e: bool = False
    feed: float | None = None

    def after(self, command: str) -> ModalState:
        """The modes after ``command`` ran."""
        head = command.split(None, 1)[0] if command else ""
        if head == "G90":
            return replace(self, relative=False)
        if head == "G91":
            return replace(self, relative=True)
        if head == "M82":
            return replace(self, relative_e=False)
        if head == "M83":
            return replace(self, relative_e=True)
        if head in ("G0", "G1") and "F" in command:
            m = re.search(r"F(\d+\.?\d*)", command)
            if m:
                return replace(self, feed=float(m.group(1)))
        return self


@dataclass(frozen=True)
class ParkedHead:
    """Where the head was when it was parked, and the modes to restore."""

    position: dict[str, float]
    modes: ModalState


def park_moves(s: MoveSettings) -> list[str]:
    """Pause: retract, lift Z, move X/Y home (relative moves, then back to absolute)."""
    return [
        "G91",
        f"G1 E-{s.park_retract_mm:g} F{s.retract_feed_mm_min:g}",
        f"G1 Z{s.park_lift_mm:g} F{s.z_feed_mm_min:g}",
        "G90",
        "G28 X0 Y0",
    ]


def resume_moves(parked: ParkedHead, s: MoveSettings) -> list[str]:
    """Resume: back over the part, down, prime what the park retracted, restore E and the modes."""
    pos = parked.position
    seq = ["G90"]
    if "X" in pos and "Y" in pos:
        seq.append(f"G1 X{pos['X']:.3f} Y{pos['Y']:.3f} F{s.travel_feed_mm_min:g}")
    if "Z" in pos:
        seq.append(f"G1 Z{pos['Z']:.3f} F{s.z_feed_mm_min:g}")
    seq += ["G91", f"G1 E{s.park_retract_mm:g} F{s.retract_feed_mm_min:g}", "G90"]
    if "E" in pos:
        seq.append(f"G92 E{pos['E']:.5f}")
    if parked.modes.relative_e:
        seq.append("M83")
    if parked.modes.relative:
        seq.append("G91")
    if parked.modes.feed:
        seq.append(f"G1 F{parked.modes.feed:g}")
    return seq


def cancel_moves(s: MoveSettings) -> list[str]:
    """Cancel: heaters and fan off, retract, lift, X/Y home, motors off."""
    return [
        "M104 S0",
        "M140 S0",
        "M107",
        "G91",
        f"G1 E-{s.cancel_retract_mm:g} F{s.retract_feed_mm_min:g}",
        f"G1 Z{s.park_lift_mm:g} F{s.z_feed_mm_min:g}",
        "G90",
        "G28 X0 Y0",
        "M84",
    ]


def cancel_upload_commands(name: str) -> list[str]:
    """Cancel an SD upload: close the half-written file, delete it (so it cannot be printed), then
    the safe stop."""
    return ["M29", f"M30 {name}", *SAFE_STOP_COMMANDS]
