"""The USB sender against the simulated UM2+: every scenario ends with each job line executed exactly
once and in order, or with the job stopped safely and recorded as failed."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import serial

from acetadesk.printing.gcode import GcodeError, checksum, frame, iter_job_lines
from acetadesk.printing.jobs import JobRecord, PrintJobRecorder
from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
from acetadesk.printing.usb.connection import (
    PrinterConnection,
    PrinterConnectionError,
    SenderSettings,
    classify_line,
    parse_temperatures,
)

FAST = {"time_scale": 0.001, "reset_time_s": 0.05}


def write_job(path: Path, moves: int = 600, heat: bool = True, layers: int = 10) -> Path:
    """A small, complete Marlin job: heat, home, then moves in layers with CuraEngine's marks
    (``;LAYER_COUNT:``, ``;LAYER:``, ``;TIME_ELAPSED:``, ``;End of Gcode``)."""
    per_layer = max(1, moves // layers)
    lines = [";FLAVOR:Marlin", ";TIME:600", f";LAYER_COUNT:{-(-moves // per_layer)}"]
    if heat:
        lines += ["M140 S60", "M190 S60", "M104 S200", "M109 S200"]
    lines += ["G28 ;home", "G92 E0", "M117 Printing: case N1; go"]
    for i in range(moves):
        if i % per_layer == 0:
            layer = i // per_layer
            if layer:
                lines.append(f";TIME_ELAPSED:{layer * 60 / layers * 10:.1f}")
            lines.append(f";LAYER:{layer}")
        lines.append(f"G1 X{(i * 37) % 200 + 0.5:.3f} Y{(i * 53) % 200 + 0.25:.3f} E{i * 0.05:.5f} F3000")
    lines += [f";TIME_ELAPSED:{600:.1f}", "M104 S0", "M140 S0", "M84", ";End of Gcode"]
    path.write_text("\n".join(lines) + "\n")
    return path


def wait_until(condition, timeout: float = 20.0, what: str = "the condition") -> None:
    """Poll ``condition`` until it holds, failing after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def settings(**kw) -> SenderSettings:
    base = {
        "reset_wait_s": 2.0,
        "handshake_timeout_s": 2.0,
        "move_timeout_s": 1.0,
        "default_timeout_s": 1.0,
        "home_timeout_s": 2.0,
        "heat_timeout_s": 1.0,
        "long_timeout_s": 2.0,
        "temperature_interval_s": 0.05,
        "progress_interval_s": 0.02,
        "keep_awake": False,
    }
    base.update(kw)
    return SenderSettings(**base)


class Run:
    """One printer, one connection, one job; what the printer executed and what the host sent."""

    def __init__(
        self,
        tmp_path: Path,
        sim_config: SimulatorConfig | None = None,
        sender: SenderSettings | None = None,
        moves: int = 600,
        heat: bool = False,
    ):
        self.sim = SimulatedUM2(sim_config or SimulatorConfig(**FAST))
        self.conn = PrinterConnection(self.sim.url, settings=sender or settings())
        self.job = write_job(tmp_path / "job.gcode", moves, heat)
        self.expected = [line.command for line in iter_job_lines(self.job)]
        self.job_numbers: list[int] = []
        self.events = []
        self.conn.sent_hook = lambda n, origin, cmd: self.job_numbers.append(n) if origin == "job" else None
        self.conn.subscribe(self.events.append)

    def start(self):
        self.conn.connect()
        self.conn.start_job(self.job)
        return self

    def finish(self, timeout: float = 60):
        outcome = self.conn.wait(timeout)
        assert outcome is not None, "the job did not end"
        return outcome

    def executed_job_lines(self) -> list[str]:
        numbers = set(self.job_numbers)
        return [cmd for n, cmd in self.sim.executed if n in numbers]

    def executed_numbers(self) -> list[int]:
        numbers = set(self.job_numbers)
        return [n for n, _ in self.sim.executed if n in numbers]

    def close(self):
        self.conn.close()

    def kinds(self, kind: str):
        return [e for e in self.events if e.kind == kind]


