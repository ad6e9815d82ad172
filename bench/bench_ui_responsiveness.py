"""UI responsiveness: the longest event-loop stall while the filter runs, and the threshold-preview latency.

Run under an X server (the window has a 3D view), e.g.::

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python bench/bench_ui_responsiveness.py

1. The real window loads `../shared/data/pelvic-fracture-001/001_RI.nii.gz` (a real right hemipelvis,
   512 x 512 x 274 at 0.86 mm, bone only), thresholds it at 250 HU and runs the surface filter with
   the paper's defaults. A 10 ms timer on the UI thread records the gaps between its ticks: the longest
   gap while the filter runs is the stall a user would feel (target: under 100 ms). The stall while
   the result is shown (reading the shell, drawing it) is reported apart.
2. A synthetic 512 x 512 x 400 CT: the time from moving the lower threshold slider until all three
   slice views have repainted with the preview (median and worst of 40 moves).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

TARGET_STALL_MS = 100.0
REPO = Path(__file__).resolve().parent.parent


class StallMeter:
    """Longest gap between the ticks of a 10 ms timer on the UI thread, per phase."""

    def __init__(self) -> None:
        from PySide6.QtCore import QTimer

        self.phase = "idle"
        self.worst: dict[str, float] = {}
        self.ticks: dict[str, int] = {}
        self.when: dict[str, float] = {}  # seconds into the phase of its worst gap
        self.gaps: dict[str, list[float]] = {}
        self.started: dict[str, float] = {}
        self._last = time.perf_counter()
        self.timer = QTimer(interval=10)
        self.timer.timeout.connect(self._tick)
        self.timer.start()

    def _tick(self) -> None:
        now = time.perf_counter()
        gap = (now - self._last) * 1000.0
        self._last = now
        self.gaps.setdefault(self.phase, []).append(gap)
        if gap > self.worst.get(self.phase, 0.0):
            self.worst[self.phase] = gap
            self.when[self.phase] = now - self.started.get(self.phase, now)
        self.ticks[self.phase] = self.ticks.get(self.phase, 0) + 1

    def summary(self) -> dict[str, dict[str, float]]:
        """Per phase: the worst gap, the 99th percentile and how many gaps exceeded the target."""
        return {
            k: {
                "worst_ms": round(max(v), 1),
                "p99_ms": round(float(np.percentile(v, 99)), 1),
                "over_target": int(sum(g > TARGET_STALL_MS for g in v)),
                "ticks": len(v),
                "worst_at_s": round(self.when.get(k, 0.0), 2),
            }
            for k, v in self.gaps.items()
        }

    def enter(self, phase: str) -> None:
        """Start a new phase (the next gap is measured from here)."""
        self._tick()
        self.phase = phase
        self.started.setdefault(phase, time.perf_counter())


def pump_until(app, condition, timeout_s: float) -> float:
    """Process events until `condition()`; returns the seconds it took."""
    t0 = time.perf_counter()
    while not condition():
        if time.perf_counter() - t0 > timeout_s:
            raise TimeoutError("the window did not finish in time")
        app.processEvents()
        time.sleep(0.002)
    return time.perf_counter() - t0


def settle(app, seconds: float) -> None:
    """Let the event loop run for a while."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        app.processEvents()
        time.sleep(0.005)


