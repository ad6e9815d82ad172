"""Embree 4 through its C API: a triangle scene on shared numpy buffers, rays cast in packets.

embreex (the binding trimesh uses) copies a mesh into Embree element by element, which took 0.9 s
for a 1.4 M-triangle shell, longer than casting two million rays on it. Embree itself can read the
caller's buffers (`rtcSetSharedGeometryBuffer`), so this module talks to the same library embreex
ships (libembree4) through ctypes: the scene costs only Embree's BVH build, and rays go in packets
of the CPU's native width (16 with AVX-512, 8 with AVX2, else 4), one foreign call per packet.
A packet wider than the CPU's is emulated by Embree, which then reads past an `RTCRay16`: that
crashed, so only native widths are used. The packet layout is Embree 4.3+'s `RTCRayHitN`
(embree4/rtcore_ray.h); the library's version is checked before any use.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# RTCRayN: org_x org_y org_z tnear dir_x dir_y dir_z time tfar mask id flags, N lanes each
_RAY_ROWS = 12
# RTCHitN after it: Ng_x Ng_y Ng_z u v primID geomID instID instPrimID (one instance level)
_HIT_ROWS = 9
_ROWS = _RAY_ROWS + _HIT_ROWS
_ORG, _TNEAR, _DIR, _TIME, _TFAR, _MASK, _ID, _FLAGS = 0, 3, 4, 7, 8, 9, 10, 11
_PRIM, _GEOM = 17, 18
_INVALID_ID = 0xFFFFFFFF
_GEOMETRY_TRIANGLE = 0
_BUFFER_INDEX, _BUFFER_VERTEX = 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003
_DEVICE_VERSION = 0  # RTC_DEVICE_PROPERTY_VERSION
_NATIVE_WIDTHS = ((16, 34), (8, 33), (4, 32))  # RTC_DEVICE_PROPERTY_NATIVE_RAY{16,8,4}_SUPPORTED
_LAYOUT_VERSIONS = range(40300, 50000)  # 4.3+: RTCHitN carries instPrimID (RTC_GEOMETRY_INSTANCE_ARRAY)

BATCH_RAYS = 262_144
"""Rays packed at a time: 22 MB of packets, reused, instead of 84 bytes per ray for all at once."""

_lock = threading.Lock()


class EmbreeUnavailable(RuntimeError):
    """The Embree library that embreex installs could not be loaded or has another layout."""


@dataclass(frozen=True)
class _Embree:
    lib: ctypes.CDLL
    device: int
    width: int  # rays per packet
    intersect: Callable[..., None]
    occluded: Callable[..., None]


_embree: _Embree | None = None


def _library_path() -> Path:
    """libembree4 as embreex installed it (loaded already when embreex is imported)."""
    import embreex.rtcore_scene  # loads libembree4 into the process

    maps = Path("/proc/self/maps")
    if maps.exists():
        for line in maps.read_text().splitlines():
            name = line.rsplit(" ", 1)[-1]
            if "libembree4" in name and Path(name).exists():
                return Path(name)
    import embreex

    base = Path(embreex.__file__).resolve().parent
    for folder in (base.parent / "embreex.libs", base, base.parent):
        found = sorted(folder.glob("libembree4*.so*"))
        if found:
            return found[0]
    raise EmbreeUnavailable("libembree4 was not found beside embreex; reinstall embreex")


def _load() -> _Embree:
    """The library with its signatures declared, one device for the process, its packet width."""
    global _embree
    with _lock:
        if _embree is not None:
            return _embree
        lib = ctypes.CDLL(str(_library_path()))
        vp, u32, sz = ctypes.c_void_p, ctypes.c_uint, ctypes.c_size_t
        sigs = {
            "rtcNewDevice": ([ctypes.c_char_p], vp),
            "rtcGetDeviceProperty": ([vp, ctypes.c_int], ctypes.c_ssize_t),
            "rtcGetDeviceError": ([vp], ctypes.c_int),
            "rtcNewScene": ([vp], vp),
            "rtcNewGeometry": ([vp, ctypes.c_int], vp),
            "rtcSetSharedGeometryBuffer": ([vp, ctypes.c_int, u32, ctypes.c_int, vp, sz, sz, sz], None),
            "rtcCommitGeometry": ([vp], None),
            "rtcAttachGeometry": ([vp, vp], u32),
            "rtcReleaseGeometry": ([vp], None),
            "rtcCommitScene": ([vp], None),
            "rtcReleaseScene": ([vp], None),
        }
        for width in (4, 8, 16):
            sigs[f"rtcIntersect{width}"] = ([vp, vp, vp, vp], None)
            sigs[f"rtcOccluded{width}"] = ([vp, vp, vp, vp], None)
        for name, (args, res) in sigs.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
        device = lib.rtcNewDevice(None)
        if not device:
            raise EmbreeUnavailable("Embree could not create a device")
        version = int(lib.rtcGetDeviceProperty(device, _DEVICE_VERSION))
        if version not in _LAYOUT_VERSIONS:
            raise EmbreeUnavailable(f"Embree {version} has another ray layout than the 4.3+ this reads")
        width = next((w for w, prop in _NATIVE_WIDTHS if lib.rtcGetDeviceProperty(device, prop)), 0)
        if width == 0:
            raise EmbreeUnavailable("this Embree build has no native ray packets")
        _embree = _Embree(
            lib, device, width, getattr(lib, f"rtcIntersect{width}"), getattr(lib, f"rtcOccluded{width}")
        )
        return _embree


def packet_width() -> int:
    """Rays per packet on this CPU (16, 8 or 4)."""
    return _load().width


def _aligned(shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """An array whose data starts on a 64-byte boundary (what Embree's packets need)."""
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.empty(n + 64, dtype=np.uint8)
    start = (-raw.ctypes.data) % 64
    return raw[start : start + n].view(dtype).reshape(shape)


class EmbreeTriangles:
    """An Embree scene of one triangle mesh, built on the caller's float32 points and uint32 faces."""

    def __init__(self, points: np.ndarray, faces: np.ndarray) -> None:
        self._embree = embree = _load()
        lib = embree.lib
        n = len(points)
        # Embree reads vertices 16 bytes at a time: one float of padding after the last one
        buf = np.zeros(3 * n + 1, dtype=np.float32)
        buf[: 3 * n] = np.asarray(points, dtype=np.float32).reshape(-1)
        self._vertices = buf
        self._faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self._scene = lib.rtcNewScene(embree.device)
        geom = lib.rtcNewGeometry(embree.device, _GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geom, _BUFFER_VERTEX, 0, _FORMAT_FLOAT3, buf.ctypes.data, 0, 12, n)
        lib.rtcSetSharedGeometryBuffer(
            geom, _BUFFER_INDEX, 0, _FORMAT_UINT3, self._faces.ctypes.data, 0, 12, len(self._faces)
        )
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self._scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self._scene)
        error = lib.rtcGetDeviceError(embree.device)
        if error:
            self.close()
            raise EmbreeUnavailable(f"Embree could not build the scene (error {error})")

    def close(self) -> None:
        """Release the scene (the numpy buffers go with this object)."""
        if getattr(self, "_scene", None):
            self._embree.lib.rtcReleaseScene(self._scene)
            self._scene = None

    def __del__(self) -> None:
        self.close()

    def _packets(
        self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rays as RTCRayHitN packets (hit fields reset) and the valid masks of a full and the last packet."""
        w = self._embree.width
        n = len(origins)
        count = -(-n // w)
        pad = count * w - n
        lanes = _aligned((count, _ROWS, w), np.float32)

        def rows(values: np.ndarray) -> np.ndarray:
            return np.pad(values.astype(np.float32, copy=False), (0, pad)).reshape(count, w)

        for axis in range(3):
            lanes[:, _ORG + axis] = rows(origins[:, axis])
            lanes[:, _DIR + axis] = rows(directions[:, axis])
        lanes[:, _TNEAR] = 0.0
        lanes[:, _TIME] = 0.0
        lanes[:, _TFAR] = rows(tfar)
        ints = lanes.view(np.uint32)
        ints[:, _MASK] = 0xFFFFFFFF
        ints[:, _ID] = 0
        ints[:, _FLAGS] = 0
        ints[:, _RAY_ROWS:] = _INVALID_ID  # geomID, instID and instPrimID must start invalid
        valid = _aligned((2, w), np.int32)
        valid[0] = -1
        valid[1] = np.where(np.arange(w) < w - pad, -1, 0)
        return lanes, valid

    def _cast(self, fn: Callable[..., None], lanes: np.ndarray, valid: np.ndarray) -> None:
        # one thread: the shell's checks count the topology on the other core meanwhile, and two
        # threads taking turns at the GIL between packets measured slower and less even
        count, stride, base = len(lanes), lanes.strides[0], lanes.ctypes.data
        full, last = valid.ctypes.data, valid.ctypes.data + valid.strides[0]
        scene = self._scene
        for i in range(count - 1):
            fn(full, scene, base + i * stride, None)
        fn(last, scene, base + (count - 1) * stride, None)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        """For each ray (origin, unit direction, length): does it hit any triangle before tfar?"""
        n = len(origins)
        if n == 0:
            return np.zeros(0, dtype=bool)
        hit = np.empty(n, dtype=bool)
        for lo in range(0, n, BATCH_RAYS):
            hi = min(n, lo + BATCH_RAYS)
            lanes, valid = self._packets(origins[lo:hi], directions[lo:hi], tfar[lo:hi])
            self._cast(self._embree.occluded, lanes, valid)
            hit[lo:hi] = np.isneginf(lanes[:, _TFAR].reshape(-1)[: hi - lo])  # tfar is -inf on a hit
        return hit

    def intersect(
        self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """For each ray: (triangle of the first hit or -1, distance to it or inf)."""
        n = len(origins)
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        prim = np.empty(n, dtype=np.int64)
        dist = np.empty(n)
        for lo in range(0, n, BATCH_RAYS):
            hi = min(n, lo + BATCH_RAYS)
            lanes, valid = self._packets(origins[lo:hi], directions[lo:hi], tfar[lo:hi])
            self._cast(self._embree.intersect, lanes, valid)
            ints = lanes.view(np.uint32)
            hit = ints[:, _GEOM].reshape(-1)[: hi - lo] != _INVALID_ID
            prim[lo:hi] = np.where(hit, ints[:, _PRIM].reshape(-1)[: hi - lo].astype(np.int64), -1)
            dist[lo:hi] = np.where(hit, lanes[:, _TFAR].reshape(-1)[: hi - lo], np.inf)
        return prim, dist