@pytest.fixture
def run_factory(tmp_path):
    runs = []

    def make(**kw) -> Run:
        r = Run(tmp_path, **kw)
        runs.append(r)
        return r

    yield make
    for r in runs:
        r.close()


def assert_exactly_once_in_order(run: Run):
    assert run.executed_job_lines() == run.expected
    numbers = run.executed_numbers()
    assert numbers == sorted(set(numbers))


def test_clean_job_keeps_the_window_and_runs_every_line_once(run_factory):
    run = run_factory(heat=True).start()
    out = run.finish()
    assert out.outcome == "finished" and out.all_acknowledged
    assert_exactly_once_in_order(run)
    assert run.sim.dropped_bytes == 0
    assert run.sim.max_rx_fill <= 127
    assert out.progress.resends == 0 and out.progress.lines_acked == len(run.expected)
    assert run.conn.firmware.name.startswith("Marlin Ultimaker2")
    # the M117 text lost its ':' (ends a command) and its capital N (a line number)
    assert "M117 Printing case n1" in run.executed_job_lines()


def test_window_never_overflows_while_the_planner_is_full(run_factory):
    # slow moves: the planner fills, the firmware stops reading, the receive buffer fills up
    run = run_factory(
        sim_config=SimulatorConfig(move_time_s=0.4, time_scale=0.01, reset_time_s=5), moves=80
    ).start()
    out = run.finish()
    assert out.outcome == "finished"
    assert run.sim.dropped_bytes == 0
    assert 80 <= run.sim.max_rx_fill <= 127  # it did fill, but never beyond the window
    assert_exactly_once_in_order(run)


def test_simulator_drops_bytes_beyond_its_buffer_and_acks_moves_when_queued():
    sim = SimulatedUM2(SimulatorConfig(move_time_s=0.2, time_scale=1.0, reset_time_s=0.0))
    port = serial.serial_for_url(sim.url, timeout=0.05)
    try:
        assert b"start" in port.read(200)
        port.write(b"N0 M110 N0*125\n")
        assert b"ok" in port.read(10)
        lines = [frame(i, f"G1 X{i} F600") for i in range(1, 41)]

        def send_and_wait_ok(line: str) -> float:
            t = time.monotonic()
            port.write((line + "\n").encode())
            got = b""
            while b"ok" not in got and time.monotonic() - t < 2.0:
                got += port.read(3)
            assert got.strip() == b"ok"
            return time.monotonic() - t

        for line in lines[:16]:
            send_and_wait_ok(line)
        assert len(sim.job_commands()) < 16  # 16 moves acknowledged when queued, before they ran
        assert send_and_wait_ok(lines[16]) > 0.1  # planner full: the 17th waits for a move to end
        port.write(("\n".join(lines[17:]) + "\n").encode())  # > 128 bytes at once
        time.sleep(0.3)
        assert sim.dropped_bytes > 0
    finally:
        port.close()


def test_resend_after_checksum_errors(run_factory):
    run = run_factory(sim_config=SimulatorConfig(checksum_errors={20, 21, 150, 400}, **FAST)).start()
    out = run.finish()
    assert out.outcome == "finished" and out.all_acknowledged
    assert_exactly_once_in_order(run)
    assert run.sim.resends_requested >= 4
    assert out.progress.resends >= 4
    assert out.progress.resends_per_1000 > 0
    assert {e.data for e in run.kinds("resend")} >= {20, 150, 400}


