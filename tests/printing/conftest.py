"""Fixtures of the printing tests: Cura's definitions, the engine, and small test meshes."""

from __future__ import annotations

from pathlib import Path

import manifold3d
import numpy as np
import pytest
import trimesh

from acetadesk.base.errors import PrintingError


@pytest.fixture(scope="session")
def cura_resources() -> Path:
    """Cura's definitions (installed by scripts/setup.sh), or skip."""
    from acetadesk.printing.slicing.cura_resources import find_cura_resources

    try:
        return find_cura_resources()
    except PrintingError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def engine(cura_resources: Path) -> Path:
    """The CuraEngine executable, or skip."""
    from acetadesk.printing.slicing.engine import find_engine

    try:
        return find_engine()
    except PrintingError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def paper_profile(cura_resources: Path):
    """The shipped 'Ultimaker 2+ (paper settings)' profile."""
    from acetadesk.printing.slicing.profiles import get_profile

    return get_profile("ultimaker2_plus_paper")


def to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    """A manifold3d solid as a trimesh."""
    mesh = m.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def box(x: float, y: float, z: float) -> trimesh.Trimesh:
    """A solid box standing on z = 0, centred in x and y."""
    m = trimesh.creation.box((x, y, z))
    m.apply_translation((0, 0, z / 2))
    return m


def open_shell_box(x: float, y: float, z: float, wall: float = 0.8) -> trimesh.Trimesh:
    """A box with walls and floor ``wall`` thick and no lid (a cup): the hollow 0.8 mm shell."""
    outer = manifold3d.Manifold.cube((x, y, z), True).translate((0, 0, z / 2))
    inner = manifold3d.Manifold.cube((x - 2 * wall, y - 2 * wall, z), True).translate((0, 0, z / 2 + wall))
    return to_trimesh(outer - inner)


def mushroom() -> trimesh.Trimesh:
    """A 10 mm pillar under a 40 x 40 x 5 mm cap: a flat overhang that needs support."""
    pillar = manifold3d.Manifold.cube((10, 10, 10), True).translate((0, 0, 5))
    cap = manifold3d.Manifold.cube((40, 40, 5), True).translate((0, 0, 12.5))
    return to_trimesh(pillar + cap)


@pytest.fixture(scope="session")
def small_box_stl(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20 x 20 x 10 mm box as STL."""
    path = tmp_path_factory.mktemp("models") / "box.stl"
    box(20, 20, 10).export(path)
    return path


@pytest.fixture(scope="session")
def mushroom_stl(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The overhang model as STL."""
    path = tmp_path_factory.mktemp("models") / "mushroom.stl"
    mushroom().export(path)
    return path


@pytest.fixture(autouse=True, scope="session")
def _simulator_urls() -> None:
    """``um2sim://`` URLs open the simulated printer (whoever uses the simulator registers it)."""
    from acetadesk.printing import simulator

    simulator.register()
