"""The plant's sensors: what a controller can read of the true state (quantized, noisy, late).

A sensor is hardware beside the plant, so it lives here: it turns the plant's true state
X = [x, x_dot, theta, theta_dot] into a reading, knowing nothing of controllers. A scenario gives
its ``SensorSettings`` (``[scenario.sensor]``); the default is today's exact full state.
Per reading, in this order: white noise, quantization (an encoder counts a noisy position), then
the delay line.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["STATE_NAMES", "FULL_STATE", "ENCODERS", "SensorSettings", "Sensor", "SENSOR_STREAM",
           "MAX_DELAY", "quantize"]

#: The state's names, in the order of X.
STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
#: What a sensor may measure: the full state (the default, today's exact state) or the two
#: encoders of a real cart-pole (cart position and pole angle).
FULL_STATE = STATE_NAMES
ENCODERS = ("x", "theta")

#: Random stream of the sensor noise within a case's seed: the disturbances draw streams 0 (f_m)
#: and 1 (f_M), so the sensor's own stream 2 leaves their samples unchanged.
SENSOR_STREAM = 2

#: Longest sensor delay [s]: half a second is 25 control periods at Ts = 0.02 s, far beyond what
#: a balancing loop survives; a larger value is a typo.
MAX_DELAY = 0.5  # [s]


def quantize(v, resolution):
    """Readings ``v`` rounded to whole counts of ``resolution`` (elementwise; 0: not quantized)."""
    v, res = np.asarray(v, dtype=float), np.asarray(resolution, dtype=float)
    counts = np.round(v / np.where(res > 0, res, 1.0))
    return np.where(res > 0, res * counts, v)


@dataclass(frozen=True)
class SensorSettings:
    """A sensor as a scenario gives it (all optional: the default reads the exact full state).

    measure           FULL_STATE or ENCODERS (x and theta only: the velocities must be estimated)
    x_resolution      [m] quantization of x (an encoder's count; 0: none)
    theta_resolution  [rad] quantization of theta (0: none)
    x_sigma           [m] standard deviation of the white noise on x
    theta_sigma       [rad] standard deviation of the white noise on theta
    delay             [s] the reading is this old; a whole number of control periods
    """

    measure: tuple[str, ...] = FULL_STATE
    x_resolution: float = 0.0  # [m]
    theta_resolution: float = 0.0  # [rad]
    x_sigma: float = 0.0  # [m]
    theta_sigma: float = 0.0  # [rad]
    delay: float = 0.0  # [s]

    def __post_init__(self) -> None:
        object.__setattr__(self, "measure", tuple(self.measure))
        if self.measure not in (FULL_STATE, ENCODERS):
            raise ValueError(f"sensor measure must be {list(ENCODERS)} or the full state {list(FULL_STATE)}, "
                             f"got {list(self.measure)}")
        for name in ("x_resolution", "theta_resolution", "x_sigma", "theta_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"sensor {name} must be a finite number >= 0, got {v!r}")
        if not (math.isfinite(self.delay) and 0 <= self.delay <= MAX_DELAY):
            raise ValueError(f"sensor delay must be in 0 .. {MAX_DELAY:g} s, got {self.delay!r}")

    @property
    def exact(self) -> bool:
        """True for today's sensor: the exact full state, at once."""
        return self == SensorSettings()

    @property
    def noisy(self) -> bool:
        """True when a reading carries noise or a count's error: the loop then never comes to
        rest (the study judges its final state over a window, ``Criteria.final_window``)."""
        return any(v > 0 for v in (self.x_resolution, self.theta_resolution, self.x_sigma, self.theta_sigma))

    @property
    def full(self) -> bool:
        return self.measure == FULL_STATE

    @property
    def indices(self) -> tuple[int, ...]:
        """Positions in X of the measured quantities."""
        return tuple(STATE_NAMES.index(n) for n in self.measure)

    def variances(self) -> np.ndarray:
        """Variance of each measured quantity's error: noise plus quantization (a uniform error
        of one count, resolution^2 / 12); 0 for the velocities, which carry neither."""
        var = {"x": self.x_sigma ** 2 + self.x_resolution ** 2 / 12.0,
               "theta": self.theta_sigma ** 2 + self.theta_resolution ** 2 / 12.0}
        return np.array([var.get(n, 0.0) for n in self.measure])

    def delay_steps(self, Ts: float) -> int:
        """The delay in control periods of Ts [s]; it must be a whole number of them."""
        n = round(self.delay / Ts)
        if abs(n * Ts - self.delay) > 1e-9 * max(Ts, 1.0):
            raise ValueError(f"sensor delay {self.delay:g} s is not a whole number of control periods "
                             f"(Ts = {Ts:g} s)")
        return n

    def as_dict(self) -> dict:
        return {"measure": list(self.measure), "x_resolution": self.x_resolution,
                "theta_resolution": self.theta_resolution, "x_sigma": self.x_sigma,
                "theta_sigma": self.theta_sigma, "delay": self.delay}


class Sensor:
    """Reads the true state once per control period of Ts [s]; ``read(X)`` returns the measured
    quantities (``settings.measure``, in that order). Noise draws its own stream
    (``SENSOR_STREAM``) of the case's seed."""

    def __init__(self, settings: SensorSettings = SensorSettings(), Ts: float = 0.02, seed: int = 0):
        self.settings = settings
        self.n_delay = settings.delay_steps(Ts)
        self._idx = list(settings.indices)
        names = settings.measure
        self._res = np.array([{"x": settings.x_resolution, "theta": settings.theta_resolution}.get(n, 0.0)
                              for n in names])
        self._sigma = np.array([{"x": settings.x_sigma, "theta": settings.theta_sigma}.get(n, 0.0)
                                for n in names])
        self._noisy = bool(np.any(self._sigma > 0))
        self._exact = settings.exact
        self.seed = seed
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """A new run: an empty delay line and the noise stream from its start."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng([int(self.seed), SENSOR_STREAM])
        self._line: deque = deque(maxlen=self.n_delay + 1)

    def read(self, X) -> np.ndarray:
        """The reading at this control step of the true state X (the exact sensor returns X)."""
        if self._exact:
            return X
        y = np.asarray(X, dtype=float)[self._idx]
        if self._noisy:
            y = y + self._sigma * self._rng.standard_normal(len(y))
        y = quantize(y, self._res)
        line = self._line
        if not line:  # before t = 0 the sensor read the state at rest: the line starts full
            line.extend([y] * (self.n_delay + 1))
        else:
            line.append(y)
        return line[0]
