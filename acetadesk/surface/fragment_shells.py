"""One watertight shell per fracture fragment, with a clearance between the bodies.

Each fragment's segmented model M_k is the blurred fragment mask cut back from the bisector between
it and every other fragment by half the clearance (plus a margin for the smoothing and the remesh),
so that M_k and M_j lie at least the clearance apart even where the fragments touch; the paper's
filter then runs on each M_k as on a whole hemipelvis (its outer surface stays on M_k, open at
its own gaps). The bodies are exported as one STL, one STL per fragment, or a 3MF with one named,
coloured object per fragment.

The clearance default was measured from CuraEngine's G-code (UM2+ paper profile, 0.4 mm nozzle;
`bench/bench_fragments.py --clearance`): two bodies come out as separate islands in every layer
from a gap of 0.05 mm (their paths then lie gap + 0.4 mm apart); below that (0.02 mm) the slicer
fuses them. The default leaves a full line width of air between the bodies' plastic.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyvista as pv
from scipy import ndimage
from scipy.spatial import cKDTree

from acetadesk.base.errors import FilterError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.surface.coverage import Coverage, measure_coverage
from acetadesk.surface.mesh import faces_of, make_mesh, orient_outward, smooth_windowed_sinc
from acetadesk.surface.pipeline import FilterParameters, FilterResult, SurfaceFilter

DEFAULT_CLEARANCE_MM = 0.4
SLICER_FUSES_BELOW_MM = 0.05
"""Measured: CuraEngine keeps two bodies apart in every layer from this gap up."""
MARGIN_MM = 0.15
"""Extra cut back per side: the smoothing and the filter's remesh move the surface by about this."""
MAX_CLEARANCE_MM = 5.0


@dataclass
class FragmentBody:
    """The shell of one fragment."""

    label: int
    name: str
    colour: tuple[int, int, int]
    segmented: pv.PolyData
    result: FilterResult
    own_area_share: float = 0.0
    """Share of the shell's area whose nearest bone is its own fragment."""

    @property
    def shell(self) -> pv.PolyData:
        """The printable shell."""
        return self.result.shell


@dataclass
class FragmentShells:
    """Every fragment's shell, the clearance asked for and the gaps measured between the bodies."""

    bodies: list[FragmentBody]
    clearance_mm: float
    gaps_mm: dict[str, float] = field(default_factory=dict)
    """Smallest distance between each pair of bodies that come within 5 mm ('1-2': 0.43)."""
    timings_s: dict[str, float] = field(default_factory=dict)
    coverage: Coverage | None = None
    """How much of the whole bone's outer surface the bodies together cover (`coverage.py`)."""

    @property
    def min_gap_mm(self) -> float:
        """The smallest distance between two bodies (inf for one body or none close)."""
        return min(self.gaps_mm.values(), default=float("inf"))

    def combined(self) -> pv.PolyData:
        """All bodies in one mesh (their relative positions kept: printed in place)."""
        return _joined([b.shell for b in self.bodies])

    def report(self) -> dict:
        """Plain data: per body its checks and share of area, the gaps, the clearance."""
        return {
            "clearance_mm": self.clearance_mm,
            "min_gap_mm": None if not self.gaps_mm else round(self.min_gap_mm, 3),
            "gaps_mm": {k: round(v, 3) for k, v in self.gaps_mm.items()},
            "bodies": [
                {
                    "label": b.label,
                    "name": b.name,
                    "colour": list(b.colour),
                    "own_area_share": round(b.own_area_share, 4),
                    "checks": b.result.checks.as_dict() if b.result.checks else None,
                    "volume_mm3": round(float(b.shell.volume), 1),
                }
                for b in self.bodies
            ],
            "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()},
            "coverage": self.coverage.as_dict() if self.coverage is not None else None,
        }


def check_clearance(clearance_mm: float) -> None:
    """Refuse a clearance the slicer would fuse, or one that eats the fragments."""
    if not np.isfinite(clearance_mm) or not SLICER_FUSES_BELOW_MM <= clearance_mm <= MAX_CLEARANCE_MM:
        raise FilterError(
            f"--clearance must be between {SLICER_FUSES_BELOW_MM:g} mm (below, CuraEngine fuses the "
            f"bodies) and {MAX_CLEARANCE_MM:g} mm (got {clearance_mm:g})"
        )


