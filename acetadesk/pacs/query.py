"""C-ECHO and C-FIND: test a node, find the studies of a patient and their series, list images.

A PACS answers a loose search with as many matches as it holds, one message each. `find` keeps the
first `limit` studies (newest first once sorted), sends C-CANCEL for the rest and says the list is
cut short, so that a search for "everything since 2010" neither freezes the window nor fills the
memory; progress is reported per match and Cancel aborts the association at once. Matches carry
the patient's name and ID for the screen only: their repr hides them, nothing here logs them.
"""

from __future__ import annotations

import datetime as dt
import itertools
import re
import time
from dataclasses import dataclass, field

from pydicom.dataset import Dataset
from pynetdicom import build_context
from pynetdicom.association import Association

from acetadesk.base.errors import PacsError
from acetadesk.base.progress import Task
from acetadesk.pacs.association import FIND, VERIFICATION, connect, park_reactor, require_context
from acetadesk.pacs.nodes import PacsNode, TlsFiles

DEFAULT_LIMIT = 200
"""Studies kept from one search; more matches are cut off with C-CANCEL and the user is told."""
CANCEL_GRACE_S = 10.0
"""After C-CANCEL, how long the PACS may go on sending matches before the association is aborted."""

QUICK_REFUSAL_S = 5.0
"""A PACS that drops the association this soon after a request, without answering, refused it."""

_DATE = re.compile(r"^(\d{8})?(-)?(\d{8})?$")
_PENDING = (0xFF00, 0xFF01)


def check_date_range(text: str) -> str:
    """'YYYYMMDD', 'YYYYMMDD-YYYYMMDD', 'YYYYMMDD-' or '-YYYYMMDD' (real dates), or ''."""
    value = str(text).strip()
    m = _DATE.match(value)
    if not value:
        return ""
    if not m or not (m.group(1) or m.group(3)) or (m.group(1) and m.group(3) and not m.group(2)):
        raise PacsError(
            f"The study date {value!r} is not YYYYMMDD or YYYYMMDD-YYYYMMDD (e.g. 20261201-20261214)."
        )
    for part in (m.group(1), m.group(3)):
        if part:
            try:
                dt.datetime.strptime(part, "%Y%m%d")
            except ValueError:
                raise PacsError(f"The study date {part} is not a date; give it as YYYYMMDD.") from None
    if m.group(1) and m.group(3) and m.group(1) > m.group(3):
        raise PacsError(f"The study date range {value} ends before it begins.")
    return value


@dataclass
class QueryCriteria:
    """What the user searches for; empty fields match everything."""

    patient_id: str = ""
    patient_name: str = ""
    accession: str = ""
    study_date: str = ""
    modality: str = "CT"

    def checked(self) -> QueryCriteria:
        """These criteria with the date range checked and the text fields stripped."""
        for name, value in (("patient ID", self.patient_id), ("patient name", self.patient_name)):
            if "\\" in value:
                raise PacsError(f"The {name} may not hold a backslash.")
        return QueryCriteria(
            self.patient_id.strip(),
            self.patient_name.strip(),
            self.accession.strip(),
            check_date_range(self.study_date),
            self.modality.strip().upper(),
        )

    def __repr__(self) -> str:
        return f"QueryCriteria(<hidden>, study_date={self.study_date!r}, modality={self.modality!r})"


@dataclass
class SeriesMatch:
    """One series a PACS holds (no patient identity)."""

    study_uid: str
    series_uid: str
    modality: str
    description: str
    images: int | None
    series_number: int | None = None
    series_date: str = ""

    def as_json(self) -> dict:
        """The series as `pacs find --json` prints it."""
        return {
            "study_uid": self.study_uid,
            "series_uid": self.series_uid,
            "modality": self.modality,
            "description": self.description,
            "images": self.images,
            "series_number": self.series_number,
            "series_date": self.series_date,
        }


@dataclass(repr=False)
class StudyMatch:
    """One study and its series; name and ID are for the screen only."""

    study_uid: str
    study_date: str = ""
    description: str = ""
    accession: str = ""
    patient_name: str = ""
    patient_id: str = ""
    birth_date: str = ""
    modalities: str = ""
    series: list[SeriesMatch] = field(default_factory=list)

    def __repr__(self) -> str:  # identity stays out of logs and tracebacks
        return f"StudyMatch(<hidden>, study_date={self.study_date!r}, series={len(self.series)})"


@dataclass
class FindResult:
    """The answer to one search."""

    studies: list[StudyMatch]
    truncated: bool = False
    limit: int = DEFAULT_LIMIT

    def series(self) -> list[SeriesMatch]:
        """Every series of every study, in the studies' order."""
        return [s for st in self.studies for s in st.series]

    def summary(self) -> str:
        """'3 studies, 7 series' plus what to do when the list was cut short."""
        n = len(self.studies)
        text = f"{n} {'study' if n == 1 else 'studies'}, {len(self.series())} series"
        if self.truncated:
            text += (
                f"; more than {self.limit} studies match, only the newest {self.limit} are listed: "
                "narrow the search (patient ID, a date range)"
            )
        return text


