"""What a volume file's header declares (size, voxel spacing, voxel type, data file), read before
any voxel, and the checks made on it: spacing finite and positive on every axis, a data file that
exists, a size the machine can hold.

SimpleITK alone cannot be trusted for these: it reads a NIfTI whose spacing is 0 or NaN as 1.0 mm
(a model 33% too wide), and it allocates whatever a damaged header claims. So the three formats'
headers are read here by hand (they are small and documented: NIfTI-1/2, MetaImage, NRRD).
"""

from __future__ import annotations

import gzip
import math
import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from acetadesk.base.errors import LoadError
from acetadesk.base.files_atomic import may_read, permission_message
from acetadesk.base.memory_budget import budget_bytes, gib

AXES = ("x (i, columns)", "y (j, rows)", "z (k, slices)")

READ_COPIES = 3
"""Copies of the voxels alive while a volume is read and converted to HU (file buffer, image, array)."""

NIFTI_BYTES = {2: 1, 4: 2, 8: 4, 16: 4, 64: 8, 256: 1, 512: 2, 768: 4, 1024: 8, 1280: 8, 32: 8, 128: 3}
META_BYTES = {
    "MET_CHAR": 1,
    "MET_UCHAR": 1,
    "MET_SHORT": 2,
    "MET_USHORT": 2,
    "MET_INT": 4,
    "MET_UINT": 4,
    "MET_LONG": 8,
    "MET_ULONG": 8,
    "MET_LONG_LONG": 8,
    "MET_ULONG_LONG": 8,
    "MET_FLOAT": 4,
    "MET_DOUBLE": 8,
}
NRRD_BYTES = {
    **dict.fromkeys(("signed char", "int8", "int8_t", "uchar", "unsigned char", "uint8", "uint8_t"), 1),
    **dict.fromkeys(("short", "short int", "signed short", "signed short int", "int16", "int16_t"), 2),
    **dict.fromkeys(("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"), 2),
    **dict.fromkeys(("int", "signed int", "int32", "int32_t", "uint", "unsigned int", "uint32"), 4),
    **dict.fromkeys(("uint32_t", "float"), 4),
    **dict.fromkeys(("longlong", "long long", "int64", "int64_t", "ulonglong", "uint64", "uint64_t"), 8),
    "double": 8,
}


@dataclass(frozen=True)
class DeclaredVolume:
    """What a header promises: voxel counts and spacing per axis, bytes per voxel, the data file."""

    size: tuple[int, ...]
    spacing: tuple[float, ...] | None
    bytes_per_voxel: int
    data_file: Path | None = None

    @property
    def voxels(self) -> int:
        """Number of voxels declared (all axes)."""
        return math.prod(max(1, s) for s in self.size)


def _read_head(path: Path, n: int) -> bytes:
    try:
        if path.name.lower().endswith(".gz"):
            with gzip.open(path, "rb") as fh:
                return fh.read(n)
        with open(path, "rb") as fh:
            return fh.read(n)
    except PermissionError as exc:
        raise LoadError(permission_message(path)) from exc
    except (OSError, EOFError, zlib.error):
        return b""


