"""The batched plant and the vector env: same physics as the single env, autoreset, randomisation, seeding."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import odd_gym  # noqa: F401  (registers ODD-v1)
from odd_gym.env import OddEnv
from odd_gym.model import build_model
from odd_gym.params import RobotParams
from odd_gym.plant import PLANT_ONLY_FIELDS, Plant
from odd_gym.randomization import Randomization
from odd_gym.sensors import SensorNoise
from odd_gym.vector_env import OddVectorEnv


def _actions(seed: int, steps: int, n: int, scale: float) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, 4)).astype(np.float32) * scale


def test_make_vec_builds_the_native_vector_env():
    v = gym.make_vec("ODD-v1", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(v, OddVectorEnv) and v.num_envs == 3
    assert v.observation_space.shape == (3, 22) and v.action_space.shape == (3, 4)
    assert v.max_episode_steps == 2000
    obs, _ = v.reset(seed=0)
    assert obs.shape == (3, 22) and obs.dtype == np.float32
    v.close()


@pytest.mark.parametrize("scale", [0.25, 1.0])
def test_robot_i_follows_the_single_env_seeded_alike(scale):
    """Robot i of the vector env reset with seed s is a single env reset with seed s + i: the same observations,
    rewards and terminations to the last bit, through falls and next-step autoresets."""
    n, steps = 3, 500
    v = OddVectorEnv(n)
    obs, _ = v.reset(seed=20)
    singles = [OddEnv() for _ in range(n)]
    for i, s in enumerate(singles):
        o, _ = s.reset(seed=20 + i)
        assert np.array_equal(o, obs[i])
    pending = [False] * n
    resets = 0
    for a in _actions(1, steps, n, scale):
        obs, rew, term, trunc, _ = v.step(a)
        for i, s in enumerate(singles):
            if pending[i]:
                o, _ = s.reset()
                r, te = 0.0, False
                pending[i] = False
                resets += 1
            else:
                o, r, te, _, _ = s.step(a[i])
                pending[i] = te
            assert np.array_equal(o, obs[i]) and r == rew[i] and te == term[i]
    if scale == 1.0:
        assert resets >= 3  # random full-scale actions fell the robots: the autoreset path was exercised


def test_thread_count_does_not_change_the_numbers():
    acts = _actions(2, 200, 4, 0.5)
    out = []
    for nthread in (1, 2):
        v = OddVectorEnv(4, nthread=nthread)
        v.reset(seed=3)
        out.append(np.array([v.step(a)[0] for a in acts]))
    assert np.array_equal(out[0], out[1])


def test_same_step_autoreset_reports_the_final_observation():
    v = OddVectorEnv(2, autoreset_mode="SameStep", max_episode_steps=30)
    single = OddEnv()
    obs, _ = v.reset(seed=5)
    o1, _ = single.reset(seed=5)
    zero = np.zeros((2, 4), dtype=np.float32)
    for _ in range(30):
        obs, _, term, trunc, infos = v.step(zero)
        o1, *_ = single.step(zero[0])
    assert not term.any() and trunc.all()  # time limit: truncated, not terminated
    assert infos["_final_obs"].all()
    assert np.array_equal(infos["final_obs"][0], o1)
    o_reset, _ = single.reset()
    assert np.array_equal(obs[0], o_reset)  # robot 0 is already in its next episode


def test_next_step_autoreset_ignores_the_action_after_the_end():
    v = OddVectorEnv(1, max_episode_steps=5)
    v.reset(seed=0)
    for _ in range(5):
        _, _, _, trunc, _ = v.step(np.zeros((1, 4)))
    assert trunc[0]
    obs, rew, term, trunc, _ = v.step(np.ones((1, 4)))  # the reset step
    assert rew[0] == 0.0 and not term[0] and not trunc[0]
    single = OddEnv()
    single.reset(seed=0)
    for _ in range(5):
        single.step(np.zeros(4))
    o, _ = single.reset()
    assert np.array_equal(obs[0], o)


def test_partial_reset_and_seeds():
    v = OddVectorEnv(3)
    obs, _ = v.reset(seed=[7, 8, 9])
    again, _ = v.reset(seed=[7, 8, 9])
    assert np.array_equal(obs, again)
    v.step(np.zeros((3, 4)))
    before = v.task.obs.copy()
    obs, _ = v.reset(seed=[0, 8, 0], options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs[1], again[1]) and np.array_equal(obs[0], before[0])
    with pytest.raises(ValueError, match="reset_mask"):
        v.reset(options={"reset_mask": [True]})
    with pytest.raises(ValueError, match="unknown reset options"):
        v.reset(options={"sped": 1})


def test_per_robot_commands_and_pushes():
    v = OddVectorEnv(2)
    v.reset(seed=0, options={"command": [0.0, 0.0, 0.0, 0.0], "pitch": 0.0, "yaw": 0.0})
    v.set_command(1, [0.2, 0.0, 0.0, 0.0])
    assert np.array_equal(v.command[:, 0], [0.0, 0.2])
    v.push(0, [3.0, 0.0])
    v.step(np.zeros((2, 4)))
    _, _, _, _, info = v.step(np.zeros((2, 4)))
    assert info["body_velocity"][0, 0] > 0.1 > abs(info["body_velocity"][1, 0])  # only robot 0 was pushed


def test_domain_randomisation_draws_robots_and_keeps_them():
    r = Randomization()
    v = OddVectorEnv(3, randomization=r, resample_steps=50)
    v.reset(seed=0)
    drawn0 = [dict(d) for d in v.drawn]
    assert all(drawn0) and drawn0[0] != drawn0[1]
    masses = {v.task.plant.params[i].payload_mass for i in range(3)}
    assert len(masses) == 3
    lo, hi = r.payload_mass_scale
    p0 = RobotParams.default().payload_mass
    assert all(lo * p0 <= m <= hi * p0 for m in masses)
    # the robot's own model carries its payload
    for i in range(3):
        m = v.task.plant.robot_model(i)
        assert m.body_mass.sum() == pytest.approx(v.task.plant.params[i].total_mass, rel=1e-9)
    for a in _actions(0, 300, 3, 1.0):
        v.step(a)  # random full-scale actions: the robots fall and are reset, with a new draw after 50 steps
    assert any(v.drawn[i] != drawn0[i] for i in range(3))


def test_plant_only_fields_do_not_change_the_model():
    """PLANT_ONLY_FIELDS are not read by the model builder, except through the actuators' ctrlrange."""
    base = RobotParams.default()
    m0 = build_model(base)
    for name in sorted(PLANT_ONLY_FIELDS):
        factor = 0.9 if name == "max_current" else 1.1  # the default is the C620's 20 A maximum
        p = base.replace(**{name: getattr(base, name) * factor})
        m1 = build_model(p)
        for attr in dir(m0):
            if attr.startswith("_") or attr == "actuator_ctrlrange":
                continue
            a, b = getattr(m0, attr, None), getattr(m1, attr, None)
            if isinstance(a, np.ndarray) and a.dtype != object:
                assert np.array_equal(a, b), f"{name} changes model field {attr}"