def test_silent_long_commands_and_heating_status_lines(run_factory):
    cfg = SimulatorConfig(
        time_scale=0.02,
        reset_time_s=0.05,
        home_time_s=60,
        move_time_s=0.0,
        hotend_rate_c_s=4.0,
        bed_rate_c_s=2.0,
    )
    # G28 is silent for 1.2 s real and heating takes ~3 s real: longer than the 1 s heat timeout,
    # but the once-a-second status lines keep the line alive
    run = run_factory(
        sim_config=cfg, moves=50, heat=True, sender=settings(home_timeout_s=5.0, heat_timeout_s=1.0)
    ).start()
    out = run.finish()
    assert out.outcome == "finished"
    assert_exactly_once_in_order(run)
    temps = [e.data for e in run.kinds("temperature")]
    assert any(t.hotend and t.hotend > 150 for t in temps)
    assert any(t.bed and t.bed >= 59 for t in temps)
    assert out.progress.resends == 0  # no timeout fired


def test_lost_ok_is_recovered(run_factory):
    run = run_factory(sim_config=SimulatorConfig(lost_oks={30, 300}, **FAST)).start()
    out = run.finish()
    assert out.outcome == "finished" and out.all_acknowledged
    assert_exactly_once_in_order(run)


def test_lost_ok_of_the_last_line_times_out_and_resynchronises(run_factory):
    run = run_factory(sim_config=SimulatorConfig(**FAST), moves=40)
    hook = run.conn.sent_hook

    def lose_the_final_ok(n, origin, cmd):
        hook(n, origin, cmd)
        if origin == "sync" and not run.sim.config.lost_oks:
            run.sim.config.lost_oks = {n}  # the final M105's "ok T:" never arrives

    run.conn.sent_hook = lose_the_final_ok
    run.start()
    out = run.finish()
    assert out.outcome == "finished" and out.all_acknowledged
    assert_exactly_once_in_order(run)
    assert any("timeout" in e.message for e in run.kinds("resend"))


def test_disconnect_mid_job_fails_and_is_recorded(run_factory, tmp_path):
    run = run_factory(sim_config=SimulatorConfig(disconnect_at=200, **FAST))
    record = JobRecord(tmp_path / "jobs.sqlite")
    job = record.start("print", "2024-017", gcode=run.job)
    run.conn.subscribe(PrintJobRecorder(record, job))
    run.start()
    out = run.finish()
    assert out.outcome == "failed" and not out.all_acknowledged
    assert "disconnected" in out.message
    executed = run.executed_job_lines()
    assert executed == run.expected[: len(executed)] and len(executed) < len(run.expected)
    row = record.get(job)
    assert row["outcome"] == "failed" and "disconnected" in row["message"]


@pytest.mark.parametrize(
    "error_lines",
    [
        ("Error:0", ": Extruder switched off. MINTEMP triggered !", "Error:Printer halted. kill() called!"),
        ("Error:0", ": Extruder switched off. MAXTEMP triggered !"),
        ("Error:Printer stopped due to errors. Fix the error and use M999 to restart.",),
        ("!! thermal runaway",),
        ("Error:Heating failed",),
    ],
)
def test_firmware_error_mid_job_stops_and_is_recorded(run_factory, tmp_path, error_lines):
    cfg = SimulatorConfig(firmware_error_at=120, firmware_error_lines=error_lines, **FAST)
    run = run_factory(sim_config=cfg)
    record = JobRecord(tmp_path / "jobs.sqlite")
    job = record.start("print", "2024-018", gcode=run.job)
    run.conn.subscribe(PrintJobRecorder(record, job))
    run.start()
    out = run.finish()
    assert out.outcome == "failed"
    assert error_lines[0] in out.message
    executed = run.executed_job_lines()
    assert executed == run.expected[: len(executed)] and len(executed) < len(run.expected)
    assert record.get(job)["outcome"] == "failed"
    assert run.conn.state == "error"


def test_printer_reset_mid_job_fails(run_factory):
    run = run_factory(sim_config=SimulatorConfig(reset_at=150, **FAST)).start()
    out = run.finish()
    assert out.outcome == "failed" and "restarted" in out.message
    executed = run.executed_job_lines()
    assert executed == run.expected[: len(executed)]


