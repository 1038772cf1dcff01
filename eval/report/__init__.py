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

The parts: :mod:`eval.report.tables` (the rows of the CSVs and tables), :mod:`eval.report.plots` (the figures),
:mod:`eval.report.markdown` (the text); this module puts them together.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from eval.push import PushResult, summarize
from eval.report.markdown import report_text
from eval.report.plots import plot_push, plot_scenario, plot_summary
from eval.report.tables import paired_rows, paper_checks, result_rows, summary_rows, write_csv
from eval.runner import RunResult
from odd_gym.tasks.scenarios import Scenario


def write_report(out: Path, policies: Sequence[str], scenarios: Sequence[Scenario], nominal: Sequence[RunResult],
                 robust: Sequence[RunResult], push_results: Sequence[PushResult], dt: float,
                 meta: dict[str, Any], ranges_table: list[tuple[str, str]] | None = None,
                 plots: bool = True, push_series: Sequence[dict] = (), workers: int = 1) -> Path:
    """Write report.md, the CSVs and the plots into ``out``; return the path of report.md.

    ``push_series``: :func:`eval.push.series_program` records for the push-recovery figure (``plots/push.png``).
    ``workers`` > 1: the scenario figures are drawn by that many processes while this one draws the summary and
    push figures (the same files: each figure is drawn by one process from the same data)."""
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    summary = summary_rows(policies, scenarios, nominal, robust)
    paired = paired_rows(policies, scenarios, robust)
    checks = [c for c in paper_checks(policies, nominal, robust) if c["shown"] != "n/a"]
    push = summarize(list(push_results)) if push_results else {}
    write_csv(out / "results.csv", result_rows(nominal, robust))
    write_csv(out / "summary.csv", summary)
    if push_results:
        write_csv(out / "push.csv", [{"policy": r.policy, "direction": r.direction, "survived_Ns": r.survived,
                                      "failed_Ns": r.failed, "trials": len(r.trials)} for r in push_results])
    if checks:
        write_csv(out / "paper_checks.csv", checks)
    if plots:
        figs = [(s, [r for r in nominal if r.scenario == s.name], dt, out / "plots" / f"{s.name}.png")
                for s in scenarios]
        if workers > 1 and len(figs) > 1:
            with ProcessPoolExecutor(max_workers=min(int(workers), len(figs)),
                                     mp_context=mp.get_context("spawn")) as pool:
                # longest logs first, so that the last figure to start is a short one
                order = sorted(figs, key=lambda f: -max((len(r.log["t"]) for r in f[1] if r.log), default=0))
                done = [pool.submit(plot_scenario, *f) for f in order]
                _other_figures(policies, scenarios, summary, push, push_series, out)
                for fut in done:
                    fut.result()
        else:
            for f in figs:
                plot_scenario(*f)
            _other_figures(policies, scenarios, summary, push, push_series, out)
    path = out / "report.md"
    path.write_text(report_text(policies, scenarios, summary, paired, checks, push, push_results, meta,
                                len({r.seed for r in robust}), ranges_table, plots, bool(push_series)))
    return path


def _other_figures(policies: Sequence[str], scenarios: Sequence[Scenario], summary: list[dict], push: dict,
                   push_series: Sequence[dict], out: Path) -> None:
    """``plots/summary.png`` and, with ``push_series``, ``plots/push.png``."""
    plot_summary(policies, scenarios, summary, push, out / "plots" / "summary.png")
    if push_series:
        plot_push(policies, push_series, out / "plots" / "push.png")
