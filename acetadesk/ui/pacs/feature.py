"""The window's PACS parts in one object, made when first needed (the window only wires it in).

pynetdicom and the dialog are imported on first use, so a window that never talks to a PACS does
not pay for them at start-up; the listener starts with the window only when the settings ask.
"""

from __future__ import annotations

from typing import Any


class PacsFeature:
    """The PACS service and the "From PACS" dialog of one main window."""

    def __init__(self, window: Any) -> None:
        self.window = window
        self._service: Any = None
        self.dialog: Any = None

    @property
    def service(self) -> Any:
        """The window's `PacsService` (settings and listener)."""
        if self._service is None:
            from acetadesk.ui.pacs.service import PacsService

            self._service = PacsService(self.window)
        return self._service

    def start_listener_if_asked(self) -> None:
        """At start-up: the listener, when the saved settings say so (a problem goes to the status bar)."""
        from acetadesk.pacs.nodes import settings_path

        if not settings_path().is_file():  # nothing set up, nothing to start
            return
        problem = self.service.start_with_window()
        if problem:
            self.window.statusBar().showMessage(f"The DICOM listener did not start: {problem}", 15000)

    def open_dialog(self) -> None:
        """Show the "From PACS" dialog (made the first time)."""
        if self.dialog is None:
            from acetadesk.ui.pacs.dialog import PacsDialog

            self.dialog = PacsDialog(self.window.c, self.service, self.window)
        self.dialog.show()
        self.dialog.raise_()
        self.dialog.activateWindow()

    def shutdown(self) -> None:
        """The window closes: the dialog's jobs and the listener stop."""
        if self.dialog is not None:
            self.dialog.shutdown()
        if self._service is not None:
            self._service.shutdown()
