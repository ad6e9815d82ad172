"""Saving a case into its folder and reading it back (models, embedded CT, files copied in)."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acetadesk.base.errors import CaseError, ExportError
from acetadesk.base.files_atomic import atomic_write, atomic_write_with
from acetadesk.case.identity import path_reveals_identity, patient_fields
from acetadesk.case.manifest import (
    CASE_SUFFIX,
    EMBEDDED_CT,
    FRAGMENTS,
    MANIFEST,
    REDUCTION,
    SEGMENTATION,
    Case,
    jsonable,
    now_iso,
)
from acetadesk.case.segmentation_file import SavedSegmentation, read_segmentation, write_segmentation
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import LabelMap


def save_case(
    folder: str | os.PathLike[str],
    case: Case,
    labelmap: LabelMap | None = None,
    meshes: dict[str, Any] | None = None,
    *,
    ct_volume: Volume | None = None,
    include_patient: bool = False,
    fragments: Any = None,
    fragments_stale: bool = False,
    reduction: tuple[dict, Callable[[Path], object] | None] | None = None,
) -> Path:
    """Write the case into `folder` (created if needed); returns the folder.

    Only what is passed is (re)written: `labelmap` the segmentation, `meshes` (name -> PolyData, or
    the path of a mesh file to copy) the models; files saved before stay. Give `ct_volume` so that
    a CT whose path reveals the patient's identity is embedded de-identified instead of referenced by path.
    `reduction`: the Reduce step's manifest part and the writer of its file (it writes atomically;
    None: the file saved before stands).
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
        if fragments is not None and ct_volume is not None:
            _save_fragments(folder, case, fragments, ct_volume, fragments_stale)
        if reduction is not None:
            data, writer = reduction
            if writer is not None or not (folder / REDUCTION).is_file():
                if writer is None:
                    raise CaseError("the reduction's file is missing from the case; reduce again")
                writer(folder / REDUCTION)
            case.reduction = {**data, "file": REDUCTION}
        case.patient = (
            patient_fields(ct_volume.patient)
            if include_patient and ct_volume is not None
            else (case.patient if include_patient else None)
        )
        case.modified = now_iso()
        text = json.dumps(jsonable(case.to_json()), indent=1)
        atomic_write(folder / MANIFEST, text)
    except ExportError as exc:  # files_atomic's sentence already says what to do
        raise CaseError(f"The case was not saved: {exc}") from exc
    except OSError as exc:
        raise CaseError(
            f"cannot save the case in {folder}: {exc.strerror or exc}; choose a folder "
            "you can write to, with free space"
        ) from exc
    return folder


def _save_fragments(folder: Path, case: Case, fragments: Any, ct: Volume, stale: bool) -> None:
    """The fragment labels beside the segmentation, their table in the manifest ('cleared': none)."""
    from acetadesk.segmentation.fragment_files import write_fragments

    if fragments == "cleared":
        (folder / FRAGMENTS).unlink(missing_ok=True)
        case.fragments = {}
        return
    write_fragments(fragments, ct, folder / FRAGMENTS, table=False)
    case.fragments = {**fragments.report(), "file": FRAGMENTS, "stale": bool(stale)}


def _write_embedded_ct(path: Path, volume: Volume) -> None:
    import SimpleITK as sitk

    img = volume.to_sitk()  # voxels and geometry only: no patient fields

    def writer(tmp: Path) -> None:
        sitk.WriteImage(img, str(tmp), useCompression=True)

    _write_in_case(path, writer)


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
        _write_in_case(target, lambda tmp: shutil.copyfile(source, tmp))
        case.models[name] = {"file": rel, "saved": now_iso()}
        return
    from acetadesk.surface.mesh import mesh_stats, write_mesh

    _write_in_case(target, lambda tmp: write_mesh(mesh, tmp))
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

    def fragments(self, ct: Volume):
        """The saved fragments (a `FragmentSet` with its table) for this CT, or None."""
        from acetadesk.imaging.files import read_volume_file
        from acetadesk.segmentation.fragment_files import fragments_from_labels

        path = self.folder / FRAGMENTS
        if not self.case.fragments or not path.is_file():
            return None
        labels = read_volume_file(path).array
        if labels.shape != ct.array.shape:
            raise CaseError("the saved fragments do not lie on this CT's grid; split the bone again")
        return fragments_from_labels(labels, ct.voxel_volume_mm3, self.case.fragments)

    def reduction_path(self) -> Path | None:
        """The saved reduction's file (with `case.reduction`), or None."""
        path = self.folder / REDUCTION
        return path if self.case.reduction and path.is_file() else None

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


def _write_in_case(path: Path, writer: Callable[[Path], object]) -> None:
    """Write one file of the case through `files_atomic` (its folder made first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_with(path, writer)
