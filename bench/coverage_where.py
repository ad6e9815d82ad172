"""Where the shell leaves the bone uncovered, and why: the cavities behind openings (issue 19).

    .venv/bin/python bench/coverage_where.py ri_3mm                  # a case of coverage_cases.py
    .venv/bin/python bench/coverage_where.py ri_3mm --png where.png  # and a picture (pyvista, off-screen)

Filters the case with the paper's defaults, then splits the outside of the segmentation (after the
coverage's 3 mm closing) into what lies beyond the filter's closed wrap and the *cavities*: pieces of
that outside inside the wrap (marrow reached through an opening in the cortex wider than the
closing). For each cavity: its volume, depth below the wrap, and its *mouth* (its voxels within
`MOUTH_MM` of the wrap: where it opens). Each outer voxel farther than 4 mm from the shell is
counted against the outside its faces touch: a cavity (a marrow wall) or the outside beyond the
wrap (bone the wrap did not reach). Prints one line per cavity holding such voxels, largest first.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

MOUTH_MM = 0.6
"""A cavity's voxels this close to the closed wrap are its mouth."""
STEPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


def cavities(mask: np.ndarray, volume, wrap):
    """(labels of the cavities on the coverage's crop, its first voxel [k, j, i], voxel centres (LPS
    mm) of the crop's outside, their label) - label 0: the outside beyond the wrap."""
    import cc3d

    from acetadesk.surface.coverage import outer_voxels
    from acetadesk.surface.mesh import points_inside

    spacing_kji = np.asarray(volume.spacing, dtype=float)[::-1]
    _, outside, lo = outer_voxels(mask, spacing_kji)
    kji = np.argwhere(outside)
    centres = volume.index_to_physical((kji + lo)[:, ::-1].astype(float))
    b = np.asarray(wrap.bounds).reshape(3, 2)
    near = np.all((centres >= b[:, 0]) & (centres <= b[:, 1]), axis=1)
    inside = np.zeros(len(centres), dtype=bool)
    inside[near] = points_inside(wrap, centres[near])
    grid = np.zeros(outside.shape, dtype=bool)
    k = kji[inside]
    grid[k[:, 0], k[:, 1], k[:, 2]] = True
    labels = cc3d.connected_components(grid, connectivity=6)
    return labels, lo, centres[inside], labels[k[:, 0], k[:, 1], k[:, 2]]


def where_uncovered(case: str) -> dict:
    """The case's coverage, its cavities and which of them the far-uncovered voxels face."""
    from coverage_cases import case_segmentation

    from acetadesk.surface.coverage import FAR_MM
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
    from acetadesk.surface.queries import SurfaceDistance
    from acetadesk.surface.segmented import segmented_model

    mask, volume = case_segmentation(case)
    t0 = time.perf_counter()
    result = SurfaceFilter(FilterParameters(), keep_intermediates=True).run(
        segmented_model(mask, volume), bone=(mask, volume)
    )
    filter_s = time.perf_counter() - t0
    cov, wrap = result.coverage, result.intermediates["wrapped"]
    assert cov is not None
    labels, lo, cav_mm, cav_label = cavities(mask, volume, wrap)
    depth = SurfaceDistance(wrap).distance(cav_mm)
    voxel_mm3 = float(np.prod(volume.spacing))
    # each far voxel: the cavity label of its face neighbours (0 when it faces only the outside beyond)
    far_kji = np.array(np.unravel_index(cov.far_index, mask.shape)).T - lo
    faces = np.zeros((len(far_kji), len(STEPS)), dtype=labels.dtype)
    for n, step in enumerate(STEPS):
        q = far_kji + step
        faces[:, n] = labels[q[:, 0], q[:, 1], q[:, 2]]
    facing = faces.max(axis=1)
    rows: list[dict] = []
    for lab in np.unique(facing):
        n_far = int(np.count_nonzero(facing == lab))
        if lab == 0:
            rows.append({"cavity": 0, "far_voxels": n_far})
            continue
        sel = cav_label == lab
        mouth = cav_mm[sel & (depth < MOUTH_MM)]
        rows.append(
            {
                "cavity": int(lab),
                "far_voxels": n_far,
                "volume_cm3": round(float(sel.sum()) * voxel_mm3 / 1000, 1),
                "max_depth_mm": round(float(depth[sel].max()), 1),
                "centroid_mm": cav_mm[sel].mean(axis=0).round(1).tolist(),
                "mouth_voxels": len(mouth),
                "mouth_mm": mouth.mean(axis=0).round(1).tolist() if len(mouth) else None,
                "mouth_points": mouth,
            }
        )
    rows.sort(key=lambda r: -r["far_voxels"])
    return {
        "case": case,
        "outer_voxels": cov.outer_voxels,
        "far_voxels": cov.far_voxels,
        "far_share": cov.far_share,
        "uncovered_share": cov.uncovered_share,
        "far_mm": cov.uncovered_mm[cov.uncovered_far],
        "near_mm": cov.uncovered_mm[~cov.uncovered_far],
        "rows": rows,
        "shell": result.shell,
        "filter_s": filter_s,
        "far_limit_mm": FAR_MM,
    }


