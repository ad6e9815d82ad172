"""The filter as one job on files: mask in, segmented model, shell and a light display copy out.

The desktop app runs this in a child process (`acetadesk.base.processes.run_in_process`) so that the
window stays responsive; the mask travels as a bit-packed file, the meshes come back as files: the
models the case keeps (STL, VTP) and, for the window, the same meshes as plain arrays
(`models.npz`), which load without parsing or merging an STL's repeated vertices.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import pack_mask
from acetadesk.surface.pipeline import STAGE_WEIGHTS

DISPLAY_MAX_FACES = 150_000

# The whole job as the window runs it (writing the mask, the child's stages, reading the results),
# each stage's usual share of the time: a progress bar over the whole (`progress.staged`).
JOB_STAGE_WEIGHTS = {
    "preparing": 0.03,
    "segmented model": 0.05,
    **{k: 0.74 * w for k, w in STAGE_WEIGHTS.items()},
    "saving": 0.12,
    "loading the shell": 0.06,
}
"""The 3D view shows the shell reduced to about this many triangles (the slices use the full one)."""


def write_mask(path: Path, mask: np.ndarray, reference: Volume) -> Path:
    """Store a mask and its grid for `run_filter_job`."""
    np.savez(
        path,
        shape=np.asarray(mask.shape),
        bits=pack_mask(mask),
        spacing=np.asarray(reference.spacing),
        origin=np.asarray(reference.origin),
        direction=np.asarray(reference.direction),
    )
    return path


def read_mask(path: Path) -> tuple[np.ndarray, Volume]:
    """The mask and an (empty) reference grid written by `write_mask`."""
    with np.load(path) as d:
        shape = tuple(int(v) for v in d["shape"])
        mask = np.unpackbits(d["bits"], count=int(np.prod(shape))).reshape(shape).astype(bool)
        ref = Volume(
            np.broadcast_to(np.int16(0), shape), tuple(d["spacing"]), tuple(d["origin"]), d["direction"]
        )
    return mask, ref


STL_MODELS = ("segmentation", "shell")
"""The models the case keeps as STL, whose files hold float32 coordinates."""


def write_model_arrays(path: Path, models: dict) -> Path:
    """The models' points and triangles in one uncompressed .npz, as their files hold them."""
    from acetadesk.surface.topology import faces_of

    arrays: dict[str, Any] = {}
    for name, mesh in models.items():
        points = np.asarray(mesh.points)
        # the STL files hold float32: hand the window those coordinates, not finer ones
        arrays[f"{name}_points"] = points.astype(np.float32 if name in STL_MODELS else np.float64)
        faces = faces_of(mesh)
        arrays[f"{name}_faces"] = faces.astype(np.int32 if len(points) < 2**31 else np.int64)
    np.savez(path, **arrays)
    return path


def read_model_arrays(path: Path) -> dict:
    """The models written by `write_model_arrays`, as triangle meshes in mm."""
    from acetadesk.surface.mesh import make_mesh

    with np.load(path, allow_pickle=False) as d:
        names = [k[: -len("_points")] for k in d.files if k.endswith("_points")]
        return {n: make_mesh(d[f"{n}_points"].astype(np.float64), d[f"{n}_faces"]) for n in names}


def write_coverage(path: Path, coverage) -> Path:
    """What the window draws of a shell's coverage: the uncovered voxels' centres (and which lie
    beyond 4 mm) for the slices, the part of M on them for the 3D view."""
    from acetadesk.surface.topology import faces_of

    patch = coverage.patch
    np.savez(
        path,
        voxels_mm=np.asarray(coverage.uncovered_mm, dtype=np.float32),
        far=np.asarray(coverage.uncovered_far, dtype=bool),
        patch_points=np.asarray(patch.points if patch is not None else np.zeros((0, 3)), dtype=np.float32),
        patch_faces=(faces_of(patch) if patch is not None and patch.n_points else np.zeros((0, 3))).astype(
            np.int32
        ),
    )
    return path


