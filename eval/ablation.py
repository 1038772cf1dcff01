"""Seeds of training variants against the PID, as mean +- std over seeds: what the RL phase moved.

    python -m eval.ablation out/ablation --group clone=clone_s1,clone_s2,clone_s3 --group rl=rl_s1,rl_s2,rl_s3
        [--baseline pid] [--also lqr]

Reads a benchmark folder (``python -m eval.benchmark --policies pid lqr FILE.onnx ... --out DIR``; a policy given as
a file is named by its path, as given there) and prints, per group of policies (one training variant, one policy per
seed), the mean and standard deviation over its seeds of each figure against the baseline (:func:`eval.goals.figures`
of the benchmark's own rows) with the RL issue's targets:

* per channel (xdot, ydot, phidot, ddot) the mean RMSE over the paper scenarios over the baseline's (<= 0.95x); xdot
  also as its excess over the floor no controller can beat (<= 0.7x the baseline's excess);
* the smallest push survived over +-x and +-y over the baseline's (>= 1.5x);
* battery energy, the worst scenario over the baseline's (<= 1.0x in every scenario);
* randomised success (>= the ``--also`` policy's, the LQR's by default), falls and slide end stops.

A group's target counts as met only when its *mean* over seeds meets it; the spread says how much a single seed
could differ. Writes ``ablation.md`` beside the benchmark's report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from eval.curves import check_curves, check_output, plot_curves
from eval.goals import COMPONENTS, figures


def _ratios(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    out = {f"{c}": a[f"rmse_{c}"] / b[f"rmse_{c}"] for c in COMPONENTS}
    out["xdot excess"] = a["xdot_excess"] / b["xdot_excess"]
    if "push_min" in a and "push_min" in b:
        out["push"] = a["push_min"] / b["push_min"]
    en = [a[k] / b[k] for k in a if k.startswith("energy:") and b.get(k)]
    out["energy worst"] = float(max(en))
    out["success"] = a["robust_successes"] / a["robust_runs"] if a["robust_runs"] else float("nan")
    out["falls + end stops"] = a["falls"] + a["end_stops"]
    return out


#: figure -> (target, "<=" or ">=") of the RL issue; success is checked against the --also policy's.
TARGETS = {"xdot": (0.95, "<="), "ydot": (0.95, "<="), "phidot": (0.95, "<="), "ddot": (0.95, "<="),
           "xdot excess": (0.7, "<="), "push": (1.5, ">="), "energy worst": (1.0, "<=")}


def summarise(bench: Path, groups: dict[str, list[str]], baseline: str = "pid",
              also: str | None = "lqr") -> str:
    """The markdown table of the module docstring."""
    b = figures(bench, baseline)
    rows = {g: [_ratios(figures(bench, p), b) for p in pols] for g, pols in groups.items()}
    ref = _ratios(figures(bench, also), b)["success"] if also else None
    keys = list(next(iter(rows.values()))[0])
    head = f"| figure (x {baseline}) | target | " + " | ".join(
        f"{g} ({len(groups[g])} seed{'' if len(groups[g]) == 1 else 's'})" for g in groups) + " |"
    lines = [f"# Training variants over seeds against {baseline} ({bench})", "", head,
             "|" + "---|" * (len(groups) + 2)]
    for k in keys:
        if k in TARGETS:
            t, op = TARGETS[k]
            tgt = f"{op} {t:g}"
        elif k == "success" and ref is not None:
            t, op, tgt = ref, ">=", f">= {also}'s {ref:.3f}"
        else:
            t, op, tgt = None, "", "-"
        cells = []
        for g in groups:
            v = np.array([r[k] for r in rows[g]], dtype=float)
            m, s = float(np.mean(v)), float(np.std(v))
            ok = "" if t is None else (" yes" if (m <= t if op == "<=" else m >= t) else " **no**")
            per = ", ".join(f"{x:.3g}" for x in v)
            cells.append(f"{m:.3f} +- {s:.3f}{ok} ({per})")
        lines.append(f"| {k} | {tgt} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.ablation", description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path, help="a benchmark output folder (summary.csv, push.csv)")
    ap.add_argument("--curves", nargs="*", default=[], metavar="NAME=CURVE.csv",
                    help="also plot these runs' training curves into BENCH/curves.png")
    ap.add_argument("--group", action="append", required=True, metavar="NAME=P1,P2,...",
                    help="a training variant and its policies (one per seed); repeat for each variant")
    ap.add_argument("--baseline", default="pid")
    ap.add_argument("--also", default="lqr", help="the policy whose randomised success is the target (or '')")
    args = ap.parse_args(argv)
    groups: dict[str, list[str]] = {}
    for g in args.group:
        name, sep, pols = g.partition("=")
        groups[name] = [p for p in pols.split(",") if p]
        if not sep or not name or not groups[name]:
            ap.error(f"--group {g!r}: expected NAME=P1,P2,...")
    pairs = [c.partition("=") for c in args.curves]
    if any(not sep or not n or not p for n, sep, p in pairs):
        ap.error("--curves: expected NAME=CURVE.csv items")
    curves = {n: Path(p) for n, _, p in pairs}
    try:
        check_curves(list(curves.values()))  # read before anything is written
        check_output(args.bench / "curves.png", list(curves.values()))
        text = summarise(args.bench, groups, args.baseline, args.also or None)
    except KeyError as exc:  # a column of summary.csv / push.csv
        print(f"eval.ablation: error: {args.bench}: no column {exc} (not a benchmark folder?)", file=sys.stderr)
        return 2
    except (OSError, ValueError, ZeroDivisionError) as exc:  # CurveError is a ValueError
        print(f"eval.ablation: error: {exc}", file=sys.stderr)
        return 2
    (args.bench / "ablation.md").write_text(text)
    if curves:
        print(f"wrote {plot_curves(curves, args.bench / 'curves.png')}")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
