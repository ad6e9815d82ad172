"""Ctrl+C and SIGTERM on the command line (issue 24): exit 130 / 143, one line, no traceback, no
segfault, and no partial file left beside the output."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from acetadesk.base.files_atomic import TEMP_PREFIX


def _start(args: list[str], console: bool = False) -> subprocess.Popen:
    entry = (
        [str(Path(sys.executable).with_name("acetadesk"))] if console else [sys.executable, "-m", "acetadesk"]
    )
    env = {**os.environ, "PYTHONFAULTHANDLER": ""}
    return subprocess.Popen(
        [*entry, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


def _wait_for_handlers(proc: subprocess.Popen, timeout_s: float = 10.0) -> bool:
    """Until the child catches SIGTERM (our start-up handler; Python alone does not), at most
    `timeout_s`: before that only the interpreter itself runs, whose start no program can guard."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except OSError:
            return False
        caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
        if caught & (1 << (signal.SIGTERM - 1)):
            return True
        time.sleep(0.005)
    return False


@pytest.mark.slow
@pytest.mark.parametrize("console", [False, True], ids=["python -m acetadesk", "acetadesk script"])
def test_ctrl_c_early_is_a_clean_exit(shared_data: Path, tmp_path: Path, console: bool) -> None:
    """SIGINT while the parser imports VTK/GDCM/ITK and while the command starts its work (a CT whose
    separation lasts several seconds: the small abdomen CT is done within 3 s on a quiet machine, and
    a Ctrl+C after the end is an ordinary death by SIGINT)."""
    ct = shared_data / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"
    for delay in (0.0, 0.2, 0.6, 1.5, 3.0):  # from the handlers' start: the parser imports VTK/GDCM
        out = tmp_path / f"labels-{delay}.nii.gz"
        proc = _start(["separate", str(ct), "--side", "left", "--out", str(out)], console)
        assert _wait_for_handlers(proc), "no signal handling while the command line starts"
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, f"after {delay} s: exit {proc.returncode}\n{err}"
        assert "Traceback" not in err and "Segmentation fault" not in err, err
        assert err.strip().splitlines()[-1].startswith("acetadesk: interrupted"), err
        assert not out.exists()
        assert not list(tmp_path.glob(f"{TEMP_PREFIX}*")), f"after {delay} s: a partial file is left"


@pytest.mark.slow
def test_sigterm_while_the_output_is_written_removes_the_part(shared_data: Path, tmp_path: Path) -> None:
    """SIGTERM as soon as the hidden temporary file of `--out` appears (a 72 MB label volume)."""
    ct = shared_data / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"
    out = tmp_path / "labels.nii.gz"
    proc = _start(["separate", str(ct), "--side", "left", "--out", str(out)])
    seen = False
    while proc.poll() is None:
        if list(tmp_path.glob(f"{TEMP_PREFIX}*")):
            proc.send_signal(signal.SIGTERM)
            seen = True
            break
        time.sleep(0.002)
    _, err = proc.communicate(timeout=120)
    assert seen, f"the command ended before its output was written: {err}"
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "acetadesk: terminated (partial output files removed)", err
    assert "Traceback" not in err
    assert not list(tmp_path.glob(f"{TEMP_PREFIX}*")), "the partial file is left beside --out"
    assert not out.exists()


@pytest.mark.gui
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_the_window_ends_on_sigterm(tmp_path: Path) -> None:
    """`acetadesk gui` ends on SIGTERM (a logout, a service manager, the smoke test's `kill`): the
    command line's handlers raised inside a Qt slot, where the event loop caught it and went on."""
    assert os.environ.get("DISPLAY"), "pytest-xvfb gives the tests a display"
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "gui", "--sample"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        started = time.monotonic()
        while time.monotonic() - started < 120 and proc.poll() is None:
            line = proc.stdout.readline() if proc.stdout else ""
            if "loaded series" in line:  # the window is up and the sample case is open
                break
        assert proc.poll() is None, "the window ended by itself"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        assert proc.returncode in (-signal.SIGTERM, 128 + signal.SIGTERM), proc.returncode
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
