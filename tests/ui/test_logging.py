"""The window's log file: the libraries' records (pydicom...) land in it, not on the terminal."""

from __future__ import annotations

import logging
import uuid


def test_library_logs_go_to_the_windows_log_file_not_the_terminal():
    from acetadesk.ui import app

    app.setup_logging()
    probe = f"probe {uuid.uuid4().hex}"
    logging.getLogger("pydicom").warning("%s from pydicom", probe)
    assert logging.getLogger("pydicom").propagate is False  # not on the terminal's handler
    app._handler.flush()  # type: ignore[union-attr]
    assert f"{probe} from pydicom" in app.log_file().read_text(encoding="utf-8")
