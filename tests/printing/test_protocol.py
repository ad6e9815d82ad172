"""The printer protocol line by line, without a thread, a port or a clock: scripted firmware replies.

Every test drives `PrinterProtocol` by hand (``receive_data``, ``tick`` with the time it says) and
reads what it would write; none sleeps.
"""

from __future__ import annotations

import re

import pytest

from acetadesk.printing.gcode import JobLine
from acetadesk.printing.usb.connection import SenderSettings
from acetadesk.printing.usb.head_moves import (
    SAFE_STOP_COMMANDS,
    ModalState,
    ParkedHead,
    cancel_moves,
    park_moves,
    resume_moves,
)
from acetadesk.printing.usb.job_progress import JobClock, JobProgress
from acetadesk.printing.usb.marlin import LineKind, classify_line, parse_position
from acetadesk.printing.usb.protocol import SAFE_STOP_BYTES, PrinterBusy, PrinterProtocol, PrinterState

FRAME = re.compile(r"N(\d+) (.*)\*(\d+)$")


def job_lines(n: int, layers: int = 1) -> list[JobLine]:
    per = max(1, n // layers)
    return [JobLine(i, i + 1, f"G1 X{i} Y{i % 7} F3000", i // per, float(i)) for i in range(n)]


class Script:
    """A protocol and the firmware's side of the conversation, played by the test."""

    def __init__(self, **settings) -> None:
        self.now = 0.0
        self.settings = SenderSettings(keep_awake=False, **settings)
        self.p = PrinterProtocol(self.settings, self.now)
        self.p.connected(next_number=1, now=self.now)
        self.events = []
        self.raw = b""

    def start(self, n: int = 20, **kw) -> Script:
        lines = job_lines(n)
        self.p.start_job(iter(lines), self.now, expected_lines=kw.pop("expected", n), **kw)
        return self

    def sent(self) -> list[tuple[int | None, str]]:
        """What the protocol wrote since the last look: (line number or None, command)."""
        data = self.p.data_to_send()
        self.raw += data
        out = []
        for line in data.decode().splitlines():
            m = FRAME.match(line)
            out.append((int(m.group(1)), m.group(2)) if m else (None, line))
        self.events += self.p.events()
        return out

    def reply(self, *lines: str, dt: float = 0.001) -> None:
        self.now += dt
        self.p.receive_data("".join(f"{ln}\n" for ln in lines).encode(), self.now)
        self.events += self.p.events()

    def tick(self, dt: float) -> None:
        self.now += dt
        self.p.tick(self.now)
        self.events += self.p.events()

    def ended(self):
        return [e.data for e in self.events if e.kind == "job-ended"]

    def run_to_end(self, limit: int = 10000):
        """Acknowledge everything in flight and sent until the job ends (an ``ok T:`` acknowledges
        a line as ``ok`` does, and the final M105 too)."""
        self.sent()
        for _ in range(self.p.lines_in_flight):
            self.reply("ok T:200.0 /200.0 B:60.0 /60.0")
        for _ in range(limit):
            if self.ended():
                return self.ended()[-1]
            batch = self.sent()
            if not batch:
                self.tick(0.001)
                continue
            for _ in batch:
                self.reply("ok T:200.0 /200.0 B:60.0 /60.0")
        raise AssertionError("the job did not end")


def test_a_job_keeps_its_window_and_finishes_only_after_the_final_m105_and_the_safe_stop():
    s = Script().start(40)
    first = s.sent()
    assert [n for n, _ in first] == list(range(1, len(first) + 1))
    assert sum(len(f"N{n} {c}*00\n") for n, c in first) <= 127 + 2 * len(first)  # the window
    assert s.p.lines_in_flight == len(first) < 40
    seen = list(first)
    for _ in range(100):
        if any(c == "M105" for _, c in seen):
            break
        s.reply("ok")
        seen += s.sent()
    job = [c for _, c in seen if c.startswith("G1")]
    assert job == [ln.command for ln in job_lines(40)]
    s.reply(*["ok"] * (s.p.lines_in_flight - 1))  # the job lines before the M105
    assert not s.ended() and s.p.state == PrinterState.PRINTING
    s.reply("ok T:200.0 /200.0 B:60.0 /60.0")
    stop = s.sent()
    assert [c for _, c in stop] == list(SAFE_STOP_COMMANDS)
    assert not s.ended()  # heaters still to be switched off
    s.reply(*["ok"] * len(SAFE_STOP_COMMANDS))
    (outcome,) = s.ended()
    assert outcome.outcome == "finished" and outcome.all_acknowledged
    assert outcome.progress.lines_acked == 40 and s.p.state == PrinterState.READY


def test_a_job_cannot_start_unless_the_printer_is_ready():
    s = Script().start(5)
    with pytest.raises(PrinterBusy, match="printing"):
        s.p.start_job(iter(job_lines(5)), s.now, expected_lines=5)


RECOVERABLE_WORDINGS = [
    "Error:checksum mismatch, Last Line: 2",  # Marlin 1.0/1.1/2.x, the UM2, Prusa
    "Error:Line Number is not Last Line Number+1, Last Line: 2",  # Marlin
    "Error:No Checksum with line number, Last Line: 2",  # Marlin
    "Error: Missing checksum",  # Repetier and forks (the one that stopped jobs)
    "Error:Wrong checksum",  # Repetier
    "Error:expected line 3 got 4",  # Repetier
    "Error:Format error",  # Repetier
    "Error:line number out of sequence",
    "Error:a wording no firmware here uses",  # any Error: followed by Resend:
]


@pytest.mark.parametrize("wording", RECOVERABLE_WORDINGS)
def test_an_error_followed_by_resend_is_a_transmission_error_whatever_its_words(wording):
    s = Script().start(20)
    first = s.sent()
    s.reply("ok", "ok")  # lines 1 and 2 done
    s.sent()  # (two more lines go out)
    s.reply(wording, "Resend: 3", "ok")
    s.tick(s.settings.resend_settle_s + 0.01)
    again = s.sent()
    assert again[0] == (3, first[2][1])  # line 3 sent again, same text
    assert s.p.state == PrinterState.PRINTING and not s.ended()
    assert not [e for e in s.events if e.kind == "error"]
    out = s.run_to_end()
    assert out.outcome == "finished" and out.progress.resends >= 1


def test_a_resend_of_the_issue_line_100_is_recovered():
    s = Script().start(150)
    acked = 0
    for _ in range(200):  # the printer runs lines 1-99; 100 and the lines after it are in flight
        for n, _c in s.sent():
            if n is not None and n < 100:
                s.reply("ok")
                acked = n
        if acked == 99:
            break
    s.sent()
    assert s.p.lines_in_flight > 1
    s.reply("Error: Missing checksum", "Resend: 100", "ok")
    s.tick(0.1)
    assert s.sent()[0][0] == 100
    assert s.run_to_end().outcome == "finished"


@pytest.mark.parametrize(
    "lines",
    [
        ("Error:0", ": Extruder switched off. MINTEMP triggered !", "Error:Printer halted. kill() called!"),
        ("Error:0", ": Extruder switched off. MINTEMP triggered !", "Resend: 3"),  # a fault even so
        ("Error:something broke",),  # no resend follows: a fault
        ("!! thermal runaway",),
    ],
)
def test_an_error_without_resend_or_naming_a_fault_stops_the_job_safely(lines):
    s = Script().start(20)
    s.sent()
    s.reply("ok")
    s.reply(*lines)
    assert not s.ended()  # the explaining lines are collected for a moment
    s.tick(s.settings.error_grace_s + 0.01)
    (outcome,) = s.ended()
    assert outcome.outcome == "failed" and lines[0] in outcome.message
    assert s.p.state == PrinterState.ERROR
    s.sent()
    assert s.raw.endswith(SAFE_STOP_BYTES)  # heaters, fan and motors off, unnumbered


def test_identical_resend_requests_are_ignored_while_earlier_lines_drain():
    s = Script().start(30)
    s.sent()
    s.reply("ok")
    # the firmware flushed at line 2; the lines still on the wire each draw the same request
    s.reply("Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok")
    s.reply("Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok")
    s.reply("Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok")
    s.tick(s.settings.resend_settle_s + 0.01)
    again = s.sent()
    assert [n for n, _ in again].count(2) == 1
    assert [e.data for e in s.events if e.kind == "resend"] == [2]


def test_a_line_resent_too_often_is_an_unreliable_link():
    s = Script(max_resends_per_line=3).start(20)
    s.sent()
    for _ in range(4):
        s.reply("Error:checksum mismatch, Last Line: 0", "Resend: 1", "ok")
        s.tick(0.1)
        s.sent()
    s.tick(s.settings.error_grace_s + 0.01)
    (outcome,) = s.ended()
    assert outcome.outcome == "failed" and "unreliable link" in outcome.message


def test_a_resend_ratio_over_the_limit_is_an_unreliable_link():
    s = Script(min_lines_for_ratio=50, max_resend_ratio=0.10, max_resends_per_line=100).start(400)
    number = 0
    for i in range(200):
        for n, _ in s.sent():
            number = n or number
        if i % 4 == 0:  # one line in four comes back
            s.reply("Error:checksum mismatch", f"Resend: {number}", "ok")
            s.tick(0.05)
        else:
            s.reply("ok")
        if s.ended():
            break
    s.tick(s.settings.error_grace_s + 0.01)
    outcome = s.ended()[-1]
    assert outcome.outcome == "failed" and "of the last lines had to be resent" in outcome.message


def test_silence_resends_the_oldest_line_then_gives_up():
    s = Script(move_timeout_s=1.0, max_timeouts=2).start(10)
    first = s.sent()
    s.tick(1.1)
    assert s.sent()[0] == first[0]  # the oldest line again
    assert any("timeout" in e.message for e in s.events if e.kind == "resend")
    s.tick(1.1)
    s.sent()
    s.tick(1.1)
    s.tick(s.settings.error_grace_s + 0.01)
    (outcome,) = s.ended()
    assert "stopped answering" in outcome.message


def test_a_lost_ok_is_corrected_by_the_temperature_reply():
    s = Script(temperature_interval_s=0.5).start(200)
    s.sent()
    s.tick(0.6)  # a poll joins the queue
    polls = []
    for _ in range(50):
        for n, c in s.sent():
            if c == "M105":
                polls.append(n)
        if polls:
            break
        s.reply("ok")
    assert polls
    in_flight = s.p.lines_in_flight
    s.reply("ok T:20.0 /0.0")  # the oks of the lines before the poll were lost: this proves them
    assert s.p.lines_in_flight < in_flight
    assert s.run_to_end().outcome == "finished"


def test_a_file_that_ends_early_is_not_finished():
    s = Script().start(20, expected=25)  # the check counted 25 commands; the file now holds 20
    out = s.run_to_end()
    s.tick(s.settings.error_grace_s + 0.01)
    out = s.ended()[-1]
    assert out.outcome == "failed" and "changed" in out.message and not out.all_acknowledged


def test_pause_parks_with_the_configured_retract_and_resume_restores():
    s = Script(park_retract_mm=3.5, park_lift_mm=7.0).start(60)
    for _ in range(3):
        for _ in s.sent():
            s.reply("ok")
    s.p.pause(s.now)
    assert s.p.state == PrinterState.PAUSING
    for _ in range(20):
        batch = s.sent()
        for _, c in batch:
            if c == "M114":
                s.reply("X:12.50 Y:30.00 Z:0.60 E:4.20 Count X: 12.50 Y:30.00 Z:0.60", "ok")
            else:
                s.reply("ok")
        if s.p.state == PrinterState.PAUSED:
            break
    assert s.p.state == PrinterState.PAUSED
    commands = [c for _, c in s.sent()]
    assert commands == []  # nothing of the job while paused
    sent_all = s.raw.decode()
    assert "G1 E-3.5 F1500" in sent_all and "G1 Z7 F600" in sent_all
    s.tick(10.0)
    assert not [c for _, c in s.sent() if c.startswith("G1 X")]
    s.p.resume(s.now)
    back = [c for _, c in s.sent()]
    assert back[:3] == ["G90", "G1 X12.500 Y30.000 F9000", "G1 Z0.600 F600"]
    assert s.run_to_end().outcome == "finished"
    after = [c for _, c in FRAME_ALL.findall(s.raw.decode())]
    resumed = after[after.index("G1 X12.500 Y30.000 F9000") :]
    assert resumed[:6] == [
        "G1 X12.500 Y30.000 F9000",
        "G1 Z0.600 F600",
        "G91",
        "G1 E3.5 F1500",
        "G90",
        "G92 E4.20000",
    ]
    assert s.ended()[-1].progress.elapsed_s < 5.0  # the paused 10 s do not count


def test_cancel_uses_the_configured_retract_and_switches_everything_off():
    s = Script(cancel_retract_mm=1.5).start(60)
    for _ in s.sent():
        s.reply("ok")
    s.p.cancel(s.now)
    out = s.run_to_end()
    assert out.outcome == "cancelled" and not out.all_acknowledged
    commands = [c for _, c in FRAME_ALL.findall(s.raw.decode())]
    assert commands[-9:] == cancel_moves(s.settings)
    assert "G1 E-1.5 F1500" in commands


FRAME_ALL = re.compile(r"N(\d+) ([^*\n]*)\*\d+")


def test_cancelling_an_upload_closes_and_deletes_the_file_on_the_card():
    s = Script().start(30, upload_as="CASE.GCO")
    s.sent()
    s.p.cancel(s.now)
    out = s.run_to_end()
    assert out.outcome == "cancelled"
    commands = [c for _, c in FRAME_ALL.findall(s.raw.decode())]
    assert commands[-6:] == ["M29", "M30 CASE.GCO", *SAFE_STOP_COMMANDS]


def test_emergency_stop_writes_m112_at_once():
    s = Script().start(30)
    s.sent()
    s.p.emergency_stop(s.now)
    assert s.sent()[-1] == (None, "M112")
    assert s.ended()[-1].outcome == "emergency-stop" and s.p.state == PrinterState.ERROR


def test_a_restart_of_the_board_stops_the_job():
    s = Script().start(30)
    s.sent()
    s.reply("start")
    s.tick(1.0)
    assert "restarted" in s.ended()[-1].message


def test_a_disconnect_ends_the_job_with_what_was_done():
    s = Script().start(30)
    s.sent()
    s.p.disconnected("device gone", "it was reconnected and its heaters switched off")
    s.events += s.p.events()
    out = s.ended()[-1]
    assert out.outcome == "failed" and "reconnected" in out.message
    assert s.p.state == PrinterState.DISCONNECTED


# ---------------------------------------------------------------------------- pure helpers
def test_modal_state_follows_the_job():
    m = ModalState()
    for cmd in ("G91", "M83", "G1 X1 F1200", "G1 X2"):
        m = m.after(cmd)
    assert m == ModalState(relative=True, relative_e=True, feed=1200.0)
    assert m.after("G90").after("M82") == ModalState(feed=1200.0)


def test_resume_restores_relative_modes_and_feed():
    settings = SenderSettings()
    parked = ParkedHead({"X": 1.0, "Y": 2.0, "Z": 3.0, "E": 4.0}, ModalState(True, True, 1800.0))
    seq = resume_moves(parked, settings)
    assert seq[-3:] == ["M83", "G91", "G1 F1800"]
    assert park_moves(settings)[1] == "G1 E-5 F1500"


def test_positions_and_kinds():
    assert parse_position("X:10.00 Y:20.00 Z:0.30 E:5.00 Count X: 800 Y:1600 Z:24") == {
        "X": 10.0,
        "Y": 20.0,
        "Z": 0.3,
        "E": 5.0,
    }
    assert classify_line("X:1 Y:2 Z:3 E:0") == LineKind.POSITION
    assert classify_line("Error:Wrong checksum") == LineKind.RECOVERABLE
    assert classify_line("Error:MAXTEMP triggered") == LineKind.FATAL


def test_the_eta_follows_the_printers_pace_without_pauses():
    lines = [JobLine(i, i, "G1", i // 10, float(i)) for i in range(100)]
    progress = JobProgress(lines_total=100, slicer_total_s=100.0)
    clock = JobClock(progress, now=0.0)
    clock.line_done(lines[0], now=1.0)  # layer 0 starts at t = 1
    clock.line_done(lines[50], now=101.0)  # 50 slicer seconds took 100 real ones
    assert clock.update(101.0, 0).eta_s == pytest.approx(100.0)  # twice as slow: 2 x 50 s
    clock.pause(101.0)
    clock.resume(201.0)
    assert clock.update(201.0, 0).elapsed_s == pytest.approx(101.0)  # the pause does not count
