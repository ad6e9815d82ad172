"""The coverage in words: the result line, where the uncovered pieces are, and what to do about them.

Works on the report's `coverage` entry (`Coverage.as_dict()`), so the CLI, the report and the
window's Filter step say the same.
"""

from __future__ import annotations

import numpy as np

from acetadesk.surface.segmented import PAPER_VOXEL_MM

UNCOVERED_MM = 2.0
FAR_MM = 4.0


def coverage_line(report: dict) -> str:
    """'coverage: 98.7% of the bone's outer surface within 2 mm of the shell; uncovered 1.3% ...'."""
    share = float(report.get("uncovered_share", 0.0))
    far = float(report.get("uncovered_share_beyond_4mm", 0.0))
    area = float(report.get("uncovered_area_mm2", 0.0))
    text = (
        f"coverage: {100 * (1 - share):.1f}% of the bone's outer surface within {UNCOVERED_MM:g} mm of "
        f"the shell; uncovered {100 * share:.1f}% ({area / 100:.1f} cm2), {100 * far:.1f}% beyond "
        f"{FAR_MM:g} mm"
    )
    inside = float(report.get("uncovered_inside_share", 0.0))
    if share > 0 and inside > 0:
        text += f"; {100 * inside:.1f}% of it inside the bone, behind openings"
    return text


def coverage_advice(report: dict) -> str | None:
    """What is missing and what to do, when the coverage is poor (`report['poor']`); else None."""
    if not report.get("poor"):
        return None
    share = float(report.get("uncovered_share", 0.0))
    area = float(report.get("uncovered_area_mm2", 0.0))
    inside = float(report.get("uncovered_inside_share", 0.0))
    inside_area = float(report.get("uncovered_inside_area_mm2", 0.0))
    outside, outside_area = share - inside, area - inside_area
    regions = report.get("regions") or []
    parts = []
    voxel = max(report.get("ct_voxel_mm") or [0.0])
    coarse = voxel > PAPER_VOXEL_MM + 1e-6
    if outside > 0.005:
        largest = next((r for r in regions if r.get("side") != "inside"), None)
        where = f", most at the {largest['where']} of the model" if largest else ""
        why = (
            f"thin bone on this CT of {voxel:.1f} mm voxels (the paper asks for at most "
            f"{PAPER_VOXEL_MM:g} mm) or pieces apart from the rest"
            if coarse
            else "pieces apart from the rest or bone the filter pruned"
        )
        todo = (
            "load a thinner reconstruction of the same scan if there is one"
            if coarse
            else "keep only the piece to print (keep island), or raise G so that less is pruned"
        )
        parts.append(
            f"{100 * outside:.0f}% ({outside_area / 100:.1f} cm2) has no shell on the outside{where}: "
            f"{why}; {todo}"
        )
    if inside > 0.005:
        parts.append(
            f"{100 * inside:.0f}% ({inside_area / 100:.1f} cm2) is inside the bone, behind openings in "
            "the cortex wider than 6 mm, which a shell of the outer surface does not follow: if an opening "
            "is not a fracture (thin cortex under the threshold, a cut at a joint), close it with the "
            "brush or lower the threshold"
        )
    head = (
        f"{100 * share:.0f}% of the bone's outer surface ({area / 100:.1f} cm2) is farther than "
        f"{UNCOVERED_MM:g} mm from the shell"
    )
    tail = ". It is drawn in orange on the slices and in 3D."
    return head + ("; " + "; ".join(parts) if parts else "") + tail


def where_words(point: np.ndarray, bounds: np.ndarray) -> str:
    """Where a point lies in a model's box, in patient terms: 'top, front' (LPS: +z is up, -y the front)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    rel = (np.asarray(point) - lo) / np.maximum(hi - lo, 1e-9)
    words = ["top" if rel[2] > 2 / 3 else "bottom" if rel[2] < 1 / 3 else "middle"]
    if rel[1] < 1 / 3:
        words.append("front")
    elif rel[1] > 2 / 3:
        words.append("back")
    return ", ".join(words)
