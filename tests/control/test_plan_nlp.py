"""The planner's NLPs (gsmpc/control/plan_nlp.py) in their parts: the RK4 step of eq. 14 against
the model's own, the solvers' bounds and layout, the compiled library's build, check and healing.
Whole plans through them are tests/control/test_trajectory.py's."""

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the planner needs CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import plan_nlp as nlp  # noqa: E402
from gsmpc.model.dynamics import f  # noqa: E402
from gsmpc.model.params import PARAMS, Params  # noqa: E402

OTHER = Params(M=1.7, m=0.8, l=0.45, eta=7.0)


@pytest.mark.parametrize("p", [PARAMS, OTHER])
def test_the_step_is_rk4_on_eq_14_for_the_plant_it_is_given(p):
    rng = np.random.default_rng(3)
    step = nlp.rk4_step(None)
    for _ in range(20):
        X, u, h = rng.normal(size=4) * [1, 2, 1, 3], float(rng.normal() * 40), 0.005
        U = np.array([u, 0.0, 0.0])
        k1 = f(X, U, p)
        k2 = f(X + h / 2 * k1, U, p)
        k3 = f(X + h / 2 * k2, U, p)
        k4 = f(X + h * k3, U, p)
        want = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = np.asarray(step(X, u, h, nlp.plant_vector(p))).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def test_the_plant_vector_is_eq_14s_parameters_in_order():
    assert nlp.plant_vector(OTHER) == [1.7, 0.8, 0.45, 7.0, OTHER.g]


def test_shoot_chains_its_substeps_over_every_interval():
    import casadi as ca

    step = nlp.rk4_step(None)
    X = np.array([[0.0, 0.5], [1.0, -1.0], [0.1, -0.2], [0.0, 0.3]])
    U = np.array([[20.0, -10.0]])
    P = nlp.plant_vector(PARAMS)
    got = np.asarray(ca.evalf(nlp.shoot(ca.DM(X), ca.DM(U), 0.02, ca.DM(P), 2, step)))
    for j in range(2):
        x = X[:, j]
        for _ in range(2):
            x = np.asarray(step(x, U[0, j], 0.01, P)).ravel()
        np.testing.assert_allclose(got[:, j], x, rtol=1e-13, atol=1e-15)


def test_ipopt_is_silent_to_the_tolerance_and_cap_given():
    assert nlp.ipopt_options(1e-7, 42) == {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                           "ipopt.tol": 1e-7, "ipopt.max_iter": 42}


def test_a_solvers_bounds_and_layout():
    free = nlp.Solver(None, 3, True, False, True)
    lo, hi = free.bounds(90.0, 0.5)
    # dynamics (4 n), start (4), end (4) equal to 0; n inputs; n + 1 angles from rest; T
    assert len(lo) == 4 * 3 + 8 + 3 + 4 + 1 and not lo[:20].any() and not hi[:20].any()
    assert lo[20:23].tolist() == [-90.0] * 3 and hi[20:23].tolist() == [90.0] * 3
    assert lo[23:27].tolist() == [-0.5] * 4 and hi[23:27].tolist() == [0.5] * 4
    assert (lo[-1], hi[-1]) == nlp.T_BOUNDS
    moving = nlp.Solver(None, 3, False, True, True)
    lo, hi = moving.bounds(90.0, 0.5)
    assert len(lo) == 20 + 3 + 3 and hi[-3:].tolist() == [0.5] * 3  # the start's angle is as it is
    unbounded = nlp.Solver(None, 3, False, False, False)
    assert len(unbounded.bounds(90.0, None)[0]) == 23
    w = np.arange(1 + 4 * 4 + 3, dtype=float)
    T, X, u = free.split(w)
    assert T == 0.0 and X.shape == (4, 4) and X[0].tolist() == [1, 2, 3, 4] and u.tolist() == [17, 18, 19]
    T, X, u = nlp.Solver(None, 3, False, False, True).split(w[1:])
    assert T is None and X[0].tolist() == [1, 2, 3, 4] and u.tolist() == [17, 18, 19]


def test_the_derivative_a_library_function_names():
    plain = nlp.rk4_step(None)
    assert nlp._derivative(plain, "rk4") is plain
    assert nlp._derivative(plain, "fwd2_rk4").name() == plain.forward(2).name()
    assert nlp._derivative(plain, "fwd3_adj1_rk4").name() == plain.reverse(1).forward(3).name()


def test_the_library_folder(monkeypatch, tmp_path):
    monkeypatch.setenv(nlp.LIBRARY_ENV, str(tmp_path / "lib"))
    assert nlp.library_dir() == tmp_path / "lib"
    monkeypatch.delenv(nlp.LIBRARY_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert nlp.library_dir() == tmp_path / "xdg" / "gsmpc" / "compiled"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert nlp.library_dir() == tmp_path / "home" / ".cache" / "gsmpc" / "compiled"
    plain = nlp.rk4_step(None)
    a, b = nlp.library_file(plain, ("-O1",)), nlp.library_file(plain, ("-O2",))
    assert a.parent == b.parent == nlp.library_dir() and a.name.startswith("plan-") and a.suffix == ".so" and a != b


def test_an_infeasible_solve_raises_with_ipopts_status():
    S = nlp.free_time(10, 1, 1e-8, 20, False, True)
    w0 = np.zeros(1 + 5 * 10 + 4)
    w0[0] = 1.0
    with pytest.raises(RuntimeError, match="^IPOPT: .* after [0-9]+ iterations$"):
        nlp.solve(S, w0, 5.0, None, PARAMS, 0.001, 0.01)  # 5 m on 1 mN within 0.6 deg: no such move


def test_the_compiled_library_is_built_once_checked_and_healed(tmp_path, monkeypatch):
    """The library of compiled derivatives: built when absent, read back (not built) when there,
    built again over garbage, and removed when its functions disagree with Phi's derivatives.
    The build here copies the library this process compiled or loaded (gcc's work is not under test)."""
    plain, flags = nlp.rk4_step(None), nlp.COMPILE_FLAGS
    nlp.rk4_step(flags)  # the library in the default folder: compiled once per machine, else loaded
    real = nlp.library_file(plain, flags)
    assert real.is_file() and json.loads(real.with_suffix(".json").read_text())
    built = []

    def build(plain_, flags_, so):
        built.append(so)
        so.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(real.with_suffix(".json"), so.with_suffix(".json"))
        shutil.copy(real, so)

    monkeypatch.setattr(nlp, "_compile", build)
    monkeypatch.setenv(nlp.LIBRARY_ENV, str(tmp_path / "a"))
    got = nlp.library(plain, flags, {})
    assert len(built) == 1 and "adj1_rk4" in got and any(k.startswith("fwd") for k in got)
    assert any(k.startswith("fwd") for k in got["adj1_rk4"].cache())  # the Hessian's, from the library
    nlp.library(plain, flags, {})
    assert len(built) == 1  # read back
    monkeypatch.setenv(nlp.LIBRARY_ENV, str(tmp_path / "b"))  # a folder of its own: a loaded library stays loaded
    so = nlp.library_file(plain, flags)
    so.parent.mkdir()
    so.write_bytes(b"not a library")
    nlp.library(plain, flags, {})
    assert len(built) == 2 and so.read_bytes() == real.read_bytes()
    monkeypatch.setenv(nlp.LIBRARY_ENV, str(tmp_path / "c"))
    monkeypatch.setattr(nlp, "_agrees", lambda ext, f: False)
    with pytest.raises(RuntimeError, match="does not agree"):
        nlp.library(plain, flags, {})
    assert not nlp.library_file(plain, flags).exists()  # the next process builds it again


