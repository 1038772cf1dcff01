"""The drive's hardware as the robot's computer sees it -- DJI C620 ESC + M3508 P19 motor: bus constants and
conversions, the per-motor laws of the ESC's current loop and of the wheel-speed PI loop, and their one-robot
classes :class:`MotorModel` and :class:`SpeedLoop`. Plain Python + numpy: no numba, no MuJoCo, no Gymnasium --
the robot runtime (``deploy/``) imports this module (``tests/test_layers.py`` checks it).

The laws are written once, here, as plain functions of floats (:func:`motor_update`, :func:`speed_pi_update`).
The one-robot classes run them interpreted; :mod:`odd_gym.actuators` compiles the very same functions with numba
(:mod:`odd_gym._jit`) for the batched plant's substep kernel. Compiled and interpreted they give the same numbers
(IEEE double arithmetic in source order; ``tests/test_vector_env.py`` checks both routes agree).

Sign convention (:mod:`odd_gym.conventions`): for every motor a positive current, torque, speed or angle acts in
the wheel's positive direction (the one that rolls the robot forward). Motors mounted mirror-wise on the robot are
sign-flipped by the CAN codec, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from odd_gym.params import C620_MAX_CURRENT_A, RobotParams  # the C620 current range, defined with the params

#: counts: C620 current command / torque-current feedback full scale (+-16384 <-> +-20 A).
C620_CURRENT_COUNTS = 16384
#: counts per rotor turn of the M3508's absolute encoder (0..8191).
ENCODER_COUNTS_PER_TURN = 8192
#: rotor turns per output turn of the M3508 P19 gearbox.
M3508_GEAR_RATIO = 3591.0 / 187.0

_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
_AMPS_PER_COUNT = C620_MAX_CURRENT_A / C620_CURRENT_COUNTS


# ---------------------------------------------------------------------------------------------
# Conversions (shared with the CAN codec and the robot runtime)
# ---------------------------------------------------------------------------------------------
def amps_to_counts(amps):
    """C620 current command counts for a torque current in A.

    Clamps to +-``C620_MAX_CURRENT_A`` (so the result lies in +-``C620_CURRENT_COUNTS``, well inside
    int16) and rounds to the nearest count. Scalars give an ``int``, arrays an ``np.int16`` array of
    the same shape. NaN is refused with ``ValueError`` (a NaN must never reach the bus as a current).
    """
    a = np.asarray(amps, dtype=np.float64)
    if np.isnan(a).any():
        raise ValueError("amps_to_counts: NaN current command")
    c = np.rint(np.clip(a, -C620_MAX_CURRENT_A, C620_MAX_CURRENT_A) / _AMPS_PER_COUNT).astype(np.int16)
    return int(c) if c.ndim == 0 else c


def counts_to_amps(counts):
    """Torque current in A for C620 current counts (command or feedback). Float or float array."""
    a = np.asarray(counts, dtype=np.float64) * _AMPS_PER_COUNT
    return float(a) if a.ndim == 0 else a


def rotor_rpm_to_wheel_speed(rpm, gear_ratio: float = M3508_GEAR_RATIO):
    """Wheel (gearbox output) speed in rad/s for a rotor speed in rpm (what the C620 reports)."""
    w = np.asarray(rpm, dtype=np.float64) * (_RPM_TO_RAD_S / gear_ratio)
    return float(w) if w.ndim == 0 else w


def wheel_speed_to_rotor_rpm(wheel_speed, gear_ratio: float = M3508_GEAR_RATIO):
    """Rotor speed in rpm (not rounded) for a wheel speed in rad/s."""
    r = np.asarray(wheel_speed, dtype=np.float64) * (gear_ratio / _RPM_TO_RAD_S)
    return float(r) if r.ndim == 0 else r


def _as_list(x, n: int, name: str) -> list[float]:
    """Input as a list of ``n`` Python floats (float64 values: a list of floats passes through unchanged)."""
    if type(x) is list and len(x) == n:
        for v in x:
            if type(v) is not float:
                break
        else:
            return x
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape[0] != n:
        raise ValueError(f"{name} must have {n} elements, got {a.shape[0]}")
    return a.tolist()


# ---------------------------------------------------------------------------------------------
# Motor + ESC
# ---------------------------------------------------------------------------------------------
#: Columns of a motor-parameter row (:func:`motor_params`).
MOTOR_IMAX, MOTOR_ALPHA, MOTOR_V_OVER_R, MOTOR_KE_OVER_R, MOTOR_KT, MOTOR_TC, MOTOR_B, MOTOR_INV_EPS = range(8)
MOTOR_NPARAM = 8
#: rad/s: default width of the tanh that smooths the gearbox's Coulomb friction (see :class:`MotorModel`).
FRICTION_EPS = 0.05


def motor_params(params: RobotParams, dt: float, friction_eps: float = FRICTION_EPS) -> np.ndarray:
    """The motor-parameter row (shape ``(MOTOR_NPARAM,)``) of ``params`` for a step of ``dt`` s."""
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt}")
    if friction_eps <= 0:
        raise ValueError(f"friction_eps must be > 0, got {friction_eps}")
    row = np.empty(MOTOR_NPARAM)
    row[MOTOR_IMAX] = float(params.max_current)
    row[MOTOR_ALPHA] = math.exp(-dt / float(params.current_loop_tau))
    row[MOTOR_V_OVER_R] = float(params.supply_voltage) / float(params.phase_resistance)
    row[MOTOR_KE_OVER_R] = float(params.back_emf_constant) / float(params.phase_resistance)
    row[MOTOR_KT] = float(params.torque_constant)
    row[MOTOR_TC] = float(params.motor_coulomb_friction)
    row[MOTOR_B] = float(params.motor_viscous_friction)
    row[MOTOR_INV_EPS] = 1.0 / float(friction_eps)
    return row


def motor_update(ref: float, i: float, w: float, prm: np.ndarray | list[float]) -> tuple[float, float]:
    """One motor, one step (see :class:`MotorModel`): commanded current ``ref`` (A), current state ``i`` (A),
    wheel speed ``w`` (rad/s), parameter row ``prm``. Returns ``(new current state A, wheel torque N m)``.
    ``ref`` must not be NaN (callers check)."""
    imax = prm[0]
    if ref > imax:
        ref = imax
    elif ref < -imax:
        ref = -imax
    i = ref + (i - ref) * prm[1]
    emf = prm[3] * w
    hi = prm[2] - emf
    lo = -prm[2] - emf
    if i > hi:
        i = hi
    if i < lo:
        i = lo
    if i > imax:
        i = imax
    elif i < -imax:
        i = -imax
    return i, prm[4] * i - prm[5] * math.tanh(w * prm[7]) - prm[6] * w



class MotorModel:
    """M3508 P19 + C620: current command (A) and wheel speed (rad/s) in, wheel torque (N m) out.

    One :meth:`step` does, for each motor:

    1. **Command clamp** to +-``params.max_current``.
    2. **Current loop**: the C620's closed current loop as a first-order lag with time constant
       ``params.current_loop_tau``, discretised exactly for a command held over the step
       (zero-order hold): ``i <- i_ref + (i - i_ref) * exp(-dt / tau)``.
    3. **Supply-voltage limit.** The bridge can put at most ``V = params.supply_voltage`` across the
       motor, so with the back-EMF ``K_e w`` (``K_e = params.back_emf_constant``, V s/rad at the
       wheel) the current can only lie in the window

           (-V - K_e w) / R  <=  i  <=  (V - K_e w) / R.

       Driving (``i`` and ``w`` of the same sign) this is the familiar ``|i| <= (V - K_e|w|)/R``:
       full current up to near ``(V - R I_max)/K_e``, falling linearly to zero at the no-load speed
       ``V/K_e``. Braking (``i`` against ``w``) the back-EMF *helps*, the bound is
       ``(V + K_e|w|)/R`` (> 120 A) and only the ESC's +-I_max applies: the C620 brakes with full
       current at any speed, the energy going back into the battery (assumed to absorb it). Above
       the no-load speed (robot pushed or rolling downhill) the window excludes zero: the motor
       regenerates whatever is commanded; this is clipped to +-I_max as well (the C620 would trip
       on over-voltage long before the diode current grew larger). The limit is applied to the
       current state itself, so the lag restarts from the limited value, like a current loop whose
       integrator does not wind up.

       *Resistance.* ``R = params.phase_resistance`` is taken as the **terminal (phase-to-phase)
       resistance**, which is what the DC-equivalent equation ``V = K_e w + R i`` needs, since the
       speed constant (rpm/V) is also specified against the DC supply. With FOC and space-vector
       modulation the exact limit is ``(V - K_e|w|)/(sqrt(3) R_phase)``, i.e. ``R_pp * sqrt(3)/2``:
       this model is ~13 % conservative there and ignores the inductive drop ``w_e L i`` (a few
       per cent of V at rated speed). See ``docs/hardware.md``.
    4. **Torque** at the gearbox output ``torque_constant * i`` minus gearbox/bearing friction
       ``T_c * tanh(w / friction_eps) + b * w`` (``motor_coulomb_friction``,
       ``motor_viscous_friction``). The tanh smooths the Coulomb step over ``|w| < friction_eps``
       (default 0.05 rad/s) so the explicit integration in MuJoCo does not chatter; its slope
       ``T_c / eps`` (1 N m s/rad) is far below ``J / dt`` for any step used here.

    The rotor inertia is **not** in this model: MuJoCo adds it to the wheel joint as armature
    (``params.wheel_armature = gear_ratio**2 * rotor_inertia``), so the returned torque is the
    electromagnetic torque at the output minus friction, to be applied to the wheel joint as-is.

    The per-motor arithmetic is :func:`motor_update` (the batched plant runs the same function compiled).

    Attributes:
        current: np.ndarray (n,), A -- actual torque current after the last step (what the C620
            reports as torque current), for feedback and logging.
    """

    def __init__(self, params: RobotParams, n_motors: int = 4, friction_eps: float = FRICTION_EPS) -> None:
        if friction_eps <= 0:
            raise ValueError(f"friction_eps must be > 0, got {friction_eps}")
        self.params = params
        self.n = int(n_motors)
        self.friction_eps = float(friction_eps)
        self._dt = -1.0
        self._prm: list[float] = [0.0] * MOTOR_NPARAM
        self._i = [0.0] * self.n
        self._tau = [0.0] * self.n
        self._imax = float(params.max_current)
        self._ke_over_r = float(params.back_emf_constant) / float(params.phase_resistance)
        self._v_over_r = float(params.supply_voltage) / float(params.phase_resistance)

    def reset(self) -> None:
        """Zero the current state of every motor."""
        self._i = [0.0] * self.n

    @property
    def current(self) -> np.ndarray:
        """A, shape (n,): actual torque current of each motor after the last :meth:`step`."""
        return np.array(self._i)

    def current_limits(self, wheel_speed) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bound in A on the current at these wheel speeds (rad/s), as used in step."""
        w = np.asarray(wheel_speed, dtype=np.float64)
        hi = np.clip(self._v_over_r - self._ke_over_r * w, -self._imax, self._imax)
        lo = np.clip(-self._v_over_r - self._ke_over_r * w, -self._imax, self._imax)
        return lo, hi

    def step(self, current_cmd_A, wheel_speed, dt: float) -> np.ndarray:
        """Advance the ESC/motor by ``dt`` s; return the wheel torque (N m, shape (n,)).

        ``current_cmd_A``: commanded torque current (A), ``wheel_speed``: wheel speed (rad/s), both
        shape (n,). Raises ``ValueError`` on a NaN command or ``dt <= 0``.
        """
        return np.array(self.step_list(current_cmd_A, wheel_speed, dt))

    def step_list(self, current_cmd_A, wheel_speed, dt: float) -> list[float]:
        """:meth:`step` returning a list."""
        if dt != self._dt:
            self._prm = motor_params(self.params, dt, self.friction_eps).tolist()
            self._dt = dt
        cmd = _as_list(current_cmd_A, self.n, "current_cmd_A")
        w = _as_list(wheel_speed, self.n, "wheel_speed")
        for k in range(self.n):
            if cmd[k] != cmd[k]:  # nothing is updated then
                raise ValueError(f"MotorModel.step: NaN current command for motor {k}")
        prm, cur, tau = self._prm, self._i, self._tau
        for k in range(self.n):
            cur[k], tau[k] = motor_update(cmd[k], cur[k], w[k], prm)
        return list(tau)


