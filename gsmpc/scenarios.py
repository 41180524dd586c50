"""The paper's scenarios (section 4) as frozen, named configurations: six families x cases A-D."""

from __future__ import annotations

from dataclasses import dataclass

from .disturbances import (
    DEFAULT_SEED,
    GAUSS_HOLD,
    GAUSS_SIGMA_CART,
    GAUSS_SIGMA_M,
    PULSE_F_CART,
    PULSE_F_M,
    Disturbance,
    HeldGaussian,
    Zero,
)

__all__ = ["CASES", "Scenario", "SCENARIOS", "get_scenario", "DEFAULT_DURATION", "UnknownScenario"]

#: Simulated time per case [s]. The paper's figures are not labelled with a length; 30 s covers
#: both pulses (8-9 s, 15-16 s), 5 s of recovery after each and the settling of x_d = 40 by 15 s,
#: and meets the study's >= 30 s criterion.
DEFAULT_DURATION = 30.0  # [s]

#: Case letter -> (f_m on, f_M on), paper section 4: A nominal, B f_m, C f_M, D both.
CASES: dict[str, tuple[bool, bool]] = {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}


class UnknownScenario(KeyError):
    def __str__(self) -> str:
        return self.args[0]


@dataclass(frozen=True)
class Scenario:
    """One paper figure: a step X0 = 0 -> x_d with the cases A-D of one disturbance family."""

    name: str
    family: str  # "pulse" or "gauss"
    x_d: float  # [m]
    figure: str  # the paper's figure
    duration: float = DEFAULT_DURATION  # [s]
    sigma_m: float = GAUSS_SIGMA_M  # [N]
    sigma_M: float = GAUSS_SIGMA_CART  # [N]
    hold: float = GAUSS_HOLD  # [s]
    seed: int = DEFAULT_SEED

    @property
    def description(self) -> str:
        if self.family == "pulse":
            what = "triangular pulses f_m 2 N at 8-9 s, f_M 3 N at 15-16 s"
        else:
            what = (f"Gaussian white noise sigma_m {self.sigma_m:g} N, sigma_M {self.sigma_M:g} N, "
                    f"held {self.hold * 1e3:g} ms, seed {self.seed}")
        return f"x_d = {self.x_d:g} m, {what}; cases A-D ({self.figure})"

    def disturbances(self, case: str, seed: int | None = None, duration: float | None = None
                     ) -> tuple[Disturbance, Disturbance]:
        """(f_m, f_M) of a case; ``seed`` overrides the scenario's noise seed."""
        if case not in CASES:
            raise ValueError(f"unknown case {case!r}; valid cases: {', '.join(CASES)}")
        on_m, on_M = CASES[case]
        if self.family == "pulse":
            return (PULSE_F_M if on_m else Zero()), (PULSE_F_CART if on_M else Zero())
        seed = self.seed if seed is None else seed
        span = (duration or self.duration) + 1.0
        f_m = HeldGaussian(self.sigma_m, self.hold, seed, span, "f_m", stream=0) if on_m else Zero()
        f_M = HeldGaussian(self.sigma_M, self.hold, seed, span, "f_M", stream=1) if on_M else Zero()
        return f_m, f_M


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("pulse_xd1", "pulse", 1.0, "Fig. 9"),
        Scenario("pulse_xd20", "pulse", 20.0, "Fig. 10"),
        Scenario("pulse_xd40", "pulse", 40.0, "Fig. 11"),
        Scenario("gauss_xd1", "gauss", 1.0, "Fig. 14"),
        Scenario("gauss_xd20", "gauss", 20.0, "Fig. 15"),
        Scenario("gauss_xd40", "gauss", 40.0, "Fig. 16"),
    )
}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise UnknownScenario(
            f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)} (or 'all')"
        ) from None
