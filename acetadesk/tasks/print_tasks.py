"""Long printing tasks of the desktop app, run in a child process (`acetadesk.base.processes`), no Qt.

They chain the printing package's own functions (estimate, placement, slicing) and return small,
picklable results: JSON estimates and file paths. The placed model is written to a file so the
window can show it on the bed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import PrintingError
from acetadesk.base.progress import Task


def _scaled(task: Task, start: float, end: float, prefix: str) -> Task:
    def progress(stage: str, fraction: float) -> None:
        task.progress(f"{prefix}: {stage}", start + (end - start) * max(0.0, min(1.0, fraction)))

    return Task(progress, task.cancel)


FIRST_ESTIMATE_POSES = 1
"""Poses the window's first estimate slices: the geometrically best one, shown at once."""

REFINED_POSES = 3
"""Poses tried in all by the background refinement (the first one is not sliced again)."""


def chosen_rotation(estimate_json: dict[str, Any]) -> np.ndarray | None:
    """The rotation of the orientation an automatic estimate chose (None when it had no candidates)."""
    for cand in estimate_json.get("orientation_candidates") or []:
        if cand.get("chosen"):
            return np.asarray(cand["rotation"], dtype=float)
    return None


def place_model(
    model: Any, profile_id: str | None, rotation: list | None, out: str, display: Any = None
) -> dict[str, Any]:
    """Place a model (a file or a loaded mesh) on the bed as it will print; writes a display copy of
    the placed mesh to `out`: ``display`` when given (a light copy of the model, e.g. the estimate's),
    else one made here.

    Returns the build volume, the model's size, whether it fits and, if not, the refusal text. A model
    that does not fit is shown anyway, centred, so that the user sees by how much.
    """
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import build_volume, load_mesh
    from acetadesk.surface.mesh import make_mesh, with_normals, write_mesh
    from acetadesk.tasks.filter_task import display_copy

    profile = get_profile(profile_id)
    volume = build_volume(profile, profile.resolve())
    mesh = load_mesh(model)
    rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    turned = np.asarray(mesh.vertices) @ rot.T  # the fit is judged on the model itself, never a copy
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    x, y, z = (float(v) for v in hi - lo)
    size = (x, y, z)
    fits = volume.fits(size)
    message = "" if fits else str(volume.refusal(size))
    # lowest point on the plate, footprint centred; the bed view's origin is the plate's corner
    middle = (lo + hi) / 2
    shift = np.array([volume.width_mm / 2 - middle[0], volume.depth_mm / 2 - middle[1], -lo[2]])
    if display is None:
        light = display_copy(make_mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)))
        points, faces = np.asarray(light.points), np.asarray(light.faces).reshape(-1, 4)[:, 1:]
    else:
        points, faces = np.asarray(display.vertices), np.asarray(display.faces)
    shown = make_mesh(points @ rot.T + shift, faces)
    write_mesh(with_normals(shown), out)  # for the bed view only: light, shaded
    return {
        "placed": out,
        "fits": fits,
        "message": message,
        "size_mm": list(size),
        "build_mm": list(profile.build_volume_mm),
        "printer": profile.name,
    }


def estimate_case(
    task: Task,
    models: dict[str, str],
    profile_id: str | None,
    out_dir: str,
    top_k: int = FIRST_ESTIMATE_POSES,
    place: bool = True,
) -> dict[str, Any]:
    """Estimate each model (automatic orientation) and place the shell on the bed as chosen.

    Estimates are cached by model geometry and settings, so re-estimating a model costs nothing;
    without `place` (the unfiltered comparison, run after the shell) nothing is placed. A big model
    is estimated on a decimated copy (`printing.estimate_copy`); a copy's G-code is never kept.
    """
    from acetadesk.printing.slicing.cura_resources import ensure_cura_resources
    from acetadesk.printing.slicing.estimate import EstimateCache, estimate_model
    from acetadesk.printing.slicing.estimate_copy import estimate_copy
    from acetadesk.printing.slicing.placement import ModelTooLarge
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import load_mesh

    ensure_cura_resources(lambda text: task.report(text, 0.0))  # a new user's first estimate
    profile = get_profile(profile_id)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    estimates: dict[str, Any] = {}
    refusals: dict[str, str] = {}
    cache = EstimateCache()
    names = list(models)
    shell = "shell" if "shell" in models else names[0]
    meshes: dict[str, Any] = {}
    copies: dict[str, Any] = {}
    for i, name in enumerate(names):
        sub = _scaled(task, i / len(names), (i + 1) / len(names), name)
        meshes[name] = load_mesh(models[name])  # read once: estimated, then placed
        if place and name == shell:  # its copy is also the bed view's mesh (even from the cache)
            copies[name] = estimate_copy(meshes[name])
        try:
            est = estimate_model(
                meshes[name],
                profile,
                orientation="auto",
                task=sub,
                top_k=top_k,
                keep_gcode=out / f"{name}.gcode",
                model_name=f"{name}.stl",
                cache=cache,
                copy=copies.get(name, True),
            )
        except ModelTooLarge as exc:
            refusals[name] = str(exc)
            continue
        estimates[name] = est.to_json()
        if (out / f"{name}.gcode").is_file():  # not when the estimate came from the cache
            estimates[name]["gcode"] = str(out / f"{name}.gcode")
    if not place:
        task.report("done", 1.0)
        return {"estimates": estimates, "refusals": refusals, "placement": None}
    rotation = chosen_rotation(estimates.get(shell, {}))
    light = copies.get(shell)
    placement = place_model(
        meshes[shell],
        profile_id,
        None if rotation is None else rotation.tolist(),
        str(out / f"{shell}_placed.stl"),
        display=light.mesh if light is not None and light.is_copy else None,
    )
    task.report("done", 1.0)
    return {"estimates": estimates, "refusals": refusals, "placement": placement}