# ---------------------------------------------------------------------------------------------
# Speed loop
# ---------------------------------------------------------------------------------------------
def reflected_wheel_inertia(params: RobotParams) -> float:
    """kg m^2: inertia one wheel's motor sees at the wheel axle when the robot rolls straight.

    ``wheel_armature + wheel_inertia + (total_mass / 4) * r^2``: rotor (reflected through the
    gearbox), wheel, and a quarter of the robot's mass translating with the contact point. Pitching
    of the body and Mecanum slip are ignored; this is a design value for the loop gains only.
    """
    return params.wheel_armature + params.wheel_inertia + params.total_mass / 4.0 * params.wheel_radius**2


@dataclass(frozen=True)
class SpeedLoopGains:
    """Gains of the wheel-speed PI loop (per motor; the same for all four).

    ``u = kp * e + ki * integral(e dt)`` with ``e`` in wheel rad/s and ``u`` in A.

    The defaults come from :meth:`design` on the default robot (``reflected_wheel_inertia`` =
    0.0241 kg m^2, Kt = 0.3 N m/A) at a 25 Hz crossover, rounded:
    ``kp = J w_c / Kt`` = 12.6, ``ki = kp w_c / 4`` = 496.
    """

    kp: float = 12.5
    """A per (rad/s) of wheel-speed error."""
    ki: float = 500.0
    """A per rad of integrated wheel-speed error (A / (rad/s) / s)."""

    @classmethod
    def design(cls, params: RobotParams, bandwidth_hz: float = 25.0, zero_ratio: float = 0.25) -> SpeedLoopGains:
        """Gains for a speed-loop crossover at ``bandwidth_hz`` on the reflected inertia.

        The plant seen by the loop is ``w = Kt i / (J s)`` (current loop and friction neglected), so
        ``kp = J * w_c / Kt`` puts the crossover at ``w_c = 2 pi bandwidth_hz``. The PI zero is put
        ``zero_ratio`` below it (``ki = kp * zero_ratio * w_c``), costing ~14 deg of phase at the
        default 0.25. At 25 Hz and a 400 Hz loop the sample-and-hold delay (~1.25 ms, 11 deg) and
        the C620 current lag (0.6 ms, 5 deg) leave ~60 deg of phase margin; with the wheel lifted
        (J ~ 0.008 kg m^2, crossover ~75 Hz) the loop is still stable.
        """
        if bandwidth_hz <= 0 or zero_ratio <= 0:
            raise ValueError("bandwidth_hz and zero_ratio must be > 0")
        wc = 2.0 * math.pi * bandwidth_hz
        kp = reflected_wheel_inertia(params) * wc / params.torque_constant
        return cls(kp=kp, ki=kp * zero_ratio * wc)

    def bandwidth_hz(self, params: RobotParams) -> float:
        """Hz: crossover of these gains on ``params``'s reflected inertia (``kp Kt / (2 pi J)``)."""
        return self.kp * params.torque_constant / (2.0 * math.pi * reflected_wheel_inertia(params))


