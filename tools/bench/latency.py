"""Controller step latency on a MuJoCo closed loop, and the record of its states for the replays.

The loop has no governor and follows a square-wave reference (0 <-> A every 3 s; A = 4 m at
Ts = 0.05, 3 m at Ts = 0.02, where 4 m drops the pole), so that the input bound is active in the
transients and inactive the rest. It runs twice from the same start: the first run warms up and
records, the second is timed (it must give the same inputs).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from gsmpc import Controller, ControllerConfig, MPCSettings, make_plant

from .common import ns, stats

__all__ = ["CONFIGS", "MAIN", "DEFAULT", "Recorded", "closed_loop", "config_of", "latency_entry"]

CONFIGS = (("p=20", MPCSettings(Ts=0.05, horizon=20)), ("p=40", MPCSettings(Ts=0.05, horizon=40)),
           ("p=80", MPCSettings(Ts=0.05, horizon=80)), ("default p=50 Ts=0.02", MPCSettings()))
MAIN = "p=40"
DEFAULT = "default p=50 Ts=0.02"
SQUARE_HALF_PERIOD = 3.0  # [s] the reference toggles 0 <-> A this often


def square_amplitude(Ts: float) -> float:
    """Step of the square wave [m]: the bound is active in the transients, the pole stays up."""
    return 4.0 if Ts >= 0.04 else 3.0


def x_ref(t: float, amp: float) -> float:
    return amp if int(t // SQUARE_HALF_PERIOD) % 2 == 0 else 0.0


@dataclass
class Recorded:
    """The closed loop's states and the GSMPC's answers, step by step."""

    settings: MPCSettings
    X: np.ndarray  # (n, 4)
    x_d: np.ndarray  # reference (no governor: also what the MPC sees)
    u_prev: np.ndarray
    idx: np.ndarray  # active MPC
    u: np.ndarray  # the GSMPC's first move
    plan_active: np.ndarray  # some planned input at the bound
    u_active: np.ndarray  # the first move at the bound
    iters: np.ndarray
    lat_ns: np.ndarray  # Controller.step, timed on the closed loop
    peak_theta_deg: float


def config_of(settings: MPCSettings) -> ControllerConfig:
    return ControllerConfig(mpc=settings, governor=None)


def _plan_at_bound(ctrl, i, X, xt, up, u_max) -> bool:
    mpc = ctrl.schedule.controllers[i]
    v = mpc.last_solution[0]
    w = mpc.state_vector(X, xt, up)
    return bool(np.max(np.abs(mpc.Uw @ w + mpc.Uv @ v)) >= u_max - 1e-6)


def closed_loop(settings: MPCSettings, duration: float, solver: str = "osqp") -> Recorded:
    """MuJoCo closed loop with the GSMPC on the square-wave reference; run twice, the second timed."""
    s = settings.with_(solver=solver)
    ctrl = Controller(config_of(s))
    plant = make_plant("mujoco")
    n_hold = round(s.Ts / plant.dt)
    n = round(duration / s.Ts)
    hold_run = [(n_hold, 0.0, 0.0)]  # no disturbance: one run per control period
    amp = square_amplitude(s.Ts)
    u_max = s.u_max
    out = None
    for rep in range(2):  # rep 0: warm-up; rep 1: timed
        plant.reset(np.zeros(4))
        ctrl.reset()
        X_, xd_, up_, u_ = np.zeros((n, 4)), np.zeros(n), np.zeros(n), np.zeros(n)
        idx_, pa_, it_, lat = np.zeros(n, int), np.zeros(n, bool), np.zeros(n, int), np.zeros(n, np.int64)
        for k in range(n):
            X = plant.state
            xd = x_ref(k * s.Ts, amp)
            up = ctrl.u_prev
            t0 = ns()
            d = ctrl.step(X, xd)
            lat[k] = ns() - t0
            plant.hold(d.u, hold_run)
            i = d.diagnostics["controller"]
            X_[k], xd_[k], up_[k], idx_[k], u_[k] = X, xd, up, i, d.u
            pa_[k] = _plan_at_bound(ctrl, i, X, xd, up, u_max)
            it_[k] = d.diagnostics["qp_iter"]
        if out is not None and not np.array_equal(out[4], u_):
            print(f"warning: the timed closed loop differs from the warm-up one by "
                  f"{np.max(np.abs(out[4] - u_)):.2e} N", file=sys.stderr)
        out = (X_, xd_, up_, idx_, u_, pa_, it_, lat)
    X_, xd_, up_, idx_, u_, pa_, it_, lat = out
    return Recorded(s, X_, xd_, up_, idx_, u_, pa_, np.abs(u_) >= u_max - 1e-6, it_, lat,
                    float(np.degrees(np.max(np.abs(X_[:, 2])))))


def latency_entry(rec: Recorded, rec_daqp: Recorded | None) -> dict:
    s = rec.settings
    entry = {"Ts": s.Ts, "horizon": s.horizon, "steps": len(rec.u),
             "bound_active_frac": float(rec.plan_active.mean()),
             "first_move_at_bound_frac": float(rec.u_active.mean()),
             "models_used": sorted(set(rec.idx.tolist())), "peak_theta_deg": rec.peak_theta_deg,
             "iterations_median": float(np.median(rec.iters)), "iterations_max": int(rec.iters.max()),
             "osqp": stats(rec.lat_ns), "osqp_bound_active": stats(rec.lat_ns[rec.plan_active]),
             "osqp_bound_inactive": stats(rec.lat_ns[~rec.plan_active])}
    if rec_daqp is not None:
        entry["daqp"] = stats(rec_daqp.lat_ns)
        entry["daqp_closed_loop_max_du_vs_osqp"] = float(np.max(np.abs(rec_daqp.u - rec.u)))
    return entry
