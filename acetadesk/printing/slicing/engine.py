"""CuraEngine, the slicer inside Ultimaker Cura: finding it, its version, and running one slice.

The engine runs as a child process (`run_engine`): its ``-p`` progress lines drive a `Task`, a
cancellation kills it and removes the half-written file, and its verbose log gives the real print
time and filament; the header it writes first holds placeholders (``;TIME:6666``), which
`fix_gcode_header` replaces with the real figures afterwards.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from acetadesk.base.errors import PrintingError
from acetadesk.base.files_atomic import atomic_output
from acetadesk.base.progress import Task
from acetadesk.printing.slicing.cura_resolver import ResolvedSettings, engine_string

log = logging.getLogger(__name__)

ENGINE_ENV = "ACETADESK_CURAENGINE"
"""Environment variable with the path of the CuraEngine executable."""

ENGINE_NAMES = ("CuraEngine", "CuraEngine.exe")

COMMON_LOCATIONS = (
    "/usr/bin/CuraEngine",
    "/usr/local/bin/CuraEngine",
    "/Applications/Ultimaker Cura.app/Contents/MacOS/CuraEngine",
    r"C:\Program Files\Ultimaker Cura 4.13.1\CuraEngine.exe",
    r"C:\Program Files\Ultimaker Cura 4.13.0\CuraEngine.exe",
)
"""Where Cura's installers put the engine, tried after the setting, the variable and PATH."""

HOW_TO_GET = (
    "CuraEngine (the slicer of Ultimaker Cura 4.13) was not found. On Debian/Ubuntu: "
    "sudo apt-get install cura-engine. On Windows or macOS install Ultimaker Cura 4.13 and point "
    f"AcetaDesk to its CuraEngine: set {ENGINE_ENV}, or 'curaengine_path' in the printing preferences"
)

VERSION_TIMEOUT_S: float = 15.0
"""Seconds to wait for ``CuraEngine help`` when asking for the version."""

KILL_WAIT_S: float = 5.0
"""Seconds to wait for a cancelled engine to exit before it is killed."""

PROGRESS_POLL_S: float = 0.1
"""How often the caller's progress/cancel is serviced while the engine runs."""


class EngineMissing(PrintingError):
    """CuraEngine is not installed or not where the settings say."""


class SlicingFailed(PrintingError):
    """CuraEngine ran but produced no usable G-code."""


BUNDLE_ENGINE_DIR = "engine"
"""Inside a PyInstaller bundle, the engine that travels with it: ``<sys._MEIPASS>/engine/CuraEngine``."""


def bundled_engine() -> Path | None:
    """The CuraEngine shipped inside this bundle (it matches the bundle's Cura definitions), or None."""
    bundle = getattr(sys, "_MEIPASS", None)
    if not bundle:
        return None
    for name in ENGINE_NAMES:
        path = Path(bundle) / BUNDLE_ENGINE_DIR / name
        if path.is_file() and os.access(path, os.X_OK):
            return path
    return None


def find_engine(explicit: str | os.PathLike[str] | None = None) -> Path:
    """CuraEngine: ``explicit``, ``ACETADESK_CURAENGINE``, the preference, the bundle's own, PATH, the
    usual places."""
    if explicit:
        path = Path(explicit).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return path
        raise EngineMissing(f"CuraEngine is not at {path}; correct the path. {HOW_TO_GET}")
    env = os.environ.get(ENGINE_ENV)
    if env:
        path = Path(env).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return path
        raise EngineMissing(f"{ENGINE_ENV}={env} is not an executable; fix or unset it. {HOW_TO_GET}")
    try:
        from acetadesk.printing.slicing.profiles import load_preferences

        preferred = load_preferences().curaengine_path
    except PrintingError:
        preferred = ""
    if preferred:
        path = Path(preferred).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return path
        raise EngineMissing(
            f"the printing preferences point to {path}, which is not CuraEngine. {HOW_TO_GET}"
        )
    bundled = bundled_engine()
    if bundled is not None:
        return bundled
    for name in ENGINE_NAMES:
        found = shutil.which(name)
        if found:
            return Path(found)
    for candidate in COMMON_LOCATIONS:
        path = Path(candidate)
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise EngineMissing(HOW_TO_GET)


@lru_cache(maxsize=4)
def _version_of(path: str) -> str:
    try:
        proc = subprocess.run(
            [path, "help"], capture_output=True, text=True, timeout=VERSION_TIMEOUT_S, errors="replace"
        )
    except (OSError, subprocess.SubprocessError) as exc:
        raise EngineMissing(f"CuraEngine at {path} does not run ({exc}). {HOW_TO_GET}") from exc
    match = re.search(r"version\s+(\d+(?:\.\d+)+\S*)", proc.stdout + proc.stderr)
    if not match:
        raise EngineMissing(f"{path} did not say its version; is it CuraEngine? {HOW_TO_GET}")
    return match.group(1)