def bench_filter_stall(ct: Path, lower_hu: float) -> dict:
    """Load, threshold and filter a real hemipelvis in the window; stall per phase."""
    from acetadesk.segmentation.threshold import BONE_UPPER_HU
    from acetadesk.ui.app import make_app
    from acetadesk.ui.main_window import MainWindow

    app = make_app()
    w = MainWindow()
    w.resize(1560, 960)
    w.show()
    c = w.c
    meter = StallMeter()
    out: dict = {"ct": ct.name, "lower_hu": lower_hu}
    try:
        meter.enter("load")
        c.open_path(ct)
        out["load_s"] = pump_until(app, lambda: c.volume is not None and not c.busy, 120)
        meter.enter("threshold")
        c.edit("threshold", lower_hu=lower_hu, upper_hu=BONE_UPPER_HU)
        out["threshold_s"] = pump_until(app, lambda: not c.busy and c.labelmap.voxel_count > 0, 120)
        pump_until(app, lambda: not c.previews.busy and c.surface_preview is not None, 120)
        meter.enter("idle before the filter")  # the machine's own jitter, for comparison
        settle(app, 10.0)
        done = {"shell": False}
        c.modelsChanged.connect(lambda: done.update(shell="shell" in c.models))
        stages: list[tuple[float, str]] = []
        t0 = time.perf_counter()
        c.progress.connect(
            lambda job, stage, f: (
                stages.append((time.perf_counter() - t0, stage))
                if job == "Surface filter" and (not stages or stages[-1][1] != stage)
                else None
            )
        )
        meter.enter("filter")
        c.run_filter()
        pump_until(app, lambda: any(s == "loading the shell" for _, s in stages) or done["shell"], 3600)
        out["filter_child_s"] = time.perf_counter() - t0
        meter.enter("show result")
        pump_until(app, lambda: done["shell"], 600)
        w.view3d.plotter.render()
        app.processEvents()
        out["filter_total_s"] = time.perf_counter() - t0
        meter.enter("idle after")
        out["stages"] = [f"{t:.1f}s {s}" for t, s in stages]
        out["shell"] = (c.case.filter_report or {}).get("shell")
        out["messages"] = [m[1] for m in w.messages]
        out["event_loop"] = meter.summary()
        out["load_average"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    finally:
        meter.timer.stop()
        w._closing_ok = True
        w.close()
        w.view3d.close_plotter()
    return out


def bench_preview_latency(moves: int = 40) -> dict:
    """Slider to repainted preview on three slice views of a 512 x 512 x 400 CT."""
    from acetadesk.imaging.volume import Volume
    from acetadesk.ui.app import make_app
    from acetadesk.ui.main_window import MainWindow

    app = make_app()
    w = MainWindow()
    w.resize(1560, 960)
    w.show()
    c = w.c
    rng = np.random.default_rng(0)
    arr = rng.normal(40, 30, (400, 512, 512)).astype(np.int16)
    yy, xx = np.ogrid[0:512, 0:512]
    r2 = (xx - 256) ** 2 + (yy - 256) ** 2
    arr[:, (r2 < 120**2) & (r2 > 100**2)] = 900  # a tube of "bone" through every slice
    vol = Volume(arr, (0.8, 0.8, 1.0))
    try:
        c.volume_loaded(vol, Path("synthetic.nrrd"), None, time.time())
        pump_until(app, lambda: not c.busy, 60)
        w.go_to("segment")
        seg = w.panels["segment"]
        views = list(w.slices.values())
        app.processEvents()
        assert all(v.isVisible() and v.width() > 100 for v in views), "the slice views are not shown"
        times = []
        for n in range(moves):
            value = 150 + (n * 37) % 700
            t0 = time.perf_counter()
            seg.lower.slider.setValue(value)  # what dragging the slider does
            for v in views:
                v.grab()  # paints the view now, with the new preview (repaint() may be deferred)
            times.append((time.perf_counter() - t0) * 1000.0)
            assert all(v._overlay[0][2] == "preview" and v._overlay[0][4] == value for v in views), n
            app.processEvents()
        return {
            "shape_kji": list(arr.shape),
            "moves": moves,
            "median_ms": round(statistics.median(times), 1),
            "worst_ms": round(max(times), 1),
            "first_ms": round(times[0], 1),
            "worst_after_first_ms": round(max(times[1:]), 1),
            "per_view_median_ms": round(statistics.median(times) / len(views), 1),
        }
    finally:
        w._closing_ok = True
        w.close()
        w.view3d.close_plotter()


def main(argv: list[str] | None = None) -> int:
    """Run both figures and print them as JSON."""
    from acetadesk.base.paths import shared_data_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ct", type=Path, default=shared_data_dir() / "pelvic-fracture-001" / "001_RI.nii.gz")
    ap.add_argument("--lower-hu", type=float, default=250.0)
    ap.add_argument("--skip-filter", action="store_true", help="only the preview latency")
    args = ap.parse_args(argv)
    import tempfile

    os.environ.setdefault("ACETADESK_HOME", tempfile.mkdtemp(prefix="acetadesk-bench-"))  # own settings
    result = {"preview": bench_preview_latency()}
    print(json.dumps(result, indent=1), flush=True)
    if not args.skip_filter:
        if not args.ct.is_file():
            print(f"no CT at {args.ct}; pass --ct", file=sys.stderr)
            return 2
        result["filter"] = bench_filter_stall(args.ct, args.lower_hu)
        stall = result["filter"]["event_loop"]["filter"]["worst_ms"]
        result["filter"]["target_ms"] = TARGET_STALL_MS
        result["filter"]["meets_target"] = stall < TARGET_STALL_MS
        print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
