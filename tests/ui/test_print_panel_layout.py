"""The Print panel's buttons stay where they are while its status lines grow (issue 19: they moved
under the mouse as the estimate's note and the printer's messages got longer)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.gui]

LONG = (
    "Shell estimated on a 140,000-triangle copy of its 1,360,000 (99% within 0.03 mm); trying the "
    "shell's other poses in the background… 45%; the unfiltered comparison follows, and then the "
    "pose that prints fastest replaces this one if it is more than 1% faster than the first"
)


def test_the_print_panels_buttons_do_not_move_as_its_status_grows(window):
    d, w = window, window.w
    pp, pr = w.panels["print"], w.printing
    from acetadesk.workspace.steps import STEPS

    # shown without a shell: the layout, not the step's gate, is under test
    w.panel_stack.setCurrentIndex([k for k, _ in STEPS].index("print"))
    d.settle()
    buttons = [pp.estimate, pp.bed, pp.slice, pp.connect_button, pp.send, pp.sd]

    def where() -> list[tuple[int, int, int, int]]:
        out = []
        for b in buttons:
            top_left = b.mapTo(w, b.rect().topLeft())
            out.append((top_left.x(), top_left.y(), b.width(), b.height()))
        return out

    before = where()
    pr.room.message = "connecting to um2sim://demo…; " + LONG
    pr.printerState.emit("connecting", pr.room.message)  # (the panel refreshes its lines)
    d.settle()
    for label in (pp.reduction, pp.estimate_note, pp.fit, pp.ready):
        label.setText(LONG)
    d.settle()
    d.qtbot.wait(50)
    assert where() == before
    assert pp.estimate_note.text().endswith("…") and pp.estimate_note.toolTip() == LONG
    assert pp.printer.full_text.startswith("Printer: connecting to um2sim://demo")
    d.shot("print_panel_long_status")
