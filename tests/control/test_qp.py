"""The QP backends on a QP whose solution is known by hand: the primal, the duals (KKT), the
status and flags of a failed solve, the settings that reach each solver, the registry."""

import math

import numpy as np
import pytest

from gsmpc.control.qp import CHECK_TERMINATION, QP_SOLVERS, DaqpQP, OsqpQP, make_qp_solver

# min (v1 - 1)^2 + (v2 - 4)^2  s.t.  -1 <= v1 <= 1, -3 <= v2 <= 3, v1 + v2 = 0.5 (an equality row).
# On the line the optimum is v1 = -1.25, beyond the bound: v = (-1, 1.5). KKT, H v + q + A'y = 0:
# y = (-1, 0, 5) (y < 0 on an active lower bound, 0 on the inactive row).
H = np.array([[2.0, 0.0], [0.0, 2.0]])
Q = np.array([-2.0, -8.0])
A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
L = np.array([-1.0, -3.0, 0.5])
U = np.array([1.0, 3.0, 0.5])
V_STAR = np.array([-1.0, 1.5])
Y_STAR = np.array([-1.0, 0.0, 5.0])
SETTINGS = dict(eps_abs=1e-8, eps_rel=1e-8, max_iter=4000, polish=False)


#: The backends, and OSQP through its Python wrapper (the path taken if the extension object
#: under the wrapper moves in a future OSQP: ``OsqpQP._ext`` None).
BACKENDS = ["osqp", "osqp-wrapper", "daqp"]


def make(name, **kw):
    qp = make_qp_solver(name.split("-")[0], H, Q, A, L, U, **{**SETTINGS, **kw})
    if name == "osqp-wrapper":
        assert qp._ext is not None
        qp._ext = None
    return qp


@pytest.mark.parametrize("name", BACKENDS)
def test_solves_the_hand_solved_qp(name):
    qp = make(name)
    assert qp.name == name.split("-")[0]
    v, y, ok, status, iters = qp.solve(Q, L, U)
    assert ok is True and status == "solved"
    assert isinstance(iters, int) and iters >= 1
    np.testing.assert_allclose(v, V_STAR, atol=1e-6)
    np.testing.assert_allclose(y, Y_STAR, atol=1e-5)
    np.testing.assert_allclose(H @ v + Q + A.T @ y, 0.0, atol=1e-5)


@pytest.mark.parametrize("name", BACKENDS)
def test_new_vectors_each_solve(name):
    """q, l, u change between solves (H and A stay): the second QP's own optimum."""
    qp = make(name)
    qp.solve(Q, L, U)
    # the line moved to v1 + v2 = 2.5, the target to (0, 4): on the line v = (-0.75, 3.25), beyond
    # v2's bound now, so v = (-0.5, 3)
    v, _, ok, _, _ = qp.solve(np.array([0.0, -8.0]), np.array([-1.0, -3.0, 2.5]), np.array([1.0, 3.0, 2.5]))
    assert ok
    np.testing.assert_allclose(v, [-0.5, 3.0], atol=1e-6)
    # now the target (-4, -4) and the line v1 + v2 = -3 (rows that are equalities at setup stay
    # equalities for DAQP): v = (-1.5, -1.5), beyond v1's bound, so v = (-1, -2)
    v, _, ok, _, _ = qp.solve(np.array([8.0, 8.0]), np.array([-1.0, -3.0, -3.0]), np.array([1.0, 3.0, -3.0]))
    assert ok
    np.testing.assert_allclose(v, [-1.0, -2.0], atol=1e-6)
    # and v1's lower bound raised to -0.5: v = (-0.5, -2.5)
    v, _, ok, _, _ = qp.solve(np.array([8.0, 8.0]), np.array([-0.5, -3.0, -3.0]), np.array([1.0, 3.0, -3.0]))
    assert ok
    np.testing.assert_allclose(v, [-0.5, -2.5], atol=1e-6)


