"""The estimate of M and eta from the momentum balance: exact on eq. 14, checked on the ODE plant
(eq. 14 by RK4 at 1 ms), which knows nothing of the regression."""

import math

import numpy as np
import pytest

from gsmpc.control.adaptation import AdaptationSettings, ParameterRLS, quantize
from gsmpc.model.params import PARAMS
from gsmpc.plant import OdePlant

TS = 0.02


def period(plant, u, disturbance):
    """One control period of the ODE plant (eq. 14 by RK4 at 1 ms) with the inputs held."""
    for _ in range(round(TS / plant.dt)):
        plant.step(u, *disturbance)
    return plant.state.copy()


def excite(p, n, disturbance=(0.0, 0.0), seed=0, noise=20.0):
    """(X_k, u_k) of a plant p driven by a random, held input with the pole in a band."""
    rng = np.random.default_rng(seed)
    X = np.array([0.0, 0.0, 0.05, 0.0])
    plant = OdePlant(p)
    plant.reset(X)
    out = []
    for k in range(n):  # a balancing law, a slow swing of the cart (speed excites eta) and noise
        swing = 80.0 * math.sin(2 * math.pi * k * TS / 1.6)
        u = float(np.clip(-600.0 * X[2] - 5.0 * X[3] + swing + rng.normal(0, noise), -100, 100))
        X1 = period(plant, u, disturbance)
        out.append((X, u, X1))
        X = X1
    return out


@pytest.mark.parametrize("M, eta", [(1.0, 10.0), (1.68, 14.1), (0.6, 6.0), (2.0, 5.0)])
def test_the_estimate_finds_the_plants_mass_and_friction(M, eta):
    p = PARAMS.replace(M=M, eta=eta)
    rls = ParameterRLS(TS)  # the model: Table 1
    for X0, u, X1 in excite(p, 200):
        rls.update(X0, u, X1)
    Mh, eh, d = rls.raw()
    assert Mh == pytest.approx(M, rel=2e-3) and eh == pytest.approx(eta, rel=1e-2)
    assert abs(d) < 0.1  # no disturbance: no bias
    assert rls.trusted and rls.n == 200
    q = rls.params()
    assert q.M == pytest.approx(M, rel=0.026) and q.eta == pytest.approx(eta, rel=0.026)  # half a grid step
    assert (q.m, q.l, q.g, q.u_max) == (PARAMS.m, PARAMS.l, PARAMS.g, PARAMS.u_max)


def test_a_constant_push_is_the_bias_not_the_mass():
    p = PARAMS.replace(M=1.3, eta=12.0)
    rls = ParameterRLS(TS)
    for X0, u, X1 in excite(p, 60, disturbance=(1.0, 2.0)):
        rls.update(X0, u, X1)
    Mh, eh, d = rls.raw()
    assert d == pytest.approx(3.0, abs=0.3)  # f_m + f_M, both along -x (eta and d share the speed's column)
    assert Mh == pytest.approx(1.3, rel=5e-3) and eh == pytest.approx(12.0, rel=2e-2)


def test_before_any_data_it_is_the_model_and_not_trusted():
    rls = ParameterRLS(TS, PARAMS.replace(M=1.5))
    assert rls.raw() == (1.5, PARAMS.eta, 0.0) and not rls.trusted
    assert rls.params() == PARAMS.replace(M=1.5)
    assert np.allclose(rls.std(), [1.5, PARAMS.eta, 5.0])  # the prior: 100 %, 100 %, 5 N


def test_at_rest_the_variances_do_not_wind_up():
    rls = ParameterRLS(TS)
    X = (0.0, 0.0, 0.0, 0.0)
    for _ in range(5000):  # 100 s with nothing moving
        rls.update(X, 0.0, X)
    sd = rls.std()
    assert sd[0] <= PARAMS.M * 1.0 + 1e-12 and sd[1] <= PARAMS.eta * 1.0 + 1e-12  # held at the prior
    assert sd[2] < 2.5  # d is what rest observes; it may move by drift_d (2 N) a period
    assert rls.raw()[:2] == (PARAMS.M, PARAMS.eta)


def test_reset_forgets():
    rls = ParameterRLS(TS)
    for X0, u, X1 in excite(PARAMS.replace(M=2.0), 20):
        rls.update(X0, u, X1)
    assert rls.raw()[0] == pytest.approx(2.0, rel=1e-2)
    rls.reset()
    assert rls.raw() == (PARAMS.M, PARAMS.eta, 0.0) and rls.n == 0 and not rls.trusted


