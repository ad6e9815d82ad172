"""Is a G-code file a complete print job? Checked before any port is opened or any card written.

A print that starts from a truncated file ends, at best, as a part that stops half way with the
heaters on; a file that is not G-code at all (a binary, a text of another kind) either streams
garbage or hangs. So a job must prove, in one streaming pass and before it starts:

- that it is text G-code: no NUL bytes, every command ASCII and starting with ``G``, ``M`` or
  ``T`` and a number, short enough for Marlin's 96-character line buffer once framed;
- that it holds something to print: commands, and moves among them;
- that it is complete, by the marks CuraEngine writes: ``;LAYER_COUNT:n``, ``;LAYER:`` marks
  counting up by one and never beyond ``n`` (the engine leaves out empty layers at the top, so a
  few may be missing there), then the end G-code and ``;End of Gcode`` after the last layer with
  nothing but comments after that mark, and a last ``;TIME_ELAPSED:`` close to the ``;TIME:`` the
  header announces.

The module is pure (no port, no thread): the CLI, `PrinterConnection.start_job` (which the desktop
app calls) and the SD-card writer all use `check_print_file`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from acetadesk.printing.gcode import GcodeError, sanitize_command

END_MARK = ";End of Gcode"
"""CuraEngine's last line after the machine's end G-code (Cura's front end appends settings after it)."""

MAX_COMMAND_CHARS = 80
"""Longest command that still fits Marlin's 96-character buffer as ``N<n> <command>*<checksum>``."""

ELAPSED_SHARE = 0.9
"""The last ``;TIME_ELAPSED:`` is the engine's total (``;TIME:``) up to the end G-code; far less: cut."""

PURPOSES = ("usb", "sd-upload", "sd-card")

_COMMAND = re.compile(rb"(?:(G[0-3])(?![0-9])|[GMT][0-9])")
"""A command Marlin knows the kind of: G, M or T and a number; group 1 is set for a move (G0-G3)."""
_MARK_STARTS = (b";L", b";T", b";F", b";E")
_AGAIN = "slice the model again (acetadesk slice or Cura) and copy the whole file"


class NotGcode(GcodeError):
    """The file is not text G-code (binary data, another kind of text, a line Marlin cannot read)."""


class IncompleteJob(GcodeError):
    """The file does not prove that it is a whole print (cut short, or without the engine's marks)."""


@dataclass(frozen=True)
class JobCheck:
    """What the check found: counts and marks of a file that may be printed."""

    path: Path
    size_bytes: int
    mtime_ns: int
    commands: int
    moves: int
    layer_count: int
    total_time_s: float | None
    flavor: str | None
    filament_m: float | None

    def still_matches(self, path: Path) -> bool:
        """True when ``path`` is the checked file, unchanged since the check (same size and time)."""
        try:
            st = Path(path).stat()
        except OSError:
            return False
        return Path(path) == self.path and st.st_size == self.size_bytes and st.st_mtime_ns == self.mtime_ns


def _shown(text: str) -> str:
    printable = "".join(c if c.isprintable() else "?" for c in text.strip())
    return printable[:30] + ("..." if len(printable) > 30 else "")


def check_print_file(path: Path, purpose: str = "usb") -> JobCheck:
    """Refuse (`NotGcode`, `IncompleteJob`, `GcodeError`) a file that is not a complete G-code job.

    ``purpose``: ``usb`` (streamed by this program: UltiGCode is refused, it would print cold),
    ``sd-upload`` or ``sd-card`` (any flavour: the printer's own menu prints it).
    """
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {PURPOSES}, not {purpose!r}")
    path = Path(path)
    name = path.name
    try:
        st = path.stat()
        fh = path.open("rb")
    except OSError as exc:
        raise GcodeError(f"cannot read {path}: {exc.strerror or exc}") from exc
    if st.st_size == 0:
        fh.close()
        raise NotGcode(f"{name} is empty (0 bytes): {_AGAIN}")
    commands = moves = 0
    layers_seen = 0
    last_layer: int | None = None
    layer_count: int | None = None
    flavor = filament = header_time = last_elapsed = None
    end_at: int | None = None
    with fh:
        for number, raw in enumerate(fh, start=1):
            if b"\x00" in raw:
                raise NotGcode(f"{name} holds binary data (line {number}), not G-code text: {_AGAIN}")
            stripped = raw.lstrip()
            if stripped[:1] == b";":
                if end_at is None and stripped[:2] in _MARK_STARTS:
                    mark = stripped.decode("utf-8", errors="replace").rstrip()
                    if mark.startswith(";LAYER:"):
                        layer = _int_mark(mark, ";LAYER:", name, number)
                        if last_layer is not None and layer != last_layer + 1:
                            raise IncompleteJob(
                                f"{name} has its layers out of order (layer {layer} after layer "
                                f"{last_layer}, line {number}): {_AGAIN}"
                            )
                        last_layer = layer
                        layers_seen += 1
                    elif mark.startswith(";LAYER_COUNT:"):
                        layer_count = _int_mark(mark, ";LAYER_COUNT:", name, number)
                    elif mark.startswith(";TIME_ELAPSED:"):
                        last_elapsed = _float_mark(mark, ";TIME_ELAPSED:")
                    elif mark.startswith(";FLAVOR:") and flavor is None:
                        flavor = mark[8:].strip()
                    elif mark.startswith(";TIME:") and header_time is None:
                        value = _float_mark(mark, ";TIME:")
                        header_time = None if value == 6666 else value  # the engine's placeholder
                    elif mark.startswith(";Filament used:") and filament is None:
                        m = re.search(r"([\d.]+)m", mark)
                        filament = float(m.group(1)) if m and float(m.group(1)) > 0 else None
                    elif mark.startswith(END_MARK):
                        end_at = number
                continue
            cut = stripped.find(b";")
            command = (stripped[:cut] if cut >= 0 else stripped).rstrip()
            if not command:
                continue
            head = _COMMAND.match(command)
            if head is None or not command.isascii():
                text = command.decode("utf-8", errors="replace")
                what = "binary data" if "\ufffd" in text else f"'{_shown(text)}'"
                raise NotGcode(
                    f"line {number} of {name} is not a G-code command ({what}): this is not a G-code "
                    f"file the printer can read; {_AGAIN}"
                )
            if end_at is not None:
                raise IncompleteJob(
                    f"{name} goes on after its end ('{END_MARK}' at line {end_at}, then commands at "
                    f"line {number}): two files may have been joined; {_AGAIN}"
                )
            if len(command) > MAX_COMMAND_CHARS:  # what is sent is never longer than the command
                sent = sanitize_command(command.decode("ascii")) or ""
                if len(sent) > MAX_COMMAND_CHARS:
                    raise NotGcode(
                        f"line {number} of {name} is {len(sent)} characters long; the printer reads "
                        f"at most {MAX_COMMAND_CHARS} per command: {_AGAIN}"
                    )
            commands += 1
            if head.group(1):
                moves += 1
    if commands == 0:
        raise NotGcode(f"{name} holds no G-code commands (only comments or blank lines): {_AGAIN}")
    if moves == 0:
        raise NotGcode(f"{name} holds no moves (G0/G1), so it would print nothing: {_AGAIN}")
    if purpose == "usb" and flavor and flavor.lower().startswith("ultigcode"):
        raise GcodeError(
            f"{name} is UltiGCode, which has no temperatures and would print cold over USB: "
            "slice with --flavor marlin, or print it from the SD card"
        )
    if layer_count is None:
        raise IncompleteJob(
            f"{name} cannot show that it is complete: it lacks the ';LAYER_COUNT:' and "
            f"'{END_MARK}' marks CuraEngine writes; {_AGAIN}"
        )
    if last_layer is None:
        raise IncompleteJob(f"{name} announces {layer_count} layers but has no ';LAYER:' marks: {_AGAIN}")
    if layers_seen > layer_count or last_layer >= layer_count:
        raise IncompleteJob(
            f"{name} holds more layers ({layers_seen}, up to layer {last_layer}) than the "
            f"{layer_count} it announces: two files may have been joined; {_AGAIN}"
        )
    if end_at is None:
        raise IncompleteJob(
            f"{name} is incomplete: it stops in layer {last_layer} of {layer_count}, without the end "
            f"G-code and '{END_MARK}'; the file was cut short: {_AGAIN}"
        )
    if header_time and last_elapsed is not None and last_elapsed < ELAPSED_SHARE * header_time - 1.0:
        raise IncompleteJob(
            f"{name} is incomplete: its layers take {last_elapsed:.0f} s of the {header_time:.0f} s "
            f"its header announces; {_AGAIN}"
        )
    total = last_elapsed if last_elapsed is not None else header_time
    return JobCheck(path, st.st_size, st.st_mtime_ns, commands, moves, layer_count, total, flavor, filament)


def _int_mark(line: str, mark: str, name: str, number: int) -> int:
    try:
        return int(line[len(mark) :].strip())
    except ValueError:
        raise IncompleteJob(f"line {number} of {name} has a damaged '{mark}' mark: {_AGAIN}") from None


def _float_mark(line: str, mark: str) -> float | None:
    try:
        return float(line[len(mark) :].strip() or 0)
    except ValueError:
        return None
