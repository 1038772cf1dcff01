"""The speed benchmark runs and reports its rows (a smoke test: it asserts no speed)."""

from __future__ import annotations

import numpy as np
import pytest

from eval.speed import act_cost, breakdown, main, record_pid, vector_steps_per_second
from odd_gym.vector_env import OddVectorEnv


def test_breakdown_parts_add_up():
    b = breakdown(1, 200)
    assert b["physics (mj_step)"] > 0 and b["total"] > 0
    parts = sum(v for k, v in b.items() if k != "total")
    assert abs(parts - b["total"]) < 1e-6


def test_replayed_pid_actions_keep_the_vector_env_balancing():
    """Robot i replays the PID actions recorded on a single env seeded i: it follows the same trajectory."""
    acts = np.stack([record_pid(60, seed=s) for s in range(2)], axis=1)
    v = OddVectorEnv(2)
    assert vector_steps_per_second(v, acts, seed=0, options={"command": [0, 0, 0, 0], "pitch": 0.0}) > 0
    assert not v.task.fell.any()


def test_act_cost_of_the_lqr_and_the_pid():
    cost = act_cost(n=50, rounds=1)
    assert set(cost) == {"lqr", "pid"} and all(0 < med <= p99 for med, p99 in cost.values())


@pytest.mark.integration
def test_main_prints_the_table(capsys):
    main(["--steps", "40", "--rollers-steps", "10", "--envs", "2", "--vec-steps", "20", "--rounds", "1",
          "--ppo-updates", "0", "--backends"])
    out = capsys.readouterr().out
    for label in ("Hopper-v5, random", "ODD-v1 one env, random", "ODD-v1 one env, balancing", "x Hopper",
                  "its mj_steps alone", "physics limit", "vector env 2 robots, balancing", "mujoco.rollout, nstep 1",
                  "breakdown, one env"):
        assert label in out
