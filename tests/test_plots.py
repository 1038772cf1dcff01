"""The report's figures: traces of pitch and wheel currents, gates drawn, push time series, palette, formats."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402

from eval import curves, report  # noqa: E402
from eval.push import PushResult, common_impulses  # noqa: E402
from eval.report import plots  # noqa: E402
from eval.runner import RunResult  # noqa: E402
from odd_gym.tasks import metrics  # noqa: E402
from odd_gym.tasks.scenarios import Gate, Scenario  # noqa: E402

DT = 0.005
#: A 3 s scenario with a gate (plots of the real ones take seconds each to write as SVG).
SHORT = Scenario(name="short", title="short", paper="", segments=((1.0, (0.0, 0.0, 0.0, 0.0)),
                                                                (1.0, (0.0, 0.3, 0.0, 0.0)),
                                                                (1.0, (0.3, 0.0, 0.0, -0.05))),
                 gates=(Gate(t0=1.2, t1=1.8, axis="x", half_width=0.065, note="test gap"),))


def _log(scenario, policy_offset: float = 0.0) -> dict:
    ref = scenario.reference(DT)
    n = len(ref.t)
    z = np.zeros((n, 1))
    cur = np.tile(np.array([1.0, 2.0, -1.0, -2.0]), (n, 1)) * np.sin(ref.t)[:, None] * 10
    return {"t": ref.t, "command": ref.command, "velocity": ref.command + policy_offset, "d": ref.d,
            "pitch": 0.05 * np.sin(ref.t), "B": np.hstack([ref.B, z]), "L": np.hstack([ref.L, z]),
            "R": np.hstack([ref.R, z]), "current": cur, "wheel_speed": np.zeros((n, 4)), "fell": np.array(False),
            "end_stop": np.array(False)}


def test_palette_keeps_controllers_apart_from_wheel_groups():
    wheel_side = set(plots.GROUP_COLORS.values()) | set(plots.WHEEL_COLORS)
    assert not set(plots.CONTROLLER_COLORS) & wheel_side
    assert len(set(plots.CONTROLLER_COLORS)) == len(plots.CONTROLLER_COLORS)
    assert plots.GROUP_COLORS["L"] == plots.WHEEL_COLORS[0] and plots.GROUP_COLORS["R"] == plots.WHEEL_COLORS[2]


def test_scenario_figure_has_traces_gates_and_both_formats(tmp_path):
    s = SHORT
    runs = []
    for k, name in enumerate(("pid", "other")):
        log = _log(s, 0.01 * k)
        m = metrics.evaluate(log, s, DT, 0.2, 0.4)
        runs.append(RunResult(name, s.name, 0, False, m, log=log))
    path = tmp_path / "h.png"
    plots.plot_scenario(s, runs, DT, path)
    svg = path.with_suffix(".svg").read_text()
    for text in ("pitch (rad)", "current (A)", "wheel 4", "C620 limit", "gate: +-65 mm in x", "gate clearance"):
        assert text in svg, text
    w, h = Image.open(path).size
    assert (w, h) == (round(14.9 * plots.DPI), round(11.0 * plots.DPI))  # figsize 4.2 * 2 + 6.5 by 11 in


def test_push_figure(tmp_path):
    t = np.arange(-300, 400) * DT
    series = [{"t": t, "pitch": 0.1 * np.exp(-np.abs(t)), "velocity": np.zeros((len(t), 4)),
               "current": np.ones((len(t), 4)), "survived": p == "pid", "impulse": 8.0, "policy": p, "direction": d}
              for p in ("pid", "learned") for d in ("+x", "-y")]
    plots.plot_push(["pid", "learned"], series, tmp_path / "push.png")
    svg = (tmp_path / "push.svg").read_text()
    assert (tmp_path / "push.png").stat().st_size > 10_000
    assert "push +x: 8.00 N s" in svg and "push -y" in svg and "learned (FELL)" in svg


def test_common_impulse_is_the_largest_every_policy_survived():
    rs = [PushResult("a", "+x", 12.0, 12.5, []), PushResult("b", "+x", 9.5, 10.0, []),
          PushResult("a", "+y", 20.0, float("inf"), []), PushResult("b", "+y", 18.0, 18.5, [])]
    assert common_impulses(rs) == {"+x": 9.5, "+y": 18.0}


@pytest.mark.integration  # the whole report with its figures, ~2 s
def test_report_links_the_push_figure_and_svgs(tmp_path):
    s = SHORT
    log = _log(s)
    m = metrics.evaluate(log, s, DT, 0.2, 0.4)
    t = np.arange(0, 100) * DT
    series = [{"t": t, "pitch": t * 0, "velocity": np.zeros((100, 4)), "current": np.zeros((100, 4)),
               "survived": True, "impulse": 5.0, "policy": "pid", "direction": "+x"}]
    path = report.write_report(tmp_path, ["pid"], [s], [RunResult("pid", s.name, 0, False, m, log=log)], [],
                               [PushResult("pid", "+x", 5.0, 5.5, [])], DT, {"date": "today"}, push_series=series)
    md = path.read_text()
    assert "![push recovery over time](plots/push.png)" in md and "(plots/short.svg)" in md
    for f in ("short.png", "short.svg", "summary.png", "summary.svg", "push.png", "push.svg"):
        assert (tmp_path / "plots" / f).is_file(), f


@pytest.mark.integration  # ~2 s of figures
def test_training_curve_figures(tmp_path):
    """The training-curve figure of docs/training.md (one run) and the ablation's (runs side by side)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("algo: sac\n")
    (run / "curve.csv").write_text("wall_s,timesteps,ep_return,ep_len,lin_rmse,falls\n"
                                   "60,1000,-5.0,400,0.12,0\n120,2000,-3.0,800,0.10,0\n")
    assert curves.main([str(run), "--png", str(tmp_path / "one.png"), "--pid-lin-rmse", "0.11"]) == 0
    assert curves.plot_curves({"a": run / "curve.csv", "b": run / "curve.csv"}, tmp_path / "two.png").is_file()
    other = tmp_path / "other"
    other.mkdir()
    (other / "curve.csv").write_text((run / "curve.csv").read_text())
    assert curves.main([str(run), str(other), "--png", str(tmp_path / "three.png"), "--pid-lin-rmse", "0.11"]) == 0
    assert (tmp_path / "three.png").stat().st_size > 0
    assert (tmp_path / "one.png").stat().st_size > 0
