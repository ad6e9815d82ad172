"""The protocol where issue 19's print did not end safe: stale resend requests, the silence of a
heat-up, a cancel or an emergency stop while the firmware heats up and reads nothing. Sans-IO: the
test plays the firmware line by line and tells the time."""

from __future__ import annotations

from acetadesk.printing.gcode import JobLine, reset_line_numbers
from acetadesk.printing.usb.head_moves import cancel_moves
from acetadesk.printing.usb.protocol import PrinterState

from .test_protocol import FRAME_ALL, Script

HEAT_START = ["M140 S60", "M190 S60", "M104 S200", "M109 S200", "G28"]


def heat_job(moves: int = 40) -> list[JobLine]:
    """A job that heats the bed and the hot end (waiting for both), homes, then moves."""
    commands = HEAT_START + [f"G1 X{i} Y{i % 7} F3000" for i in range(moves)]
    start = len(HEAT_START)
    return [JobLine(i, i + 1, c, None if i < start else 0, float(i)) for i, c in enumerate(commands)]


def start_heating(s: Script) -> None:
    """Start the heat job and let the firmware run M140, then wait in M190 (reporting once a second)."""
    lines = heat_job()
    s.p.start_job(iter(lines), s.now, expected_lines=len(lines))
    sent = s.sent()
    assert [c for _, c in sent[:2]] == ["M140 S60", "M190 S60"]
    s.reply("ok")  # M140 done; M190 now waits for the bed
    s.sent()  # (the room it made goes to the next line)
    assert s.p.heating_up
    for t in range(5):
        s.reply(f"T:21.0 E:0 B:{25 + t}.0", dt=1.0)


def numbered(s: Script) -> list[str]:
    return [c for n, c in s.sent() if n is not None]


def test_a_resend_request_older_than_what_the_printer_has_is_ignored():
    # issue 19's log: "resending line 10/11" while it also said "the printer has every line up to 22"
    s = Script().start(60)
    for _ in range(40):
        for n, _c in s.sent():
            if n is not None and n <= 22:
                s.reply("ok")
        if s.p.progress.lines_acked >= 22:
            break
    assert s.p.progress.lines_acked == 22
    s.sent()
    in_flight = s.p.lines_in_flight
    s.reply("Error:Line Number is not Last Line Number+1, Last Line: 9", "Resend: 10", "ok")
    s.tick(1.0)
    assert s.sent() == []  # line 10 and the ones after it are not sent again
    assert not [e for e in s.events if e.kind == "resend"]
    assert s.p.lines_in_flight == in_flight and s.p.state == PrinterState.PRINTING
    out = s.run_to_end()
    assert out.outcome == "finished" and out.progress.resends == 0


def test_a_resend_request_proves_the_lines_before_it():
    s = Script(move_timeout_s=1.0).start(60)
    first = s.sent()
    s.tick(1.1)  # silence: the oldest line goes again
    assert s.sent()[0] == first[0]
    # the printer had them all: it rejects the copy and asks for the line after its last
    s.reply(f"Error:Line Number is not Last Line Number+1, Last Line: {first[-1][0]}")
    s.reply(f"Resend: {first[-1][0] + 1}", "ok")
    # the replies to the other copies, and a late one about an older line, change nothing
    s.reply("Error:Line Number is not Last Line Number+1", f"Resend: {first[2][0]}", "ok")
    s.tick(0.1)
    again = [n for n, _ in s.sent() if n is not None]
    assert first[2][0] not in again
    assert s.run_to_end().outcome == "finished"


def test_a_heat_up_that_reports_is_never_silence():
    s = Script(heat_timeout_s=20.0, default_timeout_s=30.0, max_timeouts=2)
    start_heating(s)
    for _ in range(240):  # four minutes of heating, a report every second
        s.reply("T:21.0 E:0 B:40.0", dt=1.0)
        s.tick(0.001)
        assert s.sent() == []
    assert not [e for e in s.events if e.kind in ("resend", "error")]
    assert s.p.state == PrinterState.PRINTING and s.p.heating_up


def test_signs_of_life_between_silences_restart_the_count_of_timeouts():
    s = Script(move_timeout_s=1.0, max_timeouts=2).start(10)
    s.sent()
    s.tick(1.1)  # a first silence
    s.sent()
    s.reply("echo:busy: processing")  # busy, not gone
    s.tick(1.1)
    s.sent()
    s.reply("T:200.0 E:0 W:?")
    s.tick(1.1)
    s.sent()
    s.tick(s.settings.error_grace_s + 0.01)
    assert not s.ended() and s.p.state == PrinterState.PRINTING
    assert s.run_to_end().outcome == "finished"


