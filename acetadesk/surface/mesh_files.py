"""The one reader (and atomic writer) of model files, with one set of rules for every command.

`slice`, `estimate`, `print`, `validate` and the window all read a model through `read_model`, so a
file is accepted or refused the same way everywhere:
- the file exists, is a file, may be read (else "permission denied" naming the user);
- the format is one we read; a binary STL holds the triangles its header counts;
- no vertex is NaN or infinite, there are triangles, and the model is no larger than any printer
  (10 m: a model in micrometres or with a damaged coordinate);
- the model has printable volume: it spans at least `MIN_EXTENT_MM` in every direction and, when
  it is closed, encloses at least `MIN_VOLUME_MM3` (a single triangle, a flat sheet, a 1 micrometre
  cube are refused).
"""

from __future__ import annotations

import errno
import os
import shutil
import struct
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pyvista as pv

from acetadesk.base.errors import MeshError
from acetadesk.base.files_atomic import atomic_write_with, may_read, permission_message
from acetadesk.surface.topology import signed_volume

TRIMESH_SUFFIXES = (".3mf", ".off", ".glb", ".gltf")
READ_SUFFIXES = (".stl", ".obj", ".ply", ".vtp", ".vtk", *TRIMESH_SUFFIXES)
"""Model formats `read_model` reads (binary STL by hand, 3MF/OFF/glTF through trimesh, the rest VTK)."""

MIN_EXTENT_MM = 0.1
"""A model thinner than this in any direction has nothing a printer can lay down (a layer is 0.1 mm
or more on an Ultimaker 2+)."""

MIN_VOLUME_MM3 = 1.0
"""A closed model enclosing less than this (a cube of 1 mm) has no printable volume."""

MAX_EXTENT_MM = 10_000.0
"""No model of a bone is larger than 10 m: beyond this the units are wrong or a coordinate damaged."""

STL_HEADER_BYTES = 84
STL_TRIANGLE_BYTES = 50


@contextmanager
def quiet_vtk() -> Iterator[object]:
    """Keep VTK's error and warning text (a reader's dozens of lines on a broken file) off stderr.

    VTK's global warning display is off and its output window only collects the text (yielded);
    both are restored afterwards. pyvista's UserWarning about a failed read is suppressed too.
    """
    from vtkmodules.vtkCommonCore import vtkObject, vtkOutputWindow, vtkStringOutputWindow

    previous_window = vtkOutputWindow.GetInstance()
    previous_display = vtkObject.GetGlobalWarningDisplay()
    collector = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(collector)
    vtkObject.GlobalWarningDisplayOff()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield collector
    finally:
        vtkObject.SetGlobalWarningDisplay(previous_display)
        vtkOutputWindow.SetInstance(previous_window)


def _check_file(path: Path, what: str) -> None:
    if path.is_dir():
        raise MeshError(
            f"{path} is a folder, not a {what} file; give the file (STL, OBJ, PLY or 3MF) itself."
        )
    if not path.exists():
        raise MeshError(f"No {what} file at {path}; check the path.")
    if not may_read(path):
        raise MeshError(permission_message(path))
    if path.suffix.lower() not in READ_SUFFIXES:
        raise MeshError(
            f"{path.name}: cannot read {path.suffix or 'files without a suffix'}; use STL, OBJ, PLY or 3MF."
        )
    if path.stat().st_size == 0:
        raise MeshError(f"{path.name} is empty (0 bytes); export the {what} again.")


STL_RECORD = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])


