"""The program's log files, without Qt: where they are and how a session writes them.

The window logs to `<user data>/logs/acetadesk-ui.log` (rotated at 2 MB); the libraries' loggers and
warnings (pydicom, ITK, ...) go there too, never to the terminal (`library_logs.route_library_logs`).
No patient data is ever logged. The window (`ui/app.py`) and the command line can both use it.
"""

from __future__ import annotations

import logging
import logging.handlers
from pathlib import Path

from acetadesk.base.paths import user_data_dir

LOG_MAX_BYTES = 2_000_000
LOG_BACKUPS = 3
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

_handlers: dict[str, logging.handlers.RotatingFileHandler] = {}


def log_file(name: str = "acetadesk-ui") -> Path:
    """The log file called `name` (its folder is made; no patient data is ever logged): the one this
    process writes once `setup_logging(name)` has run, wherever the user's folders point since."""
    handler = _handlers.get(name)
    if handler is not None:
        return Path(handler.baseFilename)
    folder = user_data_dir() / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}.log"


def setup_logging(name: str = "acetadesk-ui", level: int = logging.INFO) -> logging.Handler:
    """Log the program's records from `level` up, and the libraries' records, to `log_file(name)`
    (rotated); once per name and process. Returns the handler."""
    handler = _handlers.get(name)
    if handler is not None:
        return handler
    handler = logging.handlers.RotatingFileHandler(
        log_file(name), maxBytes=LOG_MAX_BYTES, backupCount=LOG_BACKUPS, encoding="utf-8"
    )
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    handler.setLevel(level)
    logging.getLogger("acetadesk").addHandler(handler)
    logging.getLogger("acetadesk").setLevel(level)
    from acetadesk.base.library_logs import route_library_logs

    route_library_logs(handler)
    _handlers[name] = handler
    return handler
