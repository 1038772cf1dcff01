"""The simulated robot in its own process (``python -m simrobot.run`` with the real clock), over a
:class:`simrobot.pipe_bus.PipeBus`. This module does not import MuJoCo: only the child process does.

``SimProcess(...)`` starts ``python -m simrobot --fd N ...`` (the simulated robot package beside this one),
:meth:`SimProcess.start` waits until the child has built its model and starts both clocks together,
:meth:`SimProcess.finish` waits for the child to end (it runs 0.5 s longer than the runtime) and returns its JSON
summary (max / final |pitch|, fell, frames over the limit, its own slot timing).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from simrobot.pipe_bus import PipeBus

_PKG_ROOT = str(Path(__file__).resolve().parents[1])


def parse_command(text: str) -> tuple[float, float, float, float]:
    """"xdot,ydot,phidot,ddot" as four finite numbers; ValueError with the reason otherwise."""
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise ValueError(f"--command needs 4 numbers xdot,ydot,phidot,ddot, got {text!r}") from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"--command needs 4 finite numbers xdot,ydot,phidot,ddot, got {text!r}")
    return (vals[0], vals[1], vals[2], vals[3])


class SimProcess:
    """The simulated robot as a child process; ``bus`` is the runtime's end of the pipe bus."""

    def __init__(self, seconds: float, *, seed: int = 0, command: str = "0,0,0,0", scenario: str | None = None,
                 init_pitch: float = 0.0, params_path: str | None = None, realtime: bool = False,
                 cpu: int | None = None, current_limit: float = 20.0) -> None:
        self.bus, fd = PipeBus.pair()
        tmp = tempfile.NamedTemporaryFile(prefix="odd-sim-", suffix=".json", delete=False)  # noqa: SIM115
        tmp.close()
        self.summary_path = tmp.name
        cmd = [sys.executable, "-m", "simrobot", "--fd", str(fd), "--seconds", repr(float(seconds)),
               "--seed", str(int(seed)), "--command", command, "--init-pitch", repr(float(init_pitch)),
               "--summary", self.summary_path, "--current-limit", repr(float(current_limit))]
        if scenario:
            cmd += ["--scenario", scenario]
        if params_path:
            cmd += ["--params", str(params_path)]
        if realtime:
            cmd += ["--realtime"]
        if cpu is not None:
            cmd += ["--cpu", str(int(cpu))]
        self._cmd, self._fd = cmd, fd
        self.proc: subprocess.Popen | None = None
        # the child's stderr goes to a file (never a pipe: a real-time child must not block on a full pipe); read
        # back whole when it did not start (error()) and relayed after the run (finish())
        self._err = tempfile.TemporaryFile()  # noqa: SIM115 (closed in finish() / kill())
        self.error = ""
        """why the child did not start (its last stderr line, or what happened), set by :meth:`start`"""

    def launch(self) -> None:
        """Start the child process (call before this process asks for SCHED_FIFO: the child must build its model
        under the normal scheduler; it asks for its own real-time priority when ``realtime``)."""
        env = dict(os.environ)
        env["PYTHONPATH"] = _PKG_ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.proc = subprocess.Popen(self._cmd, pass_fds=(self._fd,), env=env, stderr=self._err)
        os.close(self._fd)

    def start(self, timeout: float = 60.0) -> bool:
        """Wait for the child's model build (``timeout`` s at most) and start it; False if it died or timed out
        (then :attr:`error` says why, in one line: the child's own last line of stderr, whole)."""
        if self.proc is None:
            self.launch()
        proc = self.proc
        assert proc is not None
        ok = self.bus.handshake(timeout, alive=lambda: proc.poll() is None)
        if not ok:
            try:  # it closed its end or exited: its stderr is complete once it has exited
                code = proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.error = f"it did not get ready within {timeout:g} s"
            else:
                last = self.stderr_text().strip().splitlines()
                self.error = f"exit {code}" + (f": {last[-1].strip()}" if last else " (no message)")
        return ok

    def stderr_text(self) -> str:
        """Everything the child wrote to stderr so far."""
        try:
            self._err.flush()
            self._err.seek(0)
            return self._err.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return ""

    def _relay_stderr(self) -> None:
        """The child's stderr (its warnings, notes) onto this process's, once, after the run."""
        text = self.stderr_text()
        if text.strip():
            sys.stderr.write(text if text.endswith("\n") else text + "\n")
            sys.stderr.flush()
        try:
            self._err.close()
        except OSError:  # pragma: no cover
            pass

    def finish(self, timeout: float = 10.0) -> dict:
        """Wait for the child's end (killed after ``timeout`` s) and return its summary ({} if it wrote none)."""
        self.bus.shutdown()  # the child ends at once when its peer closes
        if self.proc is None:
            return {}
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
        self._relay_stderr()
        try:
            with open(self.summary_path) as f:
                text = f.read()
            return json.loads(text) if text.strip() else {}
        except (OSError, ValueError):
            return {}
        finally:
            try:
                os.unlink(self.summary_path)
            except OSError:
                pass

    def kill(self) -> None:
        if self.proc is None:
            os.close(self._fd)
        elif self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        try:
            self._err.close()
        except OSError:  # pragma: no cover
            pass
        self.bus.shutdown()
        try:
            os.unlink(self.summary_path)
        except OSError:
            pass


__all__ = ["SimProcess", "parse_command"]
