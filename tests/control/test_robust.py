"""The robust controller: near the limit on the model, re-planned for a heavier cart it estimates
in the loop, out of the plan through its funnel when shoved, and a swing-up from hanging."""

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the robust controller plans with CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import Controller, ControllerConfig  # noqa: E402
from gsmpc.control.robust import PLAN_INDEX, Robust, RobustSettings  # noqa: E402
from gsmpc.control.trajectory import CACHE_ENV  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402
from gsmpc.plant import OdePlant  # noqa: E402
from gsmpc.study.disturbances import DisturbanceSpec  # noqa: E402
from gsmpc.study.loop import run_case  # noqa: E402
from gsmpc.study.scenarios import get_scenario  # noqa: E402


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plans")
    mp = pytest.MonkeyPatch()
    mp.setenv(CACHE_ENV, str(folder))
    yield folder
    mp.undo()


def move(M=1.0, eta=10.0, duration=3.0, case="A", **scenario):
    sc = replace(get_scenario("pulse_xd1"), plant=(("M", M), ("eta", eta)), duration=duration, **scenario)
    ctrl = Controller(ControllerConfig(kind="robust"))
    return ctrl, run_case(sc, case, OdePlant(sc.plant_params), ctrl)


@pytest.fixture(scope="module")
def nominal(cache):
    return move()


def test_on_the_model_it_is_the_planned_move_near_the_limit(nominal):
    ctrl, res = nominal
    assert isinstance(ctrl, Robust)
    tr = res.trace
    assert set(f.name for f in ctrl.FIELDS) <= set(tr)
    assert res.passed, res.failures
    assert res.metrics["settle_time"] <= 0.8  # tracking's 0.62 s; GSMPC's is 2.16 s
    plan = tr["mode"] == "plan"
    assert plan[0] and not plan[-1] and np.all(tr["controller"][plan] == PLAN_INDEX)
    k = int(np.argmin(plan))
    assert not plan[k:].any() and np.all(tr["controller"][k:] >= 3)  # the catcher's GSMPC: 3 + i
    assert [t for _, t in res.events] == ["plan -> catcher (the plan is spent)"]  # no re-plan, no swap
    assert np.all(np.abs(tr["u"]) <= 100.0)
    # the estimate is the model's, within the grid step, after the move has excited it
    assert tr["M_hat"][k] == pytest.approx(1.0, rel=0.01) and tr["eta_hat"][k] == pytest.approx(10.0, rel=0.03)
    assert np.all(tr["M_model"] == 1.0) and np.all(tr["eta_model"] == 10.0)


def test_a_heavier_cart_is_estimated_and_the_move_planned_again(cache, nominal):
    ctrl, res = move(M=1.19)
    assert res.passed, res.failures
    texts = [t for _, t in res.events]
    assert texts[0].startswith("re-planned for M = 1.216 kg, eta = 10.000 kg/s")  # 1.19 on the 5 % grid
    assert res.events[0][0] == pytest.approx(3 * 0.02)  # at replan_step
    assert any("catcher for M = 1.216 kg" in t for t in texts)
    assert res.metrics["settle_time"] <= 1.2 * nominal[1].metrics["settle_time"]
    tr = res.trace
    assert tr["M_hat"][-1] == pytest.approx(1.19, rel=0.01)
    assert tr["M_model"][-1] == pytest.approx(1.05 ** 4)


