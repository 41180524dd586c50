"""The real-time-iteration NMPC (gsmpc/control/rti.py): its linearization and condensed QP against
references written out here, short closed loops on the ODE plant, its settings as data."""

import math

import numpy as np
import pytest

pytest.importorskip("daqp", reason="the rti controller solves its QPs with DAQP (pip install 'gsmpc[daqp]')")

from gsmpc.control import Controller, ControllerConfig  # noqa: E402
from gsmpc.control import rti_kernel as rti_mod  # noqa: E402 - the step's compiled numerics
from gsmpc.control.nmpc import NMPCSettings  # noqa: E402
from gsmpc.control.rti import RTI, RTI_FIELDS, RTISettings, RTISettingsError, rk4_linearized  # noqa: E402
from gsmpc.model.dynamics import f as eq14  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402
from gsmpc.plant import OdePlant  # noqa: E402
from gsmpc.settings import SettingsError  # noqa: E402
from gsmpc.study.disturbances import Zero  # noqa: E402
from gsmpc.study.loop import closed_loop  # noqa: E402

P = PARAMS
PM = (P.M, P.m, P.l, P.eta, P.g)


def rk4_ref(x, u, h, n):
    """Classical RK4 of eq. 14 (gsmpc.model.dynamics.f), f_m = f_M = 0."""
    U = np.array([u, 0.0, 0.0])
    for _ in range(n):
        k1 = eq14(x, U)
        k2 = eq14(x + h / 2 * k1, U)
        k3 = eq14(x + h / 2 * k2, U)
        k4 = eq14(x + h * k3, U)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("substeps", [1, 3])
def test_the_rk4_map_and_its_jacobian_match_eq14_and_finite_differences(substeps):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform([-5, -8, -1.5, -6], [5, 8, 1.5, 6])
        u, h = rng.uniform(-100, 100), 0.02 / substeps
        xn, AB = np.empty(4), np.empty((4, 5))
        rk4_linearized(x, u, h, substeps, *PM, xn, AB)
        assert np.allclose(xn, rk4_ref(x, u, h, substeps), rtol=0, atol=1e-12)
        fd = np.empty((4, 5))
        for j in range(5):
            e = np.zeros(5)
            e[j] = 1e-6
            fd[:, j] = (rk4_ref(x + e[:4], u + e[4], h, substeps) - rk4_ref(x - e[:4], u - e[4], h, substeps)) / 2e-6
        assert np.allclose(AB, fd, rtol=0, atol=1e-7)


def _cost_model(ctrl, Xb, Ub, x_d, u_prev, Xn, Un):
    """The cost's second-order model at (Xb, Ub), written out: the NMPC's terms (gsmpc/control/nmpc.py)
    with the pseudo-Huber term and the soft bounds expanded to second order at x̄."""
    s = ctrl.settings
    N = s.horizon
    J = 0.0
    for k in range(1, N + 1):
        xb, dx = Xb[k], Xn[k] - Xb[k]
        q, W = np.zeros(4), np.zeros((4, 4))
        if k < N:
            e, L = xb[0] - x_d, s.x_scale
            q[0], W[0, 0] = 2 * s.w_x * e / math.sqrt(1 + (e / L) ** 2), 2 * s.w_x / (1 + (e / L) ** 2) ** 1.5
            for i, w in ((1, s.w_xdot), (2, s.w_theta), (3, s.w_thetadot)):
                q[i], W[i, i] = 2 * w * xb[i], 2 * w
        else:
            e = xb - np.array([x_d, 0, 0, 0])
            q, W = 2 * ctrl.P @ e, 2 * ctrl.P
        for i, lim, w in ((2, s.theta_max, s.w_theta_max), (1, s.v_max, s.w_v_max)):
            if abs(xb[i]) > lim:
                q[i] += 2 * w * (abs(xb[i]) - lim) * np.sign(xb[i])
                W[i, i] += 2 * w
        J += q @ dx + 0.5 * dx @ W @ dx
    du = np.diff(np.concatenate([[u_prev], Un]))
    return J + s.w_du * du @ du + s.w_u * Un @ Un