#: Columns of a speed-loop parameter row (:func:`speed_loop_params`).
SPEED_KP, SPEED_KI, SPEED_UMAX = range(3)
SPEED_NPARAM = 3


def speed_loop_params(gains: SpeedLoopGains, max_current: float) -> np.ndarray:
    """The speed-loop parameter row (shape ``(SPEED_NPARAM,)``): kp (A per rad/s), ki (A per rad), clamp (A)."""
    return np.array([float(gains.kp), float(gains.ki), float(max_current)])


def speed_pi_update(target: float, measured: float, integral: float, prm: np.ndarray | list[float],
                    dt: float) -> tuple[float, float]:
    """One motor, one step of the speed PI (see :class:`SpeedLoop`): wheel-speed target and measurement (rad/s),
    integral term (A), parameter row, ``dt`` (s). Returns ``(current command A, new integral term A)``.
    Inputs must not be NaN (callers check)."""
    umax = prm[2]
    e = target - measured
    p = prm[0] * e
    u = p + integral
    # Integrate unless saturated and the error pushes further into saturation.
    if not ((u >= umax and e > 0.0) or (u <= -umax and e < 0.0)):
        integral += prm[1] * dt * e
        if integral > umax:
            integral = umax
        elif integral < -umax:
            integral = -umax
        u = p + integral
    if u > umax:
        u = umax
    elif u < -umax:
        u = -umax
    return u, integral



