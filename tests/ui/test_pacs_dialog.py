""" "From PACS" in the real window against a real Orthanc: search, the results, retrieve, the series
loads; the Received tab lists what a sender pushed to the listener and deletes a patient's images.
Screenshots of both tabs go to tests/_artifacts/screenshots."""

from __future__ import annotations

import pytest

from tests.pacs.peers import Orthanc, free_port, orthanc_binary

pytestmark = [pytest.mark.gui, pytest.mark.slow]

OUR_AE = "ACETADESK"
SCANNER = "CT_SCANNER"


@pytest.fixture
def pacs(tmp_path, phantom_dicom):
    """Orthanc holding the GUI tests' phantom, and PACS settings that name it (removed afterwards)."""
    if orthanc_binary() is None:
        pytest.skip("Orthanc is not installed (apt-get install orthanc; CI has it)")
    from acetadesk.pacs.nodes import ListenerSettings, PacsNode, PacsSettings, save_settings, settings_path

    our_port = free_port()
    server = Orthanc(tmp_path / "orthanc", {OUR_AE: ("127.0.0.1", our_port)}).start()
    server.upload(sorted(phantom_dicom.glob("*.dcm")))
    # what a PACS holds besides: an earlier study of the same patient (two series) and another patient
    small = _small_series(tmp_path / "small")
    study = "1.2.826.0.1.3680043.8.498.1001"
    server.upload(
        _copy(small, tmp_path / "s1", study, "1.2.826.0.1.3680043.8.498.1002", "Pelvis 6 mm", "20260611")
    )
    server.upload(
        _copy(small, tmp_path / "s2", study, "1.2.826.0.1.3680043.8.498.1003", "Bone 6 mm", "20260611")
    )
    server.upload(
        _copy(small, tmp_path / "s3", "1.2.826.0.1.3680043.8.498.2001", "1.2.826.0.1.3680043.8.498.2002",
              "Abdomen 6 mm", "20261130", ("OTHER^PATIENT", "OTHER-0002"))
    )  # fmt: skip
    node = PacsNode("Hospital PACS", server.aet, "127.0.0.1", server.dicom_port)
    listener = ListenerSettings(host="127.0.0.1", port=our_port, allowed=[SCANNER])
    save_settings(PacsSettings(OUR_AE, [node], listener))
    yield server
    server.stop()
    settings_path().unlink(missing_ok=True)


def _small_series(folder):
    """The phantom at 6 mm (38 images of 30 x 30)."""
    from acetadesk.sample.phantom import PhantomSpec, write_phantom_case

    write_phantom_case(folder, PhantomSpec(spacing=(6.0, 6.0, 6.0)))
    return sorted(folder.glob("*.dcm"))


def _copy(files, folder, study_uid, series_uid, description, date, patient=None):
    """`files` as another series (and study, and patient when given)."""
    import pydicom

    folder.mkdir()
    out = []
    for i, p in enumerate(files):
        ds = pydicom.dcmread(p)
        ds.StudyInstanceUID, ds.SeriesInstanceUID = study_uid, series_uid
        ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = f"{series_uid}.{i + 1}"
        ds.SeriesDescription, ds.StudyDate, ds.SeriesDate = description, date, date
        ds.SeriesNumber = int(series_uid.rsplit(".", 1)[1]) % 1000
        ds.StudyDescription = "Pelvis, after the fall in June" if patient is None else "Abdomen"
        if patient is not None:
            ds.PatientName, ds.PatientID = patient
        ds.save_as(folder / p.name)
        out.append(folder / p.name)
    return out


def _other_patients_series(folder):
    """A small series of another patient (a scanner's push)."""
    uids = ("1.2.826.0.1.3680043.8.498.3001", "1.2.826.0.1.3680043.8.498.3002")
    patient = ("THIRD^PATIENT", "THIRD-0003")
    return _copy(
        _small_series(folder / "phantom"),
        folder / "pushed",
        *uids,
        "Pushed by the scanner",
        "20261223",
        patient,
    )


