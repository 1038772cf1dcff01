"""ODD-v1's reward (:class:`odd_gym.config.MeasuredReward`), recomputed here from the env's own ground truth by an
independent route (numpy on ``info``, the formula of docs/reward.md written out), and the ranking check's analysis
on synthetic runs. The ranking itself over real controllers is ``python -m eval.reward_check`` (minutes)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import odd_gym  # noqa: F401  (registers the ids)
import policies
from eval import reward_check
from eval.ablation import summarise
from odd_gym.config import ConfigError, EnvConfig, MeasuredReward

SCALE = np.array([0.25, 0.04, 0.1, 0.02])  # m/s, m/s, rad/s, m/s: docs/reward.md
DELTA, P_REF, MARGIN, FALL = 3.0, 20.0, 0.02, 400.0


def _huber(x: np.ndarray) -> np.ndarray:
    a = np.abs(x)
    return np.where(a < DELTA, a * a / (2 * DELTA), a - DELTA / 2)


def _expected(info: dict, p) -> float:
    e = (np.asarray(info["body_velocity"]) - np.asarray(info["command"])) / SCALE
    i, w = np.asarray(info["wheel_currents"]), np.asarray(info["wheel_speeds"])
    power = max(float(np.sum((p.phase_resistance * i + p.back_emf_constant * w) * i)), 0.0)
    gap = min(info["d"] - p.d_min, p.d_max - info["d"])
    m = min(max(0.0, 1.0 - gap / MARGIN), 1.0)
    r = 5.0 - 0.25 * float(np.sum(_huber(e))) - 0.1 * power / P_REF - m * m
    return r - (FALL if (info["fell"] or info["slide_end_stop"]) else 0.0)


def test_v1_reward_is_the_documented_formula_on_a_pid_run():
    env = gym.make("ODD-v1").unwrapped
    pid = policies.make("pid", env)
    obs, _ = env.reset(seed=3, options={"command": [0.4, -0.1, 0.6, 0.03], "d": 0.3, "pitch": 0.0, "yaw": 0.0})
    got, want = [], []
    for k in range(400):
        if k == 200:
            env.set_command([-0.5, 0.2, -0.8, -0.03])  # a step: errors well into Huber's linear part
        obs, r, term, _, info = env.step(pid.act(obs))
        got.append(r)
        want.append(_expected(info, env.params))
        assert r == pytest.approx(sum(info["reward_terms"].values()), rel=1e-12, abs=1e-12)
        assert not term
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert min(got) < 4.9 < max(got) <= 5.0  # the step's transient costs; standing costs almost nothing
    env.close()


def test_v1_a_fall_costs_its_one_off_penalty_on_the_last_step():
    env = gym.make("ODD-v1", action_mode="current").unwrapped
    env.reset(seed=0, options={"command": np.zeros(4), "d": 0.32, "pitch": 0.2, "yaw": 0.0})
    for _ in range(400):
        _, r, term, _, info = env.step(np.zeros(4))
        if term:
            break
    assert term and info["fell"]
    assert info["reward_terms"]["fall"] == -FALL
    assert r == pytest.approx(_expected(info, env.params), rel=1e-9)
    env.close()


def test_v1_end_stop_term_grows_towards_the_stop():
    env = gym.make("ODD-v1").unwrapped
    pid = policies.make("pid", env)
    p = env.params
    vals = {}
    for d0 in (0.5 * (p.d_min + p.d_max), p.d_min + 0.5 * MARGIN):
        obs, _ = env.reset(seed=0, options={"command": np.zeros(4), "d": d0, "pitch": 0.0, "yaw": 0.0})
        _, _, _, _, info = env.step(pid.act(obs))
        vals[d0] = info["reward_terms"]["end_stop"]
    mid, near = vals.values()
    assert mid == 0.0 and -1.0 < near < -0.1
    env.close()


def test_v0_keeps_its_kernel_reward():
    env = gym.make("ODD-v0").unwrapped
    assert env.task.config.reward_kind == "kernels"
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4))
    assert set(info["reward_terms"]) == {"track_lin", "track_yaw", "track_d", "alive", "tilt", "effort",
                                         "action_rate"}
    env.close()


@pytest.mark.parametrize("bad", [{"scale_xdot": 0.0}, {"huber_delta": -1.0}, {"fall": -1.0}, {"energy": -0.1}])
def test_measured_reward_refuses_nonsense(bad):
    with pytest.raises(ConfigError):
        MeasuredReward(**bad)


def test_reward_kind_is_checked_and_read_from_a_dict():
    with pytest.raises(ConfigError, match="reward_kind"):
        EnvConfig(reward_kind="kernel")
    cfg = EnvConfig.from_dict({"measured": {"scale_xdot": 0.3}})
    assert cfg.measured.scale_xdot == 0.3 and cfg.reward_kind == "measured"


def _rows(returns: dict[str, list[float]], scores: dict[str, list[float]]) -> list[dict]:
    """Synthetic runs: every channel's RMSE = the score x the PID's (0.1), so the tracking score is ``scores``."""
    out = []
    for c in returns:
        for k, (ret, sc) in enumerate(zip(returns[c], scores[c], strict=True)):
            row = {"controller": c, "schedule": k, "robot": 0, "return": ret, "failed": False, "energy": 1.0}
            row.update({f"rmse_{ch}": 0.1 * sc for ch in reward_check.COMPONENTS})
            out.append(row)
    return out


def test_analysis_counts_reversed_clear_pairs_and_unseparated_variants():
    scores = {"pid": [1.0] * 4, "pid_speed_x0.5": [1.2, 1.25, 1.22, 1.3], "lqr": [1.1, 1.12, 1.09, 1.11]}
    good = {"pid": [10.0, 11, 12, 13], "pid_speed_x0.5": [5.0, 6, 7, 8], "lqr": [8.0, 9, 10, 11]}
    res = reward_check.analyse(_rows(good, scores))
    assert res["clear_pairs"] == 3 and res["alike"] == 3 and res["spearman"] == pytest.approx(1.0)
    assert reward_check.targets_met(res)
    bad = dict(good, lqr=[4.0, 5, 6, 7])  # lqr now below the worse-tracking variant: one pair reversed
    res = reward_check.analyse(_rows(bad, scores))
    assert res["alike"] == 2 and not reward_check.targets_met(res)
    flat = dict(good, **{"pid_speed_x0.5": [10.5, 10.0, 12.5, 12.0]})  # within the noise of the tuned PID
    res = reward_check.analyse(_rows(flat, scores))
    assert res["separation"]["pid_speed_x0.5"]["clearly_worse"]
    assert not res["separation"]["pid_speed_x0.5"]["separated"] and not reward_check.targets_met(res)


def test_ablation_summarises_groups_over_seeds_from_a_benchmark_folder():
    bench = Path(__file__).resolve().parent.parent / "reports" / "benchmark"
    text = summarise(bench, {"a": ["learned", "learned"], "b": ["lqr"]})
    lines = {ln.split(" | ")[0].strip("| "): ln for ln in text.splitlines() if ln.startswith("| ")}
    assert "+- 0.000" in lines["xdot"]  # two copies of one policy: no spread
    assert ">= 1.5" in lines["push"] and "<= 0.95" in lines["ydot"] and ">= lqr's" in lines["success"]


def test_kernel_weights_need_the_kernel_reward_and_old_configs_read_as_it():
    with pytest.raises(ConfigError, match="reward_kind"):
        EnvConfig(reward=EnvConfig().reward.__class__(track_lin=2.0))  # a v0 weight under ODD-v1's reward: refused
    old = EnvConfig.from_dict({"reward": {"track_lin": 1.5, "effort": 1.0}})  # a config written before ODD-v1
    assert old.reward_kind == "kernels" and old.reward.track_lin == 1.5
