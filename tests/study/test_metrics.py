"""The study's figures and verdict (metrics.py), checked on synthetic traces with known answers.

Every threshold of ``Criteria`` is moved just across its value, both ways; the settle deadline is
derived from the scenario; a paper scenario is judged end to end with its expected verdict.
"""

import math

import numpy as np
import pytest

from gsmpc.model.params import PARAMS
from gsmpc.study.metrics import CRITERIA, Criteria, case_metrics, check_case, in_band, settle_deadline
from gsmpc.study.scenarios import Scenario

TS = 0.02  # [s] the synthetic traces' control period
N = 1500  # 30 s of rows
EPS = 1e-6


def trace(x_d=1.0, n=N, **cols):
    """A run that sits exactly on x_d, upright, at rest; ``cols`` overrides columns."""
    t = np.arange(n) * TS
    tr = {"t": t, "x": np.full(n, x_d), "x_dot": np.zeros(n), "theta": np.zeros(n), "u": np.zeros(n),
          "controller": np.full(n, 3)}
    tr.update({k: np.asarray(v, dtype=float) if k != "controller" else np.asarray(v) for k, v in cols.items()})
    return tr


def passing(**over) -> dict:
    """Figures that pass every criterion with room to spare (pulse and noisy judging alike)."""
    m = {"fell": False, "peak_theta": 0.1, "peak_u": 10.0, "duration": 30.0, "settle_time": 2.0,
         "recovery": [1.0, 1.0], "final_x_err": 0.0, "final_theta": 0.0, "final_x_dot": 0.0,
         "final_mean_x_err": 0.0, "final_mean_theta": 0.0, "final_mean_x_dot": 0.0,
         "rms_x_last": 0.0, "rms_theta_last": 0.0}
    m.update(over)
    return m


# -- the documented values of the criteria ---------------------------------------------------

def test_criteria_defaults_are_the_documented_ones():
    c = Criteria()
    assert c == CRITERIA
    assert c.fall_angle == pytest.approx(math.radians(90.0))  # "fallen" is the pole horizontal
    assert c.min_duration == 30.0  # the study's >= 30 s runs
    assert c.band_x_frac == 0.02  # 2 % of the move
    assert c.band_theta == pytest.approx(math.radians(2.0))
    assert c.settle_base == 8.0 and c.settle_pace == 0.375
    assert c.u_max == PARAMS.u_max == 100.0  # Table 1's bound
    assert c.recover_within == 5.0
    assert c.final_x == 0.02 and c.final_x_dot == 0.02
    assert c.final_theta == pytest.approx(math.radians(0.25))
    assert c.rms_window == 10.0
    assert c.final_window == 1.0  # a noisy sensor: the mean of the last second is "the end"
    assert c.rms_x == 0.1
    assert c.rms_theta == pytest.approx(math.radians(1.0))


@pytest.mark.parametrize("distance, deadline", [(1.0, 8.0), (20.0, 8.0), (40.0, 15.0), (-40.0, 15.0), (0.0, 8.0)])
def test_the_documented_deadlines(distance, deadline):
    # "Together they give the study's deadlines 8 / 8 / 15 s at x_d = 1 / 20 / 40 m."
    assert CRITERIA.settle_deadline(distance) == pytest.approx(deadline)


def test_deadline_is_the_larger_of_base_and_pace():
    c = Criteria(settle_base=2.0, settle_pace=0.5)
    assert c.settle_deadline(3.0) == 2.0  # 1.5 < base
    assert c.settle_deadline(4.0) == 2.0  # equal
    assert c.settle_deadline(10.0) == 5.0
    assert c.settle_deadline(-10.0) == 5.0


