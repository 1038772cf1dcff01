"""The README's generated blocks: the results from a committed benchmark report, the timings from their records.

``python -m eval.readme [--report reports/benchmark] [--readme README.md] [--check]`` reads the report folder that
``python -m eval.benchmark --out reports/benchmark`` wrote and renders the text between ``<!-- results -->`` and
``<!-- /results -->`` in the README:

* the provenance line: the command (rebuilt from the report's header), the physics, commit, date, runtime and the
  machine's load where the header records it, and the link to ``report.md``;
* the tuned PID's nominal figures per scenario (``summary.csv``): RMSEs of xdot, ydot (m/s), phidot (rad/s) and d
  (mm), path error mean / max (m), closure (m), pitch RMS (rad), whether it fell;
* falls and randomised success (``summary.csv``; the failures' kind from ``results.csv``), with the randomisation
  ranges (the report's ranges table);
* push recovery (``push.csv``, N s), the xdot RMSE against the floor no controller can beat (the report's "What any
  controller can reach" table: that floor is in no CSV) and the paper's observations (``paper_checks.csv``).

Without ``--check`` it rewrites only the text between the markers (every other byte of the README unchanged) and
prints what changed; with ``--check`` it writes nothing and exits 1, naming the first differing line, when the
README disagrees with the report (0 when they agree). Bad input (a missing report folder or file, missing markers,
a malformed CSV or header) exits 2 with a one-line message, and nothing is written.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import math
import os
import re
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from eval import timings
from odd_gym.tasks import scenarios as _scenarios

BEGIN = "<!-- results -->"
END = "<!-- /results -->"

#: Characters per line of the generated prose (the README's wrapping).
WIDTH = 116

#: ``python -m eval.benchmark``'s defaults (tests/test_readme_results.py checks them against eval.benchmark): a
#: report made with them needs no flag in the rebuilt command.
DEFAULT_SEEDS = 20
QUICK_SEEDS = 3
DEFAULT_WORKERS = 2
DEFAULT_SOLVER = "v1"

#: The policy whose figures the README shows.
POLICY = "pid"

#: The README's names of the scenarios (the report's name where one is missing here).
SCENARIO_LABELS = {
    "stand": "standing",
    "a_square": "(a) square",
    "b_rhombus": "(b) rhombus",
    "c_circle_x": "(c) circle ẋ + φ̇",
    "d_circle_y": "(d) circle ẏ + φ̇",
    "e_d_change_x": "(e) d change along B_x",
    "f_d_change_y": "(f) d change along B_y",
    "g_d_change_turn": "(g) d change, B_x + turn",
    "h_narrow_passage": "(h) narrow lateral pass",
    "h_d_on_the_way": "(h) d change on the way",
}

#: The README's short names of the randomised quantities (the report's ranges table; its name where missing).
RANGE_LABELS = {
    "payload mass": "payload",
    "payload CoM height": "CoM height",
    "ground friction": "friction",
    "motor torque constant": "K_t",
    "current-loop tau": "current-loop τ",
    "IMU noise/bias std": "IMU noise",
    "IMU delay": "IMU delay",
}

#: The README's short wording of the paper's claims (``paper_checks.csv``'s ``claim``; the claim itself where
#: missing here).
CLAIM_LABELS = {
    "(d) ydot+phidot closes worse than (c) xdot+phidot (collinear wheels' extra angular velocity)":
        "(d) closes worse than (c)",
    "d changes disturb ydot_B (f) much more than xdot_B (e)": "\"d changes disturb ẏ much more than ẋ\"",
    "(e) xdot_B is minimally affected by changes in d": "(e) ẋ barely affected by d changes",
    "(f) ydot_B is significantly influenced by changes in d": "(f) ẏ strongly affected by d changes",
    "(f) the B_x balancing induces B_x motion, particularly when d changes":
        "(f) the B_x balancing moves B along B_x, more while d changes",
    "(g) phidot_B is largely unaffected by changes in d": "(g) φ̇ barely affected by d changes",
    "(a) B_y legs of the square bend: the B_x balancing moves B along B_x": "the B_y legs of the square (a) bend",
}

TABLE_HEADER = ("| scenario (paper) | ẋ RMSE m/s | ẏ RMSE m/s | φ̇ RMSE rad/s | d RMSE mm | path error mean / max m "
                "| closure m | pitch RMS rad | fell |")

_SUMMARY_COLUMNS = ("policy", "scenario", "rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_d", "path_err_mean",
                    "path_err_max", "closure_err", "pitch_rms", "fell", "end_stop")
_ROBUST_COLUMNS = ("robust_n", "robust_successes", "robust_rate", "robust_ci_lo", "robust_ci_hi", "robust_falls")
_RESULTS_COLUMNS = ("policy", "scenario", "kind", "fell", "end_stop", "completed", "success")
_PUSH_COLUMNS = ("policy", "direction", "survived_Ns", "failed_Ns")
_CHECK_COLUMNS = ("policy", "claim", "measure", "values", "nominal", "shown")


class ReportError(Exception):
    """Bad input: the report or the README cannot be read as expected (a one-line message)."""


Row = dict[str, str]


@dataclass(frozen=True)
class Report:
    """What the README's block is made of: one benchmark report folder, read."""

    folder: Path
    header: dict[str, str]
    """report.md's ``- key: value`` lines (date, commit, policies, ..., runtime)."""
    summary: list[Row]
    results: list[Row]
    """results.csv (empty where the folder has none)."""
    push: list[Row]
    checks: list[Row]
    ranges: list[tuple[str, str]]
    """the report's randomisation ranges table: (quantity, range)."""
    floor_ratios: dict[str, float]
    """scenario -> the PID's nominal xdot RMSE / the floor no controller can beat (dimensionless)."""


