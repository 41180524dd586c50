"""Performance figures of one closed-loop run, and the study's pass/fail criteria."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.angles import wrap_angles
from ..model.params import PARAMS

__all__ = ["Criteria", "CRITERIA", "case_metrics", "check_case", "diverged_text", "in_band", "settle_deadline"]


@dataclass(frozen=True)
class Criteria:
    """The acceptance criteria of the 24-case study (all named; units in brackets).

    fall_angle           |theta| (wrapped into [-pi, pi]: the pole's position) must never reach
                         this [rad] (90 deg), unless the scenario allows falls (a swing-up)
    min_duration         each run lasts at least this long [s] (a scenario file's own duration
                         replaces it: the run must cover the scenario)
    band_x_frac          "settled": |x - x_d| <= band_x_frac * max(1, x_d) ...
    band_theta           ... and |theta| <= band_theta [rad]
    settle_base          case A must settle before max(settle_base, settle_pace * |x_d - x_0|) [s]
    settle_pace          ... (a scenario may give its own settle_by) [s/m]
    u_max                |u| must stay within this [N] (Table 1's bound)
    recover_within       after each pulse ends, back in the band within this [s]
    final_x, final_theta, final_x_dot   pulse cases, at the end [m, rad, m/s]
    final_window         with a noisy sensor, "at the end" is the mean over the last
                         final_window [s], and the RMS limits below apply too
    rms_window           Gaussian cases: RMS over the last rms_window [s] ...
    rms_x, rms_theta     ... of x - x_d and of theta must not exceed these [m, rad]
    """

    fall_angle: float = math.pi / 2
    min_duration: float = 30.0
    band_x_frac: float = 0.02
    band_theta: float = math.radians(2.0)
    # 8 s leaves a short step four times what a good controller needs (~2 s at x_d = 1) and ends
    # as the paper's first pulse starts; 0.375 s/m is an average 2.7 m/s over a long move, below
    # the 3.5-4.5 m/s the governed controllers cruise at. Together they give the study's deadlines
    # 8 / 8 / 15 s at x_d = 1 / 20 / 40 m.
    settle_base: float = 8.0
    settle_pace: float = 0.375
    u_max: float = PARAMS.u_max
    recover_within: float = 5.0
    final_x: float = 0.02
    final_theta: float = math.radians(0.25)
    final_x_dot: float = 0.02
    # A noisy sensor keeps the loop from resting: with the encoders of beyond.toml the shipped
    # loop's steady-state RMS theta is 0.17 deg and RMS x_dot 0.022 m/s (linear theory 0.173 and
    # 0.0221, MuJoCo 0.168 and 0.0229), so by chance one sample in six exceeds final_theta and one
    # in three final_x_dot. The mean over 1 s has a standard deviation of 0.036 deg and 0.0034 m/s
    # (theory): an offset is still seen, the noise is not (docs/estimation.md).
    final_window: float = 1.0
    rms_window: float = 10.0
    rms_x: float = 0.1
    rms_theta: float = math.radians(1.0)

    def settle_deadline(self, distance: float) -> float:
        """Case A's deadline [s] for a move of ``distance`` [m]."""
        return max(self.settle_base, self.settle_pace * abs(distance))


CRITERIA = Criteria()


def settle_deadline(scenario, c: Criteria = CRITERIA) -> float:
    """Case A's settle deadline [s] for a scenario: its own ``settle_by``, else derived from the
    length of its move (Criteria.settle_deadline)."""
    if scenario.settle_by is not None:
        return float(scenario.settle_by)
    return c.settle_deadline(scenario.x_d - scenario.initial[0])


def in_band(x, theta, x_d: float, c: Criteria = CRITERIA) -> np.ndarray:
    """The settle band; theta is a pole position (theta and theta + 2 pi are the same pole)."""
    return (np.abs(x - x_d) <= c.band_x_frac * max(1.0, abs(x_d))) & (np.abs(wrap_angles(theta)) <= c.band_theta)


def _enter_for_good(t, ok, t0: float, t1: float) -> float:
    """First time in [t0, t1) from which ``ok`` holds until t1; nan if it never does."""
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    tt, oo = t[sel], ok[sel]
    if len(tt) == 0 or not oo[-1]:
        return math.nan
    bad = np.flatnonzero(~oo)
    return float(tt[0] if len(bad) == 0 else tt[bad[-1] + 1])


def case_metrics(trace: dict, x_d: float, pulses: list[tuple[float, float]] = (), c: Criteria = CRITERIA,
                 step_time=None, rest_theta: float = 0.0) -> dict:
    """Figures of one run from its per-control-step trace (arrays keyed by FIELDS names).

    pulses: (start, end) [s] of each disturbance pulse in the run, in time order.
    settle_time is the first time from which the state stays in the band until the next pulse
    starts (or the end): a pulse that arrives before the step has settled does not hide the
    settling that follows it; recovery_i is the time after pulse i ends until it is back in the band
    for good (until the next pulse or the end); 0 if the pulse never left the band.
    rest_theta: the angle [rad] the pole must rest at under the disturbances at the end
    (``gsmpc.model.dynamics.rest_angle``; 0 but for a constant pole push): the final and RMS
    figures of theta are measured from it.
    Angles: the trace's theta is the continuous angle; the band, the fall, the final and RMS
    figures and iae_theta take it as a position, wrapped into [-pi, pi] (``wrap_angles``: the same
    numbers for a pole that stays within half a turn of upright). peak_theta is of the continuous
    angle: how far the pole turned (a pole that turned over once has 360 deg). max_x_err is the
    largest |x - x_d| over the run.
    """
    t, x, th_cont, u = (np.asarray(trace[k], dtype=float) for k in ("t", "x", "theta", "u"))
    th = wrap_angles(th_cont)
    xdot = np.asarray(trace["x_dot"], dtype=float)
    Ts = float(t[1] - t[0]) if len(t) > 1 else 0.0
    t_end = float(t[-1] + Ts)
    ok = in_band(x, th, x_d, c)
    starts = [a for a, _ in pulses]
    bounds = [0.0] + starts + [t_end]
    settle = math.nan
    for a, b in zip(bounds[:-1], bounds[1:]):  # the first stretch between pulses it settles in
        settle = _enter_for_good(t, ok, a, b)
        if not math.isnan(settle):
            break
    recoveries = []
    for i, (_, end) in enumerate(pulses):
        nxt = starts[i + 1] if i + 1 < len(pulses) else t_end
        back = _enter_for_good(t, ok, end, nxt)
        recoveries.append(max(0.0, back - end) if not math.isnan(back) else math.nan)
    e = x - x_d
    sgn = 1.0 if x_d >= 0 else -1.0
    last = t >= t_end - c.rms_window - 1e-9
    tail = t >= t_end - c.final_window - 1e-9
    ctrl = np.asarray(trace["controller"])
    fell = bool(np.any(np.abs(th) >= c.fall_angle))
    out = {
        "duration": t_end,
        "fell": fell,
        "settle_time": settle,
        "recovery": recoveries,
        "overshoot": float(max(0.0, np.max(sgn * e))),  # [m] beyond x_d
        "undershoot": float(max(0.0, np.max(-sgn * x))),  # [m] the non-minimum-phase start
        "peak_theta": float(np.max(np.abs(th_cont))),
        "peak_u": float(np.max(np.abs(u))),
        "max_x_err": float(np.max(np.abs(e))),
        "iae_x": float(np.sum(np.abs(e)) * Ts),
        "iae_theta": float(np.sum(np.abs(th)) * Ts),
        "final_x_err": float(abs(e[-1])),
        "rest_theta": float(rest_theta),
        "final_theta": float(abs(th[-1] - rest_theta)),
        "final_x_dot": float(abs(xdot[-1])),
        "final_mean_x_err": float(abs(np.mean(e[tail]))),
        "final_mean_theta": float(abs(np.mean(th[tail]) - rest_theta)),
        "final_mean_x_dot": float(abs(np.mean(xdot[tail]))),
        "rms_x_last": float(np.sqrt(np.mean(e[last] ** 2))),
        "rms_theta_last": float(np.sqrt(np.mean((th[last] - rest_theta) ** 2))),
        "switches": int(np.count_nonzero(np.diff(ctrl))),
    }
    if "fallback" in trace:
        out["fallbacks"] = int(np.count_nonzero(np.asarray(trace["fallback"])))
    if step_time is not None and len(step_time):  # wall clock [s]: the controller's step
        st = np.asarray(step_time, dtype=float)
        out["step_time_median"] = float(np.median(st))
        out["step_time_p95"] = float(np.percentile(st, 95))
        out["step_time_max"] = float(np.max(st))
    return out


def diverged_text(t: float) -> str:
    """The failure of a run whose physics diverged at ``t`` [s]."""
    return (f"diverged: the simulated state left physics at t = {t:.2f} s (not finite, or beyond 1e10; "
            "the plant is too stiff for the 1 ms step, docs/scenarios.md)")


def check_case(m: dict, case: str, noisy: bool, settle_by: float | None, c: Criteria = CRITERIA,
               min_duration: float | None = None, sensor_noise: bool = False, allow_fall: bool = False,
               cart_bound: float | None = None) -> list[str]:
    """The criteria a case fails (empty: it passes).

    noisy: the scenario's disturbances are noise, judged by RMS over the last ``rms_window``;
    otherwise the state at the end is judged, and each pulse's recovery. settle_by: case A's
    deadline [s] (``settle_deadline``), None for no settle check. min_duration: the run must
    last this long [s] (the scenario's own duration; default ``c.min_duration``, the paper's 30 s).
    sensor_noise: the sensor's readings are noisy (``SensorSettings.noisy``), so the loop never
    rests: the state at the end is the mean over the last ``final_window``, and the RMS limits
    apply as well. allow_fall: the pole may pass the fall angle (a swing-up: the scenario's
    ``allow_fall``); cart_bound: |x - x_d| must stay within this for the whole run [m] (the
    scenario's ``cart_bound``; None: no bound).
    """
    min_duration = c.min_duration if min_duration is None else min_duration
    fails = []
    if m.get("diverged") is not None:
        fails.append(diverged_text(m["diverged"]))
    if m["fell"] and not allow_fall:
        fails.append(f"fell: peak |theta| {math.degrees(m['peak_theta']):.1f} deg")
    if cart_bound is not None and not m["max_x_err"] <= cart_bound:
        fails.append(f"the cart went {m['max_x_err']:.2f} m from x_d (> {cart_bound:g} m)")
    if m["peak_u"] > c.u_max + 1e-9:
        fails.append(f"|u| reached {m['peak_u']:.3f} N")
    if m["duration"] < min_duration - 1e-9:
        fails.append(f"run {m['duration']:.1f} s < {min_duration:g} s")
    if case == "A" and settle_by is not None and not (m["settle_time"] < settle_by):
        fails.append(f"case A settled at {m['settle_time']:.2f} s, not before {settle_by:g} s")
    rest = m.get("rest_theta", 0.0)  # hand-made figures may not carry one: theta from upright
    angle = "theta" if rest == 0 else "theta - theta_rest"
    if not noisy:
        for i, r in enumerate(m["recovery"]):
            if not (r <= c.recover_within):
                fails.append(f"pulse {i + 1}: back in the band {r:.2f} s after it ended (> {c.recover_within:g} s)")
        key, what = ("final_mean_", f" (mean over the last {c.final_window:g} s)") if sensor_noise else ("final_", "")
        final_angle = angle if rest == 0 else f"{angle} ({math.degrees(rest):+.2f} deg)"
        if m[key + "x_err"] > c.final_x:
            fails.append(f"final |x - x_d|{what} {m[key + 'x_err']:.4f} m > {c.final_x} m")
        if m[key + "theta"] > c.final_theta:
            fails.append(f"final |{final_angle}|{what} {math.degrees(m[key + 'theta']):.3f} deg > "
                         f"{math.degrees(c.final_theta):g} deg")
        if m[key + "x_dot"] > c.final_x_dot:
            fails.append(f"final |x_dot|{what} {m[key + 'x_dot']:.4f} m/s > {c.final_x_dot} m/s")
    if noisy or sensor_noise:
        if m["rms_x_last"] > c.rms_x:
            fails.append(f"RMS(x - x_d) over the last {c.rms_window:g} s {m['rms_x_last']:.3f} m > {c.rms_x} m")
        if m["rms_theta_last"] > c.rms_theta:
            fails.append(f"RMS {angle} over the last {c.rms_window:g} s {math.degrees(m['rms_theta_last']):.3f} deg"
                         f" > {math.degrees(c.rms_theta):g} deg")
    return fails
