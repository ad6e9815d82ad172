"""The segmentation being edited: a binary label map on the CT grid, with undo and redo.

The history stores each edit as the set of voxels it flipped (a bounding box and the zlib-compressed,
bit-packed XOR inside it), never a copy of the volume: undo and redo flip the same voxels back.
"""

from __future__ import annotations

import time
import zlib
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from acetadesk.imaging.volume import Volume

DEFAULT_HISTORY_STEPS = 100
DEFAULT_HISTORY_BYTES = 256 * 1024 * 1024


@dataclass(frozen=True)
class Change:
    """One undoable edit: which voxels flipped, stored compactly."""

    description: str
    box: tuple[slice, slice, slice]
    shape: tuple[int, int, int]
    packed: bytes
    flipped: int

    @property
    def nbytes(self) -> int:
        """Bytes this change keeps in memory."""
        return len(self.packed) + 96

    def xor_patch(self) -> np.ndarray:
        """The boolean XOR patch inside `box`."""
        n = int(np.prod(self.shape))
        bits = np.unpackbits(np.frombuffer(zlib.decompress(self.packed), dtype=np.uint8), count=n)
        return bits.reshape(self.shape).astype(bool)


def _bounding_box(mask: np.ndarray) -> tuple[slice, slice, slice] | None:
    """Smallest box holding every True voxel, or None when there is none."""
    box = []
    for axis in range(mask.ndim):
        other = tuple(a for a in range(mask.ndim) if a != axis)
        hit = np.flatnonzero(mask.any(axis=other))
        if hit.size == 0:
            return None
        box.append(slice(int(hit[0]), int(hit[-1]) + 1))
    return tuple(box)  # type: ignore[return-value]


SLAB_VOXELS = 4_000_000
"""Large masks are compared and packed in slabs of about this many voxels, yielding the GIL between
slabs, so that a window waiting on another thread never stalls for long."""


