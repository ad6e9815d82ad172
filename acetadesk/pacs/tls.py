"""DICOM TLS (PS3.15 B.1, the BCP 195 profile): `ssl.SSLContext`s for pynetdicom from PEM files.

As a client we check the PACS's certificate against the site's CA and its host name, and show our
own certificate when one is set (most PACS ask for it). As the listener we require the sender's
certificate, signed by the same CA. TLS 1.2 at least.
"""

from __future__ import annotations

import ssl
from pathlib import Path

from acetadesk.base.errors import PacsError
from acetadesk.pacs.nodes import TlsFiles


def _file(path: str, what: str) -> str:
    p = Path(path).expanduser()
    if not p.is_file():
        raise PacsError(f"The TLS {what} {p} does not exist; set the PEM file in the PACS settings.")
    return str(p)


def _load(context: ssl.SSLContext, files: TlsFiles, need_own: bool) -> ssl.SSLContext:
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        context.load_verify_locations(cafile=_file(files.ca_certificates, "CA certificates"))
        if files.certificate or files.private_key or need_own:
            context.load_cert_chain(
                _file(files.certificate, "certificate"), _file(files.private_key or files.certificate, "key")
            )
    except ssl.SSLError as exc:
        raise PacsError(
            f"The TLS files cannot be used ({exc.reason or exc}); check they are PEM files."
        ) from exc
    return context


def client_context(files: TlsFiles) -> ssl.SSLContext:
    """The context for connecting to a PACS over TLS (its certificate and host name checked)."""
    if not files.configured:
        raise PacsError("TLS is on but no CA certificates are set; set them in the PACS settings.")
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH)
    context.check_hostname = True
    context.verify_mode = ssl.CERT_REQUIRED
    return _load(context, files, need_own=False)


def server_context(files: TlsFiles) -> ssl.SSLContext:
    """The listener's context: our certificate shown, the sender's required and checked."""
    if not files.configured:
        raise PacsError("TLS is on but no CA certificates are set; set them in the PACS settings.")
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.verify_mode = ssl.CERT_REQUIRED
    return _load(context, files, need_own=True)
