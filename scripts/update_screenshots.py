"""Make the screenshots of docs/screenshots (README, docs/first-case.md) from a real-sized case.

    make screenshots                                    # the lines below, under Xvfb
    .venv/bin/python scripts/update_screenshots.py      # the sample case, every step -> docs/screenshots
    .venv/bin/python scripts/update_screenshots.py --ct ../shared/data/pelvic-fracture-001/001_RI.nii.gz \\
        --out out/screenshots-real                      # a real CT: Load and Segment only, never committed
    .venv/bin/python scripts/update_screenshots.py --from-tests   # the GUI tests' pictures instead

The real window, at a fixed size, walks one case: the full-size synthetic hemipelvis (the sample case
at its real size, 240 x 240 x 228 voxels at 0.75 mm) is loaded, thresholded and separated, filtered
with the paper's parameters, estimated and sliced with CuraEngine, sent to the simulated Ultimaker 2+
(``um2sim://``) and validated against a simulated scan of the print. Each step's picture is the window
only, reduced to 256 colours. The filter and the slicer take minutes on a laptop-class machine.
Without a DISPLAY a virtual one (Xvfb) is started. Settings, job record and recent files go to a
temporary ACETADESK_HOME, so the pictures show a first start and the user's own stay untouched.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "tests" / "_artifacts" / "screenshots"
TARGET = ROOT / "docs" / "screenshots"
WINDOW_PX = (1280, 820)
"""The window's size: small enough that its text stays readable at README width (about 880 px)."""
SCREEN_PX = (1600, 1000)

SHOWN_FROM_TESTS = (
    "01_load",
    "03_threshold_preview",
    "07_filter_verification",
    "08_estimate_bed",
    "10_print_room_paused",
    "18_validate_registered",
)
PHANTOM_SHOTS = (
    "01_load",
    "02_segment_threshold",
    "03_filter_verification",
    "04_print_estimate_bed",
    "05_print_room",
    "06_validate",
)
REAL_CT_SHOTS = ("01_load", "02_segment_threshold")
SIMULATED_PRINTER = "shots"
ESTIMATE_TIMEOUT_S = 3 * 3600
"""A bound, not a wait: on a quiet 2-core machine the sample case's shell estimate took 51 s, the other
poses and the unfiltered comparison 217 s more (2026-12-18); a loaded machine takes several times that."""


def save_small(image: Image.Image, path: Path) -> None:
    """Save as a 256-colour PNG (the repository stays small; screenshots have few colours)."""
    rgb = image.convert("RGB")
    small = rgb.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    small.save(path, optimize=True)
    print(f"{path.name}: {image.width} x {image.height}, {path.stat().st_size // 1024} kB", flush=True)


def copy_from_tests(out: Path) -> int:
    """The older way: the pictures the GUI tests left in tests/_artifacts/screenshots."""
    missing = [n for n in SHOWN_FROM_TESTS if not (SOURCE / f"{n}.png").is_file()]
    if missing:
        names = ", ".join(missing)
        print(f"not in {SOURCE}: {names}; run the GUI tests first (pytest tests/ui)", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    for name in SHOWN_FROM_TESTS:
        save_small(Image.open(SOURCE / f"{name}.png"), out / f"{name}.png")
    return 0


class Shooter:
    """The real main window at a fixed size, with waits that process events and deadlines."""

    def __init__(self, out: Path) -> None:
        from acetadesk.ui.app import make_app
        from acetadesk.ui.main_window import MainWindow

        self.out = out
        self.seen_messages = 0
        self.app = make_app()
        self.w = MainWindow()
        self.c = self.w.c
        from PySide6.QtCore import Qt

        self.w.setWindowState(Qt.WindowState.WindowNoState)  # a fixed size, not the first start's maximised
        self.w.resize(*WINDOW_PX)
        self.w.move(0, 0)
        self.w.show()
        self.wait(lambda: self.w.isVisible() and self.w.width() == WINDOW_PX[0], 20, "the window")

    def pump(self, seconds: float) -> None:
        """Let the window work for a while (painting, the 3D view catching up)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.app.processEvents()
            time.sleep(0.02)

    def wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Process events until `done()`; fail naming `what` after `timeout_s` or on a message box."""
        start = time.monotonic()
        deadline = start + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout_s:.0f} s for {what}")
            self.check_messages()
            self.app.processEvents()
            time.sleep(0.02)
        self.check_messages()
        print(f"  {what}: {time.monotonic() - start:.1f} s", flush=True)

    def check_messages(self) -> None:
        """A message shown is something the pictures must not hide: stop with it."""
        if len(self.w.messages) > self.seen_messages:
            title, text = self.w.messages[-1]
            self.seen_messages = len(self.w.messages)
            if "ready" not in title.lower():
                raise RuntimeError(f"the window said: {title}: {text}")

    def shot(self, name: str) -> Path:
        """The window (3D view included) as NAME.png in the output folder."""
        from PySide6.QtWidgets import QApplication

        self.w.raise_()
        self.pump(0.4)
        self.w.view3d.plotter.render()
        self.pump(0.3)
        grab = QApplication.primaryScreen().grabWindow(self.w.winId())
        raw = Path(tempfile.mkdtemp()) / f"{name}.png"
        if not grab.save(str(raw)):
            raise RuntimeError(f"could not save {raw}")
        path = self.out / f"{name}.png"
        save_small(Image.open(raw), path)
        return path

    def close(self) -> None:
        """Close for good: jobs, printer connection and 3D plotter."""
        w = self.w
        w._closing_ok = True
        w.close()
        w.printing.shutdown()
        w.view3d.close_plotter()
        self.pump(0.2)