def test_quantize_is_a_geometric_grid_clamped():
    assert quantize(1.0, 1.0, 0.05, 0.25, 4.0) == 1.0
    assert quantize(1.19, 1.0, 0.05, 0.25, 4.0) == pytest.approx(1.05 ** 4)  # 1.2155: the nearest point
    assert quantize(1.12, 1.0, 0.05, 0.25, 4.0) == pytest.approx(1.05 ** 2)
    assert quantize(0.9, 1.0, 0.05, 0.25, 4.0) == pytest.approx(1.05 ** -2)
    assert quantize(100.0, 10.0, 0.05, 0.25, 4.0) == pytest.approx(10.0 * 1.05 ** round(math.log(4) / math.log(1.05)))
    assert quantize(0.01, 1.0, 0.05, 0.25, 4.0) == pytest.approx(1.05 ** round(math.log(0.25) / math.log(1.05)))


@pytest.mark.parametrize("kw, text", [
    (dict(noise=0.0), "noise must be a finite number > 0"),
    (dict(prior_M=math.nan), "prior_M must be a finite number > 0"),
    (dict(drift_d=-1.0), "drift_d must be a finite number > 0"),
    (dict(drift_M=math.inf), "drift_M must be a finite number > 0"),
    (dict(ratio_min=1.2), "ratio_min < 1 < ratio_max"),
    (dict(trust=True), "trust must be a finite number > 0"),
])
def test_bad_settings_say_what_is_wrong(kw, text):
    with pytest.raises(ValueError, match=text):
        AdaptationSettings(**kw)


@pytest.mark.parametrize("M, eta", [(1.0, 10.0), (1.68, 7.07), (0.6, 16.8)])
def test_the_positions_alone_find_them_too(M, eta):
    """signal = "positions": two periods of x and theta per update, no velocity. The trapezoid rule
    for the friction's integral costs a few per cent of eta (1 % on a planned move, 2-4 % here)."""
    p = PARAMS.replace(M=M, eta=eta)
    rls = ParameterRLS(TS, settings=AdaptationSettings(signal="positions"))
    data = excite(p, 200, noise=2.0)
    for (X0, u0, X1), (_, u1, X2) in zip(data, data[1:]):
        rls.update_positions(X0, u0, X1, u1, X2)
    Mh, eh, d = rls.raw()
    assert Mh == pytest.approx(M, rel=0.02) and eh == pytest.approx(eta, rel=0.1) and abs(d) < 1.0
    momentum = ParameterRLS(TS)
    for X0, u, X1 in data:
        momentum.update(X0, u, X1)
    assert abs(momentum.raw()[1] - eta) < abs(eh - eta) + 1e-9  # on the full state the exact form is closer


def test_an_unknown_signal_names_the_valid_ones():
    with pytest.raises(ValueError, match="signal must be one of 'momentum', 'positions', got 'velocity'"):
        AdaptationSettings(signal="velocity")


def test_trusted_is_the_documented_relative_deviation():
    """trust = 0.1: a prior of 8 % on M and eta is trusted before any data, one of 12 % is not."""
    assert ParameterRLS(TS, settings=AdaptationSettings(prior_M=0.08, prior_eta=0.08)).trusted
    assert not ParameterRLS(TS, settings=AdaptationSettings(prior_M=0.12, prior_eta=0.08)).trusted
    assert not ParameterRLS(TS, settings=AdaptationSettings(prior_M=0.08, prior_eta=0.12)).trusted


def test_the_model_built_on_is_clamped_to_a_quarter_and_four_times():
    rls = ParameterRLS(TS)
    rls.theta = (0.3, 50.0, 0.0)  # 0.3 x M (inside 0.25 x), 5 x eta (beyond 4 x)
    p = rls.params()
    assert p.M == pytest.approx(quantize(0.3, 1.0, 0.05, 0.25, 4.0)) and p.M < 0.32
    assert p.eta == pytest.approx(10.0 * 1.05 ** round(math.log(4.0) / math.log(1.05)))


def test_at_rest_after_a_move_m_and_eta_may_drift_by_the_documented_walk():
    """drift_M = 1e-4 per period: after n periods of rest the variance of M has grown by
    n (1e-4 M)^2 (rest observes only d, which M is not tied to; eta is, through the speed's
    column, so rest's view of d narrows eta too)."""
    p = PARAMS.replace(M=1.3, eta=12.0)
    rls = ParameterRLS(TS)
    for X0, u, X1 in excite(p, 200):
        rls.update(X0, u, X1)
    before = rls.std()
    X = (0.0, 0.0, 0.0, 0.0)
    n = 2000
    for _ in range(n):
        rls.update(X, 0.0, X)
    after = rls.std()
    assert after[0] ** 2 == pytest.approx(before[0] ** 2 + n * (1e-4 * PARAMS.M) ** 2, rel=0.02)
