"""The README's times are measured by ``python -m eval.timings`` and rendered by ``python -m eval.readme``: a record
holds what the run took and under which load; bad records are refused in one line; the README's timings block is
what the committed records render to (issue 22 item 3)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from eval import readme, timings

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def _record(name: str = "benchmark", **kw) -> timings.Timing:
    base = dict(name=name, command=f"./odd benchmark --no-progress --out {timings.SCRATCH}/{name}",
                what="the benchmark", beside=timings.QUIET, wall_s=139.4, exit_code=0, load_start=0.2,
                load_end=1.3, cpus=2, date="2026-12-21 19:40 UTC", commit="abc1234", machine="2 CPUs x86_64")
    base.update(kw)
    return timings.Timing(**base)


def test_measure_times_a_command_and_records_its_load(tmp_path):
    spec = timings.Measured((sys.executable, "-c", "import time; time.sleep(0.3)"), "a nap")
    t = timings.measure("nap", spec, cwd=tmp_path)
    assert t.exit_code == 0 and 0.3 <= t.wall_s < 10 and t.cpus >= 1 and t.beside == timings.QUIET
    assert t.load_start >= 0 and t.load_end >= 0 and "CPUs" in t.machine and t.date.endswith("UTC")
    path = tmp_path / "nap.json"
    path.write_text(t.to_json())
    assert timings.Timing.read(path) == t


def test_a_busy_measurement_runs_a_cpu_bound_process_beside_the_command_and_stops_it(tmp_path, monkeypatch):
    marker = f"odd-timings-hog-{tmp_path.name}"
    monkeypatch.setattr(timings, "HOG", (sys.executable, "-c", "while True: pass", marker))
    # the measured command exits 0 only if the hog runs beside it
    # (the marker built from two pieces, so that the probe's own command line does not match it)
    probe = ("import subprocess; m = 'odd-timings-hog-' + " + repr(tmp_path.name)
             + "; raise SystemExit(subprocess.run(['pgrep', '-f', m]).returncode)")
    t = timings.measure("busy", timings.Measured((sys.executable, "-c", probe), "probe", timings.BUSY), cwd=tmp_path)
    assert t.beside == timings.BUSY and t.exit_code == 0
    assert subprocess.run(["pgrep", "-f", marker], capture_output=True).returncode == 1  # stopped after it
    quiet = timings.measure("quiet", timings.Measured((sys.executable, "-c", probe), "probe"), cwd=tmp_path)
    assert quiet.exit_code == 1  # no hog beside a quiet measurement


def test_a_failing_command_gives_its_exit_code_and_the_cli_writes_no_record(tmp_path, monkeypatch):
    spec = timings.Measured((sys.executable, "-c", "raise SystemExit(3)"), "fails")
    assert timings.measure("fails", spec, cwd=tmp_path).exit_code == 3
    monkeypatch.setitem(timings.COMMANDS, "fails", spec)
    monkeypatch.setattr(timings, "ROOT", tmp_path)
    assert timings.main(["measure", "fails", "--dir", str(tmp_path / "rec")]) == 1
    assert not (tmp_path / "rec" / "fails.json").exists()


def test_the_cli_refuses_unknown_commands_and_lists_the_known(capsys):
    with pytest.raises(SystemExit) as e:
        timings.main(["measure", "nope"])
    assert e.value.code == 2 and "unknown command(s) nope" in capsys.readouterr().err
    assert timings.main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in timings.COMMANDS)


@pytest.mark.parametrize("edit, message", [
    (lambda d: "not json", "cannot read"),
    (lambda d: {**d, "format": "x"}, "not a timing record"),
    (lambda d: {k: v for k, v in d.items() if k != "wall_s"}, "missing wall_s"),
    (lambda d: {**d, "wall_s": "fast"}, "wall_s must be a number"),
    (lambda d: {**d, "wall_s": -1.0}, "wall_s must be >= 0"),
    (lambda d: {**d, "cpus": 2.5}, "cpus must be an integer"),
    (lambda d: {**d, "commit": 7}, "commit must be text"),
    (lambda d: {**d, "phases": {"train": "long"}}, "phases must map"),
])
def test_bad_records_are_refused_in_one_line(tmp_path, edit, message):
    data = json.loads(_record().to_json())
    path = tmp_path / "benchmark.json"
    new = edit(data)
    path.write_text(new if isinstance(new, str) else json.dumps(new))
    with pytest.raises(timings.TimingError, match=message) as e:
        timings.Timing.read(path)
    assert "\n" not in str(e.value)


def test_a_record_must_carry_its_files_name(tmp_path):
    (tmp_path / "other.json").write_text(_record("benchmark").to_json())
    with pytest.raises(timings.TimingError, match="records 'benchmark', not 'other'"):
        timings.read_all(tmp_path)
    with pytest.raises(timings.TimingError, match="no timing records"):
        timings.read_all(tmp_path / "absent")


def test_the_table_lists_the_commands_as_typed_with_their_phases():
    pipe = f"./odd pipeline --config e2e.yaml --out {timings.SCRATCH}/pipeline"
    recs = {"pipeline": _record("pipeline", command=pipe, wall_s=700.0, phases={"train": 529.0, "benchmark": 138.0}),
            "benchmark": _record(), "benchmark_busy": _record("benchmark_busy", beside=timings.BUSY, wall_s=190.0)}
    text = readme.render_timings(recs, ROOT / "reports" / "timings", README)
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["./odd benchmark", "./odd benchmark", "./odd pipeline --config e2e.yaml"]
    assert "| 139 s |" in rows[0] and "one CPU-bound process" in rows[1] and "| 190 s |" in rows[1]
    assert "11 min 40 s (train 529 s, benchmark 138 s)" in rows[2]
    assert "0.2 / 1.3 on 2 CPUs" in rows[0] and "2026-12-21 19:40 UTC, abc1234" in rows[0]


def _repo(tmp_path: Path) -> Path:
    (tmp_path / "reports").mkdir()
    shutil.copytree(ROOT / "reports" / "benchmark", tmp_path / "reports" / "benchmark",
                    ignore=shutil.ignore_patterns("plots"))
    shutil.copytree(ROOT / "reports" / "timings", tmp_path / "reports" / "timings")
    shutil.copy(README, tmp_path / "README.md")
    return tmp_path


def _args(repo: Path) -> list[str]:
    return ["--report", str(repo / "reports" / "benchmark"), "--timings", str(repo / "reports" / "timings"),
            "--readme", str(repo / "README.md")]


def test_the_committed_readme_shows_the_committed_timings():
    text = README.read_text(encoding="utf-8")
    head, block, _ = readme.split_readme(text, README, readme.TIMINGS_BEGIN, readme.TIMINGS_END)
    folder = ROOT / "reports" / "timings"
    rendered = readme.render_timings(timings.read_all(folder), folder, README)
    diff = readme.first_difference(block, rendered, head.count("\n") + 1)
    assert diff is None, f"README.md disagrees with reports/timings, {diff}: run ./odd python -m eval.readme"


def test_check_names_a_changed_time_and_a_rewrite_restores_agreement(tmp_path, capsys):
    repo = _repo(tmp_path)
    rec = repo / "reports" / "timings" / "benchmark.json"
    data = json.loads(rec.read_text())
    data["wall_s"] = 9999.0
    rec.write_text(json.dumps(data))
    assert readme.main([*_args(repo), "--check"]) == 1
    assert "disagrees with" in capsys.readouterr().out
    results_before = readme.split_readme((repo / "README.md").read_text(), README)[1]
    assert readme.main(_args(repo)) == 0
    assert "166 min 39 s" in (repo / "README.md").read_text()
    assert readme.split_readme((repo / "README.md").read_text(), README)[1] == results_before  # the other block kept
    assert readme.main([*_args(repo), "--check"]) == 0


def test_missing_or_bad_records_exit_2_and_write_nothing(tmp_path, capsys):
    repo = _repo(tmp_path)
    before = (repo / "README.md").read_bytes()
    shutil.rmtree(repo / "reports" / "timings")
    assert readme.main(_args(repo)) == 2
    assert "no timing records" in capsys.readouterr().err
    (repo / "reports" / "timings").mkdir()
    (repo / "reports" / "timings" / "benchmark.json").write_text("{")
    assert readme.main(_args(repo)) == 2
    assert (repo / "README.md").read_bytes() == before
