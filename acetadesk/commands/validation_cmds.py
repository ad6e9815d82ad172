"""`acetadesk validate` (one printed model against its plan) and `acetadesk validate-cohort`."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

from acetadesk.base.errors import ValidationError
from acetadesk.base.progress import Task
from acetadesk.commands.checks import finite, positive, shown

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `validate` and `validate-cohort` subcommands."""
    from acetadesk.validation.distance import DEFAULT_MIN_FRACTION_WITHIN, DEFAULT_TOLERANCE_MM
    from acetadesk.validation.pipeline import PLA_PRINT_BAND

    p = subparsers.add_parser(
        "validate",
        help="measure a printed model (its CT or a surface scan) against the plan",
        description="Register the printed model to the planned shell (landmarks, or automatic), "
        "then measure for every planned vertex the distance to the printed surface. Exit status "
        "0 when it passes, 1 when it fails the tolerance.",
    )
    p.add_argument("--planned", required=True, metavar="SHELL", help="the planned shell (STL...)")
    p.add_argument(
        "--printed",
        required=True,
        metavar="CT_OR_MESH",
        help="the print's CT (DICOM folder, NIfTI/NRRD/MHA) or surface scan (STL/PLY/OBJ)",
    )
    p.add_argument(
        "--landmarks-planned",
        metavar="FILE",
        help="landmarks on the plan: .json (LPS mm), Slicer .fcsv or .mrk.json",
    )
    p.add_argument("--landmarks-printed", metavar="FILE", help="the same landmarks on the print")
    p.add_argument("--no-refine", action="store_true", help="landmarks only: no surface refinement (ICP)")
    p.add_argument("--scaling", action="store_true", help="let the landmark transform scale")
    p.add_argument(
        "--tolerance",
        type=float,
        default=DEFAULT_TOLERANCE_MM,
        metavar="MM",
        help=f"distance tolerance (default {DEFAULT_TOLERANCE_MM:g} mm)",
    )
    p.add_argument(
        "--min-within",
        type=float,
        default=DEFAULT_MIN_FRACTION_WITHIN,
        metavar="SHARE",
        help="share of the surface within tolerance needed to pass "
        f"(default {DEFAULT_MIN_FRACTION_WITHIN:g})",
    )
    p.add_argument(
        "--pla-lower-hu",
        type=float,
        default=PLA_PRINT_BAND.lower_hu,
        metavar="HU",
        help=f"CT: lower end of the PLA band (default {PLA_PRINT_BAND.lower_hu:g})",
    )
    p.add_argument(
        "--pla-upper-hu",
        type=float,
        default=PLA_PRINT_BAND.upper_hu,
        metavar="HU",
        help=f"CT: upper end of the PLA band (default {PLA_PRINT_BAND.upper_hu:g})",
    )
    p.add_argument(
        "--filter-parameters",
        metavar="JSON",
        help="CT: the case's filter parameters (JSON object); paper defaults if absent",
    )
    p.add_argument(
        "--no-refilter",
        action="store_true",
        help="CT: compare the thresholded surface without running the surface filter",
    )
    p.add_argument("--report", metavar="DIR", help="write the report (HTML, JSON, CSV, PNG) here")
    p.add_argument("--case", help="case name in the report (default: the report folder's name)")
    p.add_argument("--json", action="store_true", help="print the numbers as one JSON object")
    p.set_defaults(func=run_validate)

    c = subparsers.add_parser(
        "validate-cohort",
        help="the Table 2 of several validated cases",
        description="Collect the validation.json of several report folders into one table.",
    )
    c.add_argument("reports", nargs="+", metavar="DIR", help="report folders of `validate`")
    c.add_argument("--out", metavar="DIR", help="also write cohort.html/.csv/.json here")
    c.add_argument("--json", action="store_true", help="print rows and summary as JSON")
    c.set_defaults(func=run_cohort)


def _progress_logger():
    last = {"stage": None}

    def progress(stage: str, fraction: float) -> None:
        if stage != last["stage"]:
            last["stage"] = stage
            log.info("%s", stage)

    return progress


def _filter_parameters(path: str | None) -> dict | None:
    if path is None:
        return None
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValidationError(f"Cannot read filter parameters from {path} ({exc}).") from exc
    if not isinstance(doc, dict):
        raise ValidationError(f"{path}: filter parameters must be a JSON object.")
    return doc