def _slabs(n_slices: int, per_slice: int, multiple: int = 1):
    """Slice ranges of about SLAB_VOXELS voxels, each a multiple of `multiple` slices."""
    step = max(multiple, (SLAB_VOXELS // max(per_slice, 1)) // multiple * multiple)
    for k in range(0, n_slices, step):
        yield slice(k, min(n_slices, k + step))


def pack_mask(mask: np.ndarray) -> np.ndarray:
    """`np.packbits(mask, axis=None)`, computed in slabs of whole slices (each a multiple of 8 voxels).

    One packbits call over a 100-million-voxel mask holds Python's GIL for about 0.1 s, which the
    window feels as a stall when a save or the filter's input is prepared on a worker thread.
    """
    mask = np.ascontiguousarray(mask, dtype=bool)
    slabs = list(_slabs(mask.shape[0], int(np.prod(mask.shape[1:])), 8))
    if len(slabs) <= 1:
        return np.packbits(mask, axis=None)
    parts = []
    for sl in slabs:
        parts.append(np.packbits(mask[sl], axis=None))
        time.sleep(0)  # let a waiting thread (the window) take the GIL
    return np.concatenate(parts)


def packed_bits(mask: np.ndarray) -> bytes:
    """zlib-compressed `np.packbits(mask, axis=None)`, computed slab by slab (8 slices at a time)."""
    mask = np.ascontiguousarray(mask, dtype=bool)
    comp = zlib.compressobj(1)
    out = []
    for sl in _slabs(mask.shape[0], int(np.prod(mask.shape[1:])), 8):
        out.append(comp.compress(np.packbits(mask[sl], axis=None).tobytes()))
        time.sleep(0)  # let a waiting thread (the window) take the GIL
    out.append(comp.flush())
    return b"".join(out)


def make_change(
    description: str, old: np.ndarray, new: np.ndarray, offset: tuple[int, int, int] = (0, 0, 0)
) -> Change | None:
    """The change that turns `old` into `new` (same shape), placed at `offset`; None if equal."""
    xor = np.empty(old.shape, dtype=bool)
    for sl in _slabs(old.shape[0], int(np.prod(old.shape[1:]))):
        np.not_equal(old[sl], new[sl], out=xor[sl])
        time.sleep(0)
    box = _bounding_box(xor)
    if box is None:
        return None
    patch = xor[box]
    packed = packed_bits(patch)
    placed = tuple(slice(b.start + o, b.stop + o) for b, o in zip(box, offset, strict=True))
    return Change(description, placed, patch.shape, packed, int(patch.sum()))  # type: ignore[arg-type]


class LabelMap:
    """A binary segmentation on the grid of a CT volume, with an undo history of its edits."""

    def __init__(
        self,
        reference: Volume,
        mask: np.ndarray | None = None,
        max_steps: int = DEFAULT_HISTORY_STEPS,
        max_bytes: int = DEFAULT_HISTORY_BYTES,
    ) -> None:
        self.reference = reference
        shape = reference.array.shape
        if mask is None:
            mask = np.zeros(shape, dtype=bool)
        if mask.shape != shape:
            raise ValueError(f"mask shape {mask.shape} does not match the CT grid {shape}")
        self._mask = np.ascontiguousarray(mask, dtype=bool)
        self._undo: deque[Change] = deque()
        self._redo: list[Change] = []
        self.max_steps = max_steps
        self.max_bytes = max_bytes
        self.revision = 0
        self._listeners: list = []

    # --- reading -------------------------------------------------------------------------------
    @property
    def mask(self) -> np.ndarray:
        """The current mask, read-only ([k, j, i], True = segmented)."""
        view = self._mask.view()
        view.flags.writeable = False
        return view

    @property
    def voxel_count(self) -> int:
        """Number of segmented voxels."""
        return int(np.count_nonzero(self._mask))

    @property
    def volume_mm3(self) -> float:
        """Segmented volume in mm^3."""
        return self.voxel_count * self.reference.voxel_volume_mm3

    def as_volume(self) -> Volume:
        """The mask as a uint8 volume on the CT grid (for saving)."""
        return self.reference.with_array(self._mask.astype(np.uint8))

    # --- editing -------------------------------------------------------------------------------
    def subscribe(self, callback) -> None:
        """Call `callback(labelmap)` after every edit, undo and redo."""
        self._listeners.append(callback)

    def _notify(self) -> None:
        self.revision += 1
        for cb in list(self._listeners):
            cb(self)

    def set_mask(self, new_mask: np.ndarray, description: str) -> Change | None:
        """Replace the whole mask as one undoable edit; returns the change (None if nothing changed)."""
        if new_mask.shape != self._mask.shape:
            raise ValueError(f"mask shape {new_mask.shape} does not match {self._mask.shape}")
        change = make_change(description, self._mask, new_mask)
        if change is not None:
            np.copyto(self._mask, new_mask, casting="unsafe")
            self._record(change)
        return change

    def set_region(
        self, box: tuple[slice, slice, slice], new_patch: np.ndarray, description: str
    ) -> Change | None:
        """Replace the voxels inside `box` (a brush stroke, a crop) as one undoable edit."""
        k, j, i = (slice(*s.indices(n)[:2]) for s, n in zip(box, self._mask.shape, strict=True))
        box = (k, j, i)
        old = self._mask[box]
        change = make_change(description, old, new_patch, (k.start, j.start, i.start))
        if change is not None:
            self._mask[box] = new_patch
            self._record(change)
        return change

    @contextmanager
    def grouped(self, description: str) -> Iterator[np.ndarray]:
        """Edit a scratch copy freely (e.g. several brush dabs); it lands as one undo step."""
        scratch = self._mask.copy()
        yield scratch
        self.set_mask(scratch, description)

    def _record(self, change: Change) -> None:
        self._undo.append(change)
        self._redo.clear()
        self._trim()
        self._notify()

    def _trim(self) -> None:
        while self._undo and (len(self._undo) > self.max_steps or self.history_bytes > self.max_bytes):
            self._undo.popleft()

    def _flip(self, change: Change) -> None:
        self._mask[change.box] ^= change.xor_patch()

    # --- history -------------------------------------------------------------------------------
    @property
    def can_undo(self) -> bool:
        """True when there is an edit to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """True when there is an undone edit to redo."""
        return bool(self._redo)

    def undo(self) -> str | None:
        """Undo the last edit; returns its description (None when there was nothing to undo)."""
        if not self._undo:
            return None
        change = self._undo.pop()
        self._flip(change)
        self._redo.append(change)
        self._notify()
        return change.description

    def redo(self) -> str | None:
        """Redo the last undone edit; returns its description."""
        if not self._redo:
            return None
        change = self._redo.pop()
        self._flip(change)
        self._undo.append(change)
        self._notify()
        return change.description

    @property
    def history_bytes(self) -> int:
        """Memory held by the undo and redo history."""
        return sum(c.nbytes for c in self._undo) + sum(c.nbytes for c in self._redo)

    def history(self) -> list[str]:
        """Descriptions of the undoable edits, oldest first."""
        return [c.description for c in self._undo]

    def changes(self) -> list[Change]:
        """The undoable changes, oldest first (for saving the edit history with a case)."""
        return list(self._undo)
