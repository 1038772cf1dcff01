"""The one small protocol every controller implements.

A :class:`Policy` maps the env's observation (:mod:`odd_gym.layout`) to the env's normalised action, at
the control period it declares. It is pure numpy (no MuJoCo, no torch) and carries what it needs (rates,
robot parameters), so the same object runs inside ``ODD-v0`` and inside ``deploy/`` on the robot.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

#: What a ``balancer = True`` class attribute on a policy declares (the robot runtime's fallback must have it,
#: ``deploy.runtime.check_fallback``): a closed-loop controller designed to keep the robot upright from the
#: observation alone -- it follows the operator command it is given and stands still at a zero command (the runtime
#: ramps the command to zero when the fallback takes over). The tuned cascade PID and the LQR declare it; an
#: excitation run (a prescribed schedule in place of the command) and a learned policy declare ``balancer = False``;
#: an object without the attribute is no balancer either.
BALANCER_DOC = "closed-loop controller that keeps the robot upright and stands still at a zero command"


@runtime_checkable
class Policy(Protocol):
    """A controller for ``ODD-v0`` and the robot runtime."""

    #: s: the control period the policy was designed or trained for.
    dt: float
    #: "speed" (normalised wheel-speed targets) or "current" (normalised C620 currents).
    action_mode: str
    #: ``odd_gym.layout.OBS_VERSION`` of the observations it expects.
    obs_version: str

    def reset(self) -> None:
        """Clear internal state (integrators, filters) before an episode / after arming."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Return the normalised action (shape (4,), in [-1, 1]) for one observation (shape (OBS_SIZE,))."""
        ...
