"""The 3D view's previews: the CT's bone until a segmentation exists, then the segmentation's surface.

They run on their own serial queue (never waiting behind an edit) and catch up when the label map
changed while one was computed. The results go into the workspace; `surfaceChanged` tells the view.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QObject, QTimer

from acetadesk.ui.workers import JobRunner

SURFACE_PREVIEW_DELAY_MS = 300


class Previews(QObject):
    """Keeps the workspace's coarse 3D surfaces up to date, off the UI thread."""

    def __init__(self, controller) -> None:
        super().__init__(controller)
        self.c = controller
        self.runner = JobRunner(serial=True, parent=self)
        self._timer = QTimer(self, singleShot=True, interval=SURFACE_PREVIEW_DELAY_MS)
        self._timer.timeout.connect(self.update_surface)

    def stop(self) -> None:
        """No more previews (the window closes)."""
        self._timer.stop()
        self.runner.cancel_all()

    def schedule(self) -> None:
        """Recompute the segmentation's surface soon (edits in a row make one)."""
        self._timer.start()

    def update_ct(self) -> None:
        """The CT's bone surface at the lower threshold."""
        from acetadesk.surface.preview import ct_bone_preview

        ws = self.c.ws
        vol, lower = ws.volume, ws.display.lower_hu
        if vol is None:
            return

        def done(mesh) -> None:
            if ws.volume is vol:  # not a CT that was replaced meanwhile
                ws.ct_preview, ws.ct_preview_hu = mesh, lower
                self.c.surfaceChanged.emit()

        self.c.run_job(
            "3D view of the CT", lambda t: ct_bone_preview(vol, lower), done, runner=self.runner, quiet=True
        )

    def update_surface(self) -> None:
        """The segmentation's surface now (or after the running one)."""
        from acetadesk.surface.preview import preview_surface

        ws = self.c.ws
        lm, vol = ws.labelmap, ws.volume
        if lm is None or vol is None or self.runner.busy:
            if lm is not None and self.runner.busy:
                self._timer.start()  # one is running: try again after it
            return
        revision = lm.revision

        def done(mesh) -> None:
            ws.surface_preview, ws.surface_revision = mesh, revision
            self.c.surfaceChanged.emit()
            if ws.labelmap is not None and ws.labelmap.revision != revision:
                self.schedule()

        self.c.run_job(
            "3D preview",
            lambda t: preview_surface(np.array(lm.mask), vol),
            done,
            runner=self.runner,
            quiet=True,
        )