# --------------------------------------------------------------------------------------------------- reading


def _read_csv(path: Path, columns: Sequence[str], required: bool = True) -> list[Row]:
    """The rows of ``path`` as dicts of strings; every row with as many fields as the header and ``columns`` in it.

    A missing file is an error when ``required``, else no rows."""
    if not path.is_file():
        if required:
            raise ReportError(f"{path}: no such file")
        return []
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            fields = reader.fieldnames or []
            missing = [c for c in columns if c not in fields]
            if missing:
                raise ReportError(f"{path}: malformed CSV: no column {missing[0]!r}")
            rows = []
            for r in reader:
                if None in r or any(v is None for v in r.values()):
                    raise ReportError(f"{path} line {reader.line_num}: malformed CSV: {len(fields)} fields expected")
                rows.append(dict(r))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ReportError(f"{path}: cannot read: {exc}") from exc
    return rows


def _num(row: Row, key: str, where: str) -> float:
    """``row[key]`` as a float (``nan`` and ``inf`` allowed; empty: NaN)."""
    s = row.get(key, "")
    if s == "":
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise ReportError(f"{where}: malformed CSV: {key} = {s!r} is no number") from None


def _int(row: Row, key: str, where: str) -> int:
    """``row[key]`` as an int (a flag "0"/"1", "True"/"False", or a count)."""
    s = row.get(key, "")
    if s in ("True", "False"):
        return int(s == "True")
    x = _num(row, key, where)
    if not math.isfinite(x) or x != int(x):
        raise ReportError(f"{where}: malformed CSV: {key} = {s!r} is no whole number")
    return int(x)


