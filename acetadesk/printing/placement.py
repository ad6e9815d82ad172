"""Placing a model on the build plate: orientation (automatic or manual), centring, and the fit check.

The paper lays the hemipelvis with the iliac fossa facing the bed, the iliac crest and the ischial
tuberosity touching it, and the longest axis along the support lines. That is a resting pose on the
model's convex hull, turned about the vertical. `candidate_orientations` lists such poses (the large
hull facets facing down, plus the axis directions and the pose as loaded), each turned so the
footprint's long axis runs along the support lines; `score_geometry` estimates the support each
needs from the mesh alone, and `estimate.choose_orientation` slices the most promising ones with
CuraEngine and keeps the fastest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from acetadesk.errors import PrintingError

SUPPORT_LINE_DIRECTION_XY = (0.0, 1.0)
"""CuraEngine 4.13 lays support lines along Y for support_infill_angles = [] (checked on a slice)."""

MIN_FACET_AREA_FRACTION = 0.002
"""Hull facets smaller than this share of the hull's area are not tried as the face on the bed."""

SAME_DIRECTION_DEG = 12.0
"""Candidate 'down' directions closer than this are the same pose."""


class ModelTooLarge(PrintingError):
    """The model does not fit the printer's build volume in the chosen (or any tried) placement."""


@dataclass
class BuildVolume:
    """The printable box and the margin the first-layer adhesion (brim/skirt/raft) takes around a model."""

    width_mm: float
    depth_mm: float
    height_mm: float
    margin_mm: float = 0.0
    printer: str = "the printer"

    def overflow(self, size: Sequence[float]) -> tuple[float, float, float]:
        """By how much a model of ``size`` (x, y, z) exceeds the volume on each axis (0 when it fits)."""
        room = (self.width_mm - 2 * self.margin_mm, self.depth_mm - 2 * self.margin_mm, self.height_mm)
        return tuple(max(0.0, float(s) - r) for s, r in zip(size, room, strict=True))  # type: ignore[return-value]

    def fits(self, size: Sequence[float]) -> bool:
        """True when a model of ``size`` fits, margin included."""
        return not any(v > 1e-6 for v in self.overflow(size))

    def refusal(self, size: Sequence[float]) -> ModelTooLarge:
        """The error that says by how much the model overflows, and what to do about it."""
        over = self.overflow(size)
        parts = [f"{v:.1f} mm too {word}" for v, word in zip(over, ("wide (X)", "deep (Y)", "tall (Z)"),
                                                               strict=True) if v > 1e-6]
        margin = (f" ({self.width_mm - 2 * self.margin_mm:.0f} x {self.depth_mm - 2 * self.margin_mm:.0f}"
                  f" mm inside the {self.margin_mm:.1f} mm brim/skirt)") if self.margin_mm else ""
        return ModelTooLarge(
            f"the model is {size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} mm; {self.printer} builds "
            f"{self.width_mm:.0f} x {self.depth_mm:.0f} x {self.height_mm:.0f} mm{margin}: it is "
            f"{', '.join(parts)}. Turn it (another orientation), split or scale it, or use less "
            "adhesion (--set adhesion_type=skirt)"
        )


@dataclass
class Orientation:
    """A rotation of the model (applied about its own origin) and a name for it."""

    rotation: np.ndarray
    label: str

    def matrix4(self) -> np.ndarray:
        """The rotation as a 4x4 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        return m


@dataclass
class GeometryScore:
    """What the mesh alone says about one orientation."""

    height_mm: float
    size_mm: tuple[float, float, float]
    support_area_mm2: float
    support_volume_mm3: float
    fits: bool


@dataclass
class PlacedModel:
    """A model moved onto the plate: centred on the plate centre, lowest point at z = 0."""

    mesh: trimesh.Trimesh
    transform: np.ndarray
    orientation: Orientation
    size_mm: tuple[float, float, float]
    candidates: list[dict] = field(default_factory=list)


def rotation_from_euler_deg(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation about X, then Y, then Z (degrees, fixed axes) as a 3x3 matrix."""
    return trimesh.transformations.euler_matrix(*np.radians([rx, ry, rz]), axes="sxyz")[:3, :3]


def _rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: turn half a turn about any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return trimesh.transformations.rotation_matrix(math.pi, axis)[:3, :3]
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def align_long_axis(vertices: np.ndarray,
                    direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY) -> np.ndarray:
    """The rotation about Z that turns the footprint's principal (longest) axis onto ``direction_xy``."""
    xy = vertices[:, :2] - vertices[:, :2].mean(axis=0)
    if len(xy) < 3:
        return np.eye(3)
    cov = np.cov(xy.T)
    values, vectors = np.linalg.eigh(cov)
    major = vectors[:, int(np.argmax(values))]
    target = np.asarray(direction_xy, dtype=float)
    angle = math.atan2(target[1], target[0]) - math.atan2(major[1], major[0])
    return _rotation_z(angle)