@pytest.mark.parametrize("name", BACKENDS)
def test_iteration_cap_fails_the_solve_and_can_be_lifted(name):
    # from a cold start far from the answer, neither solver finishes in one iteration
    qp = make(name, max_iter=1)
    far = np.array([40.0, -60.0])
    v, _, ok, status, iters = qp.solve(far, L, U)
    assert ok is False and status != "solved"
    assert iters <= 1
    qp.set_max_iter(4000)
    v, _, ok, status, _ = qp.solve(Q, L, U)
    assert ok and status == "solved"
    np.testing.assert_allclose(v, V_STAR, atol=1e-6)
    qp.set_max_iter(1)
    _, _, ok, _, _ = qp.solve(far, L, U)
    if name != "daqp":  # OSQP's warm start from the last answer does not reach the new one in 1
        assert not ok


def test_daqp_failure_status_names_its_exitflag():
    qp = make("daqp", max_iter=1)
    _, _, ok, status, _ = qp.solve(np.array([40.0, -60.0]), L, U)
    assert not ok and status.startswith("exitflag -")
    assert int(status.split()[1]) < 1


@pytest.mark.parametrize("name", ["osqp", "osqp-wrapper"])
def test_osqp_failure_status_is_osqps_own(name):
    qp = make(name, max_iter=1)
    _, _, ok, status, _ = qp.solve(np.array([40.0, -60.0]), L, U)
    assert not ok and "maximum iterations" in status


@pytest.mark.parametrize("name", BACKENDS)
def test_a_non_finite_answer_is_not_solved(name):
    qp = make(name)
    v, _, ok, _, _ = qp.solve(np.array([math.nan, 0.0]), L, U)
    assert ok is False


def test_osqp_settings_reach_the_solver():
    qp = make("osqp", eps_abs=1e-7, eps_rel=1e-6, max_iter=123, polish=True)
    st = qp.solver.settings
    assert (st.eps_abs, st.eps_rel, st.max_iter) == (1e-7, 1e-6, 123)
    assert st.polishing == 1 and st.warm_starting == 1 and st.verbose == 0
    assert st.check_termination == CHECK_TERMINATION == 10
    assert make("osqp").solver.settings.polishing == 0
    qp.set_max_iter(7)
    assert qp.solver.settings.max_iter == 7


