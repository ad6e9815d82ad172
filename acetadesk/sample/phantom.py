"""A synthetic fractured right hemipelvis, written as a DICOM CT series, with analytic ground truth.

It is the bundled sample case and the ground truth of the filter's tests. In LPS millimetres:
- an acetabular body around a spherical cup (radius 28 mm) cut 8 mm above its centre, so the cup
  is 36 mm deep behind an opening 54 mm wide with a rim about 10 mm wide: deeper than a
  hemisphere, so neither the offset envelope nor a plain shrinkwrap can reach its floor;
- a curved iliac wing, thin in its fossa (2.6 mm) and thick at its crest (8 mm), superior and
  inferior pubic rami, the ischium with its tuberosity (leaving an obturator foramen), smoothly
  joined;
- a femoral head of radius 25.5 mm seated in the cup across a 2.5 mm cartilage gap, with neck and
  shaft; a piece of sacrum across a 3 mm sacroiliac joint;
- fracture gaps of 1, 2, 3 and 4 mm (ischium, acetabular roof, anterior and posterior wall), each a
  slab of bounded extent cut through the bone, so the hemipelvis stays in one piece;
- a cortical shell 1-3 mm thick (about 1350 HU) around cancellous bone of 150-350 HU, in soft
  tissue (40 HU) under a fat layer, air outside the body; partial volume, blur and noise as a CT.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from acetadesk.base.paths import user_data_dir
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import PatientInfo, Volume

SAMPLE_LOWER_HU = 250.0
PHANTOM_VERSION = "5"


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def sd_sphere(p: np.ndarray, c, r: float) -> np.ndarray:
    """Signed distance to a sphere."""
    return np.linalg.norm(p - np.asarray(c, dtype=float), axis=-1) - r


def sd_capsule(p: np.ndarray, a, b, r: float) -> np.ndarray:
    """Signed distance to a capsule (a segment a-b thickened by r)."""
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - r


def sd_box(p: np.ndarray, centre, axes: np.ndarray, half, rounding: float) -> np.ndarray:
    """Signed distance to a rounded box with orthonormal `axes` (rows) and half sizes `half`."""
    q = np.abs((p - np.asarray(centre, dtype=float)) @ axes.T) - (np.asarray(half) - rounding)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return outside + inside - rounding


def sd_wing(
    p: np.ndarray,
    centre,
    axes: np.ndarray,
    half_u: float,
    half_v: float,
    bend: float,
    fossa_mm: float,
    crest_mm: float,
    rounding: float,
) -> np.ndarray:
    """Distance-like field of a curved wing: thin in the middle (fossa), thick at the rim (crest).

    `axes` rows are (u: along the wing, v: up the wing, w: through it); the mid-surface bows by
    `bend` per mm^2 and the outline is a superellipse of half sizes `half_u`, `half_v`.
    """
    q = (p - np.asarray(centre, dtype=float)) @ axes.T
    u, v, w = q[..., 0], q[..., 1], q[..., 2]
    mid = -bend * (u * u + 0.5 * v * v)
    slope = np.sqrt(1.0 + (2 * bend * u) ** 2 + (bend * v) ** 2)
    r = (np.abs(u / half_u) ** 2.5 + np.abs(v / half_v) ** 2.5) ** (1 / 2.5)
    rim = np.clip((r - 0.7) / 0.3, 0.0, 1.0)
    low = np.clip((-v - 20.0) / 25.0, 0.0, 1.0)  # thickening down towards the acetabulum
    thickness = fossa_mm + (crest_mm - fossa_mm) * rim * rim * (3 - 2 * rim) + 6.0 * low
    a = (np.abs(w - mid) - 0.5 * thickness) / slope + rounding
    b = (r - 1.0) * min(half_u, half_v) + rounding
    outside = np.sqrt(np.maximum(a, 0.0) ** 2 + np.maximum(b, 0.0) ** 2)
    return outside + np.minimum(np.maximum(a, b), 0.0) - rounding


def smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: joins two solids with a fillet of about k mm."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


@dataclass(frozen=True)
class FractureGap:
    """A fracture gap: a slab of `width_mm` through the bone, limited to a disc of `radius_mm`."""

    name: str
    width_mm: float
    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    radius_mm: float

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Signed distance to the gap's slab (negative inside the gap)."""
        n = np.asarray(self.normal)
        rel = p - np.asarray(self.centre)
        along = rel @ n
        radial = np.linalg.norm(rel - along[..., None] * n, axis=-1)
        return np.maximum(np.abs(along) - self.width_mm / 2, radial - self.radius_mm)


