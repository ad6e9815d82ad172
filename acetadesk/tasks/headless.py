"""The whole pipeline without a window: CT in, segmentation and printable shell out.

Used by `acetadesk filter`, `acetadesk demo`, the self-test and the benchmarks.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyvista as pv

from acetadesk import __version__
from acetadesk.base.errors import SegmentationError
from acetadesk.base.files_atomic import atomic_write
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation import crop, islands
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.segmentation.threshold import BONE_LOWER_HU, nothing_above_message, threshold_mask
from acetadesk.surface.mesh import mesh_stats
from acetadesk.surface.mesh_files import write_model
from acetadesk.surface.pipeline import FilterParameters, FilterResult, SurfaceFilter, peak_memory_mb
from acetadesk.surface.segmented import segmented_model


@dataclass
class SegmentationOptions:
    """How the bone is separated from the CT before filtering."""

    lower_hu: float = BONE_LOWER_HU
    upper_hu: float | None = None
    seed_mm: tuple[float, float, float] | None = None
    crop_mm: tuple[float, float, float, float, float, float] | None = None
    min_island_mm3: float = 500.0
    mask: Volume | None = None
    mask_label: int | None = None
    side: str | None = None
    """Keep this hemipelvis ('left' or 'right'): femur, sacrum and the other side separated away."""


@dataclass
class PipelineOutcome:
    """Everything the headless pipeline produced."""

    labelmap: LabelMap
    segmented: pv.PolyData
    result: FilterResult
    timings_s: dict[str, float] = field(default_factory=dict)
    separation: Any = None
    """The `SeparationResult` when a side was separated (`SegmentationOptions.side`), else None."""


def _missing_label_message(labels: np.ndarray, wanted: int) -> str:
    """'label 99 is not in the mask (labels present: 1, 2, 3)'."""
    present: list[float] = [int(v) for v in np.unique(labels) if v > 0] if labels.dtype.kind in "iub" else []
    if not present and labels.dtype.kind == "f":
        present = [float(v) for v in np.unique(labels) if v > 0][:20]
    shown = ", ".join(f"{v:g}" for v in present[:20]) + (", ..." if len(present) > 20 else "")
    return (
        f"label {wanted} is not in the mask (labels present: {shown or 'none, every voxel is 0'}); "
        "give one of those with --label"
    )


def segment(volume: Volume, options: SegmentationOptions, task: Task | None = None) -> tuple[LabelMap, Any]:
    """Threshold (or take a label volume), crop, separate a side, then keep the seed's piece or all
    large pieces; returns the label map and the `SeparationResult` (None when no side was asked)."""
    task = task or Task()
    labelmap = LabelMap(volume)
    task.report("segment", 0.0)
    if options.mask is not None:
        if options.mask.array.shape != volume.array.shape:
            raise SegmentationError(
                f"the mask grid {options.mask.array.shape} differs from the CT {volume.array.shape}; "
                "resample the mask onto the CT first"
            )
        arr = options.mask.array
        mask = arr == options.mask_label if options.mask_label is not None else arr > 0
        if options.mask_label is not None and not mask.any():
            raise SegmentationError(_missing_label_message(arr, options.mask_label))
        if options.mask_label is None and not mask.any():
            raise SegmentationError("the mask holds no labelled voxel (every value is 0); check the file")
        labelmap.set_mask(mask, "Mask" + (f" label {options.mask_label}" if options.mask_label else ""))
    else:
        labelmap.set_mask(threshold_mask(volume, options.lower_hu, options.upper_hu), "Threshold")
    if labelmap.voxel_count == 0:
        raise SegmentationError(nothing_above_message(volume, options.lower_hu))
    task.report("segment", 0.3)
    if options.crop_mm is not None:
        crop.crop_to_box(labelmap, options.crop_mm)
    task.report("segment", 0.5)
    separation = None
    if options.side is not None and options.seed_mm is None and options.mask is None:
        from acetadesk.segmentation.separate import apply_separation, separate_hemipelvis

        separation = separate_hemipelvis(volume, labelmap.mask, options.side, task=task)
        apply_separation(labelmap, separation)
    if options.seed_mm is not None:  # one piece is kept: no small islands are left to remove
        islands.keep_island_at(labelmap, np.asarray(options.seed_mm, dtype=float))
    elif options.min_island_mm3 > 0:
        islands.remove_small_islands(labelmap, options.min_island_mm3)
    task.report("segment", 1.0)
    return labelmap, separation


def run_pipeline(
    volume: Volume,
    options: SegmentationOptions,
    parameters: FilterParameters,
    task: Task | None = None,
    max_seconds: float | None = None,
) -> PipelineOutcome:
    """Segment, extract the segmented model M, run the surface filter (refused when its estimate is
    over `max_seconds`, or when it cannot fit the memory free now)."""
    task = task or Task()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    labelmap, separation = segment(volume, options, task)
    timings["segmentation"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    segmented = segmented_model(labelmap.mask, volume)  # resampled first when the CT is coarse
    timings["mesh_extraction"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the filter checks its cost (memory free now, `max_seconds`) before its first stage
    result = SurfaceFilter(parameters, max_seconds=max_seconds).run(
        segmented, task, bone=(labelmap.mask, volume)
    )
    timings["filter"] = time.perf_counter() - t0
    return PipelineOutcome(labelmap, segmented, result, timings, separation)


def write_outputs(
    outcome: PipelineOutcome,
    shell_path: Path,
    segmented_path: Path | None,
    report_path: Path | None,
    source: dict,
    intermediates_dir: Path | None = None,
) -> dict:
    """Write the shell, the segmented model, the JSON report and optionally the intermediate surfaces.

    Each file is written atomically: a previous file at a target stays whole until its new one is.
    """
    write_model(outcome.result.shell, shell_path)
    if segmented_path is not None:
        write_model(outcome.segmented, segmented_path)
    if intermediates_dir is not None:
        intermediates_dir.mkdir(parents=True, exist_ok=True)
        for name, mesh in outcome.result.intermediates.items():
            write_model(mesh, intermediates_dir / f"{name}.vtp")
        write_model(outcome.result.surface, intermediates_dir / "surface.vtp")
    report = {
        "acetadesk_version": __version__,
        "source": source,
        "segmentation": {
            "separation": outcome.separation.report() if outcome.separation is not None else None,
            "voxels": outcome.labelmap.voxel_count,
            "volume_mm3": round(outcome.labelmap.volume_mm3, 1),
            "edits": outcome.labelmap.history(),
        },
        "segmented_model": mesh_stats(outcome.segmented),
        "timings_s": {k: round(v, 3) for k, v in outcome.timings_s.items()},
        "filter": outcome.result.report(),
        # the segmentation's outer bone surface the shell does not cover (also under "filter")
        "coverage": outcome.result.coverage.as_dict() if outcome.result.coverage else None,
        "outputs": {"shell": str(shell_path), "segmented": str(segmented_path) if segmented_path else None},
        "peak_memory_mb": round(peak_memory_mb(), 1),
    }
    if report_path is not None:
        atomic_write(report_path, json.dumps(report, indent=2))
    return report