@pytest.mark.parametrize("w_u", [0.0, 0.003])
def test_the_condensed_qp_is_the_cost_model_along_the_linearized_prediction(w_u):
    """Along a swinging, inconsistent trajectory (defects, a soft bound active): for random v the
    prediction _advance makes follows the linearization (A_k, B_k, the defects), u = a + U v, and
    the cost model there is J(0) + g'v + v'Hv/2 (H, g from the O(N^2) condensing)."""
    ctrl = RTI(settings=RTISettings(horizon=12, w_u=w_u))
    s, N = ctrl.settings, 12
    rng = np.random.default_rng(3)
    Xb = np.column_stack([np.linspace(0, 6, N + 1), rng.uniform(5, 8, N + 1), np.linspace(-1.2, 0.4, N + 1),
                          rng.uniform(-3, 3, N + 1)])
    Ub = rng.uniform(-90, 90, N)
    x0, x_d, u_prev = Xb[0] + rng.normal(0, 0.05, 4), 20.0, 30.0
    ctrl._Xb, ctrl._Ub = Xb, Ub
    rti_mod.condense(Xb, Ub, x0, x_d, u_prev, ctrl._pm, ctrl._w, ctrl.P, ctrl._h, s.substeps, s.prestab_r, 0.0,
                      ctrl._A, ctrl._B, ctrl._K, ctrl._s, ctrl._a, ctrl._U, ctrl._H, ctrl._g, ctrl._lo, ctrl._hi)
    H, g, U, a = ctrl._H.copy(), ctrl._g.copy(), ctrl._U.copy(), ctrl._a.copy()
    assert np.allclose(U, np.tril(U)) and np.allclose(np.diag(U), 1.0)
    assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > 0
    assert np.allclose(ctrl._lo, -100.0 - a) and np.allclose(ctrl._hi, 100.0 - a)

    def predict(v):
        Xn, Un = np.empty((N + 1, 4)), np.empty(N)
        rti_mod.advance(Xb, Ub, ctrl._s, ctrl._A, ctrl._B, ctrl._K, Xn, Un, v)
        return Xn, Un

    X0, U0 = predict(np.zeros(N))
    J0 = _cost_model(ctrl, Xb, Ub, x_d, u_prev, X0, U0)
    for _ in range(5):
        v = rng.normal(0, 5, N)
        Xn, Un = predict(v)
        assert np.allclose(Un, a + U @ v, rtol=0, atol=1e-9)
        assert np.allclose(Xn[0], x0, rtol=0, atol=1e-12)
        for k in range(N):  # the linearization: δx_{k+1} = A_k δx_k + B_k δu_k + F(x̄_k, ū_k) - x̄_{k+1}
            dx, du = Xn[k] - Xb[k], Un[k] - Ub[k]
            Fk = rk4_ref(Xb[k], Ub[k], s.Ts, 1)
            assert np.allclose(Xn[k + 1] - Xb[k + 1], ctrl._A[k] @ dx + ctrl._B[k] * du + Fk - Xb[k + 1],
                               rtol=0, atol=1e-9)
        J = _cost_model(ctrl, Xb, Ub, x_d, u_prev, Xn, Un)
        assert J - J0 == pytest.approx(g @ v + 0.5 * v @ H @ v, rel=1e-9, abs=1e-6)


def test_the_stage_gains_are_the_time_varying_riccati_recursion():
    ctrl = RTI(settings=RTISettings(horizon=8))
    s, N = ctrl.settings, 8
    Xb = np.column_stack([np.zeros(N + 1), np.linspace(0, 3, N + 1), np.linspace(-0.9, 0.0, N + 1), np.ones(N + 1)])
    Ub = np.linspace(80, -20, N)
    rti_mod.condense(Xb, Ub, Xb[0], 5.0, 0.0, ctrl._pm, ctrl._w, ctrl.P, ctrl._h, s.substeps, s.prestab_r, 0.0,
                      ctrl._A, ctrl._B, ctrl._K, ctrl._s, ctrl._a, ctrl._U, ctrl._H, ctrl._g, ctrl._lo, ctrl._hi)
    Q = np.diag([s.w_x, s.w_xdot, s.w_theta, s.w_thetadot])
    Pk = ctrl.P
    for k in reversed(range(N)):
        A, B = ctrl._A[k], ctrl._B[k][:, None]
        K = -np.linalg.solve(s.prestab_r + B.T @ Pk @ B, B.T @ Pk @ A)
        assert np.allclose(ctrl._K[k], K[0], rtol=1e-10, atol=1e-10)
        Pk = Q + A.T @ Pk @ (A + B @ K)
        Pk = 0.5 * (Pk + Pk.T)


