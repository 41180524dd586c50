"""The controller protocol and registry: what every controller of the study is, and how it is named.

A controller has ``Ts`` [s], ``reset()`` and ``step(X, x_d) -> Decision`` (and ``step(X, x_d, d)``
when it uses the estimated input disturbances d, ``USES_DISTURBANCE``; the loop calls ``decide``). Its ``FIELDS`` name the
diagnostics its decisions carry (``CONTROLLER_FIELD`` first); the logs record them. Adding a
controller is one module with a ``Controller`` subclass plus one line in ``CONTROLLERS``: the
CLI's ``--controller`` choices, the logs and the metadata follow from these.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, ClassVar, Mapping, NamedTuple

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import ModelKind
from ..model.params import PARAMS, Params
from ..registry import Entry, Registry
from ..settings import SettingsError, apply, flat, keys
from .estimator import DEFAULT_ESTIMATOR
from .governor import GOVERNOR_LEAD
from .mpc import MPCSettings

__all__ = ["CONTROLLERS", "CONFIG_KEYS", "Controller", "ControllerConfig", "Decision", "controller_class",
           "check_step_inputs"]

#: name -> Entry("module:class", one line of help). Imported on first use.
CONTROLLERS: Registry[Entry] = Registry("controller", {
    "gsmpc": Entry("gsmpc.control.gsmpc:GSMPC", "the paper's seven scheduled MPCs (eq. 26)"),
    "single": Entry("gsmpc.control.gsmpc:SingleMPC", "one MPC at theta = 0, the same tuning"),
    "lqr": Entry("gsmpc.control.lqr:LQR", "a saturated LQR at theta = 0 behind the same governor"),
    "tracking": Entry("gsmpc.control.tracking:Tracking", "a near-time-optimal plan tracked by a TV-LQR, then GSMPC"),
    "nmpc": Entry("gsmpc.control.nmpc:NMPC", "a nonlinear MPC on eq. 14 (CasADi + IPOPT)"),
    "rti": Entry("gsmpc.control.rti:RTI", "the nmpc's problem by real-time iteration: one DAQP QP a step"),
    "policy": Entry("gsmpc.control.policy:Policy", "any callable u = f(X, x_d), named by --policy module:callable"),
    "swingup": Entry("gsmpc.control.swingup:SwingUp", "an energy pump (or a planned swing-up) from any state, caught by GSMPC"),
    "robust": Entry("gsmpc.control.robust:Robust", "tracking's planned moves for the plant estimated in the loop, left through a funnel to an adaptive swing-up/GSMPC"),
})


#: The keys of ``ControllerConfig`` itself (its ``mpc`` group and the kind's own ``settings`` aside).
CONFIG_KEYS = ("kind", "model", "governor", "hysteresis")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything that defines a controller of the study (all named, documented settings).

    kind         a name in CONTROLLERS ("gsmpc": the paper's seven MPCs and nearest-angle
                 switching; "single": one MPC at theta = 0, the paper's ref. [45]; "lqr", "nmpc",
                 "tracking": the baselines)
    model        ModelKind: "affine" (drift f(X_o) kept, our default), "paper" (A_i X + B_i U, the
                 paper's eqs. 27/30) or "delta" (A_i (X - X_o) + B_i U, drift dropped)
    mpc          MPCSettings of every linear MPC in the bank; its Ts and u_max are every linear
                 controller's period and force bound
    governor     reference-governor lead [m] (None: the controller sees the plain step)
    hysteresis   switching hysteresis [rad]; 0 is the paper's rule
    settings     the kind's own settings, an instance of its class's ``SETTINGS`` (LQRSettings,
                 NMPCSettings, TrackingSettings); None for a kind whose settings are ``mpc`` alone
                 (gsmpc, single). Left None, it is the class's defaults.

    As data (a scenario's ``[scenario.controller]`` table, ``--set controller.KEY=VALUE``, a sweep
    axis ``controller.KEY``): ``with_settings`` takes dotted keys, ``settings_keys`` lists them.
    """

    kind: str = "gsmpc"
    model: ModelKind | str = ModelKind.AFFINE
    mpc: MPCSettings = field(default_factory=MPCSettings)
    governor: float | None = GOVERNOR_LEAD
    hysteresis: float = 0.0
    settings: Any = None

    def __post_init__(self):
        CONTROLLERS.check(self.kind)
        try:
            object.__setattr__(self, "model", ModelKind(self.model))
        except ValueError:
            raise ValueError(f"unknown model kind {self.model!r}; valid: {[k.value for k in ModelKind]}") from None
        g = self.governor
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, float)) or not (math.isfinite(g) and g > 0)):
            raise ValueError(f"governor lead must be None or a finite number > 0 [m], got {g!r}")
        h = self.hysteresis
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not (math.isfinite(h) and h >= 0):
            raise ValueError(f"hysteresis must be a finite number >= 0 [rad], got {h!r}")
        own = controller_class(self.kind).SETTINGS
        if own is None:
            if self.settings is not None:
                raise ValueError(f"the {self.kind} controller has no settings beyond mpc; got {self.settings!r}")
        elif self.settings is None:
            object.__setattr__(self, "settings", own())
        elif not isinstance(self.settings, own):
            raise ValueError(f"the {self.kind} controller's settings must be a {own.__name__}, "
                             f"got {type(self.settings).__name__}")

    def settings_keys(self) -> list[str]:
        """The dotted keys this kind reads (what ``with_settings`` takes): the kind's own settings
        by their names, the config's keys, and the MPC settings it uses by their names where no
        own setting has the name, and as ``mpc.KEY``."""
        cls = controller_class(self.kind)
        own = keys(cls.SETTINGS) if cls.SETTINGS is not None else []
        used = [k for k in (cls.CONFIG_KEYS if cls.CONFIG_KEYS is not None else
                            (*CONFIG_KEYS[1:], *(f"mpc.{k}" for k in keys(MPCSettings))))]
        short = [k[4:] for k in used if k.startswith("mpc.") and k[4:] not in own]
        return ["kind", *own, *[k for k in used if not k.startswith("mpc.")], *short,
                *[k for k in used if k.startswith("mpc.")]]

    def with_settings(self, overrides: Mapping[str, Any], prefix: str = "controller.") -> "ControllerConfig":
        """This config with ``overrides`` (dotted key -> plain value) set; ``kind`` first (a new
        kind starts from that kind's own default settings). A key the kind does not read, or a
        bad value, raises SettingsError naming it (``prefix`` + key) and the valid keys."""
        overrides = dict(overrides)
        cfg = self
        if "kind" in overrides:
            kind = overrides.pop("kind")
            if kind not in CONTROLLERS:
                raise SettingsError(f"{prefix}kind must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
            if kind != self.kind:
                cfg = replace(self, kind=kind, settings=None)
        if not overrides:
            return cfg
        valid = cfg.settings_keys()
        own_keys = set(keys(type(cfg.settings))) if cfg.settings is not None else set()
        groups: dict[str, dict[str, Any]] = {"own": {}, "config": {}, "mpc": {}, "mpc.": {}}
        for key, value in overrides.items():
            if key not in valid:
                shown = [k for k in valid if not k.startswith("mpc.") or k[4:] in own_keys]
                raise SettingsError(f"{prefix}{key} is not a setting of the {cfg.kind} controller; valid keys: "
                                    f"{', '.join(shown)}" + (" (an MPC key also as mpc.KEY)" if len(shown) < len(valid) else ""))
            if key in own_keys:
                groups["own"][key] = value
            elif key in CONFIG_KEYS:
                groups["config"][key] = value
            elif key.startswith("mpc."):
                groups["mpc."][key[4:]] = value
            else:
                groups["mpc"][key] = value  # the short name of an MPC setting
        mpc = apply(apply(cfg.mpc, groups["mpc"], prefix), groups["mpc."], f"{prefix}mpc.")
        cfg = replace(cfg, mpc=mpc) if mpc is not cfg.mpc else cfg
        if groups["own"]:
            cfg = replace(cfg, settings=apply(cfg.settings, groups["own"], prefix))
        return apply(cfg, groups["config"], prefix)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.value
        d["mpc"]["terminal"] = self.mpc.terminal.value
        if self.settings is None:
            del d["settings"]  # the paper's controllers: the same record as before their settings
        else:
            d["settings"] = flat(self.settings)
        return d


class Decision(NamedTuple):
    """One controller step: the input, its named diagnostics (keys: the controller's FIELDS,
    CONTROLLER_FIELD first), and a discrete event for the logs (a switch), if any."""

    u: float  # [N]
    diagnostics: dict[str, Any]
    event: str | None = None


_REAL = (int, float, np.integer, np.floating)
_SHAPE4, _SHAPE2, _F8 = (4,), (2,), np.dtype(np.float64)


def _not_finite_vector(v, n: int) -> str | None:
    """Why ``v`` is not a finite vector of ``n`` numbers (None: it is)."""
    if isinstance(v, (str, bytes)):
        return f"must be {n} finite numbers, got {v!r}"
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return f"must be {n} finite numbers, got {v!r}"
    if a.shape != (n,):
        return f"must be {n} finite numbers (shape ({n},)), got shape {a.shape}"
    if not math.isfinite(a.dot(a)) and not np.isfinite(a).all():  # the dot product: one fast test
        return f"must be finite, got {a.tolist()}"
    return None


def check_step_inputs(X, x_d, d=None) -> None:
    """Refuse what no controller can act on, naming the argument: X not four finite numbers
    [x, x_dot, theta, theta_dot], x_d not a finite number [m], d (when given) not two finite
    numbers [N]. Every controller's ``step`` runs it first (``Controller.__init_subclass__``)."""
    if isinstance(x_d, bool) or not isinstance(x_d, _REAL) or not math.isfinite(x_d):
        raise ValueError(f"x_d (the target) must be a finite number [m], got {x_d!r}")
    # The loop's own case first (an array of four floats), at some 1 us of the controller's step
    if not (type(X) is np.ndarray and X.shape == _SHAPE4 and X.dtype == _F8 and math.isfinite(X.dot(X))):
        why = _not_finite_vector(X, 4)
        if why:
            raise ValueError(f"X (the state [x, x_dot, theta, theta_dot]) {why}")
    if d is not None and not (type(d) is np.ndarray and d.shape == _SHAPE2 and d.dtype == _F8
                              and math.isfinite(d.dot(d))):
        why = _not_finite_vector(d, 2)
        if why:
            raise ValueError(f"d (the input disturbances [d_cart, d_pole] [N]) {why}")


def _checked(step):
    """``step`` behind ``check_step_inputs``."""

    @functools.wraps(step)
    def checked_step(self, X, x_d, *d):
        check_step_inputs(X, x_d, d[0] if d else None)
        return step(self, X, x_d, *d)

    return checked_step


def controller_class(kind: str) -> type["Controller"]:
    """The class registered as ``kind``."""
    return CONTROLLERS.load(kind)


class Controller:
    """Base class of the study's controllers, and the registry's front door:
    ``Controller(config)`` builds the controller registered as ``config.kind``.

    Subclasses set ``FIELDS`` (their diagnostics, CONTROLLER_FIELD first), ``Ts`` [s], and
    implement ``reset()`` and ``step(X, x_d)``. ``info()`` returns what the logs' metadata should
    say of the controller beyond its settings (e.g. its operating angles). Every subclass's
    ``step`` checks its arguments first (``check_step_inputs``: a ValueError naming X, x_d or d),
    so a script that drives a controller directly meets the loop's checks.
    """

    FIELDS: ClassVar[tuple[Field, ...]] = (CONTROLLER_FIELD,)
    #: True when ``step`` takes a third argument d = [d_cart, d_pole] [N], the estimated constant
    #: input disturbances (gsmpc.control.estimator), and uses it to be offset-free.
    USES_DISTURBANCE: ClassVar[bool] = False
    #: The estimator that runs with this controller unless one is asked for (a name in
    #: ``gsmpc.control.estimator.ESTIMATORS``): the one shown to work best with it
    #: (docs/estimation.md).
    ESTIMATOR: ClassVar[str] = DEFAULT_ESTIMATOR
    #: The class of the kind's own settings (``ControllerConfig.settings``); None: the kind's
    #: settings are ``ControllerConfig.mpc`` alone.
    SETTINGS: ClassVar[type | None] = None
    #: The keys of the config this kind reads (of CONFIG_KEYS and ``mpc.KEY``); None: all of them.
    CONFIG_KEYS: ClassVar[tuple[str, ...] | None] = None
    Ts: float
    config: ControllerConfig

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "step" in cls.__dict__:
            cls.step = _checked(cls.__dict__["step"])

    def __new__(cls, config: ControllerConfig | None = None, p: Params = PARAMS, **kwargs):
        if cls is Controller:
            cls = controller_class((config or ControllerConfig()).kind)
        return super().__new__(cls)  # the keywords (settings=, a kind's own) are __init__'s

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS, settings: Any = None):
        """``settings``, given apart from the config (a kind's SETTINGS instance), becomes the
        config's, as the logs record it."""
        self.config = config or ControllerConfig(kind=self.kind_name())
        if settings is not None:
            self.config = replace(self.config, settings=settings)
        self.params = p

    @classmethod
    def kind_name(cls) -> str:
        kind = CONTROLLERS.name_of(cls.__name__)
        if kind is not None:
            return kind
        raise LookupError(f"{cls.__name__} is not in CONTROLLERS")

    def reset(self) -> None:
        """Forget everything of the previous run."""
        raise NotImplementedError

    def step(self, X, x_d: float) -> Decision:
        """The input for measured state X = [x, x_dot, theta, theta_dot] and target x_d [m]."""
        raise NotImplementedError

    def decide(self, X, x_d: float, d=None) -> "Decision":
        """``step(X, x_d)``, handing the estimated disturbances d to a controller that uses them
        (USES_DISTURBANCE); d None: no estimate (the exact state of today's loop). The arguments
        are checked as ``step`` checks them, d included when the controller does not use it."""
        if d is not None and not self.USES_DISTURBANCE:
            check_step_inputs(X, x_d, d)
        if d is None or not self.USES_DISTURBANCE:
            return self.step(X, x_d)
        return self.step(X, x_d, d)

    def info(self) -> dict[str, Any]:
        return {}
