"""eval.sweep: the figures of a benchmark folder, their statistics over seeds, and a real local Ray Tune sweep of two
tiny trainings (train, export, benchmark) into the tables."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray")

from eval.sweep import FIGURES, figures, make_trials, summarize  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _write(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_figures_of_a_benchmark_folder(tmp_path):
    """Two scenarios (plus stand, left out), numbers chosen so each figure is checkable by hand."""
    base = dict(rmse_phidot=0.1, rmse_ddot=0.01, fell=0, robust_n=10)
    _write(tmp_path / "summary.csv", [
        dict(policy="pid", scenario="stand", rmse_xdot=9, rmse_ydot=9, energy=1, robust_successes=0, **base),
        dict(policy="pid", scenario="a", rmse_xdot=0.3, rmse_ydot=0.4, energy=10, robust_successes=10, **base),
        dict(policy="pid", scenario="b", rmse_xdot=0.6, rmse_ydot=0.8, energy=20, robust_successes=8, **base),
        dict(policy="x.onnx", scenario="stand", rmse_xdot=0, rmse_ydot=0, energy=1, robust_successes=10, **base),
        dict(policy="x.onnx", scenario="a", rmse_xdot=0.3, rmse_ydot=0.4, energy=30, robust_successes=9,
             **dict(base, rmse_ddot=0.03)),
        dict(policy="x.onnx", scenario="b", rmse_xdot=1.2, rmse_ydot=1.6, energy=20, robust_successes=10,
             **dict(base, fell=1)),
    ])
    _write(tmp_path / "push.csv", [dict(policy=p, direction=d, survived_Ns=v) for p, vals in
                                   (("pid", (16, 16, 10, 11)), ("x.onnx", (15, 17, 20, 20)))
                                   for d, v in zip(("+x", "-x", "+y", "-y"), vals, strict=True)])
    f = figures(tmp_path)
    assert math.isclose(f["lin_rmse"], (0.5 + 2.0) / 2) and math.isclose(f["lin_rmse_ratio"], 1.25 / 0.75)
    assert math.isclose(f["rmse_xdot_ratio"], 0.75 / 0.45) and math.isclose(f["rmse_ddot_ratio"], 2.0)
    assert math.isclose(f["rmse_worst_ratio"], 3.0)  # ddot in a: 0.03 / 0.01
    assert math.isclose(f["energy_worst_ratio"], 3.0) and f["falls"] == 1
    assert f["push_min_Ns"] == 15 and math.isclose(f["push_min_ratio"], 1.5)
    assert math.isclose(f["robust_success"], 19 / 20) and math.isclose(f["robust_success_pid"], 18 / 20)


def test_summarize_mean_std_and_the_t_interval():
    s = summarize([1.0, 2.0, 3.0, float("nan")])  # NaN (a figure a trial could not measure) is left out
    assert s["n"] == 3 and s["mean"] == 2.0 and s["std"] == 1.0
    assert math.isclose(s["ci_hi"] - 2.0, 4.302652729749464 / math.sqrt(3), rel_tol=1e-9)  # t(0.975, 2 dof)
    rng = np.random.default_rng(0)  # coverage: ~95 % of intervals hold the true mean
    cover = np.mean([(lambda s: s["ci_lo"] <= 5 <= s["ci_hi"])(summarize(rng.normal(5, 2, 3))) for _ in range(4000)])
    assert 0.93 < cover < 0.97
    assert math.isnan(summarize([1.0])["std"]) and summarize([])["n"] == 0


def test_grid_times_seeds_and_bad_items(tmp_path):
    trials = make_trials("c.yaml", [1, 2], ["sac.gamma=0.98,0.99", "seed_offset=a"], ["n_envs=2"], [], tmp_path)
    assert [t.name for t in trials] == ["sac.gamma=0.98_seed_offset=a_seed1", "sac.gamma=0.98_seed_offset=a_seed2",
                                        "sac.gamma=0.99_seed_offset=a_seed1", "sac.gamma=0.99_seed_offset=a_seed2"]
    assert trials[2].overrides == ("n_envs=2", "sac.gamma=0.99", "seed_offset=a") and trials[2].seed == 1
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        make_trials("c.yaml", [1], ["sac.gamma"], [], [], tmp_path)


def test_a_typo_is_refused_before_ray_starts(tmp_path):
    r = subprocess.run([sys.executable, "-m", "eval.sweep", "--out", str(tmp_path), "--seeds", "1",
                        "--set", "total_timestep=10"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "did you mean 'total_timesteps'" in r.stderr and not (tmp_path / "ray").exists()


@pytest.mark.integration
def test_local_sweep_of_two_seeds(tmp_path):
    """Ray Tune, locally (2 CPUs, no dashboard): 2 seeds x 256 PPO steps, each exported and benchmarked on
    ``stand`` (nominal robot, no push); ~30 s on the 2-core VM."""
    out = tmp_path / "sweep"
    tiny = ["n_envs=2", "ppo.n_steps=64", "ppo.batch_size=64", "ppo.n_epochs=1",
            "total_timesteps=256", "eval_every=0", "policy.hidden=[16]", "ppo.vf_hidden=[16]"]
    r = subprocess.run([sys.executable, "-m", "eval.sweep", "--config", str(ROOT / "train/configs/ppo.yaml"),
                        "--seeds", "1", "2", "--out", str(out), "--set", *tiny,
                        "--bench", "--scenarios stand --robust-scenarios none --no-push"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)  # ~140 s alone, 3x that loaded
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert r.stdout.startswith("2/2 trials in") and len(r.stderr.strip().splitlines()) <= 2, r.stderr[-2000:]
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [row["seed"] for row in rows] == ["1", "2"]
    for row in rows:  # an untrained correction on top of the PID: stands, and tracks about as the PID does
        assert float(row["falls"]) == 0 and 0.5 < float(row["lin_rmse_ratio"]) < 2.0
        assert (out / "trials" / row["trial"] / "run" / "export" / "learned.onnx").is_file()
    summary = {row["figure"]: row for row in csv.DictReader(open(out / "sweep.csv"))}
    assert set(summary) == set(FIGURES)
    lin = [float(row["lin_rmse"]) for row in rows]
    s = summary["lin_rmse"]
    assert int(s["n"]) == 2 and math.isclose(float(s["mean"]), np.mean(lin))
    assert float(s["ci95_lo"]) <= float(s["mean"]) <= float(s["ci95_hi"])
    md = (out / "sweep.md").read_text()
    assert "| lin_rmse | 2 |" in md and "95 % CI" in md
