"""Cura's printer definitions, extruders, nozzles, qualities and materials: where they are, how to get them.

Cura ships its definitions (``*.def.json``) and the ``fdm-materials`` package its materials; installing
Debian's ``cura`` package would drag in Qt5 and the whole Cura application, so we take only the
resource files out of the two ``.deb`` archives. The archives are read with the standard library
(``ar`` + ``tar.xz``), so the same code works on machines without ``dpkg``.

They are per user (in the user's data folder). The first estimate or slice of a user who has none
installs them itself (`ensure_cura_resources`): from an installed Cura, the package files apt has
kept, or the two pinned packages downloaded once; a bundle ships its own copy and needs none of
that. ``python -m acetadesk.printing.slicing.cura_resources --install`` does the same by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import lzma
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import urllib.error
import urllib.request
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from acetadesk.base.errors import PrintingError
from acetadesk.base.paths import resources_dir, user_data_dir

ENV_VAR = "ACETADESK_CURA_RESOURCES"
"""Environment variable naming a Cura ``resources`` folder to use instead of the installed one."""

SYSTEM_LOCATIONS = (Path("/usr/share/cura/resources"), Path("/usr/local/share/cura/resources"))
"""Where a system-wide Cura installation keeps its resources (Linux)."""

PACKAGE_CACHES = (Path("/var/cache/apt/archives"),)
"""Where the pinned ``.deb`` files may already lie (apt keeps what it downloaded)."""

RESOURCE_FOLDERS = ("definitions", "extruders", "variants", "quality", "materials")
"""The only parts of Cura's resources the slicer needs (no meshes, images, translations, QML)."""

MANIFEST = "acetadesk-install.json"

DOWNLOAD_TIMEOUT_S: float = 60.0
"""Seconds to wait for the Debian mirror before giving up on a download."""


@dataclass(frozen=True)
class DebianPackage:
    """One pinned ``.deb`` that holds Cura resources (version matches CuraEngine 4.13)."""

    name: str
    version: str
    pool_path: str
    sha256: str

    @property
    def file_name(self) -> str:
        """The archive's file name as apt-get download writes it."""
        return f"{self.name}_{self.version}_all.deb"


# Debian bookworm ships CuraEngine 4.13; the definitions must come from the same Cura release,
# otherwise the engine meets settings it does not know (or misses ones it needs).
PACKAGES = (
    DebianPackage(
        "cura",
        "4.13.0-1",
        "pool/main/c/cura/cura_4.13.0-1_all.deb",
        "c6e638533a9f86d0781a82a1eeff14f6bddcca2e2bd25922b2be6da2199fb102",
    ),
    DebianPackage(
        "fdm-materials",
        "4.13.0-1",
        "pool/main/f/fdm-materials/fdm-materials_4.13.0-1_all.deb",
        "70262a6419d6527c5cfdcc18b77b43631152d2d1a475dfbbacc1eb8006f88212",
    ),
)
DEBIAN_MIRROR = os.environ.get("ACETADESK_DEBIAN_MIRROR", "https://deb.debian.org/debian")
"""Mirror used when apt-get is not available (Windows, macOS, other Linux distributions)."""

_PREFIX = PurePosixPath("usr/share/cura/resources")


class CuraResourcesMissing(PrintingError):
    """Cura's printer definitions are not installed."""


def is_resources_dir(path: Path) -> bool:
    """True when ``path`` looks like a Cura resources folder (it holds fdmprinter.def.json)."""
    return (path / "definitions" / "fdmprinter.def.json").is_file()


def candidate_dirs() -> list[Path]:
    """The folders searched for Cura resources, in order of preference."""
    out: list[Path] = []
    env = os.environ.get(ENV_VAR)
    if env:
        out.append(Path(env).expanduser())
    out.append(user_data_dir() / "cura")
    out.append(resources_dir() / "cura")
    out.extend(SYSTEM_LOCATIONS)
    return out


def find_cura_resources() -> Path:
    """The Cura resources folder to slice with; raises `CuraResourcesMissing` saying how to get one."""
    env = os.environ.get(ENV_VAR)
    if env and not is_resources_dir(Path(env).expanduser()):
        raise CuraResourcesMissing(
            f"{ENV_VAR}={env} is not a Cura resources folder (no definitions/fdmprinter.def.json); "
            "fix or unset it"
        )
    for path in candidate_dirs():
        if is_resources_dir(path):
            return path
    raise CuraResourcesMissing(
        "Cura's printer definitions are not installed: run "
        "`python -m acetadesk.printing.slicing.cura_resources --install` (downloads about 26 MB once), "
        f"or set {ENV_VAR} to the resources folder of an installed Cura 4.13"
    )


