"""The round trip that validates the identification: logs of the prescribed runs made by the simulated robot with
perturbed parameters (through the real runtime, the CAN codec and the simulated ESCs and STM32, in virtual time)
are identified, and the result is compared with the perturbation.

* wheels-off runs on :class:`simrobot.stand.StandRobot`, balancing runs on :class:`simrobot.SimRobot`
  (:func:`simrobot.harness.run_virtual`), both with the default sensor noise; the IMU biases are drawn once (the same
  seed for every run: a robot's IMU offsets do not change between runs) and read back as the truth;
* the perturbed robot (:func:`perturbed`) moves every fitted field away from the default by a plausible amount;
* the error of each fitted value is reported as a share of its perturbation (``|fit - true| / |true - start|``;
  the target is 5 %) next to the fit's own 1-sigma.

``quick=True`` is the test suite's small version: the first seconds of the ``wheels_off`` run (motor) and of the
``d_moves`` run (slide Coulomb friction, IMU pitch offset and yaw-rate bias), under a minute of compute.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from odd_gym.params import RobotParams
from policies.excitation import RUNS
from simrobot.harness import run_stand, run_virtual
from sysid.fit import GROUND_PARAMS, MOTOR_PARAMS, get_value
from sysid.identify import Identified, identify
from sysid.logs import RunLog, read_log
from sysid.replay import ImuBias

#: The balancing runs of the full round trip, in order.
GROUND_RUNS = ("stand", "d_ramps", "d_moves", "x_moves", "y_moves", "yaw_moves")
TOLERANCE = 0.05
"""share of the perturbation the fit must recover each identifiable field to."""


def perturbed(base: RobotParams | None = None) -> RobotParams:
    """The default robot with every fitted field moved by a plausible amount (within docs/parameters.md's ranges)."""
    b = base if base is not None else RobotParams.default()
    return b.replace(
        torque_constant=b.torque_constant * 1.06, motor_coulomb_friction=b.motor_coulomb_friction * 1.2,
        motor_viscous_friction=b.motor_viscous_friction * 0.8,
        wheel_radius_offsets=(3e-4, -2e-4, 1.5e-4, -2.5e-4),
        roller_angles=tuple(a + math.radians(d) for a, d in zip(b.roller_angles, (0.6, -0.5, 0.4, -0.7), strict=True)),
        slide_friction=b.slide_friction * 1.2, slide_stiction=1.0, slide_damping=b.slide_damping * 1.3,
        slide_asymmetry=0.15, centering_backlash=6e-4, payload_com_height=b.payload_com_height * 0.94)


def perturbed_other(base: RobotParams | None = None) -> RobotParams:
    """A second test robot: every fitted field moved the other way from :func:`perturbed`'s, by other amounts (the
    round trip must not only work for one perturbation)."""
    b = base if base is not None else RobotParams.default()
    return b.replace(
        torque_constant=b.torque_constant * 0.95, motor_coulomb_friction=b.motor_coulomb_friction * 0.85,
        motor_viscous_friction=b.motor_viscous_friction * 1.25,
        wheel_radius_offsets=(-2.5e-4, 3e-4, -1e-4, 2e-4),
        roller_angles=tuple(a + math.radians(d) for a, d in zip(b.roller_angles, (-0.4, 0.7, -0.6, 0.3), strict=True)),
        slide_friction=b.slide_friction * 0.8, slide_stiction=0.6, slide_damping=b.slide_damping * 0.75,
        slide_asymmetry=-0.12, centering_backlash=4e-4, payload_com_height=b.payload_com_height * 1.07)


#: The round trip's test robots (``python -m sysid roundtrip --robot NAME``).
ROBOTS = {"shipped": perturbed, "other": perturbed_other}


def truth_values(p: RobotParams, bias: ImuBias, names: Sequence[str]) -> dict[str, float]:
    return {n: get_value(p, bias, n) for n in names}


@dataclass
class RoundTrip:
    truth: RobotParams
    bias: ImuBias
    logs: list[RunLog]
    result: Identified
    errors: dict[str, float]
    """fitted quantity -> |fit - true| / |true - start|."""


def make_logs(truth: RobotParams, out: Path, runs: Sequence[str], seed: int = 7,
              seconds: dict[str, float] | None = None) -> tuple[list[RunLog], ImuBias]:
    """Runtime logs of ``runs`` on the simulated robot ``truth`` (wheels-off on the stand), into ``out``; and the
    IMU offsets the simulated robot drew (the same for every run)."""
    out.mkdir(parents=True, exist_ok=True)
    logs, bias = [], None
    for name in runs:
        dur = (seconds or {}).get(name, RUNS[name].duration) + 0.5  # + the arming time
        path = out / f"{name}.csv"
        if RUNS[name].kind == "wheels_off":
            res, _, robot = run_stand(dur, params=truth, seed=seed, log_path=str(path))
        else:
            res, _, robot, _ = run_virtual(dur, policy=f"excite:{name}", params=truth, seed=seed, log_path=str(path))
            b = robot.plant.imu.bias(0)
            bias = ImuBias(float(b[0]), float(b[1]), (float(b[2]), float(b[3]), float(b[4])))
        if res.fault:
            raise RuntimeError(f"round trip: the {name} run faulted ({res.fault_name}: {res.fault_detail})")
        lg = read_log(path, name)
        logs.append(lg.truncated(seconds[name]) if seconds and name in seconds else lg)
    return logs, bias if bias is not None else ImuBias()


def roundtrip(out: Path, quick: bool = False, plots: bool = True, max_nfev: int = 10,
              robot: str = "shipped") -> RoundTrip:
    """Logs from the perturbed robot ``robot`` (:data:`ROBOTS`), identification, errors against the truth (module
    docstring)."""
    if robot not in ROBOTS:
        raise ValueError(f"round-trip robot must be one of {', '.join(ROBOTS)}, got {robot!r}")
    truth = ROBOTS[robot]()
    if quick:
        runs, secs, fields = ("wheels_off", "d_moves"), {"wheels_off": 6.0, "d_moves": 6.5}, (
            "torque_constant", "motor_coulomb_friction", "motor_viscous_friction", "slide_friction", "imu.pitch",
            "imu.gyro_z")
        truth = RobotParams.default().replace(torque_constant=truth.torque_constant,
                                              motor_coulomb_friction=truth.motor_coulomb_friction,
                                              motor_viscous_friction=truth.motor_viscous_friction,
                                              slide_friction=truth.slide_friction)
    else:
        runs, secs, fields = ("wheels_off", *GROUND_RUNS), None, None
    logs, bias = make_logs(truth, out / "logs", runs, seconds=secs)
    names = [s.name for s in (*MOTOR_PARAMS, *GROUND_PARAMS) if fields is None or s.name in fields]
    tv = truth_values(truth, bias, names)
    res = identify(logs, out=out, fields=fields, max_nfev=max_nfev, truth=tv, plots=plots,
                   meta={"round trip": "logs of the perturbed simulated robot "
                                       f"(sysid.roundtrip.{ROBOTS[robot].__name__})" + (", quick" if quick else "")})
    errors = {}
    for stage in res.stages.values():
        for n, x0, x in zip(stage.names, stage.start, stage.value, strict=True):
            pert = tv[n] - x0
            errors[n] = abs(x - tv[n]) / abs(pert) if abs(pert) > 1e-12 else float("nan")
    return RoundTrip(truth, bias, logs, res, errors)