def read_coverage(path: Path) -> dict:
    """The window's coverage models from `write_coverage`: 'uncovered' (the part of M, a mesh) and
    'uncovered_voxels' (points with a 'beyond_4mm' array)."""
    import pyvista as pv

    from acetadesk.surface.mesh import make_mesh

    with np.load(path, allow_pickle=False) as d:
        patch = make_mesh(d["patch_points"].astype(np.float64), d["patch_faces"])
        voxels = pv.PolyData(d["voxels_mm"].astype(np.float64)) if len(d["voxels_mm"]) else pv.PolyData()
        if voxels.n_points:
            voxels.point_data["beyond_4mm"] = d["far"].astype(np.uint8)
    return {"uncovered": patch, "uncovered_voxels": voxels}


def display_copy(mesh, max_faces: int = DISPLAY_MAX_FACES):
    """The mesh reduced for display to about `max_faces` triangles (unchanged when smaller).

    Quadric edge collapse (fast-simplification): it only merges vertices along existing edges, so the
    two sides of the 0.8 mm shell never fuse, as they did under grid clustering with cells wider
    than the wall (a pitted, hatched shell on screen); about 2.4 s for 1.36 M triangles.
    """
    import fast_simplification
    import pyvista as pv

    if mesh.n_cells <= max_faces:
        return mesh
    tri = mesh if mesh.is_all_triangles else mesh.triangulate()
    faces = np.asarray(tri.faces).reshape(-1, 4)[:, 1:]
    points, kept = fast_simplification.simplify(
        np.asarray(tri.points, dtype=np.float32), faces, target_reduction=1.0 - max_faces / tri.n_cells
    )
    cells = np.hstack([np.full((len(kept), 1), 3, dtype=kept.dtype), kept]).ravel()
    return pv.PolyData(np.asarray(points, dtype=float), cells)


def run_filter_job(task: Task, mask_file: str, out_dir: str, parameters: dict) -> dict:
    """Extract the segmented model, run the surface filter, write the results; returns their files."""
    from acetadesk.surface.mesh import with_normals, write_mesh
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
    from acetadesk.surface.segmented import segmented_model

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    task.report("segmented model", 0.0)
    mask, ref = read_mask(Path(mask_file))
    segmented = segmented_model(mask, ref)  # resampled first when the CT is coarse
    write_mesh(segmented, out / "segmentation.stl")
    task.report("segmented model", 1.0)
    params = FilterParameters.from_dict(parameters)
    params.validate()
    result = SurfaceFilter(params, keep_intermediates=False).run(segmented, task, bone=(mask, ref))
    task.report("saving", 0.0)
    with ThreadPoolExecutor(1) as pool:
        # the display copy (fast-simplification, off the GIL) is made while the files are written:
        # 2.2 s for both against 3.1 s one after the other on 001_RI's shell
        display = pool.submit(display_copy, result.shell)
        write_mesh(result.shell, out / "shell.stl")
        write_mesh(result.surface, out / "surface.vtp")
        models = {"segmentation": segmented, "shell": result.shell, "surface": result.surface}
        write_model_arrays(out / "models.npz", models)
        if result.coverage is not None:
            write_coverage(out / "coverage.npz", result.coverage)
        write_mesh(with_normals(display.result()), out / "shell_display.vtp")
    report = result.report()
    report["total_s"] = round(time.perf_counter() - t0, 2)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    task.report("saving", 1.0)
    return {
        "segmentation": str(out / "segmentation.stl"),
        "shell": str(out / "shell.stl"),
        "surface": str(out / "surface.vtp"),
        "display": str(out / "shell_display.vtp"),
        "arrays": str(out / "models.npz"),
        "coverage": str(out / "coverage.npz") if result.coverage is not None else None,
        "report": report,
    }
