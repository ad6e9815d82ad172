"""Print time, filament and cost of a model, from a real slice; and the reduction between two models.

The figures are CuraEngine's own (its verbose log after slicing, or the last ``;TIME_ELAPSED:``),
never the placeholder header it writes first. Grams come from the filament length, the filament's
cross-section and density; cost from a price per kilogram the user can set.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.printing.slicing.estimate_copy import EstimateCopy, copy_budget, copy_note, estimate_copy
from acetadesk.printing.slicing.profiles import PrinterProfile, get_profile, load_preferences
from acetadesk.printing.slicing.slicer import (
    KnownPoses,
    SliceResult,
    load_mesh,
    model_warnings,
    slice_model,
    work_prefix,
)


@dataclass
class Estimate:
    """What printing one model takes."""

    model: str
    print_time_s: float
    filament_mm: float
    filament_g: float
    cost: float
    currency: str
    price_per_kg: float
    profile: str
    orientation: str
    size_mm: tuple[float, float, float]
    layer_count: int | None = None
    support_filament_mm: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    orientation_candidates: list[dict[str, Any]] = field(default_factory=list)
    triangles: int | None = None
    """Triangles sliced: the model's, or its copy's (`sliced_copy`)."""
    warnings: list[str] = field(default_factory=list)  # what is wrong with the model (open edges...)
    sliced_copy: dict[str, Any] | None = None
    """A big model is estimated on a decimated copy (`estimate_copy`): the model's and the copy's
    triangles and the copy's measured deviation in mm; None when the model itself was sliced."""

    def to_json(self) -> dict[str, Any]:
        """Plain data (the CLI's ``--json`` objects)."""
        out = asdict(self)
        out["size_mm"] = [round(v, 2) for v in self.size_mm]
        out["print_time_s"] = round(self.print_time_s, 1)
        out["filament_mm"] = round(self.filament_mm, 1)
        out["filament_g"] = round(self.filament_g, 2)
        out["cost"] = round(self.cost, 2)
        return out

    @property
    def copy_note(self) -> str:
        """``estimated on a 140 k-triangle copy ...`` ("" when the model itself was sliced)."""
        return copy_note(self.sliced_copy)


def filament_grams(filament_mm: float, diameter_mm: float, density_g_cm3: float) -> float:
    """Mass of a length of filament."""
    volume_mm3 = filament_mm * math.pi * (diameter_mm / 2) ** 2
    return volume_mm3 * density_g_cm3 / 1000.0


def estimate_from_slice(
    result: SliceResult, profile: PrinterProfile, price_per_kg: float | None = None
) -> Estimate:
    """An estimate from a slice's figures and the profile's filament."""
    material = profile.material
    price = price_per_kg if price_per_kg is not None else material.price_per_kg
    grams = filament_grams(result.filament_mm, material.diameter_mm, material.density_g_cm3)
    return Estimate(
        model=result.model,
        print_time_s=result.print_time_s,
        filament_mm=result.filament_mm,
        filament_g=grams,
        cost=grams / 1000.0 * price,
        currency=material.currency,
        price_per_kg=price,
        profile=profile.name,
        orientation=result.orientation,
        size_mm=result.size_mm,
        layer_count=result.layer_count,
        support_filament_mm=result.support_filament_mm,
        settings=result.settings,
        orientation_candidates=result.orientation_candidates,
        triangles=result.triangles,
        warnings=list(result.warnings),
    )


ESTIMATE_CACHE_VERSION = 2
"""Bumped when the slicing or the figures change, so that older cached estimates are not used."""


