"""The main window's actions and menus: one table of what the user can do, with its shortcut.

Each function takes the `MainWindow` typed as the `WindowParts` it uses (main_window imports this
module, and an import back would be a cycle).
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtGui import QAction, QKeySequence, QShortcut

from acetadesk.ui.window_parts import WindowParts
from acetadesk.workspace.steps import STEPS
from acetadesk.workspace.tools import mouse_tools

VIEW_TOOL_KEYS = {"N": "navigate", "M": "measure"}  # the segmentation tools declare their own keys


def add_action(
    w: WindowParts,
    key: str,
    text: str,
    slot: Callable[..., object],
    shortcut: str | QKeySequence.StandardKey | list[str] | None = None,
    tip: str = "",
) -> QAction:
    """A named window action (shortcut, tip, status tip) in `w.actions_`."""
    a = QAction(text, w.window())
    a.setObjectName(f"action_{key}")
    if shortcut:
        a.setShortcuts(
            [
                QKeySequence(s)
                for s in ([shortcut] if isinstance(shortcut, str | QKeySequence.StandardKey) else shortcut)
            ]
        )
    a.setToolTip(tip or text)
    a.setStatusTip(tip or text)
    a.triggered.connect(slot)
    w.addAction(a)
    w.actions_[key] = a
    return a


def make_actions(w: WindowParts) -> None:
    """Every action of the window (menus, shortcuts, the panels' buttons share them)."""
    w.actions_ = {}
    c = w.c
    add_action(
        w,
        "open_folder",
        "Open DICOM folder...",
        w.open_folder_dialog,
        "Ctrl+O",
        "Open the CT's DICOM folder (all series are listed)",
    )
    add_action(
        w,
        "open_file",
        "Open CT file...",
        w.open_file_dialog,
        "Ctrl+Shift+O",
        "Open a NIfTI, NRRD or MHA volume, or one DICOM file of a series",
    )
    add_action(
        w,
        "open_case",
        "Open case...",
        w.open_case_dialog,
        "Ctrl+Alt+O",
        "Reopen a saved case (.acetacase folder) exactly as it was left",
    )
    add_action(
        w,
        "open_sample",
        "Open the sample case",
        c.open_sample,
        None,
        "A synthetic fractured hemipelvis (no real patient), to try every step",
    )
    add_action(
        w,
        "open_pacs",
        "From PACS...",
        lambda: w.pacs.open_dialog(),
        "Ctrl+Shift+P",
        "Search the hospital's PACS and retrieve a CT series, or open what a scanner sent",
    )
    add_action(
        w, "save", "Save case", w.save, "Ctrl+S", "Save the case (it is also autosaved after every step)"
    )
    add_action(w, "save_as", "Save case as...", w.save_as_dialog, "Ctrl+Shift+S")
    add_action(
        w,
        "export_shell",
        "Export shell (STL)...",
        w.export_shell_dialog,
        None,
        "Write the shell as an STL file for another slicer",
    )
    add_action(
        w,
        "export_fragments",
        "Export fragments (STL, 3MF)...",
        w.export_fragments_dialog,
        None,
        "The shell's fragment bodies: one STL of all and one per fragment, a folder, or a 3MF",
    )
    add_action(w, "quit", "Quit", w.close, "Ctrl+Q")
    add_action(w, "undo", "Undo", c.undo, ["Ctrl+Z"], "Undo the last segmentation edit")
    add_action(w, "redo", "Redo", c.redo, ["Ctrl+Y", "Ctrl+Shift+Z"], "Redo the last undone edit")
    add_action(w, "threshold", "Apply threshold", lambda: c.edit("threshold"), "Ctrl+T")
    add_action(w, "filter", "Make the shell", lambda: w.panels["filter"].run.click(), "Ctrl+R")
    add_action(w, "estimate", "Estimate", w.printing.estimate, "Ctrl+E")
    # the Reduce step's panel connects these to its work
    add_action(w, "reduce", "Reduce the fragments", lambda: None, None, "Register the fragments")
    add_action(w, "reduced_model", "Make the reduced model", lambda: None, None, "The printable model")
    add_action(
        w,
        "open_fragment_file",
        "Open fragment labels...",
        lambda: w.panels["reduce"].open_dialog(),
        None,
        "A fragment label volume on this CT (1 main fragment, 2..n the others) as the case's fragments",
    )
    add_action(w, "cancel", "Cancel the running task", w.escape, "Esc")
    add_action(w, "next", "Next step", w.next_step, "Ctrl+Right")
    add_action(w, "back", "Previous step", w.previous_step, "Ctrl+Left")
    add_action(
        w,
        "monitor",
        "Print-room monitor window",
        w.open_monitor,
        None,
        "A window of its own for the print-room computer",
    )
    add_action(w, "about", "About AcetaDesk", w.about, "F1")
    for i, name in enumerate(("Bone", "Soft tissue", "Full range")):
        add_action(w, f"preset_{i}", f"Window: {name}", lambda _=False, n=name: c.set_preset(n), f"F{i + 5}")
    for i, (key, _title) in enumerate(STEPS):
        add_action(w, f"step_{key}", f"Go to step {i + 1}", lambda _=False, k=key: w.go_to(k), f"Alt+{i + 1}")
    w.tool_shortcuts = []
    keys = dict(VIEW_TOOL_KEYS)
    keys.update({t.shortcut: t.name for t in mouse_tools() if t.shortcut})
    for key, tool in keys.items():
        sc = QShortcut(QKeySequence(key), w.window())
        sc.activated.connect(lambda t=tool: c.set_tool(t))
        w.tool_shortcuts.append(sc)


def make_menus(w: WindowParts) -> None:
    """File, Edit, View, Steps and Help, from the actions."""
    a = w.actions_
    m = w.menuBar().addMenu("&File")
    for key in ("open_folder", "open_pacs", "open_file", "open_case", "open_sample", "open_fragment_file"):
        m.addAction(a[key])
    w.recent_menu = m.addMenu("Recent")
    m.addSeparator()
    for key in ("save", "save_as", "export_shell", "export_fragments"):
        m.addAction(a[key])
    m.addSeparator()
    m.addAction(a["quit"])
    m = w.menuBar().addMenu("&Edit")
    for key in ("undo", "redo", "threshold"):
        m.addAction(a[key])
    m = w.menuBar().addMenu("&View")
    for i in range(3):
        m.addAction(a[f"preset_{i}"])
    m.addSeparator()
    m.addAction(a["monitor"])
    m = w.menuBar().addMenu("&Steps")
    for key, title in STEPS:
        act = a[f"step_{key}"]
        act.setText(title)
        m.addAction(act)
    m.addSeparator()
    m.addAction(a["next"])
    m.addAction(a["back"])
    m = w.menuBar().addMenu("&Help")
    m.addAction(a["about"])
