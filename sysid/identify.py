"""From logs to an identified robot: which fields each set of runs can fit, the two stages, the outputs.

:func:`identify` takes runtime logs of the prescribed runs (:mod:`policies.excitation`), fits the motor from a
``wheels_off`` log and the rest from the balancing logs (:mod:`sysid.fit`), keeping to the fields the given runs
inform (:data:`NEEDS`), and writes the identified params YAML, the IMU offsets and the fit report with plots
(:mod:`sysid.report`).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from odd_gym.params import RobotParams
from sysid.fit import GROUND_PARAMS, MOTOR_PARAMS, FitParam, StageResult, fit_ground, fit_motor
from sysid.logs import RunLog
from sysid.replay import ImuBias
from sysid.report import write_report

#: Field (prefix) -> runs, any of which informs it (the others fit without them). Why, in docs/deploy.md.
NEEDS: dict[str, tuple[str, ...]] = {
    "torque_constant": ("wheels_off",), "motor_coulomb_friction": ("wheels_off",),
    "motor_viscous_friction": ("wheels_off",),
    "wheel_radius_offsets": ("x_moves", "yaw_moves", "d_ramps", "d_moves", "stand"),
    "roller_angles": ("y_moves", "d_moves", "d_ramps"),
    "slide_friction": ("d_ramps", "d_moves"), "slide_stiction": ("d_ramps",), "slide_damping": ("d_ramps", "d_moves"),
    "slide_asymmetry": ("d_ramps", "d_moves"), "centering_backlash": ("d_ramps", "d_moves", "y_moves"),
    "payload_com_height": ("x_moves",),
    "imu": ("stand", "x_moves", "y_moves", "yaw_moves", "d_ramps", "d_moves"),
}


def _base(name: str) -> str:
    return name.split("[")[0].split(".")[0]


def usable(specs: Sequence[FitParam], runs: set[str]) -> tuple[list[FitParam], list[str]]:
    """The fitted quantities among ``specs`` that ``runs`` inform, and the names of the others."""
    keep, drop = [], []
    for s in specs:
        (keep if runs & set(NEEDS[_base(s.name)]) else drop).append(s)
    return keep, [s.name for s in drop]


@dataclass
class Identified:
    params: RobotParams
    bias: ImuBias
    stages: dict[str, StageResult]
    report: Path | None
    skipped: list[str]


def identify(logs: Sequence[RunLog], start: RobotParams | None = None, out: Path | None = None,
             fields: Sequence[str] | None = None, contact: str = "virtual", max_nfev: int = 10,
             truth: dict[str, float] | None = None, plots: bool = True, notes: Sequence[str] = (),
             meta: dict[str, str] | None = None) -> Identified:
    """Fit ``start`` (default: the default robot) to ``logs``; write the outputs into ``out`` (if given).
    ``fields``: restrict to these fitted quantities (names as in :data:`sysid.fit.GROUND_PARAMS` /
    :data:`~sysid.fit.MOTOR_PARAMS`, or a field's base name)."""
    p0 = start if start is not None else RobotParams.default()
    runs = {lg.run for lg in logs}

    def chosen(specs: Sequence[FitParam]) -> list[FitParam]:
        if fields is None:
            return list(specs)
        return [s for s in specs if s.name in fields or _base(s.name) in fields]

    stages: dict[str, StageResult] = {}
    p, bias = p0, ImuBias()
    skipped: list[str] = []
    off = [lg for lg in logs if lg.run == "wheels_off"]
    motor, drop = usable(chosen(MOTOR_PARAMS), runs)
    skipped += drop
    if off and motor:
        p, stages["motor (wheels off)"] = fit_motor(off[0], p, motor, contact, max_nfev)
    ground = [lg for lg in logs if lg.run != "wheels_off"]
    gspecs, drop = usable(chosen(GROUND_PARAMS), runs)
    skipped += drop
    if ground and gspecs:
        p, bias, stages["ground (balancing runs)"] = fit_ground(ground, p, bias, gspecs, contact, max_nfev)
    path = None
    if out is not None:
        m = {"date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "contact model": contact,
             "start robot": "given" if start is not None else "the default robot", **(meta or {})}
        if skipped:
            m["not fitted (no run informs them)"] = ", ".join(skipped)
        path = write_report(Path(out), logs, p0, ImuBias(), p, bias, stages, m, contact, truth, plots, notes)
    return Identified(p, bias, stages, path, skipped)