def refine_pose(
    task: Task,
    model: str,
    name: str,
    profile_id: str | None,
    out_dir: str,
    known: dict[str, Any],
    top_k: int = REFINED_POSES,
) -> dict[str, Any]:
    """Try the next poses of a model whose first estimate (``known``) sliced only the best-ranked one.

    The known pose is not sliced again. Returns the refined estimate, whether its pose differs from
    the known one (``changed``) and then the new placement on the bed (else None).
    """
    from acetadesk.printing.slicing.estimate import EstimateCache, estimate_model
    from acetadesk.printing.slicing.estimate_copy import estimate_copy
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import load_mesh

    profile = get_profile(profile_id)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mesh = load_mesh(model)
    light = estimate_copy(mesh)
    est = estimate_model(
        mesh,
        profile,
        orientation="auto",
        task=_scaled(task, 0.0, 0.95, "other poses"),
        top_k=top_k,
        model_name=f"{name}.stl",
        cache=EstimateCache(),
        known=[known],
        copy=light,
    ).to_json()
    before, after = chosen_rotation(known), chosen_rotation(est)
    changed = after is not None and (before is None or not np.allclose(before, after, atol=1e-4))
    placement = None
    if changed:
        assert after is not None
        placement = place_model(
            mesh,
            profile_id,
            after.tolist(),
            str(out / f"{name}_placed_refined.stl"),
            display=light.mesh if light.is_copy else None,
        )
    task.report("done", 1.0)
    return {"estimate": est, "changed": changed, "placement": placement}


def slice_for_print(
    task: Task, model: str, out: str, profile_id: str | None, flavor: str, rotation: list | None
) -> dict[str, Any]:
    """Slice the model for printing in the chosen orientation and flavour; returns the figures."""
    from acetadesk.printing.slicing.cura_resources import ensure_cura_resources
    from acetadesk.printing.slicing.placement import Orientation
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import slice_model

    if flavor not in ("marlin", "ultigcode"):
        raise PrintingError(f"unknown G-code flavour {flavor!r}; use marlin (USB) or ultigcode (SD card)")
    ensure_cura_resources(lambda text: task.report(text, 0.0))
    profile = get_profile(profile_id)
    orientation = Orientation(np.asarray(rotation, float), "chosen") if rotation is not None else "auto"
    result = slice_model(
        model,
        Path(out),
        profile,
        flavor=flavor,
        orientation=orientation,
        task=task,
        model_name=Path(model).name,
    )
    return {
        "gcode": str(result.gcode_path),
        "print_time_s": result.print_time_s,
        "filament_mm": result.filament_mm,
        "layer_count": result.layer_count,
        "flavor": result.flavor,
        "orientation": result.orientation,
        "size_mm": list(result.size_mm),
        "engine_seconds": result.engine_seconds,
        "printer": profile.name,
        "settings": {k: v for k, v in result.settings.items() if isinstance(v, int | float | str | bool)},
    }


LAID_APART = "laid_apart"
"""The estimate (and model) of a fragmented shell's bodies laid apart on the bed."""


def estimate_laid_apart(
    task: Task, bodies: list[str], profile_id: str | None, out_dir: str, gap_mm: float | None = None
) -> dict[str, Any]:
    """Lay the fragment bodies (STL files) apart on the bed (`lay_apart.lay_apart_on`: each on a
    flat side, rows with a gap), write that layout as one STL and estimate it as laid out."""
    from acetadesk.printing.slicing.estimate import estimate_model
    from acetadesk.printing.slicing.lay_apart import DEFAULT_GAP_MM, lay_apart_on
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import load_mesh

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    task.report("laying the bodies apart", 0.0)
    try:
        laid = lay_apart_on(
            [load_mesh(b) for b in bodies], profile_id, gap_mm=DEFAULT_GAP_MM if gap_mm is None else gap_mm
        )
    except PrintingError as exc:
        return {"estimates": {}, "refusals": {LAID_APART: str(exc)}, "model": None, "placement": None}
    model = out / f"{LAID_APART}.stl"
    laid.combined().export(model)
    est = estimate_model(
        str(model),
        get_profile(profile_id),
        orientation="asis",
        task=_scaled(task, 0.05, 1.0, "laid apart"),
        model_name=model.name,
    ).to_json()
    est["footprint_mm"] = list(laid.footprint_mm)
    est["bodies"] = len(bodies)
    placement = place_model(str(model), profile_id, np.eye(3).tolist(), str(out / f"{LAID_APART}_placed.stl"))
    task.report("done", 1.0)
    return {"estimates": {LAID_APART: est}, "refusals": {}, "model": str(model), "placement": placement}
