"""A simulated Ultimaker 2+ (Ultimaker2Marlin) for tests, benches and demos.

`config` (its settings and identity), `firmware` (`SimulatedUM2`: buffers, checksums, resends,
planner, heaters, faults, a method per G-code command), `serial_port`
(``um2sim://`` for pyserial, `register`), `serving` (a pseudo-terminal or TCP port), and
`protocol_um2sim` (the module pyserial looks up for the ``um2sim://`` scheme).
"""

from acetadesk.printing.simulator.config import FIRMWARE_IDENTITY, Executed, SimulatorConfig
from acetadesk.printing.simulator.firmware import SimulatedUM2
from acetadesk.printing.simulator.serial_port import SimSerial, register

__all__ = ["FIRMWARE_IDENTITY", "Executed", "SimSerial", "SimulatedUM2", "SimulatorConfig", "register"]
