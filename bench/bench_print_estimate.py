"""Print time of the filtered shell against the unfiltered segmentation of a real hemipelvis.

    .venv/bin/python bench/bench_print_estimate.py [--ct ../shared/data/pelvic-fracture-001/001_RI.nii.gz]
        [--lower-hu 250] [--out out/bench_print] [--orient asis,paper,auto] [--support everywhere,buildplate]
        [--jobs 2] [--threads 1] [--top-k 2] [--decimate 200000]

CT at 250 HU -> segmented model M (unfiltered) -> SurfaceFilter -> shell; both sliced with the
shipped profile (the paper's settings: Ultimaker 2+, layer 0.2 mm, infill 100%, 60/150 mm/s,
support lines 5% at 70 degrees). The paper: shell 8:40 h, unfiltered 25:26 h (65% less); the shell
must take at most 35% of the unfiltered time. Every combination of placement (as loaded, the paper's
pose, the automatic choice) and support type is sliced and printed, with the support filament and
how much of the acetabular cup overhangs; the verdict is for the shipped defaults (the profile's
support type, automatic placement). ``--decimate N`` also slices the shell decimated to N triangles
(estimate only) to show what the triangle count costs. The meshes are cached in ``--out`` (rebuilt
when the filter's code or parameters change) and so is every slice's result (``slices/``), so a
rerun only slices what changed. Slices run ``--jobs`` at a time.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acetadesk.base.paths import shared_data_dir
from acetadesk.printing.slicing import engine as engine_mod
from acetadesk.printing.slicing.estimate import filament_grams, format_duration
from acetadesk.printing.slicing.placement import (
    Orientation,
    find_cup,
    fit_by_turning,
    paper_orientation,
    place_on_plate,
    score_geometry,
)
from acetadesk.printing.slicing.profiles import get_profile, parse_assignments
from acetadesk.printing.slicing.slicer import (
    OrientationReport,
    _support_geometry,
    better_pose,
    build_volume,
    load_mesh,
    poses_to_slice,
    rank_orientations,
    slice_placed,
)

SHELL_LIMIT = 0.35
ROOT = Path(__file__).resolve().parents[1]
_print_lock = threading.Lock()


def say(*parts: object) -> None:
    """Print at once from any thread."""
    with _print_lock:
        print(*parts, flush=True)


def sha256_file(path: Path) -> str:
    """SHA-256 of a file."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def filter_fingerprint(ct: Path, lower_hu: float) -> str:
    """What the meshes depend on: the CT, the threshold, the segmenting and filtering code, the parameters."""
    from acetadesk.surface.pipeline import FilterParameters

    text = f"{ct.resolve()}|{ct.stat().st_size}|{lower_hu}|{FilterParameters().as_dict()}"
    h = hashlib.sha256(text.encode())
    for folder in ("acetadesk/surface", "acetadesk/segmentation", "acetadesk/imaging"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def build_meshes(ct: Path, lower_hu: float, out: Path) -> tuple[Path, Path, dict]:
    """The unfiltered segmented model and the filtered shell as STL files (cached)."""
    segmented_path, shell_path, meta_path = out / "segmented.stl", out / "shell.stl", out / "meshes.json"
    fingerprint = filter_fingerprint(ct, lower_hu)
    if segmented_path.is_file() and shell_path.is_file() and meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        if meta.get("fingerprint") == fingerprint:
            return segmented_path, shell_path, {**meta, "cached": True}
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.segmentation.threshold import threshold_mask
    from acetadesk.surface.mesh import extract_surface
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter

    info: dict = {"fingerprint": fingerprint, "ct": str(ct), "lower_hu": lower_hu}
    t0 = time.monotonic()
    volume = read_volume_file(ct, hu=True)
    mask = threshold_mask(volume, lower_hu)
    segmented = extract_surface(mask, volume)
    info["segmentation_s"] = round(time.monotonic() - t0, 1)
    t0 = time.monotonic()
    result = SurfaceFilter(FilterParameters()).run(segmented)
    info["filter_s"] = round(time.monotonic() - t0, 1)
    out.mkdir(parents=True, exist_ok=True)
    segmented.save(segmented_path)
    result.shell.save(shell_path)
    meta_path.write_text(json.dumps(info, indent=2))
    return segmented_path, shell_path, {**info, "cached": False}


class SliceCache:
    """Each slice's figures by what determines them: model, pose, settings, engine."""

    def __init__(self, folder: Path, engine_version: str, profile_settings: dict) -> None:
        self.folder = folder / "slices"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.engine_version = engine_version
        self.profile_settings = profile_settings

    def key(self, model_sha: str, rotation: np.ndarray, overrides: dict) -> str:
        doc = {
            "model": model_sha,
            "rotation": np.round(rotation, 5).tolist(),
            "settings": {**self.profile_settings, **overrides},
            "engine": self.engine_version,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]

    def legacy_key(self, model_sha: str, rotation: np.ndarray, overrides: dict) -> str:
        """The key of the first runs, made while the profile shipped support everywhere."""
        doc = {
            "model": model_sha,
            "rotation": np.round(rotation, 5).tolist(),
            "overrides": overrides,
            "profile": {**self.profile_settings, "support_type": "everywhere"},
            "engine": self.engine_version,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]

    def get(self, key: str, legacy: str | None = None) -> dict | None:
        for k in (key, legacy):
            path = self.folder / f"{k}.json"
            if k and path.is_file():
                row = json.loads(path.read_text())
                if k != key:
                    self.put(key, row)
                return row
        return None

    def put(self, key: str, row: dict) -> None:
        path = self.folder / f"{key}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(row, indent=2))
        tmp.replace(path)


class Model:
    """One model of the bench: its mesh, hash and cup."""

    def __init__(self, name: str, path: Path, mesh=None) -> None:
        self.name, self.path = name, path
        self.mesh = mesh if mesh is not None else load_mesh(path)
        self.sha = (
            sha256_file(path)
            if mesh is None
            else hashlib.sha256(self.mesh.vertices.tobytes() + self.mesh.faces.tobytes()).hexdigest()
        )
        t0 = time.monotonic()
        self.cup = find_cup(self.mesh)
        self.cup_s = time.monotonic() - t0


def report_for(model: Model, orientation: Orientation, profile, resolved) -> OrientationReport:
    """The mesh's figures for one pose (what `rank_orientations` gives each candidate)."""
    volume = build_volume(profile, resolved)
    angle, everywhere, layer = _support_geometry(resolved)
    score = score_geometry(model.mesh, orientation, volume, angle, everywhere, layer, cup=model.cup)
    return OrientationReport(
        orientation.label,
        orientation.rotation.round(6).tolist(),
        score.size_mm,
        round(score.support_volume_mm3, 1),
        cup_overhang_mm2=score.cup_overhang_mm2,
    )


class OuterSurface:
    """Which faces of the shell are its outer surface (on the bone, where the surgeon works) and which
    the inner one (0.8 mm inside, facing the cavity): the outer surface lies on M, the inner does not."""

    def __init__(self, shell: Model, segmented: Model) -> None:
        import pyvista as pv

        from acetadesk.surface.queries import ClosestPoints

        self.shell = shell
        self.tree = ClosestPoints(pv.wrap(segmented.mesh))
        self._outer: dict[int, bool] = {}

    def outer(self, faces: np.ndarray) -> np.ndarray:
        todo = np.array([f for f in np.unique(faces) if int(f) not in self._outer], dtype=np.int64)
        if len(todo):
            d = self.tree.distance(np.asarray(self.shell.mesh.triangles_center)[todo])
            self._outer.update(zip(todo.tolist(), (d < 0.4).tolist(), strict=True))
        return np.array([self._outer[int(f)] for f in faces], dtype=bool)

    def report(self, orientation: Orientation, support: str, angle_deg: float = 70.0) -> dict:
        """Overhang area (cm2, projected) of the outer and inner surface that gets support, that gets
        none, and the outer area support stands on (support everywhere), for one pose."""
        mesh = self.shell.mesh
        rot = np.asarray(orientation.rotation)
        nz = np.asarray(mesh.face_normals) @ rot[2]
        z = np.asarray(mesh.triangles_center) @ rot[2]
        lo = float((np.asarray(mesh.vertices) @ rot[2]).min())
        needs = np.nonzero((np.degrees(np.arcsin(np.clip(-nz, -1, 1))) > angle_deg) & (z - lo > 0.2))[0]
        down = rot.T @ np.array([0.0, 0.0, -1.0])
        origins = np.asarray(mesh.triangles_center)[needs] + 1e-3 * down
        hit_tri, ray_idx = mesh.ray.intersects_id(
            origins, np.tile(down, (len(needs), 1)), multiple_hits=False, return_locations=False
        )
        blocked = np.zeros(len(needs), dtype=bool)
        blocked[ray_idx] = True
        area = np.asarray(mesh.area_faces)[needs] * -nz[needs] / 100.0
        outer = self.outer(needs)
        everywhere = support == "everywhere"
        supported = np.ones(len(needs), dtype=bool) if everywhere else ~blocked
        stands_on_outer = 0.0
        if everywhere and len(ray_idx):
            stands_on_outer = float(area[ray_idx][self.outer(np.asarray(hit_tri))].sum())
        return {
            "outer_supported_cm2": round(float(area[outer & supported].sum()), 1),
            "outer_unsupported_cm2": round(float(area[outer & ~supported].sum()), 1),
            "inner_supported_cm2": round(float(area[~outer & supported].sum()), 1),
            "inner_unsupported_cm2": round(float(area[~outer & ~supported].sum()), 1),
            "support_stands_on_outer_cm2": round(stands_on_outer, 1),
        }


def run_slice(
    model: Model,
    orientation: Orientation,
    support: str,
    profile,
    cache: SliceCache,
    workdir: Path,
    threads: int | None,
) -> dict:
    """Slice one model in one pose with one support type (or take the cached figures)."""
    overrides = {"support_type": support}
    key = cache.key(model.sha, orientation.rotation, overrides)
    row = cache.get(key, cache.legacy_key(model.sha, orientation.rotation, overrides))
    if row is not None:
        return row
    resolved = profile.resolve(overrides)
    volume = build_volume(profile, resolved)
    placed = place_on_plate(model.mesh, orientation, volume)
    out = workdir / f"{key}.gcode"
    say(f"  slicing {model.name} / {orientation.label} / support {support} ...")
    t0 = time.monotonic()
    result = slice_placed(placed, out, resolved, model_name=model.name, threads=threads)
    wall = time.monotonic() - t0
    grams = filament_grams(result.filament_mm, profile.material.diameter_mm, profile.material.density_g_cm3)
    row = {
        "model": model.name,
        "triangles": len(model.mesh.faces),
        "support_type": support,
        "pose": orientation.label,
        "rotation": np.round(orientation.rotation, 6).tolist(),
        "size_mm": [round(v, 1) for v in placed.size_mm],
        "print_time_s": round(result.print_time_s, 1),
        "filament_mm": round(result.filament_mm, 1),
        "filament_g": round(grams, 1),
        "cost": round(grams / 1000 * profile.material.price_per_kg, 2),
        "support_filament_mm": round(result.support_filament_mm or 0.0, 1),
        "features_mm": {k: round(v, 1) for k, v in sorted(result.feature_filament_mm.items())},
        "layers": result.layer_count,
        "engine_s": round(result.engine_seconds, 1),
        "wall_s": round(wall, 1),
        "gcode_mb": round(out.stat().st_size / 1e6, 1),
        "engine": result.engine_version,
    }
    out.unlink(missing_ok=True)
    cache.put(key, row)
    say(
        f"  done {model.name} / {orientation.label} / {support}: {format_duration(row['print_time_s'])}, "
        f"engine {row['engine_s']} s"
    )
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--ct", type=Path, default=shared_data_dir() / "pelvic-fracture-001" / "001_RI.nii.gz"
    )
    parser.add_argument("--lower-hu", type=float, default=250.0)
    parser.add_argument("--out", type=Path, default=Path("out/bench_print"))
    parser.add_argument("--support", default="everywhere,buildplate")
    parser.add_argument("--orient", default="asis,paper,auto")
    parser.add_argument("--models", default="unfiltered,shell")
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a Cura setting on top of the shipped profile, for both models (repeatable)",
    )
    parser.add_argument("--top-k", type=int, default=2, help="poses sliced per model in auto")
    parser.add_argument("--jobs", type=int, default=2, help="slices at a time")
    parser.add_argument("--threads", type=int, default=1, help="engine threads per slice")
    parser.add_argument(
        "--decimate",
        type=int,
        default=0,
        help="also slice the shell decimated to this many triangles (default pose/support)",
    )
    args = parser.parse_args()
    segmented, shell, info = build_meshes(args.ct, args.lower_hu, args.out)
    say("meshes:", json.dumps(info))
    profile = get_profile("ultimaker2_plus_paper")
    if args.set:
        profile = profile.with_settings(parse_assignments(args.set))
        say(f"on top of the profile: {', '.join(args.set)}")
    default_support = str(profile.settings.get("support_type", "everywhere"))
    say(f"profile: {profile.name} ({profile.source}); shipped support_type = {default_support}")
    cache = SliceCache(args.out, engine_mod.engine_version(), dict(profile.settings))
    workdir = args.out / "gcode-tmp"
    workdir.mkdir(parents=True, exist_ok=True)
    paths = {"unfiltered": segmented, "shell": shell}
    models = {name: Model(name, paths[name]) for name in args.models.split(",")}
    for m in models.values():
        cup = m.cup
        say(
            f"{m.name}: {len(m.mesh.faces):,} triangles; cup "
            + (
                f"r {cup.radius_mm:.0f} mm at {np.round(cup.center, 1).tolist()} opening "
                f"{np.round(cup.opening, 2).tolist()} ({cup.area_mm2 / 100:.0f} cm2), "
                f"found in {m.cup_s:.1f} s"
                if cup
                else "not found"
            )
        )
    supports = args.support.split(",")
    orients = args.orient.split(",")

    # every pose needed: as loaded, the paper's, and auto's trials (ranked by the mesh)
    plan: dict[tuple[str, str, str], list] = {}  # (model, orient, support) -> [(Orientation, report)]
    ranking: dict[tuple[str, str], list] = {}
    for m in models.values():
        for support in supports:
            resolved = profile.resolve({"support_type": support})
            volume = build_volume(profile, resolved)
            t0 = time.monotonic()
            ranked = rank_orientations(m.mesh, profile, resolved, cup=m.cup)
            ranking[(m.name, support)] = ranked
            say(f"{m.name}/{support}: {len(ranked)} poses ranked in {time.monotonic() - t0:.1f} s")
            for orient in orients:
                if orient == "asis":  # as the CT lies, exactly what --orient asis slices
                    pose = Orientation(np.eye(3), "as loaded")
                    plan[(m.name, orient, support)] = [(pose, report_for(m, pose, profile, resolved))]
                elif orient == "paper":
                    pose = paper_orientation(m.mesh, m.cup)
                    pose = fit_by_turning(m.mesh, pose, volume) if pose is not None else None
                    plan[(m.name, orient, support)] = (
                        [(pose, report_for(m, pose, profile, resolved))] if pose is not None else []
                    )
                elif orient == "auto":
                    plan[(m.name, orient, support)] = poses_to_slice(ranked, args.top_k)
    jobs = {}
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for (name, _orient, support), entries in plan.items():
            for orientation, _ in entries:
                key = (name, support, np.round(orientation.rotation, 5).tobytes())
                if key not in jobs:
                    jobs[key] = pool.submit(
                        run_slice, models[name], orientation, support, profile, cache, workdir, args.threads
                    )
        results = {k: f.result() for k, f in jobs.items()}

    def result_of(name: str, support: str, orientation: Orientation) -> dict:
        return results[(name, support, np.round(orientation.rotation, 5).tobytes())]

    surfaces = (
        OuterSurface(models["shell"], models["unfiltered"])
        if {"shell", "unfiltered"} <= set(models)
        else None
    )
    rows = []
    for (name, orient, support), entries in plan.items():
        if not entries:
            say(f"{name}/{orient}/{support}: no such pose (no cup found)")
            continue
        best = None
        for orientation, report in entries:
            row = result_of(name, support, orientation)
            if report is not None:
                report.print_time_s = row["print_time_s"]
                report.support_filament_mm = row["support_filament_mm"]
            if best is None or (report is not None and best[1] is not None and better_pose(report, best[1])):
                best = (orientation, report, row)
        orientation, report, row = best  # type: ignore[misc]
        tried = [
            {"pose": e[0].label, "print_time_s": result_of(name, support, e[0])["print_time_s"]}
            for e in entries
        ]
        rows.append(
            {
                **row,
                "orient": orient,
                "tried": tried,
                "cup_overhang_mm2": report.cup_overhang_mm2 if report else None,
                "geometric_support_cm3": round(report.support_volume_mm3 / 1000, 1) if report else None,
                **(surfaces.report(orientation, support) if surfaces and name == "shell" else {}),
            }
        )

    say(
        "\n| model | orient | support | pose | height mm | time | filament m (g) | support m | cost EUR "
        "| cup overhang cm2 | engine s |"
    )
    say("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cup = "-" if r["cup_overhang_mm2"] is None else f"{r['cup_overhang_mm2'] / 100:.1f}"
        say(
            f"| {r['model']} | {r['orient']} | {r['support_type']} | {r['pose']} | {r['size_mm'][2]:.0f} | "
            f"{format_duration(r['print_time_s'])} | {r['filament_mm'] / 1000:.1f} ({r['filament_g']:.0f}) | "
            f"{r['support_filament_mm'] / 1000:.2f} | {r['cost']:.2f} | {cup} | {r['engine_s']:.0f} |"
        )
    for r in rows:
        if r["orient"] == "auto":
            say(
                f"auto tried for {r['model']}/{r['support_type']}: "
                + ", ".join(f"{t['pose']} {format_duration(t['print_time_s'])}" for t in r["tried"])
            )
    if surfaces:
        say("\nshell surface (projected overhang area in cm2; outer = on the bone, where the surgeon works):")
        say(
            "| orient | support | pose | outer supported | outer unsupported | inner (cavity) supported "
            "| inner unsupported | support standing on outer |"
        )
        say("|---|---|---|---|---|---|---|---|")
        for r in rows:
            if r["model"] == "shell":
                say(
                    f"| {r['orient']} | {r['support_type']} | {r['pose']} | {r['outer_supported_cm2']} | "
                    f"{r['outer_unsupported_cm2']} | {r['inner_supported_cm2']} | "
                    f"{r['inner_unsupported_cm2']} | {r['support_stands_on_outer_cm2']} |"
                )
    say("")
    by = {(r["model"], r["orient"], r["support_type"]): r for r in rows}
    verdicts = []
    for orient in orients:
        for support in supports:
            u, s = by.get(("unfiltered", orient, support)), by.get(("shell", orient, support))
            if not (u and s):
                continue
            ratio = s["print_time_s"] / u["print_time_s"]
            default = orient == "auto" and support == default_support
            verdicts.append((default, ratio))
            say(
                f"{orient}/{support}{' (shipped defaults)' if default else ''}: shell "
                f"{format_duration(s['print_time_s'])} ({s['pose']}) vs unfiltered "
                f"{format_duration(u['print_time_s'])} ({u['pose']}): {ratio:.0%} of the time "
                f"({1 - ratio:.0%} less) [{'PASS' if ratio <= SHELL_LIMIT else 'FAIL'}, "
                f"limit {SHELL_LIMIT:.0%}]"
            )
    shipped = by.get(("shell", "auto", default_support))
    reference = by.get(("unfiltered", "paper", "everywhere"))
    if shipped and reference:  # for the record only: two different ways of printing, not the verdict
        ratio = shipped["print_time_s"] / reference["print_time_s"]
        say(
            f"for comparison only (not like for like): the shell as shipped "
            f"({format_duration(shipped['print_time_s'])}) "
            f"against the unfiltered model printed the paper's way (its pose, support everywhere: "
            f"{format_duration(reference['print_time_s'])}): {ratio:.0%} of the time"
        )
    (args.out / "estimates.json").write_text(json.dumps(rows, indent=2))

    if args.decimate and "shell" in models:
        import fast_simplification
        import trimesh

        full = models["shell"]
        t0 = time.monotonic()
        ratio = 1.0 - args.decimate / len(full.mesh.faces)
        points, faces = fast_simplification.simplify(
            np.asarray(full.mesh.vertices, dtype=np.float32),
            np.asarray(full.mesh.faces),
            target_reduction=ratio,
        )
        small = Model(
            f"shell decimated to {len(faces):,}", full.path, trimesh.Trimesh(points, faces, process=False)
        )
        say(
            f"\ndecimated the shell {len(full.mesh.faces):,} -> {len(faces):,} triangles in "
            f"{time.monotonic() - t0:.1f} s (watertight: {small.mesh.is_watertight})"
        )
        resolved = profile.resolve({"support_type": default_support})
        pose = poses_to_slice(rank_orientations(full.mesh, profile, resolved, cup=full.cup), 1)[0][0]
        ref = run_slice(full, pose, default_support, profile, cache, workdir, args.threads)
        dec = run_slice(small, pose, default_support, profile, cache, workdir, args.threads)
        for r in (ref, dec):
            say(
                f"  {r['model']}: {r['triangles']:,} triangles, engine {r['engine_s']} s, "
                f"{format_duration(r['print_time_s'])} ({r['print_time_s']:.0f} s), "
                f"{r['filament_mm'] / 1000:.2f} m, support {r['support_filament_mm'] / 1000:.2f} m"
            )
        say(
            f"  decimation: engine time x{dec['engine_s'] / ref['engine_s']:.2f}, print time "
            f"{(dec['print_time_s'] / ref['print_time_s'] - 1) * 100:+.1f}%, filament "
            f"{(dec['filament_mm'] / ref['filament_mm'] - 1) * 100:+.1f}%"
        )
    defaults = [ratio for default, ratio in verdicts if default]
    return 0 if not defaults or all(r <= SHELL_LIMIT for r in defaults) else 1


if __name__ == "__main__":
    raise SystemExit(main())
