"""The print-room monitor window (`acetadesk monitor`) and the Validate tab's first version."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QPushButton

from acetadesk.sample.phantom import SAMPLE_SEED_MM, PhantomGeometry

from .conftest import fast_filter_parameters
from .test_window import write_job

pytestmark = [pytest.mark.gui]


@pytest.mark.timeout(90)
def test_the_monitor_lists_jobs_and_stops_the_printer(qtbot, tmp_path, screenshot_dir):
    from acetadesk.printing.jobs import JobRecord
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
    from acetadesk.ui.app import make_app
    from acetadesk.ui.monitor import MonitorWindow

    with JobRecord() as rec:
        earlier = rec.start("print", "Case_monitor_1", printer="Ultimaker 2+")
        rec.finish(earlier, "failed", "the printer reported an error")
    make_app()
    mon = MonitorWindow()
    qtbot.addWidget(mon)
    mon.show()
    qtbot.waitExposed(mon)
    try:
        panel = mon.panel
        cases = [panel.table.item(r, 2).text() for r in range(panel.table.rowCount())]
        assert "Case_monitor_1" in cases
        assert not panel.pause.isEnabled() and not panel.stop.isEnabled()  # nothing connected
        SimulatedUM2(SimulatorConfig(time_scale=0.05, move_time_s=0.02, reset_time_s=0.05), name="uimonitor")
        panel.port.setEditText("um2sim://uimonitor")
        qtbot.mouseClick(mon.findChild(QPushButton, "room_connect"), Qt.MouseButton.LeftButton)
        pr = mon.printing
        qtbot.waitUntil(lambda: pr.printer_state == "ready", timeout=30000)
        pr.connection.start_job(write_job(tmp_path / "room.gcode", 3000))
        qtbot.waitUntil(lambda: pr.printer_state == "printing" and pr.job_progress is not None, timeout=10000)
        qtbot.waitUntil(lambda: panel.pause.isEnabled() and panel.bar.value() > 0, timeout=20000)
        assert panel.labels["state"].text().startswith("printing")
        image = mon.grab()
        image.save(str(screenshot_dir / "15_monitor_printing.png"))
        qtbot.mouseClick(panel.stop, Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: pr.printer_state == "error", timeout=10000)
        assert pr.connection.wait(5).outcome == "emergency-stop"
        # the panel follows the state on its next refresh, a moment after the controller
        qtbot.waitUntil(lambda: not panel.pause.isEnabled() and not panel.cancel.isEnabled(), timeout=5000)
    finally:
        mon.close()


@pytest.mark.timeout(180)
def test_validate_tab_measures_a_scan_of_the_print(loaded, tmp_path):
    d, w, c = loaded, loaded.w, loaded.c
    assert not w.step_enabled("validate")  # nothing planned yet
    c.edit("keep_island", point_mm=SAMPLE_SEED_MM)
    centre = np.asarray(PhantomGeometry().gaps[3].centre)
    c.set_crop_box([v for x in centre for v in (x - 11, x + 11)])
    c.edit("crop")
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Crop to box", 30, "the crop")
    c.set_filter_parameters(fast_filter_parameters())
    c.run_filter()
    d.wait(lambda: not c.busy and "shell" in c.models, 120, "the filter")
    from acetadesk import case as case_mod

    saved = case_mod.autosave_folder(c.case) / "models" / "shell.stl"
    d.wait(lambda: saved.is_file() and not c.busy, 30, "the autosave of the shell")
    assert saved.stat().st_size > 10_000
    # a "surface scan" of the print: the shell, moved 2 mm and turned 3 degrees, with 0.1 mm noise
    scan = c.models["shell"].copy()
    rng = np.random.default_rng(4)
    scan.points = scan.points + rng.normal(0, 0.1, scan.points.shape)
    scan.rotate_z(3.0, point=scan.center, inplace=True)
    scan.translate((2.0, 0.0, 0.0), inplace=True)
    path = tmp_path / "scan_of_print.stl"
    scan.save(path)
    w.go_to("validate")
    assert w.step == "validate"
    panel = w.panels["validate"]
    panel.path.setText(str(path))
    d.qtbot.mouseClick(panel.run, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and panel.result is not None, 150, "the validation")
    s = panel.result["summary"]
    assert s["mad_mm"] < 0.3 and s["passed"]
    assert panel.verdict.text().startswith("PASS") and "MAD:" in panel.numbers.text()
    assert w.view3d.scene == "validate" and w.view3d.plotter.actors.get("validated") is not None
    assert "validate" in [r.step for r in c.case.record]
    d.shot("16_validate")
    w.go_to("filter")
    assert w.view3d.scene == "case"
