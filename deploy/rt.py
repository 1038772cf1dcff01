"""Real-time set-up of a process (Linux): what reduces the jitter of a 1 kHz Python loop, each where permitted.

* ``SCHED_FIFO`` (priority 80 for the runtime, 70 for the simulated robot): the kernel runs the loop as soon as its
  sleep ends, ahead of every normal process (needs root or ``CAP_SYS_NICE``; refused -> a warning, the default
  scheduler);
* ``mlockall``: no page faults on the hot path (needs ``RLIMIT_MEMLOCK``);
* timer slack 1 ns (``prctl(PR_SET_TIMERSLACK)``): a normal process's ``nanosleep`` may otherwise end up to 50 us
  late so that the kernel can batch wake-ups (SCHED_FIFO has no slack anyway);
* a 0 us wake-up latency held through ``/dev/cpu_dma_latency`` (:func:`hold_cpu_awake`, needs root): no idle CPU
  enters a state it leaves late (measured on the dev VM: 4038 -> 143 overruns over 4 runs, docs/deploy.md);
* CPU affinity (``os.sched_setaffinity``): the runtime and the simulated robot on different cores, so neither
  migrates nor waits for the other.

The loop itself adds what Python can do: a sleep that ends ``spin_s`` before the deadline and a busy-wait for the
rest (:class:`deploy.runtime.RealClock`), the cyclic garbage collector frozen and off while it runs, its buffers
preallocated. Refusals never fail the run: they come back as notes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def realtime_setup(priority: int = 80, cpu: int | None = None, lock_memory: bool = True) -> list[str]:
    """SCHED_FIFO ``priority``, timer slack 1 ns, ``mlockall`` and (``cpu``) pinning, each where permitted.
    Returns the notes for what was refused (empty: all granted)."""
    notes = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        notes.append(f"SCHED_FIFO {priority} refused ({exc}); running with the default scheduler "
                     f"(grant CAP_SYS_NICE or run as root, see docs/deploy.md)")
    try:
        libc = _libc()
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
        if lock_memory and libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            notes.append(f"mlockall refused (errno {ctypes.get_errno()}); memory may be paged out "
                         f"(raise RLIMIT_MEMLOCK, see docs/deploy.md)")
    except (OSError, AttributeError) as exc:
        notes.append(f"prctl / mlockall unavailable ({exc})")
    return notes + hold_cpu_awake() + pin_cpu(cpu)


_LATENCY_FD: int | None = None


def hold_cpu_awake(path: str = "/dev/cpu_dma_latency", env: str = "ODD_RT_PMQOS") -> list[str]:
    """Ask the kernel's PM QoS for a 0 us wake-up latency for as long as this process lives (as ``cyclictest``
    does): the CPUs stay out of idle states that take long to leave -- on a VM, halting the virtual CPU, whose
    wake-up by the host comes milliseconds late; on a NUC, deep C-states. Costs power: an idle CPU polls instead of
    sleeping. ``$ODD_RT_PMQOS=0`` skips it (to measure without). Returns a note if refused."""
    global _LATENCY_FD
    if _LATENCY_FD is not None:
        return []
    if os.environ.get(env, "1") == "0":
        return [f"PM QoS wake-up latency not held (${env}=0)"]
    try:
        fd = os.open(path, os.O_RDWR)
        os.write(fd, (0).to_bytes(4, "little", signed=True))
    except OSError as exc:
        return [f"{path} refused ({exc.strerror or exc}); idle CPUs may wake late (see docs/deploy.md)"]
    _LATENCY_FD = fd
    return []


def pin_cpu(cpu: int | None) -> list[str]:
    """Run this process on ``cpu`` only (None: leave it); returns a note if refused."""
    if cpu is None:
        return []
    try:
        os.sched_setaffinity(0, {int(cpu)})
    except (OSError, ValueError, AttributeError) as exc:
        return [f"CPU affinity {cpu} refused ({exc})"]
    return []


def fifo_granted() -> bool:
    """Whether this process runs under SCHED_FIFO."""
    try:
        return os.sched_getscheduler(0) == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def two_cpus(env: str = "ODD_RT_CPUS") -> tuple[int, int] | None:
    """(runtime's CPU, simulated robot's CPU): the last two usable CPUs, or ``$ODD_RT_CPUS`` = "R,S"; None with
    fewer than two. (Which two made no measurable difference on the dev VM.)"""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return None
    if len(cpus) < 2:
        return None
    if os.environ.get(env):
        r, s = (int(x) for x in os.environ[env].split(","))
        return r, s
    return cpus[-1], cpus[-2]


__all__ = ["realtime_setup", "hold_cpu_awake", "pin_cpu", "fifo_granted", "two_cpus"]
