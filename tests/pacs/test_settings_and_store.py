"""PACS settings, the store's rules and the incomplete mark, without a network."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from acetadesk.base.errors import LoadError, PacsError
from acetadesk.pacs.nodes import (
    ListenerSettings,
    PacsNode,
    PacsSettings,
    check_ae_title,
    load_settings,
    parse_address,
    save_settings,
)
from acetadesk.pacs.store import NOT_MATCHING, OUT_OF_RESOURCES, SeriesStore, present_instances


def test_settings_round_trip_through_the_users_config_folder(tmp_path):
    settings = PacsSettings(
        our_ae="PREPROOM",
        nodes=[PacsNode("Main PACS", "HOSP_PACS", "pacs.example.org", 104, retrieve="move")],
        listener=ListenerSettings(port=11113, allowed=["CT_SCANNER"], max_gb=5),
    )
    path = save_settings(settings, tmp_path / "pacs.json")
    again = load_settings(path)
    assert again == settings.checked()
    assert again.node("Main PACS").retrieve == "move"
    with pytest.raises(PacsError, match="No PACS node called 'Other'"):
        again.node("Other")


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("", "is empty"),
        ("A" * 17, "at most 16"),
        ("BAD\\AE", "no backslash"),
        ("TAB\tAE", "no backslash"),
    ],
)
def test_ae_titles_are_checked_with_one_sentence(value, words):
    with pytest.raises(PacsError, match=words):
        check_ae_title(value)


def test_addresses_are_host_colon_port():
    assert parse_address("pacs.example.org:104") == ("pacs.example.org", 104)
    assert parse_address("[::1]:4242") == ("::1", 4242)
    for bad, words in (
        ("pacs.example.org", "not HOST:PORT"),
        ("pacs:0", "out of range"),
        ("pacs:x", "not a number"),
    ):
        with pytest.raises(PacsError, match=words):
            parse_address(bad)


def test_damaged_settings_file_is_one_sentence(tmp_path):
    path = tmp_path / "pacs.json"
    path.write_text('{"our_ae": "A\\\\B"}')
    with pytest.raises(PacsError, match=r"cannot be read .* fix or delete the file"):
        load_settings(path)


def test_store_writes_owner_only_and_never_twice(tmp_path):
    store = SeriesStore(tmp_path / "received", 10_000_000, min_free_bytes=0)
    first = store.store("1.2.3.4", "1.2.3", b"DICM" * 10)
    again = store.store("1.2.3.4", "1.2.3", b"other bytes")  # before it is durable, and after
    assert store.flush() == []
    assert store.store("1.2.3.4", "1.2.3", b"other bytes").new is False
    assert first.status == 0 and first.new and not again.new
    assert first.path.read_bytes() == b"DICM" * 10
    assert stat.S_IMODE(first.path.stat().st_mode) == 0o600
    assert stat.S_IMODE(first.path.parent.stat().st_mode) == 0o700
    assert stat.S_IMODE((tmp_path / "received").stat().st_mode) == 0o700
    assert present_instances(first.path.parent) == {"1.2.3.4"}


def test_store_refuses_uids_that_could_leave_the_folder(tmp_path):
    store = SeriesStore(tmp_path / "received", 10_000_000, min_free_bytes=0)
    for sop, series in (("../../etc/passwd", "1.2"), ("1.2", "../x"), ("1.2", ""), ("1." + "2" * 70, "1.2")):
        assert store.store(sop, series, b"x").status == NOT_MATCHING
    assert list((tmp_path / "received").rglob("*")) == []


def test_store_keeps_under_its_cap(tmp_path):
    store = SeriesStore(tmp_path / "received", 250, min_free_bytes=0)
    assert store.store("1.1", "1.9", b"x" * 100).status == 0
    assert store.store("1.2", "1.9", b"x" * 100).status == 0
    full = store.store("1.3", "1.9", b"x" * 100)
    store.flush()
    assert full.status == OUT_OF_RESOURCES and "limit of" in full.reason
    assert sorted(present_instances(tmp_path / "received" / "1.9")) == ["1.1", "1.2"]
    # a new store over the same folder counts what is there already
    assert (
        SeriesStore(tmp_path / "received", 250, min_free_bytes=0).store("1.4", "1.9", b"x" * 100).status != 0
    )


def test_store_refuses_another_series_when_told_one(tmp_path):
    store = SeriesStore(
        tmp_path, 10**6, folder_for=lambda _u: tmp_path / "out", only_series="1.2.3", min_free_bytes=0
    )
    assert store.store("1.5", "1.2.4", b"x").status == NOT_MATCHING
    assert store.store("1.5", "1.2.3", b"x").path == tmp_path / "out" / "1.5.dcm"


def test_a_series_marked_incomplete_is_refused_with_what_to_do(phantom_series, tmp_path):
    from acetadesk.imaging import incomplete
    from acetadesk.imaging.load import load_ct

    folder = tmp_path / "half"
    folder.mkdir()
    for p in phantom_series[:30]:
        (folder / p.name).write_bytes(p.read_bytes())
    incomplete.mark(folder, len(phantom_series), "Test PACS (ORTHANC at 127.0.0.1:4242)")
    with pytest.raises(LoadError) as exc:
        load_ct(folder)
    message = str(exc.value)
    source = "Test PACS (ORTHANC at 127.0.0.1:4242)"
    assert f"incomplete: its transfer from {source} stopped with 30 of {len(phantom_series)}" in message
    assert "retrieve it again" in message
    assert "\n" not in message
    from acetadesk.commands.series_cmd import format_listing
    from acetadesk.imaging.dicom import scan_folder

    listing = format_listing(scan_folder(folder).series)
    assert "no: the series is incomplete" in listing
    incomplete.clear(folder)
    assert load_ct(folder).shape_ijk[2] == 30  # once whole (here: declared so), it loads


def test_settings_never_hold_a_path_outside_the_config_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("ACETADESK_HOME", str(tmp_path))
    from acetadesk.pacs.nodes import settings_path

    assert Path(settings_path()).parent == tmp_path / "config"


def test_every_transfer_syntax_we_accept_is_one_the_loader_decodes():
    from pydicom.pixels.decoders.base import get_decoder

    from acetadesk.pacs.association import TRANSFER_SYNTAXES

    for uid in TRANSFER_SYNTAXES:
        if uid.is_compressed:
            assert get_decoder(uid).is_available, f"no decoder for {uid.name}"


def test_a_killed_writers_part_is_neither_loaded_nor_kept(phantom_series, tmp_path):
    import os
    import time

    from acetadesk.base.files_atomic import TEMP_PREFIX
    from acetadesk.imaging.load import load_ct

    folder = tmp_path / "received" / "1.2.3"
    folder.mkdir(parents=True)
    for p in phantom_series[:8]:
        (folder / p.name).write_bytes(p.read_bytes())
    part = folder / f"{TEMP_PREFIX}999999999-0badf00d-1.2.3.4.dcm"  # its writer (no such pid) was killed
    part.write_bytes(phantom_series[8].read_bytes()[:3000])
    old = time.time() - 3600
    os.utime(part, (old, old))
    assert load_ct(folder).shape_ijk[2] == 8  # the half image is not taken for a slice
    store = SeriesStore(tmp_path / "received", 10**9, min_free_bytes=0)
    assert store.store("1.2.3.5", "1.2.3", phantom_series[9].read_bytes()).new
    assert store.flush() == []
    assert not part.exists() and (folder / "1.2.3.5.dcm").is_file()