def load_and_segment(s: Shooter, path: Path, lower_hu: float) -> None:
    """Load: slices and the CT's bone in 3D; Segment: the live threshold preview."""
    c, w = s.c, s.w
    c.open_path(path)
    s.wait(lambda: c.volume is not None and not c.busy, 300, "the CT to load")
    s.wait(lambda: w.view3d.plotter.actors.get("ct_preview") is not None, 300, "the CT's bone in 3D")
    w.go_to("load")  # the series found and what was loaded, beside the slices and the bone
    s.shot("01_load")
    w.go_to("segment")
    seg = w.panels["segment"]
    seg.lower.slider.setValue(int(lower_hu) + 10)  # as a drag of the slider does: the preview follows
    seg.lower.slider.setValue(int(lower_hu))
    s.wait(lambda: c.display.preview and c.display.lower_hu == int(lower_hu), 30, "the threshold preview")
    s.pump(1.0)
    s.shot("02_segment_threshold")


def scan_of_print(shell, folder: Path) -> Path:
    """A simulated surface scan of the printed shell: 0.6% larger (as a print that did not shrink as
    the profile expects: up to about 0.6 mm at the ends, so the map has colours), 0.1 mm noise,
    moved 2 mm and turned 3 degrees."""
    import numpy as np

    scan = shell.copy()
    rng = np.random.default_rng(4)
    centre = np.asarray(scan.center)
    scan.points = centre + (scan.points - centre) * 1.006 + rng.normal(0, 0.1, scan.points.shape)
    scan.rotate_z(3.0, point=scan.center, inplace=True)
    scan.translate((2.0, 0.0, 0.0), inplace=True)
    path = folder / "scan_of_print.stl"
    scan.save(path)
    return path


def phantom_case(s: Shooter, work: Path, sample: Path, with_print: bool = True) -> None:
    """Every step on the sample case at its real size (without Print and Print room: no CuraEngine)."""
    import numpy as np

    from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, PhantomGeometry

    c, w = s.c, s.w
    load_and_segment(s, sample, SAMPLE_LOWER_HU)
    seg = w.panels["segment"]
    seg.lower.spin.setValue(int(SAMPLE_LOWER_HU))
    c.edit("threshold", lower_hu=SAMPLE_LOWER_HU, upper_hu=3071)
    s.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 120, "the threshold")
    before = c.labelmap.voxel_count
    c.edit("keep_island", point_mm=SAMPLE_SEED_MM)  # the hemipelvis, without the femoral head
    s.wait(lambda: not c.busy and c.labelmap.voxel_count < before, 120, "keep the hemipelvis")

    w.go_to("filter")
    fp = w.panels["filter"]
    fp.run.click()  # the paper's parameters (0.5 mm working resolution, 0.8 mm shell)
    s.wait(lambda: not c.busy and "shell" in c.models, 1800, "the surface filter (paper parameters)")
    gap = np.asarray(PhantomGeometry().gaps[3].centre)  # through the posterior wall's fracture
    c.set_cursor(gap)
    s.wait(lambda: w.view3d.plotter.actors.get("shell") is not None, 60, "the shell in 3D")
    s.pump(1.0)
    s.shot("03_filter_verification")

    if with_print:
        print_steps(s)
    w.go_to("validate")
    panel = w.panels["validate"]
    panel.path.setText(str(scan_of_print(c.models["shell"], work)))
    panel.run.click()
    s.wait(lambda: not c.busy and panel.result is not None, 900, "the validation")
    from PySide6.QtWidgets import QScrollArea

    scroll = panel.hist.parent()
    while scroll is not None and not isinstance(scroll, QScrollArea):
        scroll = scroll.parent()
    if scroll is not None:  # the numbers and the histogram, at the panel's foot
        s.pump(0.5)
        bar = scroll.verticalScrollBar()
        bar.setValue(bar.maximum())
    s.pump(1.0)
    s.shot("06_validate")


