"""A print never starts from a file that is not a whole job, and never ends with the heaters on.

Through the CLI and the simulated UM2+: a refused file exits 2 before the port is opened (opening
resets a real UM2) and records no job; every way a job can stop (finished, cancelled, firmware
error, a reset, an unreliable link, a disconnect, an exception in the sender, closing, Ctrl+C,
SIGTERM) ends with heaters, fan and motors switched off.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from acetadesk.cli import main
from acetadesk.printing.gcode_check import IncompleteJob
from acetadesk.printing.jobs import JobRecord, PrintJobRecorder
from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
from acetadesk.printing.simulator.serving import serve_tcp
from acetadesk.printing.usb.connection import PrinterConnection

from .test_connection import FAST, settings, write_job

REPO = Path(__file__).resolve().parents[2]
HEATERS_OFF = ("M104 S0", "M140 S0")


def job_count() -> int:
    with JobRecord() as record:
        return len(record.list(0))


def truncated_job(path: Path, at_layer: int = 43, layers: int = 100) -> Path:
    """A complete job of ``layers`` layers cut short in the middle of ``at_layer`` (a lost copy)."""
    write_job(path, moves=layers * 5, layers=layers)
    text = path.read_text()
    cut = text.index(f";LAYER:{at_layer}\n")
    path.write_text(text[: cut + 40])
    return path


def bad_files(tmp: Path) -> dict[str, Path]:
    """Files that are not a G-code job at all."""
    files = {
        "empty": b"",
        "binary": bytes(range(256)) * 40,
        "hello": b"hello world\n" * 1511,
        "comments": b";FLAVOR:Marlin\n;LAYER_COUNT:2\n;LAYER:0\n;LAYER:1\n;End of Gcode\n",
        "no-marks": b"G28\nG1 X10 Y10 F3000\nG1 X20 E1\n",
    }
    out = {}
    for name, data in files.items():
        p = tmp / f"{name}.gcode"
        p.write_bytes(data)
        out[name] = p
    return out


def stop_tail(sim: SimulatedUM2) -> list[str]:
    """What the printer ran from its last M104 S0 on (numbered or not)."""
    commands = [c for _, c in sim.executed if c != "M105"]
    last = max((i for i, c in enumerate(commands) if c == "M104 S0"), default=None)
    return commands[last:] if last is not None else []


def assert_safe_stop(sim: SimulatedUM2) -> None:
    tail = stop_tail(sim)
    assert tail[:2] == list(HEATERS_OFF), f"heaters not switched off at the end: {sim.executed[-8:]}"
    assert "M84" in tail, f"motors not switched off at the end: {sim.executed[-8:]}"


# ------------------------------------------------------------------ refused before the port opens
@pytest.mark.parametrize("sd_upload", [False, True])
def test_a_truncated_job_is_refused_before_the_port_opens(tmp_path, capsys, sd_upload):
    sim = SimulatedUM2(SimulatorConfig(**FAST))
    job = truncated_job(tmp_path / "cut.gcode")
    before = job_count()
    argv = ["print", str(job), "--port", sim.url] + (["--sd-upload", "CUT.GCO"] if sd_upload else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "incomplete" in err and "layer 43 of 100" in err and "cut.gcode" in err
    assert err.count("\n") == 1  # one sentence
    assert sim.received_lines == 0 and not sim.connected  # the port was never opened
    assert job_count() == before


@pytest.mark.parametrize("kind", ["empty", "binary", "hello", "comments", "no-marks"])
def test_what_is_not_a_gcode_job_is_refused_in_one_sentence(tmp_path, capsys, kind):
    sim = SimulatedUM2(SimulatorConfig(**FAST))
    path = bad_files(tmp_path)[kind]
    before = job_count()
    assert main(["print", str(path), "--port", sim.url]) == 2
    assert sim.job_commands() == []  # refused before the port opened, not streamed until it hangs
    err = capsys.readouterr().err
    assert err.startswith("acetadesk: ") and err.count("\n") == 1 and path.name in err
    assert "Traceback" not in err
    assert sim.received_lines == 0
    assert job_count() == before  # no job left "running" (later "interrupted (crash or power loss)")


def test_the_connection_the_desktop_app_uses_refuses_a_truncated_job(jobs, tmp_path):
    j = jobs(SimulatorConfig(**FAST))
    j.conn.connect()
    with pytest.raises(IncompleteJob, match="layer 43 of 100"):
        j.conn.start_job(truncated_job(tmp_path / "cut.gcode"))
    assert j.conn.state == "ready" and j.conn.wait(0) is None
    sent = [c for c in j.sim.job_commands() if c != "M105"]  # (temperature polls go on)
    assert sent == ["M110 N0", "M115"]  # the handshake, and not one line of the job


def test_a_truncated_job_is_not_written_to_a_card(tmp_path, capsys):
    card = tmp_path / "card"
    card.mkdir()
    job = truncated_job(tmp_path / "cut.gcode")
    assert main(["print", str(job), "--sd-card", str(card)]) == 2
    assert "incomplete" in capsys.readouterr().err
    assert list(card.iterdir()) == []


# ----------------------------------------------------------------------- heaters off on every stop
class Job:
    """A connection to a simulated printer running one job, recorded."""

    def __init__(self, tmp_path: Path, cfg: SimulatorConfig, moves: int = 400, **sender) -> None:
        self.sim = SimulatedUM2(cfg)
        self.conn = PrinterConnection(self.sim.url, settings=settings(**sender))
        self.path = write_job(tmp_path / "job.gcode", moves=moves, heat=False)
        self.record = JobRecord(tmp_path / "jobs.sqlite")
        self.job = self.record.start("print", "2024-030", gcode=self.path)
        self.conn.subscribe(PrintJobRecorder(self.record, self.job))

    def start(self) -> Job:
        self.conn.connect()
        self.conn.start_job(self.path)
        return self

    def wait_acked(self, lines: int, timeout: float = 20) -> None:
        deadline = time.monotonic() + timeout
        while self.conn.progress.lines_acked < lines:
            assert time.monotonic() < deadline, "the job did not get going"
            time.sleep(0.01)

    def outcome(self, timeout: float = 60):
        out = self.conn.wait(timeout)
        assert out is not None, "the job did not end"
        return out

    def close(self) -> None:
        self.conn.close()
        self.record.close()


@pytest.fixture
def jobs(tmp_path):
    made: list[Job] = []

    def make(cfg: SimulatorConfig, **kw) -> Job:
        j = Job(tmp_path, cfg, **kw)
        made.append(j)
        return j

    yield make
    for j in made:
        j.close()


def test_a_finished_job_switches_everything_off_even_if_its_end_gcode_does_not(tmp_path):
    sim = SimulatedUM2(SimulatorConfig(**FAST))
    path = write_job(tmp_path / "hot-end.gcode", moves=60, heat=True)
    # an end G-code that forgets the heaters (a custom profile's mistake)
    path.write_text(path.read_text().replace("M104 S0\nM140 S0\nM84\n", "G28 X0 Y0\n"))
    assert main(["print", str(path), "--port", sim.url]) == 0
    assert_safe_stop(sim)


def test_an_unreliable_link_stops_with_heaters_and_motors_off(jobs):
    j = jobs(SimulatorConfig(corrupt_always={50}, **FAST)).start()
    out = j.outcome()
    assert out.outcome == "failed" and "unreliable link" in out.message
    deadline = time.monotonic() + 5
    while "M84" not in stop_tail(j.sim) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert_safe_stop(j.sim)


def test_a_printer_reset_mid_job_is_switched_off_after_it_restarts(jobs):
    j = jobs(SimulatorConfig(reset_at=150, **FAST)).start()
    out = j.outcome()
    assert out.outcome == "failed" and "restarted" in out.message
    deadline = time.monotonic() + 5
    while "M84" not in stop_tail(j.sim) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert_safe_stop(j.sim)


def test_a_disconnect_reconnects_and_switches_off(jobs):
    j = jobs(SimulatorConfig(disconnect_at=120, reconnectable=True, **FAST)).start()
    out = j.outcome()
    assert out.outcome == "failed" and "disconnected" in out.message
    assert "switched off" in out.message
    assert_safe_stop(j.sim)
    assert j.record.get(j.job)["outcome"] == "failed"


def test_a_disconnect_for_good_says_the_printer_may_be_hot(jobs):
    j = jobs(SimulatorConfig(disconnect_at=120, **FAST), reconnect_timeout_s=0.3).start()
    out = j.outcome()
    assert out.outcome == "failed" and "may still be hot" in out.message


def test_an_exception_in_the_sender_stops_with_heaters_off(jobs):
    j = jobs(SimulatorConfig(**FAST))

    def broken_hook(n: int, origin: str, command: str) -> None:
        if n == 100:
            raise RuntimeError("a bug in the sender")

    j.conn.sent_hook = broken_hook
    j.start()
    out = j.outcome()
    assert out.outcome == "failed" and "a bug in the sender" in out.message
    deadline = time.monotonic() + 5
    while "M84" not in stop_tail(j.sim) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert_safe_stop(j.sim)
    assert j.record.get(j.job)["outcome"] == "failed"


def test_closing_the_connection_during_a_job_cancels_it_safely(jobs):
    j = jobs(SimulatorConfig(time_scale=0.01, move_time_s=1.0, reset_time_s=0.05), moves=300).start()
    j.wait_acked(30)
    j.conn.close()
    assert j.record.get(j.job)["outcome"] in ("cancelled", "failed")
    assert_safe_stop(j.sim)


def test_a_file_cut_while_it_prints_is_not_reported_finished(jobs):
    j = jobs(SimulatorConfig(**FAST), moves=600)
    full = j.path.read_bytes()

    def cut_the_file(n: int, origin: str, command: str) -> None:
        if origin == "job" and n == 20:
            j.path.write_bytes(full[: len(full) // 3])  # the network share lost the rest

    j.conn.sent_hook = cut_the_file
    j.start()
    out = j.outcome()
    assert out.outcome == "failed" and not out.all_acknowledged
    assert "changed" in out.message
    deadline = time.monotonic() + 5
    while "M84" not in stop_tail(j.sim) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert_safe_stop(j.sim)


# ------------------------------------------------------------------------------ Ctrl+C and SIGTERM
def serve(sim: SimulatedUM2) -> str:
    """Serve ``sim`` on a TCP port; its ``socket://`` URL (a subprocess cannot open um2sim://)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        threading.Thread(target=serve_tcp, args=(sim, 0), daemon=True).start()
        deadline = time.monotonic() + 10
        while "socket://" not in buf.getvalue():
            assert time.monotonic() < deadline, "the simulator did not start serving"
            time.sleep(0.01)
    return buf.getvalue().strip()