def test_settle_deadline_comes_from_the_scenario():
    # derived from the length of the move, x_d - x0, not from x_d alone
    assert settle_deadline(Scenario("s", 40.0)) == pytest.approx(15.0)
    assert settle_deadline(Scenario("s", 40.0, initial=(30.0, 0.0, 0.0, 0.0))) == pytest.approx(8.0)
    assert settle_deadline(Scenario("s", 10.0, initial=(50.0, 0.0, 0.0, 0.0))) == pytest.approx(15.0)
    assert settle_deadline(Scenario("s", 33.3)) == pytest.approx(0.375 * 33.3)  # no table lookup
    assert settle_deadline(Scenario("s", -60.0)) == pytest.approx(22.5)
    # the scenario's own deadline wins, whatever the move
    assert settle_deadline(Scenario("s", 40.0, settle_by=3.5)) == 3.5
    from types import SimpleNamespace  # a Scenario refuses settle_by = 0; settle_deadline must not read it as "none"
    assert settle_deadline(SimpleNamespace(x_d=1.0, initial=(0.0,) * 4, settle_by=0.0)) == 0.0
    # the criteria passed in are the ones used
    assert settle_deadline(Scenario("s", 40.0), Criteria(settle_base=1.0, settle_pace=1.0)) == 40.0


# -- the band ----------------------------------------------------------------------------------

def test_in_band_needs_both_position_and_angle():
    th_in, th_out = math.radians(2.0) - EPS, math.radians(2.0) + EPS
    assert in_band(1.0, 0.0, 1.0)
    assert not in_band(1.0 + 0.02 + EPS, 0.0, 1.0)  # angle fine, position out
    assert not in_band(1.0, th_out, 1.0)  # position fine, angle out
    assert not in_band(1.0, -th_out, 1.0)
    assert not in_band(1.5, th_out, 1.0)
    assert in_band(1.0 - 0.02 + EPS, th_in, 1.0) and in_band(1.0 + 0.02 - EPS, -th_in, 1.0)


@pytest.mark.parametrize("x_d", [1.0, 20.0, -20.0, 0.5, 0.0])
def test_band_width_scales_with_the_move(x_d):
    half = 0.02 * max(1.0, abs(x_d))
    x = x_d + np.array([-half - EPS, -half + EPS, half - EPS, half + EPS])
    assert in_band(x, np.zeros(4), x_d).tolist() == [False, True, True, False]


def test_band_edges_are_inclusive():
    c = Criteria(band_x_frac=0.25, band_theta=0.5)  # binary fractions: exact edges
    assert in_band(np.array([0.75, 1.25]), np.array([0.5, -0.5]), 1.0, c).all()


def test_band_follows_the_criteria_given():
    assert in_band(1.05, 0.0, 1.0, Criteria(band_x_frac=0.1))
    assert not in_band(1.05, 0.0, 1.0)
    assert in_band(1.0, 0.1, 1.0, Criteria(band_theta=0.2))
    assert not in_band(1.0, 0.1, 1.0)


# -- figures of a synthetic run ----------------------------------------------------------------

def test_settle_time_of_a_step():
    x = np.where(np.arange(N) * TS < 2.0 - 1e-9, 0.0, 1.0)  # jumps into the band at 2.0 s
    m = case_metrics(trace(x=x), 1.0)
    assert m["settle_time"] == pytest.approx(2.0)
    assert m["duration"] == pytest.approx(30.0)


def test_settle_time_is_for_good_not_the_first_entry():
    t = np.arange(N) * TS
    x = np.where(t < 1.0, 0.0, 1.0)
    x[(t >= 3.0 - 1e-9) & (t < 3.5 - 1e-9)] = 1.5  # leaves the band again at 3.0-3.5 s
    assert case_metrics(trace(x=x), 1.0)["settle_time"] == pytest.approx(3.5)


def test_settle_time_by_angle_alone():
    t = np.arange(N) * TS
    th = np.where(t < 4.0 - 1e-9, 0.1, 0.0)  # cart on target, the pole tilted until 4 s
    assert case_metrics(trace(theta=th), 1.0)["settle_time"] == pytest.approx(4.0)


def test_never_settled_is_nan():
    t = np.arange(N) * TS
    assert math.isnan(case_metrics(trace(x=np.zeros(N)), 1.0)["settle_time"])
    x = np.ones(N)
    x[-1] = 0.0  # out of the band at the very last row
    assert math.isnan(case_metrics(trace(x=x), 1.0)["settle_time"])
    assert case_metrics(trace(x=np.where(t < 29.98 - 1e-9, 0.0, 1.0)), 1.0)["settle_time"] == pytest.approx(29.98)


