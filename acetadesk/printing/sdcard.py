"""SD-card fallback: write the G-code to a removable drive as an 8.3 file, or upload it over USB.

The UM2+ reads its card by 8.3 names; UltiGCode files (``--flavor ultigcode``) are what its own
menu prints, with the material and temperatures set on the printer. Uploading over USB (M28/M29)
is slow (a few kB/s), so writing the card in the computer is the better way for long jobs.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import psutil

from acetadesk.base.errors import PrintingError
from acetadesk.printing.gcode import dos_name
from acetadesk.printing.gcode_check import JobCheck, check_print_file
from acetadesk.printing.jobs import file_sha256

REMOVABLE_FILESYSTEMS = ("vfat", "msdos", "exfat", "fat32", "fat")
MOUNT_ROOTS = ("/media/", "/run/media/", "/mnt/", "/Volumes/")


class SDCardError(PrintingError):
    """The card cannot be found or written."""


def removable_drives() -> list[Path]:
    """Mounted drives that look like an SD card or USB stick (FAT file systems, removable mounts)."""
    out = []
    for part in psutil.disk_partitions(all=False):
        opts = part.opts.lower()
        fstype = part.fstype.lower()
        if "removable" in opts or (
            fstype in REMOVABLE_FILESYSTEMS and part.mountpoint.startswith(MOUNT_ROOTS)
        ):
            out.append(Path(part.mountpoint))
    return out


def write_to_card(gcode: Path, drive: Path, name: str | None = None, checked: JobCheck | None = None) -> Path:
    """Copy ``gcode`` onto ``drive`` under a free 8.3 name, flushed to the card and verified.

    The file must be a complete job (`gcode_check.check_print_file`, or its result ``checked``):
    the printer's menu would print a truncated one as far as it goes and stop hot.
    """
    gcode = Path(gcode)
    drive = Path(drive)
    if checked is None or not checked.still_matches(gcode):
        check_print_file(gcode, "sd-card")
    if not drive.is_dir():
        raise SDCardError(f"{drive} is not a mounted drive; insert the card and pick its drive")
    taken = [p.name for p in drive.iterdir()]
    target = drive / dos_name(name or gcode.name, taken)
    free = shutil.disk_usage(drive).free
    if free < gcode.stat().st_size:
        raise SDCardError(
            f"the card has {free // 1_000_000} MB free; the file needs {gcode.stat().st_size // 1_000_000} MB"
        )
    try:
        with gcode.open("rb") as src, target.open("wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
            dst.flush()
            os.fsync(dst.fileno())
    except OSError as exc:
        target.unlink(missing_ok=True)
        raise SDCardError(f"cannot write {target}: {exc}") from exc
    if file_sha256(target) != file_sha256(gcode):
        target.unlink(missing_ok=True)
        raise SDCardError(f"the copy on {drive} differs from the file: the card may be failing")
    return target
