"""The benchmark report's text: ``report.md`` from the tables (:mod:`eval.report.tables`), linking the figures
(:mod:`eval.report.plots`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from eval.limits import pitch_plant, xdot_rmse_bound
from eval.push import DIRECTIONS, PushResult
from eval.report.tables import fmt
from odd_gym.tasks.scenarios import Scenario


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table of ``header`` and ``rows`` (cells already formatted)."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)



def _bound_section(policies: Sequence[str], scenarios: Sequence[Scenario], summary: Sequence[dict]) -> list[str]:
    """The xdot RMSE of each policy against the floor no controller can beat (:mod:`eval.limits`)."""
    tau = pitch_plant().tau
    bounds = {s.name: xdot_rmse_bound(s, tau) for s in scenarios}
    nominal = {(r["policy"], r["scenario"]): r["rmse_xdot"] for r in summary if "rmse_xdot" in r}
    rows = []
    for s in scenarios:
        b = bounds[s.name]
        if b <= 0:
            continue
        cells = []
        for p in policies:
            x = nominal.get((p, s.name))
            cells.append("-" if x is None else f"{fmt(x)} ({x / b:.2f}x)")
        rows.append([s.name, fmt(b), *cells])
    if not rows:
        return []
    return ["## What any controller can reach (xdot)", "",
            f"A balancing robot must roll back to lean before it speeds up: the axle speed has a right-half-plane "
            f"zero at 1/tau, tau = {tau * 1000:.0f} ms for this robot, so a step dV in the xdot command costs any "
            "causal controller at least 2 tau dV^2 of integrated squared error (`eval/limits.py`, docs/benchmark.md)."
            " The floor below is that bound summed over each scenario's xdot steps; each policy's nominal xdot RMSE "
            "as a multiple of it.", "",
            md_table(["scenario", "floor m/s", *[f"{p} m/s" for p in policies]], rows), ""]


def report_text(policies: Sequence[str], scenarios: Sequence[Scenario], summary: Sequence[dict],
                paired: Sequence[dict], checks: Sequence[dict], push: dict[str, dict[str, float]],
                push_results: Sequence[PushResult], meta: dict[str, Any], n_seeds: int,
                ranges_table: list[tuple[str, str]] | None = None, plots: bool = True,
                push_figure: bool = False) -> str:
    """``report.md``: settings (``meta``), the nominal table, the xdot floor, robustness over ``n_seeds`` randomised
    robots (0: none ran), push recovery, the paired comparison, the paper's checks and, with ``plots``, the links to
    the figures (``push_figure``: the push-recovery figure was drawn)."""
    lines = ["# ODD Gym benchmark", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "Metric definitions, scenario commands and randomisation ranges: `docs/benchmark.md`.", ""]

    lines += ["## Nominal robot (seed {})".format(meta.get("nominal seed", 0)), "",
              "RMSE of true minus commanded body velocity and of d against d(0) + integral of the commanded ddot; "
              "path error: distance of B from the reference at the same time (mean / max); closure: |B(end) - "
              "B(start)| where the reference closes; energy drawn from the battery (regeneration clamped at 0).", ""]
    hdr = ["scenario", "policy", "xdot m/s", "ydot m/s", "phidot rad/s", "ddot m/s", "d m", "path mean/max m",
           "closure m", "pitch RMS rad", "peak I A", "energy J", "gate m", "fell"]
    rows = []
    for r in summary:
        if "rmse_xdot" not in r:
            continue
        fell = "FELL" if r["fell"] else ("END STOP" if r["end_stop"] else "no")
        rows.append([r["scenario"], r["policy"], fmt(r["rmse_xdot"]), fmt(r["rmse_ydot"]), fmt(r["rmse_phidot"]),
                     fmt(r["rmse_ddot"]), fmt(r["rmse_d"], 4), f"{fmt(r['path_err_mean'])} / {fmt(r['path_err_max'])}",
                     fmt(r["closure_err"]), fmt(r["pitch_rms"], 4), fmt(r["peak_current"], 1), fmt(r["energy"], 0),
                     fmt(r["gate_clearance"]), fell])
    lines += [md_table(hdr, rows), ""]
    lines += _bound_section(policies, scenarios, summary)

    if n_seeds:
        lines += [f"## Robustness ({n_seeds} randomised robots per scenario, the same for every policy)", "",
                  "Success: completed without a fall or slide end stop and cleared every gate. Medians over seeds.",
                  ""]
        if ranges_table:
            lines += [md_table(["quantity", "range"], [list(x) for x in ranges_table]), ""]
        hdr = ["scenario", "policy", "success", "rate [95 % CI]", "falls", "end stops", "path err m", "closure m",
               "pitch RMS rad", "peak I A", "energy J"]
        rows = []
        for r in summary:
            if "robust_n" not in r:
                continue
            rows.append([r["scenario"], r["policy"], f"{r['robust_successes']}/{r['robust_n']}",
                         f"{fmt(r['robust_rate'], 2)} [{fmt(r['robust_ci_lo'], 2)}, {fmt(r['robust_ci_hi'], 2)}]",
                         str(r["robust_falls"]), str(r["robust_end_stops"]), fmt(r["robust_median_path_err_mean"]),
                         fmt(r["robust_median_closure_err"]), fmt(r["robust_median_pitch_rms"], 4),
                         fmt(r["robust_median_peak_current"], 1), fmt(r["robust_median_energy"], 0)])
        lines += [md_table(hdr, rows), ""]

    if push:
        lines += ["## Push recovery (nominal robot, standing still)", "",
                  "Largest horizontal impulse on the body survived (N s), per world direction; `>=` where even the "
                  "largest impulse tried did not make it fall.", ""]
        cap = {(r.policy, r.direction): not np.isfinite(r.failed) for r in push_results}
        rows = []
        for p, row in push.items():
            cells = [(">=" if cap.get((p, d)) else "") + fmt(row.get(d), 2) for d in DIRECTIONS]
            rows.append([p, *cells, fmt(row["min"], 2)])
        lines += [md_table(["policy", *DIRECTIONS, "min"], rows), ""]

    if paired:
        lines += [f"## Paired comparison against `{policies[0]}` (same randomised robots and seeds)", "",
                  "Success pairs; mean difference (policy - baseline) over seeds both completed, with a normal-"
                  "approximation 95 % interval.", ""]
        def ci(r: dict, k: str, nd: int) -> str:
            return f"{fmt(r[f'delta_{k}'], nd)} [{fmt(r[f'delta_{k}_lo'], nd)}, {fmt(r[f'delta_{k}_hi'], nd)}]"

        rows = [[r["scenario"], r["policy"], f"{r['both']}/{r['only_baseline']}/{r['only_policy']} of {r['n']}",
                 ci(r, "path_err_mean", 3), ci(r, "pitch_rms", 4), ci(r, "energy", 1)] for r in paired]
        lines += [md_table(["scenario", "policy", "both / only baseline / only policy", "d path err m",
                             "d pitch RMS rad", "d energy J"], rows), ""]

    if checks:
        lines += ["## The paper's reported deviations in the simulation", "",
                  "Ratios on the nominal run (and the median over the randomised seeds). Reported, not asserted.", ""]
        rows = [[c["policy"], c["claim"], c["measure"], c.get("values", ""), fmt(c["nominal"], 2),
                 fmt(c["robust_median"], 2), c["shown"]] for c in checks]
        lines += [md_table(["policy", "paper", "measure", "values (nominal)", "nominal", "randomised median",
                             "sim shows it"], rows), ""]

    if plots:
        lines += ["## Plots", "", "Each figure is a PNG and an SVG of the same name.", "",
                  "![summary](plots/summary.png)", ""]
        if push_figure:
            lines += ["![push recovery over time](plots/push.png)", ""]
        lines += [f"- [{s.title}](plots/{s.name}.png) ([svg](plots/{s.name}.svg))" for s in scenarios]
        lines += [""]
    return "\n".join(lines)
