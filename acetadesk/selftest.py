"""`acetadesk --self-test`: a headless check that this installation can do the whole job.

It loads the sample case, runs the surface filter (at a 1 mm working resolution, to be quick),
slices the shell with CuraEngine, prints the versions and the engine it found, and exits 0 only when
every step worked. It is what the bundle's smoke test runs.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def _step(name: str):
    print(f"[self-test] {name} ...", flush=True)
    return time.perf_counter()


def run_self_test() -> int:
    """Run every step; print what happened; return the exit status."""
    from acetadesk.about import version_report

    print(version_report())
    try:
        from acetadesk.headless import SegmentationOptions, run_pipeline
        from acetadesk.imaging.load import load_ct
        from acetadesk.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, sample_case_dir
        from acetadesk.printing.engine import find_engine
        from acetadesk.printing.slicer import slice_model
        from acetadesk.surface.mesh import write_mesh
        from acetadesk.surface.pipeline import FilterParameters

        t = _step("sample case")
        volume = load_ct(sample_case_dir())
        print(f"  CT {volume.array.shape[::-1]} voxels, {time.perf_counter() - t:.1f} s")
        t = _step("surface filter (1 mm working resolution)")
        params = FilterParameters(resolution_mm=1.0, working_resolution_mm=1.5, shell_voxel_mm=0.5)
        outcome = run_pipeline(volume, SegmentationOptions(SAMPLE_LOWER_HU, seed_mm=SAMPLE_SEED_MM),
                               params)
        checks = outcome.result.checks
        print(f"  shell {outcome.result.shell.n_points:,} vertices, printable={checks.printable}, "
              f"{time.perf_counter() - t:.1f} s")
        if not checks.printable:
            print("[self-test] FAILED: the shell failed its checks: " + "; ".join(checks.failures()))
            return 1
        engine = find_engine()
        print(f"  slicing engine: {engine}")
        t = _step("slicing with CuraEngine (Ultimaker 2+, paper settings)")
        with tempfile.TemporaryDirectory() as tmp:
            stl = write_mesh(outcome.result.shell, Path(tmp) / "shell.stl")
            result = slice_model(stl, Path(tmp) / "shell.gcode")
            size = result.gcode_path.stat().st_size
        hours = result.print_time_s / 3600
        print(f"  print time {hours:.1f} h, filament {result.filament_mm / 1000:.1f} m, "
              f"G-code {size / 1e6:.1f} MB, {time.perf_counter() - t:.1f} s")
    except Exception as exc:  # report any failure as a line, with its type, and fail
        print(f"[self-test] FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print("[self-test] passed")
    return 0
