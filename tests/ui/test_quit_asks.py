"""File > Quit asks before it ends a running filter or a print (issue 19: it quit without a word)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.gui]


@pytest.mark.timeout(180)
def test_quit_during_the_filter_asks_first(loaded):
    d, w, c = loaded, loaded.w, loaded.c
    w.go_to("filter")
    w.panels["filter"].run.click()
    d.wait(lambda: c.working and c.current_job is not None and c.current_job.running, 30, "the filter")
    d.answers = [False]
    w.actions_["quit"].trigger()
    assert w.isVisible() and "Surface filter is running" in d.questions[-1]
    assert c.working  # it goes on
    c.cancel()
    d.wait(lambda: not c.working, 60, "the filter to stop")
    w.actions_["quit"].trigger()  # nothing runs: no question
    assert len(d.questions) == 1 and not w.isVisible()


@pytest.mark.timeout(90)
def test_quit_during_a_print_asks_first_and_cancels_it_safely(window, tmp_path):
    from acetadesk.printing.jobs import JobRecord
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig

    from .test_window import write_job

    d, w = window, window.w
    pr = w.printing
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.05, move_time_s=0.02, reset_time_s=0.05), name="uiquit")
    pr.connect_printer("um2sim://uiquit")
    d.wait(lambda: pr.printer_state == "ready", 30, "the printer")
    pr.sliced = {"gcode": str(write_job(tmp_path / "long.gcode", 3000)), "print_time_s": 600.0}
    pr.sliced.update(flavor="marlin", printer="Ultimaker 2+")
    pr.send_to_printer()
    d.wait(lambda: pr.printing, 10, "printing")
    job_id = pr.job_id
    d.answers = [False]
    w.actions_["quit"].trigger()
    assert w.isVisible() and pr.printing and "A print is running" in d.questions[-1]
    d.answers = [True]
    w.actions_["quit"].trigger()
    assert not w.isVisible()
    assert sim.heater_targets() == (0.0, 0.0)
    with JobRecord() as rec:
        assert rec.get(job_id)["outcome"] == "cancelled"
