"""A case on disk: one folder `NAME.acetacase/` holding everything one patient's model needs.

Layout::

    case.json             manifest: CT reference, threshold, filter parameters, models, estimates,
                          jobs, the per-step record, the edit history's descriptions, view state
    segmentation.npz      the mask (bit-packed) and the undo history (each edit's XOR patch)
    ct.nrrd               a de-identified copy of the CT, only when its path would reveal identity
    models/*.stl|*.vtp    the shell, the segmented model, the open outer surface
    gcode/*.gcode         sliced jobs

Every file is written to a temporary name and moved into place, the manifest last, so a crash
mid-save leaves the previous save readable. De-identified by default: the patient's name, ID and
dates are written only when the caller asks (`include_patient=True`); a CT path that names the
patient is replaced by an embedded copy of the CT.

Autosave and crash recovery: a running session holds a lock file in the user's data folder naming
its case folder; a lock whose process is gone marks a session that ended without closing, and
`recoverable_sessions()` offers its case to reopen.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
import uuid
import zlib
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import CaseError
from acetadesk.base.paths import user_data_dir
from acetadesk.imaging.volume import PatientInfo, Volume
from acetadesk.segmentation.labelmap import Change, LabelMap, pack_mask

CASE_SUFFIX = ".acetacase"
MANIFEST = "case.json"
SEGMENTATION = "segmentation.npz"
EMBEDDED_CT = "ct.nrrd"
SCHEMA = 1
GEOMETRY_TOL_MM = 1e-3


def now_iso() -> str:
    """Local time, seconds precision, ISO 8601 with offset."""
    return datetime.now().astimezone().isoformat(timespec="seconds")


@dataclass
class CtReference:
    """Where the case's CT is and the grid it must have when reopened."""

    path: str | None
    series_uid: str | None
    shape_kji: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    direction: list[float]
    embedded: str | None = None  # file name of a de-identified copy inside the case

    @classmethod
    def of(cls, volume: Volume, path: str | os.PathLike[str] | None, series_uid: str | None) -> CtReference:
        """The reference of a loaded CT."""
        return cls(
            path=str(Path(path).expanduser().resolve()) if path else None,
            series_uid=series_uid,
            shape_kji=tuple(int(n) for n in volume.array.shape),  # type: ignore[arg-type]
            spacing=tuple(volume.spacing),  # type: ignore[arg-type]
            origin=tuple(volume.origin),  # type: ignore[arg-type]
            direction=[float(v) for v in np.asarray(volume.direction).ravel()],
        )

    def matches(self, volume: Volume) -> bool:
        """True when `volume` lies on this reference's grid."""
        return (
            tuple(volume.array.shape) == tuple(self.shape_kji)
            and np.allclose(volume.spacing, self.spacing, atol=GEOMETRY_TOL_MM)
            and np.allclose(volume.origin, self.origin, atol=GEOMETRY_TOL_MM)
            and np.allclose(np.ravel(volume.direction), self.direction, atol=1e-5)
        )


@dataclass
class StepRecord:
    """One thing done to the case: which step, with which parameters, how long it took."""

    step: str
    started: str
    duration_s: float
    parameters: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] = field(default_factory=dict)


