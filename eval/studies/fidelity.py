"""The same benchmark on several simulated robots, side by side: the ideal robot, the ideal robot without the
solver's contact creep, the realistic profile (a built robot's imperfections), an identified robot.

``python -m eval.studies.fidelity run --out out/fidelity`` runs ``eval.benchmark`` (the PID by default) once per robot
into ``OUT/<label>/`` and prints the comparison; ``python -m eval.studies.fidelity compare DIR...`` compares finished
benchmark folders. The tables: every scenario's nominal tracking figures, the randomised success and the push
recovery per robot; then the paper's qualitative findings (``paper_checks.csv``) per robot: the measure, its
value on the nominal run, the median over the randomised robots and whether the simulation shows it.
Nothing here tunes a robot: the profiles are the files they are (docs/parameters.md); docs/benchmark.md
("Ideal and realistic robot") gives the figures and reads them.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

import yaml

from odd_gym.params import DEFAULT_PARAMS_PATH, REALISTIC_PARAMS_PATH

#: label -> robot of the default run: a profile name, or the ideal robot with the noslip option.
DEFAULT_ROBOTS = {"ideal": "default", "ideal_noslip": "ideal+noslip", "realistic": "realistic"}
SUMMARY_COLUMNS = (("rmse_xdot", "xdot m/s", 3), ("rmse_ydot", "ydot m/s", 3), ("rmse_phidot", "phidot rad/s", 3),
                   ("rmse_ddot", "ddot m/s", 3), ("path_err_mean", "path mean m", 3), ("closure_err", "closure m", 3),
                   ("pitch_rms", "pitch RMS rad", 4))


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(text: str, digits: int) -> str:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return text or "-"
    return "-" if v != v else f"{v:.{digits}f}"


def compare(dirs: dict[str, Path]) -> str:
    """Markdown tables comparing the benchmark folders ``dirs`` (label -> folder)."""
    labels = list(dirs)
    summ = {k: {(r["policy"], r["scenario"]): r for r in _read(d / "summary.csv")} for k, d in dirs.items()}
    keys = list(summ[labels[0]])
    out = ["#### Nominal runs (" + " / ".join(labels) + ")", "",
           "| policy | scenario | " + " | ".join(c[1] for c in SUMMARY_COLUMNS) + " | randomised success |",
           "|---|---|" + "---|" * (len(SUMMARY_COLUMNS) + 1)]
    for key in keys:
        cells = []
        for col, _, dig in SUMMARY_COLUMNS:
            cells.append(" / ".join(_num(summ[k].get(key, {}).get(col, ""), dig) for k in labels))
        rob = []
        for k in labels:
            r = summ[k].get(key, {})
            n = r.get("robust_n", "")
            rob.append(f"{r.get('robust_successes', '-')}/{n}" if n not in ("", "0") else "-")
        out.append(f"| {key[0]} | {key[1]} | " + " | ".join(cells) + " | " + " / ".join(rob) + " |")
    out += ["", "#### Push recovery, smallest of +-x, +-y (N s)", "", "| policy | " + " | ".join(labels) + " |",
            "|---|" + "---|" * len(labels)]
    push = {}
    for k, d in dirs.items():
        if (d / "push.csv").is_file():
            for r in _read(d / "push.csv"):
                row = push.setdefault(r["policy"], {}).setdefault(k, {})
                row[r["direction"]] = float(r["survived_Ns"])
    for pol, by in push.items():
        cells = []
        for k in labels:
            row = by.get(k, {})
            cells.append(f"{min(row.values()):g} (x {row.get('+x', float('nan')):g}, y {row.get('+y', float('nan')):g})"
                         if row else "-")
        out.append(f"| {pol} | " + " | ".join(cells) + " |")
    out += ["", "#### The paper's findings", "", "| policy | finding | measure | " + " | ".join(
        f"{k}: nominal (randomised median), shown" for k in labels) + " |", "|---|---|---|" + "---|" * len(labels)]
    checks = {k: _read(d / "paper_checks.csv") for k, d in dirs.items()}
    for i, c in enumerate(checks[labels[0]]):
        cells = []
        for k in labels:
            r = checks[k][i] if i < len(checks[k]) else {}
            cells.append(f"{_num(r.get('nominal', ''), 3)} ({_num(r.get('robust_median', ''), 3)}), "
                         f"{r.get('shown', '-')}; {r.get('values', '')}")
        out.append(f"| {c['policy']} | {c['claim']} | {c['measure']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _robot_arg(robot: str, out: Path) -> str:
    """``ideal+noslip`` is written as a YAML next to the results (the default robot with noslip_iterations 2)."""
    if robot != "ideal+noslip":
        return robot
    data = yaml.safe_load(DEFAULT_PARAMS_PATH.read_text())
    data["noslip_iterations"] = yaml.safe_load(REALISTIC_PARAMS_PATH.read_text())["noslip_iterations"]
    path = out / "ideal_noslip.yaml"
    path.write_text("# the default robot with the realistic profile's noslip option (eval.studies.fidelity)\n"
                    + yaml.safe_dump(data, sort_keys=False))
    return str(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.studies.fidelity", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the benchmark on each robot, then compare")
    r.add_argument("--out", type=Path, default=Path("out/fidelity"))
    r.add_argument("--robot", action="append", default=None, metavar="LABEL=ROBOT",
                   help="label=profile-or-yaml, repeatable (default: ideal, ideal_noslip, realistic)")
    r.add_argument("bench_args", nargs=argparse.REMAINDER,
                   help="after --: arguments for eval.benchmark (default: --policies pid --no-plots)")
    c = sub.add_parser("compare", help="compare finished benchmark folders")
    c.add_argument("dirs", nargs="+", type=Path, help="folders (label = folder name)")
    a = ap.parse_args(argv)
    if a.cmd == "compare":
        for d in a.dirs:
            if not (d / "summary.csv").is_file():
                ap.error(f"{d}: no summary.csv (not a benchmark folder)")
        print(compare({d.name: d for d in a.dirs}))
        return 0
    robots = dict(DEFAULT_ROBOTS)
    if a.robot:
        robots = {}
        for item in a.robot:
            label, sep, robot = item.partition("=")
            if not sep or not label or not robot:
                ap.error(f"--robot wants LABEL=ROBOT, got {item!r}")
            robots[label] = robot
    extra = [x for x in a.bench_args if x != "--"] or ["--policies", "pid", "--no-plots"]
    a.out.mkdir(parents=True, exist_ok=True)
    dirs = {}
    for label, robot in robots.items():
        dirs[label] = a.out / label
        cmd = [sys.executable, "-m", "eval.benchmark", "--out", str(dirs[label]), "--robot",
               _robot_arg(robot, a.out), "--no-progress", *extra]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
    text = compare(dirs)
    (a.out / "comparison.md").write_text(text + "\n")
    print(text)
    print(f"\nwritten: {a.out / 'comparison.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
