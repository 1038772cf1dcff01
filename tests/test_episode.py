"""The episode runners: :func:`odd_gym.tasks.episode.run_episode` and its per-step hook, and the batched
:func:`~odd_gym.tasks.episode.run_batched` (many episodes on one vector env).

The callers that had loops of their own (the demo, the video, the push trial, the creep study, the headroom probes)
now run through them; each test here keeps the loop a caller had as the oracle and asks for the same numbers, bit for
bit. The batched runner's oracle is :func:`run_episode` on a single env.
"""

from __future__ import annotations

import numpy as np

import policies
from eval.push import PushSpec, series_program
from eval.runner import make_env, make_policy
from eval.studies.creep import rolling_error, schedule_errors
from odd_gym.env import OddEnv
from odd_gym.kinematics import body_velocity
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_GYRO, T_VEL, T_WHEEL
from odd_gym.randomization import Randomization, sample
from odd_gym.sensors import SensorNoise
from odd_gym.tasks.episode import Episode, run_batched, run_episode, run_episodes
from odd_gym.tasks.scenarios import Scenario
from odd_gym.vector_env import OddVectorEnv

#: A short schedule with a stand-still first (as every benchmark scenario has) and all four commands changing.
SHORT = Scenario(name="short", title="short", paper="", d0=0.32, segments=(
    (0.2, (0.0, 0.0, 0.0, 0.0)), (0.3, (0.3, 0.1, 0.4, 0.02)), (0.2, (0.0, 0.0, 0.0, 0.0))))


class _Seen:
    """A policy that records the observations it is given."""

    def __init__(self, policy) -> None:
        self.policy, self.obs = policy, []

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs):
        self.obs.append(obs.copy())
        return self.policy.act(obs)


