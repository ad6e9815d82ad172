"""The print room's rules without Qt: what may be done now and why not, what each event changes,
and what the room shows (the texts the panels display)."""

from __future__ import annotations

from datetime import datetime

import pytest

from acetadesk.printing.usb.job_progress import JobProgress
from acetadesk.printing.usb.marlin import Temperatures
from acetadesk.printing.usb.protocol import JobOutcome, PrinterEvent
from acetadesk.workspace.print_room import RECORD_GRACE_S, PrintRoom, clock_text

SLICED = {"gcode": "case.gcode", "flavor": "marlin", "print_time_s": 600.0}


def state(value: str, message: str = "") -> PrinterEvent:
    return PrinterEvent("state", message or value, value)


def ended(outcome: str, message: str = "", **progress) -> PrinterEvent:
    return PrinterEvent("job-ended", message, JobOutcome(outcome, message, False, JobProgress(**progress)))


def ready_room() -> PrintRoom:
    room = PrintRoom()
    room.connect_started("um2sim://demo")
    room.connected_to("Marlin Ultimaker2; Sprinter/grbl mashup")
    return room


def test_connect_says_why_not_while_connecting_or_printing():
    room = PrintRoom()
    assert "Choose the printer's port" in room.why_not_connect("  ")
    assert room.why_not_connect("/dev/ttyACM0") is None
    room.connect_started("/dev/ttyACM0")
    assert room.state == "connecting" and "connecting to /dev/ttyACM0" in room.message
    assert "Already connecting to /dev/ttyACM0" in room.why_not_connect("/dev/ttyACM0")
    room.connected_to("Marlin")
    assert room.why_not_connect("/dev/ttyACM0") is None  # a reconnect
    room.job_started(7, "case.gcode", now=0.0)
    assert "A print is running" in room.why_not_connect("/dev/ttyACM0")


def test_send_says_why_not_until_connected_sliced_for_usb_and_ready():
    room = PrintRoom()
    assert "Connect to the printer first" in room.why_not_send(SLICED)
    room.connect_started("um2sim://demo")
    assert "Still connecting" in room.why_not_send(SLICED)
    room.connected_to("Marlin")
    assert room.why_not_send(None) == "Slice the shell first."
    assert "SD menu" in room.why_not_send({**SLICED, "flavor": "ultigcode"})
    assert room.why_not_send(SLICED) is None
    room.apply(state("error", "emergency stop"))
    assert "stopped on an error" in room.why_not_send(SLICED)


def test_the_controls_follow_the_state():
    room = ready_room()
    assert not room.can_cancel and not room.can_pause and room.can_emergency_stop
    room.job_started(1, "case.gcode", now=0.0)
    room.apply(state("printing"))
    assert room.can_pause and room.can_cancel and not room.can_resume
    room.apply(state("cancelling"))
    assert not room.can_cancel and not room.can_pause  # once is enough: it shows "cancelling"
    room.apply(ended("cancelled", "cancelled: heaters and fan off"))
    room.apply(state("ready", "job cancelled"))
    assert not room.job_active and not room.can_cancel and room.can_emergency_stop
    room.disconnected()
    assert not room.can_emergency_stop


def test_a_job_started_on_the_connection_itself_is_followed():
    room = ready_room()  # the monitor window: a job begun without the room knowing
    room.apply(PrinterEvent("progress", "", JobProgress(lines_total=100, lines_acked=10, layer=0)))
    assert room.job_active and room.fraction == pytest.approx(0.1)


def test_after_cancel_the_room_says_cancelled_and_heaters_off():
    room = ready_room()
    room.job_started(3, "case.gcode", now=0.0)
    room.apply(state("printing", "printing case.gcode"))
    room.apply(PrinterEvent("temperature", "", Temperatures(150.0, 210.0, 45.0, 60.0)))
    assert room.heating_up() and room.layer_text() == "– (heating up)"
    assert room.job_text() == "printing case.gcode: heating up"
    assert room.temperature_text() == "Hot end 150 °C → 210 °C · Bed 45 °C → 60 °C"
    room.apply(state("cancelling"))
    assert room.job_text().startswith("cancelling")
    room.apply(ended("cancelled", "cancelled: the printer was reset to stop at once"))
    room.apply(PrinterEvent("temperature", "", Temperatures(149.0, 0.0, 45.0, 0.0)))
    room.apply(state("ready", "job cancelled"))
    assert room.job_text() == "cancelled: the printer was reset to stop at once"
    assert room.temperature_text() == "Hot end 149 °C, heater off · Bed 45 °C, heater off"
    assert room.eta_text() == "–" and room.ready_at() is None and not room.heating_up()


