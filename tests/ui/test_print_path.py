"""The window's print path as issue 19 tried it, with CuraEngine busy on both cores: estimate (its
other poses and the unfiltered comparison still running in the background), Slice, the simulated
printer chosen from the port list and Connect while the slice runs, Send, the Print room, a heat-up
at the printer's real pace, Cancel; then Send again, the layers and the time left move, and the
emergency stop. Every way it ends is safe: cancelled or stopped, heaters off, the record closed."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt

from acetadesk.sample.phantom import SAMPLE_SEED_MM, PhantomGeometry

from .conftest import fast_filter_parameters

pytestmark = [pytest.mark.gui, pytest.mark.slow]

GAP_MM = np.asarray(PhantomGeometry().gaps[3].centre)
HALF_MM = 11.0  # a 22 mm cube of the phantom around a fracture gap: sliced in seconds
CROP_BOX_MM = tuple(float(v) for c in GAP_MM for v in (c - HALF_MM, c + HALF_MM))
HEAT_S = 40.0
"""How long the test lets the first heat-up run before Cancel: longer than the sender's 30 s
timeout, so that a heat-up taken for silence would show."""


@pytest.fixture
def busy_cores(tmp_path):
    """Two CuraEngine slices of a big ball, one after the other on each core, until the test ends."""
    import trimesh

    ball = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=6, radius=50.0).export(ball)
    from acetadesk.printing.slicing.cura_resources import ENV_VAR, ensure_cura_resources

    exe = Path(sys.executable).with_name("acetadesk")
    # while this test process lives: a killed pytest (no teardown) leaves no load behind
    script = (
        f"while kill -0 {os.getpid()} 2>/dev/null; do "
        f"'{exe}' slice '{ball}' --out '{tmp_path}'/load$0.gcode >/dev/null 2>&1; done"
    )
    # a job record of their own: the window's shows the case's jobs only
    env = {**os.environ, "ACETADESK_HOME": str(tmp_path / "load"), ENV_VAR: str(ensure_cura_resources())}
    procs = [
        subprocess.Popen(["/bin/sh", "-c", script, str(i)], start_new_session=True, env=env) for i in range(2)
    ]
    yield procs
    for p in procs:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def _senders() -> int:
    return sum(1 for t in threading.enumerate() if t.name == "printer-sender" and t.is_alive())


@pytest.mark.timeout(900)
def test_the_print_path_ends_safe_under_load(loaded, busy_cores, caplog):
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig

    d, w, c = loaded, loaded.w, loaded.c
    qtbot = d.qtbot
    caplog.set_level(logging.INFO, logger="acetadesk.printing")
    c.edit("keep_island", point_mm=SAMPLE_SEED_MM)
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Keep island", 60, "keep island")
    c.set_crop_box(CROP_BOX_MM)
    c.edit("crop")
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Crop to box", 60, "the crop")
    w.go_to("filter")
    fp = w.panels["filter"]
    fp.set_parameters(fast_filter_parameters())
    qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and "shell" in c.models, 300, "the filter")

    # --- estimate, and slice while its background jobs still run
    w.go_to("print")
    pp, pr, room = w.panels["print"], w.printing, w.room
    qtbot.mouseClick(pp.estimate, Qt.MouseButton.LeftButton)
    d.wait(lambda: "shell" in pr.estimates and not pr.busy, 300, "the shell's estimate")
    assert pr.comparison_jobs.busy  # the other poses / the unfiltered comparison go on
    qtbot.mouseClick(pp.slice, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.busy, 10, "the slice to start")

    # --- the simulated printer from the port list, named as one; Connect while the slice runs
    # (it heats at a real printer's pace, somewhat faster than a UM2+ to keep the test short)
    sim = SimulatedUM2(
        SimulatorConfig(time_scale=1.0, hotend_rate_c_s=8.0, bed_rate_c_s=1.0, move_time_s=0.0005),
        name="demo",
    )
    labels = [pp.port.itemText(i) for i in range(pp.port.count())]
    simulated = [i for i, text in enumerate(labels) if "simulated" in text]
    assert simulated and labels[simulated[0]].startswith("um2sim://demo")
    assert "not a real printer" in labels[simulated[0]]
    pp.port.setCurrentIndex(simulated[0])
    qtbot.mouseClick(pp.connect_button, Qt.MouseButton.LeftButton)
    assert pr.printer_state == "connecting" and "connecting to um2sim://demo" in pp.printer.full_text
    assert not pp.connect_button.isEnabled() and pp.connect_button.text() == "Connecting…"
    pr.connect_printer(pp.port.currentText())  # a second Connect (issue 19: a second reader)
    assert "Already connecting" in d.errors()[-1][1]
    d.wait(lambda: pr.printer_state == "ready", 60, "the printer")
    assert _senders() == 1
    d.wait(lambda: pr.sliced is not None and not pr.busy, 300, "the slice")

    # --- Send; the Print room follows the heat-up; no "no reply" however long it takes
    qtbot.mouseClick(pp.send, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printing, 60, "the print to start")
    w.go_to("room")
    d.wait(lambda: "heating up" in room.labels["layer"].text(), 60, "the heat-up to show")
    started = time.monotonic()
    d.wait(lambda: time.monotonic() - started > HEAT_S, HEAT_S + 10, "the heat-up to go on")
    assert pr.printer_state == "printing" and sim.heater_targets()[1] > 0
    assert pr.room.heating_up()
    assert "no reply" not in caplog.text and "resending" not in caplog.text
    assert room.labels["health"].text().startswith("0 resends")

    # --- Cancel: "cancelled" within 10 s, heaters off, the record closed
    job_id = pr.job_id
    qtbot.mouseClick(room.cancel, Qt.MouseButton.LeftButton)
    assert "cancelling" in room.labels["state"].toolTip() + room.job.full_text + pr.room.message
    clicked = time.monotonic()
    assert not room.cancel.isEnabled()  # once is enough
    d.wait(lambda: not pr.printing, 10, "the cancel to end")
    took = pr.room.job.ended - clicked  # when the window learned it
    assert pr.room.job.outcome == "cancelled" and took < 10.0, f"{took:.1f} s"
    assert sim.heater_targets() == (0.0, 0.0)
    d.wait(lambda: pr.room.temperatures.hotend_target == 0.0, 5, "the room to show the heaters off")
    assert room.job.full_text.startswith("cancelled")
    assert "heater off" in room.temps.text()
    assert not room.cancel.isEnabled() and pr.printer_state == "ready"
    d.wait(lambda: pr.record.get(job_id)["outcome"] == "cancelled", 5, "the record")
    d.shot("print_room_cancelled")

    # --- Send again: the layers and the time left move as the print moves
    w.go_to("print")
    qtbot.mouseClick(pp.send, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printing, 60, "the second print to start")
    w.go_to("room")
    d.wait(lambda: (pr.job_progress.layer or 0) >= 2, 180, "layer 2")
    layer, eta = pr.job_progress.layer, pr.job_progress.eta_s
    shown = room.labels["layer"].text(), room.labels["eta"].text()
    d.wait(lambda: pr.job_progress.layer >= layer + 2, 120, "two more layers")
    assert pr.job_progress.eta_s < eta
    assert (room.labels["layer"].text(), room.labels["eta"].text()) != shown
    assert room.labels["layer"].text().endswith(f"of {pr.job_progress.layer_count}")

    # --- the emergency stop shows at once, then stops the printer
    second = pr.job_id
    qtbot.mouseClick(room.stop, Qt.MouseButton.LeftButton)
    # at once, before the printer has answered: said, and no other control offered
    shown = room.labels["state"].text() + " " + room.job.full_text
    assert "EMERGENCY STOP" in shown or "emergency stop" in shown
    assert not room.cancel.isEnabled() and not room.pause.isEnabled()
    d.wait(lambda: pr.printer_state == "error", 10, "the printer's answer")
    assert pr.room.job.outcome == "emergency-stop" and not room.cancel.isEnabled()
    d.wait(lambda: sim.heater_targets() == (0.0, 0.0), 5, "the printer's heaters to go off")
    d.wait(lambda: pr.record.get(second)["outcome"] == "emergency-stop", 5, "the record")
    assert _senders() == 1