def _header(text: str, path: Path) -> dict[str, str]:
    """report.md's ``- key: value`` lines before its first section."""
    out = {}
    for line in text.split("\n"):
        if line.startswith("## "):
            break
        m = re.match(r"- ([^:]+): (.*)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    for key in ("date", "policies", "runtime"):
        if key not in out:
            raise ReportError(f"{path}: malformed header: no '- {key}:' line")
    return out


def _section_table(text: str, title: str) -> list[list[str]]:
    """The cells of the first Markdown table under the section whose heading starts with ``title`` (header row
    first; none if there is no such section)."""
    lines = text.split("\n")
    start = next((i for i, s in enumerate(lines) if s.startswith("## " + title)), None)
    if start is None:
        return []
    rows: list[list[str]] = []
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if line.startswith("|"):
            if not line.startswith("|---"):
                rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows


def _floor_ratios(text: str, path: Path) -> dict[str, float]:
    """scenario -> the PID's ``(1.11x)`` in the report's "What any controller can reach" table."""
    table = _section_table(text, "What any controller can reach")
    if not table:
        return {}
    try:
        col = table[0].index(f"{POLICY} m/s")
    except ValueError:
        raise ReportError(f"{path}: malformed xdot floor table: no '{POLICY} m/s' column") from None
    out = {}
    for row in table[1:]:
        m = re.search(r"\(([\d.]+)x\)", row[col]) if col < len(row) else None
        if m is None:
            raise ReportError(f"{path}: malformed xdot floor table: row {row[0]!r}")
        out[row[0]] = float(m.group(1))
    return out


def read_report(folder: Path) -> Report:
    """Read the report in ``folder`` (report.md, summary.csv, results.csv, push.csv, paper_checks.csv).

    Raises :class:`ReportError` for a missing folder or report.md / summary.csv, or malformed contents."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(f"{folder}: no such report folder")
    md = folder / "report.md"
    try:
        text = md.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{md}: cannot read: {exc}") from exc
    summary = _read_csv(folder / "summary.csv", _SUMMARY_COLUMNS)
    results = _read_csv(folder / "results.csv", _RESULTS_COLUMNS, required=False)
    push = _read_csv(folder / "push.csv", _PUSH_COLUMNS, required=False)
    checks = _read_csv(folder / "paper_checks.csv", _CHECK_COLUMNS, required=False)
    ranges = [(r[0], r[1]) for r in _section_table(text, "Robustness")[1:] if len(r) == 2]
    return Report(folder, _header(text, md), summary, results, push, checks, ranges, _floor_ratios(text, md))


# --------------------------------------------------------------------------------------------------- rendering


def _f(x: float, nd: int = 3) -> str:
    """``x`` with ``nd`` decimals; an en dash for NaN."""
    return "–" if math.isnan(x) else f"{x:.{nd}f}"


def _label(scenario: str) -> str:
    return SCENARIO_LABELS.get(scenario, scenario)


def _wrap(text: str, bullet: bool = False) -> list[str]:
    """``text`` wrapped at :data:`WIDTH` (a list item's continuation lines indented by two spaces)."""
    return textwrap.wrap(text, WIDTH, initial_indent="- " if bullet else "", subsequent_indent="  " if bullet else "",
                         break_long_words=False, break_on_hyphens=False)


def _pid_rows(report: Report) -> list[Row]:
    rows = [r for r in report.summary if r["policy"] == POLICY]
    if not rows:
        raise ReportError(f"{report.folder / 'summary.csv'}: malformed CSV: no row of policy {POLICY!r}")
    return rows


def _table(report: Report) -> list[str]:
    """The PID's nominal figures, one row per scenario (d RMSE in mm; pitch RMS with 4 decimals below 0.01 rad)."""
    out = [TABLE_HEADER, "|" + "---|" * TABLE_HEADER.count(" | ") + "---|"]
    where = str(report.folder / "summary.csv")
    for r in _pid_rows(report):
        v = {k: _num(r, k, where) for k in _SUMMARY_COLUMNS[2:10]}
        fell = "yes" if _int(r, "fell", where) else ("end stop" if _int(r, "end_stop", where) else "no")
        pitch = v["pitch_rms"]
        cells = [_label(r["scenario"]), _f(v["rmse_xdot"]), _f(v["rmse_ydot"]), _f(v["rmse_phidot"]),
                 _f(v["rmse_d"] * 1000.0, 1), f"{_f(v['path_err_mean'])} / {_f(v['path_err_max'])}",
                 _f(v["closure_err"]), _f(pitch, 4 if abs(pitch) < 0.01 else 3), fell]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _command(report: Report, readme: Path) -> str:
    """The benchmark command that made the report, from its header (flags only where they differ from the
    defaults; ``--out`` relative to the README's folder)."""
    h = report.header
    policies = [p.strip() for p in h["policies"].split(",")]
    args = ["./odd python -m eval.benchmark", "--policies", *policies]
    scen = [s.strip() for s in h.get("scenarios", "").split(",") if s.strip()]
    if scen and scen != list(_scenarios.SCENARIOS):
        args += ["--scenarios", ",".join(scen)]
    seed = h.get("nominal seed", "0")
    if seed != "0":
        args += ["--seed", seed]
    quick = "(quick)" in h.get("runs", "")
    if quick:
        args.append("--quick")
    seeds = h.get("randomised seeds per scenario", "")
    m = re.match(r"(\d+) ", seeds)
    if seeds == "none":
        args += ["--robust-scenarios", "none"]
    elif m and int(m.group(1)) != (QUICK_SEEDS if quick else DEFAULT_SEEDS):
        args += ["--seeds", m.group(1)]
    if re.search(r"\b0 push series", h.get("runs", "")):
        args.append("--no-push")
    if h.get("contact model", "virtual") != "virtual":
        args += ["--contact", h["contact model"]]
    solver = h.get("contact solver", DEFAULT_SOLVER).split(" ")[0]
    if solver != DEFAULT_SOLVER:
        args += ["--solver", solver]
    if "robot" in h:
        args += ["--robot", h["robot"]]
    if "randomisation" in h:
        args += ["--randomization", h["randomisation"]]
    w = re.search(r"on (\d+) worker", h["runtime"])
    if w and int(w.group(1)) != DEFAULT_WORKERS:
        args += ["--workers", w.group(1)]
    args += ["--out", _rel(report.folder, readme)]
    return " ".join(args)


def _rel(path: Path, readme: Path) -> str:
    """``path`` relative to the README's folder (the repository root), with forward slashes."""
    return Path(os.path.relpath(path.resolve(), readme.resolve().parent)).as_posix()


def _runtime(runtime: str, where: Path) -> str:
    """The header's runtime, short: seconds (wall clock), workers, and the load average where recorded."""
    m = re.match(r"(\d+) s", runtime)
    if m is None:
        raise ReportError(f"{where}: malformed header: runtime {runtime!r}")
    out = f"{m.group(1)} s"
    w = re.search(r"on (\d+) worker\(s\)", runtime)
    if w:
        out += f" on {w.group(1)} worker(s)"
    cpus = re.search(r"on (\d+) CPU\(s\)", runtime)
    loads = re.findall(r"load average ([\d.]+|unknown)", runtime)
    if loads:
        out += f", load average {' / '.join(loads)}"
        if len(loads) == 3:
            out += " (start / after the episodes / end)"
        if cpus:
            out += f" on {cpus.group(1)} CPUs"
    return out


def _provenance(report: Report, readme: Path) -> list[str]:
    h = report.header
    solver = h.get("contact solver", DEFAULT_SOLVER)
    version = solver.split(" ")[0]
    env = f"ODD-{'rollers-' if h.get('contact model') == 'rollers' else ''}{version}"
    link = _rel(report.folder / "report.md", readme)
    plots = _rel(report.folder / "plots", readme)
    date = h["date"]
    commit = f", commit {h['commit']}" if "commit" in h else ""
    runtime = _runtime(h["runtime"], report.folder / "report.md")
    settings = re.sub(r"^(\S+) \((.*)\)$", r"\1: \2", solver)  # "v1 (pyramidal, ...)" -> "v1: pyramidal, ..."
    text = (f"`{_command(report, readme)}` on `{env}`'s physics ({h.get('contact model', 'virtual')} contacts; "
            f"contact solver {settings}){commit}, {date}, {runtime}; the committed report it produced is "
            f"[{link}]({link}) (plots in `{plots}/`). The tuned cascade PID on the nominal robot:")
    return _wrap(text)


def _range_text(label: str, value: str) -> str:
    """A randomisation range as the README writes it: ``x 0.7 .. 1.3`` -> ``±30 %``, ``x 0.5 .. 2 (log)`` ->
    ``×0.5–2``, ``0 .. 10 ms`` -> ``0–10 ms``."""
    name = RANGE_LABELS.get(label, label)
    m = re.match(r"(x )?([\d.]+) \.\. ([\d.]+)( \(log\))?(.*)$", value)
    if m is None:
        return f"{name} {value}"
    scale, lo, hi, log, rest = m.group(1), float(m.group(2)), float(m.group(3)), m.group(4), m.group(5)
    if scale and not log and math.isclose(1.0 - lo, hi - 1.0, abs_tol=1e-9) and lo < 1.0:
        return f"{name} ±{round((hi - 1.0) * 100):d} %"
    return f"{name} {'×' if scale else ''}{m.group(2)}–{m.group(3)}{rest}"


def _kind(row: Row, where: str) -> str:
    """A failed randomised run's kind: a fall, a slide end stop, an unfinished run, or a gate not cleared."""
    if _int(row, "fell", where):
        return "fall"
    if _int(row, "end_stop", where):
        return "end stop"
    if not _int(row, "completed", where):
        return "unfinished run"
    return "gate failure"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _robustness(report: Report) -> list[str]:
    """Falls and randomised success of the PID, with the failures' kind and where they were."""
    where = str(report.folder / "summary.csv")
    rows = _pid_rows(report)
    robust = [r for r in rows if r.get("robust_n", "") != ""]
    nominal_falls = [_label(r["scenario"]) for r in rows if _int(r, "fell", where)]
    if not robust:
        if nominal_falls:
            return _wrap(f"Falls on the nominal robot: {', '.join(nominal_falls)}.", bullet=True)
        return _wrap(f"No fall in any of the {len(rows)} scenarios on the nominal robot.", bullet=True)
    for c in _ROBUST_COLUMNS:
        if c not in robust[0]:
            raise ReportError(f"{where}: malformed CSV: no column {c!r}")
    n = sum(_int(r, "robust_n", where) for r in robust)
    ok = sum(_int(r, "robust_successes", where) for r in robust)
    falls = sum(_int(r, "robust_falls", where) for r in robust)
    per = sorted({_int(r, "robust_n", where) for r in robust})
    each = str(per[0]) if len(per) == 1 else f"{per[0]}–{per[-1]}"
    ranges = ", ".join(_range_text(a, b) for a, b in report.ranges)
    ranges = f" ({ranges})" if ranges else ""
    if not nominal_falls and not falls:
        head = f"No fall in any of the {len(rows)} scenarios, nominal or on {each} randomised robots each{ranges}"
    else:
        nom = ", ".join(nominal_falls) if nominal_falls else "none"
        head = (f"Falls: nominal {nom}; {falls} of the {n} runs on {each} randomised robots per scenario{ranges}")
    text = f"{head}: {ok}/{n} succeed"
    failed = [r for r in robust if _int(r, "robust_successes", where) < _int(r, "robust_n", where)]
    if failed:
        res = str(report.folder / "results.csv")
        kinds: dict[str, dict[str, int]] = {}
        for r in report.results:
            if r["policy"] == POLICY and r["kind"] == "randomized" and not _int(r, "success", res):
                k = kinds.setdefault(r["scenario"], {})
                k[_kind(r, res)] = k.get(_kind(r, res), 0) + 1

        def rate(r: Row) -> str:
            return (f"success {_f(_num(r, 'robust_rate', where), 2)} [{_f(_num(r, 'robust_ci_lo', where), 2)}, "
                    f"{_f(_num(r, 'robust_ci_hi', where), 2)}]")

        def what(r: Row) -> str:
            k = kinds.get(r["scenario"], {})
            return " and ".join(_plural(c, kind) for kind, c in k.items()) if k else "failures"

        miss = n - ok
        if len(failed) == 1 and len(kinds.get(failed[0]["scenario"], {})) == 1:
            kind = next(iter(kinds[failed[0]["scenario"]]))
            are = "is a" if miss == 1 else "are"
            text += (f"; the {miss} failure{'s' if miss != 1 else ''} {are} {kind}{'s' if miss != 1 else ''} in "
                     f"{_label(failed[0]['scenario'])} ({rate(failed[0])})")
        else:
            text += f"; the {miss} failures: " + "; ".join(
                f"{what(r)} in {_label(r['scenario'])} ({rate(r)})" for r in failed)
    return _wrap(text + ".", bullet=True)


def _push(report: Report) -> list[str]:
    """The smallest impulse the PID survived along x and along y (N s; ``≥`` where no impulse tried felled it)."""
    where = str(report.folder / "push.csv")
    rows = [r for r in report.push if r["policy"] == POLICY]
    if not rows:
        return []
    parts = []
    for axis in ("x", "y", "z"):
        ax = [r for r in rows if r["direction"].lstrip("+-") == axis]
        if not ax:
            continue
        worst = min(ax, key=lambda r: _num(r, "survived_Ns", where))
        capped = not math.isfinite(_num(worst, "failed_Ns", where))
        parts.append(f"{'≥ ' if capped else ''}{_f(_num(worst, 'survived_Ns', where), 2)} N·s along {axis}")
    return _wrap(f"Push recovery (standing): {', '.join(parts)} survived.", bullet=True)


def _floor(report: Report) -> list[str]:
    """The PID's nominal xdot RMSE as a share above the floor no controller can beat."""
    if not report.floor_ratios:
        return []
    pct = sorted(round((r - 1.0) * 100.0) for r in report.floor_ratios.values())
    span = f"{pct[0]}" if pct[0] == pct[-1] else f"{pct[0]}–{pct[-1]}"
    return _wrap(f"The PID's nominal ẋ RMSE is {span} % above the floor no controller can beat "
                 f"({len(pct)} scenarios with ẋ steps; `eval/limits.py`; the report's \"What any controller can "
                 f"reach\").", bullet=True)


def _verdict(row: Row, where: str) -> str:
    """A paper check's outcome: yes / partly / not reproduced, with its nominal ratio (or value)."""
    shown = row["shown"].strip()
    nominal = _num(row, "nominal", where)
    value = f"{nominal:.2f}×" if " / " in row["measure"] and math.isfinite(nominal) else row["values"]
    if shown.startswith("no"):
        m = re.match(r"no \(< (.*)\)$", shown)
        why = f", the error while d changes < {m.group(1)}" if m else ""
        return f"**not** reproduced ({value}{why})"
    return f"{shown} ({value})"


def _paper(report: Report) -> list[str]:
    where = str(report.folder / "paper_checks.csv")
    rows = [r for r in report.checks if r["policy"] == POLICY]
    if not rows:
        return []
    parts = [f"{CLAIM_LABELS.get(r['claim'], r['claim'])} — {_verdict(r, where)}" for r in rows]
    return _wrap("The paper's observations (nominal robot): " + "; ".join(parts) + ".", bullet=True)


def render(report: Report, readme: Path) -> str:
    """The text between the README's markers (from the line after ``<!-- results -->`` to the line before
    ``<!-- /results -->``, each line ending in a newline) for ``report``; ``readme``: where its links start."""
    lines = [f"<!-- generated from {_rel(report.folder, readme)} by `./odd python -m eval.readme`: not edited by "
             "hand -->",
             *_provenance(report, readme), "", *_table(report), ""]
    lines += _robustness(report) + _push(report) + _floor(report) + _paper(report)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------- the README


def split_readme(text: str, path: Path, begin: str = BEGIN, end: str = END) -> tuple[str, str, str]:
    """(before and including the begin marker's line, the block, from the end marker's line on)."""
    begins = [m.end() for m in re.finditer(rf"^{re.escape(begin)}[ \t]*(\r?\n)", text, flags=re.M)]
    ends = [m.start() for m in re.finditer(rf"^{re.escape(end)}[ \t]*$", text, flags=re.M)]
    if len(begins) != 1 or len(ends) != 1:
        marker = begin if len(begins) != 1 else end
        count = len(begins) if len(begins) != 1 else len(ends)
        raise ReportError(f"{path}: {count} lines '{marker}' (one expected)")
    if ends[0] < begins[0]:
        raise ReportError(f"{path}: '{end}' comes before '{begin}'")
    return text[:begins[0]], text[begins[0]:ends[0]], text[ends[0]:]


def has_block(text: str, begin: str) -> bool:
    """Whether ``text`` has a line ``begin`` (a block the README may or may not carry)."""
    return re.search(rf"^{re.escape(begin)}[ \t]*$", text, flags=re.M) is not None


# ------------------------------------------------------------------------------------- the timings table

TIMINGS_BEGIN = "<!-- timings -->"
TIMINGS_END = "<!-- /timings -->"


def _duration(s: float) -> str:
    """Seconds as the README writes a wall clock: ``139 s`` under 10 min, ``12 min 05 s`` above."""
    if s < 600:
        return f"{s:.0f} s"
    m, sec = divmod(int(round(s)), 60)
    return f"{m} min {sec:02d} s"


def _shown(t: timings.Timing) -> str:
    """The command as a user types it: without the scratch ``--out`` and ``--no-progress``."""
    argv = t.command.split(" ")
    out = []
    skip = False
    for i, a in enumerate(argv):
        if skip:
            skip = False
            continue
        if a == "--no-progress":
            continue
        if a == "--out" and i + 1 < len(argv) and argv[i + 1].startswith(timings.SCRATCH + "/"):
            skip = True
            continue
        out.append(a)
    return " ".join(out)


def render_timings(records: dict[str, timings.Timing], folder: Path, readme: Path) -> str:
    """The README's timings table from the records in ``folder`` (:mod:`eval.timings`), in :data:`COMMANDS`' order
    (records of other names after them, by name)."""
    if not records:
        raise ReportError(f"{folder}: no timing records (python -m eval.timings measure all writes them)")
    order = [n for n in timings.COMMANDS if n in records] + sorted(set(records) - set(timings.COMMANDS))
    machines = sorted({records[n].machine for n in order})
    lines = [f"<!-- generated from {_rel(folder, readme)} by `./odd python -m eval.readme`: not edited by hand; "
             "`./odd python -m eval.timings measure all` measures them again -->",
             *_wrap(f"Measured by `./odd python -m eval.timings` (each command run from the repository root, its wall "
                    f"clock and the 1-minute load average at its start and end) on {'; '.join(machines)}:"),
             "",
             "| command | what | wall clock | beside it | load average start / end | when, commit |",
             "|---|---|---|---|---|---|"]
    for n in order:
        t = records[n]
        wall = _duration(t.wall_s)
        if t.phases:
            wall += " (" + ", ".join(f"{k} {_duration(v)}" for k, v in t.phases.items()) + ")"
        beside = "nothing of ours" if t.beside == timings.QUIET else t.beside
        lines.append(f"| `{_shown(t)}` | {t.what} | {wall} | {beside} | {t.load_start:.1f} / {t.load_end:.1f} on "
                     f"{t.cpus} CPUs | {t.date}, {t.commit} |")
    return "\n".join(lines) + "\n"


def first_difference(old: str, new: str, offset: int) -> str | None:
    """The first line where the README's block ``old`` and the rendered ``new`` differ, as a message naming the
    README's line number (``offset``: the number of the block's first line); None when they are equal."""
    a, b = old.split("\n"), new.split("\n")
    for i in range(max(len(a), len(b))):
        x = a[i] if i < len(a) else None
        y = b[i] if i < len(b) else None
        if x != y:
            if x is None:
                return f"line {offset + i}: missing, the report gives {y!r}"
            if y is None:
                return f"line {offset + i}: {x!r}, where the report's block has ended"
            return f"line {offset + i}: {x!r}, the report gives {y!r}"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; the exit status (0: the README agrees or was updated, 1: ``--check`` found a difference,
    2: bad input)."""
    ap = argparse.ArgumentParser(prog="python -m eval.readme", description=__doc__.splitlines()[0])
    ap.add_argument("--report", type=Path, default=Path("reports/benchmark"),
                    help="the benchmark report folder (default reports/benchmark)")
    ap.add_argument("--timings", type=Path, default=None,
                    help="the timing records (python -m eval.timings) for a README with a timings block "
                         "(default: reports/timings beside the README)")
    ap.add_argument("--readme", type=Path, default=Path("README.md"), help="the README (default README.md)")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 naming the first differing line if the README disagrees")
    args = ap.parse_args(argv)
    if args.timings is None:
        args.timings = args.readme.parent / "reports" / "timings"
    try:
        try:
            with open(args.readme, newline="", encoding="utf-8") as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as exc:
            raise ReportError(f"{args.readme}: cannot read: {exc}") from exc
        blocks = [(BEGIN, END, args.report, lambda: render(read_report(args.report), args.readme))]
        if has_block(text, TIMINGS_BEGIN):
            def _t() -> str:
                try:
                    recs = timings.read_all(args.timings)
                except timings.TimingError as exc:
                    raise ReportError(str(exc)) from exc
                return render_timings(recs, args.timings, args.readme)
            blocks.append((TIMINGS_BEGIN, TIMINGS_END, args.timings, _t))
        rendered = []
        for begin, end, source, make in blocks:
            split_readme(text, args.readme, begin, end)
            rendered.append((begin, end, source, make()))
    except ReportError as exc:
        print(f"eval.readme: error: {exc}", file=sys.stderr)
        return 2
    new_text = text
    diffs = []
    for begin, end, source, new in rendered:
        head, block, tail = split_readme(new_text, args.readme, begin, end)
        if "\r\n" in head:
            new = new.replace("\n", "\r\n")
        diff = first_difference(block.replace("\r\n", "\n"), new.replace("\r\n", "\n"), head.count("\n") + 1)
        if diff is not None:
            diffs.append((source, diff, block, new))
            new_text = head + new + tail
    if args.check:
        if diffs:
            source, diff = diffs[0][:2]
            print(f"{args.readme} disagrees with {source}: {diff} (python -m eval.readme rewrites it)")
            return 1
        print(f"{args.readme}: the generated blocks agree with {', '.join(str(r[2]) for r in rendered)}")
        return 0
    if not diffs:
        print(f"{args.readme}: the generated blocks agree with {', '.join(str(r[2]) for r in rendered)}; "
              "nothing written")
        return 0
    with open(args.readme, "w", newline="", encoding="utf-8") as f:
        f.write(new_text)
    for source, _, block, new in diffs:
        sys.stdout.writelines(difflib.unified_diff(block.splitlines(True), new.splitlines(True),
                                                   f"{args.readme} (before)", f"{args.readme} (from {source})",
                                                   n=0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
