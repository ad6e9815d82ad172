"""`acetadesk reduce`: the fragments registered onto the mirrored other side, the reduced model printed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from acetadesk.base.errors import AcetaDeskError, MeshError
from acetadesk.commands.checks import finite, shown
from acetadesk.surface.mesh import MESH_SUFFIXES


def _check_args(args: argparse.Namespace) -> None:
    """Everything that can be said before the CT is read."""
    from acetadesk.base.files_atomic import check_writable, may_read, permission_message
    from acetadesk.reduction.model import MODES
    from acetadesk.surface.fragment_shells import MAX_CLEARANCE_MM, SLICER_FUSES_BELOW_MM

    finite("--lower", args.lower)
    finite("--clearance", args.clearance)
    if not SLICER_FUSES_BELOW_MM <= args.clearance <= MAX_CLEARANCE_MM:
        raise AcetaDeskError(
            f"--clearance must be above 0: from {SLICER_FUSES_BELOW_MM:g} mm (below, CuraEngine fuses the "
            f"bodies) to {MAX_CLEARANCE_MM:g} mm (got {shown(args.clearance)})"
        )
    if args.model not in MODES:
        raise AcetaDeskError(f"--model is one of {', '.join(MODES)}")
    targets = [("--out", args.out), ("--template-out", args.template_out), ("--report", args.report)]
    for option, target in targets[:2]:
        if target and Path(target).suffix.lower() not in MESH_SUFFIXES:
            raise MeshError(f"{option} {Path(target).name}: use one of {', '.join(MESH_SUFFIXES)}")
    for option, target in targets:
        if target:
            check_writable(target, option)
    named = [Path(t).resolve() for _, t in targets if t]
    inputs = {Path(args.input).resolve(), Path(args.fragments).resolve()}
    if len(set(named)) < len(named):
        raise AcetaDeskError("--out, --template-out and --report must name different files")
    if inputs & set(named):
        raise AcetaDeskError("an output names an input file: write the outputs to other files")
    frag = Path(args.fragments)
    if not frag.is_file():
        raise AcetaDeskError(f"--fragments {frag}: no such file; make it with `acetadesk fragments`")
    if not may_read(frag):
        raise AcetaDeskError(permission_message(frag))


def cmd_reduce(args: argparse.Namespace) -> int:
    """CT and fragment labels in; the reduced model, the mirror template and the report out."""
    from acetadesk.base.progress import Task
    from acetadesk.commands.pipeline_cmds import _progress_printer, parameters_from_args
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.load import load_ct
    from acetadesk.reduction.pipeline import check_fragment_file
    from acetadesk.reduction.report import summary_lines
    from acetadesk.tasks.reduce_task import run_reduction, write_reduction_outputs

    _check_args(args)
    params = parameters_from_args(args)
    fragments = read_volume_file(args.fragments)
    volume = load_ct(args.input, series_uid=args.series)
    labels = check_fragment_file(fragments, volume)
    task = Task(_progress_printer(not args.quiet))
    outcome = run_reduction(
        volume,
        labels,
        args.side,
        args.lower,
        args.model,
        args.clearance,
        params,
        template=args.template_out is not None,
        task=task,
    )
    source = {
        "ct_shape_ijk": list(volume.array.shape[::-1]),
        "ct_spacing_mm": [round(s, 4) for s in volume.spacing],
        "model": args.model,
        "clearance_mm": args.clearance if args.model == "apart" else None,
    }
    out = Path(args.out)
    template_out = Path(args.template_out) if args.template_out else None
    report = write_reduction_outputs(
        outcome, out, template_out, Path(args.report) if args.report else None, source
    )
    if not args.quiet:
        print(
            f"symmetry plane: tilted {report['template']['symmetry_plane']['tilt_deg']:.1f} deg from sagittal"
        )
        for line in summary_lines(outcome.ct.reduction):
            print(line)
        model = report["reduced_model"]
        print(
            f"reduced model: {model['mode']}, {model['bodies']} bod{'y' if model['bodies'] == 1 else 'ies'}"
            + (
                f", the clearance {model['clearance_mm']:g} mm asked, the smallest gap measured "
                f"{model['min_gap_mm']:.2f} mm"
                + (
                    ""
                    if model["clearance_met"]
                    else " (below the clearance; CuraEngine keeps bodies apart from 0.05 mm: check the "
                    "layers, or give a larger --clearance)"
                )
                if model["min_gap_mm"] is not None
                else ""
            )
        )
        t = outcome.timings_s
        print("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()), file=sys.stdout)
        files = report["outputs"]["reduced_files"]
        more = f" (and one file per fragment beside it: {len(files) - 1})" if len(files) > 1 else ""
        print(f"wrote {out}{more}" + (f" and {template_out}" if template_out else ""))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `reduce`."""
    from acetadesk.commands.pipeline_cmds import _add_filter_options
    from acetadesk.reduction.model import CLEARANCE_MM

    p = sub.add_parser(
        "reduce", help="register the fragments onto the mirrored other side: the reduced model to print"
    )
    p.add_argument("input", help="CT: DICOM folder, or NIfTI/NRRD/MHA file, with both sides of the pelvis")
    p.add_argument("--side", required=True, choices=("left", "right"), help="the patient's fractured side")
    p.add_argument(
        "--fragments", required=True, help="fragment labels on the CT grid (1 main fragment, 2..n others)"
    )
    p.add_argument("--out", required=True, help=f"the reduced model ({', '.join(MESH_SUFFIXES)})")
    p.add_argument("--template-out", help="also write the mirror template (the other side mirrored)")
    p.add_argument("--report", help="JSON report: each fragment's transform, displacement and residual")
    p.add_argument("--lower", type=float, default=250.0, help="lower threshold, HU (default 250)")
    p.add_argument(
        "--model",
        default="joined",
        choices=("joined", "apart"),
        help="joined: fragments that meet are one body (default); apart: one shell per fragment (as "
        "`filter --fragments`), --clearance apart",
    )
    p.add_argument(
        "--clearance",
        type=float,
        default=CLEARANCE_MM,
        help=f"gap between the apart bodies, mm ({CLEARANCE_MM}; CuraEngine fuses below 0.05)",
    )
    p.add_argument("--series", help="series UID or index (see `acetadesk series`)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_filter_options(p)
    p.set_defaults(func=cmd_reduce)
