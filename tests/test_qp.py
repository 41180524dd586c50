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


def make(name, **kw):
    return make_qp_solver(name, H, Q, A, L, U, **{**SETTINGS, **kw})


@pytest.mark.parametrize("name", ["osqp", "daqp"])
def test_solves_the_hand_solved_qp(name):
    qp = make(name)
    assert qp.name == name
    v, y, ok, status, iters = qp.solve(Q, L, U)
    assert ok is True and status == "solved"
    assert isinstance(iters, int) and iters >= 1
    np.testing.assert_allclose(v, V_STAR, atol=1e-6)
    np.testing.assert_allclose(y, Y_STAR, atol=1e-5)
    np.testing.assert_allclose(H @ v + Q + A.T @ y, 0.0, atol=1e-5)


@pytest.mark.parametrize("name", ["osqp", "daqp"])
def test_new_vectors_each_solve(name):
    """q, l, u change between solves (H and A stay): the second QP's own optimum."""
    qp = make(name)
    qp.solve(Q, L, U)
    # the line moved to v1 + v2 = 2.5, the target to (0, 4): on the line v = (-0.75, 3.25), beyond
    # v2's bound now, so v = (-0.5, 3)
    v, _, ok, _, _ = qp.solve(np.array([0.0, -8.0]), np.array([-1.0, -3.0, 2.5]), np.array([1.0, 3.0, 2.5]))
    assert ok
    np.testing.assert_allclose(v, [-0.5, 3.0], atol=1e-6)


@pytest.mark.parametrize("name", ["osqp", "daqp"])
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
    if name == "osqp":  # OSQP's warm start from the last answer does not reach the new one in 1
        assert not ok


def test_daqp_failure_status_names_its_exitflag():
    qp = make("daqp", max_iter=1)
    _, _, ok, status, _ = qp.solve(np.array([40.0, -60.0]), L, U)
    assert not ok and status.startswith("exitflag -")
    assert int(status.split()[1]) < 1


def test_osqp_failure_status_is_osqps_own():
    qp = make("osqp", max_iter=1)
    _, _, ok, status, _ = qp.solve(np.array([40.0, -60.0]), L, U)
    assert not ok and "maximum iterations" in status


@pytest.mark.parametrize("name", ["osqp", "daqp"])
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


def test_osqp_warm_start_from_the_answer_converges_at_once():
    qp = make("osqp")
    qp.solve(Q, L, U)
    cold = make("osqp")
    _, _, _, _, cold_iters = cold.solve(Q, L, U)
    qp.warm_start(V_STAR, Y_STAR)
    _, _, ok, _, iters = qp.solve(Q, L, U)
    assert ok and iters < cold_iters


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


def test_daqp_setup_failure_is_an_error():
    with pytest.raises(RuntimeError, match=r"DAQP setup failed \(exitflag -"):
        make_qp_solver("daqp", -np.eye(2), Q, A, L, U, **SETTINGS)  # not positive definite


def test_registry_and_unknown_name():
    assert QP_SOLVERS == {"osqp": OsqpQP, "daqp": DaqpQP}
    assert isinstance(make("osqp"), OsqpQP) and isinstance(make("daqp"), DaqpQP)
    with pytest.raises(ValueError, match=r"^unknown QP solver 'gurobi'; valid solvers: osqp, daqp$"):
        make("gurobi")
