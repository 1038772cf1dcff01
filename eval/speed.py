"""Speed benchmark: ``ODD-v1`` (one env, the vector env, SB3 PPO end to end) next to Gymnasium's ``Hopper-v5``.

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
* **act** (``--act``, alone): the cost of one ``act()`` of the shipped LQR and of the tuned PID on the same
  observations (:func:`act_cost`).

This is a benchmark that prints figures, not a test: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import odd_gym  # noqa: F401  (registers ODD-v1)
import policies
from odd_gym.backend import MujocoBatchBackend
from odd_gym.env import OddEnv
from odd_gym.model import build_model
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_IMU, _drive
from odd_gym.task import _OBS_OFFSETS, _observe, _reward
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import Scenario
from odd_gym.vector_env import OddVectorEnv
from policies.base import Policy
from policies.learned import SHIPPED_PATH
from policies.lqr import SHIPPED_PATH as LQR_PATH
from policies.lqr import LqrGains, LqrPolicy
from policies.pid import CascadePid
from train import config as train_config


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


def _share_in_backend_step(backend, run: Callable[[], object]) -> float:
    """Share of ``run()``'s wall-clock spent inside ``backend.step`` (timed around each call, then restored)."""
    inner = backend.step
    spent = [0.0]

    def timed(nstep: int = 1) -> None:
        t = time.perf_counter()
        inner(nstep)
        spent[0] += time.perf_counter() - t

    backend.step = timed
    try:
        t0 = time.perf_counter()
        run()
        total = time.perf_counter() - t0
    finally:
        backend.step = inner
    return spent[0] / total


def physics_share(env: gym.Env, n_steps: int, seed: int = 0) -> float:
    """Share of the random protocol's time spent in ``mj_step``: the rest is what the env adds, so
    ``steps/s / share`` would be reached with no Python at all."""
    return _share_in_backend_step(env.unwrapped.task.plant.backend,
                                  lambda: random_steps_per_second(env, n_steps, seed))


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


#: The command of :func:`act_cost`'s observations [xdot_B, ydot_B, phidot_B, ddot]: all four channels at once.
ACT_COMMAND = (0.3, 0.1, 0.5, 0.02)


def act_cost(n: int = 4000, rounds: int = 5) -> dict[str, tuple[float, float]]:
    """Per policy (the shipped LQR, the tuned PID): the median and 99th percentile (us) of one ``act`` over ``n``
    observations, best of ``rounds``. The observations: the PID driving :data:`ACT_COMMAND` from d_init for ``n``
    steps (seed 0; further episodes of seed 1, 2, ... should one end early)."""
    p = RobotParams.default()
    env = OddEnv(p)
    pols: dict[str, Policy] = {"lqr": LqrPolicy(LqrGains.load(LQR_PATH), p), "pid": CascadePid(p, env.dt)}
    drive = Scenario(name="drive", title="driving", paper="", d0=p.d_init, segments=((n * env.dt, ACT_COMMAND),))
    observations: list[np.ndarray] = []

    def keep(_k: int, obs: np.ndarray, _info: dict, terminated: bool) -> None:
        if not terminated:
            observations.append(obs.copy())

    seed = 0
    while len(observations) < n:
        run_episode(env, pols["pid"], drive, seed, keep)
        seed += 1
    env.close()
    out = {}
    for name, pol in pols.items():
        figures = []
        for _ in range(rounds):
            pol.reset()
            ts = np.empty(n)
            for k, ob in enumerate(observations[:n]):
                t0 = time.perf_counter()
                pol.act(ob)
                ts[k] = time.perf_counter() - t0
            figures.append((float(np.median(ts)) * 1e6, float(np.percentile(ts, 99)) * 1e6))
        out[name] = min(figures, key=lambda f: f[0])
    return out


def balancing_steps_per_second(actions: np.ndarray, seed: int = 0) -> float:
    env = gym.make("ODD-v1", max_episode_steps=len(actions) + 1)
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


def vector_physics_share(venv: OddVectorEnv, actions: np.ndarray, seed: int) -> float:
    """Share of :func:`vector_steps_per_second`'s time spent in the batch's ``mj_step`` calls."""
    return _share_in_backend_step(venv.task.plant.backend, lambda: vector_steps_per_second(venv, actions, seed))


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


