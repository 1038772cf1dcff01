"""The benchmark report: a Markdown file, CSV files and plots in the style of the paper's Fig. 7 and 8.

:func:`write_report` takes the nominal runs (with their logs), the randomised runs (metrics only) and the push
results, and writes into ``out``:

* ``report.md`` -- settings, the nominal table, robustness (success rate with a 95 % Wilson interval), push
  recovery, the paired comparison against the first policy (when there are several), the paper's reported
  deviations as the simulation shows them, links to the plots;
* ``results.csv`` -- one row per run (nominal and randomised; metrics and the drawn randomisation);
  ``summary.csv`` -- one row per policy x scenario; ``push.csv`` -- one row per policy x direction;
* ``plots/<scenario>.png`` -- paths of B, L, R against their references in the world xy plane with the scenario's
  gates, the four wheel currents, and d, the four body velocities and the pitch over time with their commands;
  ``plots/summary.png`` -- bar charts; ``plots/push.png`` -- push recovery over time. Each also as ``.svg``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eval.push import DIRECTIONS, PushResult, summarize
from eval.runner import RunResult
from odd_gym.params import C620_MAX_CURRENT_A
from odd_gym.tasks import metrics
from odd_gym.tasks.scenarios import Scenario

METRIC_COLUMNS = (
    "rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot", "rmse_d", "path_err_mean", "path_err_max", "end_err",
    "closure_err", "heading_err_end", "pitch_rms", "peak_current", "energy", "energy_net", "gate_clearance",
    "fell", "end_stop", "completed", "success", "t_end",
    "rmse_xdot_dchange", "rmse_ydot_dchange", "rmse_phidot_dchange",
    "rmse_xdot_dsteady", "rmse_ydot_dsteady", "rmse_phidot_dsteady", "rmse_xdot_ylegs",
)


def _f(x: Any, nd: int = 3) -> str:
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


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# Aggregation
# ---------------------------------------------------------------------------------------------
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
            return _check(p, claim, measure, r_nom, r_rob, thr, f"{_f(a_nom, 4)} / {_f(b_nom, 4)}", a_nom, floor)

        checks.append(ratio_check(
            "(d) ydot+phidot closes worse than (c) xdot+phidot (collinear wheels' extra angular velocity)",
            "closure (d) / closure (c)", ("d_circle_y", "closure_err"), ("c_circle_x", "closure_err"), 1.0))
        # d changes disturb ydot (f) much more than xdot (e): compare the *relative* rise of each axis' error
        # while d changes (absolute RMSEs mostly reflect how well each axis is tracked at all).
        rel, txt = {}, {}
        for s, k in (("f_d_change_y", "ydot"), ("e_d_change_x", "xdot")):
            num, den = get(p, s, f"rmse_{k}_dchange"), get(p, s, f"rmse_{k}_dsteady")
            rel[s] = (ratio(num[0], den[0]), ratio(num[1], den[1]))
            txt[s] = f"{_f(num[0], 4)} / {_f(den[0], 4)}"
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
                           "values": f"{_f(v, 4)} m/s",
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


# ---------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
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
    rows = []
    for kind, rs in (("nominal", nominal), ("randomized", robust)):
        for r in rs:
            row: dict[str, Any] = {"policy": r.policy, "scenario": r.scenario, "kind": kind, "seed": r.seed}
            row.update({k: r.metrics.get(k) for k in METRIC_COLUMNS})
            row.update({f"rand_{k}": v for k, v in r.drawn.items()})
            row["wall_s"] = round(r.wall_s, 3)
            rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------
#: m/s: an RMSE below this while d changes counts as no disturbance in the paper checks.
DISTURBANCE_FLOOR = 0.01

#: Wheel groups and B in the path plots (the convention of docs/img/model.png: left blue, right red).
GROUP_COLORS = {"L": "tab:blue", "R": "tab:red", "B": "black"}
#: Wheel currents: the left group's wheels 1, 2 in blues, the right group's 3, 4 in reds.
WHEEL_COLORS = ("tab:blue", "#7fb2e5", "tab:red", "#f29b9b")
#: Controllers, in policy order: none of them is a wheel group's or a wheel's colour.
CONTROLLER_COLORS = ("tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
#: Raster resolution of the PNGs; an SVG is written beside each.
DPI = 150
GATE_COLOR = "0.55"


def _controller_color(j: int) -> str:
    return CONTROLLER_COLORS[j % len(CONTROLLER_COLORS)]


def _save(fig: Any, path: Path) -> None:
    """``path`` (PNG, :data:`DPI`) and the same figure as SVG beside it (text kept as text: smaller, searchable)."""
    import matplotlib
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=DPI)
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(Path(path).with_suffix(".svg"))
    plt.close(fig)


def _gate_rows(t: np.ndarray, gate: Any) -> tuple[int, int] | None:
    """Log rows [k0, k1) inside the gate's time window; None when the run ended before the gate closed."""
    k0 = int(np.searchsorted(t, gate.t0 - 1e-9))
    k1 = int(np.searchsorted(t, gate.t1 + 1e-9))
    if k0 >= len(t) or t[-1] < gate.t1 - 1e-9:
        return None
    return k0, k1


