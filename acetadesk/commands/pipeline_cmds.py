"""`acetadesk demo` and `acetadesk filter`: the headless pipeline from CT to printable shell."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from acetadesk.errors import AcetaDeskError, FilterError, MeshError
from acetadesk.headless import SegmentationOptions, run_pipeline, write_outputs
from acetadesk.progress import Task
from acetadesk.surface.mesh import MESH_SUFFIXES
from acetadesk.surface.pipeline import FilterParameters

# CLI option -> FilterParameters field
PARAMETER_OPTIONS = {
    "offset": "offset_mm",
    "edge_threshold": "edge_threshold_mm",
    "subdivide_edge": "subdivide_edge_mm",
    "projection_min": "projection_min_mm",
    "projection_max": "projection_max_mm",
    "neighbour_distance": "neighbour_distance_mm",
    "gap": "gap_mm",
    "thickness": "thickness_mm",
    "resolution": "resolution_mm",
}


def _add_filter_options(p: argparse.ArgumentParser) -> None:
    d = FilterParameters()
    g = p.add_argument_group("surface filter (defaults: the paper's)")
    g.add_argument("--offset", type=float, help=f"offset O kept by the first shrinkwrap, mm ({d.offset_mm})")
    g.add_argument("--edge-threshold", type=float,
                   help=f"edge length E_T above which faces are projected, mm ({d.edge_threshold_mm})")
    g.add_argument("--subdivide-edge", type=float,
                   help=f"maximal edge E_S after subdivision, mm ({d.subdivide_edge_mm})")
    g.add_argument("--projection-min", type=float, help=f"P_min, mm ({d.projection_min_mm})")
    g.add_argument("--projection-max", type=float, help=f"P_max, mm ({d.projection_max_mm})")
    g.add_argument("--neighbour-distance", type=float,
                   help=f"D, mm ({d.neighbour_distance_mm})")
    g.add_argument("--gap", type=float, help=f"G, largest gap bridged by the shell, mm ({d.gap_mm})")
    g.add_argument("--thickness", type=float, help=f"shell thickness T, mm ({d.thickness_mm})")
    g.add_argument("--iterations", metavar="N,M",
                   help=f"shrinkwrap iterations before,after projection ({d.iterations_before},"
                        f"{d.iterations_after})")
    g.add_argument("--resolution", type=float,
                   help=f"final remesh voxel size, mm ({d.resolution_mm}); sets which gaps stay open")


def parameters_from_args(args: argparse.Namespace) -> FilterParameters:
    """FilterParameters with the options the user gave."""
    params = FilterParameters()
    for opt, name in PARAMETER_OPTIONS.items():
        value = getattr(args, opt, None)
        if value is not None:
            setattr(params, name, value)
    if getattr(args, "iterations", None):
        try:
            before, after = (int(v) for v in args.iterations.split(","))
        except ValueError as exc:
            raise FilterError(f"--iterations {args.iterations!r}: give two whole numbers, e.g. 3,7") from exc
        params.iterations_before, params.iterations_after = before, after
    params.validate()
    return params


def _parse_point(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise AcetaDeskError(f"--seed {text!r}: give three numbers in mm, e.g. -67,7,62") from exc
    return (x, y, z)


def _progress_printer(enabled: bool):
    last = {"stage": None, "t": time.perf_counter()}

    def show(stage: str, fraction: float) -> None:
        if not enabled:
            return
        if stage != last["stage"]:
            print(f"  {stage} ...", file=sys.stderr, flush=True)
            last["stage"] = stage
    return show


def _summary(report: dict) -> str:
    f = report["filter"]
    seg = report["segmented_model"]
    shell = f["shell"]
    checks = f["checks"] or {}
    t = f["timings_s"]
    return "\n".join([
        f"segmented model: {seg['vertices']:,} vertices, {seg['volume_mm3'] / 1000:.1f} cm3",
        f"shell: {shell['vertices']:,} vertices, {shell['volume_mm3'] / 1000:.1f} cm3 "
        f"({100 * shell['volume_mm3'] / max(seg['volume_mm3'], 1e-9):.0f}% of the segmentation), "
        f"T = {f['parameters']['thickness_mm']} mm",
        f"checks: {'printable' if checks.get('printable') else 'FAILED'} (watertight, manifold, "
        f"oriented, {checks.get('self_intersections', '?')} self-intersections)",
        f"filter time: {sum(t.values()):.1f} s ("
        + ", ".join(f"{k} {v:.1f}" for k, v in t.items()) + ")",
        f"peak memory: {report['peak_memory_mb']:.0f} MB",
    ])


def _source_record(volume, args: argparse.Namespace) -> dict:
    """What the report says about the input: geometry and settings, never paths or names."""
    return {
        "kind": "DICOM folder" if Path(args.input).is_dir() else Path(args.input).suffix.lower() or "file",
        "ct_shape_ijk": list(volume.array.shape[::-1]),
        "ct_spacing_mm": [round(s, 4) for s in volume.spacing],
        "lower_hu": args.lower,
        "upper_hu": args.upper,
        "seed_mm": args.seed,
        "crop_mm": args.crop,
        "min_island_mm3": args.min_island,
        "mask_label": args.label if args.mask else None,
    }


def cmd_filter(args: argparse.Namespace) -> int:
    """CT (or a label volume) in, shell STL and report out."""
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.crop import parse_box

    params = parameters_from_args(args)
    for target in (args.out, args.segmented_out):
        if target and Path(target).suffix.lower() not in MESH_SUFFIXES:
            raise MeshError(f"cannot write {Path(target).name}: use one of {', '.join(MESH_SUFFIXES)}")
    volume = load_ct(args.input, series_uid=args.series)
    mask = read_volume_file(args.mask) if args.mask else None
    options = SegmentationOptions(
        lower_hu=args.lower, upper_hu=args.upper,
        seed_mm=_parse_point(args.seed) if args.seed else None,
        crop_mm=parse_box(args.crop) if args.crop else None,
        min_island_mm3=args.min_island, mask=mask, mask_label=args.label)
    task = Task(_progress_printer(not args.quiet))
    outcome = run_pipeline(volume, options, params, task)
    out = Path(args.out)
    report = write_outputs(outcome, out, Path(args.segmented_out) if args.segmented_out else None,
                           Path(args.report) if args.report else None,
                           _source_record(volume, args),
                           Path(args.intermediates) if args.intermediates else None)
    if not args.quiet:
        print(_summary(report))
        print(f"wrote {out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The whole pipeline on the bundled sample case."""
    from acetadesk.imaging.load import load_ct
    from acetadesk.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, sample_case_dir

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("sample case: synthetic fractured right hemipelvis (DICOM, generated on first use)")
    folder = sample_case_dir()
    volume = load_ct(folder)
    print(f"loaded {volume.array.shape[::-1]} voxels at {volume.spacing} mm from {folder}")
    options = SegmentationOptions(lower_hu=SAMPLE_LOWER_HU, seed_mm=SAMPLE_SEED_MM)
    outcome = run_pipeline(volume, options, FilterParameters(), Task(_progress_printer(True)))
    report = write_outputs(outcome, out / "shell.stl", out / "segmented.stl", out / "report.json",
                           {"input": "sample case (phantom)", "lower_hu": SAMPLE_LOWER_HU,
                            "seed_mm": list(SAMPLE_SEED_MM)}, out / "intermediates")
    print(_summary(report))
    print(f"wrote {out / 'shell.stl'}, {out / 'segmented.stl'}, {out / 'report.json'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `demo` and `filter`."""
    p = sub.add_parser("demo", help="run the whole pipeline on the bundled sample case")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("filter", help="CT to printable, fracture-preserving shell")
    p.add_argument("input", help="DICOM folder, or NIfTI/NRRD/MHA file")
    p.add_argument("--out", required=True, help="shell file (.stl, .3mf, .obj or .ply)")
    p.add_argument("--segmented-out", help="also write the unfiltered segmentation's surface")
    p.add_argument("--report", help="JSON report (parameters, stage timings, mesh statistics, checks)")
    p.add_argument("--series", help="series UID or index (see `acetadesk series`)")
    p.add_argument("--lower", type=float, default=250.0, help="lower threshold, HU (default 250)")
    p.add_argument("--upper", type=float, default=None, help="upper threshold, HU (default none)")
    p.add_argument("--seed", help="keep only the piece at X,Y,Z (patient LPS mm)")
    p.add_argument("--crop", help="keep only X0:X1,Y0:Y1,Z0:Z1 (patient LPS mm)")
    p.add_argument("--min-island", type=float, default=500.0,
                   help="drop pieces smaller than this, mm3 (default 500)")
    p.add_argument("--mask", help="label volume on the CT grid to use instead of thresholding")
    p.add_argument("--label", type=int, help="label value in --mask (default: any non-zero)")
    p.add_argument("--intermediates", metavar="DIR",
                   help="also write the intermediate surfaces (envelope, projected, wrapped, pruned)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_filter_options(p)
    p.set_defaults(func=cmd_filter)
