"""Benchmark the one-click separation in the real window: clicks and seconds from a loaded CT to the shell.

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python bench/bench_one_click.py
    ... bench/bench_one_click.py --ct ../shared/data/pelvic-fracture-001/001_pelvis_bone_only.nii.gz

The real main window (under Xvfb) opens a whole-pelvis CT (default: the TotalSegmentator example,
abdomen and pelvis with both femoral heads in their cups). Loading is not timed: the clock starts with
the CT on screen in the View step. Then the user's clicks, each a real mouse click (QTest) on the real
widget: Next to Segment, Apply threshold (its 250 HU default), "Patient's right/left" when the side the
window preset (the side the fracture is on, or the last one chosen) is not the one wanted,
"Separate the right/left hemipelvis", Next to Filter, "Make the shell" (the paper's parameters).
Each step's wall time runs from its click until its result is drawn (the thresholded bone or the
separated hemipelvis in 3D, the shell actor in the 3D view); the user's own thinking time between
clicks is not in it. A yes/no question the window asks would be answered yes and counted as a click.
The load average of the (shared) machine is printed before and after, and the end state is saved
as a PNG per run (``--out``) to check by eye that it shows the separated shell.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CT = ROOT.parent.parent / "shared" / "data" / "totalseg-example" / "example_ct.nii.gz"
if not DEFAULT_CT.is_file():  # run from /work/main rather than a worktree under /work/wt
    DEFAULT_CT = ROOT.parent / "shared" / "data" / "totalseg-example" / "example_ct.nii.gz"
WINDOW_PX = (1560, 960)
LOAD_TIMEOUT_S = 600.0
STEP_TIMEOUT_S = 1800.0


def load_average() -> str:
    """The 1, 5 and 15 minute load averages of the machine."""
    one, five, fifteen = os.getloadavg()
    return f"{one:.1f} / {five:.1f} / {fifteen:.1f} (1/5/15 min, {os.cpu_count()} cores)"


class Bench:
    """One real main window, its clicks counted and timed."""

    def __init__(self) -> None:
        from PySide6.QtCore import Qt

        from acetadesk.ui.app import make_app
        from acetadesk.ui.main_window import MainWindow

        self.app = make_app()
        self.w = MainWindow()
        self.c = self.w.c
        self.questions: list[str] = []
        self.w.confirm = self._confirm  # a question is answered yes (and costs the user a click)
        self.w.setWindowState(Qt.WindowState.WindowNoState)
        self.w.resize(*WINDOW_PX)
        self.w.move(0, 0)
        self.w.show()
        self.wait(lambda: self.w.isVisible() and self.w.width() == WINDOW_PX[0], 30, "the window")
        self.clicks = 0
        self.steps: list[tuple[str, float]] = []

    def _confirm(self, title: str, question: str) -> bool:
        self.questions.append(f"{title}: {question}")
        self.clicks += 1
        return True

    def wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Process events until `done()`; stop naming `what` after the deadline or on an error shown."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout_s:.0f} s for {what}; messages: {self.w.messages}")
            self.check_messages()
            self.app.processEvents()
            time.sleep(0.01)
        self.check_messages()

    def check_messages(self) -> None:
        """A warning the window shows ends the run with its text."""
        for title, text in self.w.messages:
            if "ready" not in title.lower() and "separat" not in title.lower():
                raise RuntimeError(f"the window said: {title}: {text}")

    def click(self, widget, what: str, done: Callable[[], bool]) -> float:
        """A real left click on `widget`, then wait until `done()`: the seconds it took."""
        from PySide6.QtCore import Qt
        from PySide6.QtTest import QTest

        if not (widget.isVisible() and widget.isEnabled()):
            raise RuntimeError(f"{what}: the widget {widget.objectName()!r} is not visible and enabled")
        start = time.monotonic()
        QTest.mouseClick(widget, Qt.MouseButton.LeftButton)
        self.clicks += 1
        self.wait(done, STEP_TIMEOUT_S, what)
        took = time.monotonic() - start
        self.steps.append((what, took))
        print(f"  click {self.clicks}: {what}: {took:.1f} s", flush=True)
        return took

    def drawn(self) -> bool:
        """No job runs and the 3D view shows the current segmentation."""
        lm = self.c.labelmap
        return (
            not self.c.busy
            and lm is not None
            and lm.voxel_count > 0
            and self.c.ws.surface_revision == lm.revision
            and not self.c.previews.busy
        )

    def shot(self, path: Path) -> None:
        """The window (3D view included) as a PNG."""
        from PySide6.QtWidgets import QApplication

        self.w.raise_()
        self.pump(0.4)
        self.w.view3d.plotter.render()
        self.pump(0.3)
        grab = QApplication.primaryScreen().grabWindow(self.w.winId())
        if not grab.save(str(path)):
            raise RuntimeError(f"could not save {path}")

    def pump(self, seconds: float) -> None:
        """Let the window paint for a while."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.app.processEvents()
            time.sleep(0.02)

    def close(self) -> None:
        """Close for good: jobs, printer connection and 3D plotter."""
        w = self.w
        w._closing_ok = True
        w.close()
        w.printing.shutdown()
        w.view3d.close_plotter()
        self.pump(0.2)
        w.deleteLater()
        self.pump(0.2)


