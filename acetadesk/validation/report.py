"""Per-case validation report (HTML, JSON, CSV, pictures) and the cohort table in Table 2 form."""

from __future__ import annotations

import base64
import csv
import html
import io
import json
from datetime import UTC, datetime
from pathlib import Path

from acetadesk import __version__
from acetadesk.base.errors import ValidationError
from acetadesk.base.files_atomic import atomic_write, atomic_write_with
from acetadesk.surface.mesh_files import write_model
from acetadesk.validation.pipeline import ValidationResult
from acetadesk.validation.render import distance_views_png, histogram_png

JSON_NAME = "validation.json"
CSV_NAME = "validation.csv"
HTML_NAME = "report.html"
VIEWS_NAME = "distance_views.png"
HISTOGRAM_NAME = "distance_histogram.png"
MESH_NAME = "planned_distance.vtp"

# The paper's Table 2 columns, then ours.
TABLE2 = [
    ("case", "Model"),
    ("registration_rms_mm", "RMS error registration (mm)"),
    ("n", "N"),
    ("mad_mm", "MAD (mm)"),
    ("std_mm", "STD (mm)"),
    ("max_mm", "MAX (mm)"),
]
EXTRA = [
    ("p95_mm", "P95 (mm)"),
    ("p99_mm", "P99 (mm)"),
    ("within_tolerance", "Within tolerance"),
    ("tolerance_mm", "Tolerance (mm)"),
    ("passed", "Passed"),
    ("method", "Registration"),
]
COLUMNS = TABLE2 + EXTRA


def table_row(result: ValidationResult, case: str) -> dict:
    """The case's row: Table 2 numbers plus percentiles, tolerance share, verdict and method."""
    s = result.summary()
    return {"case": case, **{k: s[k] for k, _ in COLUMNS if k != "case"}}


def _fmt(key: str, value: object) -> str:
    if value is None:
        return "-"
    if key == "within_tolerance":
        return f"{100 * float(value):.1f}%"  # type: ignore[arg-type]
    if key == "passed":
        return "yes" if value else "NO"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def _table_html(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    head = "".join(f"<th>{html.escape(t)}</th>" for _, t in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(k, r.get(k)))}</td>" for k, _ in columns) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'


def _write_csv(path: Path, rows: list[dict]) -> None:
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=[k for k, _ in COLUMNS], extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    atomic_write(path, text.getvalue())


_CSS = (
    "body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;"
    "margin:1em 0}td,th{border:1px solid #999;padding:4px 8px;text-align:right}"
    "th{background:#eee}.pass{color:#1e7b34}.fail{color:#b03a2e}img{max-width:100%}"
    "pre{background:#f6f6f6;padding:1em;overflow:auto}"
)


def write_report(
    result: ValidationResult,
    out_dir: str | Path,
    case: str | None = None,
    inputs: dict | None = None,
) -> Path:
    """Write report.html (self-contained), validation.json/.csv, the PNGs and the coloured mesh."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    case = case or out.name
    s = result.statistics
    row = table_row(result, case)
    views = atomic_write_with(
        out / VIEWS_NAME,
        lambda tmp: distance_views_png(
            result.planned,
            result.distances_mm,
            tmp,
            s.tolerance_mm,
            s.signed,
            f"{case}: planned shell by distance",
        ),
    )
    hist = atomic_write_with(
        out / HISTOGRAM_NAME, lambda tmp: histogram_png(result.distances_mm, tmp, s.tolerance_mm, s.signed)
    )
    write_model(result.planned_polydata(), out / MESH_NAME)
    doc = {
        "case": case,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "acetadesk_version": __version__,
        "inputs": inputs or {},
        "table_row": row,
        **result.to_dict(),
    }
    atomic_write(out / JSON_NAME, json.dumps(doc, indent=1))
    _write_csv(out / CSV_NAME, [row])
    regions = "".join(f"<li>{html.escape(g.describe())}</li>" for g in result.regions)
    params = {
        "validation": result.settings.to_dict(),
        "filter": result.filter_parameters,
        "inputs": inputs or {},
    }
    cls = "pass" if result.passed else "fail"
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8">
<title>Validation of {html.escape(case)}</title><style>{_CSS}</style></head><body>
<h1>Validation of the printed model: {html.escape(case)}</h1>
<p class="{cls}"><b>{html.escape(result.verdict)}</b></p>
<h2>Table 2 row</h2>{_table_html([row], COLUMNS)}
<p>Registration: {html.escape(result.registration.method)}
({html.escape(result.registration.initial_alignment)}); printed model from
{html.escape(result.printed_source)}; distances {"signed" if s.signed else "unsigned"}
(mean signed {_fmt("x", s.mean_signed_mm)} mm).</p>
<h2>Regions beyond tolerance</h2><ul>{regions or "<li>none</li>"}</ul>
<h2>Planned shell coloured by distance</h2>{_img(views)}
<h2>Histogram of distances</h2>{_img(hist)}
<h2>Parameters used</h2><pre>{html.escape(json.dumps(params, indent=1))}</pre>
<h2>Registration</h2><pre>{html.escape(json.dumps(result.registration.to_dict(), indent=1))}</pre>
<p>AcetaDesk {__version__}; numbers in {JSON_NAME} and {CSV_NAME}; the coloured shell in
{MESH_NAME} (opens in 3D Slicer or ParaView).</p></body></html>"""
    return atomic_write(out / HTML_NAME, page)