def _check_numbers(args: argparse.Namespace) -> None:
    """Refuse values that cannot make sense before anything is read."""
    positive("--tolerance", args.tolerance)
    finite("--min-within", args.min_within)
    if not 0 < args.min_within <= 1:
        raise ValidationError(
            f"--min-within is a share of the surface: give a number above 0 and at "
            f"most 1 (got {shown(args.min_within)})"
        )
    finite("--pla-lower-hu", args.pla_lower_hu)
    finite("--pla-upper-hu", args.pla_upper_hu)
    if args.pla_upper_hu <= args.pla_lower_hu:
        raise ValidationError(
            f"--pla-upper-hu must be above --pla-lower-hu (got {shown(args.pla_lower_hu)} "
            f"and {shown(args.pla_upper_hu)})"
        )


MM_DECIMALS = 4
FRACTION_DECIMALS = 6


def rounded_summary(summary: dict) -> dict:
    """The numbers as --json prints them: mm to 4 decimals (0.1 um), fractions to 6; the result
    itself (and the report's validation.json) keeps full precision."""
    out = {}
    for key, value in summary.items():
        if isinstance(value, float) and math.isfinite(value):
            value = round(value, MM_DECIMALS if key.endswith("_mm") else FRACTION_DECIMALS)
        out[key] = value
    return out


def run_validate(args: argparse.Namespace) -> int:
    """Validate one printed model; print the numbers; write the report if asked."""
    from acetadesk.validation.geometry import load_mesh
    from acetadesk.validation.landmarks import read_landmarks
    from acetadesk.validation.pipeline import (
        HounsfieldBand,
        ValidationSettings,
        load_printed,
        validate,
    )
    from acetadesk.validation.report import write_report

    if (args.landmarks_planned is None) != (args.landmarks_printed is None):
        raise ValidationError(
            "Give both --landmarks-planned and --landmarks-printed, or neither (automatic alignment)."
        )
    _check_numbers(args)
    if args.report:
        _check_report_folder(args.report, "--report")
    task = Task(progress=_progress_logger())
    planned = load_mesh(args.planned)
    printed = load_printed(args.printed, task=task)
    landmarks = None
    if args.landmarks_planned:
        landmarks = (read_landmarks(args.landmarks_planned), read_landmarks(args.landmarks_printed))
    settings = ValidationSettings(
        tolerance_mm=args.tolerance,
        min_fraction_within=args.min_within,
        refine=not args.no_refine,
        allow_scaling=args.scaling,
        band=HounsfieldBand("PLA print", args.pla_lower_hu, args.pla_upper_hu),
        refilter_ct=not args.no_refilter,
    )
    result = validate(
        planned,
        printed,
        landmarks=landmarks,
        settings=settings,
        filter_parameters=_filter_parameters(args.filter_parameters),
        task=task,
    )
    report = None
    if args.report:
        inputs = {
            k: getattr(args, k)
            for k in ("planned", "printed", "landmarks_planned", "landmarks_printed", "filter_parameters")
        }
        report = write_report(result, args.report, args.case, inputs)
    if args.json:
        out = rounded_summary(result.summary())
        if report is not None:
            out["report"] = str(report)
        print(json.dumps(out))
    else:
        s, r = result.statistics, result.registration
        print(f"registration: {r.method}, RMS {r.rms_mm:.2f} mm")
        print(
            f"N {s.n}  MAD {s.mad_mm:.2f}  STD {s.std_mm:.2f}  MAX {s.max_mm:.2f}  "
            f"P95 {s.p95_mm:.2f}  P99 {s.p99_mm:.2f} mm"
        )
        print(result.verdict)
        if report is not None:
            print(f"report: {report}")
    return 0 if result.passed else 1


def _check_report_folder(folder: str, option: str) -> None:
    """The report folder can be written (created inside an existing folder): said before the work."""
    from acetadesk.base.files_atomic import check_writable

    path = Path(folder).expanduser()
    check_writable(path / "report.html", option, create_folder=path.parent.is_dir())


def run_cohort(args: argparse.Namespace) -> int:
    """Print (and write) the cohort table of several report folders; each bad report one sentence."""
    from acetadesk.validation.cohort import read_cohort
    from acetadesk.validation.report import cohort_summary, format_table, write_cohort

    if args.out:
        _check_report_folder(args.out, "--out")
    cohort = read_cohort(args.reports)
    for problem in cohort.problems:
        print(f"acetadesk: {problem}", file=sys.stderr)
    rows = cohort.rows
    path = write_cohort(args.reports, args.out, rows)[0] if args.out else None
    if args.json:
        doc = {"rows": rows, "summary": cohort_summary(rows), "problems": cohort.problems}
        print(json.dumps(doc, allow_nan=False))
    else:
        print(format_table(rows))
        if path is not None:
            print(f"cohort table: {path}", file=sys.stderr)
    return 0
