"""Benchmark the hemipelvis separation: wall time, CPU time and peak memory on a 512 x 512 x 300 CT.

    .venv/bin/python bench/bench_separate.py [--turn DEG]

`--turn DEG` turns the patient by DEG degrees about the long axis first (resampled on the same
grid, SimpleITK linear), so that the separation works in the pelvis's own, turned frame.

The CT is the real fractured pelvis of ../shared/data (512 x 512 x 274 at 0.86 x 0.86 x 1 mm)
padded with air to 300 slices. Target on a 2-core machine: <= 10 s, <= 2 GB. Wall time depends
on how loaded the machine is; CPU time (user + system of this process) is printed too.
"""

from __future__ import annotations

import resource
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil

HERE = Path(__file__).resolve().parent
CT = HERE.parent.parent / "shared" / "data" / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"


def _turned(vol, deg: float):
    import SimpleITK as sitk

    from acetadesk.imaging.volume import Volume

    img = vol.to_sitk()
    a = np.radians(deg)
    t = sitk.AffineTransform(3)
    t.SetMatrix([np.cos(a), np.sin(a), 0.0, -np.sin(a), np.cos(a), 0.0, 0.0, 0.0, 1.0])
    centre = img.TransformContinuousIndexToPhysicalPoint([(n - 1) / 2.0 for n in img.GetSize()])
    t.SetCenter(centre)
    return Volume.from_sitk(sitk.Resample(img, img, t, sitk.sitkLinear, -1000.0, img.GetPixelID()))


def main() -> int:
    import argparse

    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.volume import Volume
    from acetadesk.segmentation.separate import separate_hemipelvis
    from acetadesk.segmentation.threshold import threshold_mask

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turn", type=float, default=0.0, help="turn the patient about z first (degrees)")
    args = parser.parse_args()
    if not CT.is_file():
        print(f"skipped: {CT} is absent")
        return 0
    vol = read_volume_file(CT, hu=True)
    pad = 300 - vol.array.shape[0]
    arr = np.pad(vol.array, ((0, max(pad, 0)), (0, 0), (0, 0)), constant_values=-1000)
    vol = Volume(arr, spacing=vol.spacing, origin=vol.origin, direction=vol.direction)
    if args.turn:
        vol = _turned(vol, args.turn)
        print(f"patient turned by {args.turn:g} degrees about the long axis")
    print(f"CT {arr.shape[::-1]} voxels at {tuple(round(s, 3) for s in vol.spacing)} mm")
    proc = psutil.Process()
    base = proc.memory_info().rss
    peak = [base]
    running = [True]

    def sample() -> None:
        while running[0]:
            peak[0] = max(peak[0], proc.memory_info().rss)
            time.sleep(0.02)

    threading.Thread(target=sample, daemon=True).start()
    for side in ("left", "right"):
        c0 = resource.getrusage(resource.RUSAGE_SELF)
        w0 = time.perf_counter()
        mask = threshold_mask(vol, 250.0)
        result = separate_hemipelvis(vol, mask, side)
        wall = time.perf_counter() - w0
        c1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
        stages = ", ".join(f"{k} {v:.2f}" for k, v in result.timings_s.items() if k != "total")
        print(f"{side}: wall {wall:.1f} s, CPU {cpu:.1f} s ({stages}); {result.summary()}")
    running[0] = False
    print(
        f"peak memory: {peak[0] / 2**20:.0f} MB "
        f"(process, of which {base / 2**20:.0f} MB before: CT and libraries)"
    )
    print(
        f"load average now: {', '.join(f'{v:.1f}' for v in psutil.getloadavg())} "
        f"on {psutil.cpu_count()} cores"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
