"""A reduction on disk (the case's `reduction.npz`): every fragment's motion and working surface,
the template, and the other hemipelvis's mask, so that a reopened case shows its Reduce step as it
was left (table, before/after, nudges) and can make its models without reducing again.

One compressed .npz written through `base/files_atomic` (temporary name, fsync, rename); the JSON
part (side, nudges, the template's source) lives in the case manifest. No patient data.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import ReductionError
from acetadesk.base.files_atomic import atomic_write_with
from acetadesk.reduction.reduce import FragmentMotion, Reduction

VERSION = 1
_ARRAYS = ("matrix", "bone_mm", "surface_points", "surface_faces", "surface_fit")
_NUMBERS = ("voxels", "volume_cm3", "residual_before_mm", "residual_mm", "inlier_fraction", "penetration_mm")


def reduction_arrays(reduction: Reduction, other: np.ndarray | None = None) -> dict[str, Any]:
    """The reduction (and the other side's mask, bit-packed) as named arrays."""
    meta = {
        "version": VERSION,
        "labels": [f.label for f in reduction.fragments],
        "fragments": [{k: getattr(f, k) for k in (*_NUMBERS, "start")} for f in reduction.fragments],
        "timings_s": reduction.timings_s,
        "plane": reduction.plane,
        "other_shape": list(other.shape) if other is not None else None,
    }
    out: dict[str, Any] = {
        "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        "template_points": np.asarray(reduction.template_points, dtype=np.float64),
        "template_faces": np.asarray(reduction.template_faces, dtype=np.int64),
        "template_matrix": np.asarray(reduction.template_matrix, dtype=np.float64),
    }
    for f in reduction.fragments:
        for name in _ARRAYS:
            out[f"f{f.label}_{name}"] = np.asarray(getattr(f, name))
    if other is not None:
        out["other_packed"] = np.packbits(np.asarray(other, dtype=bool).ravel())
    return out


def reduction_from_arrays(arrays) -> tuple[Reduction, np.ndarray | None]:
    """The reduction (and the other side's mask, or None) back from `reduction_arrays`."""
    try:
        meta = json.loads(bytes(np.asarray(arrays["meta"], dtype=np.uint8)).decode())
        if int(meta.get("version", 0)) > VERSION:
            raise ReductionError("the saved reduction is from a newer AcetaDesk; reduce again")
        frags = []
        for label, numbers in zip(meta["labels"], meta["fragments"], strict=True):
            a: dict[str, Any] = {name: np.asarray(arrays[f"f{label}_{name}"]) for name in _ARRAYS}
            a["surface_fit"] = a["surface_fit"].astype(bool)
            frags.append(FragmentMotion(label=int(label), **a, **numbers))
        red = Reduction(
            frags,
            np.asarray(arrays["template_points"]),
            np.asarray(arrays["template_faces"]),
            np.asarray(arrays["template_matrix"]),
            dict(meta.get("timings_s") or {}),
            meta.get("plane"),
        )
        other = None
        if meta.get("other_shape") is not None and "other_packed" in arrays:
            shape = tuple(int(n) for n in meta["other_shape"])
            n = int(np.prod(shape))
            other = np.unpackbits(np.asarray(arrays["other_packed"]))[:n].reshape(shape).astype(bool)
    except (KeyError, ValueError, TypeError) as exc:
        raise ReductionError(f"the saved reduction is damaged ({exc}); reduce again") from exc
    return red, other


def write_reduction(path: str | Path, reduction: Reduction, other: np.ndarray | None = None) -> Path:
    """Write the reduction (and the other side's mask) atomically as one compressed .npz."""
    buf = io.BytesIO()
    arrays: Any = reduction_arrays(reduction, other)
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    atomic_write_with(Path(path), lambda tmp: Path(tmp).write_bytes(data))
    return Path(path)


def read_reduction(path: str | Path) -> tuple[Reduction, np.ndarray | None]:
    """A reduction written by `write_reduction`."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            return reduction_from_arrays({k: z[k] for k in z.files})
    except OSError as exc:
        name = Path(path).name
        raise ReductionError(f"cannot read the saved reduction {name} ({exc}); reduce again") from exc
