"""Benchmark the shell's coverage of the bone (issue 19) against a plain VTK wrap-and-solidify.

    .venv/bin/python bench/bench_coverage.py                  # the three cases of coverage_cases.py
    .venv/bin/python bench/bench_coverage.py ri_3mm           # one case
    .venv/bin/python bench/bench_coverage.py --no-resample    # M from the CT's own grid (before issue 19)

For each case: the share of the segmentation's outer bone voxels (after a 3 mm closing) farther than
2 mm and 4 mm from the shell, by the filter's own measure (`surface/coverage.py`, as report.json
says it) and by the independent one (`coverage_cases.independent_coverage`), for the surface filter
with the paper's defaults and for the baseline (`wrap_solidify.py`); the share inside the bone
(behind openings in the cortex); the filter's time, its coverage stage, CPU, and the load average.
Each case runs in its own process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))


def run_case(case: str, resample: bool) -> dict:
    """Filter one case and its baseline in this process; their coverage by both measures."""
    from coverage_cases import case_segmentation, independent_coverage
    from wrap_solidify import wrap_solidify

    from acetadesk.surface.coverage import measure_coverage
    from acetadesk.surface.mesh import extract_surface
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
    from acetadesk.surface.segmented import segmented_model

    mask, volume = case_segmentation(case)
    t0, c0 = time.perf_counter(), time.process_time()
    m = segmented_model(mask, volume) if resample else extract_surface(mask, volume)
    model_s = time.perf_counter() - t0
    result = SurfaceFilter(FilterParameters(), keep_intermediates=False).run(m, bone=(mask, volume))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    cov = result.coverage.as_dict()
    t1 = time.perf_counter()
    baseline = wrap_solidify(mask, volume)
    baseline_s = time.perf_counter() - t1
    base = measure_coverage(mask, volume, baseline).as_dict()
    return {
        "case": case,
        "resample": resample,
        "ct_spacing_mm": [round(s, 3) for s in volume.spacing],
        "ours": {k: v for k, v in cov.items() if k.endswith(("_share", "_4mm"))},
        "ours_independent": independent_coverage(mask, volume, result.shell),
        "baseline": {k: base[k] for k in ("uncovered_share", "uncovered_share_beyond_4mm")},
        "baseline_independent": independent_coverage(mask, volume, baseline),
        "printable": bool(result.checks.printable),
        "shell_vertices": int(result.shell.n_points),
        "shell_volume_mm3": round(float(result.report()["shell"]["volume_mm3"]), 1),
        "segmented_model_s": round(model_s, 2),
        "filter_s": round(sum(result.timings_s.values()), 2),
        "coverage_s": round(result.timings_s.get("coverage", 0.0), 2),
        "coverage_cpu_s": round(result.cpu_s.get("coverage", 0.0), 2),
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "baseline_s": round(baseline_s, 1),
        "load_avg": [round(v, 1) for v in os.getloadavg()],
    }


def _pct(d: dict) -> str:
    return f"{100 * d['uncovered_share']:5.1f}% / {100 * d['uncovered_share_beyond_4mm']:4.1f}%"


def main(argv: list[str]) -> int:
    if len(argv) > 2 and argv[1] == "--one":
        print(json.dumps(run_case(argv[2], argv[3] == "1")))
        return 0
    from coverage_cases import CASES, RI, TOTALSEG

    resample = "--no-resample" not in argv
    cases = [a for a in argv[1:] if not a.startswith("--")] or list(CASES)
    if not (RI.is_file() and TOTALSEG.is_file()):
        print(f"skipped: {RI.parent.parent} absent")
        return 0
    print(f"M {'resampled to at most 1.25 mm (issue 19)' if resample else 'on the CT grid (before)'}")
    print("case            uncovered >2 mm / >4 mm: ours (independent)      baseline VTK (independent)")
    for case in cases:
        proc = subprocess.run(
            [sys.executable, __file__, "--one", case, "1" if resample else "0"],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            print(f"{case}: FAILED\n{proc.stderr[-2000:]}")
            continue
        m = json.loads(proc.stdout.strip().splitlines()[-1])
        print(
            f"{case:15s} {_pct(m['ours'])} ({_pct(m['ours_independent'])})   "
            f"{_pct(m['baseline'])} ({_pct(m['baseline_independent'])})"
        )
        kinds = ", ".join(
            f"{k} {100 * m['ours'].get(f'uncovered_{k}_share', 0.0):.1f}%"
            for k in ("inside", "opened", "outside")
        )
        print(
            f"   ours uncovered by kind: {kinds}; CT {m['ct_spacing_mm']} mm; "
            f"shell {m['shell_vertices']:,} vertices, {m['shell_volume_mm3'] / 1000:.2f} cm3, "
            f"printable={m['printable']}"
        )
        print(
            f"   M {m['segmented_model_s']:.1f} s, filter {m['filter_s']:.1f} s "
            f"(coverage {m['coverage_s']:.2f} s, CPU {m['coverage_cpu_s']:.2f} s), "
            f"whole {m['wall_s']:.1f} s wall / {m['cpu_s']:.1f} s CPU; "
            f"baseline {m['baseline_s']:.1f} s; load average {m['load_avg']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
