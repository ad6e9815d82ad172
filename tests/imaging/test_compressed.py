"""Compressed transfer syntaxes beyond JPEG 2000: JPEG-LS and lossless JPEG (decoded by GDCM)."""

from __future__ import annotations

import numpy as np
import pydicom
import pytest

from acetadesk.imaging.dicom_write import write_dicom_series
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume

gdcm = pytest.importorskip("gdcm")


def _transcode(src, dst, syntax) -> None:
    dst.mkdir()
    for f in sorted(src.glob("*.dcm")):
        reader = gdcm.ImageReader()
        reader.SetFileName(str(f))
        assert reader.Read()
        change = gdcm.ImageChangeTransferSyntax()
        change.SetTransferSyntax(gdcm.TransferSyntax(syntax))
        change.SetInput(reader.GetImage())
        assert change.Change()
        writer = gdcm.ImageWriter()
        writer.SetFileName(str(dst / f.name))
        writer.SetFile(reader.GetFile())
        writer.SetImage(change.GetOutput())
        assert writer.Write()


@pytest.mark.parametrize(
    "syntax, name",
    [
        (gdcm.TransferSyntax.JPEGLSLossless, "JPEG-LS Lossless"),
        (gdcm.TransferSyntax.JPEGLosslessProcess14_1, "JPEG Lossless"),
    ],
)
def test_jpeg_ls_and_lossless_jpeg_series_read_back_exactly(tmp_path, syntax, name):
    rng = np.random.default_rng(5)
    vol = Volume(rng.normal(0, 300, (5, 48, 40)).astype(np.int16), (0.7, 0.7, 1.0), (10.0, -5.0, 2.0))
    write_dicom_series(vol, tmp_path / "plain", series_description="plain")
    _transcode(tmp_path / "plain", tmp_path / "packed", syntax)
    ds = pydicom.dcmread(next((tmp_path / "packed").glob("*.dcm")))
    assert ds.file_meta.TransferSyntaxUID.is_compressed
    assert ds.file_meta.TransferSyntaxUID.name.startswith(name)
    back = load_ct(tmp_path / "packed")
    assert back.same_grid(vol)
    np.testing.assert_array_equal(back.array, vol.array)
