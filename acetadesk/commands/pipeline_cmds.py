"""`acetadesk demo` and `acetadesk filter`: the headless pipeline from CT to printable shell."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

from acetadesk.base.errors import AcetaDeskError, FilterError, LoadError, MeshError
from acetadesk.base.progress import Task
from acetadesk.commands.checks import bone_threshold, finite, not_negative, positive, shown
from acetadesk.surface.mesh import MESH_SUFFIXES
from acetadesk.surface.pipeline import FilterParameters
from acetadesk.tasks.headless import SegmentationOptions, run_pipeline, write_outputs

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
    "shell_voxel": "shell_voxel_mm",
    "min_opening": "min_opening_mm",
}

# FilterParameters field -> what the user typed, for the core's messages
FIELD_OPTIONS = {name: "--" + opt.replace("_", "-") for opt, name in PARAMETER_OPTIONS.items()}
FIELD_OPTIONS["iterations_before"] = "the first number of --iterations"
FIELD_OPTIONS["iterations_after"] = "the second number of --iterations"
FIELD_OPTIONS["max_minutes"] = "--max-minutes"

# the core's checks between two parameters -> the options they concern
PAIR_CHECK_OPTIONS = (
    ("projection maximum", "--projection-max, --projection-min"),
    ("subdivision edge", "--subdivide-edge, --edge-threshold"),
    ("remesh resolution", "--resolution, --gap"),
    ("iteration after projection", "--iterations"),
)

MESH_FORMATS = ", ".join(MESH_SUFFIXES)
"""The shell formats, for the help of --out and the error of a wrong suffix alike."""


def _add_filter_options(p: argparse.ArgumentParser) -> None:
    d = FilterParameters()
    g = p.add_argument_group("surface filter (defaults: the paper's)")
    g.add_argument("--offset", type=float, help=f"offset O kept by the first shrinkwrap, mm ({d.offset_mm})")
    g.add_argument(
        "--edge-threshold",
        type=float,
        help=f"edge length E_T above which faces are projected, mm ({d.edge_threshold_mm})",
    )
    g.add_argument(
        "--subdivide-edge", type=float, help=f"maximal edge E_S after subdivision, mm ({d.subdivide_edge_mm})"
    )
    g.add_argument("--projection-min", type=float, help=f"P_min, mm ({d.projection_min_mm})")
    g.add_argument("--projection-max", type=float, help=f"P_max, mm ({d.projection_max_mm})")
    g.add_argument("--neighbour-distance", type=float, help=f"D, mm ({d.neighbour_distance_mm})")
    g.add_argument(
        "--gap",
        type=float,
        help="G, the prune distance: shell vertices G or more from the segmented surface are "
        "removed (the paper's step 5), so gaps wider than about 2 G stay open; vertices "
        f"G/2 away over bone at least G deep go too, mm ({d.gap_mm})",
    )
    g.add_argument("--thickness", type=float, help=f"shell thickness T, mm ({d.thickness_mm})")
    g.add_argument(
        "--iterations",
        metavar="N,M",
        help=f"shrinkwrap iterations before,after projection ({d.iterations_before},{d.iterations_after})",
    )
    g.add_argument(
        "--resolution",
        type=float,
        help=f"final remesh voxel size, mm ({d.resolution_mm}); sets which gaps stay open",
    )
    g.add_argument(
        "--shell-voxel",
        type=float,
        help="voxel of the distance field that gives the shell its thickness, mm "
        f"({d.shell_voxel_mm}); with --resolution it sets most of the filter's memory",
    )
    g.add_argument(
        "--min-opening",
        type=float,
        metavar="MM",
        help="smallest opening kept: pruned holes narrower than this are closed again "
        f"(pores and noise pits, not fracture lines), mm ({d.min_opening_mm})",
    )


def cli_message(message: str, params: FilterParameters) -> str:
    """The core's message about a parameter, with the option the user typed instead of the field."""
    m = re.fullmatch(r"(\w+) (must .*) \(got .*\)", message)
    if m and m.group(1) in FIELD_OPTIONS:
        return f"{FIELD_OPTIONS[m.group(1)]} {m.group(2)} (got {shown(getattr(params, m.group(1)))})"
    for words, options in PAIR_CHECK_OPTIONS:
        if words in message:
            return f"{message} ({options})"
    return re.sub(r"\b(\w+_mm|max_minutes)\b", lambda w: FIELD_OPTIONS.get(w.group(0), w.group(0)), message)


