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


SIMULATED_PORT = "um2sim://demo"
"""The simulated Ultimaker 2+ the port list offers (heats and moves at the real printer's pace)."""

SIMULATED_LABEL = f"{SIMULATED_PORT}  (simulated Ultimaker 2+, not a real printer)"


@dataclass(frozen=True)
class PortChoice:
    """One entry of the port list: what it shows, the port it opens, whether it is a real printer."""

    label: str
    device: str
    description: str
    simulated: bool = False


def port_choices() -> list[PortChoice]:
    """The USB serial ports (likely printers first), then the simulated printer, named as one."""
    out = [PortChoice(p.device, p.device, p.description) for p in list_ports()]
    out.append(
        PortChoice(
            SIMULATED_LABEL,
            SIMULATED_PORT,
            "A printer simulated by AcetaDesk: try Connect, Send and the Print room without one",
            simulated=True,
        )
    )
    return out


def port_from_text(text: str, choices: list[PortChoice]) -> str:
    """The port to open for what the port box shows: a listed entry's device, else the text typed."""
    text = text.strip()
    for choice in choices:
        if text == choice.label.strip():
            return choice.device
    return text


def list_ports() -> list[PortInfo]:
    """USB serial ports with their names (without opening them: opening resets a printer)."""
    out = []
    for p in serial.tools.list_ports.comports():
        likely = (p.vid in _PRINTER_VIDS) or "ultimaker" in (p.description or "").lower()
        out.append(PortInfo(p.device, p.description or p.device, p.hwid or "", bool(likely)))
    return sorted(out, key=lambda p: (not p.likely_printer, p.device))
