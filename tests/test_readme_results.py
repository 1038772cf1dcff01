"""The README's results block is generated from the committed benchmark report (``python -m eval.readme``; issue 22):
the committed README agrees with ``reports/benchmark``, ``--check`` names the first line that does not, and bad input
is refused in one line with nothing written."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from eval import benchmark, readme
from odd_gym.model.solver import DEFAULT_SOLVER

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "reports" / "benchmark"
README = ROOT / "README.md"


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "eval.readme", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A copy of the README, the report's text files (no plots) and the timing records, laid out as in the
    repository."""
    (tmp_path / "reports").mkdir()
    shutil.copytree(REPORT, tmp_path / "reports" / "benchmark", ignore=shutil.ignore_patterns("plots"))
    shutil.copytree(ROOT / "reports" / "timings", tmp_path / "reports" / "timings")  # the README's timings block
    shutil.copy(README, tmp_path / "README.md")
    return tmp_path


def _edit_csv(path: Path, policy: str, key: str, column: str, value: str) -> None:
    """Set ``column`` of the row of ``policy`` whose scenario (or push direction) is ``key``."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    fields = list(rows[0])
    hit = [r for r in rows if r["policy"] == policy and r.get("scenario", r.get("direction")) == key]
    assert len(hit) == 1
    hit[0][column] = value
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def test_committed_readme_block_equals_the_rendered_report():
    """(a) The block between the README's markers is what the script renders from the committed report."""
    text = README.read_text(encoding="utf-8")
    head, block, _ = readme.split_readme(text, README)
    rendered = readme.render(readme.read_report(REPORT), README)
    diff = readme.first_difference(block, rendered, head.count("\n") + 1)
    assert diff is None, f"README.md disagrees with reports/benchmark, {diff}: run ./odd python -m eval.readme"


def test_check_passes_on_the_committed_readme():
    r = _run("--check")
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_table_has_the_readmes_columns_and_units():
    rows = readme.render(readme.read_report(REPORT), README).split("\n")
    assert readme.TABLE_HEADER in rows
    square = next(x for x in rows if x.startswith("| (a) square |"))
    # d RMSE in mm (summary.csv: 0.000528 m), closure in m, pitch RMS rad with 3 decimals at and above 0.01 rad
    assert square == "| (a) square | 0.136 | 0.021 | 0.029 | 0.5 | 0.125 / 0.250 | 0.147 | 0.031 | no |"


def test_check_fails_naming_the_line_of_an_edited_csv_value(repo: Path):
    """(b) A CSV value changed in a copy of the report: ``--check`` exits 1 naming the README line it changes."""
    readme_bytes = (repo / "README.md").read_bytes()
    _edit_csv(repo / "reports" / "benchmark" / "summary.csv", "pid", "b_rhombus", "rmse_xdot", "0.2")
    r = _run("--report", str(repo / "reports" / "benchmark"), "--readme", str(repo / "README.md"), "--check")
    assert r.returncode == 1, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout
    number = next(i for i, x in enumerate(readme_bytes.decode().split("\n"), 1) if x.startswith("| (b) rhombus |"))
    assert f"line {number}:" in lines[0] and "| (b) rhombus | 0.173 |" in lines[0] and "| (b) rhombus | 0.200 |" in \
        lines[0], lines[0]
    assert (repo / "README.md").read_bytes() == readme_bytes  # --check writes nothing


def test_rewrite_changes_only_the_block(repo: Path):
    """Without ``--check`` the block is rewritten from the report, every byte outside it unchanged, the change
    printed; a second ``--check`` then passes."""
    before = (repo / "README.md").read_text(encoding="utf-8")
    _edit_csv(repo / "reports" / "benchmark" / "push.csv", "pid", "+y", "survived_Ns", "9.5")
    args = ("--report", str(repo / "reports" / "benchmark"), "--readme", str(repo / "README.md"))
    r = _run(*args)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "+- Push recovery (standing): 16.75 N·s along x, 9.50 N·s along y survived." in r.stdout
    after = (repo / "README.md").read_text(encoding="utf-8")
    head, _, tail = readme.split_readme(before, README)
    head2, block2, tail2 = readme.split_readme(after, README)
    assert (head2, tail2) == (head, tail)
    assert "9.50 N·s along y" in block2
    assert _run(*args, "--check").returncode == 0