def render(found: dict, path: Path) -> None:  # pragma: no cover - a picture to look at
    """Four views of the shell (see-through) with the uncovered voxels and the cavities' mouths."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    colours = ["blue", "green", "magenta", "cyan", "purple"]
    plot = pv.Plotter(shape=(2, 2), window_size=(1600, 1400), off_screen=True)
    views = [("from the medial side", (1, 0, 0)), ("from the lateral side", (-1, 0, 0))]
    views += [("from the front", (0, -1, 0)), ("from above", (0, 0, 1))]
    for n, (name, vec) in enumerate(views):
        plot.subplot(n // 2, n % 2)
        plot.add_mesh(found["shell"], color="lightgrey", opacity=0.25)
        if len(found["near_mm"]):
            plot.add_points(found["near_mm"], color="orange", point_size=3, render_points_as_spheres=True)
        if len(found["far_mm"]):
            plot.add_points(found["far_mm"], color="red", point_size=5, render_points_as_spheres=True)
        mouths = [r for r in found["rows"] if r["cavity"] and r["mouth_voxels"]]
        for colour, row in zip(colours, mouths, strict=False):
            plot.add_points(row["mouth_points"], color=colour, point_size=7, render_points_as_spheres=True)
        plot.add_text(
            f"{found['case']} {name}: uncovered >2 mm orange, >4 mm red; cavity mouths "
            + ", ".join(colours[: len(mouths)]),
            font_size=9,
        )
        plot.view_vector(vec)
        plot.add_axes()
    plot.screenshot(str(path))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", help="a case of bench/coverage_cases.py (ri_3mm, ri_full, totalseg_right)")
    parser.add_argument("--png", type=Path, help="also render the uncovered voxels and mouths here")
    args = parser.parse_args(argv[1:])
    from coverage_cases import RI

    if not RI.is_file():
        print(f"skipped: {RI.parent.parent} absent")
        return 0
    found = where_uncovered(args.case)
    far = found["far_voxels"]
    print(
        f"{found['case']}: {found['outer_voxels']} outer voxels, {100 * found['uncovered_share']:.1f}% "
        f"beyond 2 mm, {100 * found['far_share']:.1f}% ({far}) beyond {found['far_limit_mm']:g} mm; "
        f"filter {found['filter_s']:.0f} s, load average {[round(v, 1) for v in os.getloadavg()]}"
    )
    for row in found["rows"]:
        share = f"{row['far_voxels']:5d} far voxels ({100 * row['far_voxels'] / max(far, 1):3.0f}%)"
        if row["cavity"] == 0:
            print(f"  {share} face the outside beyond the wrap (bone the wrap did not reach)")
            continue
        print(
            f"  {share} face cavity {row['cavity']}: {row['volume_cm3']} cm3 inside the wrap, up to "
            f"{row['max_depth_mm']} mm deep, centre {row['centroid_mm']}, mouth "
            f"{row['mouth_voxels']} voxels at {row['mouth_mm']}"
        )
    if args.png:
        render(found, args.png)
        print(f"picture: {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
