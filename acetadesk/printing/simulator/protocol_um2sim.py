"""pyserial URL handler for ``um2sim://``: the simulated Ultimaker 2+ (see `simulator`)."""

from acetadesk.printing.simulator.serial_port import SimSerial as Serial

__all__ = ["Serial"]
