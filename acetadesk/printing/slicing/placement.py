"""Placing a model on the build plate: orientation (automatic or manual), centring, and the fit check.

The paper lays the hemipelvis with the iliac fossa facing the bed, the iliac crest and the ischial
tuberosity touching it, and the longest axis along the support lines. That is a resting pose on the
model's convex hull, turned about the vertical. `candidate_orientations` lists such poses (the pose
as loaded, the paper-like pose of `paper_orientation`, the axis directions and the large hull facets
facing down), each turned so the footprint's long axis runs along the support lines;
`score_geometry` estimates from the mesh alone the support each needs and how much of the
acetabular cup (`find_cup`) would overhang, i.e. get support marks inside it; `slicer.choose_orientation`
keeps the poses with a clean cup, slices the most promising ones with CuraEngine and keeps the fastest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from acetadesk.base.errors import PrintingError

SUPPORT_LINE_DIRECTION_XY = (0.0, 1.0)
"""CuraEngine 4.13 lays support lines along Y for support_infill_angles = [] (checked on a slice)."""

MIN_FACET_AREA_FRACTION = 0.002
"""Hull facets smaller than this share of the hull's area are not tried as the face on the bed."""

SAME_DIRECTION_DEG = 12.0
"""Candidate 'down' directions closer than this are the same pose."""

CUP_RADII_MM = tuple(float(r) for r in range(18, 38, 2))
"""Acetabular radii tried by `find_cup` (adult acetabula: about 22-32 mm)."""

CUP_MIN_COVERAGE = 0.3
"""Share of a hemisphere the cup's faces must cover for a concavity to count as the acetabulum."""

CUP_CLEAN_MM2 = 100.0
"""A pose whose cup overhangs by less than this (1 cm2: a few support lines on the rim) has a clean cup."""

WING_CONE_DEG = 20.0
"""Faces whose normals lie within this angle of an axis count as one flat-ish region (the iliac wing)."""

PAPER_POSE_CONE_DEG = 30.0
"""The paper pose rests on the largest hull face whose normal lies within this angle of the wing's."""

_SAMPLE_FACES = 80_000
_RNG_SEED = 20200101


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
        parts = [
            f"{v:.1f} mm too {word}"
            for v, word in zip(over, ("wide (X)", "deep (Y)", "tall (Z)"), strict=True)
            if v > 1e-6
        ]
        margin = (
            (
                f" ({self.width_mm - 2 * self.margin_mm:.0f} x {self.depth_mm - 2 * self.margin_mm:.0f}"
                f" mm inside the {self.margin_mm:.1f} mm brim/skirt)"
            )
            if self.margin_mm
            else ""
        )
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
    cup_overhang_mm2: float | None = None
    """Area of the cup's surface overhanging beyond the support angle (None: no cup found)."""


@dataclass
class Cup:
    """The acetabulum found on a mesh: a concave, roughly spherical region and where it opens."""

    center: np.ndarray
    radius_mm: float
    opening: np.ndarray
    """Unit vector from the cup's floor out through its mouth (where the femoral head comes from)."""
    faces: np.ndarray
    """Indices of the mesh faces that form the cup."""
    area_mm2: float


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
    ax, ay, az = (float(v) for v in np.radians([rx, ry, rz]))
    return trimesh.transformations.euler_matrix(ax, ay, az, axes="sxyz")[:3, :3]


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


def align_long_axis(
    vertices: np.ndarray, direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY
) -> np.ndarray:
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


def _area_sample(mesh: trimesh.Trimesh, count: int = _SAMPLE_FACES) -> np.ndarray:
    """Indices of up to ``count`` faces drawn by area (deterministic): a fast, fair view of a big mesh."""
    areas = np.asarray(mesh.area_faces, dtype=float)
    total = float(areas.sum())
    if len(areas) <= count or total <= 0:
        return np.arange(len(areas))
    rng = np.random.default_rng(_RNG_SEED)
    return rng.choice(len(areas), count, replace=False, p=areas / total)


