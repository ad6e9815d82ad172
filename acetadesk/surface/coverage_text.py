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
    """'coverage: 98.7% of the bone's outer surface within 2 mm of the shell (uncovered 1.3%, ...)'."""
    share = float(report.get("uncovered_share", 0.0))
    far = float(report.get("uncovered_share_beyond_4mm", 0.0))
    area = float(report.get("uncovered_area_mm2", 0.0))
    return (
        f"coverage: {100 * (1 - share):.1f}% of the bone's outer surface within {UNCOVERED_MM:g} mm of "
        f"the shell (uncovered {100 * share:.1f}%, {area / 100:.1f} cm2; {100 * far:.1f}% beyond "
        f"{FAR_MM:g} mm)"
    )


def coverage_advice(report: dict, drawn: bool = False) -> str | None:
    """What is missing and what to do, when the coverage is poor (`report['poor']`), else None: a
    first line, then one line per kind of uncovered bone (`coverage.KINDS`) that matters.
    `drawn`: the window, which draws the uncovered bone, says where to look."""
    if not report.get("poor"):
        return None
    share = float(report.get("uncovered_share", 0.0))
    voxel = max(report.get("ct_voxel_mm") or [0.0])
    look = " (magenta on the slices and in 3D)" if drawn else ""
    lines = [f"The shell does not cover {100 * share:.0f}% of the bone's outer surface{look}:"]
    regions = report.get("regions") or []

    def part(kind: str, what: str) -> str | None:
        """'4% (30 cm2) WHAT, most at the top'."""
        kind_share = float(report.get(f"uncovered_{kind}_share", 0.0))
        if kind_share < 0.005:
            return None
        largest = next((r for r in regions if r.get("kind") == kind), None)
        where = f", most at the {largest['where']}" if largest else ""
        area = float(report.get(f"uncovered_{kind}_area_mm2", 0.0))
        return f"{100 * kind_share:.0f}% ({area / 100:.0f} cm2) {what}{where}"

    known = False
    outside = part("outside", "the filter's wrap never reached")
    if outside:
        known = True
        why = (
            f"thin bone on this CT of {voxel:.1f} mm voxels (the paper asks for at most "
            f"{PAPER_VOXEL_MM:g} mm) or pieces apart from the rest; load a thinner reconstruction of "
            "the same scan if there is one, or keep only the piece to print"
            if voxel > PAPER_VOXEL_MM + 1e-6
            else "pieces apart from the rest (the shell keeps the largest); keep only the piece to print"
        )
        lines.append(f"{outside}: {why}.")
    opened = part("opened", "where the prune opened the shell (gaps of G or more)")
    if opened:
        known = True
        lines.append(
            f"{opened}: fracture lines show this way; where it is not a fracture, raise G or fill the "
            "gap with the brush."
        )
    inside = part("inside", "inside the bone, behind openings in the cortex wider than 6 mm")
    if inside:
        known = True
        lines.append(
            f"{inside}: a shell of the outer surface does not follow them; where an opening is not a "
            "fracture (thin cortex under the threshold, a cut at a joint), close it with the brush or "
            "lower the threshold."
        )
    if not known:
        lines.append("check the segmentation there and make the shell again.")
    return "\n".join(lines)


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
