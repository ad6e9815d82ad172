"""Printing over USB: the sans-IO Marlin protocol, the port thread that drives it, and what they share."""
