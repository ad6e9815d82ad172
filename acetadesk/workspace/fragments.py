"""The Fragments part of the Segment step, without Qt: seeds, the split, merges, and their own undo.

Why a history of its own, not the label map's: the `LabelMap` is the binary segmentation every tool,
the filter and the save path read; fragments are a partition of it (uint8 labels 1..n) with their
own actions (seed, propose, merge, rename). Undoing a merge must not undo the last brush stroke,
nor the reverse. Each step stores what the labels' XOR changed inside its bounding box (zlib) and
the fragment table and seeds before and after: never a copy of the volume. When the segmentation
changes, the fragments are kept but marked stale; the next seed re-analyses the new segmentation.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from acetadesk.base.errors import SegmentationError
from acetadesk.base.progress import Task
from acetadesk.segmentation.fragments import FragmentSet, FragmentSplitter, merge_fragments
from acetadesk.segmentation.labelmap import LabelMap, _bounding_box

MAX_STEPS = 50


@dataclass(frozen=True)
class FragmentStep:
    """One undoable fragment step: the labels' XOR inside `box`, the table and seeds around it."""

    description: str
    box: tuple[slice, slice, slice] | None
    shape: tuple[int, ...]
    packed: bytes
    before: FragmentSet | None  # labels not kept: only the table
    after: FragmentSet | None
    seeds_before: tuple
    seeds_after: tuple


