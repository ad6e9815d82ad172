"""The serial ports a printer may be on, listed without opening them (opening resets a printer)."""

from __future__ import annotations

from dataclasses import dataclass

import serial.tools.list_ports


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
