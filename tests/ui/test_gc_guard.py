"""The GUI-thread collector: off while the Qt application runs, Python's own again afterwards."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.gui]


@pytest.mark.timeout(30)
def test_the_guard_collects_on_the_gui_thread_when_a_threshold_is_passed(qapp):
    from acetadesk.ui.gc_guard import GuiGarbageCollector

    old_threshold, was_enabled = gc.get_threshold(), gc.isenabled()
    gc.enable()
    guard = GuiGarbageCollector(interval_ms=10_000)
    try:
        assert not gc.isenabled()
        gc.set_threshold(10, 1_000, 1_000)
        gc.collect()
        assert guard.check() == -1  # nothing allocated since: nothing to do
        garbage = [[] for _ in range(50)]
        assert guard.check() == 0
        del garbage
    finally:
        guard.stop()
        gc.set_threshold(*old_threshold)
        guard.deleteLater()
    assert gc.isenabled()
    if not was_enabled:
        gc.disable()


def test_the_command_line_keeps_the_automatic_collector():
    code = (
        "import gc, acetadesk.cli as cli\n"
        "cli.main(['--version'])\n"
        "import acetadesk.tasks.headless\n"
        "assert gc.isenabled(), 'the CLI switched the collector off'\n"
        "print('enabled')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "enabled" in out.stdout, out.stderr
