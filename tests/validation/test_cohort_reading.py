"""`validate-cohort` reads each report defensively (issue 24): one sentence per bad report, the
rest tabulated, duplicates said, valid JSON only."""

from __future__ import annotations

import json
from pathlib import Path

from acetadesk.cli import main

GOOD = {
    "case": "A",
    "registration_rms_mm": 0.4,
    "n": 1200,
    "mad_mm": 0.21,
    "std_mm": 0.18,
    "max_mm": 1.1,
    "p95_mm": 0.6,
    "p99_mm": 0.9,
    "within_tolerance": 0.97,
    "tolerance_mm": 1.0,
    "passed": True,
    "method": "landmarks + ICP",
}


def _report(folder: Path, content: bytes | str | object) -> Path:
    folder.mkdir(parents=True)
    path = folder / "validation.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    else:
        path.write_text(json.dumps(content))
    return folder


def _cases(tmp_path: Path) -> dict[str, Path]:
    return {
        "good": _report(tmp_path / "good", {"table_row": GOOD}),
        "good2": _report(tmp_path / "good2", {"table_row": {**GOOD, "case": "B", "passed": False}}),
        "binary": _report(tmp_path / "binary", bytes(range(256)) * 4),
        "list": _report(tmp_path / "list", [1, 2, 3]),
        "null row": _report(tmp_path / "null", {"table_row": None}),
        "string row": _report(tmp_path / "string", {"table_row": "x"}),
        "list row": _report(tmp_path / "listrow", {"table_row": [1]}),
        "empty row": _report(tmp_path / "empty", {"table_row": {}}),
        "text numbers": _report(
            tmp_path / "text", {"table_row": {**GOOD, "case": "C", "mad_mm": "0.3", "max_mm": "big"}}
        ),
        "not finite": _report(
            tmp_path / "nan", '{"table_row": {"case": "D", "n": 5, "mad_mm": NaN, "max_mm": Infinity}}'
        ),
        "same case": _report(tmp_path / "again", {"table_row": GOOD}),
    }


def test_bad_reports_are_one_sentence_each_and_the_rest_is_tabulated(tmp_path, capsys) -> None:
    cases = _cases(tmp_path)
    folders = [str(p) for p in cases.values()] + [str(cases["good"])]  # one folder twice
    out = tmp_path / "cohort"
    assert main(["validate-cohort", *folders, "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # valid JSON: json.loads refuses nothing, so check the text too
    assert "NaN" not in captured.out and "Infinity" not in captured.out
    cases_listed = [r["case"] for r in doc["rows"]]
    assert cases_listed == ["A", "B", "C", "D", "A"]
    assert doc["summary"]["cases"] == 5
    problems = [line for line in captured.err.splitlines() if line.startswith("acetadesk: ")]
    assert len(problems) == len(doc["problems"]) and "Traceback" not in captured.err
    said = "\n".join(problems)
    for name, words in (
        ("binary", "is not JSON"),
        ("list", "a JSON list"),
        ("null", "table_row is missing"),
        ("string", "table_row is str"),
        ("listrow", "table_row is list"),
        ("empty", "no Table 2 numbers"),
        ("text", "max_mm is not a number"),
        ("nan", "are not a number"),
        ("good", "given twice: counted once"),
        ("again", "case 'A' is in two reports"),
    ):
        assert any(str(tmp_path / name) in p and words in p for p in problems), (name, said)
    c = next(r for r in doc["rows"] if r["case"] == "C")
    assert c["mad_mm"] == 0.3 and c["max_mm"] is None
    written = json.loads((out / "cohort.json").read_text())
    assert written["summary"]["cases"] == 5 and (out / "cohort.csv").read_text().count("\n") == 6


def test_no_readable_report_is_one_sentence(tmp_path, capsys) -> None:
    bad = _report(tmp_path / "bad", b"\x00\x01garbage")
    out = tmp_path / "cohort"
    assert main(["validate-cohort", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("acetadesk: none of the reports could be read") and len(err) == 1
    assert not (out / "cohort.csv").exists()
