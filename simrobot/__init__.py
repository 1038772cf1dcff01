"""The simulated ODD robot on a CAN bus: the batched plant (:mod:`odd_gym.plant`) behind the frames of four C620 ESCs
and the STM32 board (``deploy/protocol.py``), for the robot runtime to run against.

This package imports MuJoCo; the robot runtime (``deploy/``) never imports it except to start a simulated robot
(``python -m deploy --sim``, the fault suite, the runtime benchmark). ``python -m simrobot`` runs the robot as its
own process.
"""

from simrobot.robot import (
    CommandScript,
    Latency,
    SimRobot,
    constant_command,
    make_script,
    run_virtual,
    scenario_command,
)

__all__ = ["CommandScript", "Latency", "SimRobot", "constant_command", "make_script", "run_virtual",
           "scenario_command"]
