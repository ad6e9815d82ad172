"""G-code as the UM2's Marlin reads it: streaming a file, comments off, framing, marks, 8.3 names.

Marlin (Ultimaker2Marlin, the UM2+ firmware) ends a command at ``\\n``, ``\\r`` or a ``:`` outside a
comment, takes the first capital ``N`` of a line as its line number, a ``*`` as the start of the
checksum, and cuts lines at 96 characters. Text such as an M117 message is therefore cleaned of
those characters (`sanitize_command`), and every line is framed ``N<n> <command>*<checksum>``.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from acetadesk.base.errors import PrintingError

MESSAGE_COMMANDS = ("M117", "M118")
"""Commands whose argument is free text shown on the printer."""

MAX_MESSAGE_CHARS = 40
"""An M117 message longer than this would not fit the UM2's display anyway."""


class GcodeError(PrintingError):
    """A G-code file cannot be sent as it is."""


def checksum(text: str) -> int:
    """Marlin's checksum: the XOR of all bytes before the ``*``."""
    value = 0
    for byte in text.encode("ascii", "replace"):
        value ^= byte
    return value


def frame(line_number: int, command: str) -> str:
    """``N<n> <command>*<checksum>`` (without the newline)."""
    body = f"N{line_number} {command}"
    return f"{body}*{checksum(body)}"


def reset_line_numbers() -> str:
    """The line that resets the firmware's line counter: ``N0 M110 N0*125``."""
    return frame(0, "M110 N0")


