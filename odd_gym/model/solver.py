"""Contact-solver settings of the two contact models, by physics version (``"v1"`` the default, ``"v0"`` the first
release's): what MuJoCo's constraint solver is told, not a property of the robot.

* ``v0`` -- the settings of ODD-v0 (0.1.0, and every version before v1): pyramidal friction cones,
  ``impratio = 1.5 (mu_f / mu)^2``, no noslip pass. Its virtual wheels creep along their driven direction under a
  steady load (-8.5 % of ddot at 10 mm/s: the soft contacts' regularisation) and, while they slide along their free
  direction, by up to ``mu_f / mu`` (1.7 %) of that sliding speed (a pyramidal cone makes the free direction's
  friction and the driven direction's traction share one budget ``|f1| / mu_f + |f2| / mu <= N``: docs/model.md,
  "Creep").
* ``v1`` -- ODD-v1's (the default since v1, unreleased): v0 plus MuJoCo's noslip post-pass (2 iterations) on the virtual
  model, which removes the steady creep (-0.02 % of ddot at 10 mm/s) at 1.18-1.25x the vector env's step cost.
  No cheaper setting measured removes it (elliptic cones with a 20x impratio: -0.8 % at 1.16x, but a larger error
  in combined motion; tolerances, line-search caps and noslip_tolerance buy nothing): docs/model.md, "Contact
  settings", made by ``python -m eval.studies.creep --settings``. The rollers model keeps v0's settings (its low-speed
  error is the rollers' geometry, which noslip makes worse).

:func:`solver_settings` resolves a version name (or passes a :class:`SolverSettings` through); the builder applies
it (:func:`apply`). ``RobotParams.noslip_iterations`` still adds a noslip pass on top of any version (the realistic
profile's 2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco

__all__ = ["DEFAULT_SOLVER", "SOLVERS", "SolverSettings", "apply", "describe", "solver_settings"]


@dataclass(frozen=True)
class SolverSettings:
    """MuJoCo solver options of one contact model (``mjOption`` fields)."""

    cone: str = "pyramidal"
    """``"pyramidal"`` or ``"elliptic"`` friction cones."""
    impratio: float = 1.0
    """for the virtual model a factor on ``(roller_friction / ground_friction)^2`` (its contacts' friction ratio: the
    driven direction then has about the normal's impedance at 1); for the rollers model the impratio itself."""
    iterations: int = 20
    ls_iterations: int = 8
    tolerance: float = 1e-8
    noslip_iterations: int = 0
    noslip_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone must be 'pyramidal' or 'elliptic', got {self.cone!r}")
        if not self.impratio > 0 or not self.tolerance >= 0 or not self.noslip_tolerance >= 0:
            raise ValueError(f"impratio must be > 0 and the tolerances >= 0: {self}")
        for k in ("iterations", "ls_iterations", "noslip_iterations"):
            if int(getattr(self, k)) != getattr(self, k) or getattr(self, k) < 0:
                raise ValueError(f"{k} must be a whole number >= 0, got {getattr(self, k)!r}")

    def replace(self, **kw) -> SolverSettings:
        return dataclasses.replace(self, **kw)


#: version -> contact model -> settings.
SOLVERS: dict[str, dict[str, SolverSettings]] = {
    "v0": {
        "virtual": SolverSettings(cone="pyramidal", impratio=1.5, iterations=20, ls_iterations=8),
        "rollers": SolverSettings(cone="pyramidal", impratio=10.0, iterations=30, ls_iterations=10),
    },
    "v1": {
        "virtual": SolverSettings(cone="pyramidal", impratio=1.5, iterations=20, ls_iterations=8, noslip_iterations=2),
        # the rollers model is unchanged: its low-speed error is the rollers' geometry, not creep (docs/model.md)
        "rollers": SolverSettings(cone="pyramidal", impratio=10.0, iterations=30, ls_iterations=10),
    },
}

#: The physics version ``build_model`` and the envs use unless told otherwise.
DEFAULT_SOLVER = "v1"


def solver_settings(solver: str | SolverSettings | None, contact: str) -> SolverSettings:
    """The settings of version ``solver`` (None: :data:`DEFAULT_SOLVER`) for ``contact``; a :class:`SolverSettings`
    is returned as it is."""
    if isinstance(solver, SolverSettings):
        return solver
    name = DEFAULT_SOLVER if solver is None else str(solver)
    if name not in SOLVERS:
        raise ValueError(f"unknown solver version {solver!r}; known: {sorted(SOLVERS)}")
    return SOLVERS[name][contact]


def describe(solver: str | None, contact: str = "virtual") -> str:
    """``"v1 (elliptic, impratio 30, ...)"``: a version and what differs from :class:`SolverSettings`'s defaults."""
    name = DEFAULT_SOLVER if solver is None else str(solver)
    s = solver_settings(name, contact)
    base = SolverSettings()
    diff = [f"{f.name} {getattr(s, f.name):g}" if not isinstance(getattr(s, f.name), str) else getattr(s, f.name)
            for f in dataclasses.fields(s) if getattr(s, f.name) != getattr(base, f.name) or f.name == "cone"]
    return f"{name} ({', '.join(diff)})"


def apply(spec: mujoco.MjSpec, settings: SolverSettings, impratio: float) -> None:
    """Write ``settings`` into ``spec.option`` with the contact model's resolved ``impratio``; Newton solver, Euler
    integrator, no island bookkeeping (one robot is one constraint island: it only costs time, ~1 us/step)."""
    opt = spec.option
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if settings.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = float(impratio)
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = int(settings.iterations)
    opt.ls_iterations = int(settings.ls_iterations)
    opt.tolerance = float(settings.tolerance)
    opt.noslip_iterations = int(settings.noslip_iterations)
    opt.noslip_tolerance = float(settings.noslip_tolerance)
    opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