def _no_markers(repo: Path) -> None:
    p = repo / "README.md"
    p.write_text(p.read_text(encoding="utf-8").replace(readme.END, "<!-- end -->"), encoding="utf-8")


def _malformed_value(repo: Path) -> None:
    _edit_csv(repo / "reports" / "benchmark" / "summary.csv", "pid", "a_square", "rmse_d", "half a mm")


def _truncated_row(repo: Path) -> None:
    p = repo / "reports" / "benchmark" / "summary.csv"
    lines = p.read_text().splitlines(True)
    lines[3] = ",".join(lines[3].split(",")[:5]) + "\n"
    p.write_text("".join(lines))


def _missing_column(repo: Path) -> None:
    p = repo / "reports" / "benchmark" / "push.csv"
    p.write_text(p.read_text().replace("survived_Ns", "survived", 1))


def _no_folder(repo: Path) -> None:
    shutil.rmtree(repo / "reports" / "benchmark")


@pytest.mark.parametrize("spoil", [_no_folder, _no_markers, _malformed_value, _truncated_row, _missing_column])
@pytest.mark.parametrize("check", [False, pytest.param(True, marks=pytest.mark.integration)])  # a subprocess each
def test_bad_input_exits_2_in_one_line_and_writes_nothing(repo: Path, spoil, check: bool):
    """(c) A missing report folder, missing markers, a malformed CSV: exit 2, one line, the README untouched."""
    spoil(repo)
    before = (repo / "README.md").read_bytes()
    r = _run("--report", str(repo / "reports" / "benchmark"), "--readme", str(repo / "README.md"),
             *(["--check"] if check else []))
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stdout == "" and len(r.stderr.strip().splitlines()) == 1, r.stdout + r.stderr
    assert r.stderr.startswith("eval.readme: error: ")
    assert (repo / "README.md").read_bytes() == before


def test_the_rebuilt_commands_defaults_are_the_benchmarks():
    """The rebuilt command leaves out the flags whose value is eval.benchmark's default."""
    assert (readme.DEFAULT_SEEDS, readme.QUICK_SEEDS) == (benchmark.DEFAULT_SEEDS, benchmark.QUICK_SEEDS)
    assert readme.DEFAULT_WORKERS == benchmark.BenchmarkConfig().workers
    assert readme.DEFAULT_SOLVER == DEFAULT_SOLVER


def test_the_provenance_line_carries_the_machines_load_where_the_report_records_it():
    runtime = ("1929 s wall clock (1801 s of episodes on 2 worker(s) x 32 robots, then the tables and figures); "
               "load average 6.0 on 2 CPU(s) at the start, load average 5.1 after the episodes, load average 4.0 at "
               "the end")
    assert readme._runtime(runtime, Path("report.md")) == (
        "1929 s on 2 worker(s), load average 6.0 / 5.1 / 4.0 (start / after the episodes / end) on 2 CPUs")
    assert readme._runtime("1985 s on 2 worker(s)", Path("report.md")) == "1985 s on 2 worker(s)"


@pytest.mark.parametrize(("label", "value", "text"), [
    ("payload mass", "x 0.7 .. 1.3", "payload ±30 %"),
    ("current-loop tau", "x 0.5 .. 2 (log)", "current-loop τ ×0.5–2"),
    ("IMU delay", "0 .. 10 ms", "IMU delay 0–10 ms"),
    ("roller friction", "x 0.8 .. 1.5", "roller friction ×0.8–1.5"),
])
def test_randomisation_ranges_as_the_readme_writes_them(label: str, value: str, text: str):
    assert readme._range_text(label, value) == text