def _text(ds: Dataset, keyword: str) -> str:
    value = ds.get(keyword, "")
    return str(value if value is not None else "").strip()


def _number(ds: Dataset, keyword: str) -> int | None:
    try:
        return int(str(ds.get(keyword, "")).strip())
    except ValueError:
        return None


def _status_sentence(code: int, node: PacsNode, what: str) -> str:
    if code == 0xA700:
        return f"{node.label()} is out of resources for this {what}; try again later."
    if code == 0x0122 or code == 0xA900:
        return f"{node.label()} does not support this kind of {what}; ask its administrator."
    if code == 0x0124:
        return (
            f"{node.label()} does not allow this computer to {what}; "
            "ask its administrator to allow our AE title."
        )
    return (
        f"{node.label()} could not carry out the {what} (DICOM status 0x{code:04X}); "
        "try again or ask its administrator."
    )


def broken_off(assoc: Association, node: PacsNode, what: str, answered: bool, started: float) -> str:
    """Why an operation got no answer: a PACS that ends the association at once after it was
    accepted usually does not know our AE title for that service."""
    if not answered and time.monotonic() - started < QUICK_REFUSAL_S:
        ours = str(assoc.requestor.ae_title).strip()
        return (
            f"{node.label()} broke off the connection when asked for the {what}: a PACS does this for a "
            f"calling AE title it does not know; ask its administrator to register {ours} (this computer), "
            "or check our AE title."
        )
    return (
        f"{node.label()} stopped answering during the {what} (after {time.monotonic() - started:.0f} s); "
        "try again."
    )


_message_ids = itertools.count()


def matches(
    assoc: Association, query: Dataset, node: PacsNode, limit: int, task: Task, what: str = "search"
) -> tuple[list[Dataset], bool]:
    """The identifiers matching `query` (at most `limit`) and whether more were cut off."""
    msg_id = next(_message_ids) % 65535 + 1
    found: list[Dataset] = []
    cancelled_at: float | None = None
    park_reactor(assoc)
    started = time.monotonic()
    for status, identifier in assoc.send_c_find(query, FIND, msg_id=msg_id):
        if not status:
            raise PacsError(broken_off(assoc, node, what, bool(found), started))
        code = int(status.get("Status", 0xC000))
        if code in _PENDING:
            if cancelled_at is None and identifier is not None:
                found.append(identifier)
                if len(found) > limit:
                    assoc.send_c_cancel(msg_id, query_model=FIND)
                    cancelled_at = time.monotonic()
            elif cancelled_at is not None and time.monotonic() - cancelled_at > CANCEL_GRACE_S:
                assoc.abort()  # a PACS that ignores C-CANCEL: stop listening to it
                break
            task.report(f"Searching {node.name}", min(0.99, len(found) / max(1, limit)))
        elif code in (0x0000, 0xFE00):
            break
        else:
            raise PacsError(_status_sentence(code, node, what))
    truncated = len(found) > limit
    return found[:limit], truncated


def study_query(criteria: QueryCriteria) -> Dataset:
    """The study-level C-FIND identifier for `criteria` (return keys empty)."""
    q = Dataset()
    q.QueryRetrieveLevel = "STUDY"
    q.StudyInstanceUID = ""
    q.PatientName = criteria.patient_name
    q.PatientID = criteria.patient_id
    q.PatientBirthDate = ""
    q.AccessionNumber = criteria.accession
    q.StudyDate = criteria.study_date
    q.StudyDescription = ""
    q.ModalitiesInStudy = criteria.modality
    q.NumberOfStudyRelatedInstances = ""
    return q


def series_query(study_uid: str, modality: str = "", series_uid: str = "") -> Dataset:
    """The series-level C-FIND identifier of one study."""
    q = Dataset()
    q.QueryRetrieveLevel = "SERIES"
    q.StudyInstanceUID = study_uid
    q.SeriesInstanceUID = series_uid
    q.Modality = modality
    q.SeriesDescription = ""
    q.SeriesNumber = ""
    q.SeriesDate = ""
    q.NumberOfSeriesRelatedInstances = ""
    return q


def _study(ds: Dataset) -> StudyMatch:
    return StudyMatch(
        study_uid=_text(ds, "StudyInstanceUID"),
        study_date=_text(ds, "StudyDate"),
        description=_text(ds, "StudyDescription"),
        accession=_text(ds, "AccessionNumber"),
        patient_name=_text(ds, "PatientName"),
        patient_id=_text(ds, "PatientID"),
        birth_date=_text(ds, "PatientBirthDate"),
        modalities=_text(ds, "ModalitiesInStudy"),
    )


