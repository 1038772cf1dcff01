#!/usr/bin/env bash
# Mutation testing of ODD Gym's core modules (not part of the default suite; CPU-heavy: run it at nice 10).
#
#   tools/mutation.sh              fresh run: every mutant of the modules in pyproject's [tool.mutmut] only_mutate
#   tools/mutation.sh --resume     continue / re-summarise the last run in mutants/
#   tools/mutation.sh --summary    only print the per-module table of the last run
#
# mutmut (no extra holds it: pip install 'mutmut==3.8.1' into .venv) copies the project into mutants/, writes one-line mutants of odd_gym/actuators.py,
# odd_gym/drive.py, odd_gym/kinematics.py, odd_gym/sensors.py, odd_gym/measurement.py, policies/pid.py and
# odd_gym/tasks/metrics.py (pyproject's only_mutate), and runs, for each, the tests
# of [tool.mutmut] pytest_add_cli_args_test_selection that reach the mutated function. A mutant is killed when a
# test fails. The table (module, mutants, killed, survived, timeouts, kill rate) goes into docs/testing.md.
# `.venv/bin/mutmut show NAME` prints one mutant's diff; `.venv/bin/mutmut results` lists the survivors.
# ODD_MUTATION_JOBS sets the parallel workers (default 2).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="$root/.venv/bin/python"
mutmut="$root/.venv/bin/mutmut"
if [ ! -x "$mutmut" ]; then
  echo "mutation.sh: mutmut is not installed in .venv (no extra holds it: .venv/bin/pip install 'mutmut==3.8.1')" >&2
  exit 2
fi
mode="${1:-run}"
if [ "$mode" = "run" ]; then
  rm -rf mutants
fi
if [ "$mode" != "--summary" ]; then
  start=$(date +%s)
  # the plant kernels run interpreted (the same code numba compiles): mutmut wraps functions in Python trampolines
  ODD_GYM_NO_JIT=1 MUJOCO_GL="${MUJOCO_GL:-osmesa}" nice -n 10 "$mutmut" run --max-children "${ODD_MUTATION_JOBS:-2}" >mutants.log 2>&1 \
    || { tail -c 3000 mutants.log >&2; exit 1; }
  echo "mutmut run: $(( $(date +%s) - start )) s (log: mutants.log)"
fi
"$py" - <<'PY'
import json
from collections import Counter
from pathlib import Path

from mutmut.stats import status_by_exit_code

rows, total = [], Counter()
for meta in sorted(Path("mutants").rglob("*.py.meta")):
    codes = json.loads(meta.read_text())["exit_code_by_key"]
    if not codes:
        continue
    c = Counter(status_by_exit_code[v] for v in codes.values())
    total.update(c)
    rows.append((str(meta.relative_to("mutants"))[: -len(".meta")], len(codes), c))
if not rows:
    raise SystemExit("no mutmut results in mutants/: run tools/mutation.sh first")


def line(name, n, c):
    checked = c["killed"] + c["survived"] + c["timeout"]
    rate = (c["killed"] + c["timeout"]) / checked if checked else float("nan")
    return (f"| {name} | {n} | {c['killed']} | {c['survived']} | {c['timeout']} | "
            f"{c['no tests'] + c['not checked'] + c['skipped'] + c['suspicious'] + c['segfault']} | {rate:.1%} |")


print("| module | mutants | killed | survived | timeout | not run | kill rate |")
print("|---|---|---|---|---|---|---|")
for name, n, c in rows:
    print(line(name, n, c))
print(line("**all**", sum(n for _, n, _ in rows), total))
PY