def model_digest(model: Any) -> str:
    """SHA-256 of a model's geometry: the file's bytes, or a mesh's (trimesh, pyvista) points and faces."""
    h = hashlib.sha256()
    if isinstance(model, (str, Path)):
        with open(model, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    points = model.vertices if hasattr(model, "vertices") else model.points  # trimesh or pyvista
    h.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(model.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


CACHE_FOLDER_ENV = "ACETADESK_ESTIMATE_CACHE"
"""Environment variable naming another folder for the estimate cache (benchmarks, tests)."""


class EstimateCache:
    """Estimates kept on disk by model geometry and slicing settings: re-estimating costs nothing."""

    def __init__(self, folder: Path | None = None) -> None:
        if folder is None and os.environ.get(CACHE_FOLDER_ENV):
            folder = Path(os.environ[CACHE_FOLDER_ENV])
        if folder is None:
            from acetadesk.base.paths import user_data_dir

            folder = user_data_dir() / "estimates"
        self.folder = Path(folder)

    def key(self, digest: str, profile: PrinterProfile, **settings: Any) -> str:
        """The cache key of a model digest under a profile and the other settings of the slice."""
        from acetadesk import __version__

        data = {
            "version": ESTIMATE_CACHE_VERSION,
            "acetadesk": __version__,
            "model": digest,
            "profile": profile.name,
            "profile_settings": profile.settings,
            **settings,
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()

    def get(self, key: str) -> Estimate | None:
        """The cached estimate, or None (absent or unreadable)."""
        path = self.folder / f"{key}.json"
        try:
            data = json.loads(path.read_text())
            data["size_mm"] = tuple(data["size_mm"])
            return Estimate(**data)
        except (OSError, ValueError, TypeError, KeyError):
            return None

    def put(self, key: str, estimate: Estimate) -> None:
        """Keep an estimate (written atomically; a folder that cannot be written is skipped)."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            tmp = self.folder / f".{key}.tmp"
            tmp.write_text(json.dumps(asdict(estimate), default=str))
            os.replace(tmp, self.folder / f"{key}.json")
        except OSError:
            pass


def estimate_model(
    model: Any,
    profile: PrinterProfile | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    price_per_kg: float | None = None,
    orientation: Any = "auto",
    task: Task | None = None,
    keep_gcode: Path | None = None,
    threads: int | None = None,
    top_k: int = 2,
    model_name: str | None = None,
    cache: EstimateCache | None = None,
    copy: bool | EstimateCopy = True,
    known: Sequence[Mapping[str, Any]] | None = None,
) -> Estimate:
    """Slice ``model`` (a file or mesh) and return its estimate; the G-code is kept only if asked.

    With ``copy``, a model of more than `estimate_copy.COPY_ABOVE_FACES` triangles is estimated on
    a decimated copy (`estimate_copy`, or the `EstimateCopy` of ``model`` given as ``copy``; the
    estimate's ``sliced_copy`` says so); its G-code is then never kept, so that nothing can print a
    copy. With a `cache` and a named orientation ("auto", "paper"...), an estimate of the same
    geometry under the same settings is taken from it without slicing (then no G-code is written).
    ``known``: earlier estimates (`Estimate.to_json`) of this model under these settings; their
    chosen poses are not sliced again ("auto" only).
    """
    profile = profile or get_profile()
    if price_per_kg is None:
        price_per_kg = load_preferences().price_per_kg
    key = None
    if cache is not None and isinstance(orientation, str):
        key = cache.key(
            model_digest(model),
            profile,
            overrides=dict(overrides or {}),
            orientation=orientation,
            top_k=top_k,
            price_per_kg=price_per_kg,
            model_name=model_name,
            copy=list(copy_budget()) if copy is not False else None,
        )
        hit = cache.get(key)
        if hit is not None:
            if task is not None:
                task.report("cached estimate", 1.0)
            return hit
    estimate = _slice_and_estimate(
        model,
        profile,
        overrides,
        price_per_kg,
        orientation,
        task,
        keep_gcode,
        threads,
        top_k,
        model_name,
        copy,
        _known_poses(known, profile),
    )
    if cache is not None and key is not None:
        cache.put(key, estimate)
    return estimate


def _known_poses(known: Sequence[Mapping[str, Any]] | None, profile: PrinterProfile) -> KnownPoses:
    """Each earlier estimate's chosen pose and its figures, as `slicer.choose_orientation` takes them."""
    out = []
    diameter = profile.material.diameter_mm
    for est in known or ():
        chosen = [c for c in est.get("orientation_candidates") or [] if c.get("chosen")]
        if not chosen or est.get("triangles") is None:
            continue
        result = SliceResult(
            model=str(est["model"]),
            gcode_path=None,
            print_time_s=float(est["print_time_s"]),
            filament_mm=float(est["filament_mm"]),
            filament_mm3=float(est["filament_mm"]) * math.pi * (diameter / 2) ** 2,
            layer_count=est.get("layer_count"),
            flavor=str((est.get("settings") or {}).get("machine_gcode_flavor", "")),
            orientation=str(est.get("orientation", "")),
            size_mm=tuple(float(v) for v in est["size_mm"]),  # type: ignore[arg-type]
            engine_seconds=0.0,
            engine_version="",
            support_filament_mm=est.get("support_filament_mm"),
            triangles=int(est["triangles"]),
        )
        out.append((np.asarray(chosen[0]["rotation"], dtype=float), result))
    return out


def _slice_and_estimate(
    model: Any,
    profile: PrinterProfile,
    overrides: Mapping[str, Any] | None,
    price_per_kg: float | None,
    orientation: Any,
    task: Task | None,
    keep_gcode: Path | None,
    threads: int | None,
    top_k: int,
    model_name: str | None,
    copy: bool | EstimateCopy,
    known: KnownPoses,
) -> Estimate:
    name = model_name or (Path(model).name if isinstance(model, str | os.PathLike) else "model")
    sliced: Any = model
    record = None
    warnings = None
    if copy is not False:
        mesh = load_mesh(model)
        if isinstance(copy, EstimateCopy):
            chosen = copy
        else:
            if task is not None and len(mesh.faces) > copy_budget()[0]:
                task.report("a lighter copy to estimate on", 0.0)
            chosen = estimate_copy(mesh)
        if chosen.is_copy:
            warnings = model_warnings(mesh)  # the model's own, not the copy's
            sliced, record, keep_gcode = chosen.mesh, chosen.record(), None
        else:
            sliced = mesh
    with tempfile.TemporaryDirectory(prefix=work_prefix("estimate")) as tmp:
        out = keep_gcode or Path(tmp) / "estimate.gcode"
        result = slice_model(
            sliced,
            out,
            profile,
            overrides,
            orientation=orientation,
            task=task,
            threads=threads,
            top_k=top_k,
            model_name=name,
            known=known if orientation == "auto" else None,
        )
        if warnings is not None:
            result.warnings = warnings
        estimate = estimate_from_slice(result, profile, price_per_kg)
        estimate.sliced_copy = record
        return estimate


def reduction_percent(reference_s: float, other_s: float) -> float:
    """How much less time (in %) ``other`` takes than ``reference`` (negative when it takes more)."""
    if reference_s <= 0:
        raise ValueError("the reference time must be positive")
    return (1.0 - other_s / reference_s) * 100.0


def format_duration(seconds: float) -> str:
    """``8:40 h`` style (hours:minutes)."""
    minutes = round(seconds / 60.0)
    return f"{minutes // 60}:{minutes % 60:02d} h"
