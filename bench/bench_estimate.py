"""Benchmark the window's estimate: click to the shell's estimate, then the unfiltered comparison.

    .venv/bin/python bench/bench_estimate.py SHELL.stl SEGMENTATION.stl

Runs what the "Estimate" button runs (`app_tasks.estimate_case`, the shell alone with its
placement, then the segmentation in the background job) and prints the wall time of each, the CPU
time of the slicing engine (children's user + sys) and the load average. A third run of the shell
shows what a re-estimate costs (the cache). Issue 13's goal: the shell's estimate within 60 s.
Uses a fresh cache folder (ACETADESK_ESTIMATE_CACHE in a temporary folder) so the first runs slice.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(label: str, models: dict[str, str], out: str, place: bool) -> dict:
    """One estimate_case call, timed."""
    from acetadesk.app_tasks import estimate_case
    from acetadesk.progress import Task

    w, c = time.perf_counter(), _children_cpu()
    res = estimate_case(Task(), models, None, out, place=place)
    wall, cpu = time.perf_counter() - w, _children_cpu() - c
    for name, est in res["estimates"].items():
        print(
            f"{label}: {name} {est['print_time_s'] / 3600:.2f} h print, estimated in {wall:.1f} s wall "
            f"({cpu:.1f} s engine CPU; load {os.getloadavg()[0]:.1f}); {est.get('triangles')} triangles",
            flush=True,
        )
    for name, why in res["refusals"].items():
        print(f"{label}: {name} refused: {why}", flush=True)
    return res


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__)
        return 2
    shell, segmentation = (str(Path(a).resolve()) for a in argv[1:3])
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["ACETADESK_ESTIMATE_CACHE"] = str(Path(tmp) / "cache")
        out = str(Path(tmp) / "out")
        timed("click to the shell's estimate", {"shell": shell}, out, True)
        timed("unfiltered comparison (background)", {"segmentation": segmentation}, out, False)
        timed("re-estimate of the shell (cached)", {"shell": shell}, out, True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