@pytest.mark.parametrize("theta", [0.0, math.radians(-55.0)])
def test_the_stage_gains_keep_the_condensed_hessian_well_conditioned(theta):
    """At N = 50 (1 s): cond(H) below 1e3 with the stage gains, upright and leaning 55 deg; without
    them (prestab_r huge: K ~ 0, plain condensing of the unstable stages) 1e3 times worse upright."""
    def cond(prestab_r):
        ctrl = RTI(settings=RTISettings(prestab_r=prestab_r))
        s, N = ctrl.settings, ctrl.settings.horizon
        Xb, Ub = np.tile([0.0, 0.0, theta, 0.0], (N + 1, 1)), np.zeros(N)
        rti_mod.condense(Xb, Ub, Xb[0], 20.0, 0.0, ctrl._pm, ctrl._w, ctrl.P, ctrl._h, s.substeps, prestab_r, 0.0,
                          ctrl._A, ctrl._B, ctrl._K, ctrl._s, ctrl._a, ctrl._U, ctrl._H, ctrl._g, ctrl._lo, ctrl._hi)
        return np.linalg.cond(ctrl._H)

    assert cond(RTISettings().prestab_r) < 1e3
    if theta == 0.0:
        assert cond(1e14) > 1e3 * cond(RTISettings().prestab_r)


def test_rti_balances_and_makes_a_1m_step():
    ctrl = Controller(ControllerConfig(kind="rti"))
    assert isinstance(ctrl, RTI) and ctrl.Ts == RTISettings().Ts == 0.02
    tr = closed_loop(OdePlant(), ctrl, 1.0, Zero(), Zero(), 3.0).arrays()
    assert {f.name for f in ctrl.FIELDS} <= set(tr)
    assert np.all(np.abs(tr["u"]) <= 100.0)
    assert not tr["fallback"].any() and set(tr["qp_status"]) == {"solved"}
    assert tr["x"].min() < -0.01  # the non-minimum-phase start, as the NMPC's
    late = tr["t"] >= 2.0  # the NMPC settles this step at 1.75 s
    assert np.abs(tr["x"][late] - 1.0).max() < 0.02
    assert np.abs(tr["theta"][late]).max() < math.radians(2.0)
    assert tr["qp_iter"][0] > tr["qp_iter"][1]  # the first step's warm-up QPs
    ctrl.reset()
    d = ctrl.step(np.zeros(4), 1.0)
    assert list(d.diagnostics) == [f.name for f in RTI_FIELDS]
    assert [f.name for f in RTI_FIELDS if f.wall_clock] == ["solve_time"]


def test_rti_holds_the_bound_on_a_20m_move_and_keeps_the_pole_up():
    ctrl = Controller(ControllerConfig(kind="rti", mpc=ControllerConfig().mpc.with_(u_max=80.0)))
    assert ctrl.u_max == 80.0
    tr = closed_loop(OdePlant(), ctrl, 20.0, Zero(), Zero(), 2.0).arrays()
    assert np.abs(tr["u"]).max() == pytest.approx(80.0)  # the bound is active, and held
    assert np.all(np.abs(tr["u"]) <= 80.0)
    assert np.abs(tr["theta"]).max() < math.radians(62.0)
    assert tr["x"][-1] > 5.0 and not tr["fallback"].any()


def test_a_failed_qp_applies_the_shifted_plan_then_starts_cold(monkeypatch):
    ctrl = RTI()
    X = np.array([0.0, 0.0, 0.05, 0.0])
    ctrl.step(X, 1.0)
    ctrl.step(X, 1.0)
    plan = ctrl._plan.copy()
    real = ctrl._daqp_solve
    monkeypatch.setattr(ctrl, "_daqp_solve", lambda *a, **k: (np.zeros(len(a[1])), 0.0, -1, {"iterations": 3,
                                                                                             "lam": np.zeros(len(a[1]))}))
    d = ctrl.step(X, 1.0)
    assert d.diagnostics["fallback"] and d.diagnostics["qp_status"] == "fallback: exitflag -1"
    assert d.u == plan[1]
    assert ctrl._cold  # the next step starts from "hold the state" again
    monkeypatch.setattr(ctrl, "_daqp_solve", real)
    d = ctrl.step(X, 1.0)
    assert not d.diagnostics["fallback"] and d.diagnostics["qp_iter"] >= ctrl.settings.warmup_iterations


