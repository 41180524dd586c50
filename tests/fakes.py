"""The fakes the log tests share: a synthetic case's identity, rows and events, and feeding them
to a recorder the way the runner does (events before the first row at or after their time)."""

from __future__ import annotations

import math

from gsmpc.control.gsmpc import SCHEDULE_FIELDS
from gsmpc.logs.records import CaseInfo, record_fields

TS = 0.02
FIELDS = record_fields(SCHEDULE_FIELDS)  # a GSMPC run's row
EVENTS = [(1.0, "switch to MPC 1 (theta_i = 0.1 rad)", "info"),
          (2.0, "disturbance f_m = 5 N starts", "warning"),
          (2.5, "disturbance f_m ends", "error")]


def fake_info(case: str = "A", *, x_d: float = 40.0, plant: str = "mujoco", seed: int = 7,
              timings: bool = True, **kw) -> CaseInfo:
    """A GSMPC case at x_d; ``timings`` keeps the wall-clock field (solve_time) in the logs."""
    return CaseInfo(scenario="fake_xd40", case=case, plant=plant, controller="gsmpc", seed=seed, x_d=x_d,
                    duration=4.0, Ts=TS, pole_half_length=0.5, fields=FIELDS,
                    controller_info={"operating_angles": [0.0, 0.1, 0.2]},
                    settings={"N": 20, "rho": 0.5, "Q": [10.0, 1.0]},
                    versions={"mujoco": "3.2.0", "osqp": "1.0.0"}, timings=timings, **kw)


def fake_rows(n: int = 200, phase: float = 0.0) -> list[dict]:
    """n rows of smooth synthetic motion; ``phase`` makes cases differ."""
    rows = []
    for k in range(n):
        t = k * TS
        rows.append({
            "t": t, "x": 3.0 * math.sin(0.4 * t + phase) + 0.1 * k, "x_dot": 1.2 * math.cos(0.4 * t) + 5.0,
            "theta": 0.3 * math.sin(1.3 * t + phase), "theta_dot": 0.39 * math.cos(1.3 * t),
            "u": 90.0 * math.sin(0.8 * t + phase), "f_m": 5.0 if 2.0 <= t < 2.5 else 0.0,
            "f_M": 1.0 if k > 150 else 0.0, "x_ref": 40.0, "controller": (k // 60 + int(phase)) % 7,
            "theta_i": 0.1 * (k // 60), "x_target": min(40.0, 0.5 * k),
            "qp_status": "solved" if k % 37 else "max iter", "solve_time": 1e-3 + 1e-6 * k,
            "qp_iter": 10 + k % 7, "fallback": k % 37 == 0,
        })
    return rows


def feed(rec, rows, events) -> None:
    """record() every row, with each (t, text, level) event logged before the first row at or after t."""
    pending = list(events)
    for row in rows:
        while pending and pending[0][0] <= row["t"]:
            rec.event(*pending.pop(0))
        rec.record(row)
