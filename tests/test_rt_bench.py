"""``python -m simrobot.bench``'s real-time count: a run is clean only with exit 0, the robot upright, no fault and
no fallback (a DEGRADED standing robot is not clean); the pooled figures and the cycles' split come from the logs.
The runs are faked here (what one run returns); the real ones are the benchmark's, not a test's."""

from __future__ import annotations

import numpy as np
import pytest

from simrobot import bench


def _run(exit_code: int = 0, fault: str = "none", degraded: str = "none", fell: bool = False) -> dict:
    return {"exit": exit_code, "fault": fault, "degraded": degraded, "wall_s": 11.0, "load_before": 1.0,
            "load_after": 1.0, "stderr": "", "period_p99_dev_ms": 0.01, "overruns": 2, "fifo": True,
            "policy_cpu_us": {"p99": 15.0}, "events": [],
            "sim": {"released": True, "fell": fell, "slots": 1000, "late_slots": 1},
            "periods": np.full(999, 1e-3), "late_us": np.full(1000, 5.0), "compute_us": np.full(1000, 150.0)}


def test_only_exit_0_upright_no_fault_no_fallback_is_clean(monkeypatch, capsys) -> None:
    runs = iter([_run(), _run(degraded="oscillation"), _run(exit_code=3, fault="tilt"), _run(fell=True),
                 _run(exit_code=1)])
    monkeypatch.setattr(bench, "one_run", lambda *a, **k: next(runs))
    r = bench.realtime_runs(5, 1.0)
    assert r["clean"] == 1
    assert r["upright_no_fault"] == 3  # the DEGRADED one and the exit-1 one stood without a fault
    assert r["degraded"] == ["oscillation"] and r["faults"] == ["tilt"]
    assert r["late_p99_us"] == 5.0 and r["compute_p99_us"] == 150.0
    assert r["sim_late_slots"] == 5 and r["sim_slots"] == 5000
    assert "events:" in capsys.readouterr().out  # the runs that are not clean say why


def test_idle_loop_reports_the_floor_without_asserting_speed(monkeypatch, capsys) -> None:
    """``--idle-loop``: the empty loop under the runtime's set-up prints its figures (speed is not asserted)."""
    monkeypatch.setattr(bench, "realtime_setup", lambda prio, cpu=None: ["refused (test)"])
    assert bench.main(["--idle-loop", "--seconds", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "empty 1 kHz loop" in out and "p99" in out and "refused (test)" in out
    assert bench.main.__module__ == "simrobot.bench"


def test_idle_loop_refuses_a_bad_length(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        bench.main(["--idle-loop", "--seconds", "nan"])
    assert exc.value.code == 2 and "--seconds" in capsys.readouterr().err