@dataclass
class Case:
    """Everything about a case except the voxels and the meshes (those live in files beside it)."""

    label: str
    case_id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    created: str = field(default_factory=now_iso)
    modified: str = field(default_factory=now_iso)
    ct: CtReference | None = None
    threshold: dict[str, Any] = field(default_factory=dict)
    filter_parameters: dict[str, Any] = field(default_factory=dict)
    filter_report: dict[str, Any] = field(default_factory=dict)
    models: dict[str, dict[str, Any]] = field(default_factory=dict)
    estimates: dict[str, dict[str, Any]] = field(default_factory=dict)
    jobs: list[dict[str, Any]] = field(default_factory=list)
    record: list[StepRecord] = field(default_factory=list)
    history: list[str] = field(default_factory=list)
    ui_state: dict[str, Any] = field(default_factory=dict)
    # the Validate step: landmark pairs, the printed model (path only when it names no patient),
    # tolerance, ICP refinement, the last result's numbers
    validation: dict[str, Any] = field(default_factory=dict)
    target_time: str | None = None  # when the model is needed (ISO), e.g. the next morning's surgery
    notes: str = ""
    patient: dict[str, str] | None = None  # only when the user asked to keep identity in the case

    def record_step(
        self, step: str, started: float, parameters: dict | None = None, result: dict | None = None
    ) -> StepRecord:
        """Append what was done; `started` is a `time.time()` taken when the step began."""
        rec = StepRecord(
            step,
            datetime.fromtimestamp(started).astimezone().isoformat(timespec="seconds"),
            round(time.time() - started, 3),
            _jsonable(parameters or {}),
            _jsonable(result or {}),
        )
        self.record.append(rec)
        return rec

    def total_time_s(self, steps: Iterable[str] | None = None) -> float:
        """Seconds spent in the recorded steps (all, or only those named)."""
        wanted = set(steps) if steps is not None else None
        return sum(r.duration_s for r in self.record if wanted is None or r.step in wanted)

    def to_json(self) -> dict[str, Any]:
        """The manifest's content."""
        data = asdict(self)
        data["schema"] = SCHEMA
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Case:
        """A case from its manifest (unknown keys from newer versions are ignored)."""
        if int(data.get("schema", 0)) > SCHEMA:
            raise CaseError("this case was saved by a newer AcetaDesk; update the program to open it")
        ct = data.get("ct")
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        known["ct"] = (
            CtReference(
                **{
                    **ct,
                    "shape_kji": tuple(ct["shape_kji"]),
                    "spacing": tuple(ct["spacing"]),
                    "origin": tuple(ct["origin"]),
                }
            )
            if ct
            else None
        )
        known["record"] = [StepRecord(**r) for r in data.get("record", [])]
        return cls(**known)


