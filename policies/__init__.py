"""Controllers for ``ODD-v0`` and the robot, behind one protocol (:class:`policies.base.Policy`).

``policies.make(name_or_path, env)`` returns a ready :class:`Policy`:

* ``"pid"`` -- the paper's parallel cascade PID with the tuned gains (:mod:`policies.pid`);
* ``"lqr"`` -- a gain-scheduled LQR designed from the robot parameters alone (:mod:`policies.lqr`; the shipped
  gains for the default robot, a fresh design, which needs MuJoCo, for another);
* ``"learned"`` -- the shipped learned policy (``policies/shipped/learned.onnx``, :mod:`policies.learned`);
* ``"scratch"`` -- the policy PPO learned from scratch on the env's reward (``policies/shipped/scratch.onnx``);
* ``"excite:<run>"`` -- a prescribed excitation run for system identification (:mod:`policies.excitation`);
* a path of an exported policy file (``*.onnx`` with its ``*.json`` metadata beside it, ``train/export.py``).

Learned policies are checked against ``env``'s robot: observation layout/version, control period, action mode and
the digest of ``env.params`` (pass the *nominal* robot; ``allow_param_mismatch=True`` accepts another one).

``env`` supplies the robot parameters and the control period: an ``ODD-v0`` env (wrapped or not), or any
object with ``params`` (:class:`odd_gym.RobotParams`) and ``dt`` (s) -- e.g. the robot runtime's config.
Pure numpy: importing this package loads neither MuJoCo nor torch.
"""

from __future__ import annotations

from typing import Any

from policies.base import Policy

__all__ = ["Policy", "make", "NAMES"]

#: Names :func:`make` understands besides file paths.
NAMES = ("pid", "lqr", "learned", "scratch")


def _robot_of(env: Any) -> tuple[Any, float]:
    target = getattr(env, "unwrapped", env)
    try:
        return target.params, float(target.dt)
    except AttributeError as exc:
        raise TypeError(
            "policies.make needs an ODD-v0 env or an object with .params (RobotParams) and .dt (s)"
        ) from exc


def make(name_or_path: str, env: Any, *, allow_param_mismatch: bool = False) -> Policy:
    """Build the policy called ``name_or_path`` (see :data:`NAMES`) for ``env``'s robot and control period."""
    params, dt = _robot_of(env)
    if name_or_path == "pid":
        from policies.pid import CascadePid  # noqa: PLC0415 (a policy's module loads when it is made: `import policies` loads none)

        return CascadePid(params, dt)
    if name_or_path == "lqr":
        from policies import lqr  # noqa: PLC0415 (a policy's module loads when it is made: `import policies` loads none)

        return lqr.make(params, dt)
    if str(name_or_path).startswith("excite:"):
        from policies.excitation import PREFIX, ExcitationPolicy  # noqa: PLC0415 (a policy's module loads when it is made: `import policies` loads none)

        return ExcitationPolicy(params, dt, str(name_or_path)[len(PREFIX):])
    if name_or_path in ("learned", "scratch") or str(name_or_path).endswith(".onnx"):
        from policies import learned  # noqa: PLC0415 (a policy's module loads when it is made: `import policies` loads none)

        path = {"learned": learned.SHIPPED_PATH, "scratch": learned.SCRATCH_PATH}.get(name_or_path, name_or_path)
        mode = getattr(getattr(env, "unwrapped", env), "action_mode", "speed")
        return learned.load(path, params, dt, mode, allow_param_mismatch=allow_param_mismatch)
    raise ValueError(f"unknown policy {name_or_path!r}: expected one of {NAMES}, excite:<run> or a policy file path")
