"""Any policy as a controller of the study: ``--controller policy --policy module:callable``.

The callable maps what a controller sees to the input: ``policy(X, x_d) -> u``, X = [x, x_dot,
theta, theta_dot] (a float64 array of four: the exact state, or the estimator's estimate when
the scenario's sensor is not exact) and x_d the target [m]; u a finite number [N] (or an array
of one), saturated at |u| <= u_max. A callable with a ``reset()`` attribute has it called at the
start of every case. It runs where every controller runs: the study, its logs and its verdict.

``PolicySettings.policy`` names it (``ControllerConfig(kind="policy").with_settings({"policy":
"module:callable"})``, ``--set controller.policy=...`` or ``--policy``; its default is
``lqr_policy``, so that the kind alone builds, as every kind of the registry does);
``load_policy`` imports it and ``check_policy`` also calls it once on the upright state (the CLI
does, before any work).
``lqr_policy`` is an example: the study's LQR (``gsmpc.control.lqr``) as a plain function.
"""

from __future__ import annotations

import functools
import importlib
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .governor import GOVERNOR_LEAD, governed_target

__all__ = ["Policy", "PolicySettings", "DEFAULT_POLICY", "PolicyError", "load_policy", "check_policy", "lqr_policy", "POLICY_FIELDS"]

POLICY_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("u_policy", "N", "number", "the policy's output before saturation"),
    Field("solve_time", "s", "number", "wall time of the policy's call", wall_clock=True),
)


#: The policy controller's callable unless one is named: the example below, the LQR as a function.
DEFAULT_POLICY = "gsmpc.control.policy:lqr_policy"


@dataclass(frozen=True)
class PolicySettings:
    """The policy controller's own setting (its period and force bound are the MPC's Ts, u_max).

    policy   the callable "module:callable" that maps (X, x_d) to u [N]
    """

    policy: str = DEFAULT_POLICY

    def __post_init__(self) -> None:
        if not isinstance(self.policy, str) or self.policy.count(":") != 1 or not all(self.policy.split(":")):
            raise ValueError(f"PolicySettings.policy must be 'module:callable', got {self.policy!r}")


class PolicyError(ValueError):
    """A policy that cannot be loaded or returned no finite force; the message names it."""


def load_policy(path: str) -> Callable:
    """The callable named ``module:callable`` (an attribute path after the colon may be dotted)."""
    if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
        raise PolicyError(f"--policy {path!r}: expected module:callable, e.g. gsmpc.control.policy:lqr_policy")
    module, attr = path.split(":")
    try:
        obj = importlib.import_module(module)
    except ImportError as e:
        raise PolicyError(f"--policy {path}: cannot import module {module!r} ({e})") from None
    except Exception as e:  # the module's own code failed
        raise PolicyError(f"--policy {path}: importing module {module!r} raised {type(e).__name__}: {e}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PolicyError(f"--policy {path}: module {module!r} has no attribute {attr!r}") from None
    if not callable(obj):
        raise PolicyError(f"--policy {path}: {attr!r} is not callable (a {type(obj).__name__})")
    return obj


def _force(path: str, value, X, x_d) -> float:
    try:
        a = np.asarray(value, dtype=float)
        u = float(a.reshape(())) if a.size == 1 else math.nan
    except (TypeError, ValueError):
        u = math.nan
    if not math.isfinite(u):
        raise PolicyError(f"policy {path} returned {value!r} at X = {np.asarray(X).tolist()}, x_d = {x_d:g}: "
                          "not a finite force [N]")
    return u


def check_policy(path: str) -> Callable:
    """``load_policy``, then one call on the upright state at rest (X = 0, x_d = 0) that must
    return a finite force; a PolicyError names what is wrong."""
    fn = load_policy(path)
    X = np.zeros(4)
    try:
        value = fn(X, 0.0)
    except Exception as e:
        raise PolicyError(f"policy {path} raised {type(e).__name__} on the upright state X = 0, x_d = 0: {e}") from None
    _force(path, value, X, 0.0)
    return fn


class Policy(Controller):
    """u = sat(policy(X, x_d)), the policy named by ``config.settings.policy``. One law: ``controller``
    is always 0. The period Ts and the bound u_max are the config's MPC settings."""

    FIELDS = POLICY_FIELDS
    SETTINGS = PolicySettings
    CONFIG_KEYS = ("mpc.Ts", "mpc.u_max")

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS):
        super().__init__(config, p)
        self.path = self.config.settings.policy
        self.fn = load_policy(self.path)
        self.Ts = self.config.mpc.Ts
        self.u_max = self.config.mpc.u_max

    def reset(self) -> None:
        reset = getattr(self.fn, "reset", None)
        if callable(reset):
            reset()

    def step(self, X, x_d: float) -> Decision:
        t0 = time.perf_counter()
        u_raw = _force(self.path, self.fn(X, x_d), X, x_d)
        u = max(-self.u_max, min(self.u_max, u_raw))
        return Decision(u, {"controller": 0, "u_policy": u_raw, "solve_time": time.perf_counter() - t0})

    def info(self) -> dict:
        return {"policy": self.path}


@functools.cache
def _lqr_gain() -> tuple[float, ...]:
    from .lqr import LQR

    return tuple(LQR(ControllerConfig(kind="lqr")).K.tolist())


def lqr_policy(X, x_d: float) -> float:
    """The study's LQR (``--controller lqr``) as a plain function: its gain K at theta = 0 and
    the same reference governor, u = -K (X - [x_t, 0, 0, 0]) saturated at 100 N."""
    k = _lqr_gain()
    x_t = governed_target(X[0], x_d, GOVERNOR_LEAD)
    u = -(k[0] * (X[0] - x_t) + k[1] * X[1] + k[2] * X[2] + k[3] * X[3])
    return max(-PARAMS.u_max, min(PARAMS.u_max, u))
