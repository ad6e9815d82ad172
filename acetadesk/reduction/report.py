"""The reduction as plain data: the JSON report of `acetadesk reduce` and the window's table rows."""

from __future__ import annotations

import numpy as np

from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import FragmentMotion, Reduction


def fragment_row(f: FragmentMotion) -> dict:
    """One fragment: its transform (4x4, patient LPS mm, CT position to reduced position) and sizes."""
    c = f.centre_mm
    shift = rigid.apply(f.matrix, c[None])[0] - c
    return {
        "label": f.label,
        "name": f.name,
        "transform": [[round(float(v), 6) for v in row] for row in f.matrix],
        "translation_mm": round(f.translation_mm, 2),
        "translation_xyz_mm": [round(float(v), 2) for v in shift],
        "rotation_deg": round(f.rotation_deg, 2),
        "mean_displacement_mm": round(f.mean_displacement_mm, 2),
        "residual_mm": round(f.residual_mm, 3),
        "residual_before_mm": round(f.residual_before_mm, 3),
        "volume_cm3": round(f.volume_cm3, 2),
        "inlier_fraction": round(f.inlier_fraction, 3),
        "centre_mm": [round(float(v), 1) for v in c],
    }


def reduction_report(reduction: Reduction) -> dict:
    """The fragments and the template's placement (no patient data)."""
    return {
        "fragments": [fragment_row(f) for f in reduction.fragments],
        "template": {
            "transform": [[round(float(v), 6) for v in row] for row in reduction.template_matrix],
            "mirrored": bool(np.linalg.det(reduction.template_matrix[:3, :3]) < 0),
            "symmetry_plane": reduction.plane,
        },
        "residual_definition": (
            "mean distance (mm) from the fragment's outer bone surface to the template, over its "
            "closest 75% of vertices (its fracture surfaces have no counterpart)"
        ),
        "timings_s": {k: round(v, 3) for k, v in reduction.timings_s.items()},
    }


def summary_lines(reduction: Reduction) -> list[str]:
    """One line per fragment, for the terminal."""
    return [
        f"{f.name} ({f.volume_cm3:.0f} cm3): moved {f.translation_mm:.1f} mm, turned "
        f"{f.rotation_deg:.1f} deg; residual to the template {f.residual_before_mm:.2f} -> "
        f"{f.residual_mm:.2f} mm"
        for f in reduction.fragments
    ]
