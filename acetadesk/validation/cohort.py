"""Reading the cohort's reports defensively: each bad report is one sentence, the rest tabulated.

`validate-cohort` gathers the `validation.json` of many report folders, some of them copied,
edited or damaged by hand. A report that cannot be used (missing, binary, not JSON, not an object,
no Table 2 row) is said in one sentence and left out; numbers given as text are read as numbers,
values that are not finite numbers are shown as '-'; a folder given twice and a case name used by
two reports are said. What comes out is plain, valid JSON (no NaN or Infinity).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from acetadesk.base.errors import ValidationError
from acetadesk.validation.report import COLUMNS, JSON_NAME

NUMBER_KEYS = ("registration_rms_mm", "n", "mad_mm", "std_mm", "max_mm", "p95_mm", "p99_mm")
SHARE_KEYS = ("within_tolerance", "tolerance_mm")
REQUIRED = ("n", "mad_mm")
"""A Table 2 row has at least these."""
MAX_REPORT_BYTES = 50_000_000


@dataclass
class Cohort:
    """The rows that could be read and one sentence per problem found."""

    rows: list[dict] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _number(value: object) -> float | int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value):
        return value
    return None


def _clean_row(raw: dict, where: str, problems: list[str]) -> dict:
    row: dict = {}
    bad: list[str] = []
    for key, _ in COLUMNS:
        value = raw.get(key)
        if key in NUMBER_KEYS or key in SHARE_KEYS:
            number = _number(value)
            if value is not None and number is None:
                bad.append(key)
            row[key] = number
        elif key == "passed":
            row[key] = value if isinstance(value, bool) else None
        else:
            row[key] = None if value is None else str(value)
    if bad:
        problems.append(
            f"{where}: {', '.join(bad)} {'is' if len(bad) == 1 else 'are'} not a number: shown as -."
        )
    return row


def read_report_row(folder: str | Path) -> tuple[dict | None, str | None]:
    """The Table 2 row of one report folder, or None and the sentence that says why not."""
    folder = Path(folder)
    path = folder / JSON_NAME
    if not path.is_file():
        return None, f"{folder} holds no {JSON_NAME} (run `acetadesk validate --report DIR` for that case)."
    try:
        if path.stat().st_size > MAX_REPORT_BYTES:
            return None, f"{path} is too large to be a validation report."
        text = path.read_bytes().decode("utf-8")
        doc = json.loads(text)
    except OSError as exc:
        return None, f"{path} cannot be read ({exc.strerror or exc})."
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None, f"{path} is not JSON (a damaged or binary file)."
    if not isinstance(doc, dict):
        return None, f"{path} is not a validation report (a JSON {type(doc).__name__}, not an object)."
    raw = doc.get("table_row")
    if not isinstance(raw, dict):
        return (
            None,
            f"{path} has no table row (table_row is {'missing' if raw is None else type(raw).__name__}).",
        )
    if any(raw.get(k) is None for k in REQUIRED):
        return None, f"{path} has no Table 2 numbers (no {' or '.join(REQUIRED)})."
    return raw, None


def read_cohort(report_dirs: list[str | Path]) -> Cohort:
    """Rows of every usable report, in the given order; each problem in one sentence."""
    if not report_dirs:
        raise ValidationError("Give at least one report folder for the cohort table.")
    cohort = Cohort()
    seen: dict[Path, str] = {}
    cases: dict[str, str] = {}
    for folder in report_dirs:
        key = Path(folder).expanduser().resolve()
        if key in seen:
            cohort.problems.append(f"{folder} was given twice: counted once.")
            continue
        seen[key] = str(folder)
        raw, problem = read_report_row(folder)
        if raw is None:
            cohort.problems.append(str(problem))
            continue
        row = _clean_row(raw, str(Path(folder) / JSON_NAME), cohort.problems)
        if not row.get("case"):
            row["case"] = Path(folder).name
        name = str(row["case"])
        if name in cases:
            cohort.problems.append(
                f"case {name!r} is in two reports ({cases[name]} and {folder}): both are listed; "
                "check that they are different prints"
            )
        cases.setdefault(name, str(folder))
        cohort.rows.append(row)
    if not cohort.rows:
        raise ValidationError(
            "none of the reports could be read: "
            + " ".join(cohort.problems[:3])
            + (f" (and {len(cohort.problems) - 3} more)" if len(cohort.problems) > 3 else "")
        )
    return cohort