def _series(ds: Dataset, study_uid: str) -> SeriesMatch:
    return SeriesMatch(
        study_uid=_text(ds, "StudyInstanceUID") or study_uid,
        series_uid=_text(ds, "SeriesInstanceUID"),
        modality=_text(ds, "Modality"),
        description=_text(ds, "SeriesDescription"),
        images=_number(ds, "NumberOfSeriesRelatedInstances"),
        series_number=_number(ds, "SeriesNumber"),
        series_date=_text(ds, "SeriesDate"),
    )


def find_series_of(
    assoc: Association, node: PacsNode, study_uid: str, modality: str, task: Task
) -> list[SeriesMatch]:
    """The series of one study (of `modality` when given)."""
    found, _ = matches(assoc, series_query(study_uid, modality), node, 10_000, task, "search")
    series = [_series(ds, study_uid) for ds in found]
    series = [s for s in series if s.series_uid and (not modality or s.modality.upper() == modality)]
    return sorted(
        series, key=lambda s: (s.series_number if s.series_number is not None else 1 << 30, s.description)
    )


def find(
    node: PacsNode,
    our_ae: str,
    criteria: QueryCriteria,
    *,
    limit: int = DEFAULT_LIMIT,
    tls: TlsFiles | None = None,
    task: Task | None = None,
) -> FindResult:
    """The studies matching `criteria` with their series, newest first, at most `limit` studies."""
    task = task or Task()
    criteria = criteria.checked()
    if limit < 1:
        raise PacsError("The search limit must be at least 1.")
    with connect(node, our_ae, [build_context(FIND)], tls=tls, cancel=task.cancel) as assoc:
        require_context(assoc, FIND, node, "C-FIND")
        found, truncated = matches(assoc, study_query(criteria), node, limit, task)
        studies = [_study(ds) for ds in found if _text(ds, "StudyInstanceUID")]
        studies.sort(key=lambda s: s.study_date, reverse=True)
        for i, study in enumerate(studies):
            n = len(studies)
            task.report(f"Listing the series of {n} {'study' if n == 1 else 'studies'}", i / max(1, n))
            study.series = find_series_of(
                assoc, node, study.study_uid, criteria.modality, Task(cancel=task.cancel)
            )
    if criteria.modality:  # a PACS may ignore ModalitiesInStudy: drop studies without such a series
        studies = [s for s in studies if s.series]
    return FindResult(studies, truncated, limit)


def find_one_series(
    assoc: Association, node: PacsNode, series_uid: str, study_uid: str = "", task: Task | None = None
) -> SeriesMatch:
    """The series with this UID (its study found when not given); one sentence when unknown."""
    task = task or Task()
    q = series_query(study_uid, "", series_uid)
    found, _ = matches(assoc, q, node, 10, task)
    series = [_series(ds, study_uid) for ds in found if _text(ds, "SeriesInstanceUID") == series_uid]
    if not series:
        raise PacsError(
            f"{node.label()} holds no series {series_uid}; check the UID (`acetadesk pacs find` lists them)."
        )
    return series[0]


def instances(
    assoc: Association, node: PacsNode, study_uid: str, series_uid: str, task: Task
) -> dict[str, str] | None:
    """SOP instance UID -> SOP class UID of every image of the series, or None when the PACS does
    not list images (an image-level query is optional for a PACS)."""
    q = Dataset()
    q.QueryRetrieveLevel = "IMAGE"
    q.StudyInstanceUID = study_uid
    q.SeriesInstanceUID = series_uid
    q.SOPInstanceUID = ""
    q.SOPClassUID = ""
    try:
        found, _ = matches(assoc, q, node, 100_000, task, "listing of images")
    except PacsError:
        if not assoc.is_established:
            raise
        return None
    return {
        _text(ds, "SOPInstanceUID"): _text(ds, "SOPClassUID") for ds in found if _text(ds, "SOPInstanceUID")
    }


def echo(node: PacsNode, our_ae: str, tls: TlsFiles | None = None, task: Task | None = None) -> float:
    """C-ECHO `node`; the round trip in milliseconds (raises PacsError with the reason)."""
    task = task or Task()
    with connect(node, our_ae, [build_context(VERIFICATION)], tls=tls, cancel=task.cancel) as assoc:
        require_context(assoc, VERIFICATION, node, "C-ECHO")
        park_reactor(assoc)
        started = time.perf_counter()
        status = assoc.send_c_echo()
        took = (time.perf_counter() - started) * 1000.0
        if not status:
            raise PacsError(f"{node.label()} did not answer the C-ECHO; try again.")
        code = int(status.get("Status", 0xC000))
        if code != 0:
            raise PacsError(_status_sentence(code, node, "echo"))
    return took