def test_layer_and_time_left_move_with_the_progress():
    room = ready_room()
    room.job_started(4, "case.gcode", now=0.0)
    room.apply(state("printing"))
    room.apply(PrinterEvent("progress", "", JobProgress(layer=2, layer_count=110, eta_s=3600.0)))
    first = room.layer_text(), room.eta_text()
    room.apply(PrinterEvent("progress", "", JobProgress(layer=5, layer_count=110, eta_s=3000.0)))
    assert first == ("2 of 110", "1:00:00")
    assert (room.layer_text(), room.eta_text()) == ("5 of 110", "0:50:00")
    at = datetime(2026, 1, 1, 22, 0)
    assert room.ready_at(at) == datetime(2026, 1, 1, 22, 50)


def test_the_resends_shown_are_the_job_records():
    room = ready_room()
    room.job_started(9, "case.gcode", now=0.0)
    # issue 19: 19 resends in the first 17 lines sent read "1117.6 resends / 1000 lines (unreliable link)"
    room.apply(PrinterEvent("progress", "", JobProgress(lines_sent=17, resends=19, resends_per_1000=1117.6)))
    assert room.record_read({"id": 9, "outcome": "running", "resends": 19, "lines_acked": 11}) is None
    assert room.health_text() == "19 resends in 11 lines"  # the record's, and not "unreliable" yet
    room.record_read({"id": 9, "outcome": "running", "resends": 60, "lines_acked": 400})
    assert room.health_text() == "60 resends in 400 lines (unreliable link: check the USB cable)"
    room.record_read({"id": 8, "outcome": "running", "resends": 0, "lines_acked": 5})  # another job's
    assert room.resends() == (60, 400)


def test_a_record_still_running_after_the_job_ended_is_to_be_finished():
    room = ready_room()
    room.job_started(5, "case.gcode", now=0.0)
    room.apply(ended("cancelled", "cancelled"), now=10.0)
    row = {"id": 5, "outcome": "running", "resends": 0, "lines_acked": 0}
    assert room.record_read(row, now=10.0 + RECORD_GRACE_S / 2) is None  # its recorder may be writing
    assert room.record_read(row, now=10.0 + RECORD_GRACE_S + 1) == "cancelled"
    assert room.record_read({**row, "outcome": "cancelled"}, now=100.0) is None


def test_a_stop_shows_at_once_and_leaves_no_other_control():
    room = ready_room()
    room.job_started(2, "case.gcode", now=0.0)
    room.apply(state("printing"))
    room.stop_sent("emergency")  # before the printer has answered
    assert room.state_text() == "EMERGENCY STOP sent" and "M112" in room.job_text()
    assert not (room.can_pause or room.can_cancel or room.can_resume) and room.can_emergency_stop
    room.apply(state("error", "emergency stop"))
    room.apply(ended("emergency-stop", "emergency stop (M112): the printer halted"))
    assert room.state_text().startswith("error") and room.job_text().startswith("emergency stop")
    room.connected_to("Marlin")
    room.job_started(3, "case.gcode", now=1.0)
    room.apply(state("printing"))
    room.stop_sent("cancel")
    assert not room.can_cancel and room.job_text().startswith("cancelling")


def test_a_refused_start_is_not_a_running_job():
    room = ready_room()
    room.job_started(6, "case.gcode", now=0.0)
    room.job_not_started("the printer is busy")
    assert not room.job_active and room.job_text() == "failed: the printer is busy"


def test_clock_text():
    assert clock_text(None) == "–"
    assert clock_text(20412.9) == "5:40:12"
    assert clock_text(-3) == "0:00:00"
