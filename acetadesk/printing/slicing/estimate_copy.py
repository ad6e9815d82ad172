"""The mesh an estimate slices: a big model's quadric-decimated copy, with how far it lies from the model.

CuraEngine's time on a 1.36 M-triangle shell is a third more than on a 140 k-triangle copy of it
while the print time it computes changes by 0.2% (measured on 001_RI's shell: 62.6 s against 41.5 s
of wall time, 27969 s against 28022 s of print). An estimate slices such a copy; the slice that is
printed always slices the model itself (`slicer.slice_model` is never given a copy by the app).
The copy's deviation is measured on points sampled on the model's surface (their distance to the
copy), so the estimate can say how close the sliced surface was.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import trimesh

COPY_ABOVE_FACES = 200_000
"""Models with more triangles than this are estimated on a decimated copy."""

COPY_FACES = 140_000
"""Triangles of the copy (10% of a real hemipelvis shell: print time within 0.2%, 0.03 mm p99)."""

DEVIATION_SAMPLES = 20_000
"""Points sampled on the model to measure the copy's deviation (about 0.6 s on a 1.36 M shell)."""

_SEED = 20200101


@dataclass
class EstimateCopy:
    """The mesh to slice for an estimate and what it is (the model itself, or a copy and how close)."""

    mesh: trimesh.Trimesh
    model_triangles: int
    deviation_mean_mm: float | None = None
    deviation_p99_mm: float | None = None
    deviation_max_mm: float | None = None
    seconds: float = 0.0

    @property
    def is_copy(self) -> bool:
        """Whether the mesh is a decimated copy rather than the model."""
        return self.deviation_max_mm is not None

    @property
    def triangles(self) -> int:
        """Triangles of the mesh sliced."""
        return len(self.mesh.faces)

    def record(self) -> dict[str, float | int] | None:
        """What the estimate keeps about the copy (None when the model itself is sliced)."""
        if not self.is_copy:
            return None
        return {
            "model_triangles": self.model_triangles,
            "triangles": self.triangles,
            "deviation_mean_mm": round(float(self.deviation_mean_mm or 0.0), 4),
            "deviation_p99_mm": round(float(self.deviation_p99_mm or 0.0), 4),
            "deviation_max_mm": round(float(self.deviation_max_mm or 0.0), 4),
        }


def copy_note(record: dict | None) -> str:
    """``estimated on a 140 k-triangle copy (of 1,361 k), 99% within 0.03 mm, all within 0.23 mm``."""
    if not record:
        return ""
    return (
        f"estimated on a {record['triangles'] / 1000:.0f} k-triangle copy "
        f"(of {record['model_triangles'] / 1000:,.0f} k), 99% within {record['deviation_p99_mm']:.2f} mm, "
        f"all within {record['deviation_max_mm']:.2f} mm"
    )


def decimated(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """A quadric edge-collapse copy of ``mesh`` with about ``faces`` triangles (fast-simplification).

    The vertices must be shared between faces (the model reader merges an STL's duplicates): on a
    triangle soup no edge could collapse.
    """
    import fast_simplification

    points, kept = fast_simplification.simplify(
        np.asarray(mesh.vertices, dtype=np.float32),
        np.asarray(mesh.faces),
        target_reduction=1.0 - faces / len(mesh.faces),
    )
    return trimesh.Trimesh(np.asarray(points, dtype=float), np.asarray(kept, dtype=np.int64), process=False)


def deviation_mm(
    model: trimesh.Trimesh, copy: trimesh.Trimesh, samples: int = DEVIATION_SAMPLES
) -> tuple[float, float, float]:
    """Mean, 99th percentile and largest distance (mm) from points sampled on ``model`` to ``copy``."""
    import igl

    points, _ = trimesh.sample.sample_surface(model, samples, seed=_SEED)
    sq, _, _ = igl.point_mesh_squared_distance(
        np.asarray(points, dtype=float),
        np.asarray(copy.vertices, dtype=float),
        np.asarray(copy.faces, dtype=np.int64),
    )
    d = np.sqrt(np.asarray(sq, dtype=float))
    return float(d.mean()), float(np.percentile(d, 99)), float(d.max())


def copy_budget() -> tuple[int, int]:
    """(`COPY_ABOVE_FACES`, `COPY_FACES`) as they are now: part of an estimate's cache key."""
    return COPY_ABOVE_FACES, COPY_FACES


def estimate_copy(
    mesh: trimesh.Trimesh, above_faces: int | None = None, faces: int | None = None
) -> EstimateCopy:
    """The mesh to slice for an estimate: ``mesh`` itself up to ``above_faces`` triangles, else a
    decimated copy of about ``faces`` triangles with its measured deviation (defaults: the budget)."""
    default_above, default_faces = copy_budget()
    above_faces = default_above if above_faces is None else above_faces
    faces = default_faces if faces is None else faces
    n = len(mesh.faces)
    if n <= above_faces:
        return EstimateCopy(mesh, n)
    start = time.perf_counter()
    copy = decimated(mesh, faces)
    mean, p99, worst = deviation_mm(mesh, copy)
    return EstimateCopy(copy, n, mean, p99, worst, time.perf_counter() - start)
