"""The benchmark's rti and peers sections (tools/bench/rti.py, tools/bench/peers.py; a test here, not in
tests/tools, whose files each name a module tools/NAME.py): the peers' reference QP is the problem it says
(checked against gsmpc's LinearMPC on the variant both can state), a missing peer is a reason in
the report, never an error; the sections' goals turn their figures into PASS/MISS."""

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("daqp", reason="the peers' reference QPs are solved by DAQP")

ROOT = str(Path(__file__).resolve().parents[2])
if ROOT not in sys.path:  # the tools package from the checkout, appended (tests/tools/conftest.py)
    sys.path.append(ROOT)

from gsmpc.control.mpc import LinearMPC, MPCSettings  # noqa: E402
from gsmpc.model.linearize import linearize  # noqa: E402
from tools.bench import peers  # noqa: E402
from tools.bench.report import peers_report, rti_goals  # noqa: E402


def test_problem_a_is_lmpcs_cart_pole_from_gsmpcs_model():
    p = peers.lmpc_problem()
    assert p["N"] == 50 and p["Ts"] == 0.01 and p["u_max"] == 2.0 and p["theta_max"] == 0.3
    m = linearize(0.0, 0.01)
    assert np.allclose(p["Bd"], 100.0 * m.Bu) and np.allclose(m.A, peers.LMPC_A)


def test_the_reference_qp_variant_is_what_linear_mpc_solves():
    """The dense QP of problem (a) without the soft bound (its LinearMPC variant) and LinearMPC on
    the same model in newtons give the same first input along the recorded run."""
    p = peers.lmpc_problem()
    full, like = peers.ProblemA(p), peers.ProblemA(p, like_linear_mpc=True)
    X, R, UP, U = peers.record_a({**p, "steps": 80, "r": p["r"][:80]}, full)
    assert np.all(np.abs(U) <= 2.0 + 1e-9) and np.abs(U).max() == pytest.approx(2.0)  # the bound acts
    assert np.abs(X[:, 2]).max() > 0.3  # the soft bound is passed: the variant differs from the full problem
    ref = peers.DaqpRef(like)
    mpc = LinearMPC(linearize(0.0, 0.01), MPCSettings(Ts=0.01, horizon=50, w_x=1.44, w_du=0.01 / 1e4,
                                                      terminal="dare", u_max=200.0, solver="daqp"))
    du = [abs(ref.solve_data(*like.data(X[k], R[k], UP[k])) - mpc.solve(X[k], R[k], 100.0 * UP[k]).u / 100.0)
          for k in range(len(X))]
    assert max(du) < 1e-8


def test_a_missing_peer_is_reported_with_its_reason():
    doc = {"a": {"context": "3 steps", "TinyMPC": "not installed (pip install 'gsmpc[peers]')",
                 "DAQP floor (the QP's update + solve)": {"median_us": 10.0, "p90_us": 12.0, "min_us": 9.0,
                                                         "max_du": 0.0, "steps_over_tol": 0, "agrees": True}}}
    text = "\n".join(peers_report(doc))
    assert "(3 steps)" in text and "TinyMPC" in text and "not installed (pip install 'gsmpc[peers]')" in text and "yes" in text
    assert "skipped: daqp is not installed" in "\n".join(peers_report({"missing": "daqp is not installed"}))


def test_the_rti_goals_pass_and_miss_on_their_figures():
    def doc(step_us, passed, settle):
        return {"replay": {"step": {"median_us": step_us, "p90_us": step_us}}, "loop": {"median_us": step_us},
                "cases": {"returncode": 0 if passed == 24 else 1, "passed": passed, "cases": 24, "failed": [],
                          "settle_A": {"pulse_xd1": settle, "pulse_xd20": 4.15, "pulse_xd40": 7.0}},
                "nmpc": {n: {"settle": s} for n, s in (("pulse_xd1", 1.75), ("pulse_xd20", 4.15), ("pulse_xd40", 7.0))}}

    good = [g["status"] for g in rti_goals(doc(180.0, 24, 1.74))]
    assert good == ["PASS"] * 5
    bad = [g["status"] for g in rti_goals(doc(600.0, 23, 1.90))]
    assert bad == ["MISS", "MISS", "MISS", "PASS", "PASS"]
    assert [g["status"] for g in rti_goals({"missing": "daqp is not installed"})] == ["n/a"]


def test_the_planning_goals_pass_and_miss_on_their_figures():
    from tools.bench.planning import COLD_PLAN_GOAL_S, GAINS_GOAL_S, STEP_GOAL_US, planning_goals, planning_report
    from tools.bench.report import goal_row

    def doc(gains_s, cold_s, step_us):
        return {"gains": {"20": {"steps": 146, "median_s": gains_s, "min_s": gains_s}},
                "cold_40": {"seconds": cold_s, "steps": 258},
                "robust": {"model": {"median_us": step_us, "p90_us": step_us, "plan_time_s": 0.0, "passed": True,
                                     "settle_time": 2.92}}}

    ok = planning_goals(doc(GAINS_GOAL_S, COLD_PLAN_GOAL_S, STEP_GOAL_US), goal_row)
    assert [g["status"] for g in ok] == ["PASS"] * 3  # the limits themselves pass
    miss = planning_goals(doc(GAINS_GOAL_S * 1.01, COLD_PLAN_GOAL_S * 1.01, STEP_GOAL_US * 1.01), goal_row)
    assert [g["status"] for g in miss] == ["MISS"] * 3
    assert miss[0]["value"] == pytest.approx(GAINS_GOAL_S * 1.01e3)  # reported in ms
    assert "20 m (146 steps)" in "\n".join(planning_report(doc(0.001, 3.0, 40.0)))
    assert [g["status"] for g in planning_goals({"missing": "CasADi is not installed"}, goal_row)] == ["n/a"]
    assert planning_goals(None, goal_row) == [] and planning_report(None) == []


