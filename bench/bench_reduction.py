"""Benchmark the virtual reduction: time, CPU and peak memory; the known-motion errors; the real case.

    .venv/bin/python bench/bench_reduction.py [--seeds 1,2,3] [--models]

1. Known motion, three fragments: 001_RI (a whole right hemipelvis, 0.86 mm) cut by two planes into
   three pieces, each moved by 2-10 mm and 2-10 degrees (seeded), registered onto the unbroken bone:
   the reduction's wall and CPU time (target <= 30 s on 2 cores), and each piece's error relative to
   the main piece (mean over its bone, mm; degrees).
2. The real other side: 001_pelvis_bone_only (whole pelvis, left side broken) with the fragments of
   001_LI_mask (labels 1 and 3): separation, symmetry plane, reduction; each fragment's residual to
   the mirror template before and after. With --models also the reduced model and the mirror
   template through the surface filter.
The machine's load (`uptime`) is printed before and after: timings on a shared machine mean little
without it.
"""

from __future__ import annotations

import argparse
import os
import resource
import threading
import time
from pathlib import Path

import numpy as np
import psutil

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "pelvic-fracture-001"
CUTS = [np.array([0.0, 0.3, 1.0]), np.array([0.0, 1.0, 0.2])]


def load() -> str:
    """The 1, 5 and 15 minute load averages and the core count."""
    a, b, c = os.getloadavg()
    return f"load {a:.1f} / {b:.1f} / {c:.1f} on {os.cpu_count()} cores"


class Peak:
    """Peak resident memory of this process while a block runs (sampled every 20 ms)."""

    def __enter__(self):
        self.proc = psutil.Process()
        self.peak = self.proc.memory_info().rss
        self.running = True
        self.thread = threading.Thread(target=self._sample, daemon=True)
        self.thread.start()
        self.c0 = resource.getrusage(resource.RUSAGE_SELF)
        self.w0 = time.perf_counter()
        return self

    def _sample(self) -> None:
        while self.running:
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(0.02)

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self.w0
        c1 = resource.getrusage(resource.RUSAGE_SELF)
        self.cpu = (c1.ru_utime - self.c0.ru_utime) + (c1.ru_stime - self.c0.ru_stime)
        self.running = False
        self.thread.join()

    def line(self) -> str:
        return f"wall {self.wall:.1f} s, CPU {self.cpu:.1f} s, peak {self.peak / 2**20:.0f} MB"


def known_motion(seeds: list[int]) -> None:
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.reduction.reduce import reduce_fragments
    from acetadesk.reduction.synthetic import broken_bone, motion_errors
    from acetadesk.segmentation.threshold import threshold_mask

    ct = read_volume_file(DATA / "001_RI.nii.gz", hu=True)
    mask = threshold_mask(ct, 250.0)
    worst = [0.0, 0.0]
    for seed in seeds:
        broken = broken_bone(mask, ct, CUTS, seed)
        with Peak() as p:
            result = reduce_fragments(broken.labels, ct, mask)
        errors = motion_errors(result.matrices(), broken)
        parts = []
        for f in result.fragments:
            mm, deg = errors[f.label]
            worst = [max(worst[0], mm), max(worst[1], deg)]
            parts.append(f"piece {f.label} ({f.volume_cm3:.0f} cm3) {mm:.2f} mm {deg:.2f} deg")
        stages = ", ".join(f"{k} {v:.1f}" for k, v in result.timings_s.items())
        print(f"  seed {seed}: {p.line()} ({stages}; {load()})")
        print("    " + "; ".join(parts))
    print(f"  worst over seeds: {worst[0]:.2f} mm, {worst[1]:.2f} deg (limit 1 mm, 1 deg)")


def real_case(models: bool) -> None:
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.reduction.pipeline import reduce_ct
    from acetadesk.tasks.reduce_task import make_models

    ct = read_volume_file(DATA / "001_pelvis_bone_only.nii.gz", hu=True)
    fragments = read_volume_file(DATA / "001_LI_mask.nii.gz").array
    with Peak() as p:
        red = reduce_ct(ct, fragments, "left")
    stages = ", ".join(f"{k} {v:.1f}" for k, v in {**red.timings_s, **red.reduction.timings_s}.items())
    print(f"  {p.line()} ({stages}; {load()})")
    print(f"  symmetry plane {red.plane.report()}, mirrored bone to bone {red.symmetry_score_mm:.2f} mm")
    for f in red.reduction.fragments:
        print(
            f"  {f.name} ({f.volume_cm3:.0f} cm3): residual {f.residual_before_mm:.2f} -> "
            f"{f.residual_mm:.2f} mm; moved {f.translation_mm:.1f} mm, {f.rotation_deg:.1f} deg"
        )
    if models:
        with Peak() as p:
            model, shell, timings = make_models(ct, red.fragments, red.other, red.reduction)
        print(f"  models: {p.line()} ({', '.join(f'{k} {v:.1f}' for k, v in timings.items())}; {load()})")
        print(f"  reduced model {model.report()}; mirror template printable {shell.checks.printable}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3", help="known-motion seeds (default 1,2,3)")
    parser.add_argument("--models", action="store_true", help="also make the reduced model and the template")
    args = parser.parse_args()
    if not DATA.is_dir():
        print(f"skipped: {DATA} is absent")
        return 0
    print(f"before: {load()}")
    print("known motion, 001_RI in three pieces, the unbroken bone as template:")
    known_motion([int(s) for s in args.seeds.split(",")])
    print("real other side, 001_pelvis_bone_only, left side broken (001_LI_mask labels 1 and 3):")
    real_case(args.models)
    print(f"after: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
