"""Speed benchmark: ``ODD-v0`` (one env, the vector env, SB3 PPO end to end) next to Gymnasium's ``Hopper-v5``.

Run ``python -m eval.speed`` (or ``./odd bench``). One process; every figure of a round is measured in the same run,
and the table gives the median of ``--rounds`` rounds (the ratios are what carries over between machines; the VM
is shared, so absolute figures move). Protocols:

* **random**: a fixed seeded sequence of random actions, reset on termination/truncation, resets included in the
  time. A random policy makes the ODD robot fall within a fraction of a second, so this counts many resets -- what
  an RL run sees early on -- and the physics of a fallen robot (many contacts) is dearer than of a standing one.
* **balancing**: the cascade PID's actions, recorded first and replayed from the same seed (the plant is
  deterministic, and robot i of the vector env follows the single env seeded alike), so only the env is timed --
  what a run sees once its policy balances.
* **physics limit** of the vector env: ``cores x bare mj_step/s / mj_steps per env step``, the bare ``mj_step`` of
  the same model standing, one thread.
* **SB3 PPO**: ``PPO.learn`` samples/s with 64 robots on the native vector env (:class:`train.vec_adapter.Sb3VecEnv`),
  the shipped PPO network and update settings (train/configs/ppo.yaml), collection and updates included.
* **breakdown**: per env step of the single env and per robot-step of the vector env, the time of each part
  (physics, motor loop, sensors, observation, reward) measured by calling it alone on the live state, and the
  rest of ``step`` (Python overhead).

This is a benchmark that prints figures, not a test: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

import odd_gym  # noqa: F401  (registers ODD-v0)
import policies
from odd_gym.env import OddEnv
from odd_gym.model import build_model
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_IMU, _drive
from odd_gym.task import _OBS_OFFSETS, _observe, _reward
from odd_gym.vector_env import OddVectorEnv


def random_steps_per_second(env: gym.Env, n_steps: int, seed: int = 0) -> float:
    """env.step()/s over ``n_steps`` steps of seeded random actions (resets included)."""
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(256)]
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for k in range(n_steps):
        _, _, terminated, truncated, _ = env.step(actions[k % 256])
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - t0)


_STAND = {"command": [0.0, 0.0, 0.0, 0.0], "pitch": 0.0}


def record_pid(n_steps: int, seed: int) -> np.ndarray:
    """(n_steps, 4): the PID's actions balancing a single env reset with ``seed`` and a standing command."""
    env = OddEnv()
    pid = policies.make("pid", env)
    obs, _ = env.reset(seed=seed, options=_STAND)
    out = np.empty((n_steps, 4))
    for k in range(n_steps):
        out[k] = pid.act(obs)
        obs, _, terminated, _, _ = env.step(out[k])
        if terminated:
            raise RuntimeError("the PID fell while recording the balancing actions")
    return out


def balancing_steps_per_second(actions: np.ndarray, seed: int = 0) -> float:
    env = gym.make("ODD-v0", max_episode_steps=len(actions) + 1)
    env.reset(seed=seed, options=_STAND)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    sps = len(actions) / (time.perf_counter() - t0)
    env.close()
    return sps


def vector_steps_per_second(venv: OddVectorEnv, actions: np.ndarray, seed: int, options=None) -> float:
    """Robot-steps/s of ``venv`` over ``actions`` (steps, N, 4)."""
    venv.reset(seed=seed, options=options)
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    return actions.shape[0] * venv.num_envs / (time.perf_counter() - t0)


def bare_mj_steps_per_second(n_steps: int) -> float:
    """Bare ``mj_step`` calls/s of the virtual-contact model from its reference pose (standing, zero control)."""
    m = build_model(RobotParams.default())
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for k in range(n_steps):
        if k % 400 == 0:
            mujoco.mj_resetData(m, d)
        mujoco.mj_step(m, d)
    return n_steps / (time.perf_counter() - t0)


