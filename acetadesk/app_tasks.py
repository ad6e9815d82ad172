"""Long printing tasks of the desktop app, run in a child process (`acetadesk.processes`), no Qt.

They chain the printing package's own functions (estimate, placement, slicing) and return small,
picklable results: JSON estimates and file paths. The placed model is written to a file so the
window can show it on the bed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.errors import PrintingError
from acetadesk.progress import Task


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


def place_model(model: str, profile_id: str | None, rotation: list | None, out: str) -> dict[str, Any]:
    """Place a model on the bed as it will print; writes a display copy of the placed mesh to `out` (VTP).

    Returns the build volume, the model's size, whether it fits and, if not, the refusal text.
    """
    from acetadesk.printing.placement import ModelTooLarge, Orientation, place_on_plate
    from acetadesk.printing.profiles import get_profile
    from acetadesk.printing.slicer import build_volume, load_mesh

    profile = get_profile(profile_id)
    volume = build_volume(profile, profile.resolve())
    mesh = load_mesh(model)
    orientation = Orientation(np.asarray(rotation, float), "chosen") if rotation is not None else None
    try:
        placed = place_on_plate(mesh, orientation, volume)
        fits, message, placed_mesh = True, "", placed.mesh
        size = placed.size_mm
    except ModelTooLarge as exc:  # show it anyway, centred, so the user sees by how much
        fits, message = False, str(exc)
        placed_mesh = mesh.copy()
        if orientation is not None:
            placed_mesh.apply_transform(orientation.matrix4())
        lo, hi = placed_mesh.bounds
        placed_mesh.apply_translation(
            [volume.width_mm / 2 - (lo[0] + hi[0]) / 2, volume.depth_mm / 2 - (lo[1] + hi[1]) / 2, -lo[2]]
        )
        x, y, z = (float(v) for v in hi - lo)
        size = (x, y, z)
    else:
        # the placement centres the footprint on x = y = 0; the bed view's origin is the corner
        placed_mesh.apply_translation([volume.width_mm / 2, volume.depth_mm / 2, 0.0])
    from acetadesk.surface.filter_job import display_copy
    from acetadesk.surface.mesh import make_mesh, with_normals, write_mesh

    shown = make_mesh(np.asarray(placed_mesh.vertices), np.asarray(placed_mesh.faces))
    write_mesh(with_normals(display_copy(shown)), out)  # for the bed view only: light, shaded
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
    from acetadesk.printing.estimate import EstimateCache, estimate_model
    from acetadesk.printing.placement import ModelTooLarge
    from acetadesk.printing.profiles import get_profile

    profile = get_profile(profile_id)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    estimates: dict[str, Any] = {}
    refusals: dict[str, str] = {}
    cache = EstimateCache()
    names = list(models)
    for i, name in enumerate(names):
        sub = _scaled(task, i / len(names), (i + 1) / len(names), name)
        try:
            est = estimate_model(
                models[name],
                profile,
                orientation="auto",
                task=sub,
                top_k=top_k,
                keep_gcode=out / f"{name}.gcode",
                model_name=f"{name}.stl",
                cache=cache,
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
    shell = "shell" if "shell" in models else names[0]
    rotation = chosen_rotation(estimates.get(shell, {}))
    placement = place_model(
        models[shell],
        profile_id,
        None if rotation is None else rotation.tolist(),
        str(out / f"{shell}_placed.stl"),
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
    from acetadesk.printing.estimate import EstimateCache, estimate_model
    from acetadesk.printing.profiles import get_profile

    profile = get_profile(profile_id)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    est = estimate_model(
        model,
        profile,
        orientation="auto",
        task=_scaled(task, 0.0, 0.95, "other poses"),
        top_k=top_k,
        model_name=f"{name}.stl",
        cache=EstimateCache(),
        known=[known],
    ).to_json()
    before, after = chosen_rotation(known), chosen_rotation(est)
    changed = after is not None and (before is None or not np.allclose(before, after, atol=1e-4))
    placement = None
    if changed:
        assert after is not None
        placement = place_model(model, profile_id, after.tolist(), str(out / f"{name}_placed_refined.stl"))
    task.report("done", 1.0)
    return {"estimate": est, "changed": changed, "placement": placement}


def slice_for_print(
    task: Task, model: str, out: str, profile_id: str | None, flavor: str, rotation: list | None
) -> dict[str, Any]:
    """Slice the model for printing in the chosen orientation and flavour; returns the figures."""
    from acetadesk.printing.placement import Orientation
    from acetadesk.printing.profiles import get_profile
    from acetadesk.printing.slicer import slice_model

    if flavor not in ("marlin", "ultigcode"):
        raise PrintingError(f"unknown G-code flavour {flavor!r}; use marlin (USB) or ultigcode (SD card)")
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
