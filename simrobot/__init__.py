"""The simulation side of the deployment: the simulated ODD robot on a CAN bus -- the batched plant
(:mod:`odd_gym.plant`) behind the frames of four C620 ESCs and the STM32 board (``deploy/protocol.py``) -- and
everything that runs the robot runtime against it. It may import ``deploy``; ``deploy`` never imports it.

* :mod:`simrobot.robot` -- :class:`SimRobot`; ``python -m simrobot`` runs it as its own process.
* :mod:`simrobot.stand` -- :class:`~simrobot.stand.StandRobot`, the robot on its stand (wheels in the air).
* :mod:`simrobot.harness` -- :func:`run_virtual` / :func:`run_stand`: the runtime against a simulated robot in
  deterministic virtual time (tests, fault suite, benchmark, identification round trip).
* :mod:`simrobot.run` -- ``python -m simrobot.run``: the robot runtime's command line against the simulated robot
  (real clock with the robot in its own process or a thread, or virtual time).
* :mod:`simrobot.process` / :mod:`simrobot.pipe_bus` -- the robot's process and the bus to it.
* :mod:`simrobot.fault_suite` -- ``python -m simrobot.fault_suite``: every fault class and its reaction.
* :mod:`simrobot.bench` -- ``python -m simrobot.bench``: the deployment's real-clock goal figures.

The names below load on first use, so ``simrobot.run``, ``simrobot.process`` and ``simrobot.pipe_bus`` import
without MuJoCo (``python -m simrobot.run`` then says which extra to install).
"""

from __future__ import annotations

import importlib
from typing import Any

_HOME = {
    "CommandScript": "simrobot.robot", "Latency": "simrobot.robot", "SimRobot": "simrobot.robot",
    "constant_command": "simrobot.robot", "make_script": "simrobot.robot", "parse_command": "simrobot.robot",
    "scenario_command": "simrobot.robot", "StandRobot": "simrobot.stand", "run_virtual": "simrobot.harness",
    "run_stand": "simrobot.harness",
}

__all__ = sorted(_HOME)


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'simrobot' has no attribute {name!r}")
    return getattr(importlib.import_module(home), name)
