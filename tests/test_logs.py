"""The program's log file set-up, without Qt (`acetadesk.base.logs`): once per process, libraries included."""

from __future__ import annotations

import logging
import subprocess
import sys
import uuid


def test_setup_logging_writes_the_programs_and_the_libraries_records_once():
    from acetadesk.base import logs

    handler = logs.setup_logging()
    assert logs.setup_logging() is handler  # once per process
    assert logging.getLogger("acetadesk").handlers.count(handler) == 1
    probe = uuid.uuid4().hex
    logging.getLogger("acetadesk.test").info("program %s", probe)
    logging.getLogger("pydicom").warning("library %s", probe)
    handler.flush()
    text = logs.log_file().read_text(encoding="utf-8")
    assert f"program {probe}" in text and f"library {probe}" in text


def test_the_log_set_up_imports_no_qt():
    code = "import sys, acetadesk.base.logs; sys.exit(any(m.startswith('PySide6') for m in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
