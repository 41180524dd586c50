"""Shared fixtures."""

import numpy as np
import pytest

# The plants' own modules, not the package's lazy names: the conftest must import without calling
# gsmpc.plant.__getattr__, whose mutants mutation testing switches on (a conftest that fails to
# import stops pytest before any test runs).
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.plant.ode import OdePlant


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def mujoco_plant():
    return MujocoPlant()


@pytest.fixture
def ode_plant():
    return OdePlant()


@pytest.fixture(params=["mujoco", "ode"])
def any_plant(request):
    return MujocoPlant() if request.param == "mujoco" else OdePlant()
