"""The Gymnasium environment (gsmpc.gym_env) with the real gymnasium package: the checker, seeds,
and the GSMPC driven through the environment against the study's own closed loop."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the Gymnasium environment needs gymnasium: pip install '.[gym]'")

from gsmpc.control.base import Controller  # noqa: E402
from gsmpc.gym_env import ENV_ID, CartPoleEnv, reward  # noqa: E402
from gsmpc.plant import make_plant  # noqa: E402
from gsmpc.study.loop import run_case  # noqa: E402
from gsmpc.study.scenarios import all_shipped, get_scenario  # noqa: E402


def drive(env, controller, seed=0, options=None):
    """One episode with ``controller`` deciding on the observation: the true states before each
    step (as the loop's rows) and the inputs."""
    controller.reset()
    obs, info = env.reset(seed=seed, options=options)
    states, inputs = [], []
    while True:
        states.append(info["state"])
        u = controller.step(obs[:4], float(obs[4])).u
        inputs.append(u)
        obs, r, terminated, truncated, info = env.step(np.array([u]))
        if terminated or truncated:
            return np.array(states), np.array(inputs), terminated, truncated


@pytest.mark.parametrize("scenario, case, seed, duration", [("pulse_xd20", "D", None, None),
                                                            ("gauss_xd20", "D", 7, 4.0)])
def test_the_gsmpc_through_the_env_is_the_studys_case(scenario, case, seed, duration):
    """The acceptance test: same plant, disturbances, sensor and hold as run_case, to 1e-9."""
    sc = get_scenario(scenario)
    options = {"scenario": scenario, "case": case, "duration": duration}
    env = CartPoleEnv()
    states, inputs, terminated, truncated = drive(env, Controller(), sc.seed if seed is None else seed, options)
    assert truncated and not terminated
    res = run_case(sc, case, make_plant("mujoco", sc.plant_params), Controller(), duration=duration, seed=seed)
    assert res.passed or duration is not None
    assert len(states) == len(res.trace["t"])
    for i, name in enumerate(("x", "x_dot", "theta", "theta_dot")):
        assert np.max(np.abs(states[:, i] - res.trace[name])) <= 1e-9, name
    assert np.max(np.abs(inputs - res.trace["u"])) <= 1e-9


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    for kwargs in ({"scenario": "gauss_xd1", "case": "D"}, {"scenario": "gauss_xd1_encoders", "case": "B"},
                   {"task": "swingup"}):
        env = CartPoleEnv(**kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # its advice on normalized and infinite Box bounds
            check_env(env, skip_render_check=True)


def test_the_same_seed_gives_the_same_episode():
    env = CartPoleEnv("gauss_xd1_encoders", "D")
    rng = np.random.default_rng(1)
    actions = rng.uniform(-20, 20, (60, 1))

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            out.append(np.append(obs, [r, info["f_m"], info["f_M"]]))
            if term or trunc:
                break
        return out

    a, b, c = episode(3), episode(3), episode(4)
    assert len(a) == len(b) and all(np.array_equal(p, q) for p, q in zip(a, b))
    assert not all(np.array_equal(p, q) for p, q in zip(a, c))  # the seed is the case's noise seed


def test_observation_layout_and_target():
    env = CartPoleEnv("pulse_xd20", "A")
    obs, info = env.reset(seed=0)
    assert obs.shape == (5,) and obs.dtype == np.float64 and obs[4] == 20.0
    assert np.array_equal(obs[:4], info["state"])
    obs, *_ = env.reset(options={"x_d": 5.0, "initial": [1.0, 0.0, 0.1, 0.0]})
    assert obs.tolist() == [1.0, 0.0, 0.1, 0.0, 5.0]
    enc = CartPoleEnv("gauss_xd1_encoders", "A")
    assert enc.observation_space.shape == (3,)
    obs, info = enc.reset(seed=0)
    assert obs.shape == (3,) and obs[2] == 1.0  # [x, theta] read by the encoders, then x_d
    with pytest.raises(ValueError, match="another shape"):
        env.reset(options={"scenario": "gauss_xd1_encoders"})


def test_balance_terminates_on_a_fall_and_swingup_starts_hanging():
    env = CartPoleEnv("pulse_xd1", "A")
    obs, _ = env.reset(seed=0, options={"initial": [0.0, 0.0, math.pi, 0.0]})
    assert obs[2] == math.pi
    *_, terminated, truncated, info = env.step([0.0])
    assert terminated and info["fell"] and not truncated
    swing = CartPoleEnv("pulse_xd1", "A", task="swingup", duration=1.0)
    obs, _ = swing.reset(seed=0)
    assert obs[2] == math.pi  # hanging
    steps, done = 0, False
    while not done:
        obs, r, terminated, truncated, _ = swing.step([0.0])
        assert not terminated and 0.0 <= r < 0.01  # hanging: upright ~ 0
        steps += 1
        done = truncated
    assert steps == 50  # 1 s of 0.02 s periods


def test_reward_is_one_upright_on_target_at_rest():
    assert reward([3.0, 0.0, 0.0, 0.0], 3.0, 0.0) == pytest.approx(1.0)
    assert reward([3.0, 0.0, math.pi, 0.0], 3.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert reward([5.0, 0.0, 0.0, 0.0], 3.0, 0.0) == pytest.approx(0.55)  # 0.1 at the 2 m margin: (1 + 0.1) / 2


def test_bad_options_are_refused():
    env = CartPoleEnv()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"thta0": 1.0})
    with pytest.raises(ValueError, match="task must be"):
        env.reset(options={"task": "hover"})
    with pytest.raises(ValueError, match="initial must be"):
        env.reset(options={"initial": [0.0, math.nan, 0.0, 0.0]})
    env.reset()
    with pytest.raises(ValueError, match="one finite force"):
        env.step([math.inf])


def test_gymnasium_make_finds_it(tmp_path):
    """Gymnasium 1.x reads no plugin entry points: the id's module prefix, or importing
    gsmpc.gym_env, registers it. Checked in a fresh interpreter."""
    code = ("import gymnasium as gym\n"
            "env = gym.make('gsmpc.gym_env:gsmpc/CartPole-v0', scenario='pulse_xd20', case='D')\n"
            "obs, _ = env.reset(seed=0)\n"
            f"assert gym.make('{ENV_ID}').unwrapped.case == 'A'\n"
            "print(env.unwrapped.scenario.name, env.unwrapped.case, env.spec.id, obs.tolist())\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:3] == ["pulse_xd20", "D", ENV_ID]


def test_every_shipped_scenario_makes_an_env():
    for name in all_shipped():
        env = CartPoleEnv(name)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs), name
