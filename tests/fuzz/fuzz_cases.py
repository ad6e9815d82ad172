"""Seeded mutations of real input files, and a worker that opens each one the way the program does.

The seeds are the shared test data (`../shared/data`: a Philips CT series, a JPEG 2000 series, a
NIfTI CT) where present, and the project's own synthetic volume otherwise; the STL is the surface
of that volume's bone. Each case is one mutated copy: cut short, bits flipped, or one header field
set to 0, a negative or a huge value. The worker (a separate process, so that a hang or a memory
blow-up can be ended from outside) reads the case with the program's own readers and answers:
- "ok": it read, and what it read is sound (finite positive spacing, voxels as declared; a model
  with finite vertices and valid triangles);
- "refused": an AcetaDeskError of one line (what the user sees);
- "crash": any other exception, with its traceback (what the test must never see).
"""

from __future__ import annotations

import os
import random
import shutil
import struct
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DICOM_SLICES = 5
"""Slices of each seed series kept for fuzzing (a volume needs 3; fewer keeps each case fast)."""


@dataclass(frozen=True)
class Case:
    """One mutated input: what it is, where it lies, how it was made."""

    kind: str  # "dicom", "nifti" or "stl"
    path: str  # the folder (dicom) or file
    mutation: str
    must_refuse: bool = False  # a mutation no reader may accept (e.g. a spacing of 0)


# --- seeds ----------------------------------------------------------------------------------------


def seed_inputs(shared: Path | None, work: Path) -> dict[str, list[Path]]:
    """Seed files by kind: DICOM folders, NIfTI files, STL files (shared data, else synthetic)."""
    work.mkdir(parents=True, exist_ok=True)
    seeds: dict[str, list[Path]] = {"dicom": [], "nifti": [], "stl": []}
    if shared is not None and shared.is_dir():
        for i, folder in enumerate(
            (shared / "dicom-quirks/philips-exam/S2010", shared / "totalseg-example/example_ct_dicom")
        ):
            files = sorted(p for p in folder.glob("*") if p.is_file() and p.name != "DIRFILE")
            if len(files) >= DICOM_SLICES:
                dst = work / f"dicom{i}"
                dst.mkdir(exist_ok=True)
                middle = len(files) // 2
                for f in files[middle : middle + DICOM_SLICES]:
                    shutil.copy(f, dst / f.name)
                seeds["dicom"].append(dst)
        nifti = shared / "totalseg-example/example_ct.nii.gz"
        if nifti.is_file():
            seeds["nifti"].append(_crop_nifti(nifti, work))
    if not seeds["dicom"] or not seeds["nifti"]:
        volume = _synthetic_volume()
        if not seeds["dicom"]:
            from acetadesk.imaging.dicom_write import write_dicom_series

            write_dicom_series(volume, work / "dicom-synthetic")
            seeds["dicom"].append(work / "dicom-synthetic")
        if not seeds["nifti"]:
            from acetadesk.imaging.files import write_volume_file

            seeds["nifti"].append(write_volume_file(volume, work / "synthetic.nii"))
    seeds["nifti"].append(_gzipped(seeds["nifti"][0], work))
    seeds["stl"].append(_bone_stl(seeds["nifti"][0], work))
    return seeds


def _synthetic_volume():
    from acetadesk.imaging.volume import Volume

    k, j, i = np.indices((24, 48, 48))
    r = np.sqrt((i - 24.0) ** 2 + (j - 24.0) ** 2 + ((k - 12.0) * 2) ** 2)
    array = np.where((r < 18) & (r > 10), 900, -50).astype(np.int16)
    return Volume(array, (0.8, 0.8, 1.6), (-20.0, 10.0, 100.0))