@dataclass(frozen=True)
class ContactFracture:
    """A fracture through the whole bone along a plane: a gap of `gap_mm` everywhere except over a
    contact patch (a disc of `patch_radius_mm` around `patch_centre`) where the fragments are
    pressed together with no gap at all. The fragment beyond the plane (along `normal`) is `label`."""

    name: str
    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    gap_mm: float
    patch_centre: tuple[float, float, float]
    patch_radius_mm: float
    label: int
    within: ContactFracture | None = None
    """When set, this fracture splits only the fragment beyond `within` (its gap stops there)."""

    def side(self, p: np.ndarray) -> np.ndarray:
        """Signed distance to the fracture plane (positive on the `label` side)."""
        return (p - np.asarray(self.centre)) @ _unit(self.normal)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Signed distance to the gap (negative inside it; the contact patch is no gap)."""
        n = _unit(self.normal)
        rel = p - np.asarray(self.patch_centre)
        radial = np.linalg.norm(rel - (rel @ n)[..., None] * n, axis=-1)
        gap = np.maximum(np.abs(self.side(p)) - self.gap_mm / 2, self.patch_radius_mm - radial)
        return gap if self.within is None else np.maximum(gap, -self.within.side(p))


def contact_fractures() -> tuple[ContactFracture, ...]:
    """Two contact fractures giving three fragments: the iliac wing broken off above the hip
    (fragment 2) and its posterior half broken off that (fragment 3), each pressed onto its
    neighbour over a patch with a 1 mm gap elsewhere."""
    wing = ContactFracture(
        "iliac wing", (-70.0, 0.0, 46.0), (0.25, 0.1, 1.0), 1.0, (-68.0, 10.0, 46.4), 7.0, 2
    )
    posterior = ContactFracture(
        "posterior wing", (-67.0, 15.0, 80.0), (0.0, 1.0, 0.1), 1.0, (-67.0, 15.0, 75.0), 5.0, 3, within=wing
    )
    return (wing, posterior)


@dataclass
class PhantomGeometry:
    """The analytic anatomy of the phantom (all distances in mm, LPS)."""

    cup_centre: np.ndarray = field(default_factory=lambda: np.array([-85.0, -5.0, 0.0]))
    cup_axis: np.ndarray = field(default_factory=lambda: _unit([-0.75, -0.35, -0.55]))
    cup_radius: float = 28.0
    rim_height: float = 8.0
    head_radius: float = 25.5
    cortex_min_mm: float = 1.0
    cortex_max_mm: float = 3.0
    si_gap_mm: float = 3.0
    """Width of the sacroiliac joint space."""
    head_shift_mm: float = 0.0
    """How far the femoral head is pushed into the cup (towards its floor): more than the cartilage
    gap (cup_radius - head_radius) makes it touch the cup over a patch, as in a central fracture."""
    contacts: tuple[ContactFracture, ...] = ()
    """Fractures through the whole bone whose fragments touch over a patch (see `contact_fractures`)."""

    def __post_init__(self) -> None:
        c, a = self.cup_centre, self.cup_axis
        up = _unit([0.25, 0.0, 1.0])
        ap = _unit(np.cross(up, [1.0, 0.0, 0.0]))
        self.ilium_axes = np.stack([ap, up, np.cross(ap, up)])
        self.ilium_centre = c + np.array([18.0, 12.0, 62.0])
        post = _unit(np.array([0.0, 1.0, 0.0]) - a[1] * a)
        tan = np.cross(a, post)
        sup = _unit(np.array([0.0, 0.0, 1.0]) - a[2] * a)
        self.ischium = (c + np.array([0.0, 18.0, -22.0]), np.array([-78.0, 28.0, -70.0]), 12.0)
        isch_axis = _unit(self.ischium[1] - self.ischium[0])
        self.gaps = (
            FractureGap(
                "ischium 1 mm", 1.0, tuple(0.5 * (self.ischium[0] + self.ischium[1])), tuple(isch_axis), 16.0
            ),
            FractureGap("acetabular roof 2 mm", 2.0, tuple(c + 32.0 * sup), tuple(np.cross(a, sup)), 20.0),
            FractureGap("anterior wall 3 mm", 3.0, tuple(c - 32.0 * post), tuple(tan), 20.0),
            FractureGap("posterior wall 4 mm", 4.0, tuple(c + 32.0 * post), tuple(tan), 22.0),
        )
        self.neck_end = c + 48.0 * _unit(a + np.array([0.0, 0.0, -0.35]))

    # --- the solids -------------------------------------------------------------------------
    def hemipelvis_intact(self, p: np.ndarray) -> np.ndarray:
        """The hemipelvis before fracture gaps are cut (cup included)."""
        c, a = self.cup_centre, self.cup_axis
        body = np.maximum(sd_sphere(p, c - 6.0 * a, 40.0), (p - c) @ a - self.rim_height)
        ilium = sd_wing(p, self.ilium_centre, self.ilium_axes, 58.0, 50.0, 0.003, 2.6, 8.0, 2.0)
        sup_ramus = sd_capsule(p, c + np.array([15.0, -20.0, -12.0]), [-12.0, -55.0, -30.0], 9.0)
        pubis = sd_box(p, [-10.0, -55.0, -40.0], np.eye(3), (8.0, 10.0, 16.0), 4.0)
        ischium = sd_capsule(p, *self.ischium)
        tuberosity = sd_sphere(p, [-78.0, 30.0, -76.0], 14.0)
        inf_ramus = sd_capsule(p, [-70.0, 22.0, -82.0], [-12.0, -52.0, -52.0], 7.0)
        bone = body
        for part in (ilium, sup_ramus, pubis, ischium, tuberosity, inf_ramus):
            bone = smooth_union(bone, part, 6.0)
        return np.maximum(bone, -sd_sphere(p, c, self.cup_radius))

    def hemipelvis(self, p: np.ndarray) -> np.ndarray:
        """Signed distance-like field of the fractured hemipelvis (negative inside bone)."""
        bone = self.hemipelvis_intact(p)
        cuts: tuple[FractureGap | ContactFracture, ...] = (*self.gaps, *self.contacts)
        for gap in cuts:
            bone = np.maximum(bone, -gap.sdf(p))
        return bone

    def fragment_of(self, p: np.ndarray) -> np.ndarray:
        """Fragment label of each point by the contact fractures' planes (1 = main fragment)."""
        out = np.ones(p.shape[:-1], dtype=np.uint8)
        for c in self.contacts:
            parent = 1 if c.within is None else c.within.label
            out = np.where((out == parent) & (c.side(p) > 0), np.uint8(c.label), out)
        return out

    def femur(self, p: np.ndarray, hemipelvis: np.ndarray | None = None) -> np.ndarray:
        """The femoral head, neck and upper shaft, kept at least the cartilage gap from the pelvis."""
        shift = -self.head_shift_mm * self.cup_axis
        c = self.cup_centre + shift
        head = sd_sphere(p, c, self.head_radius)
        neck = sd_capsule(p, c, self.neck_end + shift, 15.0)
        shaft = sd_capsule(
            p, self.neck_end + shift, self.neck_end + shift + np.array([8.0, 0.0, -70.0]), 14.0
        )
        femur = smooth_union(smooth_union(head, neck, 4.0), shaft, 8.0)
        hp = self.hemipelvis_intact(p) if hemipelvis is None else hemipelvis
        clearance = max(self.cup_radius - self.head_radius - self.head_shift_mm, 0.0)
        return np.maximum(femur, -(hp - clearance))

    def screw(self, p: np.ndarray) -> np.ndarray:
        """A 6.5 mm screw from below the greater trochanter up the femoral neck into the head."""
        shift = -self.head_shift_mm * self.cup_axis
        tip = self.cup_centre + shift + 8.0 * self.cup_axis
        axis = _unit(self.neck_end - self.cup_centre)
        return sd_capsule(p, tip, tip + 75.0 * axis, 3.25)

    def sacrum(self, p: np.ndarray, hemipelvis: np.ndarray | None = None) -> np.ndarray:
        """A piece of sacrum beside the ilium, across a 3 mm sacroiliac joint."""
        hp = self.hemipelvis_intact(p) if hemipelvis is None else hemipelvis
        block = sd_box(p, [-14.0, 42.0, 58.0], np.eye(3), (17.0, 22.0, 34.0), 6.0)
        return np.maximum(block, -(hp - self.si_gap_mm))

    def cortex_thickness(self, p: np.ndarray) -> np.ndarray:
        """Cortical thickness, varying smoothly between 1 and 3 mm."""
        w = np.sin(p[..., 0] / 17.0) * np.cos(p[..., 1] / 23.0) * np.sin(p[..., 2] / 19.0 + 0.7)
        mid = 0.5 * (self.cortex_min_mm + self.cortex_max_mm)
        return mid + 0.5 * (self.cortex_max_mm - self.cortex_min_mm) * w

    # --- landmarks for tests -----------------------------------------------------------------
    @property
    def cup_floor(self) -> np.ndarray:
        """The deepest point of the cup's floor."""
        return self.cup_centre - self.cup_radius * self.cup_axis

    @property
    def seed(self) -> np.ndarray:
        """A point inside the iliac wing (seed for keeping the hemipelvis)."""
        return self.ilium_centre.copy()


