"""The PACS settings and the listener for one window (Qt signals around `acetadesk.pacs`).

The listener runs in pynetdicom's threads; each series it reports reaches the window as the
`seriesReceived` signal, which Qt queues onto the UI thread. Received and retrieved series share one
folder (`pacs.cache.cache_root`), so a C-MOVE answered into the running listener lands where the
dialog looks for it.
"""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QObject, Signal

from acetadesk.base.errors import PacsError
from acetadesk.pacs.cache import cache_root
from acetadesk.pacs.listener import Listener, ReceivedSeries
from acetadesk.pacs.nodes import PacsSettings, TlsFiles, load_settings, save_settings

log = logging.getLogger(__name__)


class PacsService(QObject):
    """Settings, the cache folder and the listener of the window."""

    seriesReceived = Signal(object)  # ReceivedSeries, delivered on the UI thread
    listenerChanged = Signal()
    settingsChanged = Signal()

    def __init__(self, parent: QObject | None = None, cache: Path | None = None) -> None:
        super().__init__(parent)
        self.settings_error = ""
        try:
            self.settings = load_settings()
        except PacsError as exc:  # a damaged file: the defaults, and the reason on screen
            self.settings, self.settings_error = PacsSettings(), str(exc)
        self.cache = Path(cache) if cache is not None else cache_root()
        self.listener: Listener | None = None

    def save(self, settings: PacsSettings) -> None:
        """Check, write and use new settings (a running listener is restarted with them)."""
        save_settings(settings)
        self.settings = settings.checked()
        self.settings_error = ""
        if self.listening:
            self.stop_listener()
            self.start_listener()
        self.settingsChanged.emit()

    def tls_for(self, wanted: bool) -> TlsFiles | None:
        """The TLS files when TLS is wanted."""
        return self.settings.tls if wanted else None

    @property
    def listening(self) -> bool:
        """True while the listener runs."""
        return self.listener is not None and self.listener.running

    def start_listener(self) -> None:
        """Start receiving with the saved rules (raises PacsError with the reason)."""
        from acetadesk.pacs.store import SeriesStore

        if self.listening:
            return
        lis = self.settings.listener
        store = SeriesStore(self.cache, int(lis.max_gb * 1e9))
        self.listener = Listener(
            store,
            self.settings.our_ae,
            lis.allowed,
            lis.host,
            lis.port,
            tls=self.tls_for(lis.tls),
            on_series=self._received,
        ).start()
        self.listenerChanged.emit()

    def stop_listener(self) -> None:
        """Stop receiving."""
        if self.listener is not None:
            self.listener.stop()
            self.listener = None
            self.listenerChanged.emit()

    def status(self) -> str:
        """One line on the listener for the dialog."""
        lis = self.settings.listener
        if not self.listening:
            who = ", ".join(lis.allowed) if lis.allowed else "nobody yet (set the allowed AE titles)"
            return f"Not listening. When started: {self.settings.our_ae} on port {lis.port}, accepting {who}."
        assert self.listener is not None
        return (
            f"Listening as {self.listener.our_ae} on {self.listener.host}:{self.listener.port}, "
            f"accepting {', '.join(self.listener.allowed)}{' (TLS)' if lis.tls else ''}."
        )

    def _received(self, series: ReceivedSeries) -> None:  # pynetdicom's thread
        self.seriesReceived.emit(series)

    def start_with_window(self) -> str:
        """Start the listener when the settings ask for it; '' or why it did not start."""
        if not self.settings.listener.start_with_window:
            return ""
        try:
            self.start_listener()
        except PacsError as exc:
            log.warning("the listener did not start: %s", exc)
            return str(exc)
        return ""

    def shutdown(self) -> None:
        """The window closes: stop the listener."""
        self.stop_listener()
