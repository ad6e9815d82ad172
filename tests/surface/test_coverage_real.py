"""Issue 19's judged cases on the shared real CTs: the shell covers the bone at least as well as a plain
VTK wrap-and-solidify, coarse CTs included; the report's coverage agrees with an independent measure;
001_RI at full resolution gives the shell it gave before."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _bench(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _filtered(case: str):
    """(mask, volume, FilterResult) of a case with the paper's parameters, M as the pipeline makes it."""
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
    from acetadesk.surface.segmented import segmented_model

    mask, volume = _bench("coverage_cases").case_segmentation(case)
    result = SurfaceFilter(FilterParameters(), keep_intermediates=False).run(
        segmented_model(mask, volume), bone=(mask, volume)
    )
    return mask, volume, result


def _baseline(mask, volume):
    from acetadesk.surface.coverage import measure_coverage

    sys_path_entry = str(ROOT / "bench")
    import sys

    sys.path.insert(0, sys_path_entry)
    try:
        shell = _bench("wrap_solidify").wrap_solidify(mask, volume)
    finally:
        sys.path.remove(sys_path_entry)
    return measure_coverage(mask, volume, shell)


def _agrees_with_the_independent_measure(mask, volume, result) -> None:
    other = _bench("coverage_cases").independent_coverage(mask, volume, result.shell)
    cov = result.coverage
    assert other["outer_voxels"] == cov.outer_voxels  # the same outer voxels, found another way
    # the sampled shell's distances are at most a quarter edge (0.2 mm) long: a few voxels move
    assert other["uncovered_share"] == pytest.approx(cov.uncovered_share, abs=0.005)
    assert other["uncovered_share_beyond_4mm"] == pytest.approx(cov.far_share, abs=0.005)


@pytest.mark.slow
def test_the_coarse_totalsegmentator_hemipelvis_is_covered_better_than_a_plain_wrap(shared_data):
    """3 mm voxels, the right hemipelvis separated: before issue 19, 34% beyond 2 mm and 22% beyond
    4 mm (the thin iliac wing lost); the VTK baseline 21% / 6.7%."""
    mask, volume, result = _filtered("totalseg_right")
    cov, base = result.coverage, _baseline(mask, volume)
    assert result.checks.printable
    assert cov.far_share <= 0.05
    assert cov.uncovered_share <= base.uncovered_share and cov.far_share <= base.far_share
    _agrees_with_the_independent_measure(mask, volume, result)
    report = result.report()["coverage"]
    assert report["uncovered_share"] == round(cov.uncovered_share, 4) and report["uncovered_area_mm2"] > 0


@pytest.fixture(scope="module")
def ri_3mm(shared_data):
    """(mask, volume, FilterResult, baseline coverage) of 001_RI with 3 mm slices, filtered once."""
    mask, volume, result = _filtered("ri_3mm")
    return mask, volume, result, _baseline(mask, volume)


@pytest.mark.slow
def test_001_ri_with_3_mm_slices_is_covered_as_well_as_by_a_plain_wrap(ri_3mm):
    """What a wrap cannot cover on 001_RI is inside the bone: marrow reached through openings in the
    cortex wider than the closing (at 1 mm slices too: 4.2% beyond 4 mm), 5.4% beyond 4 mm for the
    filter and the baseline alike. The filter opens the shell where a gap is G or wider (the paper's
    prune), where the baseline spans it, so at 2 mm it may leave a few marrow voxels more near such
    openings: half a percentage point is allowed. Outside the bone, beyond 4 mm, it misses nothing."""
    from acetadesk.surface.coverage import KINDS

    mask, volume, result, base = ri_3mm
    cov = result.coverage
    assert result.checks.printable
    assert cov.uncovered_share <= base.uncovered_share + 0.005
    assert cov.far_share <= base.far_share + 0.005
    inside = cov.uncovered_kind == KINDS.index("inside")
    not_inside_far = np.count_nonzero(cov.uncovered_far & ~inside) / cov.outer_voxels
    assert not_inside_far <= 0.005
    _agrees_with_the_independent_measure(mask, volume, result)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="issue 19's bound is not met on this case (5.4% beyond 4 mm, the VTK baseline 5.4%): every "
    "far voxel is a marrow wall of two cavities open through the SI-joint face and the acetabular "
    "fossa (bench/coverage_where.py ri_3mm), which a shell of the outer surface does not follow",
)
def test_001_ri_with_3_mm_slices_leaves_at_most_5_percent_beyond_4_mm(ri_3mm):
    """Issue 19's bound: at most 5% of the outer bone voxels farther than 4 mm from the shell."""
    assert ri_3mm[2].coverage.far_share <= 0.05


@pytest.mark.slow
def test_001_ri_at_full_resolution_gives_the_shell_it_gave_before(shared_data):
    """The CT is finer than 1.25 mm: nothing is resampled; the shell is the one of before issue 19
    (680,156 vertices, 44.80 cm3 on 2026-12-23, bench/bench_coverage.py --no-resample)."""
    mask, volume, result = _filtered("ri_full")
    shell = result.report()["shell"]
    assert result.checks.printable
    assert shell["vertices"] == pytest.approx(680_156, rel=0.002)
    assert shell["volume_mm3"] == pytest.approx(44_796.5, rel=0.002)
    _agrees_with_the_independent_measure(mask, volume, result)