@dataclass
class PhantomSpec:
    """Grid and scanner model of the phantom CT."""

    spacing: tuple[float, float, float] = (0.75, 0.75, 1.0)
    x_range: tuple[float, float] = (-150.0, 30.0)
    y_range: tuple[float, float] = (-90.0, 90.0)
    z_range: tuple[float, float] = (-110.0, 118.0)
    noise_hu: float = 15.0
    blur_mm: float = 0.35
    seed: int = 20201
    geometry: PhantomGeometry = field(default_factory=PhantomGeometry)
    screw: bool = False
    """A metal screw (3000 HU) in the femoral neck, with streaks across its slices."""


def _tissue_hu(
    p: np.ndarray, bone: np.ndarray, geo: PhantomGeometry, voxel: float, rng_field: np.ndarray
) -> np.ndarray:
    """HU of every point, before blur and noise."""
    r = np.sqrt((p[..., 0] / 140.0) ** 2 + (p[..., 1] / 105.0) ** 2)
    hu = np.where(r <= 1.0, 40.0, -1000.0)
    hu = np.where((r > 0.86) & (r <= 1.0), -95.0, hu)  # subcutaneous fat
    occ = np.clip(0.5 - bone / voxel, 0.0, 1.0)  # partial volume across one voxel
    t = geo.cortex_thickness(p)
    cortex = np.clip(0.5 + (bone + t) / 0.6, 0.0, 1.0)
    cancellous = 250.0 + 95.0 * rng_field
    bone_hu = cortex * 1350.0 + (1.0 - cortex) * cancellous
    return hu * (1.0 - occ) + bone_hu * occ