def print_steps(s: Shooter) -> None:
    """Print: the estimate and the bed; Print room: a job under way on the simulated printer."""
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig

    w = s.w
    w.go_to("print")
    pp, pr = w.panels["print"], w.printing
    pp.estimate.click()
    s.wait(lambda: not pr.busy and bool(pr.estimates), ESTIMATE_TIMEOUT_S, "CuraEngine: the shell")
    # the other poses and the unfiltered comparison follow in the background: the table shows both
    both = lambda: "segmentation" in pr.estimates and not pr.comparison_jobs.busy  # noqa: E731
    s.wait(both, ESTIMATE_TIMEOUT_S, "CuraEngine: other poses and the unfiltered model")
    pp.bed.click()
    s.wait(lambda: w.view3d.plotter.actors.get("placed") is not None, 60, "the shell on the bed")
    s.shot("04_print_estimate_bed")

    pp.slice.click()
    s.wait(lambda: not pr.busy and pr.sliced is not None, ESTIMATE_TIMEOUT_S, "CuraEngine: G-code")
    # a printer that heats and moves 20 times faster than the real one, on a fast simulated wire
    fast = SimulatorConfig(time_scale=0.05, baudrate=4_000_000, reset_time_s=0.05)
    SimulatedUM2(fast, name=SIMULATED_PRINTER)
    pp.port.setEditText(f"um2sim://{SIMULATED_PRINTER}")
    pp.connect.click()
    s.wait(lambda: pr.printer_state == "ready", 60, "the simulated printer to connect")
    pp.send.click()
    s.wait(lambda: pr.printer_state == "printing", 30, "the print to start")
    w.go_to("room")
    # some layers laid (the simulated printer moves 20 times faster): the plot, the layer, the percentage
    under_way = lambda: pr.job_progress is not None and (pr.job_progress.layer or 0) >= 8  # noqa: E731
    s.wait(under_way, 600, "the print to be under way")
    s.pump(1.5)
    s.shot("05_print_room")
    pr.cancel_print()
    s.wait(lambda: not pr.printing, 60, "the print to be cancelled")


def start_display() -> object | None:
    """A virtual X display when there is none (Xvfb through pyvirtualdisplay, as pytest-xvfb uses)."""
    if os.environ.get("DISPLAY"):
        return None
    from pyvirtualdisplay import Display

    display = Display(visible=False, size=SCREEN_PX, color_depth=24)
    display.start()
    return display


def main(argv: list[str] | None = None) -> int:
    """Make the screenshots; exit 1 naming the step that failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=TARGET, help="output folder (default docs/screenshots)")
    parser.add_argument("--ct", type=Path, help="a real CT instead of the sample case: Load and Segment only")
    parser.add_argument("--lower-hu", type=float, default=250.0, help="threshold for --ct (default 250)")
    parser.add_argument("--from-tests", action="store_true", help="copy the GUI tests' pictures instead")
    parser.add_argument(
        "--no-print", action="store_true", help="skip Print and Print room (CuraEngine at full size is slow)"
    )
    args = parser.parse_args(argv)
    if args.from_tests:
        return copy_from_tests(args.out)
    if args.ct is not None and not args.ct.exists():
        print(f"no such CT: {args.ct}", file=sys.stderr)
        return 1

    from acetadesk.printing.slicing import cura_resources
    from acetadesk.sample.phantom import sample_case_dir

    sample = None if args.ct is not None else sample_case_dir()  # the user's cached copy, made once
    try:
        cura = cura_resources.find_cura_resources()
    except cura_resources.CuraResourcesMissing:
        cura = None
    work = Path(tempfile.mkdtemp(prefix="acetadesk-shots-"))
    os.environ["ACETADESK_HOME"] = str(work / "home")
    if cura is not None:
        os.environ.setdefault("ACETADESK_CURA_RESOURCES", str(cura))
    args.out.mkdir(parents=True, exist_ok=True)
    display = start_display()
    started = time.monotonic()
    shooter = None
    try:
        shooter = Shooter(args.out)
        if args.ct is not None:
            load_and_segment(shooter, args.ct, args.lower_hu)
        else:
            phantom_case(shooter, work, sample, with_print=not args.no_print)
    except (TimeoutError, RuntimeError) as exc:
        print(f"update_screenshots: {exc}", file=sys.stderr)
        return 1
    finally:
        if shooter is not None:
            shooter.close()
        if display is not None:
            display.stop()
    print(f"done in {time.monotonic() - started:.0f} s: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
