"""The benchmark report's figures (matplotlib, imported only when a figure is drawn), in the style of the paper's
Fig. 7 and 8: :func:`plot_scenario` (paths of B, L, R against their references with the gates, wheel currents, d,
the body velocities and the pitch over time), :func:`plot_summary` (bar charts) and :func:`plot_push` (push recovery
over time). Each writes a PNG and an SVG beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eval.push import DIRECTIONS
from eval.runner import RunResult
from odd_gym.params import C620_MAX_CURRENT_A
from odd_gym.tasks import metrics
from odd_gym.tasks.scenarios import Scenario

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
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    fig.savefig(path, dpi=DPI)
    # the constrained layout was solved drawing the PNG; the SVG keeps its positions rather than solving it again
    # (about half of a figure's time: tick-label extents of every axis)
    fig.set_layout_engine("none")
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
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)
    from matplotlib.gridspec import GridSpec  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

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
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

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
    import matplotlib  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: only when a figure is drawn)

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
