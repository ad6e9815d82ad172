"""DICOM TLS with certificates made by the `openssl` command: our client against Orthanc with
DicomTlsEnabled, dcmtk's storescu (+tls) against our listener, and the refusals."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from acetadesk.base.errors import PacsError
from acetadesk.pacs import query
from acetadesk.pacs.nodes import TlsFiles
from acetadesk.pacs.query import QueryCriteria
from acetadesk.pacs.retrieve import retrieve_series
from acetadesk.pacs.tls import client_context, server_context
from tests.pacs.conftest import OUR_AE, node_of, series_uid, start_orthanc


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> dict[str, Path]:
    """A CA, and a certificate for 'localhost'/127.0.0.1 and one for a client, signed by it."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is not installed")
    d = tmp_path_factory.mktemp("pki")
    new_key = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout"]
    for ca, title in (("ca", "AcetaDesk test CA"), ("other-ca", "Someone else's CA")):
        _openssl("req", "-x509", *new_key, str(d / f"{ca}.key"), "-out", str(d / f"{ca}.crt"), "-days", "2",
                 "-subj", f"/CN={title}")  # fmt: skip
    for name, ca in (("server", "ca"), ("client", "ca"), ("other", "other-ca")):
        ext = d / f"{name}.ext"
        ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n")
        subject = f"/CN={'localhost' if name == 'server' else name}"
        _openssl("req", *new_key, str(d / f"{name}.key"), "-out", str(d / f"{name}.csr"), "-subj", subject)
        _openssl("x509", "-req", "-in", str(d / f"{name}.csr"), "-CA", str(d / f"{ca}.crt"), "-CAkey",
                 str(d / f"{ca}.key"), "-CAcreateserial", "-out", str(d / f"{name}.crt"), "-days", "2",
                 "-extfile", str(ext))  # fmt: skip
    return {p.stem + p.suffix.replace(".", "_"): p for p in d.iterdir()}


def test_the_contexts_are_built_and_refuse_missing_files(pki, tmp_path):
    files = TlsFiles(str(pki["client_crt"]), str(pki["client_key"]), str(pki["ca_crt"]))
    client = client_context(files)
    assert client.check_hostname and client.verify_mode.name == "CERT_REQUIRED"
    assert client.minimum_version.name in ("TLSv1_2", "TLSv1_3")
    assert server_context(TlsFiles(str(pki["server_crt"]), str(pki["server_key"]), str(pki["ca_crt"])))
    with pytest.raises(PacsError, match="does not exist"):
        client_context(TlsFiles("", "", str(tmp_path / "missing.pem")))
    with pytest.raises(PacsError, match="no CA certificates"):
        server_context(TlsFiles(str(pki["server_crt"]), str(pki["server_key"]), ""))
    with pytest.raises(PacsError, match="PEM"):
        client_context(TlsFiles(str(pki["ca_srl"]), "", str(pki["ca_crt"])))


def test_query_and_retrieve_over_tls_from_orthanc(needs_orthanc, pki, tmp_path, our_port, phantom_series):
    tls = {
        "certificate": str(pki["server_crt"]),
        "private_key": str(pki["server_key"]),
        "trusted": str(pki["ca_crt"]),
    }
    server = start_orthanc(tmp_path / "orthanc", our_port, phantom_series, tls=tls)
    try:
        node = node_of(server, tls=True)
        node.host = "localhost"  # the name the certificate is for
        files = TlsFiles(str(pki["client_crt"]), str(pki["client_key"]), str(pki["ca_crt"]))
        assert query.echo(node, OUR_AE, files) > 0
        assert query.find(node, OUR_AE, QueryCriteria(), tls=files).series()
        r = retrieve_series(node, OUR_AE, series_uid(phantom_series), tmp_path / "s", tls=files)
        assert r.complete and r.received == len(phantom_series)
        # a PACS whose certificate our CA did not sign, or plain DICOM to a TLS port: refused
        stranger = TlsFiles(str(pki["client_crt"]), str(pki["client_key"]), str(pki["other-ca_crt"]))
        with pytest.raises(PacsError, match="TLS"):
            query.echo(node, OUR_AE, stranger)
        node.tls = False
        with pytest.raises(PacsError, match="expects TLS"):
            query.echo(node, OUR_AE)
    finally:
        server.stop()


def test_storescu_over_tls_to_the_listener(needs_dcmtk, pki, tmp_path, phantom_series):
    from acetadesk.pacs.listener import Listener
    from acetadesk.pacs.store import SeriesStore

    reports = []
    files = TlsFiles(str(pki["server_crt"]), str(pki["server_key"]), str(pki["ca_crt"]))
    store = SeriesStore(tmp_path / "in", 10**9, min_free_bytes=0)
    listener = Listener(store, OUR_AE, ["CT_SCANNER"], "127.0.0.1", 0, tls=files, on_series=reports.append)
    listener.start()
    base = ["storescu", "-aet", "CT_SCANNER", "-aec", OUR_AE, "+cf", str(pki["ca_crt"])]
    where = ["127.0.0.1", str(listener.port), *map(str, phantom_series[:5])]
    try:
        good = subprocess.run(
            [*base, "+tls", str(pki["client_key"]), str(pki["client_crt"]), *where],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        deadline = time.monotonic() + 20
        while not reports and time.monotonic() < deadline:
            time.sleep(0.05)
        anonymous = subprocess.run([*base, "+tla", *where], capture_output=True, text=True, timeout=60)
        plain = subprocess.run(
            ["storescu", "-aet", "CT_SCANNER", "-aec", OUR_AE, *where],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        listener.stop()
    assert good.returncode == 0, good.stderr
    assert [r.images for r in reports] == [5]
    assert anonymous.returncode != 0 and plain.returncode != 0  # no client certificate, no TLS: no images
    assert len(list((tmp_path / "in").rglob("*.dcm"))) == 5
