"""Benchmark the surface filter: time of every stage and peak memory.

    .venv/bin/python bench/bench_filter.py            # real hemipelvis + phantom + 512x512x600 CT
    .venv/bin/python bench/bench_filter.py real       # only one case (real | phantom | big)

Targets (issue 13, 2-core machine): the filter on 001_RI within 10 s on a quiet machine; peak memory
within 2 GB for a 512 x 512 x 600 CT. Each case runs in its own process so that peaks do not mix.
Every stage is timed in wall time and in CPU time (user + sys of all the process's threads), with
the load average: on a shared machine the wall time says more about the neighbours than the code.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REAL = HERE.parent.parent / "shared" / "data" / "pelvic-fracture-001" / "001_RI.nii.gz"
BIG = HERE.parent / "out" / "bench" / "phantom_512x512x600.nii.gz"


def make_big() -> None:
    """The phantom on a 512 x 512 x 600 grid (0.5 mm, 256 x 256 x 300 mm), as a NIfTI file."""
    from acetadesk.imaging.files import write_volume_file
    from acetadesk.sample.phantom import PhantomSpec, make_phantom

    spec = PhantomSpec(
        spacing=(0.5, 0.5, 0.5), x_range=(-200.0, 56.0), y_range=(-128.0, 128.0), z_range=(-150.0, 150.0)
    )
    BIG.parent.mkdir(parents=True, exist_ok=True)
    write_volume_file(make_phantom(spec), BIG)


class StagePeaks:
    """Samples the resident memory every 20 ms and keeps the peak of each stage."""

    def __init__(self) -> None:
        import threading

        import psutil

        self.stage = "segment"
        self.peaks: dict[str, float] = {}
        self._proc = psutil.Process()
        self._run = True
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        while self._run:
            rss = self._proc.memory_info().rss / 2**20
            self.peaks[self.stage] = round(max(self.peaks.get(self.stage, 0.0), rss))
            time.sleep(0.02)

    def progress(self, stage: str, fraction: float) -> None:
        self.stage = stage

    def stop(self) -> None:
        self._run = False
        self._thread.join()


def run_case(case: str) -> dict:
    """Run one case in this process and return its measurements."""
    import numpy as np

    from acetadesk.base.progress import Task
    from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, make_phantom
    from acetadesk.surface.pipeline import FilterParameters, peak_memory_mb
    from acetadesk.tasks.headless import SegmentationOptions, run_pipeline

    t0 = time.perf_counter()
    if case == "real":
        from acetadesk.imaging.files import read_volume_file

        volume = read_volume_file(REAL)
        options = SegmentationOptions(lower_hu=250.0)
    elif case == "phantom":
        volume = make_phantom()
        options = SegmentationOptions(lower_hu=SAMPLE_LOWER_HU, seed_mm=SAMPLE_SEED_MM)
    elif case == "big":
        from acetadesk.imaging.files import read_volume_file

        volume = read_volume_file(BIG)  # written beforehand by another process (see main)
        options = SegmentationOptions(lower_hu=SAMPLE_LOWER_HU, seed_mm=SAMPLE_SEED_MM)
    else:
        raise SystemExit(f"unknown case {case!r}")
    load_s = time.perf_counter() - t0
    memory_after_load = peak_memory_mb()
    sampler = StagePeaks()
    outcome = run_pipeline(volume, options, FilterParameters(), Task(sampler.progress))
    sampler.stop()
    r = outcome.result
    return {
        "case": case,
        "ct_shape_ijk": list(volume.array.shape[::-1]),
        "ct_spacing_mm": list(volume.spacing),
        "load_or_generate_s": round(load_s, 2),
        "segmentation_s": round(outcome.timings_s["segmentation"], 2),
        "mesh_extraction_s": round(outcome.timings_s["mesh_extraction"], 2),
        "filter_stages_s": {k: round(v, 2) for k, v in r.timings_s.items()},
        "filter_total_s": round(sum(r.timings_s.values()), 2),
        "filter_cpu_s": {k: round(v, 2) for k, v in r.cpu_s.items()},
        "filter_total_cpu_s": round(sum(r.cpu_s.values()), 2),
        "load_avg": [round(v, 1) for v in os.getloadavg()],
        "segmented_vertices": int(outcome.segmented.n_points),
        "shell_vertices": int(r.shell.n_points),
        "printable": bool(r.checks.printable),
        "peak_memory_after_load_mb": round(memory_after_load, 0),
        "peak_memory_mb": round(peak_memory_mb(), 0),
        "peak_rss_by_stage_mb": sampler.peaks,
        "voxels": int(np.prod(volume.array.shape)),
    }


def main(argv: list[str]) -> int:
    if len(argv) > 1 and argv[1] == "--one":
        print(json.dumps(run_case(argv[2])))
        return 0
    if len(argv) > 1 and argv[1] == "--make-big":
        make_big()
        return 0
    cases = argv[1:] or ["real", "phantom", "big"]
    for case in cases:
        if case == "real" and not REAL.is_file():
            print(f"{case}: skipped ({REAL} absent)")
            continue
        if case == "big" and not BIG.is_file():
            subprocess.run([sys.executable, __file__, "--make-big"], check=True)
        proc = subprocess.run([sys.executable, __file__, "--one", case], capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"{case}: FAILED\n{proc.stderr[-2000:]}")
            continue
        m = json.loads(proc.stdout.strip().splitlines()[-1])
        stages = ", ".join(f"{k} {v:.1f}" for k, v in m["filter_stages_s"].items())
        print(
            f"{case}: CT {m['ct_shape_ijk']} at {m['ct_spacing_mm']} mm; "
            f"filter {m['filter_total_s']:.1f} s ({stages}); "
            f"segmentation {m['segmentation_s']:.1f} s, mesh {m['mesh_extraction_s']:.1f} s; "
            f"shell {m['shell_vertices']:,} vertices, printable={m['printable']}; "
            f"peak memory {m['peak_memory_mb']:.0f} MB (after loading the CT: "
            f"{m['peak_memory_after_load_mb']:.0f} MB)"
        )
        cpu = ", ".join(f"{k} {v:.1f}" for k, v in m["filter_cpu_s"].items())
        print(f"   filter CPU {m['filter_total_cpu_s']:.1f} s ({cpu}); load average {m['load_avg']}")
        print(
            "   peak resident memory by stage (MB): "
            + ", ".join(f"{k} {v:.0f}" for k, v in m["peak_rss_by_stage_mb"].items())
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