def _draw_gates(ax: Any, scenario: Scenario, log: dict, ref: Any) -> None:
    """The corridor each of B, L, R must stay in while a gate is open (:class:`odd_gym.tasks.scenarios.Gate`): its
    reference path from where it was at the gate's start, +- half_width along the gate's axis."""
    t = np.asarray(log["t"], dtype=float)
    for n, g in enumerate(scenario.gates):
        rows = _gate_rows(t, g)
        if rows is None:
            continue
        k0, k1 = rows
        ax_i = 0 if g.axis == "x" else 1
        for m, (key, rr) in enumerate((("B", ref.B), ("L", ref.L), ("R", ref.R))):
            path = rr[k0:k1, :2] - rr[k0, :2] + np.asarray(log[key])[k0, :2]
            lo, hi = path.copy(), path.copy()
            lo[:, ax_i] -= g.half_width
            hi[:, ax_i] += g.half_width
            poly = np.vstack([lo, hi[::-1]])
            label = f"gate: +-{g.half_width * 1000:.0f} mm in {g.axis}" if (m == 0 and n == 0) else None
            ax.fill(poly[:, 0], poly[:, 1], facecolor=GATE_COLOR, alpha=0.25, edgecolor=GATE_COLOR, hatch="//",
                    lw=0.6, label=label, zorder=0)


