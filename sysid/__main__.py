"""``python -m sysid``: identify the robot's parameters from its own runtime logs (docs/deploy.md, "System
identification").

::

    python -m sysid runs                                   # the prescribed runs and the commands that log them
    python -m sysid fit --log wheels_off=wo.csv --log d_ramps=d.csv --log x_moves=x.csv ... --out out/sysid
    python -m sysid roundtrip --out out/sysid_rt [--quick]  # validation on the simulated robot

``fit`` writes ``OUT/params.yaml`` (the identified robot; ``python -m eval.benchmark --robot OUT/params.yaml``),
``OUT/imu_bias.json`` and ``OUT/fit_report.md`` with plots of the measured against the replayed signals.
Exit status 0, or 2 with one line for a bad argument or an unusable log: one that never armed, faulted or fell
(the supervisor latched a fault or the fallback), does not follow the schedule of the run it is given for (a log in
the wrong role), or is given twice; a cut last line is dropped with a warning.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

from odd_gym.errors import InvalidParamsError
from odd_gym.params import RobotParams
from policies.excitation import RUNS
from sysid.logs import LogError, read_log


def _runs() -> str:
    lines = ["Prescribed runs (policies.excitation): run each with the runtime and keep its CSV log.", ""]
    for r in RUNS.values():
        where = "robot ON A STAND, wheels off the ground" if r.kind == "wheels_off" else "robot balancing on the floor"
        lines.append(f"  {r.name:11s} {r.duration:5.1f} s  {where}: {r.purpose}")
        lines.append(f"      python -m deploy --interface socketcan --channel can0 --calibration calib.json "
                     f"--policy excite:{r.name} --seconds {r.duration + 2:.0f} --log {r.name}.csv")
    lines += ["", "In simulation: python -m sysid roundtrip (makes the logs with the simulated robot and fits them)."]
    return "\n".join(lines)


def _digest(path: Path) -> str:
    """sha256 of a log's content (the same log twice, under two names, is refused); OSError if unreadable."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise OSError(f"{path}: {exc.strerror or exc}") from None


def _evaluations(text: str) -> int:
    """``--max-iter``: a whole number >= 1 (function evaluations per stage)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {n}")
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sysid", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("runs", help="list the prescribed excitation runs")
    f = sub.add_parser("fit", help="fit RobotParams to runtime logs of the prescribed runs")
    f.add_argument("--log", action="append", required=True, metavar="RUN=CSV",
                   help="a runtime log of excitation run RUN (repeatable): " + ", ".join(RUNS))
    f.add_argument("--params", default=None, help="start values: a params YAML or profile (default: the default)")
    f.add_argument("--fields", default=None, help="comma-separated fitted quantities to restrict the fit to")
    f.add_argument("--out", type=Path, default=Path("out/sysid"))
    f.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    f.add_argument("--max-iter", type=_evaluations, default=10, help="function evaluations per stage (default 10)")
    f.add_argument("--no-plots", action="store_true")
    r = sub.add_parser("roundtrip", help="validate on logs of the perturbed simulated robot")
    r.add_argument("--out", type=Path, default=Path("out/sysid_roundtrip"))
    r.add_argument("--quick", action="store_true", help="the test suite's small version (motor + slide friction)")
    r.add_argument("--robot", default="shipped", choices=["shipped", "other"],
                   help="the perturbed test robot: shipped (sysid.roundtrip.perturbed) or other (perturbed_other: "
                        "every field moved the other way)")
    r.add_argument("--max-iter", type=_evaluations, default=10)
    r.add_argument("--no-plots", action="store_true")
    a = ap.parse_args(argv)
    if a.cmd != "runs" and a.out.exists() and not a.out.is_dir():
        ap.error(f"--out {a.out} is a file, not an output folder")
    if a.cmd == "runs":
        print(_runs())
        return 0
    if a.cmd == "roundtrip":
        from sysid.roundtrip import TOLERANCE, roundtrip  # noqa: PLC0415 (SciPy, MuJoCo: not for `runs`)

        t0 = time.perf_counter()
        rt = roundtrip(a.out, quick=a.quick, plots=not a.no_plots, max_nfev=a.max_iter, robot=a.robot)
        print(f"round trip in {time.perf_counter() - t0:.0f} s; report: {rt.result.report}")
        from sysid.fit import get_value  # noqa: PLC0415 (SciPy, MuJoCo: not for `runs`)

        est = {n: v for s in rt.result.stages.values() for n, v in zip(s.names, s.value, strict=True)}
        for n, e in rt.errors.items():
            t = get_value(rt.truth, rt.bias, n)
            rel = abs(est[n] - t) / abs(t) if t else float("nan")
            flag = "ok" if e <= TOLERANCE else ("ok on the value" if rel <= TOLERANCE else "missed")
            print(f"  {n:28s} error {100 * e:7.2f} % of the perturbation, {100 * rel:6.2f} % of the value  {flag}")
        return 0
    from sysid.fit import GROUND_PARAMS, MOTOR_PARAMS  # noqa: PLC0415 (SciPy, MuJoCo: not for `runs`)
    from sysid.identify import identify  # noqa: PLC0415 (SciPy, MuJoCo: not for `runs`)

    fields = [x.strip() for x in a.fields.split(",")] if a.fields else None
    known = {n for s in (*MOTOR_PARAMS, *GROUND_PARAMS) for n in (s.name, s.name.split("[")[0].split(".")[0])}
    unknown = sorted(set(fields or ()) - known)
    if unknown:
        ap.error(f"--fields: unknown {', '.join(map(repr, unknown))}; known: {', '.join(sorted(known))}")
    try:
        start = RobotParams.load(a.params) if a.params else None
        logs = []
        seen: dict[str, str] = {}  # content digest -> the --log item that gave it
        for item in a.log:
            run, sep, path = item.partition("=")
            if not sep or run not in RUNS:
                print(f"error: --log wants RUN=CSV with RUN one of {', '.join(RUNS)}, got {item!r}", file=sys.stderr)
                return 2
            if run == "wheels_off" and any(lg.run == run for lg in logs):
                print(f"error: --log {item}: a second wheels_off log (the motor fit uses one); give one",
                      file=sys.stderr)
                return 2
            digest = _digest(Path(path))
            if digest in seen:
                print(f"error: --log {item}: the same log as --log {seen[digest]} (identical content): each run "
                      "once", file=sys.stderr)
                return 2
            seen[digest] = item
            log = read_log(path, run)
            for note in log.notes:
                print(f"warning: {note}", file=sys.stderr)
            logs.append(log)
    except (LogError, InvalidParamsError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = identify(logs, start, a.out, fields, a.contact, a.max_iter, plots=not a.no_plots)
    print(f"identified in {time.perf_counter() - t0:.0f} s: {a.out / 'params.yaml'}; report: {res.report}")
    if res.skipped:
        print(f"not fitted (no given run informs them): {', '.join(res.skipped)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