def sanitize_text(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """Text safe inside a command: ASCII, no ``:`` (ends a command), no ``;`` (comment), no ``*``
    (checksum), no capital ``N`` (line number)."""
    ascii_text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    cleaned = (
        ascii_text.replace(":", " ")
        .replace(";", ",")
        .replace("*", "")
        .replace("N", "n")
        .replace("\r", " ")
        .replace("\n", " ")
    )
    cleaned = re.sub(r"\s+", " ", cleaned).strip()
    return cleaned[:limit]


def strip_comment(line: str) -> str:
    """A G-code line without its ``;`` comment and surrounding blanks."""
    cut = line.find(";")
    if cut >= 0:
        line = line[:cut]
    return line.strip()


def sanitize_command(raw: str) -> str | None:
    """The command of a file line as it can be sent, or None for a blank/comment line."""
    command = strip_comment(raw)
    if not command:
        return None
    head = command.split(None, 1)[0].upper()
    if head in MESSAGE_COMMANDS:
        text = command[len(head) :].strip()
        return f"{head} {sanitize_text(text)}".rstrip()
    if ":" in command:  # a ':' would end the command early
        command = command.replace(":", " ")
    return command


@dataclass(frozen=True)
class JobLine:
    """One command of a job with where it stands in the print."""

    index: int
    """0-based count of commands (comments and blanks do not count)."""
    source_line: int
    """1-based line number in the file."""
    command: str
    layer: int | None
    elapsed_s: float | None
    """The slicer's elapsed time at the last mark before this command."""


_LAYER = re.compile(r";LAYER:(-?\d+)")
_ELAPSED = re.compile(r";TIME_ELAPSED:([\d.]+)")


def iter_job_lines(path: Path, start_index: int = 0) -> Iterator[JobLine]:
    """Stream the commands of a G-code file (never the whole file in memory)."""
    layer: int | None = None
    elapsed: float | None = None
    index = 0
    try:
        fh = path.open("r", encoding="utf-8", errors="replace")
    except OSError as exc:
        raise GcodeError(f"cannot read {path}: {exc}") from exc
    with fh:
        for number, raw in enumerate(fh, start=1):
            if raw.startswith(";"):
                if m := _LAYER.match(raw):
                    layer = int(m.group(1))
                elif m := _ELAPSED.match(raw):
                    elapsed = float(m.group(1))
                continue
            command = sanitize_command(raw)
            if command is None:
                continue
            if index >= start_index:
                yield JobLine(index, number, command, layer, elapsed)
            index += 1


@dataclass(frozen=True)
class GcodeSummary:
    """What one streaming pass over a file tells."""

    commands: int
    layer_count: int | None
    total_time_s: float | None
    flavor: str | None
    filament_m: float | None
    size_bytes: int


def summarize(path: Path) -> GcodeSummary:
    """Count commands and read the marks of a G-code file in one streaming pass."""
    commands = 0
    layer_count = None
    last_elapsed = None
    header_time = None
    flavor = None
    filament = None
    try:
        size = path.stat().st_size
        fh = path.open("r", encoding="utf-8", errors="replace")
    except OSError as exc:
        raise GcodeError(f"cannot read {path}: {exc}") from exc
    with fh:
        for raw in fh:
            if raw.startswith(";"):
                if raw.startswith(";TIME_ELAPSED:"):
                    last_elapsed = float(raw[14:].strip() or 0)
                elif raw.startswith(";LAYER_COUNT:"):
                    layer_count = int(raw[13:].strip() or 0)
                elif raw.startswith(";FLAVOR:") and flavor is None:
                    flavor = raw[8:].strip()
                elif raw.startswith(";TIME:") and header_time is None:
                    value = float(raw[6:].strip() or 0)
                    header_time = None if value == 6666 else value  # the engine's placeholder
                elif raw.startswith(";Filament used:") and filament is None:
                    m = re.search(r"([\d.]+)m", raw)
                    filament = float(m.group(1)) if m and float(m.group(1)) > 0 else None
                continue
            if sanitize_command(raw) is not None:
                commands += 1
    total = last_elapsed if last_elapsed is not None else header_time
    return GcodeSummary(commands, layer_count, total, flavor, filament, size)


_AXIS = re.compile(r"([XYZEF])(-?\d*\.?\d+)")


def feature_extrusion_mm(path: Path) -> dict[str, float]:
    """Filament length (mm) extruded per Cura feature type (``;TYPE:WALL-OUTER``, ``SUPPORT``, ...).

    Only new filament counts: the prime after a retraction pushes back what was pulled in, so E is
    measured against its highest value so far (reset by ``G92 E``).
    """
    out: dict[str, float] = {}
    feature = "START"
    e = 0.0
    e_high = 0.0
    relative = False
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        for raw in fh:
            if raw.startswith(";TYPE:"):
                feature = raw[6:].strip()
                continue
            cmd = strip_comment(raw)
            if not cmd:
                continue
            head = cmd.split(None, 1)[0]
            if head in ("G0", "G1", "G2", "G3"):
                for axis, value in _AXIS.findall(cmd):
                    if axis == "E":
                        e = e + float(value) if relative else float(value)
                        if e > e_high:
                            out[feature] = out.get(feature, 0.0) + (e - e_high)
                            e_high = e
            elif head == "G92":
                for axis, value in _AXIS.findall(cmd):
                    if axis == "E":
                        e = e_high = float(value)
            elif head == "M82":
                relative = False
            elif head == "M83":
                relative = True
    return out


_DOS_OK = re.compile(r"[^A-Z0-9_\-~]")


def dos_name(name: str, taken: Iterable[str] = (), extension: str = "GCO") -> str:
    """An 8.3 file name for ``name`` (upper case, at most 8 + 3 characters) not among ``taken``.

    Marlin on the UM2 lists and opens files by their 8.3 names (M23/M28); ``.GCO`` is the short
    form of ``.gcode``, which its file browser shows.
    """
    stem = Path(name).stem
    base = (
        _DOS_OK.sub(
            "",
            unicodedata.normalize("NFKD", stem)
            .encode("ascii", "ignore")
            .decode("ascii")
            .upper()
            .replace(" ", ""),
        )
        or "MODEL"
    )
    ext = _DOS_OK.sub("", extension.upper())[:3] or "GCO"
    used = {t.upper() for t in taken}
    candidate = f"{base[:8]}.{ext}"
    n = 1
    while candidate in used:
        suffix = f"~{n}"
        candidate = f"{base[: 8 - len(suffix)]}{suffix}.{ext}"
        n += 1
        if n > 9999:
            raise GcodeError("no free 8.3 file name left on the card")
    return candidate


def job_source(path: Path, upload_as: str | None, start: bool) -> Iterator[JobLine]:
    """The job's lines; for an SD upload wrapped in M28/M29 (and M23/M24 to start it)."""
    if upload_as is None:
        yield from iter_job_lines(path)
        return
    index = 0
    yield JobLine(index, 0, f"M28 {upload_as}", None, None)
    for line in iter_job_lines(path):
        index += 1
        yield JobLine(index, line.source_line, line.command, None, None)
    tail = ["M29"] + ([f"M23 {upload_as}", "M24"] if start else [])
    for command in tail:
        index += 1
        yield JobLine(index, 0, command, None, None)
