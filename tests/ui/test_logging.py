"""The window's log file: the program's records and the libraries' (pydicom, warnings) land in it."""

from __future__ import annotations

import logging
import uuid
import warnings


def test_library_logs_go_to_the_windows_log_file_not_the_terminal():
    from acetadesk.ui import app

    app.setup_logging()
    probe = f"probe {uuid.uuid4().hex}"
    logging.getLogger("pydicom").warning("%s from pydicom", probe)
    assert logging.getLogger("pydicom").propagate is False  # not on the terminal's handler
    app._handler.flush()  # type: ignore[union-attr]
    assert f"{probe} from pydicom" in app.log_file().read_text(encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning(UserWarning(f"{probe} warned"), UserWarning, "/x/pydicom/filereader.py", 1)
    app._handler.flush()  # type: ignore[union-attr]
    assert f"{probe} warned" in app.log_file().read_text(encoding="utf-8")
