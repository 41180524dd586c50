"""The disturbances f_m (on the pole) and f_M (on the cart): the paper's triangular pulses and
seeded, held Gaussian white noise (SPEC section 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Disturbance",
    "Zero",
    "TriangularPulse",
    "HeldGaussian",
    "PULSE_F_M",
    "PULSE_F_CART",
    "GAUSS_SIGMA_M",
    "GAUSS_SIGMA_CART",
    "GAUSS_HOLD",
    "DEFAULT_SEED",
]

#: Gaussian defaults. The paper gives no magnitude; these are SPEC's: with them a good regulator
#: at a 10 ms sample time holds RMS theta near 0.45 deg, a "slight oscillation" as the paper says.
GAUSS_SIGMA_M = 0.5  # [N] standard deviation of f_m
GAUSS_SIGMA_CART = 1.0  # [N] standard deviation of f_M
GAUSS_HOLD = 0.01  # [s] a new sample every 10 ms, held in between
DEFAULT_SEED = 0


class Disturbance:
    """A force [N] as a function of simulation time t [s]; vectorised over t."""

    def __call__(self, t):
        raise NotImplementedError

    def events(self) -> list[tuple[float, str]]:
        """(time, text) of the disturbance's discrete events (start, end) for the logs."""
        return []

    @property
    def active(self) -> bool:
        return True


@dataclass(frozen=True)
class Zero(Disturbance):
    def __call__(self, t):
        return np.zeros_like(np.asarray(t, dtype=float)) if np.ndim(t) else 0.0

    @property
    def active(self) -> bool:
        return False


@dataclass(frozen=True)
class TriangularPulse(Disturbance):
    """0 at t_start, linear up to ``peak`` [N] at t_peak, linear down to 0 at t_end."""

    t_start: float  # [s]
    t_peak: float  # [s]
    t_end: float  # [s]
    peak: float  # [N]
    name: str = "f"

    def __post_init__(self):
        if not self.t_start < self.t_peak < self.t_end:
            raise ValueError(f"pulse times must satisfy t_start < t_peak < t_end, got "
                             f"{self.t_start}, {self.t_peak}, {self.t_end}")

    def __call__(self, t):
        v = np.interp(t, [self.t_start, self.t_peak, self.t_end], [0.0, self.peak, 0.0], left=0.0, right=0.0)
        return float(v) if np.ndim(v) == 0 else v

    def events(self):
        return [(self.t_start, f"{self.name} pulse starts (peak {self.peak:g} N at {self.t_peak:g} s)"),
                (self.t_end, f"{self.name} pulse ends")]


#: The paper's pulses (Simulations I, Figs. 7 and 8).
PULSE_F_M = TriangularPulse(8.0, 8.5, 9.0, 2.0, "f_m")  # [s, s, s, N]
PULSE_F_CART = TriangularPulse(15.0, 15.5, 16.0, 3.0, "f_M")  # [s, s, s, N]


class HeldGaussian(Disturbance):
    """Zero-mean white noise with standard deviation ``sigma`` [N], a new sample every ``hold``
    [s] (sample k holds on [k*hold, (k+1)*hold)), drawn from ``numpy.random.default_rng([seed,
    stream])``: f_m and f_M use streams 0 and 1, so they are independent, and f_m is the same in
    case B and case D. The same (sigma, hold, seed, stream) gives the same samples, bit for bit."""

    def __init__(self, sigma: float, hold: float = GAUSS_HOLD, seed: int = DEFAULT_SEED,
                 duration: float = 60.0, name: str = "f", stream: int = 0):
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"noise sigma must be >= 0 [N], got {sigma!r}")
        if not (np.isfinite(hold) and hold > 0):
            raise ValueError(f"noise hold time must be > 0 [s], got {hold!r}")
        if not (isinstance(seed, (int, np.integer)) and seed >= 0):
            raise ValueError(f"noise seed must be a non-negative integer, got {seed!r}")
        self.sigma, self.hold, self.seed, self.name = float(sigma), float(hold), int(seed), name
        n = int(np.ceil(duration / hold)) + 2
        self.samples = sigma * np.random.default_rng([self.seed, int(stream)]).standard_normal(n)

    def __call__(self, t):
        # the 1e-9 guards t = k*hold computed as k*dt with rounding below the boundary
        k = np.floor(np.asarray(t, dtype=float) / self.hold + 1e-9).astype(int)
        if np.any(k >= len(self.samples)) or np.any(k < 0):
            raise ValueError(f"{self.name}: t outside the noise's span [0, {(len(self.samples) - 2) * self.hold:g}] s")
        v = self.samples[k]
        return float(v) if np.ndim(v) == 0 else v

    def events(self):
        return [(0.0, f"{self.name} Gaussian noise on (sigma {self.sigma:g} N, hold {self.hold * 1e3:g} ms, seed {self.seed})")]