def _read_binary_stl(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(points, triangles) of a binary STL read exactly as stored (NaN kept, for the checks to
    see); None for an ASCII STL. VTK's reader drops such files' triangles without a word."""
    with open(path, "rb") as fh:
        head = fh.read(STL_HEADER_BYTES)
        if head[:5].lower() == b"solid" and b"facet" in (head + fh.read(1024)).lower():
            return None
        fh.seek(STL_HEADER_BYTES)
        count = struct.unpack("<I", head[80:84])[0]
        records = np.fromfile(fh, dtype=STL_RECORD, count=count)
    points = records["vertices"].reshape(-1, 3).astype(np.float64)
    return points, np.arange(len(points), dtype=np.int64).reshape(-1, 3)


def _check_binary_stl(path: Path) -> None:
    """A binary STL must hold as many triangles as its header says (VTK reads past the end)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(STL_HEADER_BYTES)
        if head[:5].lower() == b"solid":
            rest = fh.read(1024)
            if b"facet" in (head + rest).lower() or size < STL_HEADER_BYTES:
                return  # ASCII STL
    if len(head) < STL_HEADER_BYTES:
        raise MeshError(
            f"{path.name} is not an STL model ({size} bytes, shorter than an STL header); "
            "export the model again."
        )
    count = struct.unpack("<I", head[80:84])[0]
    needed = STL_HEADER_BYTES + STL_TRIANGLE_BYTES * count
    if count == 0:
        raise MeshError(f"{path.name} holds no triangles (its header counts 0); export the model again.")
    have = (size - STL_HEADER_BYTES) // STL_TRIANGLE_BYTES
    if size < needed:
        raise MeshError(
            f"{path.name} is cut short: its header counts {count:,} triangles but the file holds "
            f"{have:,}; copy or export it again."
        )
    if have > count:  # whole triangles beyond the count: the count itself is damaged
        raise MeshError(
            f"{path.name} is damaged: its header counts {count:,} triangles but the file holds "
            f"{have:,}; export it again."
        )


def _read_arrays(path: Path, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(points, triangles) of a model file, or MeshError with what to do."""
    suffix = path.suffix.lower()
    try:
        if suffix in TRIMESH_SUFFIXES:
            import trimesh

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tm = trimesh.load(path, force="mesh", process=False)
            if not isinstance(tm, trimesh.Trimesh):
                raise MeshError(f"{path.name} holds no triangles; export the {what} again.")
            return np.asarray(tm.vertices, dtype=float), np.asarray(tm.faces, dtype=np.int64)
        with quiet_vtk():
            data = pv.read(str(path))
            if data is not None and not isinstance(data, pv.PolyData):
                data = data.extract_surface()
            if data is None or data.n_cells == 0:
                raise MeshError(f"{path.name} holds no triangles; export the {what} again as a surface mesh.")
            data = data.triangulate()
    except MeshError:
        raise
    except PermissionError as exc:
        raise MeshError(permission_message(path)) from exc
    except MemoryError as exc:
        raise MeshError(f"{path.name} is too large to read into memory; decimate the {what} first.") from exc
    except Exception as exc:  # VTK and trimesh raise many types for a broken file
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MeshError(
            f"{path.name} could not be read as a {what} ({text[:160]}); export it again as STL."
        ) from exc
    points = np.asarray(data.points, dtype=float)
    faces = data.faces.reshape(-1, 4)[:, 1:].astype(np.int64) if data.n_cells else np.zeros((0, 3), np.int64)
    return points, faces


def check_model_geometry(
    points: np.ndarray, faces: np.ndarray, name: str, require_volume: bool = True
) -> None:
    """Refuse a model with NaN vertices, no triangles, an absurd size or no printable volume."""
    if len(faces) == 0 or len(points) == 0:
        raise MeshError(f"{name} holds no triangles; export the model again.")
    if faces.min() < 0 or faces.max() >= len(points):
        raise MeshError(f"{name} is damaged: its triangles name vertices it does not hold; export it again.")
    mask = np.zeros(len(points), dtype=bool)
    mask[faces.ravel()] = True
    used = points[mask]
    bad = ~np.isfinite(used).all(axis=1)
    if bad.any():
        raise MeshError(
            f"{name} has {int(bad.sum()):,} vertices that are not numbers (NaN or infinite); the file is "
            "damaged: export the model again."
        )
    extent = used.max(axis=0) - used.min(axis=0)
    if extent.max() > MAX_EXTENT_MM:
        raise MeshError(
            f"{name} is {extent.max() / 1000:,.0f} m across: not a model in millimetres (wrong units, or a "
            "damaged coordinate); export it again in mm."
        )
    thickness = _thinnest_extent(used) if extent.min() >= MIN_EXTENT_MM else float(extent.min())
    if thickness < MIN_EXTENT_MM:
        raise MeshError(
            f"{name} has no printable volume: it is {thickness * 1000:.3g} micrometres thin "
            f"(size {' x '.join(f'{e:.3g}' for e in extent)} mm); export the solid model, in mm."
        )
    if require_volume and _is_closed(faces):
        volume = abs(signed_volume(points, faces))
        if volume < MIN_VOLUME_MM3:
            raise MeshError(
                f"{name} has no printable volume ({volume:.3g} mm3 enclosed, size "
                f"{' x '.join(f'{e:.3g}' for e in extent)} mm); export the solid model, in mm."
            )


def _thinnest_extent(points: np.ndarray) -> float:
    """The model's extent along its thinnest principal axis (a tilted flat sheet: 0), mm."""
    sample = points[:: max(1, len(points) // 200_000)]  # the axes of a large model from a subset
    centred = sample - sample.mean(axis=0)
    if len(centred) < 3:
        return 0.0
    _, vectors = np.linalg.eigh(centred.T @ centred)
    along = points @ vectors[:, 0]  # the axis of least spread
    return float(along.max() - along.min())


def _is_closed(faces: np.ndarray) -> bool:
    """Every edge shared by exactly two triangles (a closed surface encloses a volume)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e[:, 0] * (int(e.max()) + 1) + e[:, 1], return_counts=True)
    return bool(np.all(counts == 2))


def read_model_arrays(
    path: str | os.PathLike[str], what: str = "model", require_volume: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3) mm, triangles (F, 3)) of a model file that passed every rule of this module.

    Duplicate vertices (every STL has them) are merged, so that closedness can be judged.
    """
    path = Path(path).expanduser()
    _check_file(path, what)
    arrays = None
    if path.suffix.lower() == ".stl":
        _check_binary_stl(path)
        arrays = _read_binary_stl(path)
    points, faces = arrays if arrays is not None else _read_arrays(path, what)
    if len(faces) and np.isfinite(points).all():
        points, faces = _merge_duplicates(points, faces)
    check_model_geometry(points, faces, path.name, require_volume)
    return points, faces


def _merge_duplicates(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge exactly equal vertices (an STL repeats each one for every triangle)."""
    points = np.asarray(points, dtype=np.float64) + 0.0  # -0.0 and 0.0 as one
    # Rank each coordinate (three 1-D sorts), then one 1-D sort of the combined ranks: several
    # times faster than np.unique(axis=0) or a lexsort on the floats.
    ranks, sizes = [], []
    for axis in range(3):
        values, rank = np.unique(points[:, axis], return_inverse=True)
        ranks.append(rank.reshape(-1).astype(np.int64))
        sizes.append(len(values))
    if float(sizes[0]) * sizes[1] * sizes[2] < 2**62:
        key = (ranks[0] * sizes[1] + ranks[1]) * sizes[2] + ranks[2]
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    else:  # too many distinct values to combine in 64 bits
        _, first, inverse = np.unique(np.stack(ranks, axis=1), axis=0, return_index=True, return_inverse=True)
    unique = points[first]
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    return unique, faces[keep]


def read_model(path: str | os.PathLike[str], what: str = "model", require_volume: bool = True) -> pv.PolyData:
    """A model file as a triangle `pyvista.PolyData` in mm, or MeshError in one sentence."""
    from acetadesk.surface.mesh import make_mesh

    return make_mesh(*read_model_arrays(path, what, require_volume))


def read_model_trimesh(path: str | os.PathLike[str], what: str = "model", require_volume: bool = True):
    """A model file as a `trimesh.Trimesh` (for the slicer and placement), same rules as `read_model`."""
    import trimesh

    points, faces = read_model_arrays(path, what, require_volume)
    return trimesh.Trimesh(points, faces, process=False)


def write_model(mesh: pv.PolyData, path: str | os.PathLike[str]) -> Path:
    """Write a mesh atomically (temporary name beside it, fsync, rename); the format from the suffix.

    A file already at `path` is replaced only by a complete new one.
    """
    from acetadesk.surface.mesh import MESH_SUFFIXES, write_mesh

    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"cannot write {path.name}: use one of {', '.join(MESH_SUFFIXES)}")

    expected = STL_HEADER_BYTES + STL_TRIANGLE_BYTES * mesh.n_cells  # binary STL; others similar

    def disk_full() -> OSError:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def writer(tmp: Path) -> None:
        try:
            with quiet_vtk():
                write_mesh(mesh, tmp)
        except OSError as exc:
            if exc.errno is not None:
                raise
            if shutil.disk_usage(tmp.parent).free < expected:  # pyvista's 'VTK writer failed'
                raise disk_full() from exc
            raise
        except Exception as exc:  # VTK's writers say a full disk only as 'writer failed'
            if shutil.disk_usage(tmp.parent).free < expected:
                raise disk_full() from exc
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise MeshError(f"Cannot write {path}: {text[:160]}") from exc
        size = tmp.stat().st_size
        if size == 0 or (tmp.suffix.lower() == ".stl" and mesh.is_all_triangles and size < expected):
            raise disk_full()  # a writer that stopped short without a word

    return atomic_write_with(path, writer)
