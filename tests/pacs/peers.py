"""Independent DICOM peers for the PACS tests and the bench: Debian's Orthanc and dcmtk's tools.

`Orthanc` starts the real server on free loopback ports with a generated configuration (its own
storage folder, our AE title registered as a modality for C-MOVE, no plugins), waits for its REST
API (`GET /statistics`), uploads files with `POST /instances` and stops it by its process id. The
system's Orthanc service is never used. `free_port` gives an unused loopback port.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from collections.abc import Iterable
from pathlib import Path

ORTHANC_BINARY = "Orthanc"
ORTHANC_AE = "ORTHANC"
DCMTK_TOOLS = ("storescu", "findscu", "echoscu")


def orthanc_binary() -> str | None:
    """Debian's Orthanc server (/usr/sbin/Orthanc), or None where it is not installed."""
    return shutil.which(ORTHANC_BINARY) or next(
        (p for p in ("/usr/sbin/Orthanc", "/usr/local/sbin/Orthanc") if os.access(p, os.X_OK)), None
    )


def dcmtk_missing() -> list[str]:
    """The dcmtk tools the tests use that are not on PATH."""
    return [t for t in DCMTK_TOOLS if shutil.which(t) is None]


def free_port() -> int:
    """A TCP port nobody listens on at 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Orthanc:
    """One Orthanc server in `folder` (configuration, storage, log), on loopback only."""

    def __init__(
        self,
        folder: Path,
        modalities: dict[str, tuple[str, int]] | None = None,
        aet: str = ORTHANC_AE,
        tls: dict[str, str] | None = None,
        extra: dict | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.aet = aet
        self.http_port = free_port()
        self.dicom_port = free_port()
        self.modalities = dict(modalities or {})
        self.tls = tls
        self.extra = dict(extra or {})
        self.process: subprocess.Popen | None = None
        self.log_path = self.folder / "orthanc.log"

    @property
    def url(self) -> str:
        """The REST API's base URL."""
        return f"http://127.0.0.1:{self.http_port}"

    def configuration(self) -> dict:
        """The JSON configuration Orthanc is started with."""
        config = {
            "Name": "AcetaDesk test PACS",
            "StorageDirectory": str(self.folder / "storage"),
            "IndexDirectory": str(self.folder / "storage"),
            "StorageCompression": False,
            "Plugins": [],
            "HttpServerEnabled": True,
            "HttpPort": self.http_port,
            "RemoteAccessAllowed": False,
            "AuthenticationEnabled": False,
            "DicomServerEnabled": True,
            "DicomAet": self.aet,
            "DicomPort": self.dicom_port,
            "DicomCheckCalledAet": True,
            "DicomAlwaysAllowEcho": True,
            "DicomAlwaysAllowStore": True,
            "DicomAlwaysAllowFind": False,
            "DicomAlwaysAllowGet": False,
            "DicomAlwaysAllowMove": False,
            "DicomModalities": {
                name.lower(): [name, "127.0.0.1", port] for name, (_host, port) in self.modalities.items()
            },
            "DicomScpTimeout": 30,
            "ConcurrentJobs": 2,
            "SaveJobs": False,
            "StableAge": 1,
            "MaximumPduLength": 65536,
        }
        if self.tls:
            config.update(
                {
                    "DicomTlsEnabled": True,
                    "DicomTlsCertificate": self.tls["certificate"],
                    "DicomTlsPrivateKey": self.tls["private_key"],
                    "DicomTlsTrustedCertificates": self.tls["trusted"],
                    "DicomTlsRemoteCertificateRequired": bool(self.tls.get("client_certificate", True)),
                }
            )
        config.update(self.extra)
        return config

    def start(self, timeout_s: float = 30.0) -> Orthanc:
        """Start the server and wait until its REST API answers."""
        binary = orthanc_binary()
        if binary is None:
            raise RuntimeError("Orthanc is not installed (apt-get install orthanc)")
        config = self.folder / "orthanc.json"
        config.write_text(json.dumps(self.configuration(), indent=2))
        log = open(self.log_path, "ab")  # noqa: SIM115 (kept open while the server runs)
        self.process = subprocess.Popen(
            [binary, "--no-jobs", str(config)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=self.folder,
        )
        log.close()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"Orthanc exited at start: {self.log_tail()}")
            try:
                self.get("/statistics")
                return self
            except (urllib.error.URLError, ConnectionError, OSError):
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"Orthanc did not answer in {timeout_s:g} s: {self.log_tail()}")

    def log_tail(self, chars: int = 2000) -> str:
        """The end of Orthanc's log (for failure messages)."""
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def request(self, method: str, path: str, body: bytes | None = None, content_type: str = "") -> bytes:
        """One REST call; the body of the answer."""
        req = urllib.request.Request(self.url + path, data=body, method=method)
        if content_type:
            req.add_header("Content-Type", content_type)
        with urllib.request.urlopen(req, timeout=60) as answer:
            return answer.read()

    def get(self, path: str):
        """GET a REST resource as JSON."""
        return json.loads(self.request("GET", path))

    def upload(self, files: Iterable[Path]) -> list[str]:
        """POST every file to /instances; the Orthanc ids of the instances."""
        ids = []
        for path in files:
            answer = json.loads(
                self.request("POST", "/instances", Path(path).read_bytes(), "application/dicom")
            )
            if answer.get("Status") not in ("Success", "AlreadyStored"):
                raise RuntimeError(f"Orthanc refused {path}: {answer}")
            ids.append(answer["ID"])
        return ids

    def instance_count(self) -> int:
        """How many instances the server holds."""
        return int(self.get("/statistics")["CountInstances"])

    def kill(self) -> None:
        """End the server at once (SIGKILL), as a crash or a pulled cable would."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10)

    def stop(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after 10 s)."""
        if self.process is None or self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.kill()

    def __enter__(self) -> Orthanc:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
