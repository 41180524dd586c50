"""The study: disturbances, scenarios (as TOML data), metrics and criteria, the closed loop and
the runner."""

from .disturbances import DISTURBANCES, Disturbance, DisturbanceSpec, HeldGaussian, Step, TriangularPulse, Zero
from .loop import CaseResult, StopToken, Trace, closed_loop, run_case
from .metrics import CRITERIA, Criteria, case_metrics, check_case, settle_deadline
from .scenarios import (CASES, SCENARIOS, Scenario, ScenarioFileError, UnknownScenario, get_scenario, load_scenarios,
                        shipped_scenarios)

__all__ = ["DISTURBANCES", "Disturbance", "DisturbanceSpec", "HeldGaussian", "Step", "TriangularPulse", "Zero",
           "CaseResult", "StopToken", "Trace", "closed_loop", "run_case", "CRITERIA", "Criteria", "case_metrics",
           "check_case", "settle_deadline", "CASES", "SCENARIOS", "Scenario", "ScenarioFileError", "UnknownScenario",
           "get_scenario", "load_scenarios", "shipped_scenarios"]
