"""eval.runner / robustness / push / report / benchmark: determinism, pool = inline, batched = one episode at a time,
a quick end-to-end run."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from eval import benchmark, report, runner
from eval.push import DIRECTIONS, PushResult, PushSpec, stand, summarize
from eval.report import tables
from eval.runner import RunResult, RunSpec
from odd_gym.params import RobotParams
from odd_gym.randomization import Randomization, sample
from odd_gym.tasks import metrics
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import Scenario
from policies.learned import SHIPPED_PATH

SHORT = Scenario(name="short", title="short", paper="", segments=((0.5, (0.0, 0.0, 0.0, 0.0)),
                                                                  (1.0, (0.3, 0.1, 0.3, 0.05))))


def test_randomization_is_deterministic_and_in_range():
    p0 = RobotParams.default()
    r = Randomization()
    a, na, da = sample(3, r)
    b, nb, db = sample(3, r)
    assert a == b and na == nb and da == db
    c, _, dc = sample(4, r)
    assert dc != da
    for seed in range(30):
        p, n, d = sample(seed, r)
        assert 0.7 * p0.payload_mass <= p.payload_mass <= 1.3 * p0.payload_mass
        assert 0.8 * p0.payload_com_height <= p.payload_com_height <= 1.2 * p0.payload_com_height
        assert 0.6 <= p.ground_friction <= 1.1
        assert 0.9 * p0.torque_constant <= p.torque_constant <= 1.1 * p0.torque_constant
        assert 0.5 * p0.current_loop_tau <= p.current_loop_tau <= 2.0 * p0.current_loop_tau
        assert 0.0 <= n.imu_delay <= 0.010
        assert n.gyro_std / 0.003 == pytest.approx(d["imu_noise_scale"])
    with pytest.raises(ValueError):
        Randomization(ground_friction=(1.0, 0.5))


@pytest.mark.integration  # a worker pool beside the inline run, ~4 s
def test_run_is_deterministic_and_pool_matches_inline():
    specs = [RunSpec("pid", SHORT, 0), RunSpec("pid", SHORT, 5, Randomization(), keep_log=True)]
    inline = runner.run_many(specs, workers=1)
    pooled = runner.run_many(specs, workers=2)
    again = runner.run_spec(specs[1])
    for a, b in zip(inline, pooled, strict=True):
        np.testing.assert_equal(a.metrics, b.metrics)  # NaN == NaN here
        assert a.drawn == b.drawn
    np.testing.assert_equal(again.metrics, inline[1].metrics)
    assert np.array_equal(again.log["B"], inline[1].log["B"])
    assert inline[0].log is None and inline[1].log["t"].shape == (301,)
    assert inline[0].metrics["success"] and inline[0].metrics["rmse_xdot"] > 0


def _search_one_at_a_time(spec: PushSpec) -> PushResult:
    """The push search as it ran before the batched runner: one trial after the other on a single env."""
    env = runner.make_env(None, None, spec.contact, spec.solver)
    policy = runner.make_policy(spec.policy, env.dt)
    u = np.asarray(DIRECTIONS[spec.direction])
    trials: list[tuple[float, bool]] = []

    def ok(j: float) -> bool:
        survived = True

        def on_step(k, _obs, _info, terminated):
            nonlocal survived
            if k == int(round(spec.settle_s / env.dt)):
                env.push(j * u, spec.duration_s)
            survived = survived and not terminated

        run_episode(env, policy, stand(spec, env.params.d_init), spec.seed, on_step)
        trials.append((float(j), survived))
        return survived

    good, bad = 0.0, float("inf")
    for k in range(1, int(np.floor(spec.max_impulse / spec.step + 1e-9)) + 1):
        if ok(k * spec.step):
            good = k * spec.step
        else:
            bad = k * spec.step
            break
    if np.isfinite(bad):
        for _ in range(spec.refine):
            mid = 0.5 * (good + bad)
            if ok(mid):
                good = mid
            else:
                bad = mid
    env.close()
    return PushResult(spec.policy, spec.direction, good, bad, trials)


def test_batched_jobs_are_the_single_env_runs_and_searches():
    """run_jobs (a vector env of 3 robots; the push searches' rising trials in waves across robots) gives what one
    episode after the other on single envs gives: the same metrics and logs to the last bit, the same push
    results and trials (the first search fails inside a wave, the second never fails: capped)."""
    runs = [RunSpec("pid", SHORT, 0, keep_log=True), RunSpec("lqr", SHORT, 5, Randomization(), keep_log=True),
            RunSpec("pid", SHORT, 6, Randomization())]
    pushes = [PushSpec("lqr", "+x", step=2.0, max_impulse=12.0, refine=2, settle_s=0.3, observe_s=1.0),
              PushSpec("pid", "-y", step=1.0, max_impulse=2.0, refine=1, settle_s=0.3, observe_s=0.5)]
    jobs = [*pushes, *runs]
    batched = runner.run_jobs(jobs, benchmark._program, workers=1, slots=3)
    for spec, got in zip(pushes, batched[:2], strict=True):
        assert got == _search_one_at_a_time(spec)
    assert np.isfinite(batched[0].failed) and batched[1].failed == float("inf") and len(batched[1].trials) == 2
    s = summarize(batched[1:2])
    assert s["pid"]["min"] == 2.0 and s["pid"]["capped"] == 1.0
    for spec, got in zip(runs, batched[2:], strict=True):
        ref = runner.run_spec(spec)
        np.testing.assert_equal(got.metrics, ref.metrics)  # NaN == NaN here
        assert got.drawn == ref.drawn
        if spec.keep_log:
            assert set(got.log) == set(ref.log) and all(np.array_equal(got.log[k], ref.log[k]) for k in ref.log)


def _fake(policy, scenario, seed, success, path):
    m = {"success": success, "completed": success, "fell": not success, "end_stop": False, "path_err_mean": path,
         "pitch_rms": 0.01, "energy": 10.0}
    return RunResult(policy=policy, scenario=scenario.name, seed=seed, randomized=True, metrics=m)


def test_paired_rows():
    rs = [_fake("a", SHORT, k, True, 0.1) for k in range(4)]
    rs += [_fake("b", SHORT, k, k != 3, 0.1 + 0.01 * k) for k in range(4)]
    rows = tables.paired_rows(["a", "b"], [SHORT], rs)
    assert len(rows) == 1
    r = rows[0]
    assert (r["n"], r["both"], r["only_baseline"], r["only_policy"]) == (4, 3, 1, 0)
    assert r["delta_path_err_mean"] == pytest.approx(0.01)
    assert tables.paired_rows(["a"], [SHORT], rs) == []


@pytest.mark.integration
def test_benchmark_end_to_end(tmp_path):
    out = tmp_path / "bench"
    rc = benchmark.main(["--policies", "pid", "--quick", "--scenarios", "a_square,e_d_change_x", "--seeds", "2",
                         "--out", str(out), "--no-progress"])
    assert rc == 0
    md = (out / "report.md").read_text()
    assert "## Nominal robot" in md and "## Robustness" in md and "## Push recovery" in md
    assert "| a_square | pid |" in md and "| e_d_change_x | pid |" in md
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["kind"], r["scenario"]) for r in rows) == sorted(
        [("nominal", "a_square"), ("nominal", "e_d_change_x")] + [("randomized", "a_square")] * 2
        + [("randomized", "e_d_change_x")] * 2)
    assert {r["seed"] for r in rows if r["kind"] == "randomized"} == {"1", "2"}
    with open(out / "summary.csv") as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 2 and all(r["robust_n"] == "2" for r in summary)
    for name in ("a_square.png", "e_d_change_x.png", "summary.png"):
        assert (out / "plots" / name).stat().st_size > 10_000
    assert (out / "push.csv").exists()


def test_default_policies_include_the_lqr_and_the_shipped_learned_policy():
    assert benchmark.DEFAULT_POLICIES == (("pid", "lqr", "learned") if SHIPPED_PATH.is_file() else ("pid", "lqr"))


def test_cli_rejects_unknown_names(tmp_path):
    with pytest.raises(SystemExit):
        benchmark.main(["--scenarios", "nope", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        benchmark.main(["--policies", "nope", "--out", str(tmp_path)])


def test_report_with_two_policies(tmp_path):
    dt = 0.005
    ref = SHORT.reference(dt)
    n = len(ref.t)
    z = np.zeros((n, 1))
    log = {"t": ref.t, "command": ref.command, "velocity": ref.command + 0.01, "d": ref.d, "pitch": np.zeros(n),
           "B": np.hstack([ref.B, z]), "L": np.hstack([ref.L, z]), "R": np.hstack([ref.R, z]),
           "current": np.ones((n, 4)), "wheel_speed": np.ones((n, 4)), "fell": np.array(False),
           "end_stop": np.array(False)}
    m = metrics.evaluate(log, SHORT, dt, 0.2, 0.4)
    nominal = [RunResult(p, "short", 0, False, dict(m), log=log) for p in ("a", "b")]
    robust = [RunResult(p, "short", k, True, dict(m, success=(p == "a" or k < 2))) for p in ("a", "b")
              for k in range(1, 4)]
    path = report.write_report(tmp_path, ["a", "b"], [SHORT], nominal, robust, [], dt, {"date": "today"},
                               ranges_table=Randomization().table())
    md = path.read_text()
    assert "## Paired comparison against `a`" in md and "| short | b | 1/2/0 of 3 |" in md
    assert "| short | a | 3/3 |" in md and "| short | b | 1/3 |" in md
    assert (tmp_path / "plots" / "short.png").exists() and (tmp_path / "plots" / "summary.png").exists()
