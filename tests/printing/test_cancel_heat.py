"""The sender against the simulated UM2+ heating at its real speed: a cancel or an emergency stop
during the heat-up ends within seconds with the heaters off, and one printer takes one connection
(issue 19: a second Connect on the same port took half of the printer's replies)."""

from __future__ import annotations

import pytest

from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
from acetadesk.printing.usb.connection import PrinterBusy, PrinterConnection, PrinterConnectionError

from .test_connection import settings, wait_until, write_job

REAL_HEAT = {"time_scale": 1.0, "reset_time_s": 0.5}
"""Heaters at the UM2+'s own rate (the bed takes a minute to 60 °C); a short board restart."""


@pytest.fixture
def heating(tmp_path):
    """A connection printing a job that starts by heating the bed (at the real rate)."""
    sim = SimulatedUM2(SimulatorConfig(**REAL_HEAT))
    conn = PrinterConnection(sim.url, settings=settings(heat_timeout_s=20.0, default_timeout_s=30.0))
    events = []
    conn.subscribe(events.append)
    conn.connect()
    conn.start_job(write_job(tmp_path / "job.gcode", 200, heat=True))
    wait_until(lambda: sim.heater_targets()[1] == 60.0, 10, "the bed to heat")
    wait_until(lambda: conn.temperatures.bed is not None and conn.temperatures.bed > 22, 10, "reports")
    yield sim, conn, events
    conn.close()


def test_cancel_during_the_heat_up_ends_within_seconds_with_the_heaters_off(heating):
    sim, conn, events = heating
    assert conn.protocol.heating_up
    conn.cancel()
    outcome = conn.wait(120.0)  # a hang guard only: the bed alone would reach 60 °C well before it
    assert outcome is not None, f"the cancel did not end (state {conn.state})"
    assert outcome.outcome == "cancelled" and "reset" in outcome.message
    assert sim.heater_targets() == (0.0, 0.0)
    # the cancel broke off the heat-up instead of waiting it out: the bed never got to its target
    bed = [e.data.bed for e in events if e.kind == "temperature" and e.data.bed is not None]
    assert bed and max(bed) < 55.0, f"the bed got to {max(bed, default=0):.1f} °C before the cancel ended"
    wait_until(lambda: conn.state == "ready", 5, "the printer numbered afresh")
    # the printer is numbered afresh and usable: a command goes through
    conn.send("M105")
    wait_until(lambda: any(c == "M105" for n, c in sim.executed[-3:] if n == 1), 5, "the M105")
    assert not [e for e in events if e.kind == "resend"]


def test_emergency_stop_during_the_heat_up_switches_the_heaters_off_at_once(heating):
    sim, conn, events = heating
    conn.emergency_stop()
    wait_until(lambda: conn.state == "error", 2, "the state to show the stop")
    outcome = conn.wait(2.0)
    assert outcome is not None and outcome.outcome == "emergency-stop"
    wait_until(lambda: sim.heater_targets() == (0.0, 0.0), 5, "the heaters to go off")
    wait_until(lambda: not conn.protocol.resetting, 5, "the board to be back")
    assert any("was reset" in e.message for e in events if e.kind == "state")


def test_a_printer_takes_one_connection(tmp_path):
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.01, reset_time_s=0.05))
    first = PrinterConnection(sim.url, settings=settings())
    first.connect()
    try:
        second = PrinterConnection(sim.url + "?time_scale=0.01", settings=settings())
        with pytest.raises(PrinterBusy, match="already connected in this program"):
            second.connect()
        assert first.state == "ready"
        first.send("M105")
        wait_until(lambda: any(c == "M105" for _n, c in sim.executed[-2:]), 5, "the first one to work")
    finally:
        first.close()
    again = PrinterConnection(sim.url, settings=settings())
    again.connect()  # free again once closed
    again.close()


def test_the_simulated_printer_cannot_be_opened_twice():
    import serial

    from acetadesk.printing.simulator import register

    register()
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.01, reset_time_s=0.05))
    port = serial.serial_for_url(sim.url, timeout=0.01)
    try:
        with pytest.raises(serial.SerialException, match="in use"):
            serial.serial_for_url(sim.url, timeout=0.01)
    finally:
        port.close()
    serial.serial_for_url(sim.url, timeout=0.01).close()


def test_a_port_in_use_says_so(tmp_path):
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.01, reset_time_s=0.05))
    import serial

    from acetadesk.printing.simulator import register

    register()
    other = serial.serial_for_url(sim.url, timeout=0.01)  # another program holds it
    try:
        conn = PrinterConnection(sim.url, settings=settings())
        with pytest.raises(PrinterConnectionError, match="no other program"):
            conn.connect()
    finally:
        other.close()
