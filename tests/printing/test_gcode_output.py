"""The G-code at ``--out`` is written atomically: complete, or the previous file left as it was."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from acetadesk.base.errors import Cancelled
from acetadesk.base.files_atomic import TEMP_PREFIX, atomic_write
from acetadesk.base.progress import CancelToken, Task
from acetadesk.cli import main
from acetadesk.printing.gcode import summarize
from acetadesk.printing.slicing import engine as engine_mod
from acetadesk.printing.slicing.slicer import slice_model

from .conftest import box
from .test_jobs_cli import _job_ids

REPO = Path(__file__).resolve().parents[2]
PREVIOUS = "; the previous job, which must survive\nG28\n"


def test_a_cancelled_slice_keeps_the_previous_file(engine, paper_profile, tmp_path):
    out = tmp_path / "job.gcode"
    out.write_text(PREVIOUS)
    token = CancelToken()

    def progress(stage: str, fraction: float) -> None:
        if stage.startswith("slicing:") and fraction > 0.02:
            token.cancel()

    with pytest.raises(Cancelled):
        slice_model(box(60, 60, 40), out, paper_profile, task=Task(progress=progress, cancel=token))
    assert out.read_text() == PREVIOUS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.gcode"]  # no temporary file left


def test_a_finished_slice_replaces_the_previous_file_whole(engine, paper_profile, tmp_path):
    out = tmp_path / "job.gcode"
    out.write_text(PREVIOUS)
    result = slice_model(box(10, 10, 5), out, paper_profile)
    text = out.read_text()
    assert result.gcode_path == out and PREVIOUS not in text
    assert ";TIME:6666" not in text  # the real figures were written before the move
    assert summarize(out).layer_count == result.layer_count
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.gcode"]


def test_an_unwritable_out_is_refused_before_slicing(cura_resources, tmp_path, capsys):
    model = tmp_path / "box.stl"
    box(20, 20, 6).export(model)
    before = _job_ids(capsys)
    missing = tmp_path / "no-such-folder" / "job.gcode"
    assert main(["slice", str(model), "--out", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "mkdir" in err, err
    assert not missing.parent.exists()  # not created behind the user's back
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert main(["slice", str(model), "--out", str(locked / "job.gcode")]) == 2
        assert "Permission denied" in capsys.readouterr().err
    assert _job_ids(capsys) == before


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_killed_slice_leaves_the_previous_file_intact(engine, tmp_path, how):
    model = tmp_path / "big.stl"
    box(120, 120, 80).export(model)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "job.gcode"
    out.write_text(PREVIOUS)
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "slice", str(model), "--out", str(out), "--orient", "asis"],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(tmp_path)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(out_dir.glob(f"{TEMP_PREFIX}*job.gcode")):  # the engine has started writing
        assert time.monotonic() < deadline and proc.poll() is None, "the engine did not start writing"
        time.sleep(0.02)
    proc.send_signal(getattr(signal, how))
    _, err = proc.communicate(timeout=60)

    def engines() -> list:
        return [
            p
            for p in psutil.process_iter(["cmdline", "status"])
            if str(out_dir) in " ".join(p.info["cmdline"] or []) and p.info["status"] != psutil.STATUS_ZOMBIE
        ]

    deadline = time.monotonic() + 10
    while engines() and time.monotonic() < deadline:  # kill -9: the kernel ends the engine too
        time.sleep(0.05)
    left = engines()
    for orphan in left:
        orphan.kill()
    if engine_mod.orphan_guard():
        assert left == [], "the engine outlived the slicing process"
    assert proc.returncode != 0, err
    assert out.read_text() == PREVIOUS
    if how == "SIGTERM":  # stopped like Ctrl+C: the partial file is removed too
        assert sorted(p.name for p in out_dir.iterdir()) == ["job.gcode"], err
    else:  # the part the killed process left is cleared by the next write of the same file
        parts = list(out_dir.glob(f"{TEMP_PREFIX}*job.gcode"))
        assert parts
        for part in parts:  # as if a minute had passed
            os.utime(part, (time.time() - 120, time.time() - 120))
        atomic_write(out, PREVIOUS)
        assert sorted(p.name for p in out_dir.iterdir()) == ["job.gcode"]
