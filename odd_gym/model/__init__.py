"""The ODD robot as a MuJoCo model, built from :class:`~odd_gym.params.RobotParams`.

``build_model(params, contact="virtual" | "rollers", timestep=None, solver=None) -> mujoco.MjModel`` (``solver``: the
contact-solver settings by physics version, :mod:`odd_gym.model.solver`) and
``ModelIndex.from_model(model)`` (addresses and ids the env needs, so nothing is hard-coded there).
"""

from __future__ import annotations

from odd_gym.model.builder import CONTACT_MODELS, DEFAULT_TIMESTEP, build_model, build_spec
from odd_gym.model.index import ModelIndex
from odd_gym.model.solver import DEFAULT_SOLVER, SOLVERS, SolverSettings, solver_settings

__all__ = ["CONTACT_MODELS", "DEFAULT_SOLVER", "DEFAULT_TIMESTEP", "SOLVERS", "ModelIndex", "SolverSettings",
           "build_model", "build_spec", "solver_settings"]
