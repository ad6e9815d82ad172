"""Fragment labels on disk: a label volume on the CT grid (label k = fragment k) and its table.

The table (names, colours, seeds, volumes) is plain JSON: in a case beside the labels, in a CLI
report, and read back by `filter --fragments` when it lies beside the labels as `NAME.json`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.base.files_atomic import atomic_write
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.fragments import MAX_FRAGMENTS, Fragment, FragmentSet, _table

TABLE_VERSION = 1


def table_path(labels_path: str | os.PathLike[str]) -> Path:
    """The table beside a label file: FRAG.nii.gz -> FRAG.json."""
    p = Path(labels_path)
    name = p.name
    for suffix in (".nii.gz", ".nii", ".nrrd", ".mha", ".mhd"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
            break
    return p.with_name(name + ".json")


def table_json(fragments: FragmentSet) -> str:
    """The table as JSON text (no patient data)."""
    return json.dumps({"version": TABLE_VERSION, **fragments.report()}, indent=2)


def write_fragments(
    fragments: FragmentSet, ct: Volume, path: str | os.PathLike[str], table: bool = True
) -> Path:
    """Write the labels (uint8, the CT's grid) and, with `table`, the table beside them."""
    from acetadesk.imaging.files import write_volume_file

    labels = Volume(
        fragments.labels.astype(np.uint8),
        spacing=ct.spacing,
        origin=ct.origin,
        direction=ct.direction,
        source="AcetaDesk fragments",
    )
    out = write_volume_file(labels, path)
    if table:
        atomic_write(table_path(out), table_json(fragments))
    return out


def fragments_from_labels(labels: np.ndarray, voxel_mm3: float, table: dict | None = None) -> FragmentSet:
    """A FragmentSet from a label array (labels 1..n) and, when given, its saved table."""
    if labels.dtype.kind not in "iub" and not np.all(np.equal(np.mod(labels, 1), 0)):
        raise SegmentationError("the fragment file holds non-integer values; give a label volume")
    if labels.min() < 0 or labels.max() > MAX_FRAGMENTS:
        raise SegmentationError(
            f"the fragment file holds labels from {labels.min():g} to {labels.max():g}; "
            f"fragment labels run from 1 to at most {MAX_FRAGMENTS} (0 = not bone)"
        )
    arr = labels.astype(np.uint8)
    n = int(arr.max())
    if n == 0:
        raise SegmentationError("the fragment file labels no voxel (every value is 0); split the bone first")
    saved = {}
    if table:
        saved = {int(f["label"]): Fragment.from_json(f) for f in table.get("fragments", [])}
    seeds = [saved[k].seed_mm if k in saved else None for k in range(1, n + 1)]
    names = [saved[k].name if k in saved else None for k in range(1, n + 1)]
    colours = [saved[k].colour if k in saved else None for k in range(1, n + 1)]
    frs = _table(arr, seeds, voxel_mm3)
    frs = [
        Fragment(f.label, names[i] or f.name, colours[i] or f.colour, f.seed_mm, f.voxels, f.volume_cm3)
        for i, f in enumerate(frs)
    ]
    method = str(table.get("method", "seeds")) if table else "file"
    return FragmentSet(arr, frs, method)


def read_fragments(path: str | os.PathLike[str], ct: Volume) -> FragmentSet:
    """Fragment labels written for this CT (same grid), with their table when it lies beside them."""
    from acetadesk.imaging.files import read_volume_file

    vol = read_volume_file(path)
    if vol.array.shape != ct.array.shape:
        raise SegmentationError(
            f"the fragment labels' grid {vol.array.shape[::-1]} differs from the CT "
            f"{ct.array.shape[::-1]}; split this CT's bone (acetadesk fragments)"
        )
    table = None
    tp = table_path(path)
    if tp.is_file():
        try:
            table = json.loads(tp.read_text())
        except (OSError, ValueError):
            table = None
    return fragments_from_labels(vol.array, ct.voxel_volume_mm3, table)