def candidate_orientations(mesh: trimesh.Trimesh, max_facets: int = 8,
                           direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY) -> list[Orientation]:
    """Resting poses worth trying: as loaded, the six axis directions down, and the largest hull facets
    down; each turned about Z so its long axis runs along the support lines."""
    downs: list[tuple[np.ndarray, str]] = [(np.array([0.0, 0.0, -1.0]), "as loaded")]
    for axis, name in ((0, "X"), (1, "Y"), (2, "Z")):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign
            downs.append((d, f"{'+' if sign > 0 else '-'}{name} down"))
    try:
        hull = mesh.convex_hull
        areas = np.asarray(hull.facets_area)
        normals = np.asarray(hull.facets_normal)
        total = float(hull.area)
        if len(areas):
            order = np.argsort(areas)[::-1]
            for rank, idx in enumerate(order[:max_facets]):
                if areas[idx] < MIN_FACET_AREA_FRACTION * total:
                    break
                downs.append((normals[idx], f"hull face {rank + 1} down"))
    except Exception:  # a degenerate hull (flat model): the axis poses remain
        pass
    chosen: list[Orientation] = []
    kept: list[np.ndarray] = []
    cos_same = math.cos(math.radians(SAME_DIRECTION_DEG))
    for down, label in downs:
        down = down / np.linalg.norm(down)
        if any(float(np.dot(down, k)) > cos_same for k in kept):
            continue
        kept.append(down)
        tilt = _rotation_taking(down, np.array([0.0, 0.0, -1.0]))
        turned = (tilt @ mesh.vertices.T).T
        spin = align_long_axis(turned, direction_xy)
        chosen.append(Orientation(spin @ tilt, label))
    return chosen


def transformed(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    """A rotated copy of ``mesh``."""
    out = mesh.copy()
    m = np.eye(4)
    m[:3, :3] = rotation
    out.apply_transform(m)
    return out


def score_geometry(mesh: trimesh.Trimesh, orientation: Orientation, volume: BuildVolume,
                   support_angle_deg: float, support_everywhere: bool = True,
                   layer_height_mm: float = 0.2) -> GeometryScore:
    """Support area and volume the orientation needs, from the faces that overhang more than
    ``support_angle_deg`` (Cura's measure: 0 = vertical wall, 90 = flat ceiling), each supported
    down to the plate or, when support may stand everywhere, to the model below it."""
    rotated = transformed(mesh, orientation.rotation)
    lo, hi = rotated.bounds
    size = tuple(float(v) for v in hi - lo)
    normals = rotated.face_normals
    overhang = np.degrees(np.arcsin(np.clip(-normals[:, 2], -1.0, 1.0)))
    centroids = rotated.triangles_center
    needs = (overhang > support_angle_deg) & (centroids[:, 2] - lo[2] > layer_height_mm)
    if not np.any(needs):
        return GeometryScore(size[2], size, 0.0, 0.0, volume.fits(size))  # type: ignore[arg-type]
    idx = np.nonzero(needs)[0]
    projected = rotated.area_faces[idx] * -normals[idx, 2]
    origins = centroids[idx] - np.array([0.0, 0.0, 1e-3])
    heights = centroids[idx, 2] - lo[2]
    try:
        locations, ray_idx, _ = rotated.ray.intersects_location(
            origins, np.tile([0.0, 0.0, -1.0], (len(idx), 1)), multiple_hits=False)
    except Exception:  # no ray engine: support to the plate everywhere
        locations, ray_idx = np.zeros((0, 3)), np.zeros(0, dtype=int)
    below = np.full(len(idx), np.nan)
    if len(ray_idx):
        below[ray_idx] = origins[ray_idx, 2] - locations[:, 2]
    blocked = ~np.isnan(below)
    if support_everywhere:
        heights = np.where(blocked, below, heights)
        area_mask = np.ones(len(idx), dtype=bool)
    else:  # support only from the plate: faces above the model get none
        area_mask = ~blocked
    area = float(projected[area_mask].sum())
    vol = float((projected * heights)[area_mask].sum())
    return GeometryScore(size[2], size, area, vol, volume.fits(size))  # type: ignore[arg-type]


def place_on_plate(mesh: trimesh.Trimesh, orientation: Orientation | None,
                   volume: BuildVolume) -> PlacedModel:
    """Rotate, put the lowest point on the plate and centre the footprint; refuse when it cannot fit."""
    orientation = orientation or Orientation(np.eye(3), "as loaded")
    m = orientation.matrix4()
    rotated = mesh.copy()
    rotated.apply_transform(m)
    lo, hi = rotated.bounds
    shift = np.eye(4)
    shift[:3, 3] = [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]
    rotated.apply_transform(shift)
    size = tuple(float(v) for v in hi - lo)
    if not volume.fits(size):
        raise volume.refusal(size)
    return PlacedModel(rotated, shift @ m, orientation, size)  # type: ignore[arg-type]


def fit_by_turning(mesh: trimesh.Trimesh, orientation: Orientation, volume: BuildVolume,
                   step_deg: float = 5.0) -> Orientation | None:
    """When the footprint is too large along the support lines, the closest turn about Z that fits."""
    base = transformed(mesh, orientation.rotation)
    if volume.fits(tuple(base.extents)):
        return orientation
    for k in range(1, int(90 / step_deg) + 1):
        for sign in (1, -1):
            rz = _rotation_z(math.radians(sign * k * step_deg))
            pts = (rz @ base.vertices.T).T
            size = pts.max(axis=0) - pts.min(axis=0)
            if volume.fits(tuple(size)):
                return Orientation(rz @ orientation.rotation,
                                   f"{orientation.label}, turned {sign * k * step_deg:+.0f} deg to fit")
    return None
