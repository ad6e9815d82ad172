"""`acetadesk fragments`: split the bone of a CT into its fracture fragments (seeds or a proposal)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from acetadesk.base.errors import AcetaDeskError, ExportError
from acetadesk.commands.checks import finite, shown

LABEL_SUFFIXES = (".nii.gz", ".nii", ".nrrd", ".mha")


def parse_seed(text: str) -> tuple[float, float, float]:
    """'X,Y,Z' in patient LPS mm."""
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise AcetaDeskError(f"--seed {text!r}: give three numbers in mm, e.g. -67,7,62") from exc
    if not all(map(math.isfinite, (x, y, z))):
        raise AcetaDeskError(f"--seed {text!r}: give three finite numbers in mm, e.g. -67,7,62")
    return (x, y, z)


def _check(args: argparse.Namespace) -> list[tuple[float, float, float]]:
    """Everything that can be refused before the CT is read."""
    from acetadesk.base.files_atomic import check_writable
    from acetadesk.segmentation.fragments import check_seed_count

    finite("--lower", args.lower)
    finite("--upper", args.upper)
    if args.upper is not None and args.upper <= args.lower:
        raise AcetaDeskError(
            f"--upper must be above --lower (got --lower {shown(args.lower)} --upper {shown(args.upper)})"
        )
    seeds = [parse_seed(s) for s in args.seed or []]
    if seeds and args.propose:
        raise AcetaDeskError("give seeds (--seed) or --propose, not both")
    if not seeds and not args.propose:
        raise AcetaDeskError("give one --seed X,Y,Z per fragment (patient LPS mm), or --propose")
    check_seed_count(seeds)
    if args.side and args.mask:
        raise AcetaDeskError("give --side or --mask, not both")
    if args.label is not None and not args.mask:
        raise AcetaDeskError("--label picks a label of --mask: give --mask too")
    if not any(args.out.lower().endswith(s) for s in LABEL_SUFFIXES):
        raise ExportError(f"cannot write {Path(args.out).name}: use one of {', '.join(LABEL_SUFFIXES)}")
    check_writable(args.out, "--out")
    if args.report:
        check_writable(args.report, "--report")
        if Path(args.report).resolve() == Path(args.out).resolve():
            raise AcetaDeskError("--out and --report must name different files")
    return seeds


def cmd_fragments(args: argparse.Namespace) -> int:
    """CT in, fragment labels out (label k = the k-th seed's fragment, 0 = not bone)."""
    from acetadesk.base.files_atomic import atomic_write
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.fragment_files import table_json, write_fragments
    from acetadesk.segmentation.fragments import FragmentSplitter, check_mask, seed_index
    from acetadesk.tasks.headless import SegmentationOptions, segment

    seeds = _check(args)
    volume = load_ct(args.input, series_uid=args.series)
    for n, p in enumerate(seeds, start=1):
        seed_index(volume, p, n)
    mask_volume = read_volume_file(args.mask) if args.mask else None
    options = SegmentationOptions(
        lower_hu=args.lower,
        upper_hu=args.upper,
        min_island_mm3=0.0,
        mask=mask_volume,
        mask_label=args.label,
        side=args.side,
    )
    labelmap, separation = segment(volume, options)
    check_mask(volume, labelmap.mask)
    splitter = FragmentSplitter(volume, labelmap.mask, seeds_mm=seeds)
    result = splitter.propose() if args.propose else splitter.split(seeds)
    write_fragments(result, volume, args.out, table=False)
    if args.report:
        atomic_write(args.report, table_json(result))
    if not args.quiet:
        if separation is not None:
            print(f"separation: {separation.summary()}")
        what = "proposed" if args.propose else "split from the seeds"
        print(f"{result.count} fragments {what}: {result.summary()}")
        total = sum(result.timings_s.values())
        print(f"time: {total:.1f} s (" + ", ".join(f"{k} {v:.1f}" for k, v in result.timings_s.items()) + ")")
        print(f"wrote {args.out} (label k = fragment k, 0 = not bone)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `fragments`."""
    p = sub.add_parser("fragments", help="split the bone into its fracture fragments (seeds or a proposal)")
    p.add_argument("input", help="DICOM folder, or NIfTI/NRRD/MHA file")
    p.add_argument(
        "--seed",
        action="append",
        metavar="X,Y,Z",
        help="a point on one fragment (patient LPS mm); once per fragment, label k = the k-th seed",
    )
    p.add_argument("--propose", action="store_true", help="propose fragments without seeds")
    p.add_argument("--out", required=True, help="fragment label volume (.nii.gz, .nii, .nrrd, .mha)")
    p.add_argument("--report", help="JSON: the fragments (names, colours, seeds, volumes) and timings")
    p.add_argument("--lower", type=float, default=250.0, help="lower threshold, HU (default 250)")
    p.add_argument("--upper", type=float, default=None, help="upper threshold, HU (default none)")
    p.add_argument("--side", choices=("left", "right"), help="separate this hemipelvis first (a whole CT)")
    p.add_argument("--mask", help="label volume on the CT grid to split instead of a threshold")
    p.add_argument("--label", type=int, help="label value in --mask (default: any non-zero)")
    p.add_argument("--series", help="series UID or index (see `acetadesk series`)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=cmd_fragments)