def test_the_sweeps_goal_passes_and_misses_on_its_figures_and_a_missing_extra_is_said():
    from tools.bench.report import goal_row
    from tools.bench.sweeps import LOOP_GOAL, RUNS_FOR_HOURS, sweeps_goals, sweeps_report

    physics = {"hold_loop_s": 0.25, "c_loop_s": 0.2}

    def doc(ratio, sweep):
        return {"solver": "daqp", "estimator": "kalman", "scenario": "pulse_xd20", "case": "D", "duration_s": 30.0,
                "loop_s": 0.25 * ratio, "loop_ratio": ratio, "physics": physics, "sweep": sweep}

    sweep = {"runs": 20, "workers": 2, "wall_s": 12.0, "passed": 20, "estimators": ["kalman"],
             "run_wall_median_s": 0.5, "run_ratio": 2.0, "task_cpu_per_run_s": 0.45, "core_s_per_run": 1.2,
             "overhead_ratio": 4.8, "core_hours_1e6_loop": 0.45 * RUNS_FOR_HOURS / 3600,
             "core_hours_1e6_sweep": 1.2 * RUNS_FOR_HOURS / 3600, "core_hours_1e6_physics": 0.25 * RUNS_FOR_HOURS / 3600}
    ok = sweeps_goals(doc(LOOP_GOAL, sweep), goal_row)
    assert [g["status"] for g in ok] == ["PASS", "n/a"]  # the limit itself passes; the sweep's cost is reported
    assert "333 core-hours" in ok[1]["detail"]  # 1.2 core-s a run, 10^6 runs
    assert [g["status"] for g in sweeps_goals(doc(LOOP_GOAL * 1.01, sweep), goal_row)] == ["MISS", "n/a"]
    text = "\n".join(sweeps_report(doc(1.1, sweep)))
    assert "125 core-hours at the workers' CPU per run, 333 with this sweep's overhead (the physics alone 69)" in text
    missing = doc(1.1, {"missing": "the sweep extra is not installed"})
    assert sweeps_goals(missing, goal_row)[1]["detail"] == "the sweep extra is not installed"
    assert "sweep: the sweep extra is not installed" in "\n".join(sweeps_report(missing))
    assert sweeps_goals(None, goal_row) == [] and sweeps_report(None) == []


def test_the_step_with_d_goal_is_the_ratio_to_the_floor_on_the_same_qps():
    from tools.bench.latency import CONFIGS
    from tools.bench.report import goals

    label = CONFIGS[0][0]

    def rows(step_us, du):
        doc = {"methods": {label: {"GSMPC step with d (daqp)": {"median_us": step_us, "max_du": du},
                                   "DAQP Model update+solve (with d)": {"median_us": 10.0, "max_du": du}}}}
        return [g for g in goals(doc) if g["goal"].startswith("#22.1 DAQP step with d")]

    (ok,) = rows(15.0, 1e-12)
    assert ok["status"] == "PASS" and ok["value"] == 1.5 and "floor 10.0 us" in ok["detail"]
    assert [g["status"] for g in rows(15.1, 1e-12)] == ["MISS"]
    assert [g["status"] for g in rows(12.0, 1e-3)] == ["MISS"]  # fast but not the same answer


def test_the_step_with_d_is_held_to_the_floors_answers_on_the_same_qps():
    """The "with d" rows replay the recorded states with a constant d: the step is given the
    recorded u_prev, so that it solves the floor's very QPs, and each is held to the other's u."""
    from tools.bench import methods
    from tools.bench.latency import closed_loop

    rec = closed_loop(MPCSettings(horizon=20), 0.4, solver="daqp")
    step, floor = methods.GsmpcStep(rec, "daqp", methods.D_EST), methods.DaqpModel(rec, methods.D_EST)
    assert (step.reference, floor.reference) == (floor.name, step.name)
    out = methods.replay(rec, [step, floor], passes=1, expensive_passes=1, warmup=2)
    assert out[step.name]["max_du"] < 1e-9 and out[floor.name]["max_du"] < 1e-9
    plain = methods.replay(rec, [methods.GsmpcStep(rec, "daqp")], passes=1, expensive_passes=1, warmup=2)
    assert plain["GSMPC step (daqp)"]["max_du"] < 1e-6  # without d: the recorded answers themselves


def test_the_beside_the_loop_goal_is_every_step_shorter_than_the_period():
    from tools.bench.planning import planning_goals, planning_report
    from tools.bench.report import goal_row

    def doc(longest_ms):
        side = {"max_step_ms": longest_ms, "p99_step_ms": 0.3, "max_step_waiting_ms": longest_ms,
                "move_starts_s": 0.5, "settle_time": 5.6, "Ts_ms": 20.0}
        return {"gains": {}, "cold_40": {"seconds": 0.4, "steps": 258}, "robust": {},
                "beside": {"scenario": "pulse_xd40", "case": "A", "background": side,
                           "inline": {**side, "max_step_ms": 2000.0, "move_starts_s": 0.0, "settle_time": 5.14}}}

    rows = [g for g in planning_goals(doc(19.9), goal_row) if "beside the loop" in g["goal"]]
    assert [g["status"] for g in rows] == ["PASS"] and "inline the longest step was 2.00 s" in rows[0]["detail"]
    assert [g["status"] for g in planning_goals(doc(20.0), goal_row) if "beside" in g["goal"]] == ["MISS"]
    assert "background: longest step 19.9 ms (p99 0.30 ms), the move from 0.50 s" in "\n".join(planning_report(doc(19.9)))