def ppo_samples_per_second(n_envs: int, updates: int, torch_threads: int) -> float:
    """``PPO.learn`` samples/s on the native vector env, the shipped PPO network and update settings."""
    import torch
    from stable_baselines3 import PPO

    from train.vec_adapter import Sb3VecEnv

    torch.set_num_threads(torch_threads)
    venv = Sb3VecEnv(OddVectorEnv(n_envs, autoreset_mode="SameStep"), seed=0)
    kw = dict(n_steps=128, batch_size=2048, n_epochs=5, learning_rate=3e-4, gamma=0.995, gae_lambda=0.95,
              clip_range=0.2, max_grad_norm=0.5, target_kl=0.03)
    model = PPO("MlpPolicy", venv, device="cpu", seed=0, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=torch.nn.Tanh,
                                   log_std_init=-1.5), **kw)
    model.learn(128 * n_envs)  # warm-up: one update
    n = 128 * n_envs * updates
    t0 = time.perf_counter()
    model.learn(n, reset_num_timesteps=False)
    return n / (time.perf_counter() - t0)


def _per_call(fn: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def breakdown(n_robots: int, n_calls: int) -> dict[str, float]:
    """us per robot-step of each part of a (vector) env step, each timed alone on the live state."""
    venv = OddVectorEnv(n_robots) if n_robots > 1 else None
    task = venv.task if venv is not None else OddEnv().task
    for r in range(n_robots):
        task.reset(r, np.random.default_rng(r), _STAND)
    acts = np.zeros((n_robots, 4))
    pl = task.plant
    be = pl.backend
    for _ in range(50):
        task.step(acts)
    n_calls = max(20, n_calls // n_robots)
    full = _per_call(lambda: task.step(acts), n_calls)
    fs = task.frame_skip

    def drive() -> None:
        _drive(be.qvel, be.ctrl, be.xfrc_applied, pl._wheel_dof, pl._motor_act, pl._platform, True, pl.target,
               pl.speed_integral, pl.current, pl.current_command, pl._speed_prm, pl._motor_prm, pl._enc,
               pl._push_force, pl._push_left, pl.dt)

    rows = task._rows
    parts = {
        "physics (mj_step)": fs * _per_call(lambda: be.step(1), n_calls),
        "motor loop (speed PI, C620/M3508)": fs * _per_call(drive, n_calls),
        "sensors (truth, IMU, draw-wire, encoders)": _per_call(lambda: (
            pl.read_truth(), pl.imu.measure(rows, pl.truth[:, T_IMU], task.time, task._imu),
            pl.draw_wire.measure(rows, pl.truth[:, T_D], task.dt, task._dw), pl.read_wheel_feedback()), n_calls),
        "observation": _per_call(lambda: _observe(task.command, task._imu, pl.wheel_feedback, task._dw,
                                                  task.prev_action, _OBS_OFFSETS, task.obs), n_calls),
        "reward": _per_call(lambda: _reward(pl.truth, task.command, pl.current, acts, task.prev_action, task._w,
                                            task._inv_imax, task.reward_terms, task.reward), n_calls),
    }
    out = {k: 1e6 * v / n_robots for k, v in parts.items()}
    out["Python overhead (rest of step)"] = 1e6 * full / n_robots - sum(out.values())
    out["total"] = 1e6 * full / n_robots
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000, help="env steps per single-env measurement")
    parser.add_argument("--envs", type=int, default=64, help="robots in the vector env")
    parser.add_argument("--vec-steps", type=int, default=400, help="vector env steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="rounds; the table shows each figure's median")
    parser.add_argument("--ppo-updates", type=int, default=2, help="PPO updates timed (0: skip SB3)")
    parser.add_argument("--rollers-steps", type=int, default=1000, help="env steps of the rollers model (0: skip)")
    args = parser.parse_args(argv)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    n = args.envs

    bal_single = record_pid(args.steps, seed=0)
    bal_vec = np.stack([record_pid(args.vec_steps, seed=s) for s in range(n)], axis=1).astype(np.float32)
    rnd_vec = np.random.default_rng(0).uniform(-1, 1, (args.vec_steps, n, 4)).astype(np.float32)
    rows: dict[str, list[float]] = {}

    def add(key: str, value: float) -> None:
        rows.setdefault(key, []).append(value)

    venv = OddVectorEnv(n)
    for _ in range(args.rounds):
        hopper = gym.make("Hopper-v5")
        add("hopper", random_steps_per_second(hopper, args.steps))
        hopper.close()
        env = gym.make("ODD-v0")
        add("odd_random", random_steps_per_second(env, args.steps))
        env.close()
        add("odd_balancing", balancing_steps_per_second(bal_single))
        if args.rollers_steps:
            env = gym.make("ODD-v0", contact="rollers")
            add("rollers_random", random_steps_per_second(env, args.rollers_steps))
            env.close()
        add("vec_balancing", vector_steps_per_second(venv, bal_vec, seed=0, options=_STAND))
        add("vec_random", vector_steps_per_second(venv, rnd_vec, seed=0))
        add("bare", bare_mj_steps_per_second(20000))
        if args.ppo_updates:
            add("ppo_1thread", ppo_samples_per_second(n, args.ppo_updates, torch_threads=1))
            add("ppo_2threads", ppo_samples_per_second(n, args.ppo_updates, torch_threads=cores))
    med = {k: statistics.median(v) for k, v in rows.items()}
    spread = {k: (min(v), max(v)) for k, v in rows.items()}
    frame_skip = OddEnv().frame_skip
    limit = cores * med["bare"] / frame_skip

    print(f"machine: {platform.machine()} {platform.processor() or ''}, {cores} cores, python "
          f"{platform.python_version()}, mujoco {mujoco.__version__}, gymnasium {gym.__version__}, "
          f"numba kernels: {odd_gym._jit.ENABLED}; median of {args.rounds} rounds [min..max]")
    print(f"{'measurement':<44} {'steps/s':>10} {'ratio':>22}")

    def line(label: str, key: str, ref: float, ref_name: str) -> None:
        lo, hi = spread[key]
        print(f"{label:<44} {med[key]:>10.0f} {med[key] / ref:>6.2f} x {ref_name:<12} [{lo:.0f}..{hi:.0f}]")

    line("Hopper-v5, random", "hopper", med["hopper"], "Hopper")
    line("ODD-v0 one env, random (resets)", "odd_random", med["hopper"], "Hopper")
    line("ODD-v0 one env, balancing", "odd_balancing", med["hopper"], "Hopper")
    if "rollers_random" in med:
        line("ODD-v0 rollers one env, random", "rollers_random", med["hopper"], "Hopper")
    print(f"{'bare mj_step/s (1 thread, standing)':<44} {med['bare']:>10.0f}  -> physics limit {limit:.0f} "
          f"robot-steps/s ({cores} cores / {frame_skip} mj_step per step)")
    line(f"vector env {n} robots, balancing", "vec_balancing", limit, "limit")
    line(f"vector env {n} robots, random (resets)", "vec_random", limit, "limit")
    if "ppo_1thread" in med:
        line(f"SB3 PPO end to end, {n} envs, torch 1 thread", "ppo_1thread", 1.0, "")
        line(f"SB3 PPO end to end, {n} envs, torch {cores} threads", "ppo_2threads", 1.0, "")
    for n_robots, label in ((1, "one env"), (n, f"vector env, {n} robots")):
        b = breakdown(n_robots, 20000)
        print(f"breakdown, {label}, balancing, us per robot-step:")
        for k, v in b.items():
            print(f"  {k:<42} {v:8.2f}")


if __name__ == "__main__":
    main()