@dataclass
class FragmentSession:
    """Fragment seeds and labels of the open case, with their history."""

    seeds: list[tuple[float, float, float]] = field(default_factory=list)
    fragments: FragmentSet | None = None
    revision: int | None = None  # the label map revision the fragments were made from
    _splitter: FragmentSplitter | None = None
    _splitter_revision: int | None = None
    _undo: list[FragmentStep] = field(default_factory=list)
    _redo: list[FragmentStep] = field(default_factory=list)
    _grid: tuple[int, ...] | None = None  # the CT grid's shape, once labels were made

    # --- state -----------------------------------------------------------------------------------
    def stale(self, labelmap: LabelMap | None) -> bool:
        """True when the segmentation changed after the fragments were made."""
        return self.fragments is not None and (labelmap is None or labelmap.revision != self.revision)

    @property
    def can_undo(self) -> bool:
        """True when there is a fragment step to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """True when there is an undone fragment step to redo."""
        return bool(self._redo)

    def clear(self) -> None:
        """A new CT: nothing of the old fragments stays."""
        self.seeds, self.fragments, self.revision = [], None, None
        self._splitter = self._splitter_revision = None
        self._undo, self._redo, self._grid = [], [], None

    def restore(self, fragments: FragmentSet | None, revision: int | None) -> None:
        """A reopened case's fragments (its history starts empty)."""
        self.clear()
        self.fragments = fragments
        self.revision = revision
        self.seeds = list(fragments.seeds_mm()) if fragments is not None else []

    # --- actions (may take seconds the first time: run them in a job) -----------------------------
    def splitter(self, labelmap: LabelMap, task: Task | None = None) -> FragmentSplitter:
        """The analysis of the current segmentation (made once per label map revision)."""
        if self._splitter is None or self._splitter_revision != labelmap.revision:
            self._splitter = FragmentSplitter(labelmap.reference, np.asarray(labelmap.mask), task)
            self._splitter_revision = labelmap.revision
        return self._splitter

    def set_seeds(self, labelmap: LabelMap, seeds: list, description: str, task: Task | None = None) -> str:
        """Split by these seeds as one step (refused seeds change nothing); a message."""
        seeds = [tuple(float(v) for v in p) for p in seeds]
        if not seeds:
            self._step(description, None, [], labelmap.revision)
            return "No seeds: the fragments are cleared"
        splitter = self.splitter(labelmap, task)
        result = splitter.split(seeds, task)
        self._step(description, result, seeds, labelmap.revision)
        return f"{result.count} fragments: {result.summary()}"

    def add_seed(self, labelmap: LabelMap, point_mm, task: Task | None = None) -> str:
        """A seed on a new fragment."""
        n = len(self.seeds) + 1
        return self.set_seeds(labelmap, [*self.seeds, tuple(point_mm)], f"Seed fragment {n}", task)

    def move_seed(self, labelmap: LabelMap, index: int, point_mm, task: Task | None = None) -> str:
        """Seed `index` (1-based) moved to `point_mm`."""
        self._check_index(index)
        seeds = list(self.seeds)
        seeds[index - 1] = tuple(point_mm)
        return self.set_seeds(labelmap, seeds, f"Move seed {index}", task)

    def delete_seed(self, labelmap: LabelMap, index: int, task: Task | None = None) -> str:
        """Seed `index` (1-based) deleted; the later fragments move down by one."""
        self._check_index(index)
        seeds = [p for i, p in enumerate(self.seeds, start=1) if i != index]
        return self.set_seeds(labelmap, seeds, f"Delete seed {index}", task)

    def propose(self, labelmap: LabelMap, task: Task | None = None) -> str:
        """Fragments proposed without seeds (the seeds are cleared)."""
        result = self.splitter(labelmap, task).propose(task)
        self._step("Propose fragments", result, [], labelmap.revision)
        return f"Proposed {result.count} fragments: {result.summary()}"

    def merge(self, keep: int, other: int) -> str:
        """Fragment `other` merged into `keep`."""
        if self.fragments is None:
            raise SegmentationError("there are no fragments to merge; click a seed on each fragment first")
        merged = merge_fragments(self.fragments, keep, other)
        seeds = [f.seed_mm for f in merged.fragments if f.seed_mm is not None]
        self._step(f"Merge fragment {other} into {keep}", merged, seeds, self.revision)
        return f"Merged fragment {other} into {keep}: {merged.count} fragments"

    def take_file(self, fragments: FragmentSet, revision: int | None, name: str) -> str:
        """Fragments read from a label file replace the case's (one undo step)."""
        seeds = [f.seed_mm for f in fragments.fragments if f.seed_mm is not None]
        self._step(f"Open fragments {name}", fragments, seeds, revision)
        return f"{fragments.count} fragments from {name}: {fragments.summary()}"

    def _check_index(self, index: int) -> None:
        if not 1 <= index <= len(self.seeds):
            raise SegmentationError(f"there is no seed {index}; the seeds are 1 to {len(self.seeds)}")

    # --- history ---------------------------------------------------------------------------------
    def _step(self, description: str, result: FragmentSet | None, seeds: list, revision: int | None) -> None:
        old = self.fragments.labels if self.fragments is not None else None
        new = result.labels if result is not None else None
        for labels in (old, new):
            if labels is not None:
                self._grid = labels.shape
        box, shape, packed = _xor(old, new)
        self._undo.append(
            FragmentStep(
                description, box, shape, packed, _table_only(self.fragments), _table_only(result),
                tuple(self.seeds), tuple(seeds),
            )
        )  # fmt: skip
        del self._undo[:-MAX_STEPS]
        self._redo.clear()
        self.fragments, self.seeds, self.revision = result, list(seeds), revision

    def undo(self) -> str:
        """Undo the last fragment step; what it was."""
        if not self._undo:
            return "Nothing to undo in the fragments"
        step = self._undo.pop()
        self._apply(step, step.before, step.seeds_before)
        self._redo.append(step)
        return f"Undid: {step.description}"

    def redo(self) -> str:
        """Redo the last undone fragment step."""
        if not self._redo:
            return "Nothing to redo in the fragments"
        step = self._redo.pop()
        self._apply(step, step.after, step.seeds_after)
        self._undo.append(step)
        return f"Redid: {step.description}"

    def _apply(self, step: FragmentStep, table: FragmentSet | None, seeds: tuple) -> None:
        labels = self.fragments.labels.copy() if self.fragments is not None else None
        if step.box is not None:
            xor = np.frombuffer(zlib.decompress(step.packed), dtype=np.uint8).reshape(step.shape)
            if labels is None:
                assert self._grid is not None
                labels = np.zeros(self._grid, dtype=np.uint8)
            labels[step.box] ^= xor
        if table is None or labels is None or not labels.any():
            self.fragments = None
        else:
            self.fragments = FragmentSet(labels, list(table.fragments), table.method, dict(table.timings_s))
        self.seeds = list(seeds)


def _table_only(fs: FragmentSet | None) -> FragmentSet | None:
    if fs is None:
        return None
    return FragmentSet(np.zeros(0, dtype=np.uint8), list(fs.fragments), fs.method, dict(fs.timings_s))


def _xor(old: np.ndarray | None, new: np.ndarray | None):
    """(box, shape, zlib bytes) of old ^ new; an absent side counts as all zeros."""
    if old is None and new is None:
        return None, (0,), b""
    ref = new if new is not None else old
    assert ref is not None
    a = old if old is not None else np.zeros_like(ref)
    b = new if new is not None else np.zeros_like(ref)
    xor = np.bitwise_xor(a, b)
    box = _bounding_box(xor != 0)
    if box is None:
        return None, (0,), b""
    patch = np.ascontiguousarray(xor[box])
    return box, patch.shape, zlib.compress(patch.tobytes(), 1)