@pytest.mark.parametrize("name", ["osqp", "osqp-wrapper"])
def test_osqp_solves_without_warnings(name):
    import warnings

    qp = make(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. OSQP's PendingDeprecationWarning of raise_error's default
        assert qp.solve(Q, L, U)[2]


def test_osqp_uses_the_extension_fast_path_and_is_silent(capfd):
    qp = make("osqp")
    assert qp._ext is not None  # the extension object under the wrapper (see OsqpQP.__init__)
    qp.solve(Q, L, U)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_osqp_upper_triangle_of_h_is_what_it_gets():
    """OSQP reads only the upper triangle of P; a non-diagonal H is solved right."""
    Hn = np.array([[2.0, 1.0], [1.0, 2.0]])
    qp = make_qp_solver("osqp", Hn, Q, A[:2], L[:2], U[:2], **SETTINGS)
    v, _, ok, _, _ = qp.solve(Q, L[:2], U[:2])
    assert ok
    np.testing.assert_allclose(v, _box_qp(Hn, Q, L[:2], U[:2]), atol=1e-6)


def _box_qp(Hn, q, lo, hi):
    import daqp

    x, _, flag, _ = daqp.solve(Hn, q, np.eye(2), hi, lo, np.zeros(2, dtype=np.int32), primal_tol=1e-12)
    assert flag == 1
    return x


@pytest.mark.parametrize("name", ["osqp", "osqp-wrapper"])
def test_osqp_warm_start_from_primal_and_dual_converges_at_the_first_check(name):
    """A fresh workspace, warm-started from the answer: done at the first termination check
    (from the primal alone or the dual alone it is not: 50 iterations here)."""
    _, _, _, _, cold_iters = make(name).solve(Q, L, U)
    qp = make(name)
    qp.warm_start(V_STAR, Y_STAR)
    v, _, ok, _, iters = qp.solve(Q, L, U)
    assert ok and iters <= CHECK_TERMINATION < cold_iters
    np.testing.assert_allclose(v, V_STAR, atol=1e-6)


def test_ctrl_c_during_an_osqp_solve_reaches_the_program():
    """OSQP catches SIGINT while it solves and stops; the backend raises it again, so the
    program's handler runs (here Python's: KeyboardInterrupt). A QP that takes seconds (eps
    1e-15, cond(H) = 1e16), interrupted after 0.3 s by another process."""
    import os
    import signal
    import subprocess
    import sys
    import time

    rng = np.random.default_rng(0)
    n = 60
    R, _ = np.linalg.qr(rng.normal(size=(n, n)))
    Hh = R @ np.diag(np.logspace(-8, 8, n)) @ R.T
    Hh = (Hh + Hh.T) / 2
    qh, Ah = 100 * rng.normal(size=n), rng.normal(size=(n, n))
    lo, hi = -np.ones(n), np.ones(n)
    qp = make_qp_solver("osqp", Hh, qh, Ah, lo, hi, eps_abs=1e-15, eps_rel=1e-15, max_iter=100000, polish=False)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert make("osqp").solve(Q, L, U)[2]  # a solve that is not interrupted raises nothing
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, previous)
        pytest.fail("an uninterrupted OSQP solve raised SIGINT")
    killer = subprocess.Popen([sys.executable, "-c", "import os, signal, sys, time; time.sleep(0.3); "
                               "os.kill(int(sys.argv[1]), signal.SIGINT)", str(os.getpid())])
    try:
        with pytest.raises(KeyboardInterrupt):
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < 20.0:  # solves of ~1 s each until the signal lands
                *_, ok, status, _ = qp.solve(qh, lo, hi)
                assert status != "interrupted by user"  # OSQP's own status, never handed back
    finally:
        killer.wait()
        signal.signal(signal.SIGINT, previous)


def test_daqp_marks_equality_rows_and_takes_its_tolerances():
    qp = make("daqp", eps_abs=1e-9)
    assert qp._sense.tolist() == [0, 0, 5]  # DAQP's flag for an equality row: l = u
    assert qp._sense.dtype == np.int32
    st = qp.model.settings
    assert st["primal_tol"] == pytest.approx(1e-7) and st["iter_limit"] == 4000
    assert make("daqp", eps_abs=1e-3).model.settings["primal_tol"] == 1e-6  # capped at 1e-6
    qp.set_max_iter(9)
    assert qp.model.settings["iter_limit"] == 9
    qp.warm_start(V_STAR, Y_STAR)  # a no-op: DAQP keeps its working set


def test_daqp_missing_is_named_with_its_install_command(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp raises ImportError
    with pytest.raises(ImportError) as err:
        make("daqp")
    assert str(err.value) == "the daqp QP backend needs the daqp package: pip install 'gsmpc[daqp]'"


def test_daqp_setup_failure_is_an_error():
    with pytest.raises(RuntimeError, match=r"DAQP setup failed \(exitflag -"):
        make_qp_solver("daqp", -np.eye(2), Q, A, L, U, **SETTINGS)  # not positive definite


def test_registry_and_unknown_name():
    assert {k: QP_SOLVERS.load(k) for k in QP_SOLVERS} == {"osqp": OsqpQP, "daqp": DaqpQP}
    assert isinstance(make("osqp"), OsqpQP) and isinstance(make("daqp"), DaqpQP)
    with pytest.raises(ValueError, match=r"^unknown QP solver 'gurobi'; valid QP solvers: osqp, daqp$"):
        make("gurobi")