def find_cup(
    mesh: trimesh.Trimesh,
    radii_mm: Sequence[float] = CUP_RADII_MM,
    min_coverage: float = CUP_MIN_COVERAGE,
    bin_mm: float = 2.0,
) -> Cup | None:
    """The acetabular cup: the concave spherical region the most surface agrees on, or None.

    A Hough vote: every (area-sampled) face votes for the centre of a concave sphere of radius r
    that would contain it (r along its outward normal); the radius and centre with the most votes
    per r^2 win, and the faces on that sphere whose normals point at its centre form the cup. It
    counts only if they cover ``min_coverage`` of a hemisphere (a box or a convex bone has no cup).
    """
    from scipy import ndimage

    if len(mesh.faces) < 50:
        return None
    idx = _area_sample(mesh)
    normals = np.asarray(mesh.face_normals)
    centres = np.asarray(mesh.triangles_center)
    n, c = normals[idx], centres[idx]
    lo = np.asarray(mesh.bounds[0]) - max(radii_mm) - 2 * bin_mm
    best: tuple[float, float, np.ndarray] | None = None
    for r in radii_mm:
        k = np.floor((c + r * n - lo) / bin_mm).astype(np.int64)
        keep = np.all(k >= 0, axis=1)
        k = k[keep]
        if not len(k):
            continue
        shape = k.max(axis=0) + 2
        grid = np.bincount(np.ravel_multi_index(k.T, shape), minlength=int(np.prod(shape)))
        votes = ndimage.uniform_filter(grid.reshape(shape).astype(np.float32), 3, mode="constant")
        peak = np.unravel_index(int(np.argmax(votes)), votes.shape)
        score = float(votes[peak]) / r**2
        if best is None or score > best[0]:
            best = (score, float(r), (np.asarray(peak) + 0.5) * bin_mm + lo)
    if best is None:
        return None
    _, radius, center = best
    offset = center - centres
    dist = np.linalg.norm(offset, axis=1)
    facing = np.einsum("ij,ij->i", normals, offset) / np.maximum(dist, 1e-9)
    on = np.nonzero((np.abs(dist - radius) < max(2.0, 0.1 * radius)) & (facing > 0.8))[0]
    areas = np.asarray(mesh.area_faces)[on]
    area = float(areas.sum())
    if area < min_coverage * 2 * math.pi * radius**2:
        return None
    opening = (normals[on] * areas[:, None]).sum(axis=0)
    norm = float(np.linalg.norm(opening))
    if norm < 1e-9:
        return None
    return Cup(center, radius, opening / norm, on, area)


def wing_axis(mesh: trimesh.Trimesh, cone_deg: float = WING_CONE_DEG, directions: int = 1500) -> np.ndarray:
    """The axis (sign arbitrary) that the largest flat-ish region of the surface faces along: for a
    hemipelvis the normal of the iliac wing (the iliac fossa on one side, the gluteal surface on the
    other)."""
    idx = _area_sample(mesh, 20_000)
    normals = np.asarray(mesh.face_normals)[idx]
    i = np.arange(directions) + 0.5  # a Fibonacci half-sphere: every axis once
    polar = np.arccos(1.0 - i / directions)
    azimuth = math.pi * (1 + 5**0.5) * i
    axes = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1)
    share = (np.abs(normals @ axes.T) > math.cos(math.radians(cone_deg))).mean(axis=0)
    return axes[int(np.argmax(share))]


def _turned_to_rest(
    mesh: trimesh.Trimesh,
    down: np.ndarray,
    label: str,
    direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY,
) -> Orientation:
    down = down / np.linalg.norm(down)
    tilt = _rotation_taking(down, np.array([0.0, 0.0, -1.0]))
    turned = (tilt @ mesh.vertices.T).T
    return Orientation(align_long_axis(turned, direction_xy) @ tilt, label)


PAPER_POSE_LABEL = "wing down, cup up (paper)"


def paper_orientation(
    mesh: trimesh.Trimesh, cup: Cup | None = None, direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY
) -> Orientation | None:
    """The paper's placement read from the geometry: the iliac wing (the largest flat-ish region) laid
    on the plate with the side away from the cup down (the iliac fossa, since the acetabulum opens
    laterally), resting on the largest convex-hull face near that direction (so the bone stands on
    its rim, e.g. the iliac crest), long axis along the support lines. None when no cup is found:
    without it, which side of the wing is the fossa cannot be told."""
    cup = cup if cup is not None else find_cup(mesh)
    if cup is None:
        return None
    axis = wing_axis(mesh)
    fossa = -axis if float(np.dot(axis, cup.opening)) > 0 else axis  # down: away from the cup's mouth
    hull = mesh.convex_hull
    normals = np.asarray(hull.face_normals)
    cosines = normals @ fossa
    near = cosines > math.cos(math.radians(PAPER_POSE_CONE_DEG))
    if np.any(near):
        down = normals[int(np.argmax(np.where(near, np.asarray(hull.area_faces) * cosines, -1.0)))]
    else:
        down = fossa
    return _turned_to_rest(mesh, down, PAPER_POSE_LABEL, direction_xy)


# the side of the model (patient coordinates, LPS) that faces the bed in an axis pose
AXIS_SIDES = {
    "+X": "patient's left side",
    "-X": "patient's right side",
    "+Y": "back (posterior)",
    "-Y": "front (anterior)",
    "+Z": "upper end (superior)",
    "-Z": "lower end (inferior)",
}


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def candidate_orientations(
    mesh: trimesh.Trimesh,
    max_facets: int = 8,
    direction_xy: Sequence[float] = SUPPORT_LINE_DIRECTION_XY,
    cup: Cup | None = None,
) -> list[Orientation]:
    """Resting poses worth trying: as loaded, the paper's (when the mesh has a cup), the six axis
    directions down, and the largest hull facets down; each turned about Z so its long axis runs
    along the support lines."""
    downs: list[tuple[np.ndarray, str]] = [(np.array([0.0, 0.0, -1.0]), "as loaded")]
    paper = paper_orientation(mesh, cup, direction_xy) if cup is not None else None
    if paper is not None:
        downs.append((np.linalg.inv(paper.rotation) @ np.array([0.0, 0.0, -1.0]), PAPER_POSE_LABEL))
    for axis, name in ((0, "X"), (1, "Y"), (2, "Z")):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign
            key = f"{'+' if sign > 0 else '-'}{name}"
            downs.append((d, f"{AXIS_SIDES[key]} down ({key})"))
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
                which = "largest" if rank == 0 else f"{_ordinal(rank + 1)} largest"
                downs.append((normals[idx], f"on its {which} flat side (hull face {rank + 1})"))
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
        chosen.append(
            paper
            if label == PAPER_POSE_LABEL and paper is not None
            else _turned_to_rest(mesh, down, label, direction_xy)
        )
    return chosen


