"""Checks of numeric command-line options, made before a command starts any work.

Each raises `AcetaDeskError` with one line that names the option as the user typed it, so that a
nonsensical value (negative, zero, not finite) is refused with exit status 2 instead of running a
job that cannot make sense.
"""

from __future__ import annotations

import math

from acetadesk.base.errors import AcetaDeskError


def shown(value: float) -> str:
    """A number the way a user would type it: -5 (not -5.0), 0.8, nan, inf."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def finite(option: str, value: float | None) -> None:
    """`value` must be a finite number (None: the option was not given)."""
    if value is not None and not math.isfinite(value):
        raise AcetaDeskError(f"{option} must be a finite number (got {shown(value)})")


def positive(option: str, value: float | None) -> None:
    """`value` must be a finite number above zero."""
    finite(option, value)
    if value is not None and value <= 0:
        raise AcetaDeskError(f"{option} must be a positive number (got {shown(value)})")


def not_negative(option: str, value: float | None) -> None:
    """`value` must be a finite number of zero or more."""
    finite(option, value)
    if value is not None and value < 0:
        raise AcetaDeskError(f"{option} must not be negative (got {shown(value)})")


BONE_THRESHOLD_HU = (100.0, 2000.0)
"""Lower thresholds that can separate bone (the paper uses 200-350 HU)."""


def bone_threshold(option: str, value: float) -> None:
    """A lower threshold for the separation must lie in bone's range of HU."""
    finite(option, value)
    lo, hi = BONE_THRESHOLD_HU
    if not lo <= value <= hi:
        raise AcetaDeskError(
            f"{option} {shown(value)} HU is no bone threshold: the separation needs bone, "
            f"{lo:g}-{hi:g} HU (the paper uses 200-350)"
        )
