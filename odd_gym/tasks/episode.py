"""Run a policy through a scenario (:func:`run_episode`) on an env for a given robot (:func:`make_env`); many such
episodes together on the batched plant (:func:`run_batched`, one robot of an :class:`odd_gym.vector_env.OddVectorEnv`
per episode, each with its own policy object); and map a function over many jobs on a process pool
(:func:`parallel_map`). The task layer's runner: eval, training and the runtime benchmark all use it; it takes policy
*objects* (anything with ``reset()`` and ``act(obs)``), so it needs no policy code.

Determinism: an episode depends only on (policy, scenario, seed, robot, contact). The env is reset with the seed and
a fixed initial state (the scenario's d and yaw, zero pitch). Ground truth for the metrics comes from the env's
``info``; the log's fields are :data:`LOG_KEYS` (:mod:`odd_gym.tasks.metrics` reads them). A caller that needs more
of an episode than the log (a push at a given step, a rendered frame, the plant's state) passes a per-step hook
(:data:`StepHook`) rather than writing a loop of its own.

:func:`run_batched` gives every episode exactly :func:`run_episode`'s log, to the last bit (robot i of the vector env
follows the single env's trajectory, ``tests/test_vector_env.py``; the log's numbers are the same float64 reads;
``tests/test_episode.py`` holds the two runners equal): every episode keeps its own schedule, push and robot, and
its own policy state (a policy object per robot, or one object's row where the policy acts for many robots at once:
``batch(n)``, see :class:`Acting`). It needs no hook (a push is part of the :class:`Episode`), so it cannot
render; rendering and hooked runs stay on :func:`run_episode`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import deque
from collections.abc import Callable, Generator, Hashable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

import odd_gym
from odd_gym import layout
from odd_gym.params import RobotParams
from odd_gym.tasks.scenarios import Scenario

if TYPE_CHECKING:
    from odd_gym.sensors import SensorNoise
    from odd_gym.vector_env import OddVectorEnv

#: ``on_step(k, obs, info, terminated)``: called by :func:`run_episode` after the reset (k = 0) and after every step k,
#: with the observation the policy acts on next, the env's ``info`` and whether the step ended the episode.
StepHook = Callable[[int, np.ndarray, dict, bool], None]

LOG_KEYS = ("t", "command", "velocity", "d", "pitch", "B", "L", "R", "current", "wheel_speed", "reward")
#: The env ``info`` key each per-step log field is read from (``reward``: the step's reward).
_INFO_OF = {"t": "time", "command": "command", "velocity": "body_velocity", "d": "d", "pitch": "pitch",
            "B": "position_B", "L": "position_L", "R": "position_R", "current": "wheel_currents",
            "wheel_speed": "wheel_speeds"}
#: Columns of each log field (1: a scalar per step).
_WIDTH = {"t": 1, "command": 4, "velocity": 4, "d": 1, "pitch": 1, "B": 3, "L": 3, "R": 3, "current": 4,
          "wheel_speed": 4, "reward": 1}


class Acting(Protocol):
    """What the runners need of a policy (:class:`policies.base.Policy` has it).

    :func:`run_batched` also looks for an optional ``batch(n)``: the same policy for ``n`` robots at once, an object
    with ``reset(rows)`` (new episodes of those rows) and ``act_batch(observations (n, OBS_SIZE)) -> (n, 4)`` whose
    row ``i`` is what this policy fed robot ``i``'s observations would return (or None where it cannot: the runner
    then acts robot by robot); where that object also has ``act_rows(observations, rows) -> (len(rows), 4)`` (the
    same answers for those rows, the other rows' states untouched) the runner asks it only for the rows the policy
    drives. The PID, the LQR (with ``act_rows``) and the exported learned policies have it."""

    def reset(self) -> None:
        """Clear the policy's state before an episode."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The normalised action (4,) for one observation."""
        ...


def nominal_params(robot: str | None = None):
    """The default robot, or ``robot`` (a profile name or YAML path, :meth:`RobotParams.load`)."""
    return RobotParams.default() if robot is None else RobotParams.load(robot)


def make_env(params=None, noise=None, contact: str = "virtual", solver=None):
    """An ``OddEnv`` (no time limit) for the given robot, sensor noise, contact model and contact-solver settings
    (None: the default, :mod:`odd_gym.model.solver`)."""
    odd_gym.use_headless_gl()
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo loads after use_headless_gl(): it reads MUJOCO_GL once)

    return OddEnv(params=params, contact=contact, sensor_noise=noise, solver=solver)


