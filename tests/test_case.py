"""A case folder: saved and reopened exactly as left, de-identified, recoverable after a crash."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import pyvista as pv

from acetadesk import case as case_mod
from acetadesk.base.errors import CaseError
from acetadesk.case import Case, CtReference, open_case, recoverable_sessions, save_case
from acetadesk.imaging.files import write_volume_file
from acetadesk.imaging.volume import PatientInfo, Volume
from acetadesk.segmentation.brush import brush_stroke
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.segmentation.threshold import apply_threshold


def _volume(patient_name: str = "Mustermann^Erika") -> Volume:
    arr = np.full((20, 24, 28), -1000, dtype=np.int16)
    arr[5:15, 6:18, 7:21] = 600
    vol = Volume(arr, (0.8, 0.8, 1.5), (-10.0, 5.0, 30.0), np.diag([-1.0, -1.0, 1.0]))
    vol.patient = PatientInfo(name=patient_name, patient_id="PID778899", birth_date="19600101")
    return vol


def _edited(vol: Volume) -> LabelMap:
    lm = LabelMap(vol)
    apply_threshold(lm, 250)
    centre = vol.index_to_physical(np.array([14.0, 12.0, 10.0]))
    brush_stroke(lm, [centre], 2.0, paint=False)
    brush_stroke(lm, [centre + 1.0], 1.0, paint=True)
    lm.undo()  # an undone edit is not in the saved history
    return lm


def test_saved_case_reopens_with_mask_and_undo_history(tmp_path):
    vol = _volume()
    ct = tmp_path / "ct" / "scan.nrrd"
    ct.parent.mkdir()
    write_volume_file(vol, ct)
    lm = _edited(vol)
    case = Case(
        label="Case A",
        ct=CtReference.of(vol, ct, None),
        threshold={"lower_hu": 250, "upper_hu": None},
        filter_parameters={"gap_mm": 1.0},
        ui_state={"step": "segment", "window": 1800},
    )
    t0 = time.time() - 2.0
    case.record_step("threshold", t0, {"lower_hu": 250}, {"voxels": lm.voxel_count})
    shell = pv.Sphere(radius=5.0)
    folder = save_case(tmp_path / "a.acetacase", case, lm, {"shell": shell}, ct_volume=vol)

    opened = open_case(folder)
    again = opened.case
    assert again.label == "Case A" and again.case_id == case.case_id
    assert again.ui_state == {"step": "segment", "window": 1800}
    assert again.history == ["Threshold 250 HU", "Erase 2 mm"]
    assert again.record[0].step == "threshold" and again.record[0].duration_s >= 2.0
    assert again.record[0].result == {"voxels": lm.voxel_count}
    vol2 = opened.load_ct()
    lm2 = opened.segmentation().labelmap(vol2)
    assert np.array_equal(lm2.mask, lm.mask)
    assert lm2.history() == lm.history()
    assert lm2.undo() == "Erase 2 mm" and lm.undo() == "Erase 2 mm"
    assert np.array_equal(lm2.mask, lm.mask)
    assert lm2.undo() == "Threshold 250 HU"
    assert lm2.voxel_count == 0  # back to the empty start
    model = opened.read_model("shell")
    assert model.n_points == pytest.approx(shell.n_points, rel=0.05)
    assert again.models["shell"]["file"] == "models/shell.stl"


def test_case_is_deidentified_unless_asked(tmp_path):
    vol = _volume()
    named = tmp_path / "Mustermann_Erika" / "scan.nrrd"
    named.parent.mkdir()
    write_volume_file(vol, named)
    lm = _edited(vol)
    case = Case(label="Case B", ct=CtReference.of(vol, named, None))
    folder = save_case(tmp_path / "b.acetacase", case, lm, ct_volume=vol)
    blob = b"".join(p.read_bytes() for p in folder.rglob("*") if p.is_file())
    for secret in (b"Mustermann", b"Erika", b"PID778899", b"19600101"):
        assert secret.lower() not in blob.lower()
    manifest = json.loads((folder / "case.json").read_text())
    assert manifest["ct"]["path"] is None and manifest["ct"]["embedded"] == "ct.nrrd"
    assert manifest["patient"] is None
    # the embedded copy reopens the case without the original
    named.unlink()
    opened = open_case(folder)
    assert np.array_equal(opened.load_ct().array, vol.array)

    kept = save_case(
        tmp_path / "c.acetacase",
        Case(label="Case C", ct=CtReference.of(vol, None, None)),
        lm,
        ct_volume=vol,
        include_patient=True,
    )
    assert json.loads((kept / "case.json").read_text())["patient"]["name"] == "Mustermann^Erika"


def test_case_refuses_a_different_ct_and_a_missing_one(tmp_path):
    vol = _volume("Anon")
    ct = tmp_path / "scan.nrrd"
    write_volume_file(vol, ct)
    case = Case(label="D", ct=CtReference.of(vol, ct, None))
    folder = save_case(tmp_path / "d.acetacase", case, LabelMap(vol))
    other = Volume(vol.array[:, :, :-2].copy(), vol.spacing, vol.origin, vol.direction)
    write_volume_file(other, ct)
    with pytest.raises(CaseError, match="not the one this case was made on"):
        open_case(folder).load_ct()
    ct.unlink()
    with pytest.raises(CaseError, match="no longer at"):
        open_case(folder).load_ct()
    with pytest.raises(CaseError, match="not an AcetaDesk case"):
        open_case(tmp_path)


def test_a_damaged_segmentation_gives_a_case_error(tmp_path):
    vol = _volume("Anon")
    folder = save_case(
        tmp_path / "e.acetacase", Case(label="E", ct=CtReference.of(vol, None, None)), _edited(vol)
    )
    (folder / "segmentation.npz").write_bytes(b"garbage")
    with pytest.raises(CaseError, match="damaged"):
        open_case(folder).segmentation()


def test_a_crashed_session_is_offered_for_recovery(tmp_path):
    vol = _volume("Anon")
    case = Case(label="Case F", ct=CtReference.of(vol, None, None))
    folder = save_case(case_mod.autosave_folder(case), case, _edited(vol))
    # a child process takes a lock on that case and dies without releasing it
    code = (
        "import os; from pathlib import Path; from acetadesk.case import SessionLock; "
        f"SessionLock().update(Path({str(folder)!r})); os._exit(1)"
    )
    subprocess.run([sys.executable, "-c", code], check=False, env=dict(os.environ))
    found = [r for r in recoverable_sessions() if r.folder == folder]
    assert len(found) == 1 and found[0].label == "Case F" and found[0].autosaved
    # this process's own lock is never offered
    mine = case_mod.SessionLock()
    mine.update(folder)
    assert len([r for r in recoverable_sessions() if r.folder == folder]) == 1
    mine.release()
    case_mod.dismiss_recovery(found[0], delete_autosave=True)
    assert not folder.exists()
    assert not [r for r in recoverable_sessions() if r.folder == folder]


def test_an_interrupted_save_keeps_the_previous_manifest(tmp_path, monkeypatch):
    vol = _volume("Anon")
    case = Case(label="Case G", ct=CtReference.of(vol, None, None))
    folder = save_case(tmp_path / "g.acetacase", case)

    def boom(*_a, **_k):
        raise OSError(28, "No space left on device")

    case.label = "Case G renamed"
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(CaseError, match="disk is full"):
        save_case(folder, case)
    monkeypatch.undo()
    assert open_case(folder).case.label == "Case G"
    assert not [p for p in folder.iterdir() if p.name.startswith((".tmp-", ".acetadesk-tmp-"))]


def test_a_model_written_already_is_copied_into_the_case(tmp_path):
    vol = _volume("Anon")
    written = tmp_path / "shell_from_the_filter.stl"
    pv.Sphere(radius=4.0).save(written)
    case = Case(label="Case H", ct=CtReference.of(vol, None, None))
    folder = save_case(tmp_path / "h.acetacase", case, meshes={"shell": written})
    assert (folder / "models" / "shell.stl").read_bytes() == written.read_bytes()
    assert open_case(folder).read_model("shell").n_points > 50
    with pytest.raises(CaseError, match=r"must be a \.vtp file"):
        save_case(folder, case, meshes={"surface": written})


@pytest.mark.parametrize("shape", [(37, 13, 11), (3, 5, 7), (64, 9, 10)])
def test_mask_packed_in_slabs_equals_packbits(shape, monkeypatch):
    from acetadesk.segmentation import labelmap

    monkeypatch.setattr(labelmap, "SLAB_VOXELS", 300)
    mask = np.random.default_rng(3).random(shape) > 0.6
    assert np.array_equal(labelmap.pack_mask(mask), np.packbits(mask, axis=None))
