"""The status line after the filter says when the shell does not cover the bone (issue 19)."""

from __future__ import annotations

from acetadesk.workspace.work import MadeShell


def test_the_status_line_says_when_the_shell_misses_bone():
    shell = {"vertices": 1234, "volume_mm3": 5600.0}
    good = MadeShell({}, None, {"shell": shell, "coverage": {"uncovered_share": 0.01, "poor": False}}, {})
    assert good.summary(12.0) == "Shell ready: 1,234 vertices, 5.6 cm³ in 12 s"
    poor = MadeShell({}, None, {"shell": shell, "coverage": {"uncovered_share": 0.34, "poor": True}}, {})
    assert poor.summary(12.0).endswith("it does not cover 34% of the bone (see the Filter step)")
