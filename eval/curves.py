"""Training-curve figures of runs' ``curve.csv``: the return and the benchmark metric over training wall-clock.

A training run writes ``curve.csv`` (``wall_s``, ``ep_return``, ``ep_len``, ``lin_rmse``: the mean training-episode
return and length, and the linear-velocity RMSE of the deterministic policy on the config's eval scenarios, nominal
robot).

    python -m eval.curves runs/NAME [--png docs/img/training_curve.png] [--pid-lin-rmse X]
    python -m eval.curves runs/A runs/B runs/C --png out.png --title "..."    # several runs, one line each

:func:`plot_curve` draws one run (docs/training.md's figure), :func:`plot_curves` several side by side
(``python -m eval.ablation --curves``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import yaml

#: the columns of a curve.csv the figures draw
COLUMNS = ("wall_s", "ep_return", "ep_len", "lin_rmse")


class CurveError(ValueError):
    """A curve.csv (or a run's config.yaml) that cannot be drawn: a one-line message naming the file."""


def _rows(path: Path) -> list[dict[str, float]]:
    """The rows of a ``curve.csv``: each of :data:`COLUMNS` a finite number; :class:`CurveError` if not."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CurveError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if not rows:
        raise CurveError(f"{path}: no rows (a curve.csv has a header and a row per evaluation)")
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise CurveError(f"{path}: no column {', '.join(missing)} (not a training run's curve.csv)")
    out = []
    for line, r in enumerate(rows, start=2):
        try:
            vals = {c: float(r[c]) for c in COLUMNS}
        except (TypeError, ValueError):
            raise CurveError(f"{path}: line {line}: {', '.join(COLUMNS)} must be numbers") from None
        if not all(math.isfinite(v) for v in vals.values()):
            raise CurveError(f"{path}: line {line}: not a finite number")
        out.append(vals)
    return out


def _algo(run: Path) -> str:
    """The algorithm of the run (``config.yaml``'s ``algo``), upper case; :class:`CurveError` if unreadable."""
    path = run / "config.yaml"
    try:
        cfg = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise CurveError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or type(exc).__name__}") from None
    if not isinstance(cfg, dict):
        raise CurveError(f"{path}: not a training config (a mapping)")
    return str(cfg.get("algo", "ppo")).upper()


def plot_curve(run: Path, png: Path, pid_lin_rmse: float | None = None) -> None:
    """One run's curve (``run/curve.csv``; the algorithm from ``run/config.yaml``): return and episode length, and
    the linear-velocity RMSE against the tuned PID's (``pid_lin_rmse``, a dotted line) over wall-clock; PNG at
    ``png``."""
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    rows = _rows(run / "curve.csv")
    t = [float(r["wall_s"]) / 60 for r in rows]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    a1.plot(t, [float(r["ep_return"]) for r in rows], "o-", ms=3)
    a1.set_ylabel("mean episode return")
    a1b = a1.twinx()
    a1b.plot(t, [float(r["ep_len"]) / 200 for r in rows], "--", color="gray", lw=1)
    a1b.set_ylabel("episode length s (dashed)")
    a2.plot(t, [float(r["lin_rmse"]) for r in rows], "o-", ms=3, color="C1", label="learned (deterministic)")
    if pid_lin_rmse:
        a2.axhline(pid_lin_rmse, color="k", ls=":", label="tuned PID")
    a2.set_ylabel("lin. velocity RMSE m/s\n(a_square, d_circle_y, nominal)")
    a2.set_xlabel("training wall-clock (min, 2 CPU cores)")
    a2.set_ylim(0, min(0.6, max(float(r["lin_rmse"]) for r in rows) * 1.1))
    a2.legend()
    algo = _algo(run)
    fig.suptitle(f"{algo} on ODD-v0: {run.name}")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def plot_curves(curves: dict[str, Path], out: Path, title: str = "RL phase from the clone: training curves per seed",
                pid_lin_rmse: float | None = None) -> Path:
    """Training curves (``curve.csv`` of runs: the mean episode return and the benchmark metric, the linear-velocity
    RMSE on the config's eval scenarios, against wall time) side by side, one line per run; the tuned PID's metric
    as a dotted line where given; PNG at ``out``."""
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for name, path in curves.items():
        rows = _rows(path)
        t = [float(r["wall_s"]) / 60 for r in rows]
        a.plot(t, [float(r["ep_return"]) for r in rows], marker="o", label=name)
        b.plot(t, [float(r["lin_rmse"]) for r in rows], marker="o", label=name)
    a.set(xlabel="wall time (min, 2 cores)", ylabel="mean training-episode return", title="return (ODD-v1 reward)")
    if pid_lin_rmse is not None:
        b.axhline(pid_lin_rmse, ls=":", color="k", label="tuned PID")
        b.legend(fontsize=7)
    b.set(xlabel="wall time (min, 2 cores)", ylabel="linear-velocity RMSE (m/s)", title="benchmark metric")
    a.legend(fontsize=7)
    fig.suptitle(title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.curves", description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="training run folders (curve.csv, config.yaml); several: one "
                    "line each, named by the folder")
    ap.add_argument("--png", type=Path, default=Path("docs/img/training_curve.png"))
    ap.add_argument("--pid-lin-rmse", type=float, default=None, help="the tuned PID's figure, drawn as a line")
    ap.add_argument("--title", default="training curves per seed", help="the figure's title (several runs)")
    args = ap.parse_args(argv)
    if args.pid_lin_rmse is not None and not (math.isfinite(args.pid_lin_rmse) and args.pid_lin_rmse >= 0):
        ap.error(f"--pid-lin-rmse must be a finite number >= 0, got {args.pid_lin_rmse}")
    try:
        inputs = check_inputs(args.runs, config=len(args.runs) == 1)
        check_output(args.png, inputs)
        if len(args.runs) == 1:
            plot_curve(args.runs[0], args.png, args.pid_lin_rmse)
        else:
            plot_curves({r.name: r / "curve.csv" for r in args.runs}, args.png, args.title, args.pid_lin_rmse)
    except (CurveError, OSError) as exc:
        print(f"eval.curves: error: {exc}", file=sys.stderr)
        return 2
    print("wrote", args.png)
    return 0


def check_curves(paths: list[Path]) -> None:
    """Every ``curve.csv`` read before anything is drawn (:class:`CurveError` for the first that cannot be)."""
    for p in paths:
        _rows(p)


def check_inputs(runs: list[Path], config: bool) -> list[Path]:
    """Every run's ``curve.csv`` (and with ``config`` its ``config.yaml``) read before anything is drawn: the files
    read (:class:`CurveError` for the first that cannot be drawn)."""
    files = []
    for r in runs:
        check_curves([r / "curve.csv"])
        files.append(r / "curve.csv")
        if config:
            _algo(r)
            files.append(r / "config.yaml")
    return files


def check_output(png: Path, inputs: list[Path]) -> None:
    """The figure's path is no folder and none of the files read (it would be overwritten)."""
    if png.suffix.lower() != ".png":
        raise CurveError(f"--png {png}: the figure's file name must end in .png")
    if png.is_dir():
        raise CurveError(f"--png {png} is a folder; name the PNG file")
    if any(png.resolve() == p.resolve() for p in inputs):
        raise CurveError(f"--png {png} is one of the curves read: it would be overwritten; name another file")


if __name__ == "__main__":
    raise SystemExit(main())
