"""Online estimation of the cart's mass M and friction eta from the horizontal momentum balance.

The horizontal momentum of the cart and the pole's point mass (docs/conventions.md §2–3: the pole's
centre at x − l·sin theta) is

    P = (M + m)·x_dot − m·l·cos(theta)·theta_dot,        dP/dt = u − η·x_dot − f_m − f_M

(eq. 14 rearranged: substitute theta_ddot into (M + m)·x_ddot − m·l·(theta_ddot·c − theta_dot²·s)
and it is D·x_ddot = N). Integrated over one control period with the input u_k held (zero-order
hold), it is exact and needs no differentiated signal:

    T_s·u_k − m·Δx_dot + m·l·Δ(cos theta · theta_dot) = M·Δx_dot + η·Δx + T_s·d

with Δ the change over the period and d the period's mean of f_m + f_M. That is a linear
regression y_k = φ_k'·[M, η, d] with φ_k = [Δx_dot, Δx, T_s], solved by recursive least squares
with the parameters as random walks (``ParameterRLS``: a Kalman filter on [M, η, d]; M and η
drift slowly, d fast, so that a push on the cart is taken for a push). The time-optimal moves of ``tracking`` excite it strongly: a
20 m move reaches 4 m/s in 0.1 s. At rest only d is observed; the covariance of M and η is held
(clamped at its prior) so that it does not wind up while nothing excites them.

m and l are taken from the model: m·l enters only through the pole's momentum, which the same
regression could estimate (a fourth column), but the study's mismatches are in M and eta
(docs/robustness.md) and the extra column makes the estimate of M noisier at the start of a move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.params import PARAMS, Params

__all__ = ["AdaptationSettings", "ParameterRLS", "quantize", "SIGNALS"]

#: What the regression is formed from (``AdaptationSettings.signal``).
SIGNALS = ("momentum", "positions")


@dataclass(frozen=True)
class AdaptationSettings:
    """Tuning of the parameter estimate (none of it is the paper's). Units in brackets.

    signal          "momentum": the balance over one period from the full state (exact on eq. 14);
                    "positions": over two periods from x and theta alone (``update_positions``),
                    for a state whose velocities come from a filter on the nominal model
    prior_M, prior_eta  relative standard deviation of the prior (the model's M and eta): 1.0
                    (a factor of about 2 either way is plausible; the study's mismatch map spans
                    0.5-2x)
    prior_d         standard deviation of the prior on the disturbance bias d [N]: 5 N, above
                    the paper's pulses (2 N, 3 N)
    noise           standard deviation of one period's momentum residual [N s]: the unmodelled
                    part of y, a 3 N pulse over one 20 ms period is 0.06 N s; 0.05
    drift_M, drift_eta  how far M and eta may drift in one control period, relative (a random
                    walk of this standard deviation): 1e-4, so that the estimate can follow a slow
                    change (a load picked up) but a push is not taken for a change of mass
    drift_d         how far the disturbance bias may move in one control period [N]: 2 N (a 40 N
                    shove rising over 0.1 s is 8 N a period; the paper's pulses 0.1-0.15 N): a push
                    goes into d, where it belongs, not into M and eta
    quantum         relative step of the parameter grid the controller is built on: 0.05
                    (a bank per 5 % of M or eta; the oracle GSMPC stands over the whole 0.5-2x
                    map, so 5 % is far inside its margin)
    trust           the estimate is used once the relative standard deviation of M and of eta
                    is below this: 0.1 (two grid steps; ``noise`` is a bound, so the deviation is
                    a bound too: on exact states the estimate is within 1 % when it is trusted)
    ratio_min, ratio_max  the estimate is clamped to [ratio_min, ratio_max] x the model: 0.25 and
                    4 (the plant's own bound on eta / M in the 1 ms step, docs/scenarios.md,
                    is far outside; a clamp keeps a bad start from building a degenerate model)
    """

    signal: str = "momentum"
    prior_M: float = 1.0
    prior_eta: float = 1.0
    prior_d: float = 5.0  # [N]
    noise: float = 0.05  # [N s]
    drift_M: float = 1e-4
    drift_eta: float = 1e-4
    drift_d: float = 2.0  # [N]
    quantum: float = 0.05
    trust: float = 0.1
    ratio_min: float = 0.25
    ratio_max: float = 4.0

    def __post_init__(self) -> None:
        if self.signal not in SIGNALS:
            raise ValueError(f"AdaptationSettings.signal must be one of {', '.join(map(repr, SIGNALS))}, "
                             f"got {self.signal!r}")
        for name in ("prior_M", "prior_eta", "prior_d", "noise", "quantum", "trust", "ratio_min", "ratio_max",
                     "drift_M", "drift_eta", "drift_d"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"AdaptationSettings.{name} must be a finite number > 0, got {v!r}")
        if not self.ratio_min < 1.0 < self.ratio_max:
            raise ValueError(f"AdaptationSettings needs ratio_min < 1 < ratio_max (the model itself in range), "
                             f"got {self.ratio_min!r}, {self.ratio_max!r}")


def quantize(value: float, nominal: float, quantum: float, lo: float, hi: float) -> float:
    """``value`` on the geometric grid nominal * (1 + quantum)^k, clamped to [lo, hi] x nominal."""
    r = min(hi, max(lo, value / nominal))
    k = round(math.log(r) / math.log1p(quantum))
    return float(nominal * math.exp(k * math.log1p(quantum)))


class ParameterRLS:
    """Recursive least squares on the momentum balance (module docstring): theta = [M, eta, d].

    ``update(X_prev, u, X)`` takes the state at the start of a period, the input held over it and
    the state at its end. ``params()`` is the model with the estimated M and eta (clamped);
    ``trusted`` says whether both are known to ``settings.trust``."""

    def __init__(self, Ts: float, p: Params = PARAMS, settings: AdaptationSettings = AdaptationSettings()):
        self.Ts, self.model, self.settings = float(Ts), p, settings
        s = settings
        # P is the covariance over noise^2 (``_fuse``: its six entries as plain floats)
        self.P0 = ((s.prior_M * p.M) ** 2 / s.noise ** 2, (s.prior_eta * p.eta) ** 2 / s.noise ** 2,
                   s.prior_d ** 2 / s.noise ** 2)
        self._trust2 = ((s.trust * p.M / s.noise) ** 2, (s.trust * p.eta / s.noise) ** 2)
        self.Q = ((s.drift_M * p.M / s.noise) ** 2, (s.drift_eta * p.eta / s.noise) ** 2, (s.drift_d / s.noise) ** 2)
        self._ml, self._m = p.m * p.l, p.m
        self.reset()

    def reset(self) -> None:
        p = self.model
        self.theta = (p.M, p.eta, 0.0)
        a, b, c = self.P0
        self.P = (a, 0.0, 0.0, b, 0.0, c)
        self.n = 0

    def update(self, X_prev, u: float, X) -> None:
        """One period of the momentum balance: the states at its ends and the input held over it."""
        x0, v0, th0, w0 = X_prev
        x1, v1, th1, w1 = X
        Ts = self.Ts
        y = Ts * u - self._m * (v1 - v0) + self._ml * (math.cos(th1) * w1 - math.cos(th0) * w0)
        self._fuse(y, v1 - v0, x1 - x0)

    def update_positions(self, X0, u0: float, X1, u1: float, X2) -> None:
        """Two periods of the balance from positions alone (``signal = "positions"``): G = (M + m) x
        − m l sin(theta) has dG/dt = P, so its second difference over the periods [t0, t1, t2] is
        the triangle-weighted integral of dP/dt: T_s² (u0 + u1) / 2 − η T_s (x2 − x0) / 2 − T_s² d
        (the friction term by the trapezoid rule). Divided by T_s it is the momentum form's
        regression with Δx_dot → (x2 − 2 x1 + x0) / T_s and Δx → (x2 − x0) / 2."""
        x0, th0 = X0[0], X0[2]
        x1, th1 = X1[0], X1[2]
        x2, th2 = X2[0], X2[2]
        Ts = self.Ts
        dd = (x2 - 2.0 * x1 + x0) / Ts
        y = Ts * (u0 + u1) / 2.0 - self._m * dd + self._ml * (math.sin(th2) - 2.0 * math.sin(th1) + math.sin(th0)) / Ts
        self._fuse(y, dd, (x2 - x0) / 2.0)

    def _fuse(self, y: float, f0: float, f1: float) -> None:
        """The Kalman update of [M, eta, d] with y = f0 M + f1 eta + T_s d. P is kept as its six
        distinct entries (p00, p01, p02, p11, p12, p22): plain floats, no allocation but the result."""
        Ts = self.Ts
        p00, p01, p02, p11, p12, p22 = self.P
        Q0, Q1, Q2 = self.Q
        p00 += Q0  # the random walk: the parameters may have moved since the last period
        p11 += Q1
        p22 += Q2
        q0 = p00 * f0 + p01 * f1 + p02 * Ts
        q1 = p01 * f0 + p11 * f1 + p12 * Ts
        q2 = p02 * f0 + p12 * f1 + p22 * Ts
        den = 1.0 + f0 * q0 + f1 * q1 + Ts * q2
        t0, t1, t2 = self.theta
        err = (y - f0 * t0 - f1 * t1 - Ts * t2) / den
        self.theta = (t0 + q0 * err, t1 + q1 * err, t2 + q2 * err)
        # P <- P - q q' / den, then no wind-up: no direction's variance above its prior (at
        # rest only d is excited), by scaling rows and columns: P_ij s_i s_j
        c = 1.0 / den
        a00 = p00 - q0 * q0 * c
        a11 = p11 - q1 * q1 * c
        a22 = p22 - q2 * q2 * c
        P0 = self.P0
        s0 = 1.0 if a00 <= P0[0] else math.sqrt(P0[0] / a00)
        s1 = 1.0 if a11 <= P0[1] else math.sqrt(P0[1] / a11)
        s2 = 1.0 if a22 <= P0[2] else math.sqrt(P0[2] / a22)
        self.P = (a00 * s0 * s0, (p01 - q0 * q1 * c) * s0 * s1, (p02 - q0 * q2 * c) * s0 * s2, a11 * s1 * s1,
                  (p12 - q1 * q2 * c) * s1 * s2, a22 * s2 * s2)
        self.n += 1

    def covariance(self) -> np.ndarray:
        """The covariance of [M, eta, d] (3 x 3) [kg^2, ...]."""
        p00, p01, p02, p11, p12, p22 = self.P
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]]) * self.settings.noise ** 2

    def std(self) -> np.ndarray:
        """Standard deviations of [M, eta, d] [kg, kg/s, N]."""
        return np.sqrt(np.diag(self.covariance()))

    @property
    def trusted(self) -> bool:
        return self.P[0] <= self._trust2[0] and self.P[3] <= self._trust2[1]

    def raw(self) -> tuple[float, float, float]:
        """The estimate (M [kg], eta [kg/s], d [N]), unclamped."""
        return self.theta

    def params(self) -> Params:
        """The model with the estimated M and eta, each on the settings' grid and clamped."""
        s, p = self.settings, self.model
        M = quantize(self.theta[0], p.M, s.quantum, s.ratio_min, s.ratio_max)
        eta = quantize(self.theta[1], p.eta, s.quantum, s.ratio_min, s.ratio_max)
        return p.replace(M=M, eta=eta)