def test_a_cold_plan_beside_the_loop_is_waited_for_at_the_start_and_the_re_plan_stays_inline(tmp_path):
    """planning = "background", a fixed 0.2 s latency, an empty cache: the catcher holds the start
    for 10 periods, then the move is the inline one's, 0.2 s later; on the heavier cart the re-plan
    still comes 3 periods into the move, in the step."""
    from gsmpc.control.trajectory import PlanCache

    s = RobustSettings(planning="background", plan_latency=0.2)
    sc = replace(get_scenario("pulse_xd1"), plant=(("M", 1.19),), duration=3.0)
    ctrl = Robust(ControllerConfig(kind="robust", settings=s), cache=PlanCache(tmp_path))
    res = run_case(sc, "A", OdePlant(sc.plant_params), ctrl)
    tr = res.trace
    wait = tr["mode"] == "wait"
    assert np.array_equal(np.flatnonzero(wait), np.arange(10))
    assert np.all(tr["x_target"][wait] == 0.0) and np.all(np.abs(tr["x"][wait]) < 1e-9)
    assert np.all(tr["plan_time"][1:10] == 0.0)  # the steps that hold plan nothing
    texts = [t for _, t in res.events]
    assert texts[0].startswith("plan ready after 0.20 s")
    assert texts[1].startswith("re-planned for M = 1.216 kg") and res.events[1][0] == pytest.approx(0.2 + 3 * 0.02)
    assert tr["plan_time"][13] > 0.0  # the re-plan, in its step
    assert res.passed, res.failures


def shoved(settings):
    """The 1 m move with a 40 N shove on the cart 0.1 s in (0.2 s long), on the model's plant."""
    fM = DisturbanceSpec("pulse", (("t_start", 0.1), ("t_peak", 0.2), ("t_end", 0.3), ("peak", 40.0)))
    sc = replace(get_scenario("pulse_xd1"), duration=4.0, f_M=fM)
    ctrl = Controller(ControllerConfig(kind="robust", settings=settings))
    return run_case(sc, "C", OdePlant(), ctrl)


@pytest.mark.slow
def test_a_shove_mid_move_stays_on_the_plan_inside_the_funnel_and_is_lost_outside_it(cache):
    kept = shoved(RobustSettings())
    assert kept.passed, kept.failures
    texts = [t for _, t in kept.events]
    assert "plan -> catcher (the plan is spent)" in texts and not any("funnel" in t or "re-plan" in t for t in texts)
    assert kept.trace["funnel"][kept.trace["mode"] == "plan"].max() > 100  # far out, yet recovered
    # the shove is taken mostly for a push (d), not for a lighter or heavier cart
    assert np.abs(kept.trace["M_hat"] - 1.0).max() < 0.05
    tight = shoved(RobustSettings(funnel_level=100.0))  # the catcher mid-move is the worse one
    assert tight.metrics["peak_theta"] >= math.pi / 2
    assert any("left the funnel" in t for _, t in tight.events)


@pytest.mark.slow
def test_from_hanging_it_swings_up(cache):
    _, res = move(duration=4.0, initial=(0.0, 0.0, math.pi, 0.0), x_d=0.0, allow_fall=True, cart_bound=3.0)
    assert res.passed, res.failures
    assert res.trace["mode"][0] == "plan"  # the catcher's planned swing-up
    assert res.metrics["settle_time"] <= 2 * 0.570  # twice the time-optimal swing-up


@pytest.mark.parametrize("kw, text", [
    (dict(funnel_level=0.0), "funnel_level must be a finite number > 0"),
    (dict(replan_step=0), "replan_step must be an integer >= 1"),
    (dict(replan_iterations=2.5), "replan_iterations must be an integer >= 1"),
    (dict(q=(1.0, 1.0, 1.0)), "q must be four finite numbers >= 0"),
    (dict(replan_tolerance=math.inf), "replan_tolerance must be a finite number > 0"),
    (dict(replan_theta_limit=2.0), r"replan_theta_limit must be in \(0, pi/2\)"),
])
def test_bad_settings_say_what_is_wrong(kw, text):
    with pytest.raises(ValueError, match=text):
        RobustSettings(**kw)


def test_its_settings_are_data():
    cfg = ControllerConfig(kind="robust").with_settings({"funnel_level": 50.0, "adaptation.quantum": 0.1,
                                                         "catcher.catch_level": 8.0, "plan.force_reserve": 15.0})
    s = cfg.settings
    assert (s.funnel_level, s.adaptation.quantum, s.catcher.catch_level, s.plan.force_reserve) == (50.0, 0.1, 8.0, 15.0)
    ctrl = Controller(cfg, PARAMS)
    assert ctrl.rls.settings.quantum == 0.1 and ctrl.catcher.settings.catch_level == 8.0
