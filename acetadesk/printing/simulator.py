"""A simulated Ultimaker 2+ (Ultimaker2Marlin) on the far end of a serial line, for tests and benches.

It behaves as the firmware does where a host can get it wrong:

- a 128-byte receive buffer that silently drops bytes when full, filled at the line's baud rate;
- a 4-command buffer and a 16-move planner: G0-G3 are acknowledged when queued (which blocks
  while the planner is full), everything else when done; while blocked, nothing is read;
- ``N<n> ...*<checksum>`` checked as Marlin does (line number first, then checksum), an error
  flushes the whole receive buffer and asks ``Resend: <n>`` followed by ``ok``;
- ``:`` ends a command, ``;`` starts a comment, lines are cut at 96 characters;
- silent long commands (G28, G4, M400), M109/M190 printing ``T:... E:0 W:?`` once a second;
- ``ok T:200.0 /200.0 B:60.0 /60.0`` for M105, M114 positions, M115 identity, M28/M29/M23/M24 SD;
- faults injected at chosen line numbers: checksum errors, a lost ``ok``, a disconnect, a
  firmware error (MINTEMP, kill), a board reset; the board resets (``start``) when the port opens.

Use it through pyserial: ``sim = SimulatedUM2(config)`` then ``serial.serial_for_url(sim.url)``
(the ``um2sim://`` scheme is registered by `register_url_handler`), or serve it on a pseudo-terminal
or TCP port: ``python -m acetadesk.printing.simulator --pty`` / ``--tcp 5555``.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import math
import os
import re
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import ClassVar
from urllib.parse import parse_qs, urlsplit

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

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


@dataclass
class _Heater:
    current: float
    target: float = 0.0
    rate: float = 1.0
    at: float = 0.0

    def update(self, now_sim: float) -> float:
        dt = max(0.0, now_sim - self.at)
        self.at = now_sim
        goal = max(self.target, 21.0)
        step = self.rate * dt
        if self.current < goal:
            self.current = min(goal, self.current + step)
        else:
            self.current = max(goal, self.current - step)
        return self.current


class SimulatedUM2:
    """The simulated firmware with its own thread; the host side is `SimSerial`."""

    _names = itertools.count(1)
    registry: ClassVar[dict[str, SimulatedUM2]] = {}

    def __init__(self, config: SimulatorConfig | None = None, name: str | None = None) -> None:
        self.config = config or SimulatorConfig()
        self.name = name or f"sim{next(self._names)}"
        SimulatedUM2.registry[self.name] = self
        self._cv = threading.Condition()
        self._wire: deque[tuple[float, bytes]] = deque()
        self._wire_free_at = 0.0
        self._out: deque[tuple[float, bytes]] = deque()
        self.executed: list[tuple[int | None, str]] = []
        self.executed_count = 0
        self._digest = hashlib.sha256()
        """Every command the firmware carried out, in order: (line number or None, command)."""
        self.received_lines = 0
        self.dropped_bytes = 0
        self.resends_requested = 0
        self.max_rx_fill = 0
        self.halted = False
        self.connected = False
        self.disconnected = False
        self._thread: threading.Thread | None = None
        self._stop = False
        self._reset_state()

    @property
    def url(self) -> str:
        """The pyserial URL that opens this printer."""
        return f"um2sim://{self.name}"

    # -- host side -------------------------------------------------------------------------
    def attach(self) -> None:
        """The host opened the port: the board resets, then says ``start``."""
        with self._cv:
            if self.disconnected and not self.config.reconnectable:
                raise SerialException(f"could not open port {self.url}: device not present")
            self.disconnected = False
            self._reset_state()
            self.connected = True
            self._boot_until = self._now() + self.config.reset_time_s * self.config.time_scale
            self._booted = False
            if self._thread is None or not self._thread.is_alive():
                self._stop = False
                self._thread = threading.Thread(target=self._run, daemon=True, name=f"{self.name}-fw")
                self._thread.start()
            self._cv.notify_all()

    def detach(self) -> None:
        """The host closed the port."""
        with self._cv:
            self.connected = False
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2)

    def host_write(self, data: bytes) -> None:
        """Bytes from the host onto the wire; they reach the receive buffer at the baud rate."""
        with self._cv:
            if self.disconnected:
                raise SerialException("write failed: device disconnected")
            now = self._now()
            start = max(now, self._wire_free_at)
            arrive = start + len(data) * 10.0 / self.config.baudrate
            self._wire_free_at = arrive
            self._wire.append((arrive, bytes(data)))
            self._cv.notify_all()

    def host_read(self, size: int, timeout: float | None) -> bytes:
        """Up to ``size`` bytes of replies that have reached the host, waiting at most ``timeout``."""
        deadline = None if timeout is None else self._now() + timeout
        with self._cv:
            while True:
                if self.disconnected:
                    raise SerialException("read failed: device disconnected")
                now = self._now()
                if self._out and self._out[0][0] <= now:
                    buf = bytearray()
                    while self._out and self._out[0][0] <= now and len(buf) < size:
                        t, chunk = self._out.popleft()
                        take = chunk[: size - len(buf)]
                        buf += take
                        if len(take) < len(chunk):
                            self._out.appendleft((t, chunk[len(take) :]))
                    return bytes(buf)
                if deadline is not None and now >= deadline:
                    return b""
                wait = None if deadline is None else deadline - now
                if self._out:
                    wait = self._out[0][0] - now if wait is None else min(wait, self._out[0][0] - now)
                self._cv.wait(timeout=max(0.0, wait) if wait is not None else 0.05)

    def host_in_waiting(self) -> int:
        """Reply bytes ready for the host."""
        with self._cv:
            now = self._now()
            return sum(len(c) for t, c in self._out if t <= now)

    # -- firmware state --------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._rx = bytearray()
        self._cmdbuf: deque[tuple[int | None, str]] = deque()
        self._line = bytearray()
        self._comment = False
        self._last_n = 0
        self._planner: deque[float] = deque()
        self._current: tuple | None = None
        self._pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self._feed = 3000.0
        self._relative = False
        self._relative_e = False
        self._hotend = _Heater(self.config.ambient_c, rate=self.config.hotend_rate_c_s)
        self._bed = _Heater(self.config.ambient_c, rate=self.config.bed_rate_c_s)
        self._saving: tuple[str, list[str]] | None = None
        self._sd_print: deque[str] | None = None
        self._sd_name = ""
        self._sd_total = 0
        self._injected_checksum: set[int] = set()
        self._injected_lost: set[int] = set()
        self._booted = True
        self._boot_until = 0.0
        self.halted = False

    @staticmethod
    def _now() -> float:
        return time.monotonic()

    def _sim_now(self) -> float:
        return self._now() / self.config.time_scale if self.config.time_scale else self._now()

    def _reply(self, *lines: str) -> None:
        t = self._now() + self.config.reply_latency_s
        self._out.append((t, "".join(f"{ln}\n" for ln in lines).encode()))
        self._cv.notify_all()

    def _run(self) -> None:
        with self._cv:
            while not self._stop:
                now = self._now()
                if not self._booted:
                    if now < self._boot_until:
                        self._wire.clear()  # the bootloader ignores what the host sends meanwhile
                        self._cv.wait(timeout=self._boot_until - now)
                        continue
                    self._booted = True
                    self._reply("start", "echo:Marlin 1.0.0 (simulated UM2+)")
                self._deliver(now)
                while self._planner and self._planner[0] <= now:
                    self._planner.popleft()
                if self.halted or self.disconnected:
                    self._cv.wait(timeout=0.05)
                    continue
                wait = self._step(now)
                if wait is None:
                    continue
                if self._wire:
                    wait = min(wait, max(0.0, self._wire[0][0] - now))
                if self._planner:
                    wait = min(wait, max(0.0, self._planner[0] - now))
                if wait > 0:
                    self._cv.wait(timeout=min(wait, 0.05))

    def _deliver(self, now: float) -> None:
        cap = self.config.rx_buffer_bytes
        while self._wire and self._wire[0][0] <= now:
            _, chunk = self._wire.popleft()
            room = cap - len(self._rx)
            if room >= len(chunk):
                self._rx += chunk
            else:
                self._rx += chunk[: max(0, room)]
                self.dropped_bytes += len(chunk) - max(0, room)
        self.max_rx_fill = max(self.max_rx_fill, len(self._rx))

    def _step(self, now: float) -> float | None:
        """Do one thing; return how long to wait, or None to go round again at once."""
        if self._current is not None:
            return self._continue(now)
        if self._sd_print is not None and not self._cmdbuf:
            if self._sd_print:
                self._execute(None, self._sd_print.popleft(), from_sd=True)
                return None
            self._sd_print = None
            self._reply("Done printing file")
        self._get_command()
        if self._cmdbuf:
            n, cmd = self._cmdbuf.popleft()
            self._execute(n, cmd)
            return None
        return 0.05

    def _get_command(self) -> None:
        while self._rx and len(self._cmdbuf) < self.config.command_buffer:
            ch = self._rx.pop(0)
            c = chr(ch)
            if c in "\r\n" or (c == ":" and not self._comment) or len(self._line) >= MAX_CMD_SIZE - 1:
                line = self._line.decode("ascii", "replace")
                self._line = bytearray()
                was_comment = self._comment
                self._comment = False
                if not line:
                    continue
                if was_comment and not line.strip():
                    continue
                self._accept(line)
                if self.halted or self.disconnected:
                    return
            else:
                if c == ";":
                    self._comment = True
                if not self._comment:
                    self._line.append(ch)

    def _flush_resend(self) -> None:
        self._rx.clear()
        self._line = bytearray()
        self._comment = False
        self.resends_requested += 1
        self._reply(f"Resend: {self._last_n + 1}", "ok")

    def _accept(self, line: str) -> None:
        """Marlin's get_command checks on one received line."""
        self.received_lines += 1
        n: int | None = None
        if "N" in line:
            m = re.match(r"-?\d+", line[line.index("N") + 1 :])
            n = int(m.group(0)) if m else 0
            if n != self._last_n + 1 and "M110" not in line:
                self._reply(f"Error:Line Number is not Last Line Number+1, Last Line: {self._last_n}")
                self._flush_resend()
                return
            if "*" in line:
                body, _, given = line.partition("*")
                value = 0
                for b in body.encode("ascii", "replace"):
                    value ^= b
                digits = re.match(r"\d+", given)
                bad = digits is None or int(digits.group(0)) != value
                if n in self.config.checksum_errors and n not in self._injected_checksum:
                    self._injected_checksum.add(n)
                    bad = True
                if n in self.config.corrupt_always:
                    bad = True
                if bad:
                    self._reply(f"Error:checksum mismatch, Last Line: {self._last_n}")
                    self._flush_resend()
                    return
                line = body
            else:
                self._reply(f"Error:No Checksum with line number, Last Line: {self._last_n}")
                self._flush_resend()
                return
            if self.config.disconnect_at is not None and n == self.config.disconnect_at:
                self.disconnected = True
                self._cv.notify_all()
                return
            self._last_n = n
            line = re.sub(r"^N-?\d+\s*", "", line)
        elif "*" in line:
            self._reply(f"Error:No Line Number with checksum, Last Line: {self._last_n}")
            return
        if line.strip() == "M112":
            self._kill()
            return
        self._cmdbuf.append((n, line.strip()))

    def _kill(self) -> None:
        self._record((None, "M112"))
        self._hotend.target = self._bed.target = 0.0
        self.halted = True
        self._reply("Error:Printer halted. kill() called!")

    def _ok(self, n: int | None, *extra: str) -> None:
        if n is not None and n in self.config.lost_oks and n not in self._injected_lost:
            self._injected_lost.add(n)
            if extra:
                self._reply(*extra)
            return
        self._reply(*extra, "ok")

    @staticmethod
    def _args(cmd: str) -> dict[str, float]:
        out = {}
        rest = cmd[cmd.find(" ") + 1 :] if " " in cmd else ""
        for letter, value in re.findall(r"([A-Z])\s*(-?\d*\.?\d+)", rest):
            out[letter] = float(value)
        return out

    def _execute(self, n: int | None, cmd: str, from_sd: bool = False) -> None:
        cfg = self.config
        if self._saving is not None and not from_sd:
            name, lines = self._saving
            if cmd.startswith("M29"):
                self.config.sd_files[name] = lines
                self._saving = None
                self._reply("Done saving file.")
                self._ok(n)
            else:
                lines.append(cmd)
                self._ok(n)
            return
        if n is not None and cfg.firmware_error_at is not None and n == cfg.firmware_error_at:
            self.halted = True
            self._hotend.target = self._bed.target = 0.0
            self._reply(*cfg.firmware_error_lines)
            return
        if n is not None and cfg.reset_at is not None and n == cfg.reset_at:
            cfg.reset_at = None
            self._reset_state()
            self._booted = False
            self._boot_until = self._now() + cfg.reset_time_s * cfg.time_scale
            return
        head = cmd.split(None, 1)[0].upper() if cmd else ""
        args = self._args(cmd)
        record = (n, cmd)
        if head in ("G0", "G1", "G2", "G3"):
            self._record(record)
            self._current = ("move", n, self._move_duration(args), from_sd)
            self._continue(self._now())
            return
        self._record(record)
        if head in ("G28", "G4", "M400", "M84"):
            if head == "G28":
                duration = cfg.home_time_s
                for axis in ("X", "Y", "Z"):
                    if axis in cmd or not any(a in cmd for a in "XYZ"):
                        self._pos[axis] = 0.0
            elif head == "G4":
                duration = args.get("P", 0.0) / 1000.0 + args.get("S", 0.0)
            else:
                duration = 0.0
            self._current = ("sync", n, duration * cfg.time_scale, None, from_sd)
            return
        if head == "M109":
            self._hotend.target = args.get("S", args.get("R", self._hotend.target))
            self._current = ("heat", n, "hotend", self._sim_now(), from_sd)
            return
        if head == "M190":
            self._bed.target = args.get("S", args.get("R", self._bed.target))
            self._current = ("heat", n, "bed", self._sim_now(), from_sd)
            return
        if from_sd:
            return
        if head == "M105":
            t, b = self._temps()
            self._ok_temp(
                n, f"ok T:{t:.1f} /{self._hotend.target:.1f} B:{b:.1f} /{self._bed.target:.1f} @:0 B@:0"
            )
            return
        if head == "M104":
            self._hotend.target = args.get("S", 0.0)
        elif head == "M140":
            self._bed.target = args.get("S", 0.0)
        elif head == "M110":
            self._last_n = int(args.get("N", 0))
        elif head == "M115":
            self._ok(n, FIRMWARE_IDENTITY)
            return
        elif head == "M114":
            p = self._pos
            self._ok(
                n,
                f"X:{p['X']:.2f} Y:{p['Y']:.2f} Z:{p['Z']:.2f} E:{p['E']:.2f} Count X: "
                f"{p['X']:.2f} Y:{p['Y']:.2f} Z:{p['Z']:.2f}",
            )
            return
        elif head == "G90":
            self._relative = False
        elif head == "G91":
            self._relative = True
        elif head == "M82":
            self._relative_e = False
        elif head == "M83":
            self._relative_e = True
        elif head == "G92":
            for k, v in args.items():
                if k in self._pos:
                    self._pos[k] = v
        elif head == "M28":
            name = cmd.split(None, 1)[1].strip().upper() if " " in cmd else "UNTITLED.GCO"
            self._saving = (name, [])
            self._ok(n, f"Writing to file: {name}")
            return
        elif head == "M30":
            name = cmd.split(None, 1)[1].strip().upper() if " " in cmd else ""
            if cfg.sd_files.pop(name, None) is not None:
                self._ok(n, f"File deleted:{name}")
            else:
                self._ok(n, f"Deletion failed, File: {name}.")
            return
        elif head == "M23":
            name = cmd.split(None, 1)[1].strip().upper() if " " in cmd else ""
            if name in cfg.sd_files:
                self._sd_name = name
                self._sd_total = sum(len(x) + 1 for x in cfg.sd_files[name])
                self._ok(n, f"File opened: {name} Size: {self._sd_total}", "File selected")
            else:
                self._ok(n, f"open failed, File: {name}.")
            return
        elif head == "M24":
            if self._sd_name:
                self._sd_print = deque(cfg.sd_files[self._sd_name])
        elif head == "M27":
            if self._sd_print is not None:
                left = sum(len(x) + 1 for x in self._sd_print)
                self._ok(n, f"SD printing byte {self._sd_total - left}/{self._sd_total}")
            else:
                self._ok(n, "Not SD printing")
            return
        elif head == "M20":
            self._ok(n, "Begin file list", *sorted(cfg.sd_files), "End file list")
            return
        elif head in ("M106", "M107", "M117", "G21", "M18", "M42", "M280", "M999", "T0"):
            pass
        else:
            self._ok(n, f'echo:Unknown command: "{cmd}"')
            return
        self._ok(n)

    def _ok_temp(self, n: int | None, line: str) -> None:
        if n is not None and n in self.config.lost_oks and n not in self._injected_lost:
            self._injected_lost.add(n)
            return
        self._reply(line)

    def _temps(self) -> tuple[float, float]:
        now = self._sim_now()
        return self._hotend.update(now), self._bed.update(now)

    def _move_duration(self, args: dict[str, float]) -> float:
        if "F" in args:
            self._feed = args["F"]
        dist2 = 0.0
        for axis in ("X", "Y", "Z", "E"):
            if axis in args:
                rel = self._relative_e if axis == "E" else self._relative
                target = self._pos[axis] + args[axis] if rel else args[axis]
                if axis != "E":
                    dist2 += (target - self._pos[axis]) ** 2
                self._pos[axis] = target
        if self.config.move_time_s is not None:
            return self.config.move_time_s * self.config.time_scale
        speed = max(self._feed / 60.0, 0.1)
        return math.sqrt(dist2) / speed * self.config.time_scale

    def _continue(self, now: float) -> float | None:
        kind = self._current[0]
        if kind == "move":
            _, n, duration, from_sd = self._current
            if len(self._planner) >= self.config.planner_blocks:
                return max(0.0, self._planner[0] - now)
            start = max(now, self._planner[-1] if self._planner else now)
            self._planner.append(start + duration)
            self._current = None
            if not from_sd:
                self._ok(n)
            return None
        if kind == "sync":
            _, n, duration, until, from_sd = self._current
            if until is None:
                if self._planner:
                    return max(0.0, self._planner[-1] - now)
                until = now + duration
                self._current = ("sync", n, duration, until, from_sd)
            if now < until:
                return until - now
            self._current = None
            if not from_sd:
                self._ok(n)
            return None
        _, n, which, last_report, from_sd = self._current
        t, b = self._temps()
        heater = self._hotend if which == "hotend" else self._bed
        if abs(heater.current - heater.target) < 0.5 or heater.target <= self.config.ambient_c:
            self._current = None
            if not from_sd:
                self._ok(n)
            return None
        sim_now = self._sim_now()
        if sim_now - last_report >= 1.0:
            if which == "hotend":
                self._reply(f"T:{t:.1f} E:0 W:?")
            else:
                self._reply(f"T:{t:.1f} E:0 B:{b:.1f}")
            self._current = (kind, n, which, sim_now, from_sd)
        return max(0.0, (last_report + 1.0 - sim_now) * self.config.time_scale)

    def _record(self, record: tuple[int | None, str]) -> None:
        self.executed_count += 1
        if record[0] is not None:
            self._digest.update(record[1].encode() + b"\n")
        if self.config.record_executed:
            self.executed.append(record)

    @property
    def executed_digest(self) -> str:
        """SHA-256 over the numbered commands executed, in order (one per line)."""
        return self._digest.hexdigest()

    def job_commands(self) -> list[str]:
        """The commands executed that carried a line number (what the host sent and the printer ran)."""
        return [cmd for n, cmd in self.executed if n is not None]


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
        if self.is_open:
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
            with self.sim._cv:
                self.sim._out.clear()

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


