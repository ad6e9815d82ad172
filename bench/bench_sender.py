"""Sender throughput against the simulated UM2+ (no latency, 2 ms per reply) and memory while
streaming a generated 1-million-line file.

    .venv/bin/python bench/bench_sender.py [--lines 20000] [--big-lines 1000000] [--skip-memory]

The printer is infinitely fast here (moves take no time), so the figures are the sender's and the
line's limits. At the UM2's 250000 baud a 30-byte line takes 1.2 ms on the wire; the memory run uses
a faster simulated line so that it ends in minutes.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acetadesk.printing.gcode import iter_job_lines
from acetadesk.printing.gcode_check import check_print_file
from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
from acetadesk.printing.usb.connection import PrinterConnection, SenderSettings


def generate(path: Path, lines: int) -> Path:
    """A complete Cura-like job: layers of short G1 moves with CuraEngine's marks, ~30 bytes a line."""
    with path.open("w") as fh:
        per_layer = 2000
        fh.write(f";FLAVOR:Marlin\n;TIME:36000\n;LAYER_COUNT:{-(-lines // per_layer)}\nG28\nG92 E0\n")
        e = 0.0
        for i in range(lines):
            if i % per_layer == 0:
                fh.write(f";LAYER:{i // per_layer}\n")
                if i:
                    fh.write(f";TIME_ELAPSED:{i * 0.036:.1f}\n")
            e += 0.0213
            fh.write(f"G1 X{100 + (i * 7) % 60:.3f} Y{100 + (i * 11) % 60:.3f} E{e:.5f}\n")
        fh.write(";TIME_ELAPSED:36000\nM84\n;End of Gcode\n")
    return path


def run(job: Path, latency_s: float, baudrate: int, record: bool, sample_memory: bool = False) -> dict:
    """Stream ``job`` to a fresh simulated printer; return lines/s and what was executed."""
    sim = SimulatedUM2(
        SimulatorConfig(
            time_scale=1.0,
            move_time_s=0.0,
            reset_time_s=0.05,
            home_time_s=0.0,
            reply_latency_s=latency_s,
            baudrate=baudrate,
            record_executed=record,
        )
    )
    conn = PrinterConnection(sim.url, settings=SenderSettings(keep_awake=False, reset_wait_s=2.0))
    numbers: set[int] = set()
    conn.sent_hook = (lambda n, o, c: numbers.add(n) if o == "job" else None) if record else None
    samples: list[tuple[float, float]] = []
    stop = threading.Event()
    proc = psutil.Process()

    def sampler() -> None:
        t0 = time.monotonic()
        while not stop.is_set():
            samples.append((time.monotonic() - t0, proc.memory_info().rss / 1e6))
            stop.wait(1.0)

    conn.connect()
    if sample_memory:
        threading.Thread(target=sampler, daemon=True).start()
    t0 = time.monotonic()
    conn.start_job(job)
    outcome = conn.wait()
    elapsed = time.monotonic() - t0
    stop.set()
    conn.close()
    result = {
        "latency_ms": latency_s * 1000,
        "baudrate": baudrate,
        "outcome": outcome.outcome,
        "all_acknowledged": outcome.all_acknowledged,
        "lines": outcome.progress.lines_acked,
        "seconds": round(elapsed, 2),
        "lines_per_s": round(outcome.progress.lines_acked / elapsed, 1),
        "dropped_bytes": sim.dropped_bytes,
        "max_rx_fill": sim.max_rx_fill,
    }
    if record:
        executed = [cmd for n, cmd in sim.executed if n in numbers]
        result["exactly_once_in_order"] = executed == [ln.command for ln in iter_job_lines(job)]
    else:
        # numbered commands the printer ran: the job's plus the sender's own (M110, M115, M105s)
        result["executed_numbered_commands"] = sim.executed_count
    if samples:
        rss = [m for _, m in samples]
        n = len(rss)
        half = max(1, n // 2)
        result["rss_mb"] = {
            "start": round(rss[0], 1),
            "peak": round(max(rss), 1),
            "end": round(rss[-1], 1),
            "first_half_mean": round(sum(rss[:half]) / half, 1),
            "second_half_mean": round(sum(rss[half:]) / max(1, n - half), 1),
            "samples": n,
        }
    return result


def time_check(job: Path) -> dict:
    """How long the completeness check (one pass before the port opens) takes on ``job``."""
    t0 = time.monotonic()
    checked = check_print_file(job)
    return {"commands": checked.commands, "seconds": round(time.monotonic() - t0, 3)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=20000)
    parser.add_argument("--big-lines", type=int, default=1_000_000)
    parser.add_argument("--skip-memory", action="store_true")
    args = parser.parse_args()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        job = generate(Path(tmp) / "job.gcode", args.lines)
        out["check"] = time_check(job)
        print("check", json.dumps(out["check"]), flush=True)
        for latency in (0.0, 0.002):
            key = f"throughput_{int(latency * 1000)}ms"
            out[key] = run(job, latency, 250000, record=True)
            print(key, json.dumps(out[key]), flush=True)
        if not args.skip_memory:
            big = generate(Path(tmp) / "big.gcode", args.big_lines)
            out["file_mb"] = round(big.stat().st_size / 1e6, 1)
            out["check_1M"] = time_check(big)
            print("check_1M", json.dumps(out["check_1M"]), flush=True)
            out["memory_1M"] = run(big, 0.0, 2_000_000, record=False, sample_memory=True)
            print("memory_1M", json.dumps(out["memory_1M"]), flush=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
