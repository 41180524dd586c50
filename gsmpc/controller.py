"""The controller of the study: reference governor + gain schedule over a bank of linear MPCs."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import numpy as np

from .linearize import OPERATING_ANGLES, ModelKind
from .mpc import MPCResult, MPCSettings
from .params import PARAMS, Params
from .schedule import GainSchedule, build_gsmpc, build_single

__all__ = ["CONTROLLERS", "GOVERNOR_LEAD", "ControllerConfig", "Decision", "Controller", "governed_target"]

CONTROLLERS = ("gsmpc", "single")

#: Reference governor [m]: the MPC is shown a target at most this far from the cart; the step x_d
#: itself is kept. Linear MPCs on a 20-40 m step either drop the pole (the predicted u saturates
#: for the whole horizon and the linear model is far off) or, detuned, crawl; with a 3 m lead
#: the cart runs at the speed the pole tolerates. Evidence: docs/tuning.md. None = plain step.
GOVERNOR_LEAD: float | None = 3.0  # [m]


def governed_target(x: float, x_d: float, lead: float | None) -> float:
    """The target the MPC sees: x_d, moved to within ``lead`` [m] of the cart position x."""
    if lead is None:
        return float(x_d)
    return float(x + max(-lead, min(lead, x_d - x)))


@dataclass(frozen=True)
class ControllerConfig:
    """Everything that defines a controller of the study (all named, documented settings).

    kind         "gsmpc" (the paper: seven MPCs at SPEC's angles, nearest-angle switching) or
                 "single" (one MPC at theta = 0, the paper's reference [45]), same tuning
    model        ModelKind: "affine" (drift f(X_o) kept, our default), "paper" (A_i X + B_i U, the
                 paper's eqs. 27/30) or "delta" (A_i (X - X_o) + B_i U, drift dropped)
    mpc          MPCSettings of every MPC in the bank
    governor     reference-governor lead [m] (None: the MPC sees the plain step)
    hysteresis   switching hysteresis [rad]; 0 is the paper's rule
    """

    kind: str = "gsmpc"
    model: ModelKind | str = ModelKind.AFFINE
    mpc: MPCSettings = field(default_factory=MPCSettings)
    governor: float | None = GOVERNOR_LEAD
    hysteresis: float = 0.0

    def __post_init__(self):
        if self.kind not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.kind!r}; valid controllers: {', '.join(CONTROLLERS)}")
        try:
            object.__setattr__(self, "model", ModelKind(self.model))
        except ValueError:
            raise ValueError(f"unknown model kind {self.model!r}; valid: {[k.value for k in ModelKind]}") from None
        if self.governor is not None and not (np.isfinite(self.governor) and self.governor > 0):
            raise ValueError(f"governor lead must be None or > 0 [m], got {self.governor!r}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.value
        d["mpc"]["terminal"] = self.mpc.terminal.value
        return d


class Decision(NamedTuple):
    """One controller step: the input and why."""

    u: float  # [N]
    index: int  # active MPC
    theta_i: float  # its operating angle [rad]
    x_target: float  # what the MPC was shown [m]
    result: MPCResult


class Controller:
    """measure -> govern -> schedule -> solve; remembers the last applied u (for the Δu cost)."""

    def __init__(self, config: ControllerConfig = ControllerConfig(), p: Params = PARAMS):
        self.config = config
        if config.kind == "gsmpc":
            self.schedule: GainSchedule = build_gsmpc(config.mpc, config.model, OPERATING_ANGLES, p,
                                                      config.hysteresis)
        else:
            self.schedule = build_single(config.mpc, config.model, p)
        self.Ts = config.mpc.Ts
        self.u_prev = 0.0
        self._points = self.schedule.points.tolist()

    def reset(self) -> None:
        self.schedule.reset()
        self.u_prev = 0.0

    def step(self, X, x_d: float) -> Decision:
        x_target = governed_target(X[0], x_d, self.config.governor)
        i, res = self.schedule.step(X, x_target, self.u_prev)
        self.u_prev = res.u
        return Decision(res.u, i, self._points[i], x_target, res)
