"""The Segment step's "Fragments" box: seed each fracture fragment (or Propose), merge, delete a seed, undo.

The seed tool is the `fragment_seed` tool (a click on a slice or on the bone in 3D); the other
actions call the workspace's `FragmentSession` in jobs. After every change the fragments' coarse
3D surfaces are made in the same job and `fragmentsChanged` tells the views to colour them.
"""

from __future__ import annotations

from PySide6.QtGui import QColor
from PySide6.QtWidgets import QListWidget, QListWidgetItem, QSpinBox, QWidget

from acetadesk.ui.widgets import button, group, note, row


def fragment_surfaces(fragments, volume, task) -> dict[int, object]:
    """Coarse 3D surfaces of every fragment, by label."""
    from acetadesk.surface.preview import preview_surface

    out = {}
    for n, f in enumerate(fragments.fragments if fragments is not None else []):
        task.progress("3D view of the fragments", n / max(fragments.count, 1))
        out[f.label] = preview_surface(fragments.labels == f.label, volume)
    return out


class FragmentsSection:
    """The Fragments group box and its actions (`box` is the widget to place)."""

    def __init__(self, controller, seed_tool_button: QWidget) -> None:
        self.c = controller
        self.surfaces: dict[int, object] = {}
        self._shown = None  # the FragmentSet the views show
        self.box, bl = group(
            "Fragments",
            "Split the bone into its fracture fragments: one seed per fragment; the cut runs "
            "through the thin contact between them",
        )
        self.box.setObjectName("box_fragments")
        self.propose = button("Propose", "Propose fragments without seeds", name="button_fragments_propose")
        self.undo = button("Undo", "Undo the last fragment step", name="button_fragments_undo")
        self.redo = button("Redo", "Redo the fragment step", name="button_fragments_redo")
        bl.addWidget(row(seed_tool_button, self.propose, self.undo, self.redo))
        self.list = QListWidget()
        self.list.setObjectName("fragments_list")
        self.list.setMaximumHeight(96)
        bl.addWidget(self.list)
        self.first = QSpinBox(minimum=1, maximum=20)
        self.second = QSpinBox(minimum=1, maximum=20, value=2)
        self.merge = button(
            "Merge", "Merge the second fragment into the first", name="button_fragments_merge"
        )
        self.delete = button("Delete seed", "Delete the first number's seed", name="button_fragments_delete")
        bl.addWidget(row(self.first, self.second, self.merge, self.delete, stretch=True))
        bl.addWidget(note("Click a seed on each fragment (slices or 3D); the colours follow at once."))
        self.propose.clicked.connect(lambda: self._run("Propose fragments", self._do_propose))
        self.merge.clicked.connect(lambda: self._run("Merge fragments", self._do_merge))
        self.delete.clicked.connect(lambda: self._run("Delete seed", self._do_delete))
        self.undo.clicked.connect(
            lambda: self._run("Undo fragment step", lambda _t: self.c.ws.fragments.undo())
        )
        self.redo.clicked.connect(
            lambda: self._run("Redo fragment step", lambda _t: self.c.ws.fragments.redo())
        )
        controller.stepDone.connect(self._maybe_changed)
        controller.volumeChanged.connect(self._maybe_changed)
        controller.caseChanged.connect(self._maybe_changed)
        controller.busyChanged.connect(self.refresh)

    # --- actions ---------------------------------------------------------------------------------
    def _do_propose(self, task):
        return self.c.ws.fragments.propose(self.c.labelmap, task)

    def _do_merge(self, _task):
        return self.c.ws.fragments.merge(self.first.value(), self.second.value())

    def _do_delete(self, task):
        return self.c.ws.fragments.delete_seed(self.c.labelmap, self.first.value(), task)

    def _run(self, title: str, action) -> None:
        if self.c.labelmap is None or self.c.working:
            return
        volume = self.c.volume

        def job(task):
            message = action(task)
            fs = self.c.ws.fragments.fragments
            return message, fs, fragment_surfaces(fs, volume, task)

        self.c.run_job(title, job, self._done)

    def _done(self, result) -> None:
        message, fs, surfaces = result
        self._show(fs, surfaces)
        self.c.status.emit(message)
        self.c.schedule_autosave()

    def _maybe_changed(self, *_args) -> None:
        """After a seed click (an edit of the segment step) or a reopened case: new colours."""
        fs = self.c.ws.fragments.fragments
        if fs is self._shown:
            self.refresh()
            return
        volume = self.c.volume
        if fs is None or volume is None:
            self._show(None, {})
            return
        self.c.run_job("3D view of the fragments", lambda task: fragment_surfaces(fs, volume, task),
                       lambda surfaces: self._show(fs, surfaces))  # fmt: skip

    def _show(self, fs, surfaces) -> None:
        self._shown = fs
        self.surfaces = surfaces
        self.c.fragment_surfaces = surfaces
        self.refresh()
        self.c.fragmentsChanged.emit()

    # --- mirror ----------------------------------------------------------------------------------
    def refresh(self, *_args) -> None:
        """The fragments' list (colour, name, volume) and which actions can run."""
        session = self.c.ws.fragments
        fs = session.fragments
        busy = self.c.working
        self.list.clear()
        for f in fs.fragments if fs is not None else []:
            item = QListWidgetItem(f"{f.label}  {f.name}: {f.volume_cm3:.1f} cm³")
            item.setBackground(QColor(*f.colour).lighter(140))
            self.list.addItem(item)
        if fs is not None and session.stale(self.c.labelmap):
            self.list.addItem("(the segmentation changed: seed again to update)")
        has = self.c.labelmap is not None and self.c.labelmap.voxel_count > 0
        self.propose.setEnabled(has and not busy)
        self.merge.setEnabled(fs is not None and fs.count >= 2 and not busy)
        self.delete.setEnabled(bool(session.seeds) and not busy)
        self.undo.setEnabled(session.can_undo and not busy)
        self.redo.setEnabled(session.can_redo and not busy)
