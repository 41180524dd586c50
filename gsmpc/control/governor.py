"""The reference governor: the controller is shown a target at most a lead away from the cart."""

from __future__ import annotations

__all__ = ["GOVERNOR_LEAD", "governed_target"]

#: Reference governor [m]: the MPC is shown a target at most this far from the cart; the step x_d
#: itself is kept. Linear MPCs on a 20-40 m step either drop the pole (the predicted u saturates
#: for the whole horizon and the linear model is far off) or, detuned, crawl; with a 3 m lead
#: the cart runs at the speed the pole tolerates. Evidence: docs/tuning.md. None = plain step.
GOVERNOR_LEAD: float | None = 3.0  # [m]


def governed_target(x: float, x_d: float, lead: float | None) -> float:
    """The target the controller sees: x_d, moved to within ``lead`` [m] of the cart position x."""
    if lead is None:
        return float(x_d)
    return float(x + max(-lead, min(lead, x_d - x)))
