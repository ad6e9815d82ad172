"""The simulated printer as a pyserial port: ``um2sim://NAME?options`` and its registration."""

from __future__ import annotations

from urllib.parse import parse_qs, urlsplit

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from acetadesk.printing.simulator.config import SimulatorConfig
from acetadesk.printing.simulator.firmware import SimulatedUM2


class SimSerial(SerialBase):
    """pyserial's side of the simulator: ``serial.serial_for_url('um2sim://NAME?option=value')``.

    Options (for a printer made from the URL): ``time_scale``, ``latency_ms``, ``move_ms``,
    ``checksum_errors``, ``lost_oks`` (comma-separated line numbers), ``disconnect_at``,
    ``firmware_error_at``, ``reset_at``.
    """

    BAUDRATES = (115200, 250000)

    def __init__(self, *args, **kwargs) -> None:
        self.sim: SimulatedUM2 | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:  # type: ignore[has-type]  # pyserial sets it in SerialBase.__init__
            raise SerialException("port already open")
        if self._port is None:
            raise SerialException("port must be configured first")
        self.sim = _printer_for_url(self._port)
        self.sim.attach()
        self.is_open = True

    def close(self) -> None:
        if self.is_open and self.sim is not None:
            self.sim.detach()
        self.is_open = False

    def _reconfigure_port(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        # DTR low resets the board, as the UM2's USB chip does to its controller
        if self.is_open and self.sim is not None and not self._dtr_state:
            self.sim.reset_board()

    @property
    def in_waiting(self) -> int:
        if not self.is_open or self.sim is None:
            raise PortNotOpenError()
        return self.sim.host_in_waiting()

    def read(self, size: int = 1) -> bytes:
        if not self.is_open or self.sim is None:
            raise PortNotOpenError()
        return self.sim.host_read(size, self._timeout)

    def write(self, data: bytes) -> int:
        if not self.is_open or self.sim is None:
            raise PortNotOpenError()
        self.sim.host_write(bytes(data))
        return len(data)

    def reset_input_buffer(self) -> None:
        if self.sim is not None:
            self.sim.clear_replies()

    def reset_output_buffer(self) -> None:
        pass


def _ints(values: list[str]) -> set[int]:
    return {int(v) for part in values for v in part.split(",") if v.strip()}


def _printer_for_url(url: str) -> SimulatedUM2:
    parts = urlsplit(url)
    if parts.scheme != "um2sim":
        raise SerialException(f"expected um2sim://NAME, got {url!r}")
    name = parts.netloc or parts.path.strip("/") or "default"
    if name in SimulatedUM2.registry and not parts.query:
        return SimulatedUM2.registry[name]
    q = parse_qs(parts.query)
    cfg = SimulatorConfig()
    if "time_scale" in q:
        cfg.time_scale = float(q["time_scale"][0])
    if "latency_ms" in q:
        cfg.reply_latency_s = float(q["latency_ms"][0]) / 1000.0
    if "move_ms" in q:
        cfg.move_time_s = float(q["move_ms"][0]) / 1000.0
    cfg.checksum_errors = _ints(q.get("checksum_errors", []))
    cfg.lost_oks = _ints(q.get("lost_oks", []))
    for key in ("disconnect_at", "firmware_error_at", "reset_at"):
        if key in q:
            setattr(cfg, key, int(q[key][0]))
    if name in SimulatedUM2.registry:
        SimulatedUM2.registry[name].config = cfg
        return SimulatedUM2.registry[name]
    return SimulatedUM2(cfg, name=name)


def register() -> None:
    """Make ``um2sim://`` known to ``serial.serial_for_url`` (the CLI, the tests and the desktop
    app's start-up call it; importing the connection does not)."""
    package = "acetadesk.printing.simulator"
    if package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(package)