def test_set_robot_with_plant_only_fields_keeps_sizes_and_changes_the_motor():
    pl = Plant(RobotParams.default(), 2)
    p = RobotParams.default()
    pl.set_robot(1, p.replace(torque_constant=0.33))
    assert pl.robot_model(0) is pl.model
    rng = pl.robot_model(1).actuator_ctrlrange
    assert rng[pl.index.motor_actuators[0], 1] == pytest.approx(2 * 0.33 * p.max_current)
    assert pl._motor_prm[1, 4] == pytest.approx(0.33) and pl._motor_prm[0, 4] == pytest.approx(0.3)
    pl.set_robot(1, p.replace(payload_mass=5.0))
    assert pl.robot_model(1).body_mass.sum() == pytest.approx(p.replace(payload_mass=5.0).total_mass)


def test_plant_rejects_a_mismatched_model_and_bad_pushes():
    pl = Plant(RobotParams.default(), 1)
    with pytest.raises(ValueError, match="differs"):
        pl.backend.set_model(0, build_model(RobotParams.default(), contact="rollers"))
    with pytest.raises(ValueError):
        pl.push(0, [np.nan, 0.0])


def test_snapshot_data_matches_the_plant():
    env = OddEnv()
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(4))
    d = env.data
    assert isinstance(d, mujoco.MjData)
    assert np.array_equal(d.qpos, env.task.plant.backend.qpos[0])


_JIT_SCRIPT = """
import json, numpy as np
from odd_gym import _jit
from odd_gym.vector_env import OddVectorEnv
v = OddVectorEnv(2); obs, _ = v.reset(seed=4)
acts = np.random.default_rng(0).uniform(-1, 1, (150, 2, 4)) * 0.5
out = [v.step(a)[0].tolist() for a in acts]
print(json.dumps({"jit": _jit.ENABLED, "obs": out}))
"""


@pytest.mark.integration  # a subprocess with numba off, ~7 s
def test_interpreted_kernels_give_the_compiled_numbers():
    """The kernels run the same arithmetic compiled (numba) and interpreted (ODD_GYM_NO_JIT=1)."""
    res = {}
    for flag in ("0", "1"):
        env = dict(os.environ, ODD_GYM_NO_JIT=flag)
        p = subprocess.run([sys.executable, "-c", _JIT_SCRIPT], env=env, capture_output=True, text=True, check=True)
        res[flag] = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["1"]["jit"] is False
    assert np.array_equal(np.array(res["0"]["obs"]), np.array(res["1"]["obs"]))


def test_sensor_noise_per_robot():
    quiet = SensorNoise.none()
    v = OddVectorEnv(2, sensor_noise=quiet)
    v.set_robot(1, noise=dataclasses.replace(quiet, gyro_std=0.5))
    v.reset(seed=0, options={"pitch": 0.0, "yaw": 0.0, "command": [0, 0, 0, 0]})
    g = [v.step(np.zeros((2, 4)))[0][:, 6:9] for _ in range(20)]
    g = np.array(g)
    assert g[:, 1].std() > 0.2 > 20 * g[:, 0].std()