def read_case_row(report_dir: str | Path) -> dict:
    """The Table 2 row stored in one report folder."""
    p = Path(report_dir) / JSON_NAME
    if not p.is_file():
        raise ValidationError(
            f"{report_dir} holds no {JSON_NAME}; run `acetadesk validate --report DIR` for that case first."
        )
    try:
        return dict(json.loads(p.read_text(encoding="utf-8"))["table_row"])
    except (json.JSONDecodeError, KeyError) as exc:
        raise ValidationError(f"{p} is not a validation report ({exc}).") from exc


def cohort_rows(report_dirs: list[str | Path]) -> list[dict]:
    """One row per validated case, in the given order."""
    if not report_dirs:
        raise ValidationError("Give at least one report folder for the cohort table.")
    return [read_case_row(d) for d in report_dirs]


def cohort_summary(rows: list[dict]) -> dict:
    """Range (min-max) of each number over the cohort, as the paper's text reports them."""
    out: dict = {"cases": len(rows), "passed": sum(bool(r.get("passed")) for r in rows)}
    for key in ("registration_rms_mm", "n", "mad_mm", "std_mm", "max_mm", "p95_mm", "p99_mm"):
        values = [r[key] for r in rows if r.get(key) is not None]
        if values:
            out[key] = {"min": min(values), "max": max(values), "mean": sum(values) / len(values)}
    return out


def format_table(rows: list[dict]) -> str:
    """The cohort table as aligned plain text."""
    cells = [[t for _, t in COLUMNS]] + [[_fmt(k, r.get(k)) for k, _ in COLUMNS] for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) for line in cells)


def write_cohort(
    report_dirs: list[str | Path], out_dir: str | Path, rows: list[dict] | None = None
) -> tuple[Path, list[dict]]:
    """Write cohort.html, cohort.csv and cohort.json for the given report folders (or `rows`).

    Everything is formatted before the first file is written: a bad value never leaves half a set."""
    rows = cohort_rows(report_dirs) if rows is None else rows
    out = Path(out_dir)
    summary = cohort_summary(rows)
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=[k for k, _ in COLUMNS], extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    doc = json.dumps({"rows": rows, "summary": summary}, indent=1, allow_nan=False)
    ranges = "".join(
        f"<li>{html.escape(k)}: {v['min']:.2f} - {v['max']:.2f} (mean {v['mean']:.2f})</li>"
        for k, v in summary.items()
        if isinstance(v, dict)
    )
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>Validation cohort</title>
<style>{_CSS}</style></head><body><h1>Validation of the printed models</h1>
<p>{summary["passed"]} of {summary["cases"]} passed.</p>{_table_html(rows, COLUMNS)}
<ul>{ranges}</ul></body></html>"""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "cohort.csv", text.getvalue())
    atomic_write(out / "cohort.json", doc)
    return atomic_write(out / "cohort.html", page), rows