def _crop_nifti(path: Path, work: Path) -> Path:
    """A 64 x 64 x 40 crop around the middle of the shared CT, as an uncompressed NIfTI."""
    import SimpleITK as sitk

    img = sitk.ReadImage(str(path))
    size = img.GetSize()
    start = [max(0, (s - c) // 2) for s, c in zip(size, (64, 64, 40), strict=True)]
    crop = sitk.RegionOfInterest(img, [min(c, s) for s, c in zip(size, (64, 64, 40), strict=True)], start)
    out = work / "ct-crop.nii"
    sitk.WriteImage(sitk.Cast(crop, sitk.sitkInt16), str(out))
    return out


def _gzipped(path: Path, work: Path) -> Path:
    import gzip

    out = work / (path.stem + "-gz.nii.gz")
    out.write_bytes(gzip.compress(path.read_bytes(), 6))
    return out


def _bone_stl(nifti: Path, work: Path) -> Path:
    """The surface of the bone (above 200 HU) of the seed volume, a real-looking closed model."""
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.surface.mesh import extract_surface, write_mesh

    volume = read_volume_file(nifti, hu=True)
    mask = volume.array > 200
    if mask.sum() < 50:  # a crop without bone: a ball
        k, j, i = np.indices(mask.shape)
        c = np.array(mask.shape) / 2
        mask = (k - c[0]) ** 2 + (j - c[1]) ** 2 + (i - c[2]) ** 2 < (min(mask.shape) / 3) ** 2
    mesh = extract_surface(mask, volume)
    if mesh.n_cells > 20000:
        mesh = mesh.decimate(1 - 20000 / mesh.n_cells)
    return write_mesh(mesh, work / "bone.stl")


# --- mutations ------------------------------------------------------------------------------------

NIFTI_FIELDS = {  # name: (offset, struct format) in a NIfTI-1 header
    "dim0": (40, "<h"),
    "dim1": (42, "<h"),
    "dim2": (44, "<h"),
    "dim3": (46, "<h"),
    "datatype": (70, "<h"),
    "bitpix": (72, "<h"),
    "pixdim1": (80, "<f"),
    "pixdim2": (84, "<f"),
    "pixdim3": (88, "<f"),
    "vox_offset": (108, "<f"),
    "scl_slope": (112, "<f"),
    "qform_code": (252, "<h"),
    "sform_code": (254, "<h"),
    "srow_x0": (280, "<f"),
    "srow_z2": (320, "<f"),
}
DICOM_FIELDS = (
    "Rows",
    "Columns",
    "BitsAllocated",
    "BitsStored",
    "PixelRepresentation",
    "SamplesPerPixel",
    "NumberOfFrames",
    "PixelSpacing",
    "SliceThickness",
    "ImagePositionPatient",
    "ImageOrientationPatient",
    "RescaleSlope",
    "RescaleIntercept",
)
EXTREMES = {"zero": 0, "negative": -1, "huge": 2**31 - 1}


def _flip_bits(data: bytearray, rng: random.Random, lo: int, hi: int) -> str:
    hi = max(lo + 1, min(hi, len(data)))
    n = rng.randint(1, 24)
    for _ in range(n):
        at = rng.randrange(lo, hi)
        data[at] ^= 1 << rng.randrange(8)
    return f"{n} bits flipped in bytes {lo}..{hi}"


def _mutate_bytes(data: bytes, rng: random.Random, header_bytes: int) -> tuple[bytes, str]:
    buf = bytearray(data)
    choice = rng.random()
    if choice < 0.35:
        cut = rng.choice([0, 1, rng.randrange(1, header_bytes), rng.randrange(1, len(buf))])
        return bytes(buf[:cut]), f"cut at byte {cut} of {len(buf)}"
    if choice < 0.7:
        return bytes(buf), _flip_bits(buf, rng, 0, header_bytes)
    return bytes(buf), _flip_bits(buf, rng, 0, len(buf))


def _pack_extreme(fmt: str, name: str) -> bytes:
    value = EXTREMES[name]
    if fmt.endswith("f"):
        return struct.pack(fmt, {"zero": 0.0, "negative": -1.0, "huge": 3.0e38}[name])
    if fmt.endswith("h"):
        return struct.pack(fmt, {"zero": 0, "negative": -1, "huge": 32767}[name])
    return struct.pack(fmt, value)


def make_cases(seeds: dict[str, list[Path]], out: Path, n: int, seed: int) -> list[Case]:
    """`n` mutated copies spread over the seeds (about 30% DICOM, 35% NIfTI, 35% STL)."""
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    cases = []
    for number in range(n):
        r = rng.random()
        kind = "dicom" if r < 0.3 else "nifti" if r < 0.65 else "stl"
        source = rng.choice(seeds[kind])
        target = out / f"{number:04d}-{kind}"
        if kind == "dicom":
            cases.append(_dicom_case(source, target, rng))
        elif kind == "nifti":
            cases.append(_nifti_case(source, target, rng))
        else:
            cases.append(_stl_case(source, target, rng))
    return cases


def _dicom_case(source: Path, target: Path, rng: random.Random) -> Case:
    import pydicom

    shutil.copytree(source, target)
    files = sorted(target.iterdir())
    victim = rng.choice(files)
    if rng.random() < 0.5:
        data, what = _mutate_bytes(victim.read_bytes(), rng, 1500)
        victim.write_bytes(data)
    else:
        ds = pydicom.dcmread(victim)
        field = rng.choice(DICOM_FIELDS)
        extreme = rng.choice(sorted(EXTREMES))
        value = {"zero": 0, "negative": -1, "huge": 60000}[extreme]
        all_slices = rng.random() < 0.5
        for f in files if all_slices else [victim]:
            d = ds if f == victim else pydicom.dcmread(f)
            _set_and_save(d, field, value, f)
        what = f"{field} = {extreme} in {'every slice' if all_slices else 'one slice'}"
        if field == "PixelSpacing" and all_slices:
            return Case("dicom", str(target), f"{source.name}/{victim.name}: {what}", must_refuse=True)
    return Case("dicom", str(target), f"{source.name}/{victim.name}: {what}")


def _set_and_save(ds, field: str, value: int, path: Path) -> None:
    """Set a tag to `value` (or, where its type cannot hold it, the same bits unsigned) and save."""
    import warnings

    current = ds.get(field)
    for candidate in (value, value & 0xFFFF):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                if current is not None and hasattr(current, "__len__") and not isinstance(current, str):
                    setattr(ds, field, [candidate] * len(current))
                else:
                    setattr(ds, field, candidate)
                ds.save_as(path)
                return
            except (TypeError, ValueError, OverflowError, OSError, struct.error):
                continue
    path.write_bytes(b"")  # no value fits the tag's type: an empty file instead


def _nifti_case(source: Path, target: Path, rng: random.Random) -> Case:
    name = target.with_name(
        target.name + ("".join(source.suffixes[-2:]) if source.name.endswith(".gz") else ".nii")
    )
    if source.name.endswith(".gz"):  # the compressed stream: cut or flipped
        data, what = _mutate_bytes(source.read_bytes(), rng, 400)
        name.write_bytes(data)
        return Case("nifti", str(name), f"{source.name}: {what}")
    raw = bytearray(source.read_bytes())
    if rng.random() < 0.5:
        data, what = _mutate_bytes(bytes(raw), rng, 352)
        name.write_bytes(data)
    else:
        field = rng.choice(sorted(NIFTI_FIELDS))
        offset, fmt = NIFTI_FIELDS[field]
        extreme = rng.choice(sorted(EXTREMES))
        raw[offset : offset + struct.calcsize(fmt)] = _pack_extreme(fmt, extreme)
        name.write_bytes(bytes(raw))
        what = f"{field} = {extreme}"
        refuse = field.startswith(("pixdim", "dim"))  # a huge size: the voxels are missing
        return Case("nifti", str(name), f"{source.name}: {what}", must_refuse=refuse)
    return Case("nifti", str(name), f"{source.name}: {what}")


def _stl_case(source: Path, target: Path, rng: random.Random) -> Case:
    name = target.with_suffix(".stl")
    raw = bytearray(source.read_bytes())
    count = struct.unpack("<I", raw[80:84])[0]
    r = rng.random()
    if r < 0.5:
        data, what = _mutate_bytes(bytes(raw), rng, 84 + 50 * 4)
        name.write_bytes(data)
    elif r < 0.75:
        new = rng.choice([0, 1, count + 1, count * 2, 2**32 - 1])
        raw[80:84] = struct.pack("<I", new)
        name.write_bytes(bytes(raw))
        what = f"triangle count {count} -> {new}"
        return Case("stl", str(name), f"{source.name}: {what}", must_refuse=True)
    else:
        tri = rng.randrange(count)
        value = rng.choice([float("nan"), float("inf"), 3.0e38, -3.0e38, 0.0])
        at = 84 + 50 * tri + 12 + 4 * rng.randrange(9)
        raw[at : at + 4] = struct.pack("<f", value)
        name.write_bytes(bytes(raw))
        what = f"vertex coordinate of triangle {tri} = {value:g}"
        return Case("stl", str(name), f"{source.name}: {what}", must_refuse=value != 0.0)
    return Case("stl", str(name), f"{source.name}: {what}")


# --- the worker -----------------------------------------------------------------------------------


def open_case(case: Case) -> tuple[str, str]:
    """Open one case as the program does; ("ok" | "refused" | "crash", detail)."""
    from acetadesk.base.errors import AcetaDeskError

    try:
        if case.kind == "stl":
            from acetadesk.surface.mesh_files import read_model_arrays

            points, faces = read_model_arrays(case.path)
            problem = _model_problem(points, faces)
        else:
            from acetadesk.imaging.load import load_ct

            problem = _volume_problem(load_ct(case.path))
    except AcetaDeskError as exc:
        text = str(exc)
        if not text.strip() or "\n" in text.strip() or "Traceback" in text or len(text) > 800:
            return "crash", f"refusal not one clear line: {text!r}"
        return "refused", text
    except Exception:
        return "crash", traceback.format_exc(limit=12)
    return ("crash", problem) if problem else ("ok", "")


def _volume_problem(volume) -> str:
    a = volume.array
    if a.ndim != 3 or min(a.shape) < 1:
        return f"read a volume of shape {a.shape}"
    if not all(np.isfinite(s) and s > 0 for s in volume.spacing):
        return f"read spacing {volume.spacing}"
    if not np.all(np.isfinite(volume.origin)) or not np.all(np.isfinite(volume.direction)):
        return "read a non-finite origin or direction"
    return ""


def _model_problem(points: np.ndarray, faces: np.ndarray) -> str:
    if len(faces) == 0 or not np.isfinite(points).all():
        return "read a model with no faces or non-finite vertices"
    if faces.min() < 0 or faces.max() >= len(points):
        return "read triangles naming missing vertices"
    return ""


def worker(connection, budget_bytes: int, stderr_path: str) -> None:
    """Answer cases sent over `connection` until None arrives; stderr goes to `stderr_path`."""
    fd = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    from acetadesk.base.memory_budget import BUDGET_ENV
    from acetadesk.cli import _route_library_logs

    os.environ[BUDGET_ENV] = str(budget_bytes // 2**20)  # a small machine: huge headers must be refused
    _route_library_logs()
    try:
        import resource

        limit = budget_bytes * 3
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))  # a blow-up becomes a MemoryError
    except (ImportError, ValueError, OSError):
        pass
    while True:
        case = connection.recv()
        if case is None:
            return
        connection.send(open_case(case))