def pulse_run(settle=2.0, out=((8.2, 10.0), (15.2, 17.5))):
    """A step settled at ``settle``; the state leaves the band on each (a, b) of ``out``."""
    t = np.arange(N) * TS
    x = np.where(t < settle - 1e-9, 0.0, 1.0)
    for a, b in out:
        x[(t >= a - 1e-9) & (t < b - 1e-9)] = 1.3
    return trace(x=x)


def test_recovery_after_each_pulse():
    m = case_metrics(pulse_run(), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["settle_time"] == pytest.approx(2.0)
    assert m["recovery"] == pytest.approx([1.0, 1.5])  # back at 10.0 and 17.5 s


def test_a_pulse_that_never_leaves_the_band_recovers_in_zero():
    m = case_metrics(pulse_run(out=[(15.2, 16.5)]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["recovery"] == pytest.approx([0.0, 0.5])


def test_recovery_back_during_the_pulse_is_zero():
    m = case_metrics(pulse_run(out=[(8.1, 8.6)]), 1.0, [(8.0, 9.0)])
    assert m["recovery"] == [0.0]


def test_recovery_is_judged_until_the_next_pulse():
    # out after the first pulse until the second starts: not back before the next pulse -> nan
    m = case_metrics(pulse_run(out=[(8.2, 15.1)]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert math.isnan(m["recovery"][0])
    assert m["recovery"][1] == pytest.approx(0.0)
    # the last pulse is judged until the end of the run
    m = case_metrics(pulse_run(out=[(15.2, 30.0)]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["recovery"][0] == 0.0 and math.isnan(m["recovery"][1])


def test_a_pulse_before_settling_does_not_hide_the_settling():
    m = case_metrics(pulse_run(settle=12.0, out=[]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["settle_time"] == pytest.approx(12.0)
    # settled before the first pulse: its later excursion does not move the settle time
    m = case_metrics(pulse_run(settle=3.0), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["settle_time"] == pytest.approx(3.0)


def test_settling_only_after_the_last_pulse():
    m = case_metrics(pulse_run(settle=20.0, out=[]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["settle_time"] == pytest.approx(20.0)


def test_fall_is_at_ninety_degrees():
    below = math.pi / 2 - EPS
    th = np.zeros(N)
    th[700] = below
    assert not case_metrics(trace(theta=th), 1.0)["fell"]
    th[700] = -math.pi / 2
    m = case_metrics(trace(theta=th), 1.0)
    assert m["fell"] and m["peak_theta"] == pytest.approx(math.pi / 2)
    assert case_metrics(trace(theta=th), 1.0, c=Criteria(fall_angle=2.0))["fell"] is False


def test_figures_of_a_known_run():
    t = np.arange(N) * TS
    x = np.where(t < 1.0, -0.1, 1.0)  # undershoot 0.1 m for 1 s, then on target
    x[100] = 1.25  # a 0.25 m overshoot at t = 2 s
    th = np.zeros(N)
    th[200] = -0.05
    u = np.zeros(N)
    u[10], u[11] = 30.0, -40.0
    xdot = np.zeros(N)
    xdot[-1] = -0.5
    ctrl = np.full(N, 3)
    ctrl[300:310] = 4  # two switches
    m = case_metrics(trace(x=x, theta=th, u=u, x_dot=xdot, controller=ctrl), 1.0)
    assert m["undershoot"] == pytest.approx(0.1)
    assert m["overshoot"] == pytest.approx(0.25)
    assert m["peak_theta"] == pytest.approx(0.05)
    assert m["peak_u"] == pytest.approx(40.0)
    assert m["iae_x"] == pytest.approx((50 * 1.1 + 0.25) * TS)
    assert m["iae_theta"] == pytest.approx(0.05 * TS)
    assert m["final_x_err"] == 0.0 and m["final_theta"] == 0.0
    assert m["final_x_dot"] == pytest.approx(0.5)
    assert m["switches"] == 2
    assert "fallbacks" not in m and "step_time_median" not in m


def test_over_and_undershoot_of_a_negative_move():
    x = np.full(N, -5.0)
    x[10], x[20] = 0.3, -5.4  # 0.3 m the wrong way first, then 0.4 m beyond x_d
    m = case_metrics(trace(x_d=-5.0, x=x), -5.0)
    assert m["undershoot"] == pytest.approx(0.3)
    assert m["overshoot"] == pytest.approx(0.4)


def test_final_state_is_the_last_row():
    x, th = np.ones(N), np.zeros(N)
    x[-1], th[-1] = 1.03, -0.01
    x[-2] = 9.0
    m = case_metrics(trace(x=x, theta=th), 1.0)
    assert m["final_x_err"] == pytest.approx(0.03)
    assert m["final_theta"] == pytest.approx(0.01)


def test_rms_is_over_the_last_window_only():
    t = np.arange(N) * TS
    x = np.ones(N)
    th = np.zeros(N)
    x[t < 20.0 - 1e-9] = 5.0  # off before the last 10 s: not counted
    th[t < 20.0 - 1e-9] = 1.0
    m = case_metrics(trace(x=x, theta=th), 1.0)
    assert m["rms_x_last"] == 0.0 and m["rms_theta_last"] == 0.0
    x[t >= 20.0 - 1e-9] = 1.0 + np.where(np.arange(np.count_nonzero(t >= 20.0 - 1e-9)) % 2, 0.3, -0.3)
    th[t >= 20.0 - 1e-9] = 0.02
    m = case_metrics(trace(x=x, theta=th), 1.0)
    assert m["rms_x_last"] == pytest.approx(0.3)
    assert m["rms_theta_last"] == pytest.approx(0.02)
    # the window is the one in the criteria: 20 s counts the first 10 s too
    m = case_metrics(trace(x=np.where(t < 10.0 - 1e-9, 1.0, np.where(t < 20.0 - 1e-9, 2.0, 1.0))), 1.0,
                     c=Criteria(rms_window=20.0))
    assert m["rms_x_last"] == pytest.approx(math.sqrt(0.5))


def test_rms_window_starts_exactly_window_before_the_end():
    t = np.arange(N) * TS
    x = np.ones(N)
    x[np.isclose(t, 20.0)] = 1.0 + math.sqrt(500.0)  # the first row of the window: counted
    x[np.isclose(t, 19.98)] = 100.0  # the row before: not counted
    assert case_metrics(trace(x=x), 1.0)["rms_x_last"] == pytest.approx(1.0)


def test_fallbacks_and_step_times():
    fb = np.zeros(N, dtype=bool)
    fb[[3, 9, 40]] = True
    tr = trace()
    tr["fallback"] = fb
    st = np.arange(1, 101) * 1e-3
    m = case_metrics(tr, 1.0, step_time=st)
    assert m["fallbacks"] == 3
    assert m["step_time_median"] == pytest.approx(0.0505)
    assert m["step_time_p95"] == pytest.approx(np.percentile(st, 95))
    assert m["step_time_max"] == pytest.approx(0.1)
    assert "step_time_median" not in case_metrics(tr, 1.0, step_time=[])


def test_duration_is_rows_times_period():
    assert case_metrics(trace(n=100), 1.0)["duration"] == pytest.approx(2.0)
    assert case_metrics(trace(n=1), 1.0)["duration"] == 0.0



def test_leaving_the_band_at_the_pulse_start_instant():
    # the stretch before a pulse ends just before the pulse starts: a state that leaves the band
    # exactly at 8.0 s had settled before it (at 2 s), and recovers after it
    m = case_metrics(pulse_run(out=[(8.0, 8.5), (15.0, 15.5)]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["settle_time"] == pytest.approx(2.0)
    assert m["recovery"] == [0.0, 0.0]
    # the recovery stretch also ends just before the next pulse starts
    m = case_metrics(pulse_run(out=[(8.2, 8.6), (15.0, 15.5)]), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert m["recovery"] == [0.0, 0.0]


def test_recovery_with_three_pulses_looks_to_the_next_one():
    pulses = [(5.0, 6.0), (12.0, 13.0), (20.0, 21.0)]
    m = case_metrics(pulse_run(out=[(5.5, 7.0), (12.5, 14.0), (20.5, 23.0)]), 1.0, pulses)
    assert m["recovery"] == pytest.approx([1.0, 1.0, 2.0])
    # back after pulse 1 only once pulse 2 has started: not back before the next pulse
    m = case_metrics(pulse_run(out=[(5.5, 12.5)]), 1.0, pulses)
    assert math.isnan(m["recovery"][0]) and m["recovery"][1:] == [0.0, 0.0]


def test_a_run_that_starts_in_the_band_settles_at_zero():
    assert case_metrics(trace(), 1.0)["settle_time"] == 0.0


def test_the_band_of_the_criteria_given_is_used():
    x = np.where(np.arange(N) * TS < 3.0 - 1e-9, 1.05, 1.0)  # 5 cm off until 3 s
    assert case_metrics(trace(x=x), 1.0)["settle_time"] == pytest.approx(3.0)
    assert case_metrics(trace(x=x), 1.0, c=Criteria(band_x_frac=0.1))["settle_time"] == 0.0


def test_a_trace_that_starts_later():
    tr = trace(n=100)
    tr["t"] = 5.0 + np.arange(100) * TS  # a window of a run, from 5 s
    tr["x"] = np.full(100, 1.5)
    m = case_metrics(tr, 1.0)
    assert m["duration"] == pytest.approx(7.0)  # the end of the run [s]
    assert m["iae_x"] == pytest.approx(100 * 0.5 * TS)


def test_two_rows_have_a_period():
    m = case_metrics(trace(n=2, x=[0.0, 0.0]), 1.0)
    assert m["duration"] == pytest.approx(2 * TS) and m["iae_x"] == pytest.approx(2 * TS)


@pytest.mark.parametrize("x_d", [0.0, 0.5])
def test_over_and_undershoot_of_short_and_zero_moves(x_d):
    # x_d >= 0 is a move toward +x: overshoot is beyond x_d on the + side, undershoot below 0
    x = np.full(N, x_d)
    x[10], x[20] = x_d + 0.125, -0.25
    m = case_metrics(trace(x_d=x_d, x=x), x_d)
    assert m["overshoot"] == pytest.approx(0.125)
    assert m["undershoot"] == pytest.approx(0.25)


def test_a_trace_read_back_from_csv_text_is_judged_alike():
    # the CSV logs hold text: figures of the strings equal those of the numbers
    t = np.arange(N) * TS
    x = np.where(t < 2.0 - 1e-9, 0.0, 1.0)
    tr = trace(x=x, x_dot=np.full(N, 0.01), u=np.full(N, 3.0), theta=np.full(N, 0.001))
    text = {k: [repr(float(v)) for v in col] for k, col in tr.items() if k != "controller"}
    text["controller"] = tr["controller"]
    st = [0.001, 0.002, 0.004]
    a = case_metrics(tr, 1.0, step_time=st)
    b = case_metrics(text, 1.0, step_time=[repr(v) for v in st])
    assert a == b and a["settle_time"] == pytest.approx(2.0)

# -- the verdict: every criterion moved just across its threshold --------------------------------

def test_passing_figures_pass_both_ways():
    for case in "ABCD":
        assert check_case(passing(), case, noisy=False, settle_by=8.0) == []
        assert check_case(passing(), case, noisy=True, settle_by=8.0) == []


def test_a_fall_fails():
    f = check_case(passing(fell=True, peak_theta=math.pi / 2), "B", False, None)
    assert len(f) == 1 and "fell" in f[0] and "90.0 deg" in f[0]


@pytest.mark.parametrize("noisy", [False, True])
def test_force_bound(noisy):
    assert check_case(passing(peak_u=100.0), "B", noisy, None) == []
    assert check_case(passing(peak_u=100.0 + 1e-9), "B", noisy, None) == []  # rounding tolerance
    f = check_case(passing(peak_u=100.0 + EPS), "B", noisy, None)
    assert len(f) == 1 and "|u|" in f[0]
    assert check_case(passing(peak_u=120.0), "B", noisy, None, Criteria(u_max=150.0)) == []


@pytest.mark.parametrize("noisy", [False, True])
def test_minimum_duration(noisy):
    assert check_case(passing(duration=30.0), "C", noisy, None) == []
    assert check_case(passing(duration=30.0 - 1e-9), "C", noisy, None) == []  # rounding tolerance
    f = check_case(passing(duration=30.0 - 1e-6), "C", noisy, None)
    assert len(f) == 1 and "< 30 s" in f[0]
    assert check_case(passing(duration=10.0), "C", noisy, None, Criteria(min_duration=10.0)) == []


@pytest.mark.parametrize("noisy", [False, True])
def test_case_a_must_settle_strictly_before_its_deadline(noisy):
    assert check_case(passing(settle_time=8.0 - EPS), "A", noisy, 8.0) == []
    late = check_case(passing(settle_time=8.0), "A", noisy, 8.0)
    assert len(late) == 1 and "case A settled" in late[0]
    assert len(check_case(passing(settle_time=12.0), "A", noisy, 8.0)) == 1
    assert len(check_case(passing(settle_time=math.nan), "A", noisy, 8.0)) == 1  # never settled
    assert check_case(passing(settle_time=0.5), "A", noisy, 1.0) == []


@pytest.mark.parametrize("case", "BCD")
def test_settling_is_judged_in_case_a_only(case):
    assert check_case(passing(settle_time=math.nan), case, False, 8.0) == []
    assert check_case(passing(settle_time=25.0), case, True, 8.0) == []


def test_no_deadline_no_settle_check():
    assert check_case(passing(settle_time=math.nan), "A", False, None) == []


def test_recovery_within_five_seconds():
    assert check_case(passing(recovery=[5.0, 0.0]), "D", False, None) == []
    f = check_case(passing(recovery=[0.0, 5.0 + EPS]), "D", False, None)
    assert len(f) == 1 and f[0].startswith("pulse 2:")
    f = check_case(passing(recovery=[math.nan, 6.0]), "D", False, None)  # never back: fails
    assert [s[:8] for s in f] == ["pulse 1:", "pulse 2:"]
    assert check_case(passing(recovery=[6.0]), "D", False, None, Criteria(recover_within=6.0)) == []


@pytest.mark.parametrize("key, limit, text", [
    ("final_x_err", 0.02, "final |x - x_d|"),
    ("final_theta", math.radians(0.25), "final |theta|"),
    ("final_x_dot", 0.02, "final |x_dot|"),
])
def test_final_state_of_a_pulse_case(key, limit, text):
    assert check_case(passing(**{key: limit}), "B", False, None) == []
    f = check_case(passing(**{key: limit * (1 + 1e-6)}), "B", False, None)
    assert len(f) == 1 and f[0].startswith(text)
    # the limit is the criteria's
    field = {"final_x_err": "final_x"}.get(key, key)
    assert check_case(passing(**{key: 2 * limit}), "B", False, None, Criteria(**{field: 3 * limit})) == []


@pytest.mark.parametrize("key, limit, text", [
    ("rms_x_last", 0.1, "RMS(x - x_d)"),
    ("rms_theta_last", math.radians(1.0), "RMS theta"),
])
def test_rms_of_a_noisy_case(key, limit, text):
    assert check_case(passing(**{key: limit}), "D", True, None) == []
    f = check_case(passing(**{key: limit * (1 + 1e-6)}), "D", True, None)
    assert len(f) == 1 and f[0].startswith(text) and "last 10 s" in f[0]
    field = key[:-5]  # rms_x_last -> rms_x
    assert check_case(passing(**{key: 2 * limit}), "D", True, None, Criteria(**{field: 3 * limit})) == []


def test_noisy_cases_ignore_the_final_state_and_recovery():
    bad_end = passing(final_x_err=1.0, final_theta=1.0, final_x_dot=1.0, recovery=[math.nan])
    assert check_case(bad_end, "D", True, None) == []
    assert len(check_case(bad_end, "D", False, None)) == 4


def test_pulse_cases_ignore_the_rms():
    bad_rms = passing(rms_x_last=1.0, rms_theta_last=1.0)
    assert check_case(bad_rms, "D", False, None) == []
    assert len(check_case(bad_rms, "D", True, None)) == 2


def test_every_failure_is_listed():
    m = passing(fell=True, peak_u=200.0, duration=10.0, settle_time=math.nan, recovery=[9.0],
                final_x_err=1.0, final_theta=1.0, final_x_dot=1.0)
    assert len(check_case(m, "A", False, 8.0)) == 8


def test_synthetic_run_judged_end_to_end():
    # figures from case_metrics feed check_case: a run that settles at 2 s and recovers in 1 / 1.5 s
    m = case_metrics(pulse_run(), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert check_case(m, "A", False, 8.0) == []
    assert check_case(m, "A", False, 2.0)  # settled at 2.0 s: not *before* 2.0 s
    m = case_metrics(pulse_run(out=((8.2, 14.5),)), 1.0, [(8.0, 9.0), (15.0, 16.0)])
    assert [f[:8] for f in check_case(m, "D", False, None)] == ["pulse 1:"]


# -- one paper scenario judged end to end (the fast suite's verdict) --------------------------

@pytest.fixture(scope="module")
def pulse_xd1_case_a():
    from gsmpc.control import Controller
    from gsmpc.plant.mujoco import MujocoPlant
    from gsmpc.study.loop import run_case
    from gsmpc.study.scenarios import SCENARIOS

    return run_case(SCENARIOS["pulse_xd1"], "A", MujocoPlant(), Controller())  # the full 30 s


@pytest.mark.study_run
def test_pulse_xd1_case_a_passes_on_mujoco(pulse_xd1_case_a):
    r = pulse_xd1_case_a
    assert r.passed and r.failures == []
    m = r.metrics
    assert m["duration"] == pytest.approx(30.0)
    assert 1.0 < m["settle_time"] < 8.0  # the paper's Fig. 9: settled well before the first pulse
    assert m["recovery"] == []  # case A: no pulse
    assert not m["fell"] and m["peak_u"] <= 100.0
    assert np.all(r.trace["f_m"] == 0.0) and np.all(r.trace["f_M"] == 0.0)


@pytest.mark.study_run
def test_the_same_run_fails_a_deadline_it_misses(pulse_xd1_case_a):
    m = pulse_xd1_case_a.metrics
    assert check_case(m, "A", False, m["settle_time"]) != []  # settled at, not before
    assert check_case(m, "A", False, m["settle_time"] + TS) == []


# -- a noisy sensor: the end is the mean of the last final_window --------------------------------

def noisy_end(mean_theta: float, amplitude: float, period: int = 10) -> np.ndarray:
    """theta [rad] at rest but for the last 10 s: a square wave of +-amplitude about mean_theta
    (zero mean over any whole number of periods), ending on its high half."""
    th = np.zeros(N)
    k = np.arange(500)
    th[-500:] = mean_theta + amplitude * np.where((k // (period // 2)) % 2 == 0, -1.0, 1.0)
    return th


def test_a_noisy_sensor_judges_the_mean_of_the_last_second():
    amp = math.radians(0.4)  # every sample of the last 10 s is 0.4 deg off, the mean is 0
    m = case_metrics(trace(theta=noisy_end(0.0, amp)), 1.0)
    assert m["final_theta"] == pytest.approx(amp)
    assert m["final_mean_theta"] == pytest.approx(0.0, abs=1e-12)
    assert check_case(m, "B", False, None) == ["final |theta| 0.400 deg > 0.25 deg"]  # the last sample
    assert check_case(m, "B", False, None, sensor_noise=True) == []  # the mean


def test_a_noisy_sensor_still_sees_an_offset():
    off = CRITERIA.final_theta + math.radians(0.01)
    m = case_metrics(trace(theta=noisy_end(off, math.radians(0.1))), 1.0)
    assert m["final_mean_theta"] == pytest.approx(off)
    assert check_case(m, "B", False, None, sensor_noise=True) == [
        "final |theta| (mean over the last 1 s) 0.260 deg > 0.25 deg"]
    x = np.full(N, 1.0)
    x[-50:] += CRITERIA.final_x + 0.001
    m = case_metrics(trace(x=x), 1.0)
    assert check_case(m, "B", False, None, sensor_noise=True) == [
        "final |x - x_d| (mean over the last 1 s) 0.0210 m > 0.02 m"]
    xdot = np.zeros(N)
    xdot[-50:] = CRITERIA.final_x_dot + 0.001
    m = case_metrics(trace(x_dot=xdot), 1.0)
    assert check_case(m, "B", False, None, sensor_noise=True) == [
        "final |x_dot| (mean over the last 1 s) 0.0210 m/s > 0.02 m/s"]


def test_the_final_window_is_the_last_final_window_seconds():
    th = np.zeros(N)
    th[-75:-50] = math.radians(1.0)  # 1 deg from 1.5 s to 1 s before the end, 0 after
    m = case_metrics(trace(theta=th), 1.0)
    assert m["final_mean_theta"] == pytest.approx(0.0)
    m = case_metrics(trace(theta=th), 1.0, c=Criteria(final_window=1.5))
    assert m["final_mean_theta"] == pytest.approx(math.radians(1.0) * 25 / 75)


def test_a_noisy_sensor_also_applies_the_rms_limits():
    # a sustained 1.2 deg oscillation whose last samples and mean are fine
    th = noisy_end(0.0, math.radians(1.2))
    th[-1] = 0.0
    m = case_metrics(trace(theta=th), 1.0)
    assert check_case(m, "B", False, None) == []  # judged by the last sample: at rest
    assert check_case(m, "B", False, None, sensor_noise=True) == [
        "RMS theta over the last 10 s 1.199 deg > 1 deg"]
    assert check_case(passing(rms_x_last=0.11), "B", False, None, sensor_noise=True) == [
        "RMS(x - x_d) over the last 10 s 0.110 m > 0.1 m"]
    assert check_case(passing(rms_x_last=0.11), "B", False, None) == []


# -- a constant pole push: theta is measured from the rest angle --------------------------------

def test_final_and_rms_theta_are_measured_from_the_rest_angle():
    rest = math.radians(-5.82)
    th = np.where(np.arange(N) * TS >= 5.0, rest, 0.0)
    m = case_metrics(trace(theta=th), 1.0, rest_theta=rest)
    assert m["rest_theta"] == rest
    assert m["final_theta"] == pytest.approx(0.0, abs=1e-12)
    assert m["final_mean_theta"] == pytest.approx(0.0, abs=1e-12)
    assert m["rms_theta_last"] == pytest.approx(0.0, abs=1e-12)
    assert check_case(m, "B", False, None) == []
    upright = case_metrics(trace(theta=th), 1.0)  # judged as if the pole could stand upright
    assert upright["final_theta"] == pytest.approx(abs(rest))
    assert check_case(upright, "B", False, None) == ["final |theta| 5.820 deg > 0.25 deg"]
    off = case_metrics(trace(theta=th + math.radians(0.3)), 1.0, rest_theta=rest)
    assert check_case(off, "B", False, None) == ["final |theta - theta_rest (-5.82 deg)| 0.300 deg > 0.25 deg"]
    assert check_case(off, "B", True, None) == []  # RMS 0.3 deg < 1 deg
    wobble = case_metrics(trace(theta=th + noisy_end(0.0, math.radians(1.5))), 1.0, rest_theta=rest)
    assert check_case(wobble, "B", True, None) == ["RMS theta - theta_rest over the last 10 s 1.500 deg > 1 deg"]


def test_a_scenarios_own_duration_replaces_the_minimum():
    m = passing(duration=20.0)
    assert check_case(m, "B", False, None) == ["run 20.0 s < 30 s"]
    assert check_case(m, "B", False, None, min_duration=20.0) == []
    assert check_case(m, "B", False, None, min_duration=25.0) == ["run 20.0 s < 25 s"]


def test_figures_without_a_rest_angle_speak_of_theta():
    # hand-made figures (no "rest_theta" key) are judged from theta = 0, and say so
    assert check_case(passing(rms_theta_last=math.radians(1.5)), "B", True, None) == [
        "RMS theta over the last 10 s 1.500 deg > 1 deg"]
    assert check_case(passing(final_theta=math.radians(0.3)), "B", False, None) == [
        "final |theta| 0.300 deg > 0.25 deg"]
