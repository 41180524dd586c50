"""What gsmpc reads from the MJCF without MuJoCo (the physics step, the drawing's geometry), against
the model MuJoCo compiles from the same file: the shipped one and one edited here."""

import re

import mujoco
import numpy as np
import pytest

from gsmpc.model.mjcf import Geometry, geometry, physics_dt
from gsmpc.model.params import model_path


def edited(tmp_path, subs, name="edited.xml"):
    """models/cips.xml with each (old, new) of ``subs`` replaced once, written to tmp_path."""
    xml = model_path().read_text()
    for old, new in subs:
        xml, n = re.subn(old, new, xml)
        assert n == 1, old  # the MJCF still has the text this test edits
    path = tmp_path / name
    path.write_text(xml)
    return path


OTHER = [  # every number geometry() and physics_dt() read, changed
    (r'timestep="0.001"', 'timestep="0.0025"'),
    (r'size="60 0.02 0.02" pos="20 0 -0.08"', 'size="45 0.03 0.025" pos="15 0.5 -0.1"'),
    (r'size="0.2 0.12 0.06"', 'size="0.3 0.14 0.07"'),
    (r'fromto="0 0 0 0 0 1" size="0.02"', 'fromto="0 0 0 0 0 1" size="0.015"'),
    (r'pos="0 0 0.5" size="0.045"', 'pos="0 0 0.5" size="0.06"'),
]


def compiled_geometry(path) -> tuple[float, Geometry]:
    """The same quantities, from the model MuJoCo compiles."""
    m = mujoco.MjModel.from_xml_path(str(path))
    size = lambda name: tuple(float(v) for v in m.geom(name).size)  # noqa: E731
    return float(m.opt.timestep), Geometry(
        cart_half_size=size("cart"), rail_center=tuple(float(v) for v in m.geom("rail").pos),
        rail_half_size=size("rail"), pole_radius=size("pole")[0], bob_radius=size("bob")[0])


def test_shipped_model_physics_step_and_geometry():
    dt, geo = compiled_geometry(model_path())
    assert physics_dt() == dt == 0.001
    assert geometry() == geo
    assert geometry() == Geometry((0.2, 0.12, 0.06), (20.0, 0.0, -0.08), (60.0, 0.02, 0.02), 0.02, 0.045)


def test_another_file_is_read_from_its_path(tmp_path):
    path = edited(tmp_path, OTHER)
    dt, geo = compiled_geometry(path)
    assert physics_dt(path) == dt == 0.0025 and physics_dt(str(path)) == 0.0025
    got = geometry(path)
    assert got == geo and got == geometry(str(path))
    assert got == Geometry((0.3, 0.14, 0.07), (15.0, 0.5, -0.1), (45.0, 0.03, 0.025), 0.015, 0.06)
    assert physics_dt() == 0.001 and geometry() != got  # the shipped file is still the default


def test_geometry_is_frozen_tuples_of_floats():
    geo = geometry()
    for v in (geo.cart_half_size, geo.rail_center, geo.rail_half_size):
        assert type(v) is tuple and all(type(c) is float for c in v)
    assert type(geo.pole_radius) is float and type(geo.bob_radius) is float
    assert hash(geo) == hash(geometry())  # frozen and hashable: a value
    with pytest.raises(AttributeError):
        geo.pole_radius = 1.0


@pytest.mark.parametrize("geom", ["cart", "rail", "pole", "bob"])
def test_a_missing_geom_is_named_with_its_file(tmp_path, geom):
    path = edited(tmp_path, [(f'name="{geom}" class="visual"', f'name="{geom}_renamed" class="visual"')])
    with pytest.raises(KeyError) as e:
        geometry(path)
    assert e.value.args[0] == f"{path}: no geom named {geom!r}"


def test_physics_step_is_read_as_a_float(tmp_path):
    path = edited(tmp_path, [(r'timestep="0.001"', 'timestep="1e-3"')])
    assert physics_dt(path) == 0.001 and type(physics_dt(path)) is float
    assert np.isclose(physics_dt(path), mujoco.MjModel.from_xml_path(str(path)).opt.timestep)