def ensure_cura_resources(report: Callable[[str], None] | None = None) -> Path:
    """The Cura resources folder to slice with, installed for this user first if there is none.

    Installs from an installed Cura, the pinned ``.deb`` files where apt keeps them, or a download
    of those (about 26 MB, once); ``report`` is told before it starts. Raises `CuraResourcesMissing`
    saying what to do when none of that works (offline, no Cura), and never installs over an
    explicit ``ACETADESK_CURA_RESOURCES``.
    """
    try:
        return find_cura_resources()
    except CuraResourcesMissing:
        if os.environ.get(ENV_VAR):
            raise
    target = user_data_dir() / "cura"
    with _install_lock(target.parent / "cura-install.lock"):
        if is_resources_dir(target):  # another process installed them meanwhile
            return target
        if report is not None:
            report("installing Cura's printer definitions (once for this user)")
        try:
            return install(target, _found_packages() or None)
        except PrintingError as exc:
            raise CuraResourcesMissing(
                f"Cura's printer definitions are not installed and could not be installed now: {exc}"
            ) from exc


def _found_packages() -> list[Path]:
    """The two pinned ``.deb`` files where apt keeps what it downloaded (both, or none)."""
    for folder in PACKAGE_CACHES:
        files = [folder / p.file_name for p in PACKAGES]
        if all(f.is_file() for f in files):
            return files
    return []


@contextlib.contextmanager
def _install_lock(path: Path) -> Iterator[None]:
    """One installer at a time per user (two estimates starting at once wait for each other)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a+b") as fh:
        try:
            import fcntl
        except ImportError:  # Windows: one byte locked with msvcrt
            import msvcrt

            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_LOCK, 1)  # type: ignore[attr-defined]
            try:
                yield
            finally:
                fh.seek(0)
                msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)  # type: ignore[attr-defined]
            return
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _ar_members(data: bytes) -> Iterator[tuple[str, bytes]]:
    """Members of a Unix ``ar`` archive (the container format of a ``.deb``)."""
    if not data.startswith(b"!<arch>\n"):
        raise PrintingError("not a Debian package (.deb): the ar header is missing")
    pos = 8
    while pos + 60 <= len(data):
        header = data[pos : pos + 60]
        name = header[:16].decode("ascii", "replace").strip().rstrip("/")
        size = int(header[48:58].decode("ascii").strip())
        pos += 60
        yield name, data[pos : pos + size]
        pos += size + (size % 2)  # members are 2-byte aligned


def _wanted(member: PurePosixPath) -> PurePosixPath | None:
    """The path below ``resources/`` for a member we keep, or None."""
    parts = member.parts
    if parts and parts[0] == ".":
        member = PurePosixPath(*parts[1:])
    try:
        rel = member.relative_to(_PREFIX)
    except ValueError:
        return None
    if not rel.parts or rel.parts[0] not in RESOURCE_FOLDERS:
        return None
    if rel.name.endswith((".def.json", ".inst.cfg", ".fdm_material")):
        return rel
    return None


def extract_deb(deb: bytes, target: Path) -> int:
    """Extract the needed Cura resource files of one ``.deb`` into ``target``; return how many."""
    count = 0
    for name, payload in _ar_members(deb):
        if not name.startswith("data.tar"):
            continue
        if name.endswith(".xz"):
            payload = lzma.decompress(payload)
        with tarfile.open(fileobj=io.BytesIO(payload), mode="r:*") as tar:
            for info in tar:
                if not info.isfile():
                    continue
                rel = _wanted(PurePosixPath(info.name))
                if rel is None:
                    continue
                out = target.joinpath(*rel.parts)
                out.parent.mkdir(parents=True, exist_ok=True)
                src = tar.extractfile(info)
                if src is None:
                    continue
                out.write_bytes(src.read())
                count += 1
    return count


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _download_with_apt(folder: Path) -> list[Path]:
    """`apt-get download` the pinned packages (uses the system's mirrors and proxy)."""
    apt = shutil.which("apt-get")
    if not apt:
        return []
    cmd = [apt, "download", "-q"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd += ["-o", "APT::Sandbox::User=root"]
    cmd += [f"{p.name}={p.version}" for p in PACKAGES]
    try:
        subprocess.run(cmd, cwd=folder, check=True, capture_output=True, timeout=300)
    except (subprocess.SubprocessError, OSError):
        return []
    files = [folder / p.file_name for p in PACKAGES]
    return files if all(f.is_file() for f in files) else []


def _download_direct(folder: Path) -> list[Path]:
    """Fetch the pinned packages from a Debian mirror over HTTPS."""
    files = []
    for pkg in PACKAGES:
        url = f"{DEBIAN_MIRROR.rstrip('/')}/{pkg.pool_path}"
        try:
            with urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT_S) as response:
                data = response.read()
        except (urllib.error.URLError, OSError, TimeoutError) as exc:
            raise PrintingError(
                f"could not download Cura's definitions from {url} ({exc}). Connect to the internet "
                "and run `python -m acetadesk.printing.slicing.cura_resources --install` again, or download "
                f"{pkg.file_name} elsewhere and pass it with --from"
            ) from exc
        out = folder / pkg.file_name
        out.write_bytes(data)
        files.append(out)
    return files


def _install_from(sources: Iterable[Path], target: Path) -> dict:
    """Copy resources from .deb files or resources folders into a fresh ``target``."""
    staging = Path(tempfile.mkdtemp(prefix="cura-", dir=target.parent))
    manifest: dict = {"sources": []}
    try:
        for src in sources:
            if src.is_dir():
                root = src
                if not is_resources_dir(root) and is_resources_dir(root / _PREFIX):
                    root = root / _PREFIX
                count = 0
                for folder in RESOURCE_FOLDERS:
                    if (root / folder).is_dir():
                        shutil.copytree(root / folder, staging / folder, dirs_exist_ok=True)
                        count += sum(1 for _ in (root / folder).rglob("*") if _.is_file())
                manifest["sources"].append({"folder": str(src), "files": count})
                continue
            data = src.read_bytes()
            digest = _sha256(data)
            known = {p.file_name: p for p in PACKAGES}
            pkg = known.get(src.name)
            if pkg and pkg.sha256 != digest:
                raise PrintingError(
                    f"{src.name} is damaged or not the expected release (SHA-256 {digest[:12]}...); "
                    "delete it and download it again"
                )
            count = extract_deb(data, staging)
            manifest["sources"].append({"deb": src.name, "sha256": digest, "files": count})
        if not is_resources_dir(staging):
            raise PrintingError(
                "the given files hold no Cura definitions (definitions/fdmprinter.def.json); "
                "pass cura_4.13.0-1_all.deb and fdm-materials_4.13.0-1_all.deb, or a Cura resources folder"
            )
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=2), encoding="utf-8")
        if target.exists():
            shutil.rmtree(target)
        staging.rename(target)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return manifest


