"""A peer that rejects and closes at once can be read as having broken off before its A-ASSOCIATE-RJ
(seen against Orthanc under load): the association is asked once more, and its reason is said."""

from __future__ import annotations

import socket
import struct
import threading

import pytest

from acetadesk.base.errors import PacsError
from acetadesk.pacs.nodes import PacsNode
from acetadesk.pacs.query import echo

REJECT_CALLED_AE = struct.pack(">BBIBBBB", 0x03, 0x00, 4, 0x00, 0x01, 0x01, 0x07)
"""A-ASSOCIATE-RJ PDU: rejected permanent, by the service user, called AE title not recognised."""


class _Peer:
    """Answers each association request in turn with `answers` ('close' or 'reject'); a connection
    that sends nothing (the TCP check) is not counted."""

    def __init__(self, answers: list[str]) -> None:
        self.answers = list(answers)
        self.requests = 0
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while self.answers:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            with conn:
                conn.settimeout(5)
                try:
                    data = conn.recv(65536)
                except OSError:
                    continue
                if not data:
                    continue
                self.requests += 1
                if self.answers.pop(0) == "reject":
                    conn.sendall(REJECT_CALLED_AE)

    def close(self) -> None:
        self.server.close()


@pytest.mark.parametrize(
    ("answers", "words", "asked"),
    [
        (["close", "reject"], "refused the association: it is not called NOT_HERE", 2),
        (["reject"], "refused the association: it is not called NOT_HERE", 1),
        (["close", "close"], "broke off the connection before the association was accepted", 2),
    ],
)
def test_a_break_off_is_asked_once_more(answers, words, asked):
    peer = _Peer(answers)
    try:
        with pytest.raises(PacsError) as exc:
            echo(PacsNode("peer", "NOT_HERE", "127.0.0.1", peer.port), "ACETADESK")
    finally:
        peer.close()
    assert words in str(exc.value)
    assert peer.requests == asked