def ppo_samples_per_second(n_envs: int, updates: int, collect_threads: int,
                           update_threads: int) -> tuple[float, float]:
    """``PPO.learn`` samples/s on the native vector env with the shipped network's size and train/configs/ppo.yaml's
    update settings; torch runs ``collect_threads`` while the envs collect and ``update_threads`` in the updates
    (as ``train.ppo``'s ``torch_threads``/``update_threads`` do). Returns (samples/s, share of the time collecting)."""
    import torch  # noqa: PLC0415 (the train extra)
    from stable_baselines3 import PPO  # noqa: PLC0415 (the train extra)
    from stable_baselines3.common.callbacks import BaseCallback  # noqa: PLC0415 (the train extra)

    from train.vec_adapter import Sb3VecEnv  # noqa: PLC0415 (the train extra)

    hidden = list(json.loads(SHIPPED_PATH.with_suffix(".json").read_text())["hidden"])
    ppo = train_config.load(Path(train_config.__file__).parent / "configs" / "ppo.yaml").ppo
    clock = {"collect": 0.0, "t": 0.0}

    class Threads(BaseCallback):
        def _on_rollout_start(self) -> None:
            torch.set_num_threads(collect_threads)
            clock["t"] = time.perf_counter()

        def _on_rollout_end(self) -> None:
            clock["collect"] += time.perf_counter() - clock["t"]
            torch.set_num_threads(update_threads)

        def _on_step(self) -> bool:
            return True

    venv = Sb3VecEnv(OddVectorEnv(n_envs, autoreset_mode="SameStep"), seed=0)
    model = PPO("MlpPolicy", venv, device="cpu", seed=0, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=hidden, vf=list(ppo.vf_hidden or hidden)),
                                   activation_fn=torch.nn.Tanh,
                                   log_std_init=float(np.mean(ppo.log_std_init))),  # the speed, not the std
                n_steps=ppo.n_steps, batch_size=ppo.batch_size, n_epochs=ppo.n_epochs,
                learning_rate=ppo.learning_rate, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda,
                clip_range=ppo.clip_range, max_grad_norm=ppo.max_grad_norm, target_kl=ppo.target_kl)
    model.learn(ppo.n_steps * n_envs, callback=Threads())  # warm-up: one update
    clock["collect"] = 0.0
    n = ppo.n_steps * n_envs * updates
    t0 = time.perf_counter()
    model.learn(n, reset_num_timesteps=False, callback=Threads())
    wall = time.perf_counter() - t0
    torch.set_num_threads(1)
    return n / wall, clock["collect"] / wall