def test_printer_that_stops_answering_fails(run_factory):
    run = run_factory(sim_config=SimulatorConfig(**FAST), sender=settings(move_timeout_s=0.2, max_timeouts=2))
    run.start()
    wait_until(lambda: run.conn.progress.lines_acked > 5, what="the job to start")
    run.sim.hang()  # hangs without a word
    out = run.finish()
    assert out.outcome == "failed" and "stopped answering" in out.message


def test_a_line_that_never_gets_through_is_an_unreliable_link(run_factory):
    run = run_factory(sim_config=SimulatorConfig(corrupt_always={50}, **FAST)).start()
    out = run.finish()
    assert out.outcome == "failed" and "unreliable link" in out.message
    executed = run.executed_job_lines()
    assert executed == run.expected[: len(executed)] and len(executed) < 60


def test_pause_parks_and_resume_restores(run_factory):
    cfg = SimulatorConfig(time_scale=0.01, move_time_s=0.2, reset_time_s=0.05)
    run = run_factory(sim_config=cfg, moves=300).start()
    wait_until(lambda: run.conn.progress.lines_acked >= 60, what="60 lines")
    run.conn.pause()
    wait_until(lambda: run.conn.state == "paused", 10, "the pause")
    at_pause = len(run.executed_job_lines())
    polls = sum(1 for _, c in run.sim.executed if c == "M105")
    # the sender goes on polling temperatures while paused: a few polls prove time went by ...
    wait_until(
        lambda: sum(1 for _, c in run.sim.executed if c == "M105") >= polls + 3, 10, "polls while paused"
    )
    assert len(run.executed_job_lines()) == at_pause  # ... and no job line was sent meanwhile
    tail = [cmd for _, cmd in run.sim.executed if cmd != "M105"][-7:]
    assert tail == ["M400", "M114", "G91", "G1 E-5 F1500", "G1 Z10 F600", "G90", "G28 X0 Y0"]
    parked_at = run.conn.parked_position
    assert set(parked_at) >= {"X", "Y", "Z", "E"}
    run.conn.resume()
    out = run.finish()
    assert out.outcome == "finished"
    assert_exactly_once_in_order(run)
    commands = [cmd for _, cmd in run.sim.executed]
    back = next(c for c in commands[commands.index("G28 X0 Y0") :] if c.startswith("G1 X"))
    assert f"X{parked_at['X']:.3f}" in back and f"Y{parked_at['Y']:.3f}" in back
    assert any(c.startswith("G92 E") for c in commands)


def test_cancel_switches_off_and_parks(run_factory):
    # moves of 10 ms: the job lasts 3 s, so a loaded machine still cancels it midway
    run = run_factory(
        sim_config=SimulatorConfig(time_scale=0.01, move_time_s=1.0, reset_time_s=0.05), moves=300
    ).start()
    wait_until(lambda: run.conn.progress.lines_acked >= 40, what="40 lines")
    run.conn.cancel()
    out = run.finish()
    assert out.outcome == "cancelled" and not out.all_acknowledged
    commands = [cmd for _, cmd in run.sim.executed]
    assert commands[-9:] == [
        "M104 S0",
        "M140 S0",
        "M107",
        "G91",
        "G1 E-2 F1500",
        "G1 Z10 F600",
        "G90",
        "G28 X0 Y0",
        "M84",
    ]
    executed = run.executed_job_lines()
    assert executed == run.expected[: len(executed)] and len(executed) < len(run.expected)


def test_emergency_stop_halts_the_printer(run_factory):
    run = run_factory(
        sim_config=SimulatorConfig(time_scale=0.01, move_time_s=0.2, reset_time_s=0.05), moves=300
    ).start()
    wait_until(lambda: run.conn.progress.lines_acked >= 20, what="20 lines")
    run.conn.emergency_stop()
    out = run.finish()
    assert out.outcome == "emergency-stop"
    wait_until(lambda: run.sim.halted, 5, "the printer to halt")
    assert (None, "M112") in run.sim.executed
    assert run.sim.heater_targets() == (0.0, 0.0)


