"""The simulated robot on a stand: the wheels-off-the-ground bring-up and identification runs in simulation.

:class:`StandRobot` is :class:`simrobot.SimRobot` held ``lift`` above its resting pose for the whole run
(the operator's hold is never released), so the wheels spin free in the air, as on the real robot's stand (the
first step of the bring-up in docs/deploy.md, and the ``wheels_off`` excitation run of :mod:`policies.excitation`).
:func:`simrobot.harness.run_stand` runs the robot runtime against it in virtual time (the one harness,
:func:`simrobot.harness.run_virtual`, with this robot).

Imports MuJoCo (through the simulated robot); the robot runtime never imports this module.
"""

from __future__ import annotations

import can

from odd_gym.params import RobotParams
from simrobot.robot import SimRobot

#: m: how far the stand lifts the robot (the wheels clear the floor by this, the suspension unloaded).
STAND_LIFT = 0.05


class StandRobot(SimRobot):
    """:class:`SimRobot` held ``lift`` (m) above its resting pose for the whole run: wheels in the air."""

    def __init__(self, bus: can.BusABC, params: RobotParams | None = None, *, lift: float = STAND_LIFT,
                 **kw) -> None:
        self.lift = float(lift)
        kw.setdefault("hold", True)
        super().__init__(bus, params, **kw)

    def _set_initial_state(self, d: float, pitch: float) -> None:
        super()._set_initial_state(d, pitch)
        self.qpos[self.index.root_qpos + 2] += self.lift
        self.forward()

    def _apply_commands(self, t: float) -> None:
        super()._apply_commands(t)
        self.held = True  # the stand holds it: currents never release it
