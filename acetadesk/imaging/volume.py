"""The one volume type of the program: voxels and geometry in DICOM patient coordinates (LPS mm)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import SimpleITK as sitk


@dataclass
class PatientInfo:
    """Who the scan belongs to. Shown on screen only; never logged or exported unless asked."""

    name: str = ""
    patient_id: str = ""
    birth_date: str = ""
    study_date: str = ""
    study_description: str = ""
    series_description: str = ""
    modality: str = ""

    def __repr__(self) -> str:  # keep identity out of logs and tracebacks
        return "PatientInfo(<hidden>)"


@dataclass
class Volume:
    """A 3D image on a regular grid.

    `array` is indexed [k, j, i] (slice, row, column) as SimpleITK's GetArrayFromImage gives it;
    `spacing` and `origin` are (x, y, z) in mm; `direction` is a 3x3 matrix whose columns are the
    directions of the i, j, k axes in LPS patient coordinates.
    """

    array: np.ndarray
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))
    patient: PatientInfo = field(default_factory=PatientInfo, repr=False)
    warnings: list[str] = field(default_factory=list)
    source: str = ""

    def __post_init__(self) -> None:
        self.spacing = tuple(float(s) for s in self.spacing)  # type: ignore[assignment]
        self.origin = tuple(float(o) for o in self.origin)  # type: ignore[assignment]
        self.direction = np.asarray(self.direction, dtype=float).reshape(3, 3)
        if self.array.ndim != 3:
            raise ValueError(f"a volume needs a 3D array, got shape {self.array.shape}")

    @property
    def shape_ijk(self) -> tuple[int, int, int]:
        """Voxel counts along i, j, k (x-like, y-like, z-like)."""
        k, j, i = self.array.shape
        return i, j, k

    @property
    def voxel_volume_mm3(self) -> float:
        """Volume of one voxel in mm^3."""
        return float(np.prod(self.spacing))

    def index_to_physical(self, ijk: np.ndarray) -> np.ndarray:
        """Continuous (i, j, k) indices, shape (..., 3), to LPS mm."""
        ijk = np.asarray(ijk, dtype=float)
        return np.asarray(self.origin) + (ijk * np.asarray(self.spacing)) @ self.direction.T

    def physical_to_index(self, xyz: np.ndarray) -> np.ndarray:
        """LPS mm, shape (..., 3), to continuous (i, j, k) indices."""
        xyz = np.asarray(xyz, dtype=float)
        return ((xyz - np.asarray(self.origin)) @ np.linalg.inv(self.direction).T) / np.asarray(self.spacing)

    def index_to_physical_matrix(self) -> np.ndarray:
        """4x4 matrix taking homogeneous (i, j, k, 1) to LPS mm."""
        m = np.eye(4)
        m[:3, :3] = self.direction * np.asarray(self.spacing)[None, :]
        m[:3, 3] = self.origin
        return m

    def physical_bounds(self) -> np.ndarray:
        """Axis-aligned bounds (xmin, xmax, ymin, ymax, zmin, zmax) of voxel centres, LPS mm."""
        i, j, k = self.shape_ijk
        corners = np.array(
            [[a, b, c] for a in (0, i - 1) for b in (0, j - 1) for c in (0, k - 1)], dtype=float
        )
        p = self.index_to_physical(corners)
        return np.array(
            [p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max(), p[:, 2].min(), p[:, 2].max()]
        )

    def same_grid(self, other: Volume, tol: float = 1e-4) -> bool:
        """True when both volumes share shape, spacing, origin and direction."""
        return (
            self.array.shape == other.array.shape
            and np.allclose(self.spacing, other.spacing, atol=tol)
            and np.allclose(self.origin, other.origin, atol=tol)
            and np.allclose(self.direction, other.direction, atol=tol)
        )

    def with_array(self, array: np.ndarray) -> Volume:
        """A volume on the same grid holding other voxels (no patient info copied)."""
        if array.shape != self.array.shape:
            raise ValueError(f"shape {array.shape} does not match the grid {self.array.shape}")
        return Volume(array, self.spacing, self.origin, self.direction.copy(), source=self.source)

    def to_sitk(self) -> sitk.Image:
        """The volume as a SimpleITK image with its geometry."""
        img = sitk.GetImageFromArray(self.array)
        img.SetSpacing(self.spacing)
        img.SetOrigin(self.origin)
        img.SetDirection(tuple(self.direction.flatten()))
        return img

    @classmethod
    def from_sitk(cls, img: sitk.Image, **kwargs: object) -> Volume:
        """A volume from a 3D SimpleITK image (LPS geometry as SimpleITK holds it)."""
        if img.GetDimension() != 3:
            raise ValueError(f"expected a 3D image, got {img.GetDimension()}D")
        arr = sitk.GetArrayFromImage(img)
        return cls(
            arr,
            img.GetSpacing(),
            img.GetOrigin(),
            np.array(img.GetDirection()).reshape(3, 3),
            **kwargs,  # type: ignore[arg-type]
        )
