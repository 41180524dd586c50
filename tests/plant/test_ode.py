"""The ODE plant (plant/ode.py): eq. 14 by RK4, at parameters other than Table 1's against the
Lagrangian's model (tests/lagrangian.py); its step size and initial state."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gsmpc.plant import make_plant
from gsmpc.plant.ode import OdePlant

from lagrangian import P, lagrange


def test_ode_plant_integrates_the_given_parameters():
    plant = OdePlant(params=P)
    X0, U = np.array([0.0, 0.5, 0.3, -0.2]), (5.0, 0.3, -0.4)
    plant.reset(X0)
    for _ in range(200):
        X = plant.step(*U)
    sol = solve_ivp(lambda t, x: lagrange(x, U, P), (0.0, 200 * plant.dt), X0, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(X, sol.y[:, -1], rtol=1e-8, atol=1e-9)
    assert make_plant("ode", P).params == P


# -- the plants' own edges ---------------------------------------------------------------------------

def test_ode_plant_step_size_and_initial_state():
    assert OdePlant(dt=0.002).dt == 0.002 and OdePlant().dt == 0.001  # default: the MJCF's timestep
    for bad in (0.0, -0.001):
        with pytest.raises(ValueError, match=r"plant step dt must be > 0 \[s\], got "):
            OdePlant(dt=bad)
    fresh = OdePlant().state
    assert fresh.shape == (4,) and fresh.dtype == float and not fresh.any()
    assert OdePlant().reset([0, 0, 1, 0]).dtype == float