def run_episode(env, policy, scenario: Scenario, seed: int, on_step: StepHook | None = None) -> dict[str, np.ndarray]:
    """Run ``policy`` through ``scenario`` on ``env``; return the log (see :mod:`odd_gym.tasks.metrics`).

    Stops early when the env terminates (fall, slide end stop or an unstable simulation). ``log["reward"][k]`` is
    the env's reward of step ``k`` (0 at the reset), so ``log["reward"].sum()`` is the episode's return.
    ``on_step`` (:data:`StepHook`) sees the episode as it runs; what it does to the env (a push) acts from the next
    step on."""
    cmds = scenario.step_commands(env.dt)
    obs, info = env.reset(seed=int(seed), options={"command": cmds[0], "d": scenario.d0, "yaw": scenario.yaw0,
                                                   "pitch": 0.0})
    policy.reset()
    n = len(cmds)
    log = {
        "t": np.zeros(n + 1), "command": np.zeros((n + 1, 4)), "velocity": np.zeros((n + 1, 4)),
        "d": np.zeros(n + 1), "pitch": np.zeros(n + 1), "B": np.zeros((n + 1, 3)), "L": np.zeros((n + 1, 3)),
        "R": np.zeros((n + 1, 3)), "current": np.zeros((n + 1, 4)), "wheel_speed": np.zeros((n + 1, 4)),
        "reward": np.zeros(n + 1),
    }

    def record(k: int, inf: dict) -> None:
        log["t"][k] = inf["time"]
        log["command"][k] = inf["command"]
        log["velocity"][k] = inf["body_velocity"]
        log["d"][k] = inf["d"]
        log["pitch"][k] = inf["pitch"]
        log["B"][k] = inf["position_B"]
        log["L"][k] = inf["position_L"]
        log["R"][k] = inf["position_R"]
        log["current"][k] = inf["wheel_currents"]
        log["wheel_speed"][k] = inf["wheel_speeds"]

    record(0, info)
    if on_step is not None:
        on_step(0, obs, info, False)
    fell = end_stop = terminated = False
    last = cmds[0]
    k = 0
    for k in range(1, n + 1):
        c = cmds[k - 1]
        if not np.array_equal(c, last):
            env.set_command(c)
            last = c
        obs, reward, terminated, _, info = env.step(policy.act(obs))
        record(k, info)
        log["reward"][k] = reward
        if on_step is not None:
            on_step(k, obs, info, terminated)
        if terminated:
            fell, end_stop = bool(info["fell"]), bool(info["slide_end_stop"])
            break
    out = {key: v[: k + 1].copy() for key, v in log.items()}
    out["fell"] = np.array(fell)
    out["end_stop"] = np.array(end_stop)
    out["terminated"] = np.array(terminated)
    return out


@dataclass(frozen=True)
class Episode:
    """One episode for :func:`run_batched`: what :func:`run_episode` is given, as data.

    ``policy`` names the policy (the ``make_policy`` argument of :func:`run_batched`, which builds one object per
    robot slot and name); ``params`` / ``noise`` the simulated robot (None: the vector env's nominal robot and
    sensor noise); ``push`` an optional ``(k, impulse, duration)``: after step ``k`` the body is pushed with
    ``impulse`` (N s, world [x, y] or [x, y, z]) spread over ``duration`` s, acting from step ``k + 1`` on (what
    :func:`run_episode`'s hook does calling ``env.push`` at step ``k``)."""

    policy: Hashable
    scenario: Scenario
    seed: int
    params: RobotParams | None = None
    noise: SensorNoise | None = None
    push: tuple[int, tuple[float, ...], float] | None = None


#: A program for :func:`run_batched`: a generator that yields lists of episodes (run concurrently, each on its own
#: robot) and is sent their logs (in the same order), until it returns its result. A plain episode is the program
#: ``[episode]`` -> its log; a search (the push test) yields its next trials after seeing the last ones.
Program = Generator[list[Episode], list[dict[str, np.ndarray]], Any]


def run_episodes(env: OddVectorEnv, episodes: Sequence[Episode], make_policy: Callable[[Hashable], Acting],
                 progress: Any = None) -> list[dict[str, np.ndarray]]:
    """The logs of ``episodes`` (each as :func:`run_episode` would give it), run together on ``env``'s robots."""

    def one(ep: Episode) -> Program:
        return (yield [ep])[0]

    return run_batched(env, [one(ep) for ep in episodes], make_policy, progress)


