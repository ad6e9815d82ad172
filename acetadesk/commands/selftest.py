"""`acetadesk --self-test`: a headless check that this installation can do the whole job.

It loads the sample case, runs the surface filter (at a 1 mm working resolution, to be quick),
slices the shell with CuraEngine, prints the versions and the engine it found, and exits 0 only when
every step worked. It is what the bundle's smoke test runs.

``ACETADESK_SELF_TEST=quick`` runs the same steps (DICOM load, segmentation, every filter stage and
check, CuraEngine with the paper's settings) on a 50 mm cube of the sample case around the cup floor
instead of the whole hemipelvis: about a minute instead of a few, for CI.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def _step(name: str):
    print(f"[self-test] {name} ...", flush=True)
    return time.perf_counter()


QUICK_ENV = "ACETADESK_SELF_TEST"
"""Set to ``quick`` for the self-test on the cup region of the sample case only."""

QUICK_HALF_SIZE_MM = 25.0


def quick_region() -> tuple[tuple[float, float, float, float, float, float], tuple[float, float, float]]:
    """Crop box and seed of the quick self-test: a 50 mm cube around the cup floor, seeded in its cortex."""
    from acetadesk.sample.phantom import PhantomGeometry

    g = PhantomGeometry()
    centre = g.cup_centre - 10.0 * g.cup_axis
    lo = [float(c) - QUICK_HALF_SIZE_MM for c in centre]
    hi = [float(c) + QUICK_HALF_SIZE_MM for c in centre]
    box = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
    seed = g.cup_centre - (g.cup_radius + 1.5) * g.cup_axis
    return box, (float(seed[0]), float(seed[1]), float(seed[2]))


def run_self_test(quick: bool | None = None) -> int:
    """Run every step; print what happened; return the exit status."""
    import os

    from acetadesk.tasks.about import version_report

    if quick is None:
        quick = os.environ.get(QUICK_ENV, "").strip().lower() == "quick"
    print(version_report())
    if quick:
        print(
            f"[self-test] quick mode ({QUICK_ENV}=quick): a {2 * QUICK_HALF_SIZE_MM:g} mm cube of the "
            "sample case around the cup floor",
            flush=True,
        )
    try:
        from acetadesk.imaging.load import load_ct
        from acetadesk.printing.slicing.cura_resources import ensure_cura_resources
        from acetadesk.printing.slicing.engine import find_engine
        from acetadesk.printing.slicing.slicer import slice_model
        from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, sample_case_dir
        from acetadesk.surface.mesh import write_mesh
        from acetadesk.surface.pipeline import FilterParameters
        from acetadesk.tasks.headless import SegmentationOptions, run_pipeline

        t = _step("sample case")
        volume = load_ct(sample_case_dir())
        print(f"  CT {volume.array.shape[::-1]} voxels, {time.perf_counter() - t:.1f} s")
        t = _step("surface filter (1 mm working resolution)")
        params = FilterParameters(resolution_mm=1.0, working_resolution_mm=1.5, shell_voxel_mm=0.5)
        crop, seed = quick_region() if quick else (None, SAMPLE_SEED_MM)
        outcome = run_pipeline(
            volume, SegmentationOptions(SAMPLE_LOWER_HU, seed_mm=seed, crop_mm=crop), params
        )
        checks = outcome.result.checks
        if checks is None:  # run_pipeline always checks the shell; say so if that ever changes
            print("[self-test] FAILED: the surface filter returned no shell checks")
            return 1
        print(
            f"  shell {outcome.result.shell.n_points:,} vertices, printable={checks.printable}, "
            f"{time.perf_counter() - t:.1f} s"
        )
        if not checks.printable:
            print("[self-test] FAILED: the shell failed its checks: " + "; ".join(checks.failures()))
            return 1
        engine = find_engine()
        print(f"  slicing engine: {engine}")
        print(f"  Cura definitions: {ensure_cura_resources(lambda text: print(f'  {text}', flush=True))}")
        t = _step("slicing with CuraEngine (Ultimaker 2+, paper settings)")
        with tempfile.TemporaryDirectory() as tmp:
            stl = write_mesh(outcome.result.shell, Path(tmp) / "shell.stl")
            gcode = Path(tmp) / "shell.gcode"
            result = slice_model(stl, gcode)
            size = gcode.stat().st_size
        hours = result.print_time_s / 3600
        print(
            f"  print time {hours:.1f} h, filament {result.filament_mm / 1000:.1f} m, "
            f"G-code {size / 1e6:.1f} MB, {time.perf_counter() - t:.1f} s"
        )
    except Exception as exc:  # report any failure as a line, with its type, and fail
        print(f"[self-test] FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print("[self-test] passed")
    return 0