def register_url_handler() -> None:
    """Make ``um2sim://`` known to ``serial.serial_for_url``."""
    package = "acetadesk.printing"
    if package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(package)


# ------------------------------------------------------------------------------------------
# Serving the simulator to other programs


def _pump(sim: SimulatedUM2, read_host, write_host, stop: threading.Event) -> None:
    def upstream() -> None:
        while not stop.is_set():
            data = read_host()
            if data is None:
                stop.set()
                return
            if data:
                sim.host_write(data)

    threading.Thread(target=upstream, daemon=True).start()
    while not stop.is_set():
        data = sim.host_read(4096, 0.05)
        if data:
            write_host(data)


def serve_pty(sim: SimulatedUM2) -> None:
    """Serve the printer on a pseudo-terminal (POSIX) and print its path; runs until interrupted."""
    import pty
    import tty

    master, slave = pty.openpty()
    tty.setraw(slave)
    print(os.ttyname(slave), flush=True)
    sim.attach()
    stop = threading.Event()

    def read_host() -> bytes:
        import select

        ready, _, _ = select.select([master], [], [], 0.05)
        return os.read(master, 4096) if ready else b""

    _pump(sim, read_host, lambda d: os.write(master, d), stop)


def serve_tcp(sim: SimulatedUM2, port: int, host: str = "127.0.0.1") -> None:
    """Serve the printer on TCP for ``socket://host:port``; each connection resets the board."""
    server = socket.create_server((host, port))
    print(f"socket://{host}:{server.getsockname()[1]}", flush=True)
    while True:
        conn, _ = server.accept()
        conn.settimeout(0.05)
        sim.attach()
        stop = threading.Event()

        def read_host(conn=conn) -> bytes | None:
            try:
                data = conn.recv(4096)
                return data if data else None
            except TimeoutError:
                return b""
            except OSError:
                return None

        try:
            _pump(sim, read_host, conn.sendall, stop)
        except OSError:
            pass
        finally:
            conn.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m acetadesk.printing.simulator --pty | --tcp PORT [--time-scale S]``."""
    parser = argparse.ArgumentParser(description="A simulated Ultimaker 2+ on a serial line")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal")
    group.add_argument("--tcp", type=int, metavar="PORT", help="serve on TCP (0: any free port)")
    parser.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="real seconds per simulated second (0.01 = 100 x faster)",
    )
    parser.add_argument("--latency-ms", type=float, default=0.0)
    args = parser.parse_args(argv)
    sim = SimulatedUM2(SimulatorConfig(time_scale=args.time_scale, reply_latency_s=args.latency_ms / 1000.0))
    try:
        if args.pty:
            serve_pty(sim)
        else:
            serve_tcp(sim, args.tcp)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
