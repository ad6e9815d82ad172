"""Run every benchmark in turn and print what each measured (`make bench`).

    .venv/bin/python bench/run_all.py [--only filter,validation,...] [--list]

Each bench runs in its own process, one after the other (they time themselves; running two at once
on a 2-core machine would spoil both). The UI bench needs an X server and runs under ``xvfb-run``
when there is no display. The total takes about 15 minutes here; the print-estimate bench takes
about an hour on its first run (it slices every placement of two models) and seconds afterwards
(its slices are cached in out/bench_print). A bench that fails is reported and the others still run;
the exit status is 1 when any failed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

BENCHES: dict[str, list[str]] = {
    "filter": ["bench_filter.py"],
    "coverage": ["bench_coverage.py"],
    "validation": ["bench_validation.py"],
    "reduction": ["bench_reduction.py", "--models"],
    "sender": ["bench_sender.py"],
    "slicing": ["bench_slicing.py"],
    "print_estimate": ["bench_print_estimate.py"],
    "ui": ["bench_ui_responsiveness.py"],
    "fragments": ["bench_fragments.py"],
}


def command_for(name: str) -> list[str]:
    """The command line that runs one bench (under Xvfb for the UI bench when there is no display)."""
    cmd = [sys.executable, str(HERE / BENCHES[name][0]), *BENCHES[name][1:]]
    if name == "ui" and not os.environ.get("DISPLAY") and shutil.which("xvfb-run"):
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", *cmd]
    return cmd


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated names: " + ", ".join(BENCHES))
    parser.add_argument("--list", action="store_true", help="print the names and commands, run nothing")
    args = parser.parse_args(argv)
    names = list(BENCHES) if not args.only else [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        print(f"unknown bench {', '.join(unknown)}; choose from {', '.join(BENCHES)}", file=sys.stderr)
        return 2
    if args.list:
        for n in names:
            print(f"{n}: {' '.join(command_for(n))}")
        return 0
    results: list[tuple[str, int, float]] = []
    for n in names:
        cmd = command_for(n)
        print(f"\n===== {n}: {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=HERE.parent)
        results.append((n, rc, time.perf_counter() - t0))
    print("\n===== summary")
    for n, rc, s in results:
        print(f"{n:16s} {'ok' if rc == 0 else f'FAILED (exit {rc})':18s} {s:7.0f} s")
    return 0 if all(rc == 0 for _, rc, _ in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
