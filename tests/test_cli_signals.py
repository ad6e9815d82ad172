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


@pytest.mark.slow
@pytest.mark.parametrize("console", [False, True], ids=["python -m acetadesk", "acetadesk script"])
def test_ctrl_c_early_is_a_clean_exit(shared_data: Path, tmp_path: Path, console: bool) -> None:
    """SIGINT while the parser imports VTK/GDCM/ITK and while the command starts its work."""
    ct = shared_data / "totalseg-example" / "example_ct.nii.gz"
    for delay in (0.3, 0.8, 1.5, 2.5, 4.0):
        out = tmp_path / f"labels-{delay}.nii.gz"
        proc = _start(["separate", str(ct), "--side", "left", "--out", str(out)], console)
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