def run_batched(env: OddVectorEnv, programs: Iterable[Program], make_policy: Callable[[Hashable], Acting],
                progress: Any = None) -> list[Any]:
    """Run ``programs`` (:data:`Program`) on the robots of ``env``; return their results in order.

    Every robot slot takes the next waiting episode when its last one ended (its schedule done, or terminated: a
    fall, a slide end stop, an unstable simulation); the episodes of a program that has seen its last batch of logs
    go first, then the next program's (so give the longest first). A slot with nothing to run idles (zero action,
    not logged). Episode ``e`` on slot ``r``: ``env.set_robot(r, e.params, e.noise)``, a reset of robot ``r`` with
    ``e.seed`` and the scenario's start (command, d0, yaw0, zero pitch), ``reset()`` of the slot's own policy
    object for ``e.policy`` (``make_policy(e.policy)``, one per slot and name) or, where that policy has
    ``batch(n)`` (:class:`Acting`), ``reset([r])`` of the one object for all slots, then per step the scenario's
    command (``env.set_command``) and the push (``env.push``) as :func:`run_episode` sets them. ``env`` must not
    truncate episodes (``max_episode_steps=None``); it is switched to ``SAME_STEP`` autoreset (an idle robot that
    falls is reset by the env).
    ``progress``: a tqdm-like object, ``update(1)`` per finished program."""
    if env.max_episode_steps is not None:
        raise ValueError("run_batched needs an env without a time limit (OddVectorEnv(..., max_episode_steps=None))")
    env.set_autoreset_mode("SameStep")  # gymnasium.vector.AutoresetMode.SAME_STEP
    n = env.num_envs
    source = enumerate(programs)
    results: dict[int, Any] = {}
    waiting: deque[tuple[int, int]] = deque()  # (program, its episode index) ready to run
    state: dict[int, tuple[Program, list[Episode], list[Any], int]] = {}  # program -> (gen, batch, logs, left)
    slot_job: list[tuple[int, int] | None] = [None] * n
    slot_policies: list[dict[Hashable, Acting]] = [{} for _ in range(n)]
    groups: dict[Hashable, Any] = {}  # policy name -> its batch(n) object, or None: one object per slot
    group_of = np.full(n, -1, dtype=np.int64)  # the index in groups of the slot's policy name (-1: idle)
    policy: list[Acting | None] = [None] * n  # the slot's own object (None: idle, or acting through a group)
    cmds: list[np.ndarray] = [np.zeros((0, 4))] * n
    changes: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * n  # steps k before which the command changes
    change_i = np.zeros(n, dtype=np.int64)
    next_change = np.full(n, -1, dtype=np.int64)
    push_k = np.full(n, -1, dtype=np.int64)
    pushes: list[tuple[int, tuple[float, ...], float] | None] = [None] * n
    k = np.zeros(n, dtype=np.int64)  # steps taken in the slot's episode
    length = np.zeros(n, dtype=np.int64)  # steps of the slot's episode
    active = np.zeros(n, dtype=np.bool_)
    buf: dict[str, np.ndarray] = {}
    actions = np.zeros((n, 4))
    obs = np.zeros((n, layout.OBS_SIZE), dtype=np.float32)

    def advance(p: int, gen: Program, logs: list[Any] | None) -> None:
        """Send ``logs`` to program ``p`` (start it when None); queue its next batch, or store its result."""
        try:
            batch = next(gen) if logs is None else gen.send(logs)
        except StopIteration as stop:
            results[p] = stop.value
            if progress is not None:
                progress.update(1)
            return
        batch = list(batch)
        if not batch:
            raise ValueError(f"program {p} yielded no episodes")
        state[p] = (gen, batch, [None] * len(batch), len(batch))
        waiting.extendleft((p, i) for i in reversed(range(len(batch))))

    def grow(steps: int) -> None:
        """Log buffers of at least ``steps + 1`` rows per slot."""
        have = next(iter(buf.values())).shape[1] if buf else 0
        if steps + 1 <= have:
            return
        rows = max(steps + 1, 2 * have)
        for key, w in _WIDTH.items():
            new = np.zeros((n, rows) if w == 1 else (n, rows, w))
            if have:
                new[:, :have] = buf[key]
            buf[key] = new

    def start(r: int) -> bool:
        """Start the next waiting episode on slot ``r``; False when none is left."""
        while not waiting:
            nxt = next(source, None)
            if nxt is None:
                return False
            advance(nxt[0], nxt[1], None)
        p, i = waiting.popleft()
        ep = state[p][1][i]
        c = ep.scenario.step_commands(env.dt)
        env.set_robot(r, ep.params if ep.params is not None else env.nominal,
                      ep.noise if ep.noise is not None else env.nominal_noise)
        seeds: list[int | None] = [None] * n
        seeds[r] = int(ep.seed)
        mask = np.zeros(n, dtype=np.bool_)
        mask[r] = True
        o, info = env.reset(seed=seeds, options={"command": c[0], "d": ep.scenario.d0, "yaw": ep.scenario.yaw0,
                                                 "pitch": 0.0, "reset_mask": mask})
        obs[r] = o[r]
        if ep.policy not in groups:
            first = make_policy(ep.policy)
            batch = getattr(first, "batch", None)
            groups[ep.policy] = batch(n) if callable(batch) else None
            if groups[ep.policy] is None:
                slot_policies[r][ep.policy] = first
        group = groups[ep.policy]
        if group is not None:
            group.reset(np.array([r]))
        else:
            pol = slot_policies[r].get(ep.policy)
            if pol is None:
                pol = slot_policies[r][ep.policy] = make_policy(ep.policy)
            pol.reset()
            policy[r] = pol
        group_of[r] = list(groups).index(ep.policy)
        grow(len(c))
        for key, src in _INFO_OF.items():
            buf[key][r, 0] = info[src][r]
        buf["reward"][r, 0] = 0.0
        changed = np.flatnonzero(np.any(c[1:] != c[:-1], axis=1)) + 2  # the step k whose command differs
        cmds[r], changes[r], change_i[r] = c, changed, 0
        next_change[r] = changed[0] if changed.size else -1
        pushes[r] = ep.push
        push_k[r] = ep.push[0] if ep.push is not None else -1
        if push_k[r] == 0:  # run_episode's hook at the reset
            env.push(r, ep.push[1], ep.push[2])  # type: ignore[index]
        k[r], length[r], active[r] = 0, len(c), True
        slot_job[r] = (p, i)
        return True

    def finish(r: int, terminated: bool, fell: bool, end_stop: bool) -> None:
        p, i = slot_job[r]  # type: ignore[misc]
        m = int(k[r]) + 1
        log = {key: buf[key][r, :m].copy() for key in LOG_KEYS}
        log["fell"], log["end_stop"], log["terminated"] = np.array(fell), np.array(end_stop), np.array(terminated)
        gen, batch, logs, left = state[p]
        logs[i] = log
        active[r], policy[r], slot_job[r], group_of[r] = False, None, None, -1
        if left > 1:
            state[p] = (gen, batch, logs, left - 1)
        else:
            del state[p]
            advance(p, gen, logs)

    for r in range(n):
        if not start(r):
            break
    while active.any():
        rows = np.flatnonzero(active)
        k1 = k + 1
        for r in np.flatnonzero(active & (next_change == k1)).tolist():
            env.set_command(r, cmds[r][k1[r] - 1])
            change_i[r] += 1
            ch = changes[r]
            next_change[r] = ch[change_i[r]] if change_i[r] < ch.size else -1
        actions[:] = 0.0
        for g, group in enumerate(groups.values()):
            if group is not None:
                mine = np.flatnonzero(active & (group_of == g))
                if mine.size:
                    rows_of = getattr(group, "act_rows", None)  # a batch that can act for some rows only
                    if rows_of is not None:
                        actions[mine] = rows_of(obs, mine)
                    else:
                        actions[mine] = group.act_batch(obs)[mine]  # every row computed: rows are independent
        for r in rows.tolist():
            pol = policy[r]
            if pol is not None:
                actions[r] = pol.act(obs[r])
        obs, reward, terminated, _, infos = env.step(actions)  # a fresh array: the policies may keep their rows
        k[rows] += 1
        kr = k[rows]
        for key, src in _INFO_OF.items():
            buf[key][rows, kr] = infos[src][rows]
        buf["reward"][rows, kr] = reward[rows]
        done = active & (terminated | (k == length))
        for r in np.flatnonzero(active & ~done & (push_k == k)).tolist():
            _, impulse, duration = pushes[r]  # type: ignore[misc]
            env.push(r, impulse, duration)
        ended = np.flatnonzero(done)
        for r in ended.tolist():
            finish(r, bool(terminated[r]), bool(infos["fell"][r]), bool(infos["slide_end_stop"][r]))
        for r in ended.tolist():
            start(r)
    return [results[p] for p in range(len(results))]


def _init_worker() -> None:
    odd_gym.use_headless_gl()
    # One thread per worker: the pool is the parallelism.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def parallel_map(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 2, progress: Any = None) -> list:
    """``[fn(x) for x in items]`` on a ``workers``-process pool (spawned; each worker builds its own envs), in
    order. ``progress``: a tqdm-like object with ``update(n)``, or None. ``workers <= 1`` runs inline."""
    items = list(items)
    out: list[Any] = [None] * len(items)
    if workers <= 1 or len(items) <= 1:
        for i, x in enumerate(items):
            out[i] = fn(x)
            if progress is not None:
                progress.update(1)
        return out
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker) as pool:
        futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
        for fut in as_completed(futures):
            out[futures[fut]] = fut.result()
            if progress is not None:
                progress.update(1)
    return out