def engine_version(engine: str | os.PathLike[str] | None = None) -> str:
    """The engine's version, e.g. ``4.13.0``."""
    return _version_of(str(find_engine(engine)))


# ------------------------------------------------------------------------------------------
# Settings for the engine


GLOBAL_DEFINITION_ID = "acetadesk_global"
EXTRUDER_DEFINITION_ID = "acetadesk_extruder_0"


def write_engine_definitions(resolved: ResolvedSettings, folder: Path) -> Path:
    """Write the resolved settings as two flat definition files the engine loads with ``-j``.

    Every setting is written as a leaf with its evaluated value, so the engine's loader, which
    skips settings that have children and never evaluates formulas, reads all of them; the
    extruder file is found through ``machine_extruder_trains`` like Cura's own extruder files.
    """
    folder.mkdir(parents=True, exist_ok=True)

    def dump(values: dict, name: str, metadata: dict) -> Path:
        doc = {
            "version": 2,
            "name": name,
            "metadata": metadata,
            "settings": {k: {"default_value": engine_string(v)} for k, v in values.items() if v is not None},
        }
        path = folder / f"{name}.def.json"
        path.write_text(json.dumps(doc), encoding="utf-8")
        return path

    dump(resolved.extruder_values, EXTRUDER_DEFINITION_ID, {"position": "0"})
    return dump(
        resolved.global_values,
        GLOBAL_DEFINITION_ID,
        {"machine_extruder_trains": {"0": EXTRUDER_DEFINITION_ID}},
    )


# ------------------------------------------------------------------------------------------
# Running the engine


_PROGRESS = re.compile(r"^Progress:(\w[\w+]*):(\d+):(\d+)\s+([\d.]+)%?")
_HEADER_TIME = re.compile(r"^;TIME:(\d+(?:\.\d+)?)")
_HEADER_FILAMENT = re.compile(r"^;Filament used:\s*([\d.]+)m")
_PRINT_TIME = re.compile(r"^Print time \(s\):\s*(\d+)")
_FILAMENT_MM3 = re.compile(r"^Filament \(mm\^3\):\s*(\d+)")
_TIME_ELAPSED = re.compile(rb";TIME_ELAPSED:([\d.]+)")

STAGE_NAMES = {
    "start": "preparing",
    "slice": "slicing layers",
    "layerparts": "layer parts",
    "inset+skin": "walls and skin",
    "support": "support",
    "export": "writing G-code",
    "process": "finishing",
}


@dataclass
class EngineRun:
    """What one engine run reported."""

    print_time_s: float | None = None
    filament_m: float | None = None
    filament_mm3: float | None = None
    header: dict[str, str] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=40))
    seconds: float = 0.0
    return_code: int | None = None


def _read_output(stream, lines: queue.Queue) -> None:
    for raw in iter(stream.readline, ""):
        lines.put(raw.rstrip("\r\n"))
    lines.put(None)


@lru_cache(maxsize=1)
def orphan_guard() -> tuple[str, ...]:
    """A prefix that makes the engine die with the process that started it (Linux's `setpriv`).

    A slicing process killed outright (kill -9, a crash, the window killed by the desktop) runs no
    clean-up of its own: without this its CuraEngine went on slicing for minutes at full load.
    `setpriv --pdeathsig KILL` asks the kernel to kill the engine when its parent thread dies. It
    is used only if it is there and works here (a probe, once); otherwise the engine runs as before.
    """
    if not sys.platform.startswith("linux"):
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return ()
    prefix = (setpriv, "--pdeathsig", "KILL", "--")
    try:
        probe = subprocess.run([*prefix, shutil.which("true") or "/bin/true"], capture_output=True, timeout=9)
    except (OSError, subprocess.SubprocessError):
        return ()
    return prefix if probe.returncode == 0 else ()


