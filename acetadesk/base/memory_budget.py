"""What the machine can hold, and the checks that refuse a job before it allocates more.

A declared volume (a CT header's size) or a filter job's voxel grids are compared with the memory
available now (psutil), so that a damaged header claiming 60000 x 60000 pixels, or a filter with a
huge offset, ends in one sentence instead of an allocation error or a machine that swaps.
"""

from __future__ import annotations

import contextlib
import os

import psutil

USABLE_SHARE = 0.8
"""Share of the memory available now that one job may plan to use (the window and the OS need the rest)."""


def available_bytes() -> int:
    """Memory that can be given to this process now without swapping, in bytes."""
    return int(psutil.virtual_memory().available)


BUDGET_ENV = "ACETADESK_MEMORY_BUDGET_MB"
"""Set to a number of MiB to cap the budget below what the machine has (tests, shared machines)."""


def budget_bytes() -> int:
    """What one job may plan to use: `USABLE_SHARE` of the available memory (or `BUDGET_ENV`)."""
    budget = int(USABLE_SHARE * available_bytes())
    cap = os.environ.get(BUDGET_ENV, "").strip()
    if cap:
        with contextlib.suppress(ValueError):
            budget = min(budget, int(float(cap) * 2**20))
    return budget


def gib(n: float) -> str:
    """Bytes as '3.2 GiB' (or MiB below one GiB)."""
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def fits(needed_bytes: float) -> bool:
    """True when a job needing `needed_bytes` fits the budget."""
    return needed_bytes <= budget_bytes()
