"""The disturbances f_m (on the pole) and f_M (on the cart): the kinds a scenario may use, by name.

Kinds (``DISTURBANCES``): ``none``; ``pulse``, the paper's triangular pulse; ``gauss``, seeded,
held Gaussian white noise (docs/conventions.md §5); ``step``, a constant push from t_start on. Each kind is
a class with its keys and their units in ``KEYS``; ``DisturbanceSpec`` is the data a scenario file
gives, and builds the disturbance of one case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..registry import Entry, Registry

__all__ = [
    "Disturbance",
    "Zero",
    "TriangularPulse",
    "HeldGaussian",
    "Step",
    "DISTURBANCES",
    "DisturbanceSpec",
    "PULSE_F_M",
    "PULSE_F_CART",
    "GAUSS_SIGMA_M",
    "GAUSS_SIGMA_CART",
    "GAUSS_HOLD",
    "DEFAULT_SEED",
]

#: Gaussian defaults. The paper gives no magnitude; these are gsmpc's (docs/conventions.md §5): with them a good regulator
#: at a 10 ms sample time holds RMS theta near 0.45 deg, a "slight oscillation" as the paper says.
GAUSS_SIGMA_M = 0.5  # [N] standard deviation of f_m
GAUSS_SIGMA_CART = 1.0  # [N] standard deviation of f_M
GAUSS_HOLD = 0.01  # [s] a new sample every 10 ms, held in between
DEFAULT_SEED = 0


class Disturbance:
    """A force [N] as a function of simulation time t [s]; vectorised over t.

    KEYS: the scenario-file keys of the kind -> (unit, default or None if required).
    """

    KEYS: ClassVar[dict[str, tuple[str, float | None]]] = {}
    noise: ClassVar[bool] = False  # judged by RMS over the last seconds (else by the final state)

    def __call__(self, t):
        raise NotImplementedError

    def events(self) -> list[tuple[float, str]]:
        """(time, text) of the disturbance's discrete events (start, end) for the logs."""
        return []

    def window(self) -> tuple[float, float] | None:
        """(start, end) [s] of a pulse, after which the study measures recovery; None otherwise."""
        return None

    @property
    def active(self) -> bool:
        return True

    def mean(self, t: float) -> float:
        """The noise-free value [N] at time t: what a loop resting at t must balance (a noise kind
        is zero-mean: 0)."""
        return 0.0 if self.noise else float(self(t))

    def describe(self) -> str:
        return type(self).__name__

    @classmethod
    def from_keys(cls, keys: dict, *, name: str, seed: int, stream: int, span: float) -> "Disturbance":
        """Build from a scenario's keys (defaults filled in); noise kinds use seed, stream, span."""
        return cls(**keys, name=name)


@dataclass(frozen=True)
class Zero(Disturbance):
    name: str = "f"

    def __call__(self, t):
        return np.zeros_like(np.asarray(t, dtype=float)) if np.ndim(t) else 0.0

    @property
    def active(self) -> bool:
        return False

    def describe(self) -> str:
        return f"no {self.name}"


@dataclass(frozen=True)
class TriangularPulse(Disturbance):
    """0 at t_start, linear up to ``peak`` [N] at t_peak, linear down to 0 at t_end."""

    KEYS: ClassVar = {"t_start": ("s", None), "t_peak": ("s", None), "t_end": ("s", None), "peak": ("N", None)}

    t_start: float  # [s]
    t_peak: float  # [s]
    t_end: float  # [s]
    peak: float  # [N]
    name: str = "f"

    def __post_init__(self):
        if not 0 <= self.t_start < self.t_peak < self.t_end:
            raise ValueError(f"pulse times must satisfy 0 <= t_start < t_peak < t_end, got "
                             f"{self.t_start}, {self.t_peak}, {self.t_end}")

    def __call__(self, t):
        v = np.interp(t, [self.t_start, self.t_peak, self.t_end], [0.0, self.peak, 0.0], left=0.0, right=0.0)
        return float(v) if np.ndim(v) == 0 else v

    def events(self):
        return [(self.t_start, f"{self.name} pulse starts (peak {self.peak:g} N at {self.t_peak:g} s)"),
                (self.t_end, f"{self.name} pulse ends")]

    def window(self):
        return (self.t_start, self.t_end)

    def describe(self) -> str:
        return f"{self.name} triangular pulse {self.peak:g} N at {self.t_start:g}-{self.t_end:g} s"