def _with_screw(hu: np.ndarray, p: np.ndarray, geo: PhantomGeometry) -> np.ndarray:
    """Metal where the screw is, and streaks (bright and dark rays) across the slices it crosses."""
    d = geo.screw(p)
    hu = np.where(d < 0, 3000.0, hu).astype(np.float32)
    tip = geo.cup_centre - geo.head_shift_mm * geo.cup_axis + 8.0 * geo.cup_axis
    rel = p - tip
    axis = _unit(geo.neck_end - geo.cup_centre)
    angle = np.arctan2(rel[..., 1], rel[..., 0])
    near = np.exp(-np.maximum(d, 0.0) / 25.0) * (np.abs(rel @ axis - 37.0) < 40.0)
    streak = 350.0 * np.cos(9.0 * angle) * near * (d >= 0)
    return (hu + streak).astype(np.float32)


def phantom_parts(spec: PhantomSpec | None = None) -> np.ndarray:
    """Truth for separation tests: uint8 [k, j, i] with 1 hemipelvis, 2 femur, 3 sacrum, 0 none."""
    spec = spec or PhantomSpec()
    geo = spec.geometry
    sx, sy, sz = spec.spacing
    xs = np.arange(spec.x_range[0], spec.x_range[1], sx)
    ys = np.arange(spec.y_range[0], spec.y_range[1], sy)
    zs = np.arange(spec.z_range[0], spec.z_range[1], sz)
    out = np.zeros((len(zs), len(ys), len(xs)), dtype=np.uint8)
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    for k0 in range(0, len(zs), 16):
        z = zs[k0 : k0 + 16]
        p = np.stack(np.broadcast_arrays(xx[None], yy[None], z[:, None, None]), axis=-1)
        intact = geo.hemipelvis_intact(p)
        hp = intact
        cuts: tuple[FractureGap | ContactFracture, ...] = (*geo.gaps, *geo.contacts)
        for gap in cuts:
            hp = np.maximum(hp, -gap.sdf(p))
        fields = np.stack([hp, geo.femur(p, intact), geo.sacrum(p, intact)])
        out[k0 : k0 + len(z)] = np.where(fields.min(axis=0) < 0, fields.argmin(axis=0) + 1, 0)
    return out


