"""Printing (no Qt): `slicing/` (Cura settings, CuraEngine, placement, estimates), `usb/` (the serial
protocol and its port thread), `simulator/` (a simulated Ultimaker 2+), and beside them the G-code
itself (`gcode`, `gcode_check`), the SD card (`sdcard`) and the job record (`jobs`)."""