#: The paper's pulses (Simulations I, Figs. 7 and 8).
PULSE_F_M = TriangularPulse(8.0, 8.5, 9.0, 2.0, "f_m")  # [s, s, s, N]
PULSE_F_CART = TriangularPulse(15.0, 15.5, 16.0, 3.0, "f_M")  # [s, s, s, N]


#: The shortest noise hold [s]: the physics step (1 ms), at which the plant samples a force anyway,
#: so a shorter hold adds no information; it also bounds a case's samples (an hour: 3.6e6, 29 MB).
MIN_HOLD = 1e-3  # [s]


class HeldGaussian(Disturbance):
    """Zero-mean white noise with standard deviation ``sigma`` [N], a new sample every ``hold``
    [s] (sample k holds on [k*hold, (k+1)*hold)), drawn from ``numpy.random.default_rng([seed,
    stream])``: f_m and f_M use streams 0 and 1, so they are independent, and f_m is the same in
    case B and case D. The same (sigma, hold, seed, stream) gives the same samples, bit for bit."""

    KEYS: ClassVar = {"sigma": ("N", None), "hold": ("s", GAUSS_HOLD)}
    noise: ClassVar[bool] = True

    def __init__(self, sigma: float, hold: float = GAUSS_HOLD, seed: int = DEFAULT_SEED,
                 duration: float = 60.0, name: str = "f", stream: int = 0):
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"noise sigma must be >= 0 [N], got {sigma!r}")
        if not (np.isfinite(hold) and hold >= MIN_HOLD):
            raise ValueError(f"noise hold time must be >= {MIN_HOLD:g} s (the physics step), got {hold!r}")
        if isinstance(seed, bool) or not (isinstance(seed, (int, np.integer)) and seed >= 0):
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

    def describe(self) -> str:
        return f"{self.name} Gaussian noise sigma {self.sigma:g} N held {self.hold * 1e3:g} ms"

    @classmethod
    def from_keys(cls, keys: dict, *, name: str, seed: int, stream: int, span: float) -> "HeldGaussian":
        return cls(keys["sigma"], keys["hold"], seed, span, name, stream=stream)


@dataclass(frozen=True)
class Step(Disturbance):
    """A constant push ``value`` [N] from ``t_start`` [s] on (0 before)."""

    KEYS: ClassVar = {"value": ("N", None), "t_start": ("s", 0.0)}

    value: float  # [N]
    t_start: float = 0.0  # [s]
    name: str = "f"

    def __post_init__(self):
        if not (math.isfinite(self.value) and math.isfinite(self.t_start) and self.t_start >= 0):
            raise ValueError(f"step needs a finite value and t_start >= 0, got {self.value!r}, {self.t_start!r}")

    def __call__(self, t):
        v = np.where(np.asarray(t, dtype=float) >= self.t_start - 1e-9, self.value, 0.0)
        return float(v) if np.ndim(v) == 0 else v

    def events(self):
        return [(self.t_start, f"{self.name} constant push {self.value:g} N from {self.t_start:g} s")]

    def describe(self) -> str:
        return f"{self.name} constant push {self.value:g} N from {self.t_start:g} s"


#: kind name -> Entry("module:class", help) (one line per kind; the scenario files' ``kind`` values).
DISTURBANCES: Registry[Entry] = Registry("disturbance", {
    "none": Entry(f"{__name__}:Zero", "no disturbance"),
    "pulse": Entry(f"{__name__}:TriangularPulse", "the paper's triangular pulse"),
    "gauss": Entry(f"{__name__}:HeldGaussian", "seeded Gaussian noise, each draw held"),
    "step": Entry(f"{__name__}:Step", "a constant push from t_start"),
})


@dataclass(frozen=True)
class DisturbanceSpec:
    """A disturbance as a scenario gives it: a kind and its keys (validated by the loader)."""

    kind: str = "none"
    values: tuple[tuple[str, float], ...] = ()

    @property
    def cls(self) -> type[Disturbance]:
        return DISTURBANCES.load(self.kind)

    @property
    def noise(self) -> bool:
        return self.cls.noise

    def build(self, name: str, seed: int, stream: int, span: float) -> Disturbance:
        """The disturbance ``name`` ("f_m" or "f_M") of one case; noise draws stream ``stream``
        of ``seed`` over ``span`` [s]."""
        kw = {k: default for k, (_, default) in self.cls.KEYS.items() if default is not None}
        kw.update(dict(self.values))
        return self.cls.from_keys(kw, name=name, seed=seed, stream=stream, span=span)
