"""ODD-v1 (the default env): Gymnasium/SB3 API conformance, determinism, bad input, termination, info, rendering."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import odd_gym  # noqa: F401  (registers ODD-v1)
from odd_gym import layout
from odd_gym.env import OddEnv
from odd_gym.errors import InvalidActionError
from policies.pid import CascadePid


@pytest.fixture(scope="module")
def env():
    e = OddEnv()
    yield e
    e.close()


def test_gymnasium_check_env():
    e = gym.make("ODD-v1")
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env  # noqa: PLC0415 (SB3 loads torch: the train extra)

    e = OddEnv()
    check_env(e, warn=True)
    e.close()


def test_registration_and_rates():
    e = gym.make("ODD-v1")
    assert e.spec.max_episode_steps == 2000
    u = e.unwrapped
    assert u.physics_dt == pytest.approx(0.0025) and u.frame_skip == 2 and u.dt == pytest.approx(0.005)
    assert u.metadata["render_fps"] == 200
    assert e.observation_space.shape == (layout.OBS_SIZE,)
    e.close()


def test_reset_is_reproducible(env):
    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(1)
        for _ in range(30):
            obs, *_ = env.step(rng.uniform(-0.2, 0.2, 4))
            out.append(obs)
        return np.array(out)

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, -np.inf, 0]])
def test_nan_action_raises(env, bad):
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="NaN or inf"):
        env.step(np.array(bad, dtype=np.float32))


def test_out_of_range_action_is_clipped(env):
    env.reset(seed=0, options={"pitch": 0.0, "yaw": 0.0})
    s0 = env.data.time
    _, _, _, _, info_big = env.step(np.full(4, 5.0))
    env.reset(seed=0, options={"pitch": 0.0, "yaw": 0.0})
    _, _, _, _, info_one = env.step(np.ones(4))
    assert env.data.time > s0
    assert np.allclose(info_big["wheel_speeds"], info_one["wheel_speeds"])


def test_info_contents(env):
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4))
    for key in ("body_velocity", "d", "pitch", "wheel_currents", "reward_terms", "command"):
        assert key in info
    assert info["body_velocity"].shape == (4,)
    assert set(info["reward_terms"]) == {"track_xdot", "track_ydot", "track_phidot", "track_ddot", "alive", "energy",
                                         "end_stop", "fall"}  # ODD-v1's (tests/test_reward.py)


def test_observation_holds_only_measured_quantities(env):
    """The observation is the layout's blocks; the command block is the command, d is the draw-wire reading."""
    cmd = np.array([0.2, -0.1, 0.3, 0.05])
    obs, info = env.reset(seed=0, options={"command": cmd, "d": 0.3})
    parts = layout.split_observation(obs)
    assert np.allclose(parts["command"], cmd)
    assert abs(parts["spacing"][0] - 0.3) < 0.3 * 0.002
    assert parts["accel"][2] == pytest.approx(9.81, abs=0.5)  # specific force reads +g at rest


def test_zero_action_falls_and_terminates(env):
    env.reset(seed=0, options={"pitch": 0.1})
    for k in range(1000):
        _, _, terminated, _, info = env.step(np.zeros(4))
        if terminated:
            assert k < 400  # a 0.1 rad lean with locked wheels falls well within 2 s
            break
    assert terminated and info["fell"] and not info["slide_end_stop"]


def test_slide_end_stop_terminates(env):
    pid = CascadePid(env.params, env.dt)
    obs, _ = env.reset(seed=0, options={"command": np.array([0, 0, 0, 0.15]), "pitch": 0.0, "d": 0.4})
    for _ in range(400):
        obs, _, terminated, _, info = env.step(pid.act(obs))
        if terminated:
            break
    assert terminated and info["slide_end_stop"]
    assert info["d"] == pytest.approx(env.params.d_max, abs=0.01)


def test_pid_balances_and_reward_is_positive(env):
    pid = CascadePid(env.params, env.dt)
    obs, _ = env.reset(seed=1, options={"command": np.zeros(4)})
    total = 0.0
    for _ in range(600):
        obs, r, terminated, _, info = env.step(pid.act(obs))
        total += r
        assert not terminated
    assert abs(info["pitch"]) < 0.05
    assert total / 600 > 4.9  # ODD-v1: standing upright on a zero command earns nearly all of the alive bonus 5


def test_random_commands_change_within_episode(env):
    obs, _ = env.reset(seed=5)
    cmds = {tuple(np.round(env.command, 6))}
    for _ in range(1200):
        obs, _, terminated, _, _ = env.step(np.zeros(4))
        cmds.add(tuple(np.round(env.command, 6)))
        if terminated:
            obs, _ = env.reset()
    assert len(cmds) >= 3


def test_set_command_validates(env):
    env.reset(seed=0)
    with pytest.raises(InvalidActionError):
        env.unwrapped.set_command([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"speed": 1})


def test_current_action_mode():
    e = OddEnv(action_mode="current")
    e.reset(seed=0, options={"pitch": 0.0})
    _, _, _, _, info = e.step(np.full(4, 0.5))
    _, _, _, _, info = e.step(np.full(4, 0.5))
    assert np.all(info["wheel_currents"] > 5.0)  # 0.5 x 20 A through the 0.6 ms current loop
    e.close()


def test_render_rgb_array():
    e = OddEnv(render_mode="rgb_array", width=160, height=120)
    e.reset(seed=0)
    img = e.render()
    e.close()
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.std() > 10  # not blank


def test_push_changes_momentum_by_the_impulse():
    """A 2 N s push along world x at the platform's CoM, zero motor current: the whole robot's momentum grows by the
    push plus the floor's friction impulse, which only spins the wheels up (it opposes the push). Two bounds: no
    floor friction at all (the whole impulse J), and a rigid robot rolling without pitching, where the floor must
    spin the wheels up with the body: J m / (m + 4 J_wheel / r^2) (J_wheel incl. the reflected rotor). A push this
    high also pitches the robot about its wheels, so the wheels spin up less and the change lies in between."""
    env = OddEnv(action_mode="current")
    env.reset(seed=0, options={"pitch": 0.0, "yaw": 0.0, "command": np.zeros(4)})
    m = env.model

    def momentum_x() -> float:
        d = env.data  # a fresh snapshot of the robot's state
        mujoco.mj_subtreeVel(m, d)
        return float(d.subtree_linvel[0][0] * m.body_mass.sum())

    p0 = momentum_x()
    env.push([2.0, 0.0], duration=0.01)
    for _ in range(2):
        env.step(np.zeros(4))
    p1 = momentum_x()
    p = env.params
    rolling = 2.0 * p.total_mass / (p.total_mass + 4 * (p.wheel_inertia + p.wheel_armature) / p.wheel_radius**2)
    assert rolling < p1 - p0 < 2.0 * 1.001
    assert abs(p0) < 1e-3
    with pytest.raises(InvalidActionError):
        env.push([np.nan, 0.0])
