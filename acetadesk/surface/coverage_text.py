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
    first line, then one line per kind of uncovered bone (outside the shell, inside the bone).
    `drawn`: the window, which draws the uncovered bone, says where to look."""
    if not report.get("poor"):
        return None
    share = float(report.get("uncovered_share", 0.0))
    inside = float(report.get("uncovered_inside_share", 0.0))
    inside_area = float(report.get("uncovered_inside_area_mm2", 0.0))
    outside = share - inside
    outside_area = float(report.get("uncovered_area_mm2", 0.0)) - inside_area
    voxel = max(report.get("ct_voxel_mm") or [0.0])
    look = " (magenta on the slices and in 3D)" if drawn else ""
    lines = [f"The shell does not cover {100 * share:.0f}% of the bone's outer surface{look}:"]
    if outside >= 0.005:
        largest = next((r for r in report.get("regions") or [] if r.get("side") != "inside"), None)
        where = f", most at the {largest['where']}" if largest else ""
        if voxel > PAPER_VOXEL_MM + 1e-6:
            why = (
                f"thin bone on this CT of {voxel:.1f} mm voxels (the paper asks for at most "
                f"{PAPER_VOXEL_MM:g} mm), or pieces apart from the rest; load a thinner reconstruction "
                "of the same scan if there is one"
            )
        else:
            why = "pieces apart from the rest, or bone pruned away; keep only the piece to print, or raise G"
        lines.append(f"{100 * outside:.0f}% ({outside_area / 100:.0f} cm2) outside the shell{where}: {why}.")
    if inside >= 0.005:
        lines.append(
            f"{100 * inside:.0f}% ({inside_area / 100:.0f} cm2) inside the bone, behind openings in the "
            "cortex wider than 6 mm, which a shell of the outer surface does not follow; where an "
            "opening is not a fracture (thin cortex under the threshold, a cut at a joint), close it "
            "with the brush or lower the threshold."
        )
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