def test_progress_layers_and_eta(run_factory):
    run = run_factory(
        sim_config=SimulatorConfig(time_scale=0.01, move_time_s=0.05, reset_time_s=0.05), moves=400
    ).start()
    out = run.finish()
    progress = [e.data for e in run.kinds("progress")]
    acked = [p.lines_acked for p in progress]
    assert acked == sorted(acked) and len(progress) > 3
    assert max(p.layer or 0 for p in progress) >= 5
    etas = [p.eta_s for p in progress if p.eta_s is not None]
    assert etas and etas[-1] < etas[0]
    assert out.progress.layer_count == 10  # the file's ;LAYER_COUNT:
    assert out.progress.layer == 9 and out.progress.lines_acked == out.progress.lines_total


def test_ultigcode_is_refused_over_usb(run_factory, tmp_path):
    run = run_factory()
    run.conn.connect()
    ulti = tmp_path / "u.gcode"
    ulti.write_text(";FLAVOR:UltiGCode\n;TIME:10\nG1 X10 F3000\n")
    with pytest.raises(GcodeError, match="cold"):
        run.conn.start_job(ulti)


def test_sd_upload_and_start(run_factory):
    run = run_factory(moves=100)
    run.conn.connect()
    run.conn.start_job(run.job, upload_as="CASE017.GCO")
    out = run.finish()
    assert out.outcome == "finished"
    assert run.sim.config.sd_files["CASE017.GCO"] == run.expected
    wait_until(lambda: not run.sim.sd_printing, 5, "the card's print to end")
    from_sd = [cmd for n, cmd in run.sim.executed if n is None]
    assert from_sd[-len(run.expected) :] == run.expected  # printed from the card


def test_unreachable_port_says_what_to_do():
    conn = PrinterConnection("/dev/does-not-exist-acetadesk", settings=settings())
    with pytest.raises(PrinterConnectionError, match="Check the cable"):
        conn.connect()


@pytest.mark.parametrize(
    ("line", "hotend", "target", "bed"),
    [
        ("ok T:200.0 /200.0 B:60.0 /60.0 @:0 B@:0", 200.0, 200.0, 60.0),
        ("T:21.3/ 0.0", 21.3, 0.0, None),
        ("T:185.4 E:0 W:?", 185.4, None, None),
        ("T:201.0 E:0 B:58.2", 201.0, None, 58.2),
    ],
)
def test_temperature_reports(line, hotend, target, bed):
    t = parse_temperatures(line)
    assert (t.hotend, t.hotend_target, t.bed) == (hotend, target, bed)


@pytest.mark.parametrize(
    ("line", "kind"),
    [
        ("ok", "ok"),
        ("ok T:20.0 /0.0", "ok"),
        ("Resend: 12", "resend"),
        ("rs 12", "resend"),
        ("Error:checksum mismatch, Last Line: 11", "recoverable"),
        ("Error:Line Number is not Last Line Number+1, Last Line: 11", "recoverable"),
        ("Error:No Checksum with line number, Last Line: 3", "recoverable"),
        ("Error:0", "error"),  # a fault unless a Resend: follows
        (": Extruder switched off. MINTEMP triggered !", "fatal"),
        ("Error:Printer halted. kill() called!", "fatal"),
        ("!! heater decoupled", "fatal"),
        ("Printer stopped due to errors. Fix the error and use M999 to restart.", "fatal"),
        ("start", "start"),
        ("echo:busy: processing", "busy"),
        ("T:200.0 E:0 W:?", "temperature"),
        ('echo:Unknown command: "M999"', "info"),
    ],
)
def test_printer_lines_are_classified(line, kind):
    assert classify_line(line) == kind


def test_framing():
    assert frame(0, "M110 N0") == "N0 M110 N0*125"
    body = "N7 G1 X10"
    assert frame(7, "G1 X10") == f"{body}*{checksum(body)}"