def test_sigterm_stops_the_print_safely_and_is_recorded_as_cancelled(tmp_path):
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.05, move_time_s=0.2, reset_time_s=0.05))
    url = serve(sim)
    job = write_job(tmp_path / "j.gcode", moves=400, heat=False)
    before = job_count()
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "print", str(job), "--port", url, "--case", "2024-031"],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while len(sim.job_commands()) < 30:
        assert time.monotonic() < deadline and proc.poll() is None, "the print did not start"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "cancelled" in err
    assert_safe_stop(sim)
    with JobRecord() as record:
        jobs = record.list(0)
    assert len(jobs) == before + 1
    mine = next(j for j in jobs if j["case_label"] == "2024-031")
    assert mine["outcome"] == "cancelled"  # not "interrupted (crash or power loss)"


def test_a_stop_swallowed_while_connecting_still_cancels_the_print(tmp_path, monkeypatch, capsys):
    """A SIGTERM whose `KeyboardInterrupt` a library catches before the job streams (here during the
    connection) must not let the whole job print and end "finished"."""
    sim = SimulatedUM2(SimulatorConfig(**FAST))
    job = write_job(tmp_path / "j.gcode", moves=400, heat=False)
    connect, swallowed = PrinterConnection.connect, []

    def connect_with_a_stop_swallowed(self, *args, **kwargs):
        try:
            signal.raise_signal(signal.SIGTERM)
        except BaseException as exc:  # what a library that catches everything does
            swallowed.append(exc)
        return connect(self, *args, **kwargs)

    monkeypatch.setattr(PrinterConnection, "connect", connect_with_a_stop_swallowed)
    handler_before = signal.getsignal(signal.SIGTERM)
    assert main(["print", str(job), "--port", sim.url, "--case", "2024-034"]) == 128 + signal.SIGTERM
    assert swallowed and isinstance(swallowed[0], KeyboardInterrupt)  # the stop really was swallowed
    assert "cancelled" in capsys.readouterr().err
    assert_safe_stop(sim)
    with JobRecord() as record:
        mine = [j for j in record.list(0) if j["case_label"] == "2024-034"]
    assert [j["outcome"] for j in mine] == ["cancelled"]
    assert signal.getsignal(signal.SIGTERM) is handler_before