def test_cancel_during_a_heat_up_resets_the_board_and_ends_cancelled():
    s = Script()
    start_heating(s)
    s.p.cancel(s.now)
    assert s.p.state == PrinterState.CANCELLING and s.p.reset_wanted
    assert numbered(s) == []  # the firmware reads nothing while it heats: no stop moves queued behind
    s.p.reset_pulsed(s.now)
    assert not s.p.reset_wanted and not s.ended()
    s.reply("T:21.0 E:0 B:31.0")  # a report on the wire before the restart
    s.reply("start", dt=1.8)  # restarted: heaters, fan and motors off, the cancel has ended
    (out,) = s.ended()
    assert out.outcome == "cancelled" and "reset" in out.message and "heaters" in out.message
    assert s.sent() == [(0, "M110 N0")]  # numbered afresh at once
    assert reset_line_numbers().startswith("N0 M110 N0*")
    s.reply("echo:Marlin 1.0.0", "echo: Last Updated: 2016")  # its start-up lines pass
    assert s.p.state == PrinterState.CANCELLING and s.p.resetting
    s.reply("ok")
    assert s.p.state == PrinterState.READY and not s.p.resetting
    assert (s.p.temperatures.hotend_target, s.p.temperatures.bed_target) == (0.0, 0.0)
    # numbered from 1 again: the next poll or job starts at line 1
    s.p.send("M105")
    assert s.sent() == [(1, "M105")]


def test_a_cancel_that_does_not_end_resets_the_board_after_its_limit():
    s = Script(cancel_reset_after_s=7.0).start(60)
    for _ in s.sent():
        s.reply("ok")
    s.sent()  # (the job lines the oks made room for)
    s.p.cancel(s.now)
    assert not s.p.reset_wanted
    stop = numbered(s)
    assert stop[0] == "M104 S0"  # heaters off first (as the window lets them go)
    s.tick(6.9)  # the printer answers nothing (a long move, a homing)
    assert not s.p.reset_wanted
    s.tick(0.2)
    assert s.p.reset_wanted
    s.p.reset_pulsed(s.now)
    s.reply("start", dt=1.0)
    assert s.sent() == [(0, "M110 N0")]
    s.reply("ok")
    (out,) = s.ended()
    assert out.outcome == "cancelled" and "had not ended after 7 s" in out.message


def test_a_board_that_does_not_restart_falls_back_to_the_numbered_stop():
    s = Script(reset_wait_s=4.0)
    start_heating(s)
    s.p.cancel(s.now)
    s.p.reset_pulsed(s.now)
    for _ in range(5):  # a network bridge: no reset, the heat-up goes on
        s.reply("T:21.0 E:0 B:45.0", dt=1.0)
    s.tick(0.1)
    assert any("could not be reset" in e.message for e in s.events if e.kind == "error")
    assert not s.ended() and s.p.state == PrinterState.CANCELLING
    s.reply("ok")  # the M190 is done at last: the lines already in flight, then the stop
    out = s.run_to_end()
    assert out.outcome == "cancelled"
    commands = [c for _, c in FRAME_ALL.findall(s.raw.decode())]
    assert commands[-len(cancel_moves(s.settings)) :] == cancel_moves(s.settings)


def test_emergency_stop_during_a_heat_up_resets_the_board_at_once():
    s = Script()
    start_heating(s)
    s.p.emergency_stop(s.now)
    assert s.sent()[-1] == (None, "M112")
    assert s.ended()[-1].outcome == "emergency-stop" and s.p.state == PrinterState.ERROR
    assert s.p.reset_wanted  # M112 waits behind the heat-up in a firmware without an emergency parser
    s.p.reset_pulsed(s.now)
    s.reply("start", dt=1.8)
    assert s.sent() == [(0, "M110 N0")]
    s.reply("ok")
    assert s.p.state == PrinterState.ERROR and not s.p.resetting
    assert any("was reset" in e.message for e in s.events if e.kind == "state")


def test_an_emergency_stop_the_firmware_confirms_needs_no_reset():
    s = Script(estop_confirm_s=1.0).start(30)
    s.sent()
    s.reply("ok")
    s.p.emergency_stop(s.now)
    assert not s.p.reset_wanted  # it is given a moment to halt
    s.reply("Error:Printer halted. kill() called!", dt=0.05)
    s.tick(1.5)
    assert not s.p.reset_wanted and not s.p.resetting
    assert s.p.state == PrinterState.ERROR


def test_an_emergency_stop_the_firmware_does_not_confirm_resets_the_board():
    s = Script(estop_confirm_s=1.0).start(30)
    s.sent()
    s.p.emergency_stop(s.now)
    s.tick(0.5)
    assert not s.p.reset_wanted
    s.tick(0.6)
    assert s.p.reset_wanted
