"""The benchmark report's tables: the rows of its CSV files and Markdown tables, computed from the runs.

:func:`summary_rows` (one row per policy x scenario: nominal metrics, randomised success with its Wilson interval and
medians over seeds), :func:`paired_rows` (each policy against the first on the same randomised robots),
:func:`paper_checks` (the deviations the paper reports, as the simulation shows them), :func:`result_rows` (one row
per run) and :func:`write_csv`. No plotting and no Markdown here (:mod:`eval.report.plots`,
:mod:`eval.report.markdown`).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eval.runner import RunResult
from odd_gym.tasks import metrics
from odd_gym.tasks.scenarios import Scenario

METRIC_COLUMNS = (
    "rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot", "rmse_d", "path_err_mean", "path_err_max", "end_err",
    "closure_err", "heading_err_end", "pitch_rms", "peak_current", "energy", "energy_net", "gate_clearance",
    "fell", "end_stop", "completed", "success", "t_end",
    "rmse_xdot_dchange", "rmse_ydot_dchange", "rmse_phidot_dchange",
    "rmse_xdot_dsteady", "rmse_ydot_dsteady", "rmse_phidot_dsteady", "rmse_xdot_ylegs",
)


#: m/s: an RMSE below this while d changes counts as no disturbance in the paper checks.
DISTURBANCE_FLOOR = 0.01


def fmt(x: Any, nd: int = 3) -> str:
    """``x`` as a table cell: ``nd`` decimals, yes/no for a flag, ``-`` for None or NaN."""
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{nd}f}"


def _nanmedian(v: Sequence[float]) -> float:
    a = np.asarray([float(x) for x in v], dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else float("nan")


def summary_rows(policies: Sequence[str], scenarios: Sequence[Scenario], nominal: Sequence[RunResult],
                 robust: Sequence[RunResult]) -> list[dict[str, Any]]:
    """One dict per policy x scenario: nominal metrics, robust success (Wilson CI) and medians over seeds."""
    nom = {(r.policy, r.scenario): r.metrics for r in nominal}
    rows = []
    for s in scenarios:
        for p in policies:
            row: dict[str, Any] = {"policy": p, "scenario": s.name}
            for k, v in nom.get((p, s.name), {}).items():
                row[k] = v
            rs = [r.metrics for r in robust if r.policy == p and r.scenario == s.name]
            if rs:
                sm = metrics.success_summary([m["success"] for m in rs])
                row.update({f"robust_{k}": v for k, v in sm.items()})
                row["robust_falls"] = int(sum(bool(m["fell"]) for m in rs))
                row["robust_end_stops"] = int(sum(bool(m["end_stop"]) for m in rs))
                for k in ("path_err_mean", "closure_err", "pitch_rms", "peak_current", "energy", "rmse_xdot",
                          "rmse_ydot", "rmse_phidot", "rmse_d"):
                    row[f"robust_median_{k}"] = _nanmedian([m[k] for m in rs])
            rows.append(row)
    return rows


def paired_rows(policies: Sequence[str], scenarios: Sequence[Scenario], robust: Sequence[RunResult]) -> list[dict]:
    """Each policy after the first against the first, seed by seed on the randomised runs."""
    if len(policies) < 2:
        return []
    base = policies[0]
    by = {(r.policy, r.scenario, r.seed): r.metrics for r in robust}
    seeds = sorted({r.seed for r in robust})
    rows = []
    for s in scenarios:
        for p in policies[1:]:
            pairs = [(by.get((base, s.name, k)), by.get((p, s.name, k))) for k in seeds]
            pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
            if not pairs:
                continue
            both = sum(a["success"] and b["success"] for a, b in pairs)
            only_a = sum(a["success"] and not b["success"] for a, b in pairs)
            only_b = sum(b["success"] and not a["success"] for a, b in pairs)
            row = {"scenario": s.name, "policy": p, "baseline": base, "n": len(pairs), "both": both,
                   "only_baseline": only_a, "only_policy": only_b}
            for k in ("path_err_mean", "pitch_rms", "energy"):
                ok = [(a[k], b[k]) for a, b in pairs if a["completed"] and b["completed"]]
                d = metrics.paired_difference(np.array([x for x, _ in ok]), np.array([y for _, y in ok]))
                row[f"delta_{k}"], row[f"delta_{k}_lo"], row[f"delta_{k}_hi"] = d["mean"], d["lo"], d["hi"]
            rows.append(row)
    return rows


def paper_checks(policies: Sequence[str], nominal: Sequence[RunResult], robust: Sequence[RunResult]) -> list[dict]:
    """The deviations section VI reports, measured in the simulation (nominal run, and median over the seeds)."""
    nom = {(r.policy, r.scenario): r.metrics for r in nominal}
    rob: dict[tuple[str, str], list[dict]] = {}
    for r in robust:
        rob.setdefault((r.policy, r.scenario), []).append(r.metrics)

    def get(p: str, s: str, k: str) -> tuple[float, float]:
        a = nom.get((p, s), {}).get(k, float("nan"))
        b = _nanmedian([m[k] for m in rob.get((p, s), [])])
        return float(a), b

    def ratio(x: float, y: float) -> float:
        return x / y if (np.isfinite(x) and np.isfinite(y) and y > 0) else float("nan")

    checks = []
    for p in policies:
        # (nominal, randomised median) of a ratio of two metrics, and a rule for "shown".
        def ratio_check(claim: str, measure: str, num: tuple[str, str], den: tuple[str, str], thr: float,
                        floor: float = 0.0, p: str = p) -> dict:
            a_nom, a_rob = get(p, *num)
            b_nom, b_rob = get(p, *den)
            r_nom, r_rob = ratio(a_nom, b_nom), ratio(a_rob, b_rob)
            return _check(p, claim, measure, r_nom, r_rob, thr, f"{fmt(a_nom, 4)} / {fmt(b_nom, 4)}", a_nom, floor)

        checks.append(ratio_check(
            "(d) ydot+phidot closes worse than (c) xdot+phidot (collinear wheels' extra angular velocity)",
            "closure (d) / closure (c)", ("d_circle_y", "closure_err"), ("c_circle_x", "closure_err"), 1.0))
        # d changes disturb ydot (f) much more than xdot (e): compare the *relative* rise of each axis' error
        # while d changes (absolute RMSEs mostly reflect how well each axis is tracked at all).
        rel, txt = {}, {}
        for s, k in (("f_d_change_y", "ydot"), ("e_d_change_x", "xdot")):
            num, den = get(p, s, f"rmse_{k}_dchange"), get(p, s, f"rmse_{k}_dsteady")
            rel[s] = (ratio(num[0], den[0]), ratio(num[1], den[1]))
            txt[s] = f"{fmt(num[0], 4)} / {fmt(den[0], 4)}"
        checks.append(_check(
            p, "d changes disturb ydot_B (f) much more than xdot_B (e)",
            "[ydot RMSE during / without d change in (f)] / [xdot RMSE during / without d change in (e)]",
            ratio(rel["f_d_change_y"][0], rel["e_d_change_x"][0]),
            ratio(rel["f_d_change_y"][1], rel["e_d_change_x"][1]), 2.0,
            f"(f) {txt['f_d_change_y']}; (e) {txt['e_d_change_x']}", get(p, "f_d_change_y", "rmse_ydot_dchange")[0],
            DISTURBANCE_FLOOR))
        checks.append(_check(p, "(e) xdot_B is minimally affected by changes in d",
                             "xdot RMSE during / without d change in (e) (shown if < 1.5)", *rel["e_d_change_x"], -1.5,
                             txt["e_d_change_x"]))
        checks.append(_check(p, "(f) ydot_B is significantly influenced by changes in d",
                             "ydot RMSE during / without d change in (f)", *rel["f_d_change_y"], 1.5,
                             txt["f_d_change_y"], get(p, "f_d_change_y", "rmse_ydot_dchange")[0], DISTURBANCE_FLOOR))
        checks.append(ratio_check(
            "(f) the B_x balancing induces B_x motion, particularly when d changes",
            "xdot_B (commanded 0) RMS during / without d change in (f)",
            ("f_d_change_y", "rmse_xdot_dchange"), ("f_d_change_y", "rmse_xdot_dsteady"), 1.5, DISTURBANCE_FLOOR))
        checks.append(ratio_check(
            "(g) phidot_B is largely unaffected by changes in d",
            "phidot RMSE during / without d change in (g) (shown if < 1.5)",
            ("g_d_change_turn", "rmse_phidot_dchange"), ("g_d_change_turn", "rmse_phidot_dsteady"), -1.5))
        # (a): the square's curvature from pitching (B_x balancing) during the B_y legs.
        a = nom.get((p, "a_square"))
        if a is not None:
            v = a.get("rmse_xdot_ylegs", float("nan"))
            checks.append({"policy": p, "claim": "(a) B_y legs of the square bend: the B_x balancing moves B along B_x",
                           "measure": "xdot_B RMS (m/s) in the settled B_y legs of (a)", "nominal": v,
                           "robust_median": _nanmedian([m.get("rmse_xdot_ylegs", np.nan)
                                                        for m in rob.get((p, "a_square"), [])]),
                           "values": f"{fmt(v, 4)} m/s",
                           "shown": "n/a" if not np.isfinite(v) else ("yes" if v > 0.01 else "no")})
    return checks


def _check(policy: str, claim: str, measure: str, nominal: float, robust: float, thr: float,
           values: str = "", size: float = float("inf"), floor: float = 0.0) -> dict:
    """A paper check: shown if the nominal ratio exceeds ``thr`` (> 0; "partly" above 1) or is below ``-thr``.
    A disturbance claim (thr > 0) also needs the disturbed error ``size`` to reach ``floor``: a ratio of two
    sub-mm/s errors is no disturbance."""
    if not np.isfinite(nominal):
        shown = "n/a"
    elif thr > 0 and size < floor:
        shown = f"no (< {floor:g} m/s)"
    elif thr > 0:
        shown = "yes" if nominal > thr else ("partly" if nominal > 1.0 else "no")
    else:
        shown = "yes" if nominal < -thr else "no"
    return {"policy": policy, "claim": claim, "measure": measure, "values": values, "nominal": nominal,
            "robust_median": robust, "shown": shown}



def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``rows`` as a CSV file, the columns in order of first appearance (flags as 0/1)."""
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (int(v) if isinstance(v, (bool, np.bool_)) else v) for k, v in r.items()})


def result_rows(nominal: Sequence[RunResult], robust: Sequence[RunResult]) -> list[dict[str, Any]]:
    """One row per run (``results.csv``): its kind, seed, metrics and drawn randomisation."""
    rows = []
    for kind, rs in (("nominal", nominal), ("randomized", robust)):
        for r in rs:
            row: dict[str, Any] = {"policy": r.policy, "scenario": r.scenario, "kind": kind, "seed": r.seed}
            row.update({k: r.metrics.get(k) for k in METRIC_COLUMNS})
            row.update({f"rand_{k}": v for k, v in r.drawn.items()})
            rows.append(row)
    return rows