def plot_scenario(scenario: Scenario, runs: Sequence[RunResult], dt: float, path: Path) -> None:
    """Fig. 7/8-style figure of one scenario: per policy the xy paths of B, L, R against their references (with
    the scenario's gates) and the four wheel currents; d, the four body velocities and the pitch over time against
    their commands (all policies overlaid). Writes ``path`` (PNG) and an SVG beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    runs = [r for r in runs if r.log is not None]
    npol = max(1, len(runs))
    fig = plt.figure(figsize=(max(11.0, 4.2 * npol + 6.5), 11.0), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=[npol, 2.0])  # laid out apart: the legends cannot shift rows
    gs = GridSpec(3, npol, figure=left, height_ratios=[2.0, 2.0, 1.6])
    names = [("d (m)", None), ("xdot_B (m/s)", 0), ("ydot_B (m/s)", 1), ("phidot_B (rad/s)", 2), ("ddot (m/s)", 3),
             ("pitch (rad)", "pitch")]
    tax = list(right.subplots(len(names), 1, sharex=True))
    for j, run in enumerate(runs):
        log = run.log
        B, L, R = log["B"], log["L"], log["R"]
        yaw0 = float(metrics.heading_from_groups(L[:1], R[:1])[0])
        ref = scenario.reference(dt, origin=(B[0, 0], B[0, 1]), yaw0=yaw0, d0=float(log["d"][0]))
        ax = left.add_subplot(gs[:2, j])
        _draw_gates(ax, scenario, log, ref)
        for key, rr in (("L", ref.L), ("R", ref.R), ("B", ref.B)):
            col = GROUP_COLORS[key]
            ax.plot(rr[:, 0], rr[:, 1], color=col, ls="--", lw=0.8, alpha=0.6)
            ax.plot(log[key][:, 0], log[key][:, 1], color=col, lw=1.3, label=key)
        ax.plot([B[0, 0]], [B[0, 1]], "o", color="tab:green", ms=5, label="start")
        ax.plot([B[-1, 0]], [B[-1, 1]], "ks", ms=5, label="end")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x_E (m)")
        ax.set_ylabel("y_E (m)")
        m = run.metrics
        title = f"{run.policy}: path err {m['path_err_mean']:.3f} m"
        if np.isfinite(m.get("closure_err", np.nan)):
            title += f", closure {m['closure_err']:.3f} m"
        if np.isfinite(m.get("gate_clearance", np.nan)):
            title += f", gate clearance {m['gate_clearance'] * 1000:.0f} mm"
        if m["fell"] or m["end_stop"]:
            title += " (FELL)" if m["fell"] else " (END STOP)"
        ax.set_title(title, fontsize=9, color=_controller_color(j))
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, frameon=False)
        t = log["t"]
        cax = left.add_subplot(gs[2, j])
        cur = np.asarray(log["current"], dtype=float)
        for w in range(cur.shape[1]):
            cax.plot(t, cur[:, w], color=WHEEL_COLORS[w], lw=0.7, label=f"wheel {w + 1}")
        for sgn in (1, -1):
            cax.axhline(sgn * C620_MAX_CURRENT_A, color="k", ls=":", lw=0.8,
                        label="C620 limit" if sgn > 0 else None)
        peak = float(np.max(np.abs(cur))) if cur.size else float("nan")
        cax.set_title(f"{run.policy}: wheel currents (peak {peak:.1f} A)", fontsize=8, color=_controller_color(j))
        cax.set_xlabel("t (s)")
        cax.set_ylabel("current (A)", fontsize=8)
        cax.tick_params(labelsize=7)
        cax.set_ylim(-1.15 * C620_MAX_CURRENT_A, 1.15 * C620_MAX_CURRENT_A)
        cax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=5, frameon=False)
        col = _controller_color(j)
        for i, (_name, c) in enumerate(names):
            a = tax[i]
            if c is None:
                if j == 0:
                    a.plot(ref.t[: len(t)], ref.d[: len(t)], "k--", lw=1.0, label="reference")
                a.plot(t, log["d"], color=col, lw=1.1, label=run.policy)
            elif c == "pitch":
                a.plot(t, log["pitch"], color=col, lw=1.0, label=run.policy)
            else:
                if j == 0:
                    a.plot(t, log["command"][:, c], "k--", lw=1.0, label="command")
                a.plot(t, log["velocity"][:, c], color=col, lw=1.0, label=run.policy)
    for i, (name, _) in enumerate(names):
        a = tax[i]
        a.set_ylabel(name, fontsize=8)
        a.tick_params(labelsize=7)
        if i < len(names) - 1:
            a.tick_params(labelbottom=False)
        for n, g in enumerate(scenario.gates):
            a.axvspan(g.t0, g.t1, color=GATE_COLOR, alpha=0.18, lw=0, label="gate" if (i == 0 and n == 0) else None)
    tax[-1].set_xlabel("t (s)")
    tax[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scenario.title}  [{scenario.paper or 'benchmark'}]  (dashed: reference / command)", fontsize=10)
    _save(fig, path)


def plot_summary(policies: Sequence[str], scenarios: Sequence[Scenario], summary: Sequence[dict],
                 push: dict[str, dict[str, float]], path: Path) -> None:
    """Bar charts: nominal path error, success under randomisation (Wilson 95 % CI), push recovery."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(r["policy"], r["scenario"]): r for r in summary}
    names = [s.name for s in scenarios]
    x = np.arange(len(names))
    width = 0.8 / max(1, len(policies))
    npanel = 3 if push else 2
    fig, axes = plt.subplots(npanel, 1, figsize=(max(8.0, 0.9 * len(names) + 3), 3.2 * npanel), constrained_layout=True)
    for j, p in enumerate(policies):
        col = _controller_color(j)
        pe = [by.get((p, n), {}).get("path_err_mean", np.nan) for n in names]
        axes[0].bar(x + j * width, pe, width, color=col, label=p)
        rate = np.array([by.get((p, n), {}).get("robust_rate", np.nan) for n in names], dtype=float)
        lo = np.array([by.get((p, n), {}).get("robust_ci_lo", np.nan) for n in names], dtype=float)
        hi = np.array([by.get((p, n), {}).get("robust_ci_hi", np.nan) for n in names], dtype=float)
        axes[1].bar(x + j * width, rate, width, color=col, label=p,
                    yerr=np.vstack([np.nan_to_num(rate - lo), np.nan_to_num(hi - rate)]), capsize=3)
        if push:
            dirs = list(DIRECTIONS)
            axes[2].bar(np.arange(len(dirs)) + j * width, [push.get(p, {}).get(d, np.nan) for d in dirs], width,
                        color=col, label=p)
            axes[2].set_xticks(np.arange(len(dirs)) + 0.4 - width / 2, dirs)
    for a in axes[:2]:
        a.set_xticks(x + 0.4 - width / 2, names, rotation=25, ha="right", fontsize=8)
    axes[0].set_ylabel("path error mean (m)\nnominal")
    axes[1].set_ylabel("success rate\nrandomised (95 % CI)")
    axes[1].set_ylim(0, 1.05)
    if push:
        axes[2].set_ylabel("largest survived\nimpulse (N s)")
    axes[0].legend(fontsize=8)
    _save(fig, path)


