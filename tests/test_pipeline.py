"""``python -m eval.pipeline``: the one command that trains, exports and benchmarks a user's policy. Its estimate
grows with the work the config asks for; bad input is refused in one line before anything is written; end to end
(integration) a tiny two-seed run writes the summary with both seeds beside the PID, and a rerun trains nothing."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from eval import pipeline
from eval.benchmark import BenchmarkConfig

pytest.importorskip("stable_baselines3")
from train import config as train_config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
E2E = ROOT / "train" / "configs" / "e2e.yaml"
TINY = ["n_envs=4", "imitation.iterations=1", "imitation.steps=50", "imitation.gradient_steps=10",
        "imitation.batch_size=128", "total_timesteps=0", "policy.hidden=[16,16]", "eval_every=0",
        "checkpoint_every=1000000"]


def test_estimate_grows_with_the_work() -> None:
    base = train_config.load(E2E)
    t0 = sum(pipeline.train_estimate(base))
    more_rounds = sum(pipeline.train_estimate(base.replace(imitation=dataclasses.replace(
        base.imitation, iterations=2 * base.imitation.iterations))))
    with_rl = sum(pipeline.train_estimate(base.replace(total_timesteps=1_000_000)))
    assert t0 < more_rounds < 2 * t0
    assert with_rl > t0 + 100  # a million decisions are minutes on any machine
    quick, n_quick = pipeline.bench_estimate(BenchmarkConfig(policies=("pid",), seeds=3, quick=True))
    full, n_full = pipeline.bench_estimate(BenchmarkConfig(policies=("pid", "lqr"), seeds=20))
    assert quick < full and n_quick < n_full


def test_estimate_only_prints_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine"
    assert pipeline.main(["--config", str(E2E), "--out", str(out), "--seeds", "1", "2", "--estimate"]) == 0
    text = capsys.readouterr().out
    assert "train seed 1" in text and "train seed 2" in text and "benchmark" in text and "| all |" in text
    assert not out.exists()


@pytest.mark.parametrize("args, msg", [
    (["--set", "seed=3"], "--seeds"),
    (["--seeds", "1", "1"], "distinct"),
    (["--seeds", "-1"], "distinct"),
    (["--set", "ppo.learning_rate=-1"], "learning_rate"),
    (["--scenarios", "nowhere"], "nowhere"),
    (["--bench-seeds", "-2"], "--bench-seeds"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  args: list[str], msg: str) -> None:
    out = tmp_path / "mine"
    assert pipeline.main(["--config", str(E2E), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("eval.pipeline: ") and msg in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_out_a_file_or_config_missing_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "f.txt"
    f.write_text("keep me")
    assert pipeline.main(["--config", str(E2E), "--out", str(f)]) == 2
    assert pipeline.main(["--config", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert f.read_text() == "keep me" and not (tmp_path / "o").exists()
    assert len(capsys.readouterr().err.strip().splitlines()) == 2


@pytest.mark.integration
def test_two_seeds_end_to_end_then_nothing_retrained(tmp_path: Path) -> None:
    out = tmp_path / "mine"  # given relative to where the command runs: the training child must see it there too
    cmd = [sys.executable, "-m", "eval.pipeline", "--config", str(E2E), "--out", "mine", "--seeds", "1", "2",
           "--scenarios", "stand,a_square", "--bench-seeds", "0", "--no-push", "--no-plots", "--no-progress",
           "--set", *TINY]
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    summary = (out / "summary.md").read_text()
    assert "yours (e2e) (2 seeds)" in summary and "shipped learned" in summary and "| xdot |" in summary
    for s in (1, 2):
        assert (out / f"seed_{s}" / "export" / f"mine_s{s}.onnx").is_file()
    rec = json.loads((out / "pipeline.json").read_text())
    assert [ph["name"].split(" (")[0] for ph in rec["phases"]] == [
        "train seed 1", "export seed 1", "train seed 2", "export seed 2", "benchmark"]
    assert all(ph["wall_s"] > 0 and ph["estimate_s"] > 0 for ph in rec["phases"])
    onnx = (out / "seed_1" / "export" / "mine_s1.onnx").read_bytes()
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    rec = json.loads((out / "pipeline.json").read_text())
    assert [ph["skipped"] for ph in rec["phases"][:4]] == ["trained before", "exported before"] * 2
    assert (out / "seed_1" / "export" / "mine_s1.onnx").read_bytes() == onnx