def test_the_defaults_are_the_nmpcs_cost_at_this_period():
    s, n = RTISettings(), NMPCSettings()
    for name in ("w_x", "w_theta", "w_xdot", "w_thetadot", "w_u", "x_scale", "theta_max", "w_theta_max", "v_max",
                 "w_v_max"):
        assert getattr(s, name) == getattr(n, name), name
    assert s.w_du == pytest.approx(n.w_du * (n.Ts / s.Ts) ** 2)  # the rate weight rescaled (MPCSettings)
    assert s.horizon == 50 and s.Ts == 0.02


def test_settings_are_data_and_the_cli_sets_them(tmp_path):
    from gsmpc.cli import parse_options
    from gsmpc.study.runner import controller_config

    cfg = ControllerConfig(kind="rti").with_settings({"horizon": 30, "w_du": 0.02, "u_max": 90.0})
    assert cfg.settings == RTISettings(horizon=30, w_du=0.02) and cfg.mpc.u_max == 90.0
    ctrl = Controller(cfg)
    assert ctrl.settings.horizon == 30 and ctrl._U.shape == (30, 30) and ctrl.u_max == 90.0
    assert "horizon" in cfg.settings_keys() and "governor" not in cfg.settings_keys()
    scs, opts = parse_options(["--scenario", "pulse_xd1", "--controller", "rti", "--set", "controller.horizon=40",
                               "--out", str(tmp_path)])[:2]
    got = controller_config(scs[0], opts)
    assert got.kind == "rti" and got.settings.horizon == 40


@pytest.mark.parametrize("bad, needle", [
    ({"horizon": 1}, "RTISettings.horizon must be an integer in 2..1000"),
    ({"Ts": -0.02}, "RTISettings.Ts must be a finite number > 0"),
    ({"w_du": -1.0}, "RTISettings.w_du must be a finite number >= 0"),
    ({"w_du": 0.0}, "RTISettings.w_u and w_du cannot both be 0"),
    ({"w_x": 0.0, "w_theta": 0.0}, "RTISettings.w_x and w_theta cannot both be 0"),
    ({"warmup_iterations": 0}, "RTISettings.warmup_iterations must be an integer in 1..1000"),
    ({"substeps": 0}, "RTISettings.substeps must be an integer in 1..100"),
    ({"theta_max": math.inf}, "RTISettings.theta_max must be a finite number > 0"),
])
def test_bad_settings_are_refused_by_name(bad, needle):
    with pytest.raises(RTISettingsError, match=f"^{needle}"):
        RTISettings(**bad)
    with pytest.raises(SettingsError, match=needle):
        ControllerConfig(kind="rti").with_settings(bad)


def test_the_cli_refuses_a_bad_setting_with_exit_2(tmp_path, capsys):
    from gsmpc.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--scenario", "pulse_xd1", "--controller", "rti", "--set", "controller.horizon=1", "--out",
              str(tmp_path), "--no-mcap", "--no-rerun", "--no-figure", "--quiet"])
    assert e.value.code == 2
    assert "RTISettings.horizon must be an integer in 2..1000" in capsys.readouterr().err


def test_without_numba_the_kernel_runs_as_python_and_computes_the_same():
    """The Python functions under the compiled kernel (what runs without the fast extra)."""
    if not rti_mod.compiled():
        pytest.skip("numba is not installed: the kernel already runs as Python")
    ctrl = RTI(settings=RTISettings(horizon=6))
    s, N = ctrl.settings, 6
    rng = np.random.default_rng(5)
    Xb = np.column_stack([rng.uniform(-1, 1, N + 1), rng.uniform(-8, 8, N + 1), rng.uniform(-1.2, 1.2, N + 1),
                          rng.uniform(-3, 3, N + 1)])
    Ub = rng.uniform(-100, 100, N)
    out = {}
    for name, fn in (("jit", rti_mod.condense), ("py", rti_mod.condense.py_func)):
        bufs = [np.empty_like(b) for b in (ctrl._A, ctrl._B, ctrl._K, ctrl._s, ctrl._a, ctrl._U, ctrl._H, ctrl._g,
                                           ctrl._lo, ctrl._hi)]
        d = fn(Xb, Ub, Xb[0] + 0.01, 3.0, 10.0, ctrl._pm, ctrl._w, ctrl.P, ctrl._h, s.substeps, s.prestab_r, 1e-9,
               *bufs)
        out[name] = (d, bufs)
    assert out["py"][0] == pytest.approx(out["jit"][0], rel=1e-12)
    for a, b in zip(out["py"][1], out["jit"][1]):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-10)