@pytest.mark.timeout(240)
def test_search_retrieve_open_and_received(window, pacs, phantom_dicom, screenshot_dir, tmp_path):
    from PySide6.QtWidgets import QApplication

    w, c = window.w, window.c
    w.actions_["open_pacs"].trigger()
    dialog = w.pacs.dialog
    window.wait(lambda: dialog.isVisible(), 10, "the dialog")
    assert dialog.node.count() == 1 and "Hospital PACS" in dialog.node.currentText()
    dialog.fields["patient_id"].setText("ACETA-0001")
    dialog.search_button.click()
    window.wait(lambda: dialog.found is not None and not dialog.host.busy, 60, "the search")
    tree = dialog.tree
    assert tree.topLevelItemCount() == 2  # the other patient's study does not match
    study, earlier = tree.topLevelItem(0), tree.topLevelItem(1)  # newest first
    assert study.text(0) == "PHANTOM^HEMIPELVIS" and study.text(1) == "ACETA-0001"
    assert study.text(2) == "2026-12-14" and earlier.text(2) == "2026-06-11"
    assert study.childCount() == 1 and earlier.childCount() == 2
    assert {earlier.child(i).text(3) for i in range(2)} == {"Pelvis 6 mm", "Bone 6 mm"}
    series = study.child(0)
    images = len(list(phantom_dicom.glob("*.dcm")))
    assert series.text(3) == "Phantom CT 0.75 mm" and series.text(4) == "CT" and series.text(5) == str(images)
    assert dialog.summary.text() == "2 studies, 3 series."
    assert dialog.selected_series().description == "Phantom CT 0.75 mm"  # the newest study's first series
    assert dialog.retrieve_button.isEnabled() and dialog.stage.text() == ""
    window.settle()
    path = screenshot_dir / "pacs_dialog_results.png"
    assert dialog.grab().save(str(path))
    dialog.fields["patient_id"].clear()
    dialog.search_button.click()
    window.wait(
        lambda: not dialog.host.busy and dialog.tree.topLevelItemCount() == 3, 60, "the search of all"
    )
    assert dialog.summary.text() == "3 studies, 4 series."
    dialog.fields["patient_id"].setText("ACETA-0001")
    dialog.search_button.click()
    window.wait(lambda: not dialog.host.busy and dialog.tree.topLevelItemCount() == 2, 60, "the search again")

    stages: list[str] = []
    dialog.host.progress.connect(lambda _j, stage, _f: stages.append(stage))
    dialog.retrieve_button.click()
    window.wait(lambda: c.volume is not None and not c.busy, 90, "the retrieved CT to load")
    assert not dialog.isVisible()
    assert c.volume.shape_ijk[2] == images
    assert c.ct_path.parent == w.pacs.service.cache
    assert any(f"{images} of {images} images" in s for s in stages)  # per-image progress reached the end
    assert not window.errors(), window.errors()
    w.go_to("load")
    window.shot("pacs_retrieved_loaded")  # the Load step with its "From PACS..." button, the CT loaded

    # a scanner pushes another patient's series to the listener started from the Received tab
    w.actions_["open_pacs"].trigger()
    dialog.tabs.setCurrentIndex(1)
    received = dialog.received
    assert received.table.rowCount() == 1  # the retrieved series is there
    received.listen.click()
    window.wait(lambda: w.pacs.service.listening, 10, "the listener")
    from pynetdicom import AE
    from pynetdicom.sop_class import CTImageStorage  # type: ignore[attr-defined]

    pushed = _other_patients_series(tmp_path / "scanner")
    sender = AE(ae_title=SCANNER)
    sender.add_requested_context(CTImageStorage)
    assoc = sender.associate("127.0.0.1", w.pacs.service.listener.port, ae_title=OUR_AE)
    assert assoc.is_established
    for p in pushed:
        assert assoc.send_c_store(p).Status == 0
    assoc.release()
    window.wait(lambda: received.table.rowCount() == 2, 20, "the pushed series in the list")
    assert f"Received {len(pushed)} images" in received.message.text()
    patients = {received.table.item(r, 1).text() for r in range(2)}
    assert patients == {"PHANTOM^HEMIPELVIS", "THIRD^PATIENT"}
    window.settle()
    QApplication.processEvents()
    assert dialog.grab().save(str(screenshot_dir / "pacs_dialog_received.png"))

    # the case is done: delete the other patient's images (asked first)
    row = next(r for r in range(2) if received.table.item(r, 1).text() == "THIRD^PATIENT")
    received.table.selectRow(row)
    window.answers.append(True)
    received.delete.click()
    assert "Delete the 1 received series of THIRD^PATIENT" in window.questions[-1]
    assert received.table.rowCount() == 1 and received.table.item(0, 1).text() == "PHANTOM^HEMIPELVIS"
    assert "Deleted 1 series" in received.message.text()
    received.listen.click()
    window.wait(lambda: not w.pacs.service.listening, 10, "the listener to stop")
    dialog.hide()


@pytest.mark.timeout(120)
def test_settings_dialog_tests_a_node_and_refuses_bad_values(window, pacs, screenshot_dir):
    from acetadesk.pacs.nodes import load_settings
    from acetadesk.ui.pacs.settings_dialog import PacsSettingsDialog

    w = window.w
    dialog = PacsSettingsDialog(w.pacs.service, w)
    dialog.show()
    dialog.nodes.selectRow(0)
    dialog.test.click()
    window.wait(lambda: "answered C-ECHO" in dialog.test_result.text(), 60, "the C-ECHO")
    dialog.nodes.item(0, 1).setText("WRONG_AE")
    dialog.test.click()
    try:
        window.wait(lambda: "refused the association" in dialog.test_result.text(), 60, "the refusal")
    except AssertionError as exc:
        raise AssertionError(f"{exc}; the dialog said {dialog.test_result.text()!r}") from None
    assert dialog.grab().save(str(screenshot_dir / "pacs_settings.png"))
    dialog.our_ae.setText("A\\B")
    dialog._save()
    assert dialog.isVisible() and "no backslash" in dialog.error.text()
    assert load_settings().our_ae == OUR_AE  # nothing was saved
    dialog.our_ae.setText("PREPROOM")
    dialog.nodes.item(0, 1).setText(pacs.aet)
    dialog._save()
    assert not dialog.isVisible() and load_settings().our_ae == "PREPROOM"
