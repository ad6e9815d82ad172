"""PACS settings: the nodes the user queries, our own AE title and port, the listener's rules.

They live in `pacs.json` in the user's settings folder (`base.paths.user_config_dir`), written
atomically; every value is checked where it enters (`check_ae_title`, `check_port`,
`parse_address`) so that a typo is one sentence before any connection is tried.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from acetadesk.base.errors import PacsError

SETTINGS_FILE = "pacs.json"
DEFAULT_OUR_AE = "ACETADESK"
DEFAULT_LISTEN_PORT = 11112  # the IANA-registered DICOM port; 104 needs root on Unix
DEFAULT_MAX_GB = 20.0
AE_MAX = 16
_HOST = re.compile(r"^[A-Za-z0-9._:\-\[\]%]+$")


def check_ae_title(value: str, what: str = "AE title") -> str:
    """A valid AE title (1-16 characters, no backslash or control characters), stripped."""
    text = str(value).strip()
    if not text:
        raise PacsError(f"The {what} is empty; give the AE title the other side knows (up to 16 characters).")
    if len(text) > AE_MAX:
        raise PacsError(f"The {what} {text!r} is {len(text)} characters long; DICOM allows at most 16.")
    if "\\" in text or any(ord(c) < 32 or ord(c) > 126 for c in text):
        raise PacsError(
            f"The {what} {text!r} may hold only letters, digits, spaces and punctuation (no backslash)."
        )
    return text


def check_port(value: int | str, what: str = "port") -> int:
    """A TCP port number 1-65535."""
    try:
        port = int(str(value).strip())
    except ValueError:
        raise PacsError(f"The {what} {value!r} is not a number; give a TCP port from 1 to 65535.") from None
    if not 1 <= port <= 65535:
        raise PacsError(f"The {what} {port} is out of range; give a TCP port from 1 to 65535.")
    return port


def check_host(value: str) -> str:
    """A host name or IP address (no spaces, no scheme)."""
    text = str(value).strip()
    if not text or not _HOST.match(text):
        raise PacsError(f"The host {value!r} is not a host name or IP address (e.g. pacs.hospital.org).")
    return text


def parse_address(text: str) -> tuple[str, int]:
    """'HOST:PORT' (or '[v6]:PORT') as (host, port)."""
    value = str(text).strip()
    host, sep, port = value.rpartition(":")
    if not sep or not host:
        raise PacsError(f"{value!r} is not HOST:PORT; give the PACS's address as e.g. pacs.hospital.org:104.")
    return check_host(host.strip("[]")), check_port(port)


@dataclass
class PacsNode:
    """One PACS (or workstation) the user queries and retrieves from."""

    name: str
    ae_title: str
    host: str
    port: int
    retrieve: str = "get"  # "get" (C-GET) or "move" (C-MOVE to our own port)
    tls: bool = False

    def checked(self) -> PacsNode:
        """This node with every field checked (raises PacsError naming the bad one)."""
        if self.retrieve not in ("get", "move"):
            raise PacsError(
                f"Retrieve method {self.retrieve!r} is neither 'get' (C-GET) nor 'move' (C-MOVE)."
            )
        return PacsNode(
            self.name.strip() or self.ae_title,
            check_ae_title(self.ae_title, "PACS's AE title"),
            check_host(self.host),
            check_port(self.port, "PACS's port"),
            self.retrieve,
            bool(self.tls),
        )

    def label(self) -> str:
        """How messages name the node: 'PACS (ORTHANC at 127.0.0.1:4242)'."""
        return f"{self.name} ({self.ae_title} at {self.host}:{self.port})"


@dataclass
class TlsFiles:
    """PEM files for DICOM TLS: our certificate and key, and the CA that signs the peers'."""

    certificate: str = ""
    private_key: str = ""
    ca_certificates: str = ""

    @property
    def configured(self) -> bool:
        """True when at least the CA (to check peers) is set."""
        return bool(self.ca_certificates)


@dataclass
class ListenerSettings:
    """Who may push images to us, where we listen, how much disk it may use."""

    host: str = "0.0.0.0"
    port: int = DEFAULT_LISTEN_PORT
    allowed: list[str] = field(default_factory=list)  # calling AE titles; empty: nobody
    max_gb: float = DEFAULT_MAX_GB
    tls: bool = False
    start_with_window: bool = False


@dataclass
class PacsSettings:
    """Everything the PACS features remember."""

    our_ae: str = DEFAULT_OUR_AE
    nodes: list[PacsNode] = field(default_factory=list)
    listener: ListenerSettings = field(default_factory=ListenerSettings)
    tls: TlsFiles = field(default_factory=TlsFiles)

    def node(self, name: str) -> PacsNode:
        """The node called `name`."""
        for n in self.nodes:
            if n.name == name:
                return n
        raise PacsError(f"No PACS node called {name!r}; add it in the PACS settings.")

    def checked(self) -> PacsSettings:
        """These settings with every value checked."""
        names = [n.name for n in self.nodes]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise PacsError(f"Two PACS nodes are called {dupes[0]!r}; give each its own name.")
        lis = self.listener
        if not lis.max_gb > 0:
            raise PacsError("The listener's disk limit must be above 0 GB.")
        return PacsSettings(
            check_ae_title(self.our_ae, "our AE title"),
            [n.checked() for n in self.nodes],
            ListenerSettings(
                check_host(lis.host),
                check_port(lis.port, "listener's port"),
                [check_ae_title(a, "allowed AE title") for a in lis.allowed],
                float(lis.max_gb),
                bool(lis.tls),
                bool(lis.start_with_window),
            ),
            TlsFiles(**asdict(self.tls)),
        )


def settings_path() -> Path:
    """Where the PACS settings are kept."""
    from acetadesk.base.paths import user_config_dir

    return user_config_dir() / SETTINGS_FILE


def load_settings(path: Path | None = None) -> PacsSettings:
    """The saved settings (the defaults when there are none); a damaged file is said in one sentence."""
    path = path or settings_path()
    if not path.is_file():
        return PacsSettings()
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return PacsSettings(
            our_ae=raw.get("our_ae", DEFAULT_OUR_AE),
            nodes=[PacsNode(**n) for n in raw.get("nodes", [])],
            listener=ListenerSettings(**raw.get("listener", {})),
            tls=TlsFiles(**raw.get("tls", {})),
        ).checked()
    except (ValueError, TypeError, AttributeError, PacsError) as exc:
        raise PacsError(
            f"The PACS settings in {path} cannot be read ({exc}); fix or delete the file and set them again."
        ) from exc


def save_settings(settings: PacsSettings, path: Path | None = None) -> Path:
    """Check and write the settings atomically; returns the file."""
    from acetadesk.base.files_atomic import atomic_write

    path = path or settings_path()
    good = settings.checked()
    return atomic_write(path, json.dumps(asdict(good), indent=2) + "\n")
