"""Record a policy's closed-loop actions for a replay test (``tests/data/learned_actions.npz``).

``python tools/record_policy_actions.py [--policy learned] [--out tests/data/learned_actions.npz]`` runs two episodes
of 500 steps (2.5 s each) on the nominal robot with onnxruntime and saves every observation, the action the policy
gave and the episode index: a stand with a 12 N s push along +y at step 150, and a drive of all four commands
([0.4 m/s, 0.15 m/s, 0.5 rad/s, 0.03 m/s]) with a 10 N s push along +x at step 150. The replay test feeds the
observations back and asks for the same actions from both runtimes, so a change of the graph, of the action map or of
the state the policy keeps shows. Run it after shipping a new policy file, and commit the file it writes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import policies
from odd_gym.env import OddEnv

EPISODES = (
    # (reset seed, command [xdot_B, ydot_B, phidot_B, ddot], push impulse in world [x, y] (N s))
    (0, [0.0, 0.0, 0.0, 0.0], [0.0, 12.0]),
    (1, [0.4, 0.15, 0.5, 0.03], [10.0, 0.0]),
)
STEPS, PUSH_STEP, PUSH_S = 500, 150, 0.02


def record(policy: str) -> dict[str, np.ndarray]:
    obs_l, act_l, ep_l = [], [], []
    for e, (seed, command, push) in enumerate(EPISODES):
        env = OddEnv()
        pol = policies.make(policy, env)
        obs, _ = env.reset(seed=seed, options={"command": np.zeros(4), "pitch": 0.0})
        env.set_command(np.asarray(command, dtype=float))
        pol.reset()
        for k in range(STEPS):
            if k == PUSH_STEP:
                env.push(np.asarray(push, dtype=float), PUSH_S)
            a = pol.act(obs)
            obs_l.append(obs.copy())
            act_l.append(np.asarray(a, dtype=np.float32).copy())
            ep_l.append(e)
            obs, _, terminated, _, _ = env.step(a)
            if terminated:
                raise RuntimeError(f"episode {e} ended at step {k}: the policy fell; record another sequence")
        env.close()
    return {"obs": np.array(obs_l, dtype=np.float32), "action": np.array(act_l, dtype=np.float32),
            "episode": np.array(ep_l, dtype=np.int64)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="learned", help="a policies.make name or a policy file (default learned)")
    ap.add_argument("--out", type=Path, default=Path("tests/data/learned_actions.npz"))
    a = ap.parse_args(argv)
    rec = record(a.policy)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(a.out, **rec)
    print(f"wrote {a.out}: {len(rec['obs'])} steps of {len(EPISODES)} episodes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