# ------------------------------------------------------------------------- a killed slice cleans up
def _slice_proc(model: Path, out: Path, tmpdir: Path, engine: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "slice", str(model), "--out", str(out), "--case", "2024-032"],
        cwd=REPO,
        env={
            **os.environ,
            "PYTHONPATH": str(REPO),
            "TMPDIR": str(tmpdir),
            "ACETADESK_CURAENGINE": str(engine),
        },
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.fixture
def held_engine(engine, tmp_path) -> Path:
    """CuraEngine that, asked to slice, waits until its caller is gone: the slice cannot finish
    before the test's signal, however loaded the machine (``help``, the version, goes straight on)."""
    script = tmp_path / "held-curaengine"
    script.write_text(
        "#!/bin/sh\n"
        'if [ "$1" = slice ]; then\n'
        '  while kill -0 "$PPID" 2>/dev/null; do sleep 0.05; done\n'
        "  exit 1\n"
        "fi\n"
        f'exec "{engine}" "$@"\n'
    )
    script.chmod(0o755)
    return script


def _leftovers(out_dir: Path, tmpdir: Path) -> list[str]:
    return sorted(p.name for d in (out_dir, tmpdir) for p in d.glob("acetadesk-*"))


def _wait_for_work(out_dir: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60
    while not list(out_dir.glob(f"acetadesk-orient-{proc.pid}-*")):
        assert time.monotonic() < deadline and proc.poll() is None, "the slice did not start its trials"
        time.sleep(0.02)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_killed_slice_leaves_no_working_files(held_engine, small_box_stl, tmp_path, how):
    out_dir, tmpdir = tmp_path / "out", tmp_path / "tmp"
    out_dir.mkdir()
    tmpdir.mkdir()
    proc = _slice_proc(small_box_stl, out_dir / "box.gcode", tmpdir, held_engine)
    _wait_for_work(out_dir, proc)
    proc.send_signal(getattr(signal, how))
    _, err = proc.communicate(timeout=60)
    if how == "SIGTERM":  # stopped like Ctrl+C: its own working folders are gone at once
        assert proc.returncode == 130, err
        assert _leftovers(out_dir, tmpdir) == [], err
        assert not (out_dir / "box.gcode").exists()
        return
    assert proc.returncode == -signal.SIGKILL
    assert _leftovers(out_dir, tmpdir)  # nothing can clean up after kill -9 ...
    again = _slice_proc(small_box_stl, out_dir / "box.gcode", tmpdir, held_engine)
    _wait_for_work(out_dir, again)
    assert not list(out_dir.glob(f"acetadesk-orient-{proc.pid}-*"))
    again.send_signal(signal.SIGTERM)
    _, err = again.communicate(timeout=60)
    assert again.returncode == 130, err
    assert _leftovers(out_dir, tmpdir) == []  # ... so the next slice removes what the dead one left


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_a_stop_a_library_swallows_is_still_not_a_finished_slice(
    engine, small_box_stl, tmp_path, monkeypatch, capsys, how
):
    """The signal's `KeyboardInterrupt` may land in code that catches ``BaseException``: trimesh's
    ``graph.connected_components`` then tries its next graph engine, which is where a SIGTERM sent
    during the orientation trials was seen to vanish. The slice must still stop, not succeed."""
    from acetadesk.printing.slicing import slicer

    out_dir, tmpdir = tmp_path / "out", tmp_path / "tmp"
    out_dir.mkdir()
    tmpdir.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmpdir))
    place, swallowed = slicer.place_on_plate, []

    def place_with_a_stop_swallowed(*args, **kwargs):
        try:
            signal.raise_signal(getattr(signal, how))  # during the orientation trials
        except BaseException as exc:  # what a library that catches everything does
            swallowed.append(exc)
        return place(*args, **kwargs)

    monkeypatch.setattr(slicer, "place_on_plate", place_with_a_stop_swallowed)
    handler_before = signal.getsignal(getattr(signal, how))
    case = f"2024-033-{how}"
    assert main(["slice", str(small_box_stl), "--out", str(out_dir / "box.gcode"), "--case", case]) == 130
    assert swallowed and isinstance(swallowed[0], KeyboardInterrupt)  # the stop really was swallowed
    assert "interrupted" in capsys.readouterr().err
    assert _leftovers(out_dir, tmpdir) == []
    assert not (out_dir / "box.gcode").exists()
    with JobRecord() as record:
        mine = [j for j in record.list(0) if j["case_label"] == case]
    assert [j["outcome"] for j in mine] == ["cancelled"]
    assert signal.getsignal(getattr(signal, how)) is handler_before  # the command's handler is gone