def backend_rates(n_robots: int, n_steps: int, threads: int) -> dict[str, float]:
    """Robot mj_steps/s of three ways to step ``n_robots`` standing robots one ``mj_step`` per call (the plant's
    motor loop reads the state between substeps, so a call cannot hold several steps): ``mujoco.batch`` (the
    plant's backend, ``threads`` threads), ``mujoco.rollout`` with a persistent pool (``nstep=1``, the state in and
    out each call), and a Python loop over one ``MjData`` per robot (one thread)."""
    m = build_model(RobotParams.default())
    out: dict[str, float] = {}
    be = MujocoBatchBackend(m, n_robots, nthread=threads)
    be.forward(np.arange(n_robots))
    t0 = time.perf_counter()
    for _ in range(n_steps):
        be.step(1)
    out["mujoco.batch"] = n_robots * n_steps / (time.perf_counter() - t0)
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d0, s0, spec)
    with rollout.Rollout(nthread=threads) as r:
        datas = [mujoco.MjData(m) for _ in range(threads)]
        state = np.tile(s0, (n_robots, 1))
        t0 = time.perf_counter()
        for _ in range(n_steps):
            states, _ = r.rollout([m] * n_robots, datas, state, nstep=1)
            state = states[:, -1, :]
        out["mujoco.rollout, nstep 1"] = n_robots * n_steps / (time.perf_counter() - t0)
    ds = [mujoco.MjData(m) for _ in range(n_robots)]
    for d in ds:
        mujoco.mj_forward(m, d)
    k = max(1, n_steps // 4)
    t0 = time.perf_counter()
    for _ in range(k):
        for d in ds:
            mujoco.mj_step(m, d)
    out["Python loop of mj_step, 1 thread"] = n_robots * k / (time.perf_counter() - t0)
    return out


def _per_call(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    """Seconds per call: the fastest of ``repeats`` batches of ``n // repeats`` calls (the shared machine's other
    jobs only ever add time)."""
    k = max(1, n // repeats)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(k):
            fn()
        best = min(best, (time.perf_counter() - t0) / k)
    return best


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
    parser.add_argument("--backends", action="store_true",
                        help="also compare mujoco.batch, mujoco.rollout and a Python loop for the vector env's physics")
    parser.add_argument("--ppo-target", type=float, default=25000.0, help="samples/s the PPO rows are compared with")
    parser.add_argument("--rollers-steps", type=int, default=1000, help="env steps of the rollers model (0: skip)")
    parser.add_argument("--act", action="store_true", help="time the LQR's and the PID's act() on 4000 observations "
                        "(best of 5 rounds) and exit")
    args = parser.parse_args(argv)
    if args.act:
        print("one act(), 4000 observations, best of 5 rounds (microseconds):")
        for name, (med, p99) in act_cost().items():
            print(f"  {name}: median {med:.1f}, p99 {p99:.1f}")
        return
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
        env = gym.make("ODD-v1")
        add("odd_random", random_steps_per_second(env, args.steps))
        add("odd_random_physics_share", physics_share(env, args.steps))
        env.close()
        add("odd_balancing", balancing_steps_per_second(bal_single))
        if args.rollers_steps:
            env = gym.make("ODD-v1", contact="rollers")
            add("rollers_random", random_steps_per_second(env, args.rollers_steps))
            env.close()
        add("vec_balancing", vector_steps_per_second(venv, bal_vec, seed=0, options=_STAND))
        add("vec_random", vector_steps_per_second(venv, rnd_vec, seed=0))
        add("vec_random_physics_share", vector_physics_share(venv, rnd_vec, seed=0))
        add("bare", bare_mj_steps_per_second(20000))
        if args.backends:
            for key, rate in backend_rates(n, args.vec_steps, cores).items():
                add("backend:" + key, rate)
        if args.ppo_updates:
            for key, (ct, ut) in (("ppo_1thread", (1, 1)), ("ppo_threads", (cores, cores)),
                                  ("ppo_split", (1, cores))):
                rate, share = ppo_samples_per_second(n, args.ppo_updates, ct, ut)
                add(key, rate)
                add(key + "_collect_share", share)
    frame_skip = OddEnv().frame_skip
    rows["limit"] = [cores * b / frame_skip for b in rows["bare"]]
    med = {k: statistics.median(v) for k, v in rows.items()}

    print(f"machine: {platform.machine()} {platform.processor() or ''}, {cores} cores, python "
          f"{platform.python_version()}, mujoco {mujoco.__version__}, gymnasium {gym.__version__}, "
          f"numba kernels: {odd_gym._jit.ENABLED}; medians of {args.rounds} rounds; each ratio is taken within a "
          "round (its reference measured in the same round), then its median [min..max] over the rounds")
    print(f"{'measurement':<44} {'steps/s':>10} {'ratio':>22}")

    def ratios(key: str, ref: str | float) -> list[float]:
        refs = rows[ref] if isinstance(ref, str) else [ref] * len(rows[key])
        return [v / r for v, r in zip(rows[key], refs, strict=True)]

    def line(label: str, key: str, ref: str | float, ref_name: str, extra: str = "") -> None:
        r = ratios(key, ref)
        print(f"{label:<44} {med[key]:>10.0f} {statistics.median(r):>6.2f} x {ref_name:<7} "
              f"[{min(r):.2f}..{max(r):.2f}]{extra}")

    line("Hopper-v5, random", "hopper", "hopper", "Hopper")
    line("ODD-v1 one env, random (resets)", "odd_random", "hopper", "Hopper")
    rows["odd_random_mj"] = [v / sh for v, sh in zip(rows["odd_random"], rows["odd_random_physics_share"], strict=True)]
    med["odd_random_mj"] = statistics.median(rows["odd_random_mj"])
    line("  ... its mj_steps alone (no env is faster)", "odd_random_mj", "hopper", "Hopper",
         f"  mj_step {100 * med['odd_random_physics_share']:.0f} % of the env's time")
    line("ODD-v1 one env, balancing", "odd_balancing", "hopper", "Hopper")
    if "rollers_random" in med:
        line("ODD-v1 rollers one env, random", "rollers_random", "hopper", "Hopper")
    print(f"{'bare mj_step/s (1 thread, standing)':<44} {med['bare']:>10.0f}  -> physics limit {med['limit']:.0f} "
          f"robot-steps/s ({cores} cores x mj_step/s / {frame_skip} mj_steps per step)")
    line(f"vector env {n} robots, balancing", "vec_balancing", "limit", "limit")
    line(f"vector env {n} robots, random (resets)", "vec_random", "limit", "limit",
         f"  mj_step {100 * med['vec_random_physics_share']:.0f} % of its time")
    if "ppo_1thread" in med:
        print(f"SB3 PPO end to end, {n} envs, the shipped network's size; x target = / {args.ppo_target:.0f} samples/s")
        for key, label in (("ppo_1thread", "torch 1 thread"), ("ppo_threads", f"torch {cores} threads"),
                           ("ppo_split", f"torch 1 thread collecting, {cores} updating")):
            line(f"  {label}", key, args.ppo_target, "target",
                 f"  collecting {100 * med[key + '_collect_share']:.0f} % of the time")
    if args.backends:
        print(f"physics of {n} standing robots, one mj_step per call; x = / mujoco.batch:")
        for key in [k for k in rows if k.startswith("backend:")]:
            line(f"  {key[len('backend:'):]}", key, "backend:mujoco.batch", "batch")
    for n_robots, label in ((1, "one env"), (n, f"vector env, {n} robots")):
        b = breakdown(n_robots, 20000)
        print(f"breakdown, {label}, balancing, us per robot-step:")
        for k, v in b.items():
            print(f"  {k:<42} {v:8.2f}")


if __name__ == "__main__":
    main()