def phantom_fragments(spec: PhantomSpec | None = None) -> np.ndarray:
    """Truth for fragment tests: uint8 [k, j, i], the hemipelvis' fragment label (0 elsewhere)."""
    spec = spec or PhantomSpec()
    geo = spec.geometry
    sx, sy, sz = spec.spacing
    xs = np.arange(spec.x_range[0], spec.x_range[1], sx)
    ys = np.arange(spec.y_range[0], spec.y_range[1], sy)
    zs = np.arange(spec.z_range[0], spec.z_range[1], sz)
    parts = phantom_parts(spec)
    out = np.zeros(parts.shape, dtype=np.uint8)
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    for k0 in range(0, len(zs), 16):
        z = zs[k0 : k0 + 16]
        p = np.stack(np.broadcast_arrays(xx[None], yy[None], z[:, None, None]), axis=-1)
        sl = slice(k0, k0 + len(z))
        out[sl] = np.where(parts[sl] == 1, geo.fragment_of(p), 0)
    return out


def make_phantom(spec: PhantomSpec | None = None, task: Task | None = None) -> Volume:
    """The phantom CT as a Volume (int16 HU, LPS, axis-aligned)."""
    return _build(spec or PhantomSpec(), task, truth=False)[0]


def phantom_with_truth(
    spec: PhantomSpec | None = None, task: Task | None = None
) -> tuple[Volume, np.ndarray, np.ndarray]:
    """The phantom CT, its `phantom_parts` and its `phantom_fragments`, from one evaluation of the
    shapes (the same values as the three calls, in about half the time: the shapes are the cost)."""
    vol, parts, fragments = _build(spec or PhantomSpec(), task, truth=True)
    assert parts is not None and fragments is not None
    return vol, parts, fragments