def parameters_from_args(args: argparse.Namespace) -> FilterParameters:
    """FilterParameters with the options the user gave; a bad value names its option."""
    params = FilterParameters()
    for opt, name in PARAMETER_OPTIONS.items():
        value = getattr(args, opt, None)
        if value is not None:
            finite(FIELD_OPTIONS[name], value)
            setattr(params, name, value)
    if getattr(args, "iterations", None):
        try:
            before, after = (int(v) for v in args.iterations.split(","))
        except ValueError as exc:
            raise FilterError(f"--iterations {args.iterations!r}: give two whole numbers, e.g. 3,7") from exc
        params.iterations_before, params.iterations_after = before, after
    try:
        params.validate()
    except FilterError as exc:
        raise FilterError(cli_message(str(exc), params)) from exc
    return params


def _parse_point(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise AcetaDeskError(f"--seed {text!r}: give three numbers in mm, e.g. -67,7,62") from exc
    if not all(map(math.isfinite, (x, y, z))):
        raise AcetaDeskError(f"--seed {text!r}: give three finite numbers in mm, e.g. -67,7,62")
    return (x, y, z)


def _check_segmentation_options(args: argparse.Namespace) -> None:
    """Refuse values that cannot make sense, before the CT is read."""
    finite("--lower", args.lower)
    finite("--upper", args.upper)
    if args.upper is not None and args.upper <= args.lower:
        raise AcetaDeskError(
            f"--upper must be above --lower (got --lower {shown(args.lower)} --upper {shown(args.upper)})"
        )
    not_negative("--min-island", args.min_island)
    positive("--max-minutes", getattr(args, "max_minutes", None))
    if args.side:
        bone_threshold("--lower", args.lower)
    source = Path(args.input)
    if args.series is not None and source.exists() and not source.is_dir():
        raise LoadError(
            f"--series picks one series of a DICOM folder, but {source.name} is a file "
            "holding one volume: leave --series out"
        )


def _progress_printer(enabled: bool) -> Callable[[str, float], None]:
    """A progress callback that prints each new stage's name to stderr (when ``enabled``)."""
    last: dict[str, str | None] = {"stage": None}

    def show(stage: str, fraction: float) -> None:
        if not enabled:
            return
        if stage != last["stage"]:
            print(f"  {stage} ...", file=sys.stderr, flush=True)
            last["stage"] = stage

    return show


def _summary(report: dict) -> str:
    from acetadesk.surface.coverage_text import coverage_advice, coverage_line

    f = report["filter"]
    seg = report["segmented_model"]
    shell = f["shell"]
    checks = f["checks"] or {}
    t = f["timings_s"]
    coverage = report.get("coverage") or f.get("coverage")
    advice = coverage_advice(coverage) if coverage else None
    verdict = "printable" if checks.get("printable") else "FAILED"
    if advice and checks.get("printable"):  # closed and manifold, but "printable" alone would mislead
        verdict = "closed and printable, but it does NOT cover the whole bone (see below)"
    lines = (
        [
            f"segmented model: {seg['vertices']:,} vertices, {seg['volume_mm3'] / 1000:.1f} cm3",
            (
                f"shell: {shell['vertices']:,} vertices, {shell['volume_mm3'] / 1000:.1f} cm3 "
                f"({100 * shell['volume_mm3'] / max(seg['volume_mm3'], 1e-9):.0f}% of the segmentation), "
                f"T = {f['parameters']['thickness_mm']} mm"
            ),
            (
                f"checks: {verdict} (watertight, manifold, "
                f"oriented, {checks.get('self_intersections', '?')} self-intersections)"
            ),
        ]
        + ([coverage_line(coverage)] if coverage else [])
        + (["missing: " + advice.replace("\n", "\n  - ")] if advice else [])
        + [
            f"filter time: {sum(t.values()):.1f} s (" + ", ".join(f"{k} {v:.1f}" for k, v in t.items()) + ")",
            f"peak memory: {report['peak_memory_mb']:.0f} MB",
        ]
    )
    return "\n".join(lines)


def _source_kind(path: Path) -> str:
    """'DICOM folder', the volume file's whole suffix ('.nii.gz', '.nrrd', ...), or 'file'."""
    from acetadesk.imaging.files import volume_suffix

    if path.is_dir():
        return "DICOM folder"
    return volume_suffix(path) or path.suffix.lower() or "file"


def _source_record(volume, args: argparse.Namespace) -> dict:
    """What the report says about the input: geometry and settings, never paths or names."""
    return {
        "kind": _source_kind(Path(args.input)),
        "ct_shape_ijk": list(volume.array.shape[::-1]),
        "ct_spacing_mm": [round(s, 4) for s in volume.spacing],
        "lower_hu": args.lower,
        "upper_hu": args.upper,
        "seed_mm": args.seed,
        "side": args.side,
        "crop_mm": args.crop,
        "min_island_mm3": args.min_island,
        "mask_label": args.label if args.mask else None,
    }


def _check_outputs(args: argparse.Namespace) -> None:
    """Every file the command will write can be written: said before the CT is read.

    A folder that does not exist is refused (with what to do), not created: a typing slip in
    `--out` must not scatter folders. `--intermediates` names a folder, which is created inside
    an existing one.
    """
    from acetadesk.base.files_atomic import check_writable

    targets = [("--out", args.out), ("--segmented-out", args.segmented_out), ("--report", args.report)]
    for option, target in targets:
        if target:
            check_writable(target, option)
    if args.intermediates:
        folder = Path(args.intermediates)
        check_writable(folder / "surface.vtp", "--intermediates", create_folder=folder.parent.is_dir())
    named = [Path(t).resolve() for _, t in targets if t]
    if len(set(named)) < len(named):
        raise AcetaDeskError("--out, --segmented-out and --report must name different files")
    source = Path(args.input).resolve()
    if source in named:
        raise AcetaDeskError(f"{Path(args.input).name} is the input: write the outputs to other files")


def cmd_filter(args: argparse.Namespace) -> int:
    """CT (or a label volume) in, shell STL and report out."""
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.crop import parse_box

    params = parameters_from_args(args)
    if args.fragments or args.clearance is not None:
        return _filter_fragments(args, params)
    _check_segmentation_options(args)
    for target in (args.out, args.segmented_out):
        if target and Path(target).suffix.lower() not in MESH_SUFFIXES:
            raise MeshError(f"cannot write {Path(target).name}: use one of {MESH_FORMATS}")
    _check_outputs(args)
    seed = _parse_point(args.seed) if args.seed else None
    crop = parse_box(args.crop) if args.crop else None
    if crop is not None and not all(
        math.isfinite(float(v)) for part in args.crop.split(",") for v in part.split(":")
    ):
        raise AcetaDeskError(f"--crop {args.crop!r}: give finite numbers, X0:X1,Y0:Y1,Z0:Z1 (mm)")
    volume = load_ct(args.input, series_uid=args.series)
    mask = read_volume_file(args.mask) if args.mask else None
    options = SegmentationOptions(
        lower_hu=args.lower,
        upper_hu=args.upper,
        seed_mm=seed,
        crop_mm=crop,
        min_island_mm3=args.min_island,
        mask=mask,
        mask_label=args.label,
        side=args.side,
    )
    task = Task(_progress_printer(not args.quiet))
    max_seconds = 60.0 * args.max_minutes if args.max_minutes is not None else None
    try:
        outcome = run_pipeline(volume, options, params, task, max_seconds)
    except FilterError as exc:  # the budget's advice names fields: say the options instead
        raise FilterError(cli_message(str(exc), params)) from exc
    out = Path(args.out)
    report = write_outputs(
        outcome,
        out,
        Path(args.segmented_out) if args.segmented_out else None,
        Path(args.report) if args.report else None,
        _source_record(volume, args),
        Path(args.intermediates) if args.intermediates else None,
    )
    if not args.quiet:
        if outcome.separation is not None:
            print(f"separation: {outcome.separation.summary()}")
        print(_summary(report))
        print(f"wrote {out}")
    return 0


def _filter_fragments(args: argparse.Namespace, params: FilterParameters) -> int:
    """`filter --fragments`: one shell per fragment, the bodies the clearance apart."""
    import json

    from acetadesk.base.files_atomic import atomic_write, check_writable
    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.fragment_files import read_fragments
    from acetadesk.surface.fragment_shells import (
        DEFAULT_CLEARANCE_MM,
        body_paths,
        check_clearance,
        filter_fragments,
        write_fragment_models,
    )

    if not args.fragments:
        raise AcetaDeskError(
            "--clearance is the gap between fragment bodies: give --fragments FRAG.nii.gz too"
        )
    clearance = DEFAULT_CLEARANCE_MM if args.clearance is None else args.clearance
    check_clearance(clearance)
    for option in ("seed", "crop", "mask", "side", "segmented_out", "intermediates"):
        if getattr(args, option):
            raise AcetaDeskError(
                f"--{option.replace('_', '-')} does not go with --fragments: the fragment labels are the bone"
            )
    out = Path(args.out)
    if out.suffix.lower() not in (".stl", ".3mf"):
        raise MeshError(f"cannot write {out.name} with --fragments: use .stl (and one per body) or .3mf")
    check_writable(out, "--out")
    if args.report:
        check_writable(args.report, "--report")
    volume = load_ct(args.input, series_uid=args.series)
    fragments = read_fragments(args.fragments, volume)
    shells = filter_fragments(fragments, volume, params, clearance, Task(_progress_printer(not args.quiet)))
    written = write_fragment_models(shells, out)
    report = {"fragments": fragments.table(), "shells": shells.report(), "outputs": [str(p) for p in written]}
    if args.report:
        atomic_write(args.report, json.dumps(report, indent=2))
    if not args.quiet:
        for b in shells.bodies:
            checks = b.result.checks
            ok = "printable" if checks is not None and checks.printable else "FAILED checks"
            print(
                f"{b.label} {b.name}: {b.shell.n_points:,} vertices, {ok}, "
                f"{100 * b.own_area_share:.1f}% of its area over its own fragment"
            )
        if shells.gaps_mm:
            print(f"bodies at least {shells.min_gap_mm:.2f} mm apart (clearance {clearance:g} mm)")
        if shells.coverage is not None:
            from acetadesk.surface.coverage_text import coverage_advice, coverage_line

            coverage = shells.coverage.as_dict()
            print(coverage_line(coverage).replace("the shell", "the bodies"))
            advice = coverage_advice(coverage)
            if advice:
                print("missing: " + advice.replace("\n", "\n  - "))
        extra = (
            "" if out.suffix.lower() == ".3mf" else f" and {len(body_paths(out, shells.bodies))} per fragment"
        )
        print(f"wrote {out}{extra}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The whole pipeline on the bundled sample case."""
    from acetadesk.imaging.load import load_ct
    from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, sample_case_dir

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("sample case: synthetic fractured right hemipelvis (DICOM, generated on first use)")
    folder = sample_case_dir()
    volume = load_ct(folder)
    print(f"loaded {volume.array.shape[::-1]} voxels at {volume.spacing} mm from {folder}")
    options = SegmentationOptions(lower_hu=SAMPLE_LOWER_HU, seed_mm=SAMPLE_SEED_MM)
    outcome = run_pipeline(volume, options, FilterParameters(), Task(_progress_printer(True)))
    report = write_outputs(
        outcome,
        out / "shell.stl",
        out / "segmented.stl",
        out / "report.json",
        {"input": "sample case (phantom)", "lower_hu": SAMPLE_LOWER_HU, "seed_mm": list(SAMPLE_SEED_MM)},
        out / "intermediates",
    )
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
    p.add_argument("--out", required=True, help=f"shell file ({MESH_FORMATS})")
    p.add_argument("--segmented-out", help="also write the unfiltered segmentation's surface (same formats)")
    p.add_argument("--report", help="JSON report (parameters, stage timings, mesh statistics, checks)")
    p.add_argument("--series", help="series UID or index (see `acetadesk series`)")
    p.add_argument("--lower", type=float, default=250.0, help="lower threshold, HU (default 250)")
    p.add_argument("--upper", type=float, default=None, help="upper threshold, HU (default none)")
    p.add_argument("--seed", help="keep only the piece at X,Y,Z (patient LPS mm)")
    p.add_argument("--crop", help="keep only X0:X1,Y0:Y1,Z0:Z1 (patient LPS mm)")
    p.add_argument(
        "--side",
        choices=("left", "right"),
        help="keep this hemipelvis: femur, sacrum and the other side are separated away "
        "(when no --seed or --mask is given)",
    )
    p.add_argument(
        "--min-island", type=float, default=500.0, help="drop pieces smaller than this, mm3 (default 500)"
    )
    p.add_argument("--mask", help="label volume on the CT grid to use instead of thresholding")
    p.add_argument("--label", type=int, help="label value in --mask (default: any non-zero)")
    p.add_argument(
        "--fragments",
        metavar="FRAG.nii.gz",
        help="fragment labels (acetadesk fragments): one shell per fragment; --out .stl (one more per "
        "fragment beside it) or .3mf (one named, coloured object per fragment)",
    )
    p.add_argument(
        "--clearance",
        type=float,
        help="gap between fragment bodies, mm (default 0.4; CuraEngine fuses them below 0.05)",
    )
    p.add_argument(
        "--intermediates",
        metavar="DIR",
        help="also write the intermediate surfaces (envelope, projected, wrapped, pruned)",
    )
    p.add_argument(
        "--max-minutes",
        type=float,
        metavar="MIN",
        help="refuse, before the filter starts, a run estimated to take longer (default: any length; "
        "a run that cannot fit the memory free now is always refused, with what would fit)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_filter_options(p)
    p.set_defaults(func=cmd_filter)
