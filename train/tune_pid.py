"""Systematic gain search for the cascade PID on *training* scenarios (never the benchmark's).

The search is a cross-entropy method in log-gain space: each generation samples ``--population`` gain sets
around the current mean, scores each on the same ``--episodes`` ODD-v0 episodes (random commands and random
pushes, seeds 10_000 + k: disjoint from the benchmark's seeds), and moves the mean and spread to the best
``--elite``. Common random numbers (the same seeds for every candidate) make the comparison paired.

Cost of one episode (lower is better)::

    rmse(xdot)/0.1 + rmse(ydot)/0.1 + rmse(phidot)/0.2 + rmse(ddot)/0.02 + rms(pitch)/0.05
    + 30 * (1 - fraction of the episode survived)

``python -m train.tune_pid --out runs/pid_tune`` writes ``gains.yaml`` (copy it to
``policies/pid_gains.yaml`` to ship it), ``history.csv`` and ``search.png``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from odd_gym.env import OddEnv
from policies.pid import CascadePid, PidGains

#: (loop, field) pairs the search tunes; limits stay as designed.
TUNED = (
    ("balance", "kp"), ("balance", "kd"), ("balance", "kp_v"), ("balance", "ki_v"),
    ("steering", "kp"), ("steering", "kp_v"), ("steering", "ki_v"),
    ("distance", "kp"), ("distance", "kp_v"), ("distance", "ki_v"),
)
SEED_BASE = 10_000
EPISODE_STEPS = 1600  # 8 s at 200 Hz


def gains_to_vector(g: PidGains) -> np.ndarray:
    return np.array([getattr(getattr(g, loop), name) for loop, name in TUNED])


def vector_to_gains(x: np.ndarray, base: PidGains) -> PidGains:
    loops = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    for (loop, name), value in zip(TUNED, x, strict=True):
        loops[loop] = dataclasses.replace(loops[loop], **{name: float(value)})
    return PidGains(**loops)


def episode_cost(env, gains: PidGains, seed: int) -> float:
    """Cost of one training episode (see the module docstring)."""
    pid = CascadePid(env.params, env.dt, gains)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 7)
    push_step = int(rng.integers(300, EPISODE_STEPS - 300)) if seed % 2 else -1
    angle = rng.uniform(0, 2 * np.pi)
    sq = np.zeros(5)
    n = 0
    for k in range(EPISODE_STEPS):
        if k == push_step:
            env.push(3.0 * np.array([np.cos(angle), np.sin(angle)]))
        obs, _, terminated, _, info = env.step(pid.act(obs))
        e = info["body_velocity"] - info["command"]
        sq[:4] += e * e
        sq[4] += info["pitch"] ** 2
        n += 1
        if terminated:
            break
    rms = np.sqrt(sq / n)
    cost = rms[0] / 0.1 + rms[1] / 0.1 + rms[2] / 0.2 + rms[3] / 0.02 + rms[4] / 0.05
    return float(cost + 30.0 * (1.0 - n / EPISODE_STEPS))


_ENV = None


def _score(args: tuple[np.ndarray, int]) -> float:
    global _ENV
    x, episodes = args
    if _ENV is None:
        _ENV = OddEnv()
    gains = vector_to_gains(x, PidGains())
    return float(np.mean([episode_cost(_ENV, gains, SEED_BASE + k) for k in range(episodes)]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/pid_tune"))
    parser.add_argument("--generations", type=int, default=12)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--elite", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--sigma", type=float, default=0.5, help="initial spread of log-gains")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    rng = np.random.default_rng(args.seed)
    mean = np.log(gains_to_vector(PidGains()))
    sigma = np.full_like(mean, args.sigma)
    best_x, best_cost = np.exp(mean), np.inf
    history = []
    t0 = time.time()
    with mp.get_context("fork").Pool(args.workers) as pool:
        start_cost = pool.map(_score, [(np.exp(mean), args.episodes)])[0]
        history.append((0, time.time() - t0, start_cost, start_cost, *np.exp(mean)))
        bar = tqdm(range(1, args.generations + 1), desc="PID search", unit="gen")
        for gen in bar:
            cand = mean + sigma * rng.standard_normal((args.population, mean.size))
            cand[0] = mean  # keep the current mean in the race
            costs = np.array(pool.map(_score, [(np.exp(c), args.episodes) for c in cand]))
            order = np.argsort(costs)
            elite = cand[order[: args.elite]]
            mean = elite.mean(axis=0)
            sigma = np.maximum(0.7 * sigma + 0.3 * elite.std(axis=0), 0.03)
            if costs[order[0]] < best_cost:
                best_cost, best_x = float(costs[order[0]]), np.exp(cand[order[0]])
            history.append((gen, time.time() - t0, float(costs[order[0]]), float(np.median(costs)), *np.exp(mean)))
            bar.set_postfix(best=f"{best_cost:.3f}", gen_best=f"{costs[order[0]]:.3f}")

    gains = vector_to_gains(best_x, PidGains())
    doc = {
        "searched": {
            "method": "cross-entropy method in log-gain space",
            "generations": args.generations, "population": args.population, "elite": args.elite,
            "episodes": args.episodes, "seed": args.seed, "seeds": f"{SEED_BASE}..{SEED_BASE + args.episodes - 1}",
            "start_cost": float(start_cost), "best_cost": best_cost, "wall_clock_s": round(time.time() - t0, 1),
        },
        **{f.name: dataclasses.asdict(getattr(gains, f.name)) for f in dataclasses.fields(gains)},
    }
    (args.out / "gains.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    names = [f"{loop}.{name}" for loop, name in TUNED]
    with open(args.out / "history.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["generation", "wall_s", "gen_best_cost", "gen_median_cost", *[f"mean_{n}" for n in names]])
        w.writerows(history)
    _plot(history, args.out / "search.png")
    print(f"start cost {start_cost:.3f} -> best {best_cost:.3f}; wrote {args.out / 'gains.yaml'}")


def _plot(history: list[tuple], path: Path) -> None:
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    h = np.array(history, dtype=float)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    ax.plot(h[:, 0], h[:, 2], "o-", label="generation best")
    ax.plot(h[:, 0], h[:, 3], "s--", label="generation median")
    ax.set_xlabel("generation")
    ax.set_ylabel("training cost (lower is better)")
    ax.set_yscale("log")
    ax.legend()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()