def transformed(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    """A rotated copy of ``mesh``."""
    out = mesh.copy()
    m = np.eye(4)
    m[:3, :3] = rotation
    out.apply_transform(m)
    return out


def score_geometry(
    mesh: trimesh.Trimesh,
    orientation: Orientation,
    volume: BuildVolume,
    support_angle_deg: float,
    support_everywhere: bool = True,
    layer_height_mm: float = 0.2,
    cup: Cup | None = None,
) -> GeometryScore:
    """Support area and volume the orientation needs, from the faces that overhang more than
    ``support_angle_deg`` (Cura's measure: 0 = vertical wall, 90 = flat ceiling), each supported
    down to the plate or, when support may stand everywhere, to the model below it; and with a
    ``cup``, the area of the cup that overhangs (support in the cup, or a sagging cup without it)."""
    # everything in the model's own frame with the rotation applied to the arrays (and the ray
    # direction): no rotated copy, and one ray-tracing structure for every pose of a big mesh
    rot = np.asarray(orientation.rotation, dtype=float)
    heights_all = np.asarray(mesh.vertices) @ rot[2]
    points = np.asarray(mesh.vertices) @ rot.T
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = tuple(float(v) for v in hi - lo)
    normals_z = np.asarray(mesh.face_normals) @ rot[2]
    overhang = np.degrees(np.arcsin(np.clip(-normals_z, -1.0, 1.0)))
    centres = np.asarray(mesh.triangles_center)
    heights = centres @ rot[2] - float(heights_all.min())
    needs = (overhang > support_angle_deg) & (heights > layer_height_mm)
    areas = np.asarray(mesh.area_faces)
    cup_overhang = None
    if cup is not None:
        cup_overhang = float(areas[cup.faces[needs[cup.faces]]].sum())
    if not np.any(needs):
        return GeometryScore(size[2], size, 0.0, 0.0, volume.fits(size), cup_overhang)  # type: ignore[arg-type]
    idx = np.nonzero(needs)[0]
    projected = areas[idx] * -normals_z[idx]
    down = rot.T @ np.array([0.0, 0.0, -1.0])  # the plate's "down" in the model's frame
    origins = centres[idx] + 1e-3 * down
    heights = heights[idx]
    try:
        locations, ray_idx, _ = mesh.ray.intersects_location(
            origins, np.tile(down, (len(idx), 1)), multiple_hits=False
        )
    except Exception:  # no ray engine: support to the plate everywhere
        locations, ray_idx = np.zeros((0, 3)), np.zeros(0, dtype=int)
    below = np.full(len(idx), np.nan)
    if len(ray_idx):
        below[ray_idx] = np.linalg.norm(origins[ray_idx] - locations, axis=1)
    blocked = ~np.isnan(below)
    if support_everywhere:
        heights = np.where(blocked, below, heights)
        area_mask = np.ones(len(idx), dtype=bool)
    else:  # support only from the plate: faces above the model get none
        area_mask = ~blocked
    area = float(projected[area_mask].sum())
    vol = float((projected * heights)[area_mask].sum())
    return GeometryScore(size[2], size, area, vol, volume.fits(size), cup_overhang)  # type: ignore[arg-type]


def place_on_plate(
    mesh: trimesh.Trimesh, orientation: Orientation | None, volume: BuildVolume
) -> PlacedModel:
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


def fit_by_turning(
    mesh: trimesh.Trimesh, orientation: Orientation, volume: BuildVolume, step_deg: float = 5.0
) -> Orientation | None:
    """When the footprint is too large along the support lines, the closest turn about Z that fits."""
    # the hull has the model's extents in every pose, at a fraction of the points
    hull = np.asarray(mesh.convex_hull.vertices) if len(mesh.vertices) > 1000 else np.asarray(mesh.vertices)
    base = hull @ np.asarray(orientation.rotation).T
    if volume.fits(tuple(base.max(axis=0) - base.min(axis=0))):
        return orientation
    for k in range(1, int(90 / step_deg) + 1):
        for sign in (1, -1):
            rz = _rotation_z(math.radians(sign * k * step_deg))
            pts = base @ rz.T
            size = pts.max(axis=0) - pts.min(axis=0)
            if volume.fits(tuple(size)):
                return Orientation(
                    rz @ orientation.rotation,
                    f"{orientation.label}, turned {sign * k * step_deg:+.0f} deg to fit",
                )
    return None
