"""Synthetic volumes and DICOM series for the loader tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from acetadesk.imaging.dicom_write import write_dicom_series
from acetadesk.imaging.volume import PatientInfo, Volume

PATIENT = PatientInfo(name="Doe^Jane", patient_id="SECRET-4711", birth_date="19600101")


def rotation(axis: str, degrees: float) -> np.ndarray:
    """A right-handed rotation matrix about x, y or z."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    m = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return np.array(m, float)


def make_volume(
    shape_kji: tuple[int, int, int] = (12, 40, 48),
    spacing: tuple[float, float, float] = (0.8, 0.9, 2.0),
    origin: tuple[float, float, float] = (-20.0, 35.0, 110.0),
    direction: np.ndarray | None = None,
) -> Volume:
    """A volume whose every slice differs (so a wrong slice order shows), values in HU."""
    k, j, i = np.indices(shape_kji)
    array = (-1000 + 100 * k + 3 * j + i).astype(np.int16)
    d = rotation("z", 15.0) @ rotation("x", -10.0) if direction is None else direction
    return Volume(array, spacing, origin, d)


@pytest.fixture
def volume() -> Volume:
    """A small oblique test volume."""
    return make_volume()


@pytest.fixture
def write_series(tmp_path: Path) -> Callable[..., tuple[Volume, list[Path]]]:
    """Write a volume as a DICOM series in a fresh folder; returns (volume, files)."""
    count = 0

    def write(
        vol: Volume | None = None, folder: Path | None = None, **kwargs: object
    ) -> tuple[Volume, list[Path]]:
        nonlocal count
        count += 1
        vol = vol if vol is not None else make_volume()
        kwargs.setdefault("patient", PATIENT)
        kwargs.setdefault("anonymize", False)
        files = write_dicom_series(vol, folder or tmp_path / f"series{count}", **kwargs)
        return vol, files

    return write
