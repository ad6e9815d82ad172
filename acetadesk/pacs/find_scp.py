"""C-FIND over the series the listener received, so that a sender (or `findscu`) can check them.

Patient and study roots, PATIENT, STUDY and SERIES levels; single values, UID
lists, `*`/`?` wildcards and date ranges match as PS3.4 C.2.2.2 says; other keys are returned
empty. Only calling AE titles the listener allows get this far.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from pydicom.dataset import Dataset

from acetadesk.pacs.cache import CachedSeries, list_series

_LEVEL_KEYS = {
    "PATIENT": ("PatientID", "PatientName"),
    "STUDY": ("StudyInstanceUID",),
    "SERIES": ("SeriesInstanceUID",),
}


def _record(s: CachedSeries, study: list[CachedSeries]) -> dict[str, str]:
    p = s.patient
    return {
        "PatientName": p.name,
        "PatientID": p.patient_id,
        "PatientBirthDate": p.birth_date,
        "StudyInstanceUID": s.study_uid,
        "StudyDate": p.study_date,
        "StudyDescription": s.study_description,
        "AccessionNumber": s.accession,
        "ModalitiesInStudy": "\\".join(sorted({x.modality for x in study if x.modality})),
        "NumberOfStudyRelatedSeries": str(len(study)),
        "NumberOfStudyRelatedInstances": str(sum(x.images for x in study)),
        "SeriesInstanceUID": s.series_uid,
        "Modality": s.modality,
        "SeriesDescription": s.description,
        "SeriesNumber": "" if s.series_number is None else str(s.series_number),
        "NumberOfSeriesRelatedInstances": str(s.images),
    }


def _matches(wanted: str, value: str, vr: str) -> bool:
    if not wanted or wanted == "*":
        return True
    if vr == "UI":
        return value in wanted.split("\\")
    if vr == "DA" and "-" in wanted:
        lo, _, hi = wanted.partition("-")
        return bool(value) and (not lo or value >= lo) and (not hi or value <= hi)
    if vr == "CS" and "\\" in value:  # ModalitiesInStudy: any of the study's
        return any(_matches(wanted, v, vr) for v in value.split("\\"))
    if "*" in wanted or "?" in wanted:
        return fnmatch.fnmatchcase(
            value.upper() if vr == "PN" else value, wanted.upper() if vr == "PN" else wanted
        )
    return value.upper() == wanted.upper() if vr == "PN" else value == wanted


def answers(query: Dataset, root: Path) -> Iterator[Dataset]:
    """The identifiers matching `query` among the series under `root`."""
    level = str(query.get("QueryRetrieveLevel", "")).upper()
    series = [s for s in list_series(root) if s.complete]
    studies: dict[str, list[CachedSeries]] = {}
    for s in series:
        studies.setdefault(s.study_uid, []).append(s)
    seen: set[tuple[str, ...]] = set()
    for s in series:
        record = _record(s, studies[s.study_uid])
        ok = True
        for elem in query:
            if elem.keyword in ("QueryRetrieveLevel", "SpecificCharacterSet") or elem.keyword not in record:
                continue
            wanted = "" if elem.value is None else str(elem.value)
            if elem.VM > 1:  # a list of UIDs (or values): any of them matches
                wanted = "\\".join(str(v) for v in elem.value)
            if not _matches(wanted, record[elem.keyword], elem.VR):
                ok = False
                break
        if not ok:
            continue
        key = tuple(record[k] for k in _LEVEL_KEYS.get(level, ("SeriesInstanceUID",)))
        if key in seen:
            continue
        seen.add(key)
        out = Dataset()
        out.QueryRetrieveLevel = level
        if "SpecificCharacterSet" in query or any(ord(c) > 127 for c in record["PatientName"]):
            out.SpecificCharacterSet = "ISO_IR 192"
        for elem in query:
            if elem.keyword in ("QueryRetrieveLevel", "SpecificCharacterSet") or not elem.keyword:
                continue
            setattr(out, elem.keyword, record.get(elem.keyword, ""))
        yield out


def find_handler(root: Path) -> Callable[[Any], Iterator[tuple[int, Dataset | None]]]:
    """pynetdicom's EVT_C_FIND handler answering from the series under `root`."""

    def handle(event: Any) -> Iterator[tuple[int, Dataset | None]]:
        query = event.identifier
        level = str(query.get("QueryRetrieveLevel", "")).upper()
        if level not in _LEVEL_KEYS:
            yield 0xC000, None  # IMAGE level (or none): not offered
            return
        for answer in answers(query, root):
            if event.is_cancelled:
                yield 0xFE00, None
                return
            yield 0xFF00, answer

    return handle
