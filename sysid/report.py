"""The identification's outputs: the identified robot as a params YAML, a fit report (markdown) and plots of the
measured against the replayed signals, before (start values) and after the fit.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from odd_gym import kinematics, layout
from odd_gym.params import RobotParams
from sysid.fit import LOWPASS_S, SCALES, StageResult, _lowpass, ground_signals
from sysid.logs import RunLog
from sysid.replay import ImuBias, replay_ground, replay_wheels_off

#: RobotParams fields that are angles (written in degrees in the report).
_ANGLES = ("roller_angles",)


def write_params(path: Path, params: RobotParams, note: str) -> None:
    """The identified robot as a YAML file that :meth:`RobotParams.from_yaml` (and ``--params``, ``--robot``) read."""
    data = params.to_dict()
    data["roller_angles_deg"] = [round(float(np.degrees(a)), 6) for a in data.pop("roller_angles")]
    path.write_text(f"# {note}\n" + yaml.safe_dump(data, sort_keys=False))


def _fmt(name: str, v: float) -> str:
    if name.split("[")[0] in _ANGLES:
        return f"{np.degrees(v):.3f} deg"
    return f"{v:.5g}"


def stage_table(res: StageResult, truth: dict[str, float] | None = None) -> list[str]:
    """Markdown rows: field, start, fitted +- 1 sigma, (truth and the error as a share of the perturbation)."""
    head = "| field | unit | start | fitted | 1 sigma |" + (" true | error / perturbation |" if truth else "")
    rows = [head, "|---|---|---|---|---|" + ("---|---|" if truth else "")]
    for name, unit, x0, x, s in zip(res.names, res.units, res.start, res.value, res.sigma, strict=True):
        u = "deg" if name.split("[")[0] in _ANGLES else unit
        sig = f"{np.degrees(s):.2g} deg" if u == "deg" else f"{s:.2g}"
        row = f"| `{name}` | {u} | {_fmt(name, x0)} | {_fmt(name, x)} | {sig} |"
        if truth:
            t = truth.get(name, float("nan"))
            pert = t - x0
            err = (x - t) / pert if abs(pert) > 1e-12 else float("nan")
            row += f" {_fmt(name, t)} | {100 * err:+.1f} % |"
        rows.append(row)
    rows.append("")
    rows.append(f"cost {res.cost0:.4g} -> {res.cost:.4g} ({res.nres} residuals), {res.evals} batched replays, "
                f"{res.wall_s:.0f} s; {res.message}")
    return rows


def _plt():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    return plt


def plot_wheels_off(path: Path, log: RunLog, start: RobotParams, fitted: RobotParams, contact: str) -> None:
    """Measured vs replayed wheel speeds of a ``wheels_off`` log (start values and fitted)."""
    plt = _plt()
    sim = replay_wheels_off([start, fitted], log, contact)
    t = np.arange(len(log.obs)) * log.dt
    idx = np.clip(np.arange(len(log.obs)) * log.policy_every - 2, 0, None)
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(t, log.field("wheel_speed")[:, k], "k", lw=1.2, label="measured")
        ax.plot(t, sim[0, idx, k], color="tab:orange", lw=0.8, label="start values")
        ax.plot(t, sim[1, idx, k], "--", color="tab:blue", lw=0.9, label="identified")
        ax.set_ylabel(f"wheel {k + 1} rad/s")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("s since the run started")
    fig.suptitle(f"{log.run}: wheel speeds, measured vs replayed ({Path(log.path).name})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def spacing_mode(p: RobotParams) -> np.ndarray:
    """Weights of the four wheels in d's rate (the ddot row of the forward kinematics at ``d_init``), scaled to
    unit absolute sum: (i1 - i2 - i3 + i4) / 4 for the default +-45 deg rollers."""
    rows = [kinematics.body_velocity(e, p.d_init, p.wheel_radius, p.wheel_spacing, p.roller_angles)[3]
            for e in np.eye(4)]
    m = np.asarray(rows)
    return m / np.abs(m).sum()


def plot_ground(path: Path, log: RunLog, start: tuple[RobotParams, ImuBias], fitted: tuple[RobotParams, ImuBias],
                contact: str) -> dict[str, list[float]]:
    """Measured vs replayed (start and fitted) spacing, currents (d and common mode), roll, yaw rate and the mean
    wheel speed of a balancing log, low-passed as in the fit. Returns the fitted replay's RMS residual per signal."""
    plt = _plt()
    rep = replay_ground([start[0], fitted[0]], [start[1], fitted[1]], log, contact)
    meas = ground_signals(log.obs, log.i_cmd_c[log.policy_every - 1::log.policy_every])
    sim = ground_signals(rep.obs, rep.current)
    n = max(1, int(round(LOWPASS_S / log.dt)))
    lp = {k: _lowpass(v, n) for k, v in meas.items()}
    ls = {k: _lowpass(v, n) for k, v in sim.items()}
    t = np.arange(len(log.obs)) * log.dt
    dmode = spacing_mode(fitted[0])
    panels = [
        ("spacing d (mm)", lambda s: 1e3 * s["spacing"][..., 0]),
        ("d-mode current (A)", lambda s: s["current"] @ dmode),
        ("common current (A)", lambda s: s["current"].mean(axis=-1)),
        ("roll (mrad)", lambda s: 1e3 * s["tilt"][..., 1]),
        ("pitch (mrad)", lambda s: 1e3 * s["tilt"][..., 0]),
        ("yaw rate (rad/s)", lambda s: s["gyro"][..., 2]),
        ("mean wheel speed (rad/s)", lambda s: s["wheel"].mean(axis=-1)),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.0 * len(panels)), sharex=True)
    for ax, (label, f) in zip(axes, panels, strict=True):
        ax.plot(t, f(lp), "k", lw=1.2, label="measured")
        ax.plot(t, f({k: v[0] for k, v in ls.items()}), color="tab:orange", lw=0.8, label="start values")
        ax.plot(t, f({k: v[1] for k, v in ls.items()}), "--", color="tab:blue", lw=0.9, label="identified")
        ax.set_ylabel(label, fontsize=8)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("s since the run started")
    fig.suptitle(f"{log.run}: measured vs replayed, low-passed {1e3 * LOWPASS_S:.0f} ms ({Path(log.path).name})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {k: np.sqrt(np.mean((ls[k][1] - lp[k]) ** 2, axis=0)).tolist() for k in lp}


def write_report(out: Path, logs: Sequence[RunLog], start: RobotParams, start_bias: ImuBias, params: RobotParams,
                 bias: ImuBias, stages: dict[str, StageResult], meta: dict[str, str], contact: str = "virtual",
                 truth: dict[str, float] | None = None, plots: bool = True, notes: Sequence[str] = ()) -> Path:
    """``params.yaml``, ``imu_bias.json``, ``fit_report.md`` and ``plots/`` into ``out``; returns the report's path."""
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    write_params(out / "params.yaml", params, "identified by python -m sysid (" + meta.get("date", "") + ")")
    (out / "imu_bias.json").write_text(json.dumps({"tilt_offset": [bias.pitch, bias.roll], "gyro_bias": list(bias.gyro),
                                                   "note": "rad, rad/s: the IMU offsets the logs show; the runtime "
                                                           "subtracts them through its calibration file"}, indent=2))
    lines = ["# System identification report", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "Logs:", ""] + [f"- `{lg.run}`: {lg.path} ({len(lg.obs) * lg.dt:.1f} s armed)" for lg in logs]
    for name, res in stages.items():
        lines += ["", f"## Stage: {name}", ""] + stage_table(res, truth)
    if notes:
        lines += ["", "## Identifiability", ""] + [f"- {n}" for n in notes]
    if plots:
        lines += ["", "## Measured vs replayed", ""]
        for lg in logs:
            png = out / "plots" / f"{Path(lg.path).stem}.png"
            if lg.run == "wheels_off":
                plot_wheels_off(png, lg, start, params, contact)
                lines.append(f"![{lg.run}](plots/{png.name})")
            else:
                rms = plot_ground(png, lg, (start, start_bias), (params, bias), contact)
                lines.append(f"![{lg.run}](plots/{png.name})")
                lines.append("")
                lines.append(f"{lg.run}: RMS of the identified replay's residual (low-passed) per signal, in units "
                             "of the fit's scales: " + ", ".join(
                                 f"{k} {np.mean(v) / SCALES[k]:.2f}" for k, v in rms.items()))
            lines.append("")
    lines += ["", "Files: `params.yaml` (the identified robot: `python -m eval.benchmark --robot params.yaml`), "
              "`imu_bias.json` (the IMU offsets), `plots/`."]
    path = out / "fit_report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


_ = layout  # the observation layout defines the compared signals (sysid.fit.ground_signals)