def run_engine(
    engine: Path,
    arguments: list[str],
    env: dict[str, str] | None = None,
    task: Task | None = None,
    output: Path | None = None,
) -> EngineRun:
    """Run ``CuraEngine slice -v -p ...`` in a child process; report progress; honour cancellation.

    On cancellation the process is terminated (killed if it lingers), ``output`` is removed and
    `Cancelled` propagates.
    """
    task = task or Task()
    cmd = [*orphan_guard(), str(engine), "slice", "-v", "-p", *arguments]
    started = time.monotonic()
    creationflags = getattr(subprocess, "CREATE_NO_WINDOW", 0) if sys.platform == "win32" else 0
    if cmd[0] != str(engine) and not os.access(engine, os.X_OK):  # setpriv starts, the engine would not
        raise EngineMissing(f"cannot start {engine}: it is not an executable file. {HOW_TO_GET}")
    try:
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            env={**os.environ, **(env or {})},
            creationflags=creationflags,
        )
    except OSError as exc:
        raise EngineMissing(f"cannot start {engine}: {exc}. {HOW_TO_GET}") from exc
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(
        target=_read_output, args=(proc.stderr, lines), daemon=True, name="curaengine-output"
    )
    reader.start()
    run = EngineRun()
    in_header = False
    done_reading = False
    stage, fraction = "slicing: starting", 0.0
    try:
        task.report(stage, fraction)
        while not done_reading:
            try:
                line = lines.get(timeout=PROGRESS_POLL_S)
            except queue.Empty:
                task.report(stage, fraction)
                continue
            if line is None:
                done_reading = True
                break
            if line.startswith("[WARNING]  -s"):  # the engine echoes all settings: skip
                continue
            run.tail.append(line[:300])
            match = _PROGRESS.match(line)
            if match:
                stage = f"slicing: {STAGE_NAMES.get(match.group(1), match.group(1))}"
                fraction = float(match.group(4))
                task.report(stage, fraction)
                continue
            if line.startswith("Gcode header after slicing"):
                in_header = True
                continue
            if in_header:
                if line.startswith("End of gcode header"):
                    in_header = False
                elif line.startswith(";") and ":" in line:
                    key, _, value = line[1:].partition(":")
                    run.header[key.strip()] = value.strip()
                    if m := _HEADER_TIME.match(line):
                        run.print_time_s = float(m.group(1))
                    if m := _HEADER_FILAMENT.match(line):
                        run.filament_m = float(m.group(1))
                continue
            if (m := _PRINT_TIME.match(line)) and run.print_time_s is None:
                run.print_time_s = float(m.group(1))
            elif m := _FILAMENT_MM3.match(line):
                run.filament_mm3 = float(m.group(1))
            elif line.startswith("[ERROR]"):
                run.errors.append(line[7:].strip()[:300])
        proc.wait()
    except BaseException:
        _stop(proc)
        if output is not None:
            output.unlink(missing_ok=True)
        raise
    finally:
        if proc.stderr:
            proc.stderr.close()
    run.return_code = proc.returncode
    run.seconds = time.monotonic() - started
    return run


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=KILL_WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def last_time_elapsed(gcode: Path, tail_bytes: int = 1 << 20) -> float | None:
    """The last ``;TIME_ELAPSED:`` mark of a G-code file (read from its end only)."""
    size = gcode.stat().st_size
    with gcode.open("rb") as fh:
        fh.seek(max(0, size - tail_bytes))
        data = fh.read()
    values = _TIME_ELAPSED.findall(data)
    return float(values[-1]) if values else None


def fix_gcode_header(gcode: Path, run: EngineRun) -> None:
    """Replace the placeholder header lines (``;TIME:6666``, ``;Filament used: 0m``, MIN/MAX...) with the
    figures the engine reported after slicing, streaming the file (it can be tens of MB)."""
    if not run.header:
        return
    replacements = {k: v for k, v in run.header.items() if k not in ("FLAVOR", "Generated with")}
    with (
        atomic_output(gcode) as tmp,  # a kill while rewriting leaves the engine's file as it was
        gcode.open("r", encoding="utf-8", errors="replace", newline="") as src,
        tmp.open("w", encoding="utf-8", newline="") as dst,
    ):
        in_header = True
        for line in src:
            if in_header:
                if line.startswith((";Generated with", ";LAYER")) or (
                    line.strip() and not line.startswith(";")
                ):
                    in_header = False
                elif line.startswith(";") and ":" in line:
                    key = line[1:].split(":", 1)[0].strip()
                    if key in replacements:
                        line = f";{key}:{replacements[key]}\n"
            dst.write(line)


def iter_engine_arguments(
    definition: Path, models: list[Path], output: Path, threads: int | None = None
) -> Iterator[str]:
    """The engine's command line after ``slice -v -p``."""
    if threads:
        yield f"-m{max(1, min(9, threads))}"
    yield "-j"
    yield str(definition)
    yield "-o"
    yield str(output)
    for model in models:
        yield "-l"
        yield str(model)