def _jsonable(value: Any) -> Any:
    """Plain JSON types (numpy scalars and arrays, tuples and paths converted)."""
    return json.loads(json.dumps(value, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    raise TypeError(f"cannot store {type(value).__name__} in a case")


def default_label() -> str:
    """A de-identified label: 'Case 2026-12-14 0715'."""
    return "Case " + datetime.now().strftime("%Y-%m-%d %H%M")


def case_folder_name(label: str) -> str:
    """A file-system-safe folder name for a label."""
    safe = re.sub(r"[^A-Za-z0-9._ -]+", "_", label).strip(" .") or "case"
    return safe + CASE_SUFFIX


def identity_tokens(patient: PatientInfo) -> list[str]:
    """Pieces of a patient's name and ID long enough to recognise in a path (case-insensitive)."""
    parts = re.split(r"[\^\s,]+", f"{patient.name} {patient.patient_id}")
    return [p.lower() for p in parts if len(p) >= 3]


def path_reveals_identity(path: str | os.PathLike[str] | None, patient: PatientInfo) -> bool:
    """True when a file path contains part of the patient's name or ID."""
    if not path:
        return False
    text = str(path).lower()
    return any(tok in text for tok in identity_tokens(patient))


# --- writing --------------------------------------------------------------------------------------


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _atomic_write_with(path: Path, writer) -> None:
    """Let `writer(tmp_path)` write a file, then move it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{uuid.uuid4().hex[:8]}{''.join(path.suffixes)}")
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_segmentation(path: Path, labelmap: LabelMap) -> None:
    """The mask and its undo history, bit-packed and compressed."""
    mask = np.asarray(labelmap.mask)
    arrays: dict[str, np.ndarray] = {
        "shape": np.asarray(mask.shape, dtype=np.int64),
        "mask": np.frombuffer(zlib.compress(pack_mask(mask).tobytes(), 1), np.uint8),
    }
    for n, ch in enumerate(labelmap.changes()):
        arrays[f"c{n}_box"] = np.asarray([[s.start, s.stop] for s in ch.box], dtype=np.int64)
        arrays[f"c{n}_shape"] = np.asarray(ch.shape, dtype=np.int64)
        arrays[f"c{n}_packed"] = np.frombuffer(ch.packed, np.uint8)
    arrays["descriptions"] = np.asarray(json.dumps(labelmap.history()))

    def writer(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            # numpy's stub reads **arrays as possibly holding allow_pickle (a bool); they never do
            np.savez(fh, **arrays)  # type: ignore[arg-type]  # the payloads are compressed already

    _atomic_write_with(path, writer)


@dataclass
class SavedSegmentation:
    """A mask read back, with the history that led to it (oldest first)."""

    mask: np.ndarray
    changes: list[Change]

    def labelmap(self, reference: Volume) -> LabelMap:
        """A label map on `reference` holding the mask, whose undo history replays the saved edits."""
        if tuple(reference.array.shape) != tuple(self.mask.shape):
            raise CaseError(
                f"the saved segmentation ({self.mask.shape}) does not fit the CT "
                f"({reference.array.shape}); open the case with its own CT"
            )
        base = self.mask.copy()
        for ch in reversed(self.changes):
            base[ch.box] ^= ch.xor_patch()
        lm = LabelMap(reference, base)
        for ch in self.changes:
            lm.set_region(ch.box, lm.mask[ch.box] ^ ch.xor_patch(), ch.description)
        return lm


def read_segmentation(path: Path) -> SavedSegmentation:
    """Read `segmentation.npz`."""
    try:
        with np.load(path, allow_pickle=False) as data:
            shape = tuple(int(v) for v in data["shape"])
            bits = np.unpackbits(
                np.frombuffer(zlib.decompress(data["mask"].tobytes()), np.uint8), count=int(np.prod(shape))
            )
            mask = bits.reshape(shape).astype(bool)
            descriptions = json.loads(str(data["descriptions"]))
            changes = []
            for n, desc in enumerate(descriptions):
                box = tuple(slice(int(a), int(b)) for a, b in data[f"c{n}_box"])
                shp = tuple(int(v) for v in data[f"c{n}_shape"])
                packed = data[f"c{n}_packed"].tobytes()
                flipped = int(
                    np.unpackbits(
                        np.frombuffer(zlib.decompress(packed), np.uint8), count=int(np.prod(shp))
                    ).sum()
                )
                changes.append(Change(desc, box, shp, packed, flipped))  # type: ignore[arg-type]
    except (OSError, KeyError, ValueError, zlib.error) as exc:
        raise CaseError(
            f"the segmentation in {path.parent.name} is damaged ({exc}); "
            "recover the autosave or segment again"
        ) from exc
    return SavedSegmentation(mask, changes)


def save_case(
    folder: str | os.PathLike[str],
    case: Case,
    labelmap: LabelMap | None = None,
    meshes: dict[str, Any] | None = None,
    *,
    ct_volume: Volume | None = None,
    include_patient: bool = False,
) -> Path:
    """Write the case into `folder` (created if needed); returns the folder.

    Only what is passed is (re)written: `labelmap` the segmentation, `meshes` (name -> PolyData, or
    the path of a mesh file to copy) the models; files saved before stay. Give `ct_volume` so that
    a CT whose path reveals the patient's identity is embedded de-identified instead of referenced by path.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        reveals = (
            ct_volume is not None
            and case.ct is not None
            and not include_patient
            and path_reveals_identity(case.ct.path, ct_volume.patient)
        )
        # a case whose CT was embedded before (an autosave) and is now saved elsewhere ("Save as")
        # takes its CT along
        moved = case.ct is not None and bool(case.ct.embedded)
        if (reveals or moved) and ct_volume is not None and case.ct is not None:
            if not (folder / EMBEDDED_CT).is_file():
                _write_embedded_ct(folder / EMBEDDED_CT, ct_volume)
            case.ct.embedded = EMBEDDED_CT
            case.ct.path = None
        if labelmap is not None:
            write_segmentation(folder / SEGMENTATION, labelmap)
            case.history = labelmap.history()
        for name, mesh in (meshes or {}).items():
            _save_model(folder, case, name, mesh)
        case.patient = (
            _patient_fields(ct_volume.patient)
            if include_patient and ct_volume is not None
            else (case.patient if include_patient else None)
        )
        case.modified = now_iso()
        text = json.dumps(_jsonable(case.to_json()), indent=1)
        _atomic_write_bytes(folder / MANIFEST, text.encode("utf-8"))
    except OSError as exc:
        raise CaseError(
            f"cannot save the case in {folder}: {exc.strerror or exc}; choose a folder "
            "you can write to, with free space"
        ) from exc
    return folder


def _patient_fields(p: PatientInfo) -> dict[str, str]:
    return {
        "name": p.name,
        "patient_id": p.patient_id,
        "birth_date": p.birth_date,
        "study_date": p.study_date,
    }


def _write_embedded_ct(path: Path, volume: Volume) -> None:
    import SimpleITK as sitk

    img = volume.to_sitk()  # voxels and geometry only: no patient fields

    def writer(tmp: Path) -> None:
        sitk.WriteImage(img, str(tmp), useCompression=True)

    _atomic_write_with(path, writer)


MODEL_FILES = {
    "shell": "models/shell.stl",
    "segmentation": "models/segmentation.stl",
    "surface": "models/surface.vtp",
}


def _save_model(folder: Path, case: Case, name: str, mesh: Any) -> None:
    """Write a model: a PolyData, or a mesh file written already (copied: no mesh work here)."""
    rel = MODEL_FILES.get(name, f"models/{name}.stl")
    target = folder / rel
    if isinstance(mesh, str | os.PathLike):
        source = Path(mesh)
        if source.suffix.lower() != target.suffix.lower():
            raise CaseError(f"the {name} model must be a {target.suffix} file, not {source.name}")
        _atomic_write_with(target, lambda tmp: shutil.copyfile(source, tmp))
        case.models[name] = {"file": rel, "saved": now_iso()}
        return
    from acetadesk.surface.mesh import mesh_stats, write_mesh

    _atomic_write_with(target, lambda tmp: write_mesh(mesh, tmp))
    stats = mesh_stats(mesh)
    case.models[name] = {
        "file": rel,
        "vertices": stats["vertices"],
        "faces": stats["faces"],
        "saved": now_iso(),
    }


def copy_file_into(folder: str | os.PathLike[str], source: str | os.PathLike[str], sub: str) -> str:
    """Copy a file (e.g. a G-code) into the case's `sub` folder; returns its path inside the case."""
    src = Path(source)
    rel = f"{sub}/{src.name}"
    dst = Path(folder) / rel
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.resolve() != dst.resolve():
        shutil.copy2(src, dst)
    return rel


# --- reading --------------------------------------------------------------------------------------


@dataclass
class OpenedCase:
    """A case read from disk: the manifest, and what to read lazily."""

    folder: Path
    case: Case

    @property
    def has_segmentation(self) -> bool:
        """True when a mask was saved."""
        return (self.folder / SEGMENTATION).is_file()

    def segmentation(self) -> SavedSegmentation | None:
        """The saved mask and history, or None."""
        return read_segmentation(self.folder / SEGMENTATION) if self.has_segmentation else None

    def model_path(self, name: str) -> Path | None:
        """The file of a saved model, or None."""
        info = self.case.models.get(name)
        if not info:
            return None
        path = self.folder / info["file"]
        return path if path.is_file() else None

    def read_model(self, name: str):
        """A saved model as PolyData, or None (read by the one model reader, with its rules)."""
        from acetadesk.surface.mesh_files import read_model

        path = self.model_path(name)
        return read_model(path) if path else None

    def ct_source(self) -> tuple[Path, str | None]:
        """What to open to get the case's CT: the embedded copy or the referenced path and series."""
        ct = self.case.ct
        if ct is None:
            raise CaseError("this case has no CT; load one")
        if ct.embedded and (self.folder / ct.embedded).is_file():
            return self.folder / ct.embedded, None
        if ct.path and Path(ct.path).exists():
            return Path(ct.path), ct.series_uid
        raise CaseError(
            f"the case's CT is no longer at {ct.path or 'its saved place'}; put it back, "
            "or load the CT again and re-segment"
        )

    def load_ct(self, task=None) -> Volume:
        """Load the case's CT and check it is the grid the segmentation was made on."""
        from acetadesk.imaging.load import load_ct

        path, uid = self.ct_source()
        volume = load_ct(path, uid, task)
        assert self.case.ct is not None
        if not self.case.ct.matches(volume):
            raise CaseError(
                f"the CT at {path} is not the one this case was made on (its grid "
                "differs); choose the original series"
            )
        return volume


def case_label_of(path: str | os.PathLike[str]) -> str | None:
    """The label of the case saved in `path` (for lists of recent cases); None if it is no case."""
    manifest = Path(path) / MANIFEST
    try:
        label = json.loads(manifest.read_text(encoding="utf-8")).get("label")
    except (OSError, ValueError, AttributeError):
        return None
    return str(label) if label else None


def open_case(folder: str | os.PathLike[str]) -> OpenedCase:
    """Read a case's manifest."""
    folder = Path(folder)
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise CaseError(f"{folder} is not an AcetaDesk case (no {MANIFEST}); choose a {CASE_SUFFIX} folder")
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CaseError(f"the case file {manifest} is damaged ({exc}); open its autosave") from exc
    try:
        case = Case.from_json(data)
    except (TypeError, KeyError) as exc:
        raise CaseError(f"the case file {manifest} is incomplete ({exc})") from exc
    return OpenedCase(folder, case)


# --- autosave and recovery ------------------------------------------------------------------------


def autosave_root() -> Path:
    """Where unsaved cases are autosaved."""
    path = user_data_dir() / "autosave"
    path.mkdir(parents=True, exist_ok=True)
    return path


def autosave_folder(case: Case) -> Path:
    """The autosave folder of a case that has no folder of its own yet."""
    return autosave_root() / f"{case.case_id}{CASE_SUFFIX}"


def _sessions_dir() -> Path:
    path = user_data_dir() / "sessions"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _pid_alive(pid: int) -> bool:
    try:
        import psutil

        return psutil.pid_exists(pid)
    except ImportError:  # pragma: no cover - psutil is a dependency
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return True


@dataclass
class Recovery:
    """A session that ended without closing, and the case it was working on."""

    lock: Path
    folder: Path
    label: str
    modified: str
    autosaved: bool  # True when the case lives in the autosave area (never saved by the user)


class SessionLock:
    """The lock a running session holds; it names the case folder the session autosaves into."""

    def __init__(self) -> None:
        self.path = _sessions_dir() / f"{os.getpid()}-{uuid.uuid4().hex[:6]}.lock"
        self.folder: Path | None = None

    def update(self, folder: Path | None) -> None:
        """Point the lock at the case folder now being worked on (None: no case)."""
        self.folder = Path(folder) if folder else None
        data = {"pid": os.getpid(), "started": now_iso(), "folder": str(self.folder) if folder else None}
        _atomic_write_bytes(self.path, json.dumps(data).encode("utf-8"))

    def release(self) -> None:
        """Remove the lock (a clean exit)."""
        self.path.unlink(missing_ok=True)


def recoverable_sessions() -> list[Recovery]:
    """Sessions whose process is gone while their lock stayed: their cases can be reopened."""
    out = []
    for lock in sorted(_sessions_dir().glob("*.lock")):
        try:
            data = json.loads(lock.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            lock.unlink(missing_ok=True)
            continue
        pid = int(data.get("pid", -1))
        if pid == os.getpid() or _pid_alive(pid):
            continue  # this session, or one still running
        folder = Path(data["folder"]) if data.get("folder") else None
        if folder is None or not (folder / MANIFEST).is_file():
            lock.unlink(missing_ok=True)
            continue
        try:
            case = open_case(folder).case
        except CaseError:
            lock.unlink(missing_ok=True)
            continue
        out.append(
            Recovery(
                lock, folder, case.label, case.modified, folder.parent.resolve() == autosave_root().resolve()
            )
        )
    return out


def dismiss_recovery(recovery: Recovery, delete_autosave: bool = False) -> None:
    """Forget a crashed session; optionally delete its autosaved (never user-saved) case."""
    recovery.lock.unlink(missing_ok=True)
    if delete_autosave and recovery.autosaved:
        shutil.rmtree(recovery.folder, ignore_errors=True)
