"""A Gymnasium environment of the study's plant: ``gsmpc/CartPole-v0`` (``pip install "gsmpc[gym]"``).

The same MuJoCo plant, disturbances and sensor as a case of the study, stepped exactly as
``gsmpc.study.loop.closed_loop`` steps them, so that a policy trained or tested here meets the
study's cases, and the study's controllers can be driven through the environment::

    import gymnasium as gym
    env = gym.make("gsmpc.gym_env:gsmpc/CartPole-v0", scenario="pulse_xd20", case="D")
    obs, info = env.reset(seed=0)                 # obs = [x, x_dot, theta, theta_dot, x_d]
    obs, reward, terminated, truncated, info = env.step([10.0])  # a force [N] held over Ts

Gymnasium 1.x finds environments only in its registry: ``import gsmpc.gym_env`` registers
``gsmpc/CartPole-v0``, and so does the id's module prefix above (``"gsmpc.gym_env:..."``).

**Action**: a force u [N] on the cart, ``Box(-100, 100, (1,), float64)``, held over the control
period Ts = 0.02 s (20 physics steps of 1 ms) while the scenario's disturbances f_m (pole) and
f_M (cart) act at every physics step.

**Observation**: ``Box(-inf, inf, (n + 1,), float64)``: the scenario's sensor reading, then the
target x_d [m]. The reading is what ``gsmpc.plant.sensors.Sensor`` gives, with the scenario's
noise, quantization and delay: for the exact sensor (the paper's scenarios) the true state
[x, x_dot, theta, theta_dot] [m, m/s, rad, rad/s], so ``obs`` has 5 elements; for the
encoders (``*_encoders`` scenarios) [x, theta], 3 elements. theta is not wrapped: a swing-up
that turns the pole over once reads 2 pi. The true state is in ``info["state"]``.

**Reward** (dm_control's cartpole form, in [0, 1] per step): upright (cos theta + 1) / 2 times
centred (1 + g(x - x_d, 2 m)) / 2 times small control (4 + q(u / 100 N)) / 5 times small
angular velocity (1 + g(theta_dot, 5 rad/s)) / 2, with g the Gaussian tolerance that is 1 at 0
and 0.1 at the margin and q = max(0, 1 - v^2). The cart is centred on the target, not on 0.

**Episodes**: ``task="balance"`` (the default) terminates when |theta| reaches 90 deg (the
study's fall criterion, evaluated on the state after each step); ``task="swingup"`` never
terminates on the angle and starts hanging (theta = pi) unless ``initial`` says otherwise. Both
terminate when the plant diverges (a state beyond ``DIVERGED_STATE``) and truncate at the
scenario's duration (or ``duration``), ``round(duration / Ts)`` steps as in a case of the study.

**reset(seed, options)**: ``options`` may set ``scenario`` (a name or a Scenario), ``case`` (default: the scenario's first),
``initial`` (the state [x, x_dot, theta, theta_dot] at t = 0: any angle, hanging included),
``x_d``, ``task`` and ``duration``; they last until changed. ``seed`` is the case's noise seed
(the disturbances' and the sensor's, as ``run_case(seed=...)``); without one the first episode
uses the scenario's seed and each later one a seed drawn from the environment's generator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - the extra is missing
    raise ImportError("gsmpc.gym_env needs Gymnasium: pip install 'gsmpc[gym]'") from e

from .plant import constant_runs, make_plant
from .plant.sensors import Sensor
from .study.loop import DIVERGED_STATE, control_steps, hold_steps
from .study.metrics import CRITERIA
from .study.scenarios import DEFAULT_TS, Scenario, all_shipped, get_scenario

__all__ = ["CartPoleEnv", "ENV_ID", "TASKS", "U_MAX", "register_envs", "reward"]

ENV_ID = "gsmpc/CartPole-v0"
TASKS = ("balance", "swingup")
#: The action's bound [N]: the paper's |u| <= 100 N.
U_MAX = 100.0
#: The reward's margins: the cart's distance to the target [m], the pole's rate [rad/s].
CENTRED_MARGIN = 2.0
VELOCITY_MARGIN = 5.0
_GAUSS = math.sqrt(-2.0 * math.log(0.1))  # dm_control's Gaussian tolerance: 0.1 at the margin


def _tolerance(v: float, margin: float) -> float:
    return math.exp(-0.5 * (v / margin * _GAUSS) ** 2)


def reward(X, x_d: float, u: float) -> float:
    """dm_control's smooth cartpole reward at state X after input u (module docstring)."""
    upright = (math.cos(X[2]) + 1.0) / 2.0
    centred = (1.0 + _tolerance(X[0] - x_d, CENTRED_MARGIN)) / 2.0
    small_control = (4.0 + max(0.0, 1.0 - (u / U_MAX) ** 2)) / 5.0
    small_velocity = (1.0 + _tolerance(X[3], VELOCITY_MARGIN)) / 2.0
    return upright * centred * small_control * small_velocity


