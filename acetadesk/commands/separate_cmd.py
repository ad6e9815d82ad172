"""`acetadesk separate`: threshold a CT and split it into the kept hemipelvis and the named other parts."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from acetadesk.base.errors import AcetaDeskError, ExportError
from acetadesk.commands.checks import bone_threshold, finite, shown

LABEL_SUFFIXES = (".nii.gz", ".nii", ".nrrd", ".mha", ".mhd")


def _check_outputs(args: argparse.Namespace) -> Path:
    """`--out` and `--report` can be written, differ from each other and from the input: said
    before the CT is read (as `filter` does)."""
    from acetadesk.base.files_atomic import check_writable

    out = Path(args.out)
    if not any(out.name.lower().endswith(s) for s in LABEL_SUFFIXES):
        raise ExportError(f"cannot write {out.name}: use one of {', '.join(LABEL_SUFFIXES)}")
    check_writable(out, "--out")
    named = [out.resolve()]
    if args.report:
        check_writable(args.report, "--report")
        named.append(Path(args.report).resolve())
        if named[0] == named[1]:
            raise AcetaDeskError("--out and --report must name different files")
    if Path(args.input).resolve() in named:
        raise AcetaDeskError(f"{Path(args.input).name} is the input: write the outputs to other files")
    return out


def cmd_separate(args: argparse.Namespace) -> int:
    """CT in, label map out: 1 hemipelvis, 2 femur, 3 sacrum/spine, 4 other hemipelvis, 5 other."""
    from acetadesk.imaging.files import write_volume_file
    from acetadesk.imaging.load import load_ct
    from acetadesk.imaging.volume import Volume
    from acetadesk.segmentation.separate import separate_hemipelvis
    from acetadesk.segmentation.threshold import nothing_above_message, threshold_mask

    bone_threshold("--lower", args.lower)
    finite("--upper", args.upper)
    if args.upper is not None and args.upper <= args.lower:
        raise AcetaDeskError(
            f"--upper must be above --lower (got --lower {shown(args.lower)} --upper {shown(args.upper)})"
        )
    out = _check_outputs(args)
    volume = load_ct(args.input, series_uid=args.series)
    mask = threshold_mask(volume, args.lower, args.upper)
    if not mask.any():
        raise AcetaDeskError(nothing_above_message(volume, args.lower, Path(args.input).name))
    result = separate_hemipelvis(volume, mask, side=args.side)
    labels = Volume(
        result.labels.astype(np.uint8),
        spacing=volume.spacing,
        origin=volume.origin,
        direction=volume.direction,
        source="AcetaDesk separation",
    )
    write_volume_file(labels, out)
    if args.report:
        from acetadesk.base.files_atomic import atomic_write

        atomic_write(args.report, json.dumps(result.report(), indent=2, allow_nan=False))
    if not args.quiet:
        print(result.summary())
        for w in result.warnings:
            print(f"note: {w}")
        print(f"separation time: {result.timings_s['total']:.1f} s")
        print(f"wrote {out} (labels: 1 hemipelvis, 2 femur, 3 sacrum/spine, 4 other hemipelvis, 5 other)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `separate`."""
    p = sub.add_parser("separate", help="keep one hemipelvis: femur, sacrum and the other side as labels")
    p.add_argument("input", help="DICOM folder, or NIfTI/NRRD/MHA file")
    p.add_argument("--side", required=True, choices=("left", "right"), help="the patient's side to keep")
    p.add_argument("--out", required=True, help="label volume (.nii.gz, .nrrd, .mha)")
    p.add_argument("--lower", type=float, default=250.0, help="lower threshold, HU (default 250)")
    p.add_argument("--upper", type=float, default=None, help="upper threshold, HU (default none)")
    p.add_argument("--series", help="series UID or index (see `acetadesk series`)")
    p.add_argument("--report", help="JSON report (parts and volumes, warnings, timings)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=cmd_separate)
