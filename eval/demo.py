"""A short demo of ``ODD-v0``: a policy follows one of the benchmark's scenarios (:mod:`odd_gym.tasks.scenarios`).

``python -m eval.demo [--scenario NAME] [--policy pid] [--out DIR]`` writes ``DIR/demo.png`` (commanded vs
true body velocity, spacing and pitch over time; path of B, L and R) and ``DIR/frame.png`` (a rendered frame
at the end), and prints a summary.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import odd_gym
import policies
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import get

#: The fields of the episode's log (:mod:`odd_gym.tasks.metrics`) the demo plots and returns.
SIGNALS = ("t", "command", "velocity", "d", "pitch", "B", "L", "R", "current")


def run(out: Path, scenario: str = "g_d_change_turn", policy_name: str = "pid", seed: int = 0,
        contact: str = "virtual") -> dict[str, Any]:
    """Run one scenario with one policy; plot and return the logged :data:`SIGNALS` (one row per policy step, the
    reset left out), ``fell`` (the episode ended early) and ``title``."""
    odd_gym.use_headless_gl()
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo loads after use_headless_gl(): it reads MUJOCO_GL once)

    sc = get(scenario)[0]
    env = OddEnv(contact=contact, render_mode="rgb_array", width=640, height=480)
    ended: list[bool] = []
    try:
        log = run_episode(env, policies.make(policy_name, env), sc, seed,
                          lambda _k, _obs, _info, terminated: ended.append(terminated))
        frame = env.render()
    finally:
        env.close()
    data: dict[str, Any] = {k: log[k][1:] for k in SIGNALS}
    data["fell"] = np.array(ended[-1])
    data["title"] = f"{policy_name}, {sc.title}"
    _plot(data, frame, out)
    return data


def _plot(data: dict[str, np.ndarray], frame: np.ndarray | None, out: Path) -> None:
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    out.mkdir(parents=True, exist_ok=True)
    t = data["t"]
    fig, ax = plt.subplots(3, 2, figsize=(12, 9), constrained_layout=True)
    names = [("xdot_B (m/s)", 0), ("ydot_B (m/s)", 1), ("phidot_B (rad/s)", 2), ("ddot (m/s)", 3)]
    for k, (name, i) in enumerate(names):
        a = ax.flat[k]
        a.plot(t, data["command"][:, i], "k--", label="command")
        a.plot(t, data["velocity"][:, i], label="true")
        a.set_ylabel(name)
        a.legend(loc="upper right")
    a = ax.flat[4]
    a.plot(t, data["d"], label="d (m)")
    a.plot(t, data["pitch"], label="pitch (rad)")
    a.set_xlabel("t (s)")
    a.legend()
    a = ax.flat[5]
    for key, style in (("B", "k-"), ("L", "b-"), ("R", "r-")):
        a.plot(data[key][:, 0], data[key][:, 1], style, label=key)
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("x_E (m)")
    a.set_ylabel("y_E (m)")
    a.legend()
    fig.suptitle(f"ODD-v0, {data['title']}" + ("  (FELL)" if bool(data["fell"]) else ""))
    fig.savefig(out / "demo.png", dpi=90)
    plt.close(fig)
    if frame is not None:
        plt.imsave(out / "frame.png", frame)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--scenario", default="g_d_change_turn", help="a name from odd_gym.tasks.scenarios")
    parser.add_argument("--policy", default="pid", help="a name or file for policies.make")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    args = parser.parse_args(argv)
    data = run(args.out, args.scenario, args.policy, args.seed, args.contact)
    err = data["velocity"] - data["command"]
    rmse = np.sqrt(np.mean(err**2, axis=0))
    print(f"simulated {data['t'][-1]:.1f} s, fell: {bool(data['fell'])}")
    print("tracking RMSE  xdot {:.3f} m/s  ydot {:.3f} m/s  phidot {:.3f} rad/s  ddot {:.3f} m/s".format(*rmse))
    print(f"pitch RMS {np.sqrt(np.mean(data['pitch'] ** 2)):.4f} rad, peak |current| "
          f"{np.max(np.abs(data['current'])):.1f} A")
    print(f"wrote {args.out / 'demo.png'} and {args.out / 'frame.png'}")


if __name__ == "__main__":
    main()
