"""Fragment bodies laid apart on the bed: each turned onto a flat side, placed in rows with a gap.

The other way to print a fragmented shell is in place (the bodies keep their relative positions,
one mesh). Laid apart, each body rests on its largest convex-hull facet (optional) and the bodies
are packed in rows (largest first) across the bed's usable area, `gap_mm` apart. The usable area of
the Ultimaker 2+ is taken from its Cura definition: 223 x 223 mm (`machine_width`, `machine_depth`
of ultimaker2.def.json, which ultimaker2_plus inherits), of which the clips' `machine_disallowed_areas`
take the corners beyond y = +-102.5 mm; the rows use the 223 x 205 mm band between them, less the
adhesion margin of the profile (`slicer.build_volume`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from acetadesk.base.errors import PrintingError

UM2_CLIP_FREE_DEPTH_MM = 205.0
"""The UM2+ bed between its glass clips (machine_disallowed_areas start at y = +-102.5 mm)."""
DEFAULT_GAP_MM = 10.0
"""Between laid-apart bodies: room for each one's brim/skirt and to take them off one by one."""


@dataclass
class LaidApart:
    """The bodies as placed: bed coordinates (x, y from the usable area's corner, z up from the plate)."""

    meshes: list[trimesh.Trimesh]
    transforms: list[np.ndarray]
    """4x4 from each body's own coordinates (patient mm) to the bed."""
    area_mm: tuple[float, float]
    """The usable width and depth the rows were packed into."""
    footprint_mm: tuple[float, float]
    """Width and depth the bodies take together."""

    def combined(self) -> trimesh.Trimesh:
        """All bodies in one mesh (what the slicer gets, `orientation='asis'`)."""
        joined = trimesh.util.concatenate(self.meshes)
        assert isinstance(joined, trimesh.Trimesh)
        return joined


def flat_side_rotation(mesh: trimesh.Trimesh) -> np.ndarray:
    """The rotation putting the body's largest convex-hull facet on the plate (facing -Z)."""
    from acetadesk.printing.slicing.placement import _rotation_taking

    hull = mesh.convex_hull
    if len(hull.facets):
        normal = hull.facets_normal[int(np.argmax(hull.facets_area))]
        largest_triangle = float(hull.area_faces.max())
        if float(hull.facets_area.max()) < largest_triangle:
            normal = hull.face_normals[int(np.argmax(hull.area_faces))]
    else:
        normal = hull.face_normals[int(np.argmax(hull.area_faces))]
    return _rotation_taking(np.asarray(normal, dtype=float), np.array([0.0, 0.0, -1.0]))


def lay_apart(
    meshes: Sequence[trimesh.Trimesh],
    width_mm: float,
    depth_mm: float,
    height_mm: float,
    gap_mm: float = DEFAULT_GAP_MM,
    flat: bool = True,
) -> LaidApart:
    """Place the bodies apart in a `width_mm` x `depth_mm` area: optionally each on its flat side,
    each turned so its footprint's long axis runs along X, then in rows, largest first; refuses
    (one sentence) when they do not fit."""
    from acetadesk.printing.slicing.placement import align_long_axis

    if not meshes:
        raise PrintingError("there are no bodies to lay out: make the shell from the fragments first")
    if gap_mm < 0:
        raise PrintingError(f"the gap between bodies must be 0 mm or more (got {gap_mm:g})")
    turned: list[tuple[trimesh.Trimesh, np.ndarray]] = []
    for mesh in meshes:
        rot = flat_side_rotation(mesh) if flat else np.eye(3)
        pts = np.asarray(mesh.vertices) @ rot.T
        rot = align_long_axis(pts, (1.0, 0.0)) @ rot
        m = np.eye(4)
        m[:3, :3] = rot
        body = mesh.copy()
        body.apply_transform(m)
        turned.append((body, m))
    order = sorted(range(len(turned)), key=lambda i: -float(np.prod(turned[i][0].extents[:2])))
    placed: list[tuple[trimesh.Trimesh, np.ndarray] | None] = [None] * len(turned)
    x = y = row_depth = 0.0
    used_w = 0.0
    for i in order:
        body, m = turned[i]
        (x0, y0, z0), (x1, y1, z1) = body.bounds
        w, d, h = x1 - x0, y1 - y0, z1 - z0
        if w > width_mm or d > depth_mm or h > height_mm:
            raise PrintingError(
                f"a body of {w:.0f} x {d:.0f} x {h:.0f} mm does not fit the {width_mm:.0f} x "
                f"{depth_mm:.0f} x {height_mm:.0f} mm bed: print the bodies in place, or one at a time"
            )
        if x > 0 and x + w > width_mm:  # next row
            x, y, row_depth = 0.0, y + row_depth + gap_mm, 0.0
        if y + d > depth_mm:
            raise PrintingError(
                f"the {len(meshes)} bodies do not fit side by side on the {width_mm:.0f} x "
                f"{depth_mm:.0f} mm bed with {gap_mm:g} mm between them: print them in place, "
                "or in two runs"
            )
        shift = np.eye(4)
        shift[:3, 3] = [x - x0, y - y0, -z0]
        body.apply_transform(shift)
        placed[i] = (body, shift @ m)
        x += w + gap_mm
        used_w = max(used_w, x - gap_mm)
        row_depth = max(row_depth, d)
    out = [p for p in placed if p is not None]
    return LaidApart(
        [b for b, _ in out],
        [t for _, t in out],
        (float(width_mm), float(depth_mm)),
        (float(used_w), float(y + row_depth)),
    )


def lay_apart_on(meshes: Sequence[trimesh.Trimesh], profile_id: str | None = None, **kw) -> LaidApart:
    """`lay_apart` in the usable area of a printer profile (default: the UM2+ paper profile)."""
    from acetadesk.printing.slicing.profiles import get_profile
    from acetadesk.printing.slicing.slicer import build_volume

    profile = get_profile(profile_id)
    volume = build_volume(profile, profile.resolve())
    depth = volume.depth_mm
    if "ultimaker2" in profile.cura.definition:
        depth = min(depth, UM2_CLIP_FREE_DEPTH_MM)
    return lay_apart(
        meshes,
        volume.width_mm - 2 * volume.margin_mm,
        depth - 2 * volume.margin_mm,
        volume.height_mm,
        **kw,
    )
