"""How the cost of a controller step grows with the horizon p (10-200) and with the number of
models in the bank (1-31), for both QP backends, with the fitted power-law exponent, drawn as a
figure (docs/bench_scaling.png).

Each point is the median of ``GainSchedule.step`` (schedule + QP data + solve) over a timed
MuJoCo closed loop on the square-wave reference (as in ``latency``), at Ts = 0.05 s. The p sweep
uses the paper's seven models; the bank sweep p = 40 and n angles spread evenly over the paper's
range (-80 to 80 deg).
"""

from __future__ import annotations

import numpy as np

from gsmpc import MPCSettings, make_plant
from gsmpc.control import build_gsmpc
from gsmpc.model.linearize import OPERATING_ANGLES

from .common import ns, optional
from .latency import square_amplitude, x_ref

__all__ = ["HORIZONS", "BANKS", "step_cost_us", "scaling", "fit_exponent", "draw"]

HORIZONS = (10, 20, 40, 80, 120, 200)
BANKS = (1, 3, 7, 15, 31)
SCALING_TS = 0.05  # [s]
BANK_P = 40


def step_cost_us(settings: MPCSettings, angles, duration: float) -> float:
    """Median GainSchedule.step [us] on the closed loop (first run warms up, second is timed)."""
    sched = build_gsmpc(settings, angles=angles)
    plant = make_plant("mujoco")
    n_hold = round(settings.Ts / plant.dt)
    hold_run = [(n_hold, 0.0, 0.0)]
    amp = square_amplitude(settings.Ts)
    n = round(duration / settings.Ts)
    lat = np.zeros(n, np.int64)
    for _ in range(2):
        plant.reset(np.zeros(4))
        sched.reset()
        u_prev = 0.0
        for k in range(n):
            X = plant.state
            t0 = ns()
            _, res = sched.step(X, x_ref(k * settings.Ts, amp), u_prev)
            lat[k] = ns() - t0
            u_prev = res.u
            plant.hold(res.u, hold_run)
    return float(np.median(lat) / 1e3)


def fit_exponent(xs, ys) -> float:
    """b of y = a x^b, least squares in log-log."""
    return float(np.polyfit(np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float)), 1)[0])


def scaling(duration: float) -> dict:
    solvers = ["osqp"] + (["daqp"] if optional("daqp") is not None else [])
    out = {"Ts": SCALING_TS, "duration_s": duration, "horizon": {}, "bank": {}, "bank_p": BANK_P}
    lo, hi = float(OPERATING_ANGLES.min()), float(OPERATING_ANGLES.max())
    for solver in solvers:
        base = MPCSettings(Ts=SCALING_TS, solver=solver)
        hp = {p: step_cost_us(base.with_(horizon=p), OPERATING_ANGLES, duration) for p in HORIZONS}
        bank = {n: step_cost_us(base.with_(horizon=BANK_P), np.linspace(lo, hi, n) if n > 1 else [0.0], duration)
                for n in BANKS}
        out["horizon"][solver] = {"us": hp, "exponent": fit_exponent(list(hp), list(hp.values()))}
        out["bank"][solver] = {"us": bank, "exponent": fit_exponent(list(bank), list(bank.values()))}
    return out


def draw(sc: dict, path) -> None:
    """The two log-log panels: cost per step against p and against the bank size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, key, xlabel in ((axes[0], "horizon", "horizon p [steps]"),
                            (axes[1], "bank", f"models in the bank (p = {sc['bank_p']})")):
        for solver, d in sc[key].items():
            xs = [float(x) for x in d["us"]]
            ys = list(d["us"].values())
            ax.loglog(xs, ys, "o-", label=f"{solver}: slope {d['exponent']:.2f}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("GainSchedule.step, median [µs]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"Cost per controller step (Ts = {sc['Ts']:g} s, MuJoCo closed loop, square-wave reference)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