def fragment_surface(
    labels: np.ndarray, label: int, reference: Volume, clearance_mm: float, smoothing_voxels: float = 0.6
) -> pv.PolyData:
    """The closed surface of fragment `label`, kept clearance/2 (+ margin) off every other fragment."""
    mine = labels == label
    kji = np.argwhere(mine)
    if kji.size == 0:
        raise FilterError(f"fragment {label} holds no voxel; split the bone again")
    spacing = np.asarray(reference.spacing[::-1], dtype=float)
    pad = 3 + int(np.ceil((clearance_mm + 2.0) / spacing.min()))
    lo = np.maximum(kji.min(axis=0) - pad, 0)
    hi = np.minimum(kji.max(axis=0) + 1 + pad, labels.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    sub_labels = labels[box]
    sub = np.zeros(tuple(hi - lo + 6), dtype=np.float32)
    inner = (slice(3, -3),) * 3
    sub[inner] = sub_labels == label
    field = ndimage.gaussian_filter(sub, smoothing_voxels, mode="constant") - 0.5
    others = (sub_labels > 0) & (sub_labels != label)
    if others.any():
        other_pad = np.zeros(sub.shape, dtype=bool)
        other_pad[inner] = others
        to_mine = ndimage.distance_transform_edt(sub < 0.5, sampling=spacing)
        to_other = ndimage.distance_transform_edt(~other_pad, sampling=spacing)
        bisector = 0.5 * (to_other - to_mine)  # mm, positive on this fragment's side
        keep_off = 0.5 * clearance_mm + MARGIN_MM
        field = np.minimum(field, 0.5 * (bisector - keep_off).astype(np.float32))
    origin = lo - 3
    grid = pv.ImageData(dimensions=field.shape[::-1], origin=tuple(float(v) for v in origin[::-1]))
    grid.point_data["m"] = field.ravel(order="C")
    surf = grid.contour(
        [0.0], scalars="m", method="flying_edges", compute_normals=False, compute_scalars=False
    )
    if surf.n_points == 0:
        raise FilterError(f"fragment {label} is too thin to make a surface at this clearance")
    surf = smooth_windowed_sinc(surf, 0.1)
    pts = reference.index_to_physical(np.asarray(surf.points))
    return orient_outward(make_mesh(pts, faces_of(surf)))


def own_region(
    labels: np.ndarray, label: int, reference: Volume, clearance_mm: float, extra_mm: float = 0.0
) -> pv.PolyData | None:
    """The closed region of space where fragment `label`'s body may lie: clearance/2 + MARGIN_MM on
    its side of the bisector with every other fragment (where its model M_k was cut), i.e. where
    d_others - d_mine >= clearance + 2 MARGIN_MM. Two such regions lie at least the clearance apart
    by the triangle inequality (the margin takes the grid's interpolation error: 0.09 mm on 001_LI
    without it), so bodies cut to them do too. None when no other fragment is near."""
    mine = labels == label
    kji = np.argwhere(mine)
    spacing = np.asarray(reference.spacing[::-1], dtype=float)
    pad = 3 + int(np.ceil((clearance_mm + 4.0) / spacing.min()))
    lo = np.maximum(kji.min(axis=0) - pad, 0)
    hi = np.minimum(kji.max(axis=0) + 1 + pad, labels.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    sub_labels = labels[box]
    others = (sub_labels > 0) & (sub_labels != label)
    if not others.any():
        return None
    to_mine = ndimage.distance_transform_edt(sub_labels != label, sampling=spacing)
    to_other = ndimage.distance_transform_edt(~others, sampling=spacing)
    field = np.full(tuple(hi - lo + 2), -1.0, dtype=np.float32)  # closed at the box's border
    level = clearance_mm + 2 * MARGIN_MM + 2 * REGION_INSET_MM + extra_mm
    field[(slice(1, -1),) * 3] = (to_other - to_mine) - level
    origin = lo - 1
    grid = pv.ImageData(dimensions=field.shape[::-1], origin=tuple(float(v) for v in origin[::-1]))
    grid.point_data["r"] = field.ravel(order="C")
    surf = grid.contour(
        [0.0], scalars="r", method="flying_edges", compute_normals=False, compute_scalars=False
    )
    if surf.n_points == 0:
        return None
    pts = reference.index_to_physical(np.asarray(surf.points))
    return orient_outward(make_mesh(pts, faces_of(surf)))


REGION_INSET_MM = 0.05
"""The region's border lies this much inside the model's own cut: a boolean along a surface it
nearly coincides with leaves slivers (self-intersecting edges on 001_LI)."""
SIMPLIFY_MM = 0.005
"""manifold3d's simplification of the cut body: collapses what lies within 5 um of its planes."""
GAP_ROUNDS = 3
"""Cuts tried per body: a pair measured closer than the clearance is cut again, deeper by the
shortfall (the regions' contours follow the voxel grid: up to a few tenths of a mm off at kinks)."""


CUT_INSETS_MM = (0.0, 0.015, 0.03, 0.045)
"""The region's border moved inwards by these, one after the other, while the cut body still has a
self-intersecting edge: where the border meets the shell at a grazing angle, the boolean's result
there changes from one tenth of a voxel to the next (on 001_LI, 1 crossing at 0, none 0.015 mm in).
Inwards only: the bodies can only move further apart."""


def cut_to_region(shell: pv.PolyData, region: pv.PolyData, inset_mm: float = 0.0) -> pv.PolyData | None:
    """The shell intersected with its region, its border `inset_mm` inwards (manifold3d: a closed,
    manifold result), or None when the boolean cannot run (an input it does not take as manifold)."""
    import manifold3d as m3d

    if inset_mm:
        normals = region.compute_normals(point_normals=True, cell_normals=False, auto_orient_normals=True)
        region = make_mesh(
            np.asarray(region.points) - inset_mm * np.asarray(normals.point_data["Normals"]), faces_of(region)
        )

    def solid(mesh: pv.PolyData) -> m3d.Manifold:
        return m3d.Manifold(
            m3d.Mesh64(
                vert_properties=np.asarray(mesh.points, dtype=np.float64),
                tri_verts=faces_of(mesh).astype(np.uint64),
            )
        )

    a, b = solid(shell), solid(region)
    if a.status() != m3d.Error.NoError or b.status() != m3d.Error.NoError:
        return None
    out = (a ^ b).remove_degenerates().simplify(SIMPLIFY_MM).to_mesh64()  # slivers of the cut gone
    pts = np.asarray(out.vert_properties)[:, :3].astype(float)
    return make_mesh(pts, np.asarray(out.tri_verts, dtype=np.int64))


def filter_fragments(
    fragments,
    reference: Volume,
    parameters: FilterParameters | None = None,
    clearance_mm: float = DEFAULT_CLEARANCE_MM,
    task: Task | None = None,
) -> FragmentShells:
    """Run the surface filter on every fragment of a `FragmentSet`; measure shares and gaps."""
    check_clearance(clearance_mm)
    task = task or Task()
    params = parameters or FilterParameters()
    params.validate()
    timings: dict[str, float] = {}
    bodies = []
    uncut: dict[int, pv.PolyData] = {}
    n = max(fragments.count, 1)
    for i, frag in enumerate(fragments.fragments):
        t0 = time.perf_counter()
        m = fragment_surface(fragments.labels, frag.label, reference, clearance_mm)
        sub = Task(_prefixed(task, f"fragment {i + 1}/{n}"), task.cancel)
        # the closed wrap is kept until the coverage has told why bone is uncovered
        result = SurfaceFilter(params, keep_intermediates=("wrapped",)).run(m, sub)
        uncut[frag.label] = result.shell
        _keep_to_own_region(result, uncut[frag.label], fragments.labels, frag.label, reference, clearance_mm)
        bodies.append(FragmentBody(frag.label, frag.name, frag.colour, m, result))
        timings[f"fragment_{frag.label}"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gaps = body_gaps([b.shell for b in bodies], [b.label for b in bodies])
    extra = dict.fromkeys(uncut, 0.0)
    for _round in range(GAP_ROUNDS - 1):
        short = {k: v for k, v in gaps.items() if v < clearance_mm}
        if not short:
            break
        for pair, gap in short.items():
            for label in (int(v) for v in pair.split("-")):
                extra[label] = max(extra[label], 2 * (clearance_mm - gap) + 0.1)
        for b in bodies:
            if any(str(b.label) in pair.split("-") for pair in short):
                _keep_to_own_region(
                    b.result,
                    uncut[b.label],
                    fragments.labels,
                    b.label,
                    reference,
                    clearance_mm,
                    extra[b.label],
                )
        gaps = body_gaps([b.shell for b in bodies], [b.label for b in bodies])
    _own_area_shares(bodies, fragments.labels, reference)
    timings["measure"] = time.perf_counter() - t0
    shells = FragmentShells(bodies, clearance_mm, gaps, timings)
    if bodies:
        t0 = time.perf_counter()
        task.report("coverage", 0.0)
        shells.coverage = bodies_coverage(shells, fragments.labels > 0, reference)
        timings["coverage"] = time.perf_counter() - t0
    for b in bodies:
        b.result.intermediates = {}
    return shells


def bodies_coverage(shells: FragmentShells, bone: np.ndarray, reference: Volume) -> Coverage:
    """The coverage of the whole bone (every fragment's voxels) by the bodies together, as the
    single shell's (`coverage.measure_coverage`): the gaps between the fragments are narrower than the
    closing, so their faces are not outer surface; why bone is uncovered is told against the bodies'
    closed wraps together (each run's, when it kept it)."""
    wraps = [b.result.intermediates.get("wrapped") for b in shells.bodies]
    wrap = _joined([w for w in wraps if w is not None]) if all(w is not None for w in wraps) else None
    return measure_coverage(
        bone, reference, shells.combined(), _joined([b.segmented for b in shells.bodies]), wrap
    )


def _joined(meshes: list[pv.PolyData]) -> pv.PolyData:
    """Triangle meshes as one (no merging)."""
    pts, faces, offset = [], [], 0
    for m in meshes:
        pts.append(np.asarray(m.points))
        faces.append(faces_of(m) + offset)
        offset += m.n_points
    return make_mesh(np.concatenate(pts), np.concatenate(faces))


def _keep_to_own_region(
    result: FilterResult,
    shell: pv.PolyData,
    labels: np.ndarray,
    label: int,
    reference: Volume,
    clearance_mm: float,
    extra_mm: float = 0.0,
) -> None:
    """Cut the body to its own region: the filter keeps shell up to its gap G (1 mm) off the model,
    enough to reach into the clearance where the fragments touch (0.06 mm apart on 001_LI
    without this cut). The checks are made again on the cut body."""
    from acetadesk.surface.checks import check_shell

    region = own_region(labels, label, reference, clearance_mm, extra_mm)
    if region is None:
        return
    best = None
    for inset in CUT_INSETS_MM:
        cut = cut_to_region(shell, region, inset)
        if cut is None or cut.n_points == 0:
            return
        checks = check_shell(cut)
        if best is None or checks.self_intersections < best[1].self_intersections:
            best = (cut, checks)
        if checks.self_intersections == 0:
            break
    assert best is not None
    result.shell, result.checks = best


def _prefixed(task: Task, prefix: str):
    def report(stage: str, fraction: float) -> None:
        task.progress(f"{prefix}: {stage}", fraction)

    return report


def _own_area_shares(bodies: list[FragmentBody], labels: np.ndarray, reference: Volume) -> None:
    """Each body's share of area whose nearest labelled voxel is its own fragment."""
    lab = labels > 0
    rim = lab & ~ndimage.binary_erosion(lab)
    kji = np.argwhere(rim)
    pts = reference.index_to_physical(kji[:, ::-1].astype(float))
    tree = cKDTree(pts)
    rim_labels = labels[tuple(kji.T)]
    for b in bodies:
        shell = b.shell
        f = faces_of(shell)
        p = np.asarray(shell.points)
        centres = p[f].mean(axis=1)
        area = 0.5 * np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1)
        _, idx = tree.query(centres)
        own = rim_labels[idx] == b.label
        b.own_area_share = float(area[own].sum() / max(area.sum(), 1e-12))


def body_gaps(shells: list[pv.PolyData], labels: list[int], near_mm: float = 5.0) -> dict[str, float]:
    """Smallest distance between every pair of bodies whose boxes come within `near_mm`."""
    from acetadesk.surface.queries import ClosestPoints

    out: dict[str, float] = {}
    for a in range(len(shells)):
        tree = None
        for b in range(a + 1, len(shells)):
            ba, bb = np.asarray(shells[a].bounds), np.asarray(shells[b].bounds)
            if np.any(ba[0::2] - near_mm > bb[1::2]) or np.any(bb[0::2] - near_mm > ba[1::2]):
                continue
            tree = tree or ClosestPoints(shells[a])
            out[f"{labels[a]}-{labels[b]}"] = float(tree.distance(np.asarray(shells[b].points)).min())
    return out


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "fragment"


def body_paths(out: Path, bodies: list[FragmentBody]) -> list[Path]:
    """Where the per-fragment STLs of `out` go: shell.stl -> shell_1_main-fragment.stl, ..."""
    return [out.with_name(f"{out.stem}_{b.label}_{_slug(b.name)}.stl") for b in bodies]


def write_fragment_models(shells: FragmentShells, out: str | Path) -> list[Path]:
    """Write the bodies: `.stl` -> one STL holding every body and one STL per fragment beside it;
    `.3mf` -> one 3MF with every fragment its own named, coloured object. Returns the files."""
    from acetadesk.base.files_atomic import atomic_write_with
    from acetadesk.surface.mesh_files import write_model

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".3mf":
        data = coloured_3mf(fragment_scene(shells).export(file_type="3mf"), shells)
        atomic_write_with(out, lambda tmp: tmp.write_bytes(data))
        return [out]
    if suffix != ".stl":
        raise FilterError(f"cannot write fragments to {out.name}: use .stl (one file per body too) or .3mf")
    written = [write_model(shells.combined(), out)]
    for body, path in zip(shells.bodies, body_paths(out, shells.bodies), strict=True):
        written.append(write_model(body.shell, path))
    return written


def fragment_scene(shells: FragmentShells):
    """A trimesh Scene with one named, coloured object per fragment (for 3MF)."""
    import trimesh

    scene = trimesh.Scene()
    for b in shells.bodies:
        tm = trimesh.Trimesh(np.asarray(b.shell.points), faces_of(b.shell), process=False)
        tm.visual.face_colors = np.array([*b.colour, 255], dtype=np.uint8)  # type: ignore[union-attr]
        scene.add_geometry(tm, node_name=b.name, geom_name=b.name)
    return scene


CORE_3MF = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"


def coloured_3mf(data: bytes, shells: FragmentShells) -> bytes:
    """trimesh's 3MF with a base material per fragment (3MF core `basematerials`, `displaycolor`)
    that each object points to: Cura and other 3MF readers show every fragment in its colour."""
    import io
    import zipfile

    from lxml import etree

    src = zipfile.ZipFile(io.BytesIO(data))
    model_name = next(n for n in src.namelist() if n.lower().endswith(".model"))
    root = etree.fromstring(src.read(model_name))
    ns = {"c": CORE_3MF}
    resources = root.find("c:resources", ns)
    materials = etree.Element(f"{{{CORE_3MF}}}basematerials", id="9999")
    for b in shells.bodies:
        etree.SubElement(
            materials,
            f"{{{CORE_3MF}}}base",
            name=b.name,
            displaycolor="#{:02X}{:02X}{:02X}FF".format(*b.colour),
        )
    resources.insert(0, materials)
    index = {b.name: i for i, b in enumerate(shells.bodies)}
    for obj in resources.findall("c:object", ns):
        if obj.get("name") in index:
            obj.set("pid", "9999")
            obj.set("pindex", str(index[obj.get("name")]))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            payload = src.read(item.filename)
            if item.filename == model_name:
                payload = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            dst.writestr(item, payload)
    return out.getvalue()


def read_3mf_objects(path: str | Path) -> list[dict]:
    """The objects of a 3MF as lxml reads them: name, colour (#RRGGBBAA or None), triangles."""
    import zipfile

    from lxml import etree

    with zipfile.ZipFile(path) as z:
        name = next(n for n in z.namelist() if n.lower().endswith(".model"))
        root = etree.fromstring(z.read(name))
    ns = {"c": CORE_3MF}
    colours = {}
    for group in root.iterfind(".//c:basematerials", ns):
        for i, base in enumerate(group.findall("c:base", ns)):
            colours[(group.get("id"), str(i))] = base.get("displaycolor")
    return [
        {
            "name": obj.get("name"),
            "colour": colours.get((obj.get("pid"), obj.get("pindex"))),
            "triangles": len(obj.findall(".//c:triangle", ns)),
        }
        for obj in root.iterfind(".//c:resources/c:object", ns)
    ]