def run_side(ct: Path, side: str, out: Path) -> dict:
    """Load `ct` (not timed), then click from the View step to the shell in 3D for `side`."""
    from PySide6.QtWidgets import QPushButton, QRadioButton

    os.environ["ACETADESK_HOME"] = tempfile.mkdtemp(prefix="acetadesk_home_")  # each run a first start
    b = Bench()
    w, c = b.w, b.c
    try:
        start = time.monotonic()
        c.open_path(ct)
        b.wait(lambda: c.volume is not None and not c.busy and w.step == "view", LOAD_TIMEOUT_S, "the CT")
        b.wait(lambda: w.view3d.plotter.actors.get("ct_preview") is not None, LOAD_TIMEOUT_S, "the bone")
        shape = c.volume.array.shape[::-1]
        print(f"  loaded {shape} voxels in {time.monotonic() - start:.1f} s (not counted)", flush=True)
        seg = w.panels["segment"]
        filt = w.panels["filter"]
        t0 = time.monotonic()
        b.click(w.next, "Next: Segment", lambda: w.step == "segment")
        if seg.lower.value() != 250:
            raise RuntimeError(f"the lower threshold's default is {seg.lower.value()} HU, not 250 HU")
        apply = seg.findChild(QPushButton, "button_apply_threshold")
        thresholded_drawn = lambda: b.drawn() and "Threshold" in c.labelmap.history()[-1]  # noqa: E731
        b.click(apply, "Apply threshold (250 HU)", thresholded_drawn)
        thresholded = c.labelmap.voxel_count
        wanted = f"Separate the {side} hemipelvis"
        preset = seg.separate.text()
        radio = seg.findChild(QRadioButton, f"separate_side_{side}")
        if not radio.isChecked():  # the window presets a side (the one the fracture is on): change it
            b.click(radio, f"Patient's {side} (preset: {preset!r})", lambda: seg.separate.text() == wanted)
        if seg.separate.text() != wanted:
            raise RuntimeError(f"the button says {seg.separate.text()!r}, not {wanted!r}")
        separate = seg.findChild(QPushButton, "button_separate")
        b.click(
            separate,
            wanted,
            lambda: b.drawn() and bool(seg.part_rows) and c.ws.separation is not None,
        )
        if c.labelmap.history()[-1] != wanted:
            raise RuntimeError(f"the last edit is {c.labelmap.history()[-1]!r}, not {wanted!r}")
        parts = {n: p.volume_cm3 for n, p in c.ws.separation.parts.items()}
        kept = c.labelmap.voxel_count
        b.click(w.next, "Next: Filter", lambda: w.step == "filter")
        run = filt.findChild(QPushButton, "button_run_filter")
        b.click(
            run,
            "Make the shell",
            lambda: not c.busy and "shell" in c.models and w.view3d.plotter.actors.get("shell") is not None,
        )
        total = time.monotonic() - t0
        shell = c.models["shell"]
        picture = out / f"one_click_{ct.name.split('.')[0]}_{side}.png"
        b.shot(picture)
        removed = ", ".join(f"{n} {v:,.0f} cm³" for n, v in parts.items())
        print(f"  thresholded {thresholded:,} voxels, kept {kept:,}; removed: {removed}")
        print(f"  shell: {shell.n_points:,} points, {shell.n_cells:,} faces; picture: {picture}")
        if b.questions:
            print(f"  questions answered yes: {b.questions}")
        print(f"  {side}: {b.clicks} clicks, {total:.1f} s from the first click to the shell shown")
        return {"side": side, "clicks": b.clicks, "total_s": total, "steps": b.steps}
    finally:
        b.close()


def main(argv: list[str] | None = None) -> int:
    """Run each side on each CT and print the clicks and seconds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ct", type=Path, action="append", help="a whole-pelvis CT (repeatable)")
    parser.add_argument("--side", choices=("right", "left"), action="append", help="default: both")
    parser.add_argument("--out", type=Path, default=None, help="folder for the end-state pictures")
    args = parser.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print('no DISPLAY: run under xvfb-run -a -s "-screen 0 1600x1000x24"', file=sys.stderr)
        return 2
    cts = args.ct or [DEFAULT_CT]
    for ct in cts:
        if not ct.is_file():
            print(f"{ct} is not a file: give a CT volume (.nii.gz, .nrrd, .mha) with --ct", file=sys.stderr)
            return 2
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_one_click_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"load average before: {load_average()}", flush=True)
    results = []
    for ct in cts:
        for side in args.side or ("right", "left"):
            print(f"{ct.name}, {side} side:", flush=True)
            results.append((ct.name, run_side(ct, side, out)))
    print(f"load average after: {load_average()}")
    for name, r in results:
        steps = "; ".join(f"{what} {s:.1f} s" for what, s in r["steps"])
        print(f"{name} {r['side']}: {r['clicks']} clicks, {r['total_s']:.1f} s ({steps})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