def test_a_stop_just_after_a_working_folder_is_made_leaves_none(engine, small_box_stl, tmp_path, monkeypatch):
    """SIGTERM right after the trials' folder exists, before its ``with`` block can clean it up."""
    out_dir, tmpdir = tmp_path / "out", tmp_path / "tmp"
    out_dir.mkdir()
    tmpdir.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmpdir))
    mkdtemp, made = tempfile.mkdtemp, []

    def mkdtemp_then_a_stop(*args, **kwargs):
        path = mkdtemp(*args, **kwargs)
        if Path(path).name.startswith("acetadesk-orient-") and not made:
            made.append(path)
            signal.raise_signal(signal.SIGTERM)
        return path

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp_then_a_stop)
    assert (
        main(["slice", str(small_box_stl), "--out", str(out_dir / "box.gcode"), "--case", "2024-035"]) == 130
    )
    assert made  # the stop came with the folder made
    assert _leftovers(out_dir, tmpdir) == []


# ------------------------------------------------------ transmission errors in any firmware's words
@pytest.mark.parametrize(
    "wording",
    [
        "Error:checksum mismatch, Last Line: {last}",  # Marlin, the UM2, Prusa
        "Error: Missing checksum",  # stopped the job before
        "Error:Wrong checksum",  # Repetier
        "Error:expected line {last} got something else",  # Repetier
        "Error:the firmware of tomorrow says it differently",  # any Error: then Resend:
    ],
)
def test_checksum_errors_in_other_firmwares_words_are_resent(jobs, wording):
    j = jobs(SimulatorConfig(checksum_errors={20, 150}, checksum_error_line=wording, **FAST)).start()
    out = j.outcome()
    assert out.outcome == "finished" and out.all_acknowledged, out.message
    assert j.sim.resends_requested >= 2 and out.progress.resends >= 2