def _hessian_with_gains(ctrl, Xb, x_d, K):
    """The condensed Hessian of the cost model (_cost_model's terms) along Xb with the gains K
    (N x 4, u_k = ū_k + K_k δx_k + v_k), written out densely from the kernel's A_k, B_k."""
    s, N = ctrl.settings, ctrl.settings.horizon
    A, B = ctrl._A, ctrl._B
    Gx, Gu = np.zeros((N + 1, 4, N)), np.zeros((N, N))
    for k in range(N):
        Gu[k] = K[k] @ Gx[k]
        Gu[k, k] += 1.0
        Gx[k + 1] = A[k] @ Gx[k] + np.outer(B[k], Gu[k])
    H = np.zeros((N, N))
    for k in range(1, N + 1):
        xb = Xb[k]
        if k < N:
            z = (xb[0] - x_d) / s.x_scale
            W = np.diag([2 * s.w_x / (1 + z * z) ** 1.5, 2 * s.w_xdot, 2 * s.w_theta, 2 * s.w_thetadot])
        else:
            W = 2 * ctrl.P.copy()
        W[1, 1] += 2 * s.w_v_max * (abs(xb[1]) > s.v_max)
        W[2, 2] += 2 * s.w_theta_max * (abs(xb[2]) > s.theta_max)
        H += Gx[k].T @ W @ Gx[k]
    dG = Gu - np.vstack([np.zeros(N), Gu[:-1]])
    return H + 2 * s.w_du * dG.T @ dG


def test_stage_gains_condition_the_40m_moves_prediction_better_than_one_upright_gain():
    """Along the prediction after the 40 m move's first step (it swings past 60 deg): the stage
    gains' Hessian (the kernel's) is the dense one with those gains, and 10x better conditioned
    than with the upright LQR gain at every stage."""
    from gsmpc.control.riccati import dlqr
    from gsmpc.model.linearize import linearize

    ctrl = RTI()
    s, N = ctrl.settings, ctrl.settings.horizon
    ctrl.step(np.zeros(4), 40.0)
    Xb, Ub, X = ctrl._Xb.copy(), ctrl._Ub.copy(), ctrl._Xn[1].copy()
    assert np.abs(Xb[:, 2]).max() > math.radians(60.0)
    rti_mod.condense(Xb, Ub, X, 40.0, ctrl.u_prev, ctrl._pm, ctrl._w, ctrl.P, ctrl._h, s.substeps, s.prestab_r, 0.0,
                      ctrl._A, ctrl._B, ctrl._K, ctrl._s, ctrl._a, ctrl._U, ctrl._H, ctrl._g, ctrl._lo, ctrl._hi)
    assert np.allclose(_hessian_with_gains(ctrl, Xb, 40.0, ctrl._K), ctrl._H, rtol=1e-8, atol=1e-8)
    m0 = linearize(0.0, s.Ts)
    K_up, _ = dlqr(m0.Ad, m0.Bu, np.diag([s.w_x, s.w_xdot, s.w_theta, s.w_thetadot]), s.prestab_r)
    upright = _hessian_with_gains(ctrl, Xb, 40.0, np.tile(-K_up[0], (N, 1)))
    assert 10 * np.linalg.cond(ctrl._H) < np.linalg.cond(upright)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pulse_xd1", "pulse_xd20", "pulse_xd40", "gauss_xd1", "gauss_xd20", "gauss_xd40"])
def test_rti_passes_the_24_cases(name):
    from gsmpc.plant import MujocoPlant
    from gsmpc.study.loop import run_case
    from gsmpc.study.scenarios import SCENARIOS

    sc = SCENARIOS[name]
    ctrl = Controller(ControllerConfig(kind="rti"))
    nmpc_settle = {1.0: 1.75, 20.0: 4.15, 40.0: 7.00}[sc.x_d]  # docs/comparison.md, the IPOPT NMPC
    for case in "ABCD":
        r = run_case(sc, case, MujocoPlant(), ctrl)
        assert r.passed, (name, case, r.failures)
        assert r.metrics["fallbacks"] == 0
        if case == "A":
            assert abs(r.metrics["settle_time"] - nmpc_settle) <= 0.05 * nmpc_settle
