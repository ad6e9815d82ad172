"""A small asymmetric 'bone' for fast reduction tests: a plate with a rim, a cup and a bar."""

from __future__ import annotations

import numpy as np

from acetadesk.imaging.volume import Volume


def toy_bone(spacing: float = 1.0) -> tuple[np.ndarray, Volume]:
    """A solid with no symmetry (plate, rim, cup, bar, knob) on a ~90 mm grid, and its Volume."""
    n = int(90 / spacing)
    z, y, x = (np.arange(n) * spacing - 45.0 for _ in range(3))
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    plate = (np.abs(xx + 0.15 * zz) < 3.0) & (yy**2 / 30**2 + zz**2 / 35**2 < 1)
    rim = (np.abs(np.hypot(yy, zz / 1.15) - 29.0) < 3.0) & (np.abs(xx + 0.15 * zz - 3) < 5)
    r = np.sqrt((xx - 12) ** 2 + (yy + 8) ** 2 + (zz + 14) ** 2)
    cup = (r < 15) & (r > 9) & (xx < 18)
    bar = (np.hypot(xx - 6, yy - 14) < 4) & (zz > -30) & (zz < 30)
    knob = np.sqrt((xx + 6) ** 2 + (yy - 20) ** 2 + (zz - 22) ** 2) < 6
    mask = plate | rim | cup | bar | knob
    vol = Volume(mask.astype(np.int16), (spacing,) * 3, (-45.0, -45.0, -45.0))
    return mask, vol
