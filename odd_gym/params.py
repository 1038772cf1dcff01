"""Robot parameters: the single description of an ODD robot that the model, env and runtime share.

The paper gives no dimensions. The defaults in ``data/robot_default.yaml`` are documented estimates
for a robot built from RoboMaster-class 152 mm Mecanum wheels and DJI M3508 gear motors on C620
ESCs; ``docs/parameters.md`` says where each number comes from.

Parameters are validated when constructed: a robot that cannot be built or driven is refused with
an :class:`~odd_gym.errors.InvalidParamsError` before any simulation exists. ``RobotParams()`` and
``RobotParams.default()`` are the same robot, field for field (``tests/test_params.py`` compares them exactly).

A YAML file names every parameter, or starts with ``base: default`` and names only what differs from the shipped
robot: a file that forgets a key must not silently take a default. The file is read by the one strict config loader
(:mod:`odd_gym.loader`): unknown keys refused with a did-you-mean, every value type-checked; every problem is one
:class:`~odd_gym.errors.InvalidParamsError` line (a :class:`~odd_gym.errors.ConfigError`) naming the file and its key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym import loader
from odd_gym.errors import ConfigError, InvalidParamsError

DEFAULT_PARAMS_PATH = Path(__file__).with_name("data") / "robot_default.yaml"
#: What the message of an empty parameters file (or mapping) says after "... is empty".
_EMPTY = ": name every parameter, or start with 'base: default' and name only what differs (docs/parameters.md)"
#: The "realistic" profile: the default robot with the imperfections of a built one (docs/parameters.md).
REALISTIC_PARAMS_PATH = Path(__file__).with_name("data") / "robot_realistic.yaml"
#: Named robot profiles (:meth:`RobotParams.load`).
PROFILES = {"default": DEFAULT_PARAMS_PATH, "ideal": DEFAULT_PARAMS_PATH, "realistic": REALISTIC_PARAMS_PATH}

#: |det| of the normalised drive matrix below which a roller pattern counts as singular.
SINGULAR_TOL = 1e-6

#: A: the DJI C620's current command range (+-16384 counts <-> +-20 A). Defined here, below every model that
#: uses it: ``max_current`` may not exceed it (:mod:`odd_gym.actuators` and the CAN codec clamp to it).
C620_MAX_CURRENT_A = 20.0

#: Significant digits the digest keeps of every parameter: 0.30000000000000004 and 0.3 are one robot.
DIGEST_DIGITS = 12


#: (path, mtime, size) -> the parsed shipped profile (:meth:`RobotParams._profile`).
_PROFILE_CACHE: dict[tuple[str, int, int], RobotParams] = {}


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of an ODD robot. SI units throughout; frames as in :mod:`odd_gym.conventions`."""

    # --- geometry -------------------------------------------------------------------------------
    wheel_radius: float = 0.0763
    """r, m: Mecanum wheel radius (152.5 mm RoboMaster-class wheel)."""
    wheel_width: float = 0.045
    """m: axial width of one Mecanum wheel (collision/visual only)."""
    wheel_spacing: float = 0.095
    """w, m: distance between the two wheels of one group (W1-W2 and W3-W4)."""
    roller_angles: tuple[float, float, float, float] = (
        math.pi / 4, -math.pi / 4, math.pi / 4, -math.pi / 4,
    )
    """alpha_i, rad: for wheels 1..4, angle from B_x to the axis of the roller touching the ground
    (counter-clockwise about B_z). The default (+45, -45, +45, -45 deg) is mirror-symmetric."""
    d_min: float = 0.20
    """m: smallest spacing d = |LR| (slide end stop)."""
    d_max: float = 0.50
    """m: largest spacing d (slide end stop)."""
    d_init: float = 0.32
    """m: spacing at reset."""
    # --- masses and inertias --------------------------------------------------------------------
    wheel_mass: float = 0.55
    """kg: rotating mass of one Mecanum wheel (hub + rollers)."""
    wheel_inertia: float = 1.6e-3
    """kg m^2: inertia of one wheel about its axle (without the motor's reflected rotor inertia)."""
    group_mass: float = 2.2
    """kg: non-rotating mass of one wheel group (frame, two motor stators, suspension, slide carriage,
    the mounting platform above it)."""
    group_com_height: float = 0.06
    """m: height of a group's centre of mass above the wheel axis."""
    platform_mass: float = 0.8
    """kg: self-centering platform (rack, pinion, plate)."""
    payload_mass: float = 3.5
    """kg: payload on the self-centering platform (battery, NUC, STM32, LiDAR)."""
    payload_com_height: float = 0.32
    """m: height of the payload's centre of mass above the wheel axis."""
    payload_inertia: tuple[float, float, float] = (0.045, 0.040, 0.030)
    """kg m^2: principal inertia (about B_x, B_y, B_z) of the payload about its own centre of mass."""
    # --- suspension -----------------------------------------------------------------------------
    suspension_stiffness: float = 4000.0
    """N/m: spring rate of each wheel's independent suspension (vertical)."""
    suspension_damping: float = 120.0
    """N s/m: damping of each wheel's suspension."""
    suspension_travel: float = 0.015
    """m: suspension travel each way from its nominal (unloaded) position."""
    # --- slides ---------------------------------------------------------------------------------
    slide_friction: float = 3.0
    """N: Coulomb friction of each of the two passive linear slides, acting on d."""
    slide_damping: float = 2.0
    """N s/m: viscous friction of each slide."""
    slide_stiction: float = 0.0
    """N: breakaway force of each slide above its Coulomb level (static friction = slide_friction + slide_stiction);
    the friction falls linearly from breakaway to Coulomb over ``slide_stribeck_velocity`` (a Stribeck curve).
    0 = no stiction (the ideal robot)."""
    slide_stribeck_velocity: float = 0.005
    """m/s: slide speed at which the friction has fallen from breakaway to Coulomb (used when slide_stiction > 0)."""
    slide_asymmetry: float = 0.0
    """-: left/right asymmetry a of the slides' friction: the left slide's Coulomb, stiction and viscous terms are
    x (1 + a), the right slide's x (1 - a); |a| < 1. 0 = equal slides."""
    # --- self-centering platform (rack and pinion) ----------------------------------------------------
    centering_backlash: float = 0.0
    """m: total free play of the rack and pinion in s = q_left - q_right (the platform can sit up to a quarter of it
    off the midpoint of L and R, s / 2, without a centering force). 0 = no play."""
    centering_stiffness: float = 0.0
    """N/m: stiffness of the rack and pinion against s beyond the play (an explicit spring with a dead band; the
    builder refuses one too stiff for the timestep). 0 = rigid (the solver's constraint: the joint equality
    q_left = q_right of the ideal robot, or a limit at the ends of the play)."""
    # --- per-wheel geometry -----------------------------------------------------------------------------
    wheel_radius_offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """m: per-wheel deviation of the rolling radius from wheel_radius (tolerance, wear, tyre load), wheels 1..4."""
    # --- ground ---------------------------------------------------------------------------------
    ground_friction: float = 0.9
    """-: Coulomb friction coefficient of the roller rubber on the floor, along the driven direction."""
    roller_friction: float = 0.015
    """-: residual friction coefficient along a roller's free direction (bearing drag)."""
    # --- motor and ESC (DJI M3508 P19 + C620) ---------------------------------------------------
    gear_ratio: float = 19.203208556
    """-: M3508 P19 gearbox ratio (rotor turns per output turn), 3591/187 to 11 significant digits: the value the
    default YAML has always had, so every figure the project measured reproduces bit for bit."""
    torque_constant: float = 0.3
    """N m/A: torque at the gearbox output per ampere of torque current (datasheet, incl. gearbox)."""
    rotor_inertia: float = 1.8e-5
    """kg m^2: inertia of the motor rotor about its shaft; reflected to the wheel as gear_ratio^2 times."""
    max_current: float = 20.0
    """A: C620 current command range (+-20 A <-> +-16384 counts)."""
    speed_constant: float = 24.48
    """rpm/V: M3508 P19 speed constant at the gearbox output (datasheet); sets the back-EMF."""
    phase_resistance: float = 0.194
    """Ohm: M3508 phase-to-phase resistance (sets the speed-dependent current limit)."""
    supply_voltage: float = 24.0
    """V: battery voltage."""
    current_loop_tau: float = 0.6e-3
    """s: time constant of the C620's closed current loop (first-order lag)."""
    motor_coulomb_friction: float = 0.13
    """N m: gearbox + bearing Coulomb friction at the output shaft."""
    motor_viscous_friction: float = 2.0e-3
    """N m s/rad: viscous friction at the output shaft."""
    # --- contact solver -----------------------------------------------------------------------------------
    noslip_iterations: int = 0
    """-: MuJoCo noslip iterations (a post-pass of the constraint solver that removes the soft contacts' and the
    slides' creep: rolling error along the driven direction and slip of stuck slides) *at least*: the contact-solver
    version's own (:mod:`odd_gym.model.solver`; v1, the default, has 2 on the virtual model, v0 none) is kept when
    larger. 0 = the version's (docs/model.md, "Creep")."""

    def __post_init__(self) -> None:
        """Every value checked against its field's type and stored as :data:`_STORED_TYPES` says (floats, tuples
        of floats), with :func:`odd_gym.loader.convert`: a bool, a string, NaN or a list of the wrong length is
        refused from Python as from a file; then :meth:`validate`."""
        problems = []
        for name, tp in _STORED_TYPES.items():
            try:
                object.__setattr__(self, name, loader.convert(getattr(self, name), tp, where=name))
            except ConfigError as exc:
                problems.append(str(exc))
        if problems:
            raise InvalidParamsError("invalid robot parameters: " + "; ".join(problems))
        self.validate()

    # ------------------------------------------------------------------------------------------
    @property
    def wheel_radii(self) -> tuple[float, float, float, float]:
        """m: rolling radius of wheels 1..4 (``wheel_radius + wheel_radius_offsets``)."""
        r = self.wheel_radius
        return tuple(r + dr for dr in self.wheel_radius_offsets)  # type: ignore[return-value]

    @property
    def slide_sides(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(Coulomb N, stiction N, viscous N s/m) of the left and of the right slide (``slide_asymmetry`` applied)."""
        a = self.slide_asymmetry
        return tuple((self.slide_friction * s, self.slide_stiction * s, self.slide_damping * s)  # type: ignore[return-value]
                     for s in (1.0 + a, 1.0 - a))

    @property
    def total_mass(self) -> float:
        """kg: mass of the whole robot."""
        return 4 * self.wheel_mass + 2 * self.group_mass + self.platform_mass + self.payload_mass

    @property
    def wheel_armature(self) -> float:
        """kg m^2: motor rotor inertia reflected to the wheel axle (gear_ratio^2 * rotor_inertia)."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def max_wheel_torque(self) -> float:
        """N m: wheel torque at the current limit."""
        return self.torque_constant * self.max_current

    @property
    def back_emf_constant(self) -> float:
        """V s/rad at the wheel: back-EMF per wheel rad/s, 1 / speed_constant in SI units."""
        return 60.0 / (2.0 * math.pi * self.speed_constant)

    @property
    def no_load_wheel_speed(self) -> float:
        """rad/s at the wheel: ideal no-load speed, where the back-EMF equals the supply voltage."""
        return self.supply_voltage / self.back_emf_constant

    def drive_determinant(self, d: float | np.ndarray) -> np.ndarray:
        """sigma_1 (m) at spacing d: minus the determinant of r * d(theta_dot)/d[xdot, ydot, phidot, ddot].

        Derived in ``docs/kinematics.md``: with the drive matrix M (rows ``[1, T_i, -y_i, s_i T_i / 2]``,
        T_i = tan(alpha_i), s_i the group sign), this returns ``-det(M) = (T1 - T2)(T3 - T4) d - (T2 T3 - T1 T4) w``,
        the paper's sigma_1. It is affine in d.
        """
        t1, t2, t3, t4 = np.tan(self.roller_angles)
        d = np.asarray(d, dtype=float)
        return (t1 - t2) * (t3 - t4) * d - (t2 * t3 - t1 * t4) * self.wheel_spacing

    # ------------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise :class:`InvalidParamsError` listing every problem found (the values' types and lengths are
        :meth:`__post_init__`'s: this checks their ranges and relations)."""
        problems: list[str] = []
        positive = [
            "wheel_radius", "wheel_width", "wheel_spacing", "d_min", "d_max", "wheel_mass", "wheel_inertia",
            "group_mass", "platform_mass", "payload_mass", "payload_com_height", "suspension_stiffness",
            "suspension_travel", "ground_friction", "roller_friction", "gear_ratio", "torque_constant",
            "rotor_inertia", "max_current", "speed_constant", "phase_resistance", "supply_voltage", "current_loop_tau",
        ]
        for name in positive:
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("suspension_damping", "slide_friction", "slide_damping", "motor_coulomb_friction",
                     "motor_viscous_friction", "slide_stiction", "centering_backlash", "centering_stiffness",
                     "noslip_iterations"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.slide_stribeck_velocity <= 0:
            problems.append(f"slide_stribeck_velocity must be > 0, got {self.slide_stribeck_velocity}")
        if not abs(self.slide_asymmetry) < 1:
            problems.append(f"slide_asymmetry must satisfy |a| < 1, got {self.slide_asymmetry}")
        if float(self.noslip_iterations) != int(self.noslip_iterations):
            problems.append(f"noslip_iterations must be a whole number, got {self.noslip_iterations}")
        if any(abs(dr) >= 0.2 * self.wheel_radius for dr in self.wheel_radius_offsets):
            problems.append(f"wheel_radius_offsets {self.wheel_radius_offsets} must stay within 20 % of wheel_radius")
        if any(v <= 0 for v in self.payload_inertia):
            problems.append(f"payload_inertia must be > 0, got {self.payload_inertia}")
        if self.max_current > C620_MAX_CURRENT_A:
            problems.append(f"max_current {self.max_current} A exceeds the C620's command range of "
                            f"{C620_MAX_CURRENT_A:g} A")
        if problems:
            raise InvalidParamsError("invalid robot parameters: " + "; ".join(problems))

        if self.wheel_spacing + self.wheel_width >= self.d_min:
            problems.append(
                f"wheel_spacing w + wheel_width ({self.wheel_spacing + self.wheel_width:.4f} m) must be < d_min "
                f"({self.d_min} m): the inner wheels 2 and 3 would overlap at d_min"
            )
        if self.d_min >= self.d_max:
            problems.append(f"d_min ({self.d_min}) must be < d_max ({self.d_max})")
        if not self.d_min <= self.d_init <= self.d_max:
            problems.append(f"d_init ({self.d_init}) must lie in [d_min, d_max] = [{self.d_min}, {self.d_max}]")
        for i, a in enumerate(self.roller_angles, start=1):
            if not 0.0 < abs(a) < math.pi / 2:
                problems.append(f"roller_angles[{i}] = {a:.4f} rad must satisfy 0 < |alpha| < pi/2")
        if self.ground_friction <= self.roller_friction:
            problems.append("ground_friction must exceed roller_friction")
        ix, iy, iz = self.payload_inertia
        if ix > iy + iz or iy > ix + iz or iz > ix + iy:
            problems.append(f"payload_inertia {self.payload_inertia} violates the triangle inequality (no rigid body)")
        sag = (self.total_mass - 4 * self.wheel_mass) * 9.81 / 4 / self.suspension_stiffness
        if sag >= self.suspension_travel:
            problems.append(
                f"static suspension sag {sag * 1000:.1f} mm (load / suspension_stiffness) must be below "
                f"suspension_travel ({self.suspension_travel * 1000:.1f} mm): the robot would rest on its bump stops"
            )
        problems += _plausibility(self)
        if problems:
            raise InvalidParamsError("invalid robot parameters: " + "; ".join(problems))

        # The drive matrix is affine in d, so its determinant is extreme at the ends of [d_min, d_max].
        det = self.drive_determinant(np.array([self.d_min, self.d_max]))
        if np.sign(det[0]) != np.sign(det[1]) or np.min(np.abs(det)) < SINGULAR_TOL:
            t = np.round(np.tan(self.roller_angles), 3).tolist()
            problems.append(
                f"roller pattern tan(alpha) = {t} makes the drive singular over d in [{self.d_min}, {self.d_max}] "
                f"(det = {det[0]:.3g} .. {det[1]:.3g}): the four wheel rates cannot set "
                "[xdot_B, ydot_B, phidot_B, ddot] independently; see docs/kinematics.md"
            )
            raise InvalidParamsError("invalid robot parameters: " + "; ".join(problems))

    # ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-python dict of every parameter (tuples as lists), suitable for YAML/JSON."""
        out: dict[str, Any] = loader.to_plain(self)
        return out

    def digest(self) -> str:
        """Short stable hash of the parameters (policy files record it to refuse a different robot).

        Every value is written with :data:`DIGEST_DIGITS` significant digits before hashing, so the same robot
        gives the same digest however its numbers were typed (``20`` or ``20.0``, ``0.3`` or ``0.1 + 0.2``); a
        change in the 12th significant digit or above is another robot. Fields added for a built robot's
        imperfections (:data:`ADDED_FIELDS`) enter the hash only when they differ from their default (the ideal
        robot), so a robot described before they existed keeps its digest."""
        canon = {k: [_canon(x) for x in v] if isinstance(v, list) else _canon(v) for k, v in self._digest_items()}
        blob = json.dumps(canon, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def legacy_digest(self) -> str:
        """The digest odd-gym 0.1.0 recorded for this robot (it hashed the exact float text): policy and calibration
        files written by it carry this one (the added fields as in :meth:`digest`)."""
        blob = json.dumps(dict(self._digest_items()), sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "robot parameters") -> RobotParams:
        """Build from a mapping that names every parameter, or has ``base: default`` and names what differs.

        Read by :func:`odd_gym.loader.build`: unknown keys are refused with a did-you-mean (a typo must not silently
        use a default), and so are missing ones unless the mapping starts from the shipped robot explicitly. Angles
        may be given in degrees as ``roller_angles_deg``. ``source`` names the file in the messages."""
        if data is None:
            raise InvalidParamsError(f"{source} is empty{_EMPTY}")
        base = None
        if isinstance(data, dict):
            data = dict(data)
            base = data.pop("base", None)
            if base not in (None, "default"):
                raise InvalidParamsError(f"{source}: base must be 'default' (the shipped robot), got {base!r}")
            if "roller_angles_deg" in data:
                if "roller_angles" in data:
                    raise InvalidParamsError(f"{source}: give roller_angles or roller_angles_deg, not both")
                deg = loader.convert(data.pop("roller_angles_deg"), _STORED_TYPES["roller_angles"], source=source,
                                     where="roller_angles_deg", error=InvalidParamsError)
                data["roller_angles"] = tuple(math.radians(a) for a in deg)
        # base: default: the missing ones are the dataclass's defaults, the shipped robot (RobotParams() == default())
        required = list(_STORED_TYPES) if isinstance(data, dict) and base is None else []
        return loader.build(cls, data, source=source, required=required, error=InvalidParamsError,
                            missing_hint=": name every parameter (roller_angles may be roller_angles_deg), or start "
                                         "with 'base: default' to take the shipped robot's values for the rest")

    @classmethod
    def from_yaml(cls, path: str | Path) -> RobotParams:
        """Load from a YAML file (see :meth:`from_dict`); every problem is one :class:`InvalidParamsError` line
        (the strict reader :mod:`odd_gym.yamlio`: not text, not YAML or a duplicate key refused, ``2e-5`` a float)."""
        what = "robot parameters file"
        data = loader.read_mapping(path, what, empty=_EMPTY, error=InvalidParamsError)
        return cls.from_dict(data, source=f"{what} {path}")

    @classmethod
    def default(cls) -> RobotParams:
        """The shipped default robot (``odd_gym/data/robot_default.yaml``; the same values as ``RobotParams()``)."""
        return cls._profile(DEFAULT_PARAMS_PATH)

    @classmethod
    def realistic(cls) -> RobotParams:
        """The default robot with a built robot's imperfections (``odd_gym/data/robot_realistic.yaml``)."""
        return cls._profile(REALISTIC_PARAMS_PATH)

    @classmethod
    def _profile(cls, path: Path) -> RobotParams:
        """A shipped profile, parsed once per version of its file (the params are frozen, so one object serves
        every caller: the benchmark asks for the default robot once per episode, ~16 ms of YAML each)."""
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        hit = _PROFILE_CACHE.get(key)
        if hit is None or type(hit) is not cls:
            hit = _PROFILE_CACHE[key] = cls.from_yaml(path)
        return hit

    @classmethod
    def load(cls, name_or_path: str | Path) -> RobotParams:
        """A named profile (:data:`PROFILES`: ``default`` = ``ideal``, ``realistic``) or a YAML file."""
        key = str(name_or_path)
        if key in PROFILES:
            return cls._profile(Path(PROFILES[key]))
        path = Path(name_or_path)
        if not path.is_file():
            raise InvalidParamsError(f"robot {key!r} is neither a profile ({', '.join(PROFILES)}) nor a YAML file")
        return cls.from_yaml(path)

    def _digest_items(self) -> list[tuple[str, Any]]:
        """The (name, value) pairs the digests hash: every field, but an added one only off its default."""
        return [(k, v) for k, v in self.to_dict().items() if k not in ADDED_FIELDS or v != _field_default(k)]


#: Fields added after the first release (0.1.0) for a built robot's imperfections: at their defaults they describe
#: the ideal robot of that release (same model, same trajectories) and stay out of :meth:`RobotParams.digest`.
ADDED_FIELDS = frozenset({
    "slide_stiction", "slide_stribeck_velocity", "slide_asymmetry", "centering_backlash", "centering_stiffness",
    "wheel_radius_offsets", "noslip_iterations",
})


#: The type each field is checked against and stored as (:meth:`RobotParams.__post_init__`): its annotation, but a
#: float for the whole number ``noslip_iterations`` too (every parameter is stored as a float).
_STORED_TYPES: dict[str, Any] = {name: float if tp is int else tp
                                 for name, tp in typing.get_type_hints(RobotParams).items()}


def _field_default(name: str) -> Any:
    """The default of an added field as :meth:`RobotParams.to_dict` writes it (floats; tuples as lists)."""
    v: Any = RobotParams.__dataclass_fields__[name].default
    return [float(x) for x in v] if isinstance(v, tuple) else float(v)

#: rad: the tilt at which the four motors at the current limit must still be able to hold the robot
#: (:func:`_plausibility`): ODD-v0's fall limit (``EnvConfig.max_pitch``); a robot that cannot be held there cannot
#: be brought back from a tilt the env still counts as upright.
HOLD_PITCH = 0.6
GRAVITY = 9.81


def gravity_moment(p: RobotParams) -> float:
    """kg m: sum of mass x height above the wheel axle of every part (the rigid-body fall model of
    ``deploy/budgets.py``: payload at its height, the platform under it at half that height, the groups at theirs,
    the wheels on the axle). Positive for an inverted pendulum, which the ODD robot is."""
    return (p.payload_mass * p.payload_com_height + p.platform_mass * 0.5 * p.payload_com_height
            + 2.0 * p.group_mass * p.group_com_height)


def _plausibility(p: RobotParams) -> list[str]:
    """Bounds from the dynamics and the hardware (docs/parameters.md, "Plausibility bounds"): values that pass the
    type and sign checks but describe no robot that balances on these motors."""
    problems: list[str] = []
    if not -p.wheel_radius < p.group_com_height < p.payload_com_height:
        problems.append(f"group_com_height {p.group_com_height} m must lie between the floor (-wheel_radius = "
                        f"{-p.wheel_radius} m) and the payload it carries (payload_com_height = "
                        f"{p.payload_com_height} m)")
        return problems
    moment = gravity_moment(p)
    if moment <= 0:
        problems.append(f"the centre of mass lies {moment:.3g} kg m below the wheel axle (sum of mass x height): "
                        "not an inverted pendulum, so no fall time constant (docs/parameters.md)")
        return problems
    need = moment * GRAVITY * math.sin(HOLD_PITCH)
    have = 4.0 * p.torque_constant * p.max_current
    if need >= have:
        problems.append(f"the four motors at the current limit ({have:.3g} N m = 4 x torque_constant x max_current) "
                        f"cannot hold the robot at {HOLD_PITCH} rad of tilt (gravity torque {need:.3g} N m from "
                        f"{moment:.3g} kg m of mass x height): CoM too high or too heavy for these motors")
    if p.wheel_inertia > p.wheel_mass * p.wheel_radius ** 2:
        problems.append(f"wheel_inertia {p.wheel_inertia} kg m^2 exceeds wheel_mass x wheel_radius^2 "
                        f"({p.wheel_mass * p.wheel_radius ** 2:.3g}): more than a ring with all its mass at the rim")
    return problems


def _canon(x: Any) -> str:
    """A number as the digest writes it: :data:`DIGEST_DIGITS` significant digits, -0 as 0."""
    v = float(x)
    return format(v + 0.0 if v == 0 else v, f".{DIGEST_DIGITS}g")
