"""The command path's delay (policies.latency.DelayedActions, the benchmark's --action-latency): each action reaches
the wheels k control periods late, zeros before; the policy sees what it commanded last as prev_action (as the
training env and the runtime record it); the batched benchmark gives the single env's numbers with it too."""

from __future__ import annotations

import numpy as np
import pytest

from eval.runner import RunSpec, run_jobs, run_program, run_spec
from odd_gym import layout
from odd_gym.tasks import scenarios as sc
from policies.latency import DelayedActions

PREV = layout.OBS_SLICES["prev_action"]


class _Counter:
    dt, action_mode, obs_version = 0.005, "speed", layout.OBS_VERSION

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(obs[PREV]))
        self.k += 1
        return np.full(4, self.k / 10)


@pytest.mark.parametrize("k", [1, 3])
def test_actions_arrive_k_periods_late_and_prev_action_is_the_commanded(k: int) -> None:
    inner = _Counter()
    pol = DelayedActions(inner, k)
    obs = np.zeros(layout.OBS_SIZE)
    obs[PREV] = 0.99  # what the env saw applied: the policy is told what it commanded instead
    out = [pol.act(obs)[0] for _ in range(6)]
    assert out == pytest.approx([0.0] * k + [(i + 1) / 10 for i in range(6 - k)])
    assert [s[0] for s in inner.seen] == pytest.approx([0.0] + [(i + 1) / 10 for i in range(5)])
    pol.reset()
    assert pol.act(obs)[0] == 0.0 and not pol.balancer


@pytest.mark.parametrize("bad", [0, -1, 1.0, True, "1"])
def test_refuses_what_is_no_whole_delay(bad) -> None:
    with pytest.raises(ValueError, match="whole number"):
        DelayedActions(_Counter(), bad)


def test_batched_equals_single_env_with_latency_and_latency_changes_the_run() -> None:
    stand = sc.SCENARIOS["stand"]
    specs = [RunSpec("pid", stand, 0, latency=2), RunSpec("pid", stand, 0)]
    batched = run_jobs(specs, lambda j, dt: run_program(j, dt), workers=1, slots=2)
    single = run_spec(specs[0])
    np.testing.assert_equal(batched[0].metrics, single.metrics)  # NaN == NaN here
    assert batched[0].metrics["rmse_xdot"] != batched[1].metrics["rmse_xdot"]
