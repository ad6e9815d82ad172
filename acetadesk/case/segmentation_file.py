"""`segmentation.npz`: the mask (bit-packed) and the undo history (each edit's XOR patch)."""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acetadesk.base.errors import CaseError
from acetadesk.base.files_atomic import atomic_write_with
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.labelmap import Change, LabelMap, pack_mask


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

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_with(path, writer)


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