def _equal(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_the_hook_sees_every_step_and_changes_nothing():
    env = make_env()
    plain = run_episode(env, make_policy("pid", env.dt), SHORT, 3)
    seen = _Seen(make_policy("pid", env.dt))
    calls = []
    hooked = run_episode(env, seen, SHORT, 3, lambda k, obs, info, term: calls.append((k, obs.copy(), info, term)))
    env.close()
    _equal(plain, hooked)
    n = len(SHORT.step_commands(env.dt))
    assert [c[0] for c in calls] == list(range(n + 1))
    for (_, obs, _, _), acted in zip(calls, seen.obs, strict=False):  # the observation the policy acts on next
        assert np.array_equal(obs, acted)
    assert [c[2]["time"] for c in calls] == list(plain["t"])
    assert not any(c[3] for c in calls)


def test_a_loop_setting_each_command_gives_the_same_episode():
    """The demo's and the video's loop: reset with a zero command, set the command every step."""
    env = make_env()
    log = run_episode(env, make_policy("pid", env.dt), SHORT, 0)
    pol = make_policy("pid", env.dt)
    obs, info = env.reset(seed=0, options={"command": np.zeros(4), "d": SHORT.d0, "yaw": SHORT.yaw0, "pitch": 0.0})
    pol.reset()
    rows = []
    for cmd in SHORT.step_commands(env.dt):
        env.set_command(cmd)
        obs, _, terminated, _, info = env.step(pol.act(obs))
        rows.append((info["time"], info["command"], info["body_velocity"], info["pitch"], info["wheel_currents"]))
        assert not terminated
    env.close()
    for j, key in enumerate(("t", "command", "velocity", "pitch", "current")):
        assert np.array_equal(log[key][1:], np.asarray([r[j] for r in rows])), key


def _push_loop(spec: PushSpec, impulse: float) -> tuple[bool, dict[str, np.ndarray]]:
    """The push trial's loop as it was written before it ran through run_episode."""
    env = make_env()
    policy = make_policy(spec.policy, env.dt)
    log: dict[str, list] = {"t": [], "pitch": [], "velocity": [], "current": []}
    obs, _ = env.reset(seed=spec.seed, options={"command": np.zeros(4), "d": env.params.d_init, "yaw": 0.0,
                                                "pitch": 0.0})
    policy.reset()
    n_settle = int(round(spec.settle_s / env.dt))
    n_obs = int(round(spec.observe_s / env.dt))
    survived = True
    for k in range(n_settle + n_obs):
        if k == n_settle:
            env.push(impulse * np.array([0.0, 1.0]), spec.duration_s)
        obs, _, terminated, _, info = env.step(policy.act(obs))
        log["t"].append(info["time"] - spec.settle_s)
        log["pitch"].append(info["pitch"])
        log["velocity"].append(np.array(info["body_velocity"]))
        log["current"].append(np.array(info["wheel_currents"]))
        if terminated:
            survived = False
            break
    env.close()
    return survived, {k: np.asarray(v, dtype=float) for k, v in log.items()}


def test_push_trial_is_the_loop_it_was():
    spec = PushSpec("pid", "+y", settle_s=0.5, observe_s=1.0)
    env = OddVectorEnv(2, max_episode_steps=None, nthread=1)
    series = run_batched(env, [series_program(spec, j, env.dt) for j in (6.0, 16.0)],
                         lambda name: make_policy(name, env.dt))
    for impulse, s in zip((6.0, 16.0), series, strict=True):
        survived, log = _push_loop(spec, impulse)
        assert s["survived"] == survived == (impulse < 10)
        _equal(log, {k: s[k] for k in log})


#: A second schedule, longer than SHORT, with another start (spacing, heading).
TURN = Scenario(name="turn", title="turn", paper="", d0=0.36, yaw0=0.7, segments=(
    (0.15, (0.0, 0.0, 0.0, 0.0)), (0.5, (0.2, -0.1, -0.6, -0.03))))


def test_batched_episodes_are_run_episodes():
    """More episodes than robots (slots reused), of different lengths (two schedules; a push that sends a slide to
    its end stop ends one early, its slot takes the next), on the nominal and randomised robots, three policies (the
    PID and the learned one acting for all robots at once through ``batch(n)``, the LQR robot by robot): every log
    is :func:`run_episode`'s on a single env, to the last bit."""
    rand = Randomization()
    eps = []
    for seed in range(4):
        params, noise, _ = sample(seed, rand) if seed else (None, None, {})
        for policy in ("pid", "lqr") if seed < 3 else ("pid", "lqr", "learned"):
            eps.append(Episode(policy, SHORT if seed % 2 else TURN, seed, params, noise))
    eps.insert(3, Episode("learned", TURN, 0))
    eps.insert(1, Episode("pid", SHORT, 7, push=(30, (0.0, 18.0), 0.02)))  # a slide hits its end stop: ends early
    eps.append(Episode("lqr", TURN, 8, push=(0, (3.0, 0.0), 0.02)))  # the push at the reset
    venv = OddVectorEnv(3, max_episode_steps=None, nthread=1)
    made: list[str] = []

    def make(name):
        made.append(name)
        return make_policy(name, venv.dt)

    logs = run_episodes(venv, eps, make)
    # one policy object per robot slot and name, reused with reset(); one for all robots where it batches
    assert made.count("pid") == made.count("learned") == 1 and 1 <= made.count("lqr") <= 3
    assert make_policy("learned", venv.dt).batch(3) is not None  # onnxruntime's: it acted through batch()
    assert bool(logs[1]["terminated"]) and len(logs[1]["t"]) < len(SHORT.step_commands(venv.dt)) + 1
    for ep, log in zip(eps, logs, strict=True):
        env = make_env(ep.params, ep.noise)
        hook = None
        if ep.push is not None:
            k_push, impulse, duration = ep.push

            def hook(k, _obs, _info, _term, env=env, k_push=k_push, impulse=impulse, duration=duration):
                if k == k_push:
                    env.push(np.asarray(impulse), duration)
        ref = run_episode(env, make_policy(ep.policy, env.dt), ep.scenario, ep.seed, hook)
        env.close()
        _equal(ref, log)


def _creep_loop(p: RobotParams, cmds: np.ndarray, d0: float, seed: int = 0):
    """The creep study's loop as it was: the PID on the noiseless robot, (true - ideal rolling) body rates of every
    step and the physics state every 4th step."""
    env = OddEnv(params=p, sensor_noise=SensorNoise.none())
    pid = policies.make("pid", env)
    obs, _ = env.reset(seed=seed, options={"command": cmds[0], "d": d0, "yaw": 0.0, "pitch": 0.0})
    pid.reset()
    plant = env.task.plant
    errs, states = [], []
    last = cmds[0]
    for k, c in enumerate(cmds):
        if not np.array_equal(c, last):
            env.set_command(c)
            last = c
        obs, _, terminated, _, _ = env.step(pid.act(obs))
        assert not terminated
        tr = plant.truth[0]
        spin = tr[T_WHEEL:T_WHEEL + 4] + tr[T_GYRO + 1]
        errs.append(tr[T_VEL:T_VEL + 4] - body_velocity(spin, tr[T_D], p.wheel_radius, p.wheel_spacing,
                                                        np.asarray(p.roller_angles)))
        if k % 4 == 0:
            be = plant.backend
            states.append((be.qpos[0].copy(), be.qvel[0].copy(), be.ctrl[0].copy()))
    env.close()
    return np.asarray(errs), states, env.dt


def test_creep_runs_are_the_loops_they_were():
    p = RobotParams.default()
    cmd = np.array([0.2, 0.1, 0.4, 0.02])
    errs, states, dt = _creep_loop(p, np.tile(cmd, (int(round(1.2 / 0.005)), 1)), 0.26)
    e, st = rolling_error(p, cmd, seconds=1.2)
    assert np.array_equal(e, np.mean([x for k, x in enumerate(errs) if k * dt >= 1.0], axis=0))
    assert len(st) == len(states)
    assert all(np.array_equal(a, b) for x, y in zip(st, states, strict=True) for a, b in zip(x, y, strict=True))
    errs, _, _ = _creep_loop(p, SHORT.step_commands(dt), SHORT.d0)
    e, t = schedule_errors(p, SHORT)
    assert np.array_equal(e, errs) and np.array_equal(t, (np.arange(len(errs)) + 1) * dt)
