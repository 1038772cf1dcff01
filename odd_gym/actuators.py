"""DJI M3508 P19 gear motor + C620 ESC model and the paper's motor speed loop, compiled for the batched plant.

The laws, constants and one-robot classes are :mod:`odd_gym.drive`'s (plain Python: the robot runtime imports that
module, never this one); they are re-exported here. This module compiles the per-motor laws with numba where it is
installed (:mod:`odd_gym._jit`; the same code runs interpreted otherwise) and adds the batch kernels over N robots
x n motors that the batched plant (:mod:`odd_gym.plant`) calls inside one compiled substep. Parameters travel as rows
of a float array with the columns ``MOTOR_*`` / ``SPEED_*``, one row per robot, so every robot of a batch can carry
its own (randomised) values.

Never imports MuJoCo or torch.
"""

from __future__ import annotations

import numpy as np

from odd_gym import drive
from odd_gym._jit import kernel
from odd_gym.drive import (  # noqa: F401 - re-exported: the drive's constants, conversions and one-robot classes
    C620_CURRENT_COUNTS,
    C620_MAX_CURRENT_A,
    ENCODER_COUNTS_PER_TURN,
    FRICTION_EPS,
    M3508_GEAR_RATIO,
    MOTOR_ALPHA,
    MOTOR_B,
    MOTOR_IMAX,
    MOTOR_INV_EPS,
    MOTOR_KE_OVER_R,
    MOTOR_KT,
    MOTOR_NPARAM,
    MOTOR_TC,
    MOTOR_V_OVER_R,
    SPEED_KI,
    SPEED_KP,
    SPEED_NPARAM,
    SPEED_UMAX,
    MotorModel,
    SpeedLoop,
    SpeedLoopGains,
    amps_to_counts,
    counts_to_amps,
    motor_params,
    reflected_wheel_inertia,
    rotor_rpm_to_wheel_speed,
    speed_loop_params,
    wheel_speed_to_rotor_rpm,
)

#: :func:`odd_gym.drive.motor_update`, compiled.
motor_update = kernel(drive.motor_update)
#: :func:`odd_gym.drive.speed_pi_update`, compiled.
speed_pi_update = kernel(drive.speed_pi_update)


@kernel
def motor_step_batch(i_state: np.ndarray, cmd: np.ndarray, w: np.ndarray, prm: np.ndarray,
                     torque: np.ndarray) -> int:
    """:func:`motor_update` for N robots x n motors: arrays ``(N, n)``, ``prm`` ``(N, MOTOR_NPARAM)``; updates
    ``i_state`` and writes ``torque`` in place. Returns -1, or the flat index of the first NaN command (nothing
    of that robot is updated then)."""
    nr, nm = i_state.shape
    for r in range(nr):
        for k in range(nm):
            if cmd[r, k] != cmd[r, k]:
                return r * nm + k
        p = prm[r]
        for k in range(nm):
            i_state[r, k], torque[r, k] = motor_update(cmd[r, k], i_state[r, k], w[r, k], p)
    return -1


@kernel
def speed_loop_batch(integral: np.ndarray, target: np.ndarray, measured: np.ndarray, prm: np.ndarray, dt: float,
                     out: np.ndarray) -> int:
    """:func:`speed_pi_update` for N robots x n motors (arrays ``(N, n)``, ``prm`` ``(N, SPEED_NPARAM)``): updates
    ``integral``, writes the current commands into ``out``. Returns -1, or the flat index of the first NaN input
    (nothing of that robot is updated then)."""
    nr, nm = integral.shape
    for r in range(nr):
        for k in range(nm):
            e = target[r, k] - measured[r, k]
            if e != e:
                return r * nm + k
        p = prm[r]
        for k in range(nm):
            out[r, k], integral[r, k] = speed_pi_update(target[r, k], measured[r, k], integral[r, k], p, dt)
    return -1