def plot_push(policies: Sequence[str], series: Sequence[dict], path: Path, before_s: float = 0.3) -> None:
    """Push recovery over time: per world direction (columns) the pitch, the body velocity along the push and the
    largest |wheel current| of every policy after the same push (the largest impulse all policies survived in that
    direction, :func:`eval.push.common_impulses`); t = 0 at the push."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dirs = [d for d in DIRECTIONS if any(s["direction"] == d for s in series)]
    if not dirs:
        return
    fig, axes = plt.subplots(3, len(dirs), figsize=(3.6 * len(dirs) + 1.0, 7.5), sharex=True, squeeze=False,
                             constrained_layout=True)
    for c, d in enumerate(dirs):
        comp = 0 if d.endswith("x") else 1
        impulse = None
        for s in series:
            if s["direction"] != d or s["policy"] not in policies:
                continue
            col = _controller_color(list(policies).index(s["policy"]))
            t = s["t"]
            keep = t >= -before_s
            label = s["policy"] + ("" if s["survived"] else " (FELL)")
            axes[0, c].plot(t[keep], s["pitch"][keep], color=col, lw=1.0, label=label)
            axes[1, c].plot(t[keep], s["velocity"][keep, comp], color=col, lw=1.0, label=label)
            axes[2, c].plot(t[keep], np.max(np.abs(s["current"][keep]), axis=1), color=col, lw=1.0, label=label)
            impulse = s["impulse"]
        axes[0, c].set_title(f"push {d}: {impulse:.2f} N s" if impulse is not None else f"push {d}", fontsize=9)
        axes[2, c].axhline(C620_MAX_CURRENT_A, color="k", ls=":", lw=0.8, label="C620 limit")
        axes[2, c].set_xlabel("t after the push (s)")
        for r in range(3):
            axes[r, c].axvline(0.0, color="0.4", lw=0.6, ls="--")
            axes[r, c].tick_params(labelsize=7)
    axes[0, 0].set_ylabel("pitch (rad)")
    axes[1, 0].set_ylabel("velocity along the push\n(m/s, xdot_B or ydot_B)")
    axes[2, 0].set_ylabel("max |wheel current| (A)")
    axes[0, 0].legend(fontsize=7)
    axes[2, 0].legend(fontsize=7)
    fig.suptitle("Push recovery, standing: each policy after the largest push all of them survived", fontsize=10)
    _save(fig, path)


# ---------------------------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------------------------
def _bound_section(policies: Sequence[str], scenarios: Sequence[Scenario], summary: Sequence[dict]) -> list[str]:
    """The xdot RMSE of each policy against the floor no controller can beat (:mod:`eval.limits`)."""
    from eval.limits import pitch_plant, xdot_rmse_bound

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
            cells.append("-" if x is None else f"{_f(x)} ({x / b:.2f}x)")
        rows.append([s.name, _f(b), *cells])
    if not rows:
        return []
    return ["## What any controller can reach (xdot)", "",
            f"A balancing robot must roll back to lean before it speeds up: the axle speed has a right-half-plane "
            f"zero at 1/tau, tau = {tau * 1000:.0f} ms for this robot, so a step dV in the xdot command costs any "
            "causal controller at least 2 tau dV^2 of integrated squared error (`eval/limits.py`, docs/benchmark.md)."
            " The floor below is that bound summed over each scenario's xdot steps; each policy's nominal xdot RMSE "
            "as a multiple of it.", "",
            _md_table(["scenario", "floor m/s", *[f"{p} m/s" for p in policies]], rows), ""]


def write_report(out: Path, policies: Sequence[str], scenarios: Sequence[Scenario], nominal: Sequence[RunResult],
                 robust: Sequence[RunResult], push_results: Sequence[PushResult], dt: float,
                 meta: dict[str, Any], ranges_table: list[tuple[str, str]] | None = None,
                 plots: bool = True, push_series: Sequence[dict] = ()) -> Path:
    """Write report.md, the CSVs and the plots into ``out``; return the path of report.md.

    ``push_series``: :func:`eval.push.push_series` records for the push-recovery figure (``plots/push.png``)."""
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    summary = summary_rows(policies, scenarios, nominal, robust)
    paired = paired_rows(policies, scenarios, robust)
    checks = [c for c in paper_checks(policies, nominal, robust) if c["shown"] != "n/a"]
    push = summarize(list(push_results)) if push_results else {}
    _write_csv(out / "results.csv", result_rows(nominal, robust))
    _write_csv(out / "summary.csv", summary)
    if push_results:
        _write_csv(out / "push.csv", [{"policy": r.policy, "direction": r.direction, "survived_Ns": r.survived,
                                       "failed_Ns": r.failed, "trials": len(r.trials)} for r in push_results])
    if checks:
        _write_csv(out / "paper_checks.csv", checks)
    if plots:
        for s in scenarios:
            plot_scenario(s, [r for r in nominal if r.scenario == s.name], dt, out / "plots" / f"{s.name}.png")
        plot_summary(policies, scenarios, summary, push, out / "plots" / "summary.png")
        if push_series:
            plot_push(policies, push_series, out / "plots" / "push.png")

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
        rows.append([r["scenario"], r["policy"], _f(r["rmse_xdot"]), _f(r["rmse_ydot"]), _f(r["rmse_phidot"]),
                     _f(r["rmse_ddot"]), _f(r["rmse_d"], 4), f"{_f(r['path_err_mean'])} / {_f(r['path_err_max'])}",
                     _f(r["closure_err"]), _f(r["pitch_rms"], 4), _f(r["peak_current"], 1), _f(r["energy"], 0),
                     _f(r["gate_clearance"]), fell])
    lines += [_md_table(hdr, rows), ""]
    lines += _bound_section(policies, scenarios, summary)

    if robust:
        n_seeds = len({r.seed for r in robust})
        lines += [f"## Robustness ({n_seeds} randomised robots per scenario, the same for every policy)", "",
                  "Success: completed without a fall or slide end stop and cleared every gate. Medians over seeds.",
                  ""]
        if ranges_table:
            lines += [_md_table(["quantity", "range"], [list(x) for x in ranges_table]), ""]
        hdr = ["scenario", "policy", "success", "rate [95 % CI]", "falls", "end stops", "path err m", "closure m",
               "pitch RMS rad", "peak I A", "energy J"]
        rows = []
        for r in summary:
            if "robust_n" not in r:
                continue
            rows.append([r["scenario"], r["policy"], f"{r['robust_successes']}/{r['robust_n']}",
                         f"{_f(r['robust_rate'], 2)} [{_f(r['robust_ci_lo'], 2)}, {_f(r['robust_ci_hi'], 2)}]",
                         str(r["robust_falls"]), str(r["robust_end_stops"]), _f(r["robust_median_path_err_mean"]),
                         _f(r["robust_median_closure_err"]), _f(r["robust_median_pitch_rms"], 4),
                         _f(r["robust_median_peak_current"], 1), _f(r["robust_median_energy"], 0)])
        lines += [_md_table(hdr, rows), ""]

    if push:
        lines += ["## Push recovery (nominal robot, standing still)", "",
                  "Largest horizontal impulse on the body survived (N s), per world direction; `>=` where even the "
                  "largest impulse tried did not make it fall.", ""]
        cap = {(r.policy, r.direction): not np.isfinite(r.failed) for r in push_results}
        rows = []
        for p, row in push.items():
            cells = [(">=" if cap.get((p, d)) else "") + _f(row.get(d), 2) for d in DIRECTIONS]
            rows.append([p, *cells, _f(row["min"], 2)])
        lines += [_md_table(["policy", *DIRECTIONS, "min"], rows), ""]

    if paired:
        lines += [f"## Paired comparison against `{policies[0]}` (same randomised robots and seeds)", "",
                  "Success pairs; mean difference (policy - baseline) over seeds both completed, with a normal-"
                  "approximation 95 % interval.", ""]
        def ci(r: dict, k: str, nd: int) -> str:
            return f"{_f(r[f'delta_{k}'], nd)} [{_f(r[f'delta_{k}_lo'], nd)}, {_f(r[f'delta_{k}_hi'], nd)}]"

        rows = [[r["scenario"], r["policy"], f"{r['both']}/{r['only_baseline']}/{r['only_policy']} of {r['n']}",
                 ci(r, "path_err_mean", 3), ci(r, "pitch_rms", 4), ci(r, "energy", 1)] for r in paired]
        lines += [_md_table(["scenario", "policy", "both / only baseline / only policy", "d path err m",
                             "d pitch RMS rad", "d energy J"], rows), ""]

    if checks:
        lines += ["## The paper's reported deviations in the simulation", "",
                  "Ratios on the nominal run (and the median over the randomised seeds). Reported, not asserted.", ""]
        rows = [[c["policy"], c["claim"], c["measure"], c.get("values", ""), _f(c["nominal"], 2),
                 _f(c["robust_median"], 2), c["shown"]] for c in checks]
        lines += [_md_table(["policy", "paper", "measure", "values (nominal)", "nominal", "randomised median",
                             "sim shows it"], rows), ""]

    if plots:
        lines += ["## Plots", "", "Each figure is a PNG and an SVG of the same name.", "",
                  "![summary](plots/summary.png)", ""]
        if push_series:
            lines += ["![push recovery over time](plots/push.png)", ""]
        lines += [f"- [{s.title}](plots/{s.name}.png) ([svg](plots/{s.name}.svg))" for s in scenarios]
        lines += [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