class SpeedLoop:
    """The paper's motor speed loop: PI on wheel speed -> C620 current command, for n motors.

    ``__call__(target_speed, measured_speed, dt)`` returns the current command (A, shape (n,)),
    clamped to +-``max_current``.

    Anti-windup: **conditional integration** (clamping). The error is integrated only when the
    output is not saturated, or when it is saturated but the error would drive it back out of
    saturation; additionally the integral term is kept within +-``max_current``. So under
    saturation the integrator holds (is bounded by construction) and, as soon as the error changes
    sign, the output leaves the limit within one step -- there is no stored excess to unwind.
    Compared with back-calculation this needs no extra tracking gain and gives an exact bound, and
    it is cheap. It also covers saturation of the *motor* (voltage limit at speed), because there
    the output is pinned at +-max_current as well.

    The integral is a forward-Euler sum (``I += ki * e * dt``), as on the robot's controller.
    NaN in the inputs raises ``ValueError``.
    """

    def __init__(self, params: RobotParams | None = None, gains: SpeedLoopGains | None = None, *,
                 max_current: float | None = None, n_motors: int = 4) -> None:
        """``params`` sets the clamp (``params.max_current``); without it the clamp is ``max_current``
        or the C620's 20 A. ``gains`` default to ``SpeedLoopGains()``."""
        if max_current is None:
            max_current = params.max_current if params is not None else C620_MAX_CURRENT_A
        self.gains = SpeedLoopGains() if gains is None else gains
        if self.gains.kp < 0 or self.gains.ki < 0:
            raise ValueError(f"gains must be >= 0, got {self.gains}")
        if max_current <= 0:
            raise ValueError(f"max_current must be > 0, got {max_current}")
        self.max_current = float(max_current)
        self.n = int(n_motors)
        self._prm: list[float] = speed_loop_params(self.gains, self.max_current).tolist()
        self._integral = [0.0] * self.n

    @classmethod
    def from_params(cls, params: RobotParams, gains: SpeedLoopGains | None = None) -> SpeedLoop:
        """A loop clamped at ``params.max_current`` (default gains unless given)."""
        return cls(params, gains)

    def reset(self) -> None:
        """Zero the integrators."""
        self._integral = [0.0] * self.n

    @property
    def integral(self) -> np.ndarray:
        """A, shape (n,): the integral term (``ki * integral(e dt)``) of each motor."""
        return np.array(self._integral)

    def __call__(self, target_speed, measured_speed, dt: float) -> np.ndarray:
        """Current command (A, shape (n,)) for wheel-speed targets and measurements (rad/s), ``dt`` s after the
        last call."""
        return np.array(self.call_list(target_speed, measured_speed, dt))

    def call_list(self, target_speed, measured_speed, dt: float) -> list[float]:
        """:meth:`__call__` returning a list."""
        tgt = _as_list(target_speed, self.n, "target_speed")
        meas = _as_list(measured_speed, self.n, "measured_speed")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        dt = float(dt)
        for k in range(self.n):
            e = tgt[k] - meas[k]
            if e != e:  # nothing is updated then
                raise ValueError(f"SpeedLoop: NaN speed target or measurement for motor {k}")
        prm, integral = self._prm, self._integral
        out = [0.0] * self.n
        for k in range(self.n):
            out[k], integral[k] = speed_pi_update(tgt[k], meas[k], integral[k], prm, dt)
        return out
