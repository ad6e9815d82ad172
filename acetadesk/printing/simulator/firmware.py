"""A simulated Ultimaker 2+ (Ultimaker2Marlin) on the far end of a serial line, for tests and benches.

Long because: one state machine (receive buffer, command buffer, planner, heaters, SD card) and its
command table (a ``_gcode_<CMD>`` method per command, as OctoPrint's virtual printer has), which
reads and changes that state everywhere; split in two, each half would reach into the other's privates.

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
(the ``um2sim://`` scheme is registered by `register`), or serve it on a pseudo-terminal
or TCP port: ``python -m acetadesk.printing.simulator --pty`` / ``--tcp 5555``.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import ClassVar

from serial.serialutil import SerialException

from acetadesk.printing.simulator.config import (
    FIRMWARE_IDENTITY,
    MAX_CMD_SIZE,
    Executed,
    SimulatorConfig,
    _Chunk,
    _Command,
    _Heat,
    _Heater,
    _Move,
    _Upload,
    _Wait,
)


class SimulatedUM2:
    """The simulated firmware with its own thread; the host side is `SimSerial`."""

    _names = itertools.count(1)
    registry: ClassVar[dict[str, SimulatedUM2]] = {}

    def __init__(self, config: SimulatorConfig | None = None, name: str | None = None) -> None:
        self.config = config or SimulatorConfig()
        self.name = name or f"sim{next(self._names)}"
        SimulatedUM2.registry[self.name] = self
        self._cv = threading.Condition()
        self._wire: deque[_Chunk] = deque()
        self._wire_free_at = 0.0
        self._out: deque[_Chunk] = deque()
        self.executed: list[Executed] = []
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
            if self.connected:
                raise SerialException(f"could not open port {self.url}: it is in use by another connection")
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

    def reset_board(self) -> None:
        """The board restarts (DTR pulsed): what it was doing stops, heaters off, then ``start``."""
        with self._cv:
            self._reset_state()
            self._booted = False
            self._boot_until = self._now() + self.config.reset_time_s * self.config.time_scale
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
        """Bytes from the host onto the wire; they reach the receive buffer at the baud rate, line
        by line (a line of a long write arrives when its own bytes have, not when the write's)."""
        with self._cv:
            if self.disconnected:
                raise SerialException("write failed: device disconnected")
            now = self._now()
            for piece in bytes(data).splitlines(keepends=True):
                start = max(now, self._wire_free_at)
                arrive = start + len(piece) * 10.0 / self.config.baudrate
                self._wire_free_at = arrive
                self._wire.append(_Chunk(arrive, piece))
            self._cv.notify_all()

    def host_read(self, size: int, timeout: float | None) -> bytes:
        """Up to ``size`` bytes of replies that have reached the host, waiting at most ``timeout``."""
        deadline = None if timeout is None else self._now() + timeout
        with self._cv:
            while True:
                if self.disconnected:
                    raise SerialException("read failed: device disconnected")
                now = self._now()
                if self._out and self._out[0].at <= now:
                    buf = bytearray()
                    while self._out and self._out[0].at <= now and len(buf) < size:
                        chunk = self._out.popleft()
                        take = chunk.data[: size - len(buf)]
                        buf += take
                        if len(take) < len(chunk.data):
                            self._out.appendleft(_Chunk(chunk.at, chunk.data[len(take) :]))
                    return bytes(buf)
                if deadline is not None and now >= deadline:
                    return b""
                wait = None if deadline is None else deadline - now
                if self._out:
                    wait = self._out[0].at - now if wait is None else min(wait, self._out[0].at - now)
                self._cv.wait(timeout=max(0.0, wait) if wait is not None else 0.05)

    def clear_replies(self) -> None:
        """Forget the replies not read yet (the host flushed its input buffer)."""
        with self._cv:
            self._out.clear()

    def host_in_waiting(self) -> int:
        """Reply bytes ready for the host."""
        with self._cv:
            now = self._now()
            return sum(len(c.data) for c in self._out if c.at <= now)

    # -- firmware state --------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._rx = bytearray()
        self._cmdbuf: deque[tuple[int | None, str]] = deque()
        self._line = bytearray()
        self._comment = False
        self._last_n = 0
        self._planner: deque[float] = deque()
        self._current: _Move | _Wait | _Heat | None = None
        self._pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self._feed = 3000.0
        self._relative = False
        self._relative_e = False
        ambient = self.config.ambient_c
        # a restart switches the heaters off; they cool from where they are
        heaters: tuple[_Heater, _Heater] | None = getattr(self, "_heaters", None)
        hot, bed = (h.update(self._sim_now()) for h in heaters) if heaters else (ambient, ambient)
        self._hotend = _Heater(hot, rate=self.config.hotend_rate_c_s, at=self._sim_now(), ambient=ambient)
        self._bed = _Heater(bed, rate=self.config.bed_rate_c_s, at=self._sim_now(), ambient=ambient)
        self._heaters = (self._hotend, self._bed)
        self._saving: _Upload | None = None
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
        self._out.append(_Chunk(t, "".join(f"{ln}\n" for ln in lines).encode()))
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
                    wait = min(wait, max(0.0, self._wire[0].at - now))
                if self._planner:
                    wait = min(wait, max(0.0, self._planner[0] - now))
                if wait > 0:
                    self._cv.wait(timeout=min(wait, 0.05))

    def _deliver(self, now: float) -> None:
        cap = self.config.rx_buffer_bytes
        while self._wire and self._wire[0].at <= now:
            chunk = self._wire.popleft().data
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
                    self._reply(self.config.checksum_error_line.format(last=self._last_n))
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
        self._record(Executed(None, "M112"))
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
            if cmd.startswith("M29"):
                self.config.sd_files[self._saving.name] = self._saving.lines
                self._saving = None
                self._reply("Done saving file.")
            else:
                self._saving.lines.append(cmd)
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
        self._record(Executed(n, cmd))
        handler = self._HANDLERS.get(head)
        if handler is None:
            if not from_sd:
                self._ok(n, f'echo:Unknown command: "{cmd}"')
            return
        handler(self, _Command(n, cmd, self._args(cmd), from_sd))

    # -- one handler per command (``_gcode_<CMD>``); each answers ``ok`` itself -------------
    def _gcode_move(self, c: _Command) -> None:
        self._current = _Move(c.n, self._move_duration(c.args), c.from_sd)
        self._continue(self._now())

    def _gcode_G28(self, c: _Command) -> None:
        for axis in ("X", "Y", "Z"):
            if axis in c.text or not any(a in c.text for a in "XYZ"):
                self._pos[axis] = 0.0
        self._wait(c, self.config.home_time_s)

    def _gcode_G4(self, c: _Command) -> None:
        self._wait(c, c.args.get("P", 0.0) / 1000.0 + c.args.get("S", 0.0))

    def _gcode_sync(self, c: _Command) -> None:  # M400, M84: when the planner is empty
        self._wait(c, 0.0)

    def _wait(self, c: _Command, duration_s: float) -> None:
        self._current = _Wait(c.n, duration_s * self.config.time_scale, None, c.from_sd)

    def _gcode_M109(self, c: _Command) -> None:
        self._hotend.target = c.args.get("S", c.args.get("R", self._hotend.target))
        self._current = _Heat(c.n, "hotend", self._sim_now(), c.from_sd)

    def _gcode_M190(self, c: _Command) -> None:
        self._bed.target = c.args.get("S", c.args.get("R", self._bed.target))
        self._current = _Heat(c.n, "bed", self._sim_now(), c.from_sd)

    def _gcode_M104(self, c: _Command) -> None:
        self._hotend.target = c.args.get("S", 0.0)
        self._done(c)

    def _gcode_M140(self, c: _Command) -> None:
        self._bed.target = c.args.get("S", 0.0)
        self._done(c)

    def _gcode_M105(self, c: _Command) -> None:
        if c.from_sd:
            return
        t, b = self._temps()
        self._ok_temp(
            c.n, f"ok T:{t:.1f} /{self._hotend.target:.1f} B:{b:.1f} /{self._bed.target:.1f} @:0 B@:0"
        )

    def _gcode_M110(self, c: _Command) -> None:
        self._last_n = int(c.args.get("N", 0))
        self._done(c)

    def _gcode_M115(self, c: _Command) -> None:
        if not c.from_sd:
            self._ok(c.n, FIRMWARE_IDENTITY)

    def _gcode_M114(self, c: _Command) -> None:
        p = self._pos
        if not c.from_sd:
            self._ok(
                c.n,
                f"X:{p['X']:.2f} Y:{p['Y']:.2f} Z:{p['Z']:.2f} E:{p['E']:.2f} Count X: "
                f"{p['X']:.2f} Y:{p['Y']:.2f} Z:{p['Z']:.2f}",
            )

    def _modes(self, relative: bool | None = None, relative_e: bool | None = None) -> None:
        if relative is not None:
            self._relative = relative
        if relative_e is not None:
            self._relative_e = relative_e

    def _gcode_G90(self, c: _Command) -> None:
        self._modes(relative=False)
        self._done(c)

    def _gcode_G91(self, c: _Command) -> None:
        self._modes(relative=True)
        self._done(c)

    def _gcode_M82(self, c: _Command) -> None:
        self._modes(relative_e=False)
        self._done(c)

    def _gcode_M83(self, c: _Command) -> None:
        self._modes(relative_e=True)
        self._done(c)

    def _gcode_G92(self, c: _Command) -> None:
        for k, v in c.args.items():
            if k in self._pos:
                self._pos[k] = v
        self._done(c)

    @staticmethod
    def _file_name(c: _Command, default: str = "") -> str:
        return c.text.split(None, 1)[1].strip().upper() if " " in c.text else default

    def _gcode_M28(self, c: _Command) -> None:
        name = self._file_name(c, "UNTITLED.GCO")
        self._saving = _Upload(name, [])
        self._ok(c.n, f"Writing to file: {name}")

    def _gcode_M30(self, c: _Command) -> None:
        name = self._file_name(c)
        if self.config.sd_files.pop(name, None) is not None:
            self._ok(c.n, f"File deleted:{name}")
        else:
            self._ok(c.n, f"Deletion failed, File: {name}.")

    def _gcode_M23(self, c: _Command) -> None:
        name = self._file_name(c)
        files = self.config.sd_files
        if name in files:
            self._sd_name = name
            self._sd_total = sum(len(x) + 1 for x in files[name])
            self._ok(c.n, f"File opened: {name} Size: {self._sd_total}", "File selected")
        else:
            self._ok(c.n, f"open failed, File: {name}.")

    def _gcode_M24(self, c: _Command) -> None:
        if self._sd_name:
            self._sd_print = deque(self.config.sd_files[self._sd_name])
        self._done(c)

    def _gcode_M27(self, c: _Command) -> None:
        if self._sd_print is not None:
            left = sum(len(x) + 1 for x in self._sd_print)
            self._ok(c.n, f"SD printing byte {self._sd_total - left}/{self._sd_total}")
        else:
            self._ok(c.n, "Not SD printing")

    def _gcode_M20(self, c: _Command) -> None:
        self._ok(c.n, "Begin file list", *sorted(self.config.sd_files), "End file list")

    def _gcode_accept(self, c: _Command) -> None:  # understood, nothing to simulate
        self._done(c)

    _HANDLERS: ClassVar[dict[str, Callable[[SimulatedUM2, _Command], None]]] = {
        "G0": _gcode_move,
        "G1": _gcode_move,
        "G2": _gcode_move,
        "G3": _gcode_move,
        "G4": _gcode_G4,
        "G28": _gcode_G28,
        "G90": _gcode_G90,
        "G91": _gcode_G91,
        "G92": _gcode_G92,
        "M20": _gcode_M20,
        "M23": _gcode_M23,
        "M24": _gcode_M24,
        "M27": _gcode_M27,
        "M28": _gcode_M28,
        "M30": _gcode_M30,
        "M82": _gcode_M82,
        "M83": _gcode_M83,
        "M84": _gcode_sync,
        "M400": _gcode_sync,
        "M104": _gcode_M104,
        "M105": _gcode_M105,
        "M109": _gcode_M109,
        "M110": _gcode_M110,
        "M114": _gcode_M114,
        "M115": _gcode_M115,
        "M140": _gcode_M140,
        "M190": _gcode_M190,
        **dict.fromkeys(("M106", "M107", "M117", "G21", "M18", "M42", "M280", "M999", "T0"), _gcode_accept),
    }
    """What the firmware does with each command it knows; others are answered 'Unknown command'."""

    def _done(self, c: _Command) -> None:
        if not c.from_sd:
            self._ok(c.n)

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
        current = self._current
        if isinstance(current, _Move):
            if len(self._planner) >= self.config.planner_blocks:
                return max(0.0, self._planner[0] - now)
            start = max(now, self._planner[-1] if self._planner else now)
            self._planner.append(start + current.duration_s)
            self._current = None
            if not current.from_sd:
                self._ok(current.n)
            return None
        if isinstance(current, _Wait):
            if current.until is None:
                if self._planner:
                    return max(0.0, self._planner[-1] - now)
                current.until = now + current.duration_s
            if now < current.until:
                return current.until - now
            self._current = None
            if not current.from_sd:
                self._ok(current.n)
            return None
        assert isinstance(current, _Heat)
        t, b = self._temps()
        heater = self._hotend if current.which == "hotend" else self._bed
        if abs(heater.current - heater.target) < 0.5 or heater.target <= self.config.ambient_c:
            self._current = None
            if not current.from_sd:
                self._ok(current.n)
            return None
        sim_now = self._sim_now()
        if sim_now - current.last_report >= 1.0:
            self._reply(f"T:{t:.1f} E:0 W:?" if current.which == "hotend" else f"T:{t:.1f} E:0 B:{b:.1f}")
            current.last_report = sim_now
        return max(0.0, (current.last_report + 1.0 - sim_now) * self.config.time_scale)

    def _record(self, record: Executed) -> None:
        self.executed_count += 1
        if record.number is not None:
            self._digest.update(record.command.encode() + b"\n")
        if self.config.record_executed:
            self.executed.append(record)

    def hang(self) -> None:
        """Stop answering without a word (a firmware that hangs), as a fault to test against."""
        with self._cv:
            self.halted = True
            self._cv.notify_all()

    @property
    def sd_printing(self) -> bool:
        """True while the printer prints a file from its card."""
        with self._cv:
            return self._sd_print is not None

    def heater_targets(self) -> tuple[float, float]:
        """The hot end's and the bed's target temperatures (0: off)."""
        with self._cv:
            return self._hotend.target, self._bed.target

    @property
    def executed_digest(self) -> str:
        """SHA-256 over the numbered commands executed, in order (one per line)."""
        return self._digest.hexdigest()

    def job_commands(self) -> list[str]:
        """The commands executed that carried a line number (what the host sent and the printer ran)."""
        return [cmd for n, cmd in self.executed if n is not None]
