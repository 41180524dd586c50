"""Shared fixtures."""

import numpy as np
import pytest

from gsmpc.plant import MujocoPlant, OdePlant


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
