"""Benchmark the fragment split on the real 0.86 mm hemipelvis 001_LI: time, CPU, peak memory, IoU.

    .venv/bin/python bench/bench_fragments.py [--clearance]

Target on a 2-core machine: <= 10 s, <= 2 GB (issue 20). Prints the analysis (envelope, distance,
regions, graph), the split from the deepest-point seeds, the proposal, their IoU against the
truth (bone >= 250 HU), peak memory and the load average. `--clearance` also slices two boxes at
gaps of 0.02-0.4 mm with CuraEngine (UM2+ paper profile) and prints the islands per layer.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "pelvic-fracture-001"


def _iou(labels, truth, bone, tl) -> list[float]:
    return [
        round(
            float(
                ((labels == k) & (truth == t) & bone).sum() / (((labels == k) | (truth == t)) & bone).sum()
            ),
            4,
        )
        for k, t in enumerate(tl, start=1)
    ]


def split_bench() -> None:
    import SimpleITK as sitk
    from scipy import ndimage

    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.fragments import FragmentSplitter

    vol = load_ct(DATA / "001_LI.nii.gz")
    truth = sitk.GetArrayFromImage(sitk.ReadImage(str(DATA / "001_LI_mask.nii.gz")))
    spacing = vol.spacing[::-1]
    seeds = []
    for t in (1, 3):
        depth = ndimage.distance_transform_edt(truth == t, sampling=spacing)
        kji = np.unravel_index(int(depth.argmax()), depth.shape)
        seeds.append(tuple(vol.index_to_physical(np.array(kji[::-1], float))))
    # before the memory is sampled: the user drags the first seed elsewhere in its fragment
    # (>= 2 mm inside, 10 mm or more away)
    depth = ndimage.distance_transform_edt(truth == 1, sampling=spacing)
    inner = np.argwhere(depth >= 2.0)
    pts = vol.index_to_physical(inner[:, ::-1].astype(float))
    far = pts[np.linalg.norm(pts - np.asarray(seeds[0]), axis=1) >= 10.0]
    moved = [tuple(far[np.random.default_rng(20).integers(len(far))]), seeds[1]]
    del depth, inner, pts, far
    print(f"CT {vol.array.shape[::-1]} voxels at {tuple(round(s, 3) for s in vol.spacing)} mm (001_LI)")
    proc = psutil.Process()
    base = proc.memory_info().rss
    peak = [base]
    running = [True]

    def sample() -> None:
        while running[0]:
            peak[0] = max(peak[0], proc.memory_info().rss)
            time.sleep(0.02)

    threading.Thread(target=sample, daemon=True).start()
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    w0 = time.perf_counter()
    bone = vol.array >= 250
    splitter = FragmentSplitter(vol, bone, seeds_mm=seeds)
    result = splitter.split(seeds)
    wall = time.perf_counter() - w0
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    stages = ", ".join(f"{k} {v:.2f}" for k, v in result.timings_s.items())
    print(f"threshold + analysis + split: wall {wall:.1f} s, CPU {cpu:.1f} s ({stages})")
    ious = _iou(result.labels, truth, bone, (1, 3))
    print(f"  {splitter.graph.n_regions} regions; {result.summary()}; IoU {ious}")
    w0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    again = splitter.split(seeds[::-1])
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    ious = _iou(again.labels, truth, bone, (3, 1))
    print(f"re-split, seeds swapped: wall {time.perf_counter() - w0:.2f} s, CPU {cpu:.2f} s; IoU {ious}")
    w0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    again = splitter.split(moved)
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    ious = _iou(again.labels, truth, bone, (1, 3))
    print(f"re-split, one seed moved: wall {time.perf_counter() - w0:.2f} s, CPU {cpu:.2f} s; IoU {ious}")
    w0 = time.perf_counter()
    proposal = splitter.propose()
    print(f"proposal: {time.perf_counter() - w0:.2f} s; {proposal.summary()}")
    if proposal.count >= 2:
        print(f"  IoU of proposed 1, 2 with truth 1, 3: {_iou(proposal.labels, truth, bone, (1, 3))}")
    running[0] = False
    print(f"peak memory: {peak[0] / 2**20:.0f} MB (process; {base / 2**20:.0f} MB before: CT, truth, libs)")


def clearance_bench() -> None:
    import trimesh

    from acetadesk.printing.slicing.gcode_islands import layer_islands
    from acetadesk.printing.slicing.slicer import slice_model

    with tempfile.TemporaryDirectory() as tmp:
        for gap in (0.02, 0.05, 0.1, 0.2, 0.4):
            a = trimesh.creation.box((20, 20, 6))
            b = a.copy()
            a.apply_translation((-10 - gap / 2, 0, 3))
            b.apply_translation((10 + gap / 2, 0, 3))
            stl = Path(tmp) / f"pair_{gap}.stl"
            trimesh.util.concatenate([a, b]).export(stl)
            slice_model(str(stl), Path(tmp) / f"pair_{gap}.gcode")
            islands = layer_islands(Path(tmp) / f"pair_{gap}.gcode")
            per_layer = sorted(set(islands.values()))
            print(f"boxes {gap} mm apart: islands per layer {per_layer}, {len(islands)} layers")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clearance", action="store_true", help="also measure the slicer's fusing gap")
    args = parser.parse_args(argv)
    if not (DATA / "001_LI.nii.gz").is_file():
        print(f"skipped: {DATA} is absent")
        return 0
    split_bench()
    if args.clearance:
        clearance_bench()
    load = ", ".join(f"{v:.1f}" for v in psutil.getloadavg())
    print(f"load average now: {load} on {psutil.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
