"""The port list: the serial ports without opening them, then the simulated printer, named as one."""

from __future__ import annotations

from acetadesk.printing.usb import ports
from acetadesk.printing.usb.connection import port_key


def test_the_port_list_offers_the_simulated_printer_and_says_it_is_one(monkeypatch):
    real = ports.PortInfo("/dev/ttyACM0", "Ultimaker 2+ (USB)", "USB VID:PID=2341:0042", True)
    monkeypatch.setattr(ports, "list_ports", lambda: [real])
    choices = ports.port_choices()
    assert [c.device for c in choices] == ["/dev/ttyACM0", "um2sim://demo"]
    simulated = choices[-1]
    assert simulated.simulated and not choices[0].simulated
    assert "simulated" in simulated.label and "not a real printer" in simulated.label
    assert ports.port_from_text(simulated.label, choices) == "um2sim://demo"
    assert ports.port_from_text(" /dev/ttyACM0 ", choices) == "/dev/ttyACM0"
    assert ports.port_from_text("socket://printroom:5000", choices) == "socket://printroom:5000"


def test_one_device_one_key():
    assert port_key("um2sim://Demo?time_scale=0.1") == port_key("um2sim://demo")
    assert port_key("/dev/ttyACM0") != port_key("/dev/ttyACM1")