def nifti_header(path: Path) -> DeclaredVolume | None:
    """Size, pixdim spacing and voxel bytes of a NIfTI-1/2 file; None if the header is not one."""
    head = _read_head(path, 544)
    for e in "<>":
        if len(head) >= 348 and struct.unpack(e + "i", head[:4])[0] == 348:
            dims = struct.unpack(e + "8h", head[40:56])
            datatype, bitpix = struct.unpack(e + "hh", head[70:74])
            pixdim = struct.unpack(e + "8f", head[76:108])
            break
        if len(head) >= 540 and struct.unpack(e + "i", head[:4])[0] == 540:
            datatype, bitpix = struct.unpack(e + "hh", head[12:16])
            dims = struct.unpack(e + "8q", head[16:80])
            pixdim = struct.unpack(e + "8d", head[104:168])
            break
    else:
        return None
    ndim = dims[0]
    if not 1 <= ndim <= 7:
        raise LoadError(
            f"{path.name} declares {ndim} dimensions (a NIfTI image has 1 to 7): the header is damaged. "
            "Export the volume again."
        )
    size = tuple(int(d) for d in dims[1 : ndim + 1])
    spatial = min(ndim, 3)
    nbytes = NIFTI_BYTES.get(datatype, max(1, bitpix // 8) if bitpix > 0 else 1)
    return DeclaredVolume(size, tuple(float(p) for p in pixdim[1 : spatial + 1]), nbytes)


def _text_header(path: Path, limit: int = 65536) -> list[str]:
    head = _read_head(path, limit)
    return head.decode("latin-1").splitlines()


def _numbers(text: str) -> list[float]:
    out = []
    for word in text.replace(",", " ").split():
        try:
            out.append(float(word))
        except ValueError:
            out.append(math.nan)
    return out


def meta_header(path: Path) -> DeclaredVolume | None:
    """Size, ElementSpacing and voxel bytes of a MetaImage (.mha/.mhd); None if not one."""
    fields: dict[str, str] = {}
    for line in _text_header(path):
        key, sep, value = line.partition("=")
        if not sep:
            if fields:
                break
            continue
        fields[key.strip().lower()] = value.strip()
        if key.strip().lower() == "elementdatafile":
            break
    if "dimsize" not in fields:
        return None
    size = tuple(int(v) if math.isfinite(v) else -1 for v in _numbers(fields["dimsize"]))
    text = fields.get("elementspacing") or fields.get("elementsize")
    spacing = tuple(_numbers(text)) if text else None
    channels = int(_numbers(fields.get("elementnumberofchannels", "1"))[0] or 1)
    nbytes = META_BYTES.get(fields.get("elementtype", "").upper(), 1) * max(1, channels)
    data = fields.get("elementdatafile", "")
    data_file = None
    if data and data.upper() not in ("LOCAL", "LIST") and "%" not in data:
        data_file = path.parent / data
    return DeclaredVolume(size, spacing, nbytes, data_file)


def nrrd_header(path: Path) -> DeclaredVolume | None:
    """Size, spacing (spacings or the lengths of the space directions) and voxel bytes of a NRRD."""
    lines = _text_header(path)
    if not lines or not lines[0].startswith("NRRD"):
        return None
    fields: dict[str, str] = {}
    for line in lines[1:]:
        if not line.strip():
            break
        if line.startswith("#"):
            continue
        key, sep, value = line.partition(":")
        if sep:
            fields[key.strip().lower()] = value.lstrip("=").strip()
    if "sizes" not in fields:
        return None
    size = tuple(int(v) if math.isfinite(v) else -1 for v in _numbers(fields["sizes"]))
    spacing: tuple[float, ...] | None = None
    if "space directions" in fields:
        vectors = re.findall(r"\(([^)]*)\)|none", fields["space directions"])
        lengths = [math.sqrt(sum(c * c for c in _numbers(v))) if v else None for v in vectors]
        spacing = tuple(v for v in lengths if v is not None)
    elif "spacings" in fields:
        spacing = tuple(v for v in _numbers(fields["spacings"]))
    nbytes = NRRD_BYTES.get(fields.get("type", "").lower(), 1)
    data = fields.get("data file") or fields.get("datafile")
    data_file = None
    if data and not data.upper().startswith("LIST") and "%" not in data and " " not in data.strip():
        data_file = path.parent / data.strip()
    return DeclaredVolume(size, spacing, nbytes, data_file)


def declared_volume(path: Path) -> DeclaredVolume | None:
    """The header of a NIfTI, MetaImage or NRRD file, or None when it is not one we can parse."""
    name = path.name.lower()
    if name.endswith((".nii", ".nii.gz")):
        return nifti_header(path)
    if name.endswith((".mha", ".mhd")):
        return meta_header(path)
    if name.endswith((".nrrd", ".nhdr")):
        return nrrd_header(path)
    return None


MAX_SPACING_MM = 100.0
"""No CT has voxels 10 cm apart: a larger spacing is a damaged header (or metres taken for mm)."""


def check_spacing(spacing: tuple[float, ...] | list[float], name: str) -> None:
    """Every spacing finite, above zero and at most `MAX_SPACING_MM`, else LoadError naming the
    file and the axis."""
    for axis, value in enumerate(spacing[:3]):
        if not (math.isfinite(value) and value > 0):
            raise LoadError(
                f"{name} declares a voxel spacing of {value:g} mm along {AXES[axis]}: a spacing must be "
                "a positive number, so the size of the scan is unknown. Export the volume again "
                "with its real spacing."
            )
        if value > MAX_SPACING_MM:
            raise LoadError(
                f"{name} declares a voxel spacing of {value:g} mm along {AXES[axis]}, more than any CT "
                f"({MAX_SPACING_MM:g} mm): the header is damaged. Export the volume again."
            )


def check_size(voxels: int, bytes_per_voxel: int, name: str, size_text: str) -> None:
    """Refuse a declared volume larger than what this machine can hold now."""
    needed = voxels * (bytes_per_voxel + 2 * READ_COPIES)
    budget = budget_bytes()
    if needed > budget:
        raise LoadError(
            f"{name} declares {size_text} voxels, which needs about {gib(needed)} of memory to read, "
            f"but {gib(budget)} is free. If the size is real, crop or downsample the volume first; "
            "otherwise the header is damaged: export it again."
        )


def check_declared_volume(path: Path) -> DeclaredVolume | None:
    """Check a volume file's header before SimpleITK reads it (spacing, data file, size)."""
    try:
        declared = declared_volume(path)
    except (ValueError, struct.error, IndexError):
        return None  # an unparsable header: SimpleITK's reader gives the verdict
    if declared is None:
        return None
    if any(s <= 0 for s in declared.size):
        raise LoadError(
            f"{path.name} declares a size of {' x '.join(map(str, declared.size))} voxels: a size must be "
            "at least 1 on every axis. The file is damaged: export it again."
        )
    if declared.spacing is not None:
        check_spacing(declared.spacing, path.name)
    if declared.data_file is not None and not declared.data_file.is_file():
        raise LoadError(
            f"{path.name} keeps its voxels in {declared.data_file.name}, which is missing from "
            f"{declared.data_file.parent}; copy {declared.data_file.name} beside {path.name}."
        )
    if declared.data_file is not None and not may_read(declared.data_file):
        raise LoadError(permission_message(declared.data_file))
    check_size(declared.voxels, declared.bytes_per_voxel, path.name, " x ".join(map(str, declared.size)))
    return declared
