"""A command path that delays every action: :class:`DelayedActions`.

A policy on a real robot does not act at once: the computer, its CAN adapter and the ESCs add a delay between the
observation a decision is made on and the moment the wheels get its command. ``DelayedActions(policy, k)`` applies
each action ``k`` control periods late (zeros before the first ones arrive), and -- as the robot runtime and the
training env record it -- gives the policy the action it *commanded* last as the observation's ``prev_action``, not
the one the wheels got. The training env's action latency (``env.randomization.action_latency_p``, one control
period on a share of the robots, :mod:`train.vec_train`) is the same rule; the benchmark runs it with
``--action-latency K``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from odd_gym import layout

_PREV = layout.OBS_SLICES["prev_action"]


class DelayedActions:
    """``policy`` behind a command path ``steps`` control periods long (``steps`` >= 1)."""

    def __init__(self, policy, steps: int) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise ValueError(f"action latency must be a whole number of control periods >= 1, got {steps!r}")
        self.policy = policy
        self.steps = int(steps)
        self.dt = policy.dt
        self.action_mode = policy.action_mode
        self.obs_version = policy.obs_version
        self.balancer = False  # a delayed controller is not the runtime's trusted fallback
        self.reset()

    def reset(self) -> None:
        self.policy.reset()
        self._queue: deque[np.ndarray] = deque(np.zeros(4) for _ in range(self.steps))
        self._last = np.zeros(4)

    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = np.array(observation, dtype=np.float64)
        obs[_PREV] = self._last
        a = np.asarray(self.policy.act(obs), dtype=np.float64).copy()
        self._last = a
        self._queue.append(a)
        return self._queue.popleft()


__all__ = ["DelayedActions"]
