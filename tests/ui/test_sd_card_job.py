"""Writing to the SD card: the job keeps the slice it was started with while a new one replaces it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.gui]


@pytest.mark.timeout(60)
def test_the_card_job_records_the_slice_it_started_with(qtbot, monkeypatch, tmp_path):
    from acetadesk.printing import sdcard
    from acetadesk.printing.jobs import JobRecord
    from acetadesk.ui.print_controller import PrintController

    release = threading.Event()

    def write_to_card(gcode: Path, drive: Path) -> Path:  # the copy, held until the slice is cleared
        assert release.wait(20)
        return drive / "SHELL.GCO"

    monkeypatch.setattr(sdcard, "write_to_card", write_to_card)
    pr = PrintController()
    failures: list[str] = []
    statuses: list[str] = []
    pr.failed.connect(lambda *a: failures.append(" ".join(a)))
    pr.status.connect(statuses.append)
    try:
        pr.sliced = {"gcode": str(tmp_path / "shell.gcode"), "print_time_s": 1234.0, "printer": "um2+"}
        pr.save_to_card(tmp_path)
        pr.sliced = None  # e.g. the shell was made again while the copy ran
        release.set()
        deadline = time.monotonic() + 20
        while not (statuses or failures) and time.monotonic() < deadline:
            qtbot.wait(20)
        assert not failures
        assert any("SHELL.GCO" in s for s in statuses)
        with JobRecord() as rec:
            job = rec.list(limit=1)[0]
        assert job["kind"] == "sd-card" and job["printer"] == "um2+"
    finally:
        pr.shutdown()