def _build(
    spec: PhantomSpec, task: Task | None, truth: bool
) -> tuple[Volume, np.ndarray | None, np.ndarray | None]:
    """The CT, and with `truth` the part and fragment labels of the same points."""
    task = task or Task()
    geo = spec.geometry
    sx, sy, sz = spec.spacing
    xs = np.arange(spec.x_range[0], spec.x_range[1], sx)
    ys = np.arange(spec.y_range[0], spec.y_range[1], sy)
    zs = np.arange(spec.z_range[0], spec.z_range[1], sz)
    rng = np.random.default_rng(spec.seed)
    # smooth random field for cancellous density, in [-1, 1]
    coarse = ndimage.gaussian_filter(
        rng.standard_normal((len(zs) // 8 + 2, len(ys) // 8 + 2, len(xs) // 8 + 2)), 1.0
    )
    coarse /= np.abs(coarse).max() + 1e-9
    jj8, ii8 = np.meshgrid(np.arange(len(ys)) / 8.0, np.arange(len(xs)) / 8.0, indexing="ij")

    def cancellous_field(a: int, b: int) -> np.ndarray:
        kk8 = np.broadcast_to(np.arange(a, b)[:, None, None] / 8.0, (b - a, *jj8.shape))
        coords = np.stack([kk8, np.broadcast_to(jj8, kk8.shape), np.broadcast_to(ii8, kk8.shape)])
        return ndimage.map_coordinates(coarse, coords, order=1).astype(np.float32)

    out = np.empty((len(zs), len(ys), len(xs)), dtype=np.int16)
    parts = np.zeros(out.shape, dtype=np.uint8) if truth else None
    fragments = np.zeros(out.shape, dtype=np.uint8) if truth else None
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    voxel = float(np.mean(spec.spacing))
    sigma = [spec.blur_mm / s for s in (sz, sy, sx)]
    halo = int(np.ceil(4 * sigma[0])) if spec.blur_mm > 0 else 0
    chunk = 16
    for k0 in range(0, len(zs), chunk):  # slabs with a halo for the blur: memory stays flat
        k1 = min(len(zs), k0 + chunk)
        a, b = max(0, k0 - halo), min(len(zs), k1 + halo)
        z = zs[a:b]
        p = np.stack(np.broadcast_arrays(xx[None], yy[None], z[:, None, None]), axis=-1)
        hp_intact = geo.hemipelvis_intact(p)
        hp = hp_intact
        cuts: tuple[FractureGap | ContactFracture, ...] = (*geo.gaps, *geo.contacts)
        for gap in cuts:
            hp = np.maximum(hp, -gap.sdf(p))
        femur, sacrum = geo.femur(p, hp_intact), geo.sacrum(p, hp_intact)
        bone = np.minimum(np.minimum(hp, femur), sacrum)
        if parts is not None and fragments is not None:  # as phantom_parts, phantom_fragments do
            inner = slice(k0 - a, k0 - a + (k1 - k0))
            fields = np.stack([hp[inner], femur[inner], sacrum[inner]])
            parts[k0:k1] = np.where(fields.min(axis=0) < 0, fields.argmin(axis=0) + 1, 0)
            fragments[k0:k1] = np.where(parts[k0:k1] == 1, geo.fragment_of(p[inner]), 0)
        hu = _tissue_hu(p, bone, geo, voxel, cancellous_field(a, b)).astype(np.float32)
        if spec.screw:
            hu = _with_screw(hu, p, geo)
        if spec.blur_mm > 0:
            hu = ndimage.gaussian_filter(hu, sigma, mode="nearest")
        hu = hu[k0 - a : k0 - a + (k1 - k0)]
        hu += rng.normal(0.0, spec.noise_hu, hu.shape).astype(np.float32)
        out[k0:k1] = np.clip(np.rint(hu), -1024, 3071)
        task.report("Building the phantom", k1 / len(zs))
    vol = Volume(
        out,
        spacing=(sx, sy, sz),
        origin=(float(xs[0]), float(ys[0]), float(zs[0])),
        direction=np.eye(3),
        source="AcetaDesk phantom",
    )
    vol.patient = PatientInfo(
        name="PHANTOM^HEMIPELVIS",
        patient_id="ACETA-0001",
        birth_date="19700101",
        study_date="20261214",
        study_description="Synthetic fractured hemipelvis",
        series_description="Phantom CT 0.75 mm",
        modality="CT",
    )
    return vol, parts, fragments


def write_phantom_case(folder: str | Path, spec: PhantomSpec | None = None, task: Task | None = None) -> Path:
    """Write the phantom as a DICOM CT series into `folder`; returns the folder."""
    from acetadesk.imaging.dicom_write import write_dicom_series

    folder = Path(folder)
    vol = make_phantom(spec, task)
    write_dicom_series(
        vol,
        folder,
        vol.patient,
        "Phantom CT 0.75 mm",
        study_description="Synthetic fractured hemipelvis",
        anonymize=False,
        overwrite=True,
        task=task,
    )
    (folder / "README.txt").write_text(
        "AcetaDesk sample case: a synthetic fractured right hemipelvis (no real patient).\n"
        f"Threshold {SAMPLE_LOWER_HU:g} HU; seed point (LPS mm) "
        f"{tuple(round(float(v), 1) for v in PhantomGeometry().seed)}.\n"
    )
    (folder / ".complete").write_text(PHANTOM_VERSION)
    return folder


def sample_case_dir(task: Task | None = None) -> Path:
    """The bundled sample case (DICOM folder), generated into the user data folder on first use."""
    folder = user_data_dir() / "sample-case" / f"phantom-v{PHANTOM_VERSION}"
    marker = folder / ".complete"
    if not (marker.is_file() and marker.read_text() == PHANTOM_VERSION):
        write_phantom_case(folder, task=task)
    return folder


_seed = PhantomGeometry().seed
SAMPLE_SEED_MM: tuple[float, float, float] = (float(_seed[0]), float(_seed[1]), float(_seed[2]))