def _scenario(s) -> Scenario:
    if isinstance(s, Scenario):
        return s
    return get_scenario(str(s), all_shipped())


def _initial(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (4,) or not np.isfinite(a).all():
        raise ValueError(f"initial must be four finite numbers [x, x_dot, theta, theta_dot], got {v!r}")
    return a


class CartPoleEnv(gym.Env):
    """The study's cart-pole as a Gymnasium environment (the module docstring says it all)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / DEFAULT_TS)}

    def __init__(self, scenario: str | Scenario = "pulse_xd20", case: str | None = None, task: str = "balance",
                 initial=None, x_d: float | None = None, duration: float | None = None, plant: str = "mujoco",
                 render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.Ts = DEFAULT_TS
        self._plant_name = plant
        self._plant = None
        self._renderer = None
        self._settings: dict[str, Any] = {}
        self._configure(dict(scenario=scenario, case=case, task=task, initial=initial, x_d=x_d, duration=duration))
        n = len(self.scenario.sensor.measure)
        self.action_space = spaces.Box(-U_MAX, U_MAX, (1,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (n + 1,), np.float64)
        self._seeded = False
        self._k = -1

    # -- settings ---------------------------------------------------------------------------

    def _configure(self, opts: dict) -> None:
        s = dict(self._settings)
        if "scenario" in opts:
            s["scenario"] = _scenario(opts["scenario"])
            if "case" not in opts and s.get("case") not in s["scenario"].cases:
                s["case"] = s["scenario"].cases[0]
            if "initial" not in opts:
                s["initial"] = None
        for key in ("case", "task", "initial", "x_d", "duration"):
            if key in opts:
                s[key] = opts[key]
        sc: Scenario = s["scenario"]
        if s["case"] is None:  # the scenario's first case
            s["case"] = sc.cases[0]
        if s["case"] not in sc.cases:
            raise ValueError(f"case {s['case']!r} is not one of scenario {sc.name!r}'s cases ({', '.join(sc.cases)})")
        if s["task"] not in TASKS:
            raise ValueError(f"task must be one of {', '.join(TASKS)}, got {s['task']!r}")
        if s["initial"] is not None:
            s["initial"] = _initial(s["initial"])
        if s["x_d"] is not None and not (isinstance(s["x_d"], (int, float)) and math.isfinite(s["x_d"])):
            raise ValueError(f"x_d must be a finite number [m], got {s['x_d']!r}")
        duration = sc.duration if s["duration"] is None else float(s["duration"])
        n_steps = control_steps(duration, self.Ts)
        sc.sensor.delay_steps(self.Ts)  # a delay of whole control periods
        if self._settings and len(sc.sensor.measure) != len(self.scenario.sensor.measure):
            raise ValueError(f"scenario {sc.name!r} measures {list(sc.sensor.measure)}, not "
                             f"{list(self.scenario.sensor.measure)}: its observation has another shape (make a new env)")
        self._settings = s
        self.n_steps = n_steps

    @property
    def scenario(self) -> Scenario:
        return self._settings["scenario"]

    @property
    def case(self) -> str:
        return self._settings["case"]

    @property
    def task(self) -> str:
        return self._settings["task"]

    @property
    def x_d(self) -> float:
        v = self._settings["x_d"]
        return float(self.scenario.x_d if v is None else v)

    @property
    def initial(self) -> np.ndarray:
        v = self._settings["initial"]
        if v is not None:
            return v.copy()
        X0 = np.array(self.scenario.initial, dtype=float)
        if self.task == "swingup":
            X0[2] = math.pi
        return X0

    # -- the API ------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            unknown = set(options) - {"scenario", "case", "task", "initial", "x_d", "duration"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: scenario, case, task, "
                                 "initial, x_d, duration")
            self._configure(dict(options))
        sc = self.scenario
        if seed is not None:
            case_seed = int(seed)
        elif not self._seeded:
            case_seed = sc.seed
        else:
            case_seed = int(self.np_random.integers(0, 2**63 - 1))
        self._seeded = True
        self.case_seed = case_seed
        if self._plant is None or self._plant.params != sc.plant_params:
            self._plant = make_plant(self._plant_name, sc.plant_params)
            self._close_renderer()
        plant = self._plant
        n_hold = hold_steps(self.Ts, plant.dt)
        duration = self.n_steps * self.Ts
        f_m, f_M = sc.disturbances(self.case, case_seed, duration)
        # As closed_loop: the disturbances at every physics step, grouped per control period
        t_phys = np.arange(self.n_steps * n_hold) * plant.dt
        self._fm, self._fM = f_m(t_phys), f_M(t_phys)
        self._runs = constant_runs(self._fm, self._fM, n_hold)
        self._n_hold = n_hold
        self._sensor = Sensor(sc.sensor, self.Ts, case_seed)
        self._x_d = self.x_d
        plant.reset(self.initial)
        self._sensor.reset()
        self._k = 0
        self._u = 0.0
        X = plant.state
        return self._observe(X), self._info(X)

    def step(self, action):
        if self._k < 0:
            raise RuntimeError("call reset() before step()")
        if self._k >= self.n_steps:
            raise RuntimeError("the episode is over (truncated at the scenario's duration): call reset()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (1,) or not math.isfinite(a[0]):
            raise ValueError(f"the action must be one finite force [N], got {action!r}")
        u = min(U_MAX, max(-U_MAX, float(a[0])))
        self._plant.hold(u, self._runs[self._k])  # u held over Ts; f_m, f_M at every physics step
        self._u = u
        self._k += 1
        X = self._plant.state
        diverged = not X.dot(X) < DIVERGED_STATE ** 2
        if diverged:
            X = np.nan_to_num(X, nan=0.0, posinf=DIVERGED_STATE, neginf=-DIVERGED_STATE)
        fell = self.task == "balance" and abs(X[2]) >= CRITERIA.fall_angle
        terminated = bool(diverged or fell)
        truncated = bool(not terminated and self._k >= self.n_steps)
        r = 0.0 if diverged else reward(X, self._x_d, u)
        info = self._info(X)
        info.update(fell=fell, diverged=diverged)
        return self._observe(X), r, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self._plant is None:
            return None
        if self._renderer is None:
            from .logs.video import FrameRenderer

            self._renderer = FrameRenderer(self.scenario.plant_params.l)
        X = self._plant.state
        return self._renderer.render(float(X[0]), float(X[2]), f"t = {self._k * self.Ts:.2f} s")

    def close(self):
        self._close_renderer()
        super().close()

    # -- helpers ----------------------------------------------------------------------------

    def _observe(self, X) -> np.ndarray:
        y = self._sensor.read(X)
        return np.append(np.asarray(y, dtype=np.float64), self._x_d)

    def _info(self, X) -> dict:
        k = self._k
        i = min(k, self.n_steps - 1) * self._n_hold
        return {"t": k * self.Ts, "state": np.array(X, dtype=float), "u": self._u, "x_d": self._x_d,
                "f_m": float(self._fm[i]), "f_M": float(self._fM[i]), "seed": self.case_seed}

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def register_envs() -> None:
    """Register ``gsmpc/CartPole-v0`` with Gymnasium (once)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="gsmpc.gym_env:CartPoleEnv")


register_envs()