def install(target: Path | None = None, sources: list[Path] | None = None) -> Path:
    """Install Cura's resources into ``target`` (default: the user's data folder) and return it.

    ``sources`` are ``.deb`` files or resources folders to take them from; without them an
    installed Cura is copied, or the two pinned Debian packages are downloaded.
    """
    target = target or (user_data_dir() / "cura")
    target.parent.mkdir(parents=True, exist_ok=True)
    if sources:
        _install_from(sources, target)
        return target
    for system in SYSTEM_LOCATIONS:
        if is_resources_dir(system):
            _install_from([system], target)
            return target
    with tempfile.TemporaryDirectory(prefix="acetadesk-cura-") as tmp:
        folder = Path(tmp)
        files = _download_with_apt(folder) or _download_direct(folder)
        _install_from(files, target)
    return target


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--install [--from FILE ...] [--target DIR]`` or ``--where``."""
    parser = argparse.ArgumentParser(
        prog="python -m acetadesk.printing.slicing.cura_resources", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--install", action="store_true", help="install Cura's definitions")
    parser.add_argument(
        "--from",
        dest="sources",
        type=Path,
        nargs="+",
        help="offline install from these .deb files or resources folders",
    )
    parser.add_argument("--target", type=Path, help="install here instead of the user's data folder")
    parser.add_argument("--force", action="store_true", help="reinstall even if present")
    args = parser.parse_args(argv)
    try:
        if args.install:
            target = args.target or (user_data_dir() / "cura")
            if is_resources_dir(target) and not args.force and not args.sources:
                print(f"Cura definitions already installed in {target}")
                return 0
            path = install(args.target, args.sources)
            print(f"Cura definitions installed in {path}")
            return 0
        print(find_cura_resources())
        return 0
    except PrintingError as exc:
        print(f"acetadesk: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
