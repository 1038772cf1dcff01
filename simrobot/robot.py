"""A simulated ODD robot on the CAN bus: the MuJoCo model behind four C620 ESCs and the STM32 board.

It uses what ``ODD-v0`` uses -- ``odd_gym.model.build_model(params, contact)`` and ``ModelIndex``, the
:class:`~odd_gym.actuators.MotorModel` (M3508 + C620), and the sensor models :class:`~odd_gym.sensors.Imu`,
:class:`~odd_gym.sensors.WheelEncoders`, :class:`~odd_gym.sensors.DrawWire` with the env's default
:class:`~odd_gym.sensors.SensorNoise` -- and speaks exactly the frames of ``docs/can_bus.md``:

* C620 ESC n (n = 1..4 = wheel n, sign +1: the model's wheel joints already follow ``odd_gym.conventions``):
  0x200 + n every 1 ms with rotor angle counts, integer rotor rpm, torque current, temperature; it applies the
  currents of the newest 0x200 frame received (``cmd_latency`` after it was sent) and keeps it (a real C620's
  timeout is unknown; the runtime must not rely on one).
* STM32: IMU rates / attitude / accel at 200 Hz in slots 0 / 1 / 2 (same counter per sample; the IMU model's
  5 ms delay included), draw-wire at 100 Hz in slot 3, command input at 50 Hz (ms 4, 24, ...), heartbeat at
  20 Hz (ms 9, 59), as in the slot schedule; quantised by the codec like the real frames.
* ``latency`` -- every frame it sends reaches the bus ``tx_latency`` after its sample instant.

Time: :meth:`advance_to(t)` steps the physics in 1 ms ticks (``physics_dt``, one ESC period) up to ``t``,
so the robot runs under a :class:`deploy.runtime.VirtualClock` (deterministic; tests) or from its own
real-time thread / process (:meth:`run_realtime`; the CLI and the timing benchmark).

The operator "holds" the robot upright (root pose and velocity frozen) until the first non-zero current
arrives -- the arming sequence on the real robot -- then lets go.
"""

from __future__ import annotations

import gc
import heapq
import json
import os
import stat
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import mujoco
import numpy as np

from deploy import protocol as P
from deploy.cli import (
    MAX_SECONDS,
    MAX_SEED,
    OneLineParser,
    Refused,
    _open_bus,
    check_files,
    finite_float,
    load_params,
    whole_number,
)
from deploy.rt import fifo_granted, pin_cpu, realtime_setup
from odd_gym.params import C620_MAX_CURRENT_A, RobotParams
from odd_gym.plant import T_D, T_IMU, T_PITCH, T_VEL, T_YAW, Plant
from odd_gym.sensors import SensorNoise
from odd_gym.tasks.scenarios import SCENARIOS
from simrobot.pipe_bus import PipeBus
from simrobot.process import parse_command

CommandScript = Callable[[float], tuple[float, float, float, float]]
"""The operator's command as a function of the time since the robot was released (s)."""


def constant_command(cmd=(0.0, 0.0, 0.0, 0.0)) -> CommandScript:
    c = tuple(float(x) for x in cmd)
    return lambda t: c


def scenario_command(scenario, dt: float = 0.005) -> CommandScript:
    """The command schedule of an ``odd_gym.tasks.scenarios.Scenario`` (zero after its end)."""
    cmds = scenario.step_commands(dt)
    zero = (0.0, 0.0, 0.0, 0.0)

    def script(t: float):
        k = int(t / dt + 1e-9)
        return tuple(cmds[k].tolist()) if 0 <= k < len(cmds) else zero

    return script


@dataclass(frozen=True)
class Latency:
    """s: transport latencies of the simulated bus."""

    tx_latency: float = 2e-4
    """from the sample instant to the frame on the bus (ESC/STM32 firmware + one 135 us frame)."""
    cmd_latency: float = 2e-4
    """from a 0x200 frame's send to the C620 applying it."""


class SimRobot:
    """The MuJoCo robot behind the ESC and STM32 frames. Call :meth:`advance_to` with increasing times."""

    def __init__(self, bus: can.BusABC, params: RobotParams | None = None, contact: str = "virtual",
                 noise: SensorNoise | None = None, seed: int = 0, script: CommandScript | None = None,
                 enable_at: float = 0.2,
                 latency: Latency | None = None, physics_dt: float = 1e-3, init_pitch: float = 0.0,
                 d0: float | None = None, hold: bool = True, heartbeat_status: int | None = None) -> None:
        self.bus = bus
        self.params = p = params if params is not None else RobotParams.default()
        self.noise = noise if noise is not None else SensorNoise()
        self.plant = Plant(p, 1, contact=contact, timestep=physics_dt, noise=self.noise, imu_period=0.005)
        self.model = self.plant.model
        self.index = self.plant.index
        self.dt = self.plant.dt
        self.tick_ms = int(round(1e-3 / self.dt))  # physics steps per 1 ms slot
        if abs(self.tick_ms * self.dt - 1e-3) > 1e-9:
            raise ValueError("physics_dt must divide 1 ms")
        self.encoders = self.plant.encoders[0]
        self._rows = np.zeros(1, dtype=np.int64)
        self._imu_out = np.zeros((1, 8))
        self._dw_out = np.zeros((1, 2))
        self._t1 = np.zeros(1)
        self.script = script if script is not None else constant_command()
        self.enable_at = float(enable_at)
        self.release_t: float | None = None
        self.latency = latency if latency is not None else Latency()
        self.status = (P.STATUS_IMU_OK | P.STATUS_DRAW_WIRE_OK | P.STATUS_REMOTE_OK
                       if heartbeat_status is None else heartbeat_status)
        self._rng = np.random.default_rng(seed)
        self._set_initial_state(p.d_init if d0 is None else d0, init_pitch)
        rq = self.index.root_qpos
        self._root0 = self.qpos[rq:rq + 7].copy()
        self.held = hold
        self.ms = 0  # whole milliseconds simulated
        self.t = 0.0
        self._pending: list[tuple[float, int, tuple[float, float, float, float]]] = []  # (apply time, seq, amps)
        self._outbox: list[tuple[float, int, int, bytes]] = []
        self._seq = 0
        self.rx_commands: list[tuple[float, tuple[float, float, float, float]]] = []
        self.rx_bad = 0
        self.bus_errors = 0
        self.truth: dict[str, list] = {k: [] for k in ("t", "command", "velocity", "d", "pitch", "B", "L", "R",
                                                        "current", "wheel_speed")}

    # ------------------------------------------------------------------------------------------
    # The robot's state (the plant's robot 0)
    # ------------------------------------------------------------------------------------------
    @property
    def qpos(self) -> np.ndarray:
        """The robot's qpos, live: a write is the state of the next physics step (then call :meth:`forward`
        if derived values must follow at once)."""
        return self.plant.backend.qpos[0]

    @property
    def qvel(self) -> np.ndarray:
        """The robot's qvel, live (see :attr:`qpos`)."""
        return self.plant.backend.qvel[0]

    def forward(self) -> None:
        """``mj_forward`` of the robot: derived values (attitude, sites, sensors) follow the state."""
        self.plant.backend.forward([0])

    @property
    def data(self) -> mujoco.MjData:
        """A snapshot of the robot's state as an ``MjData`` (derived fields computed); writing to it changes nothing."""
        return self.plant.data(0)

    @property
    def held(self) -> bool:
        """The operator holds the robot: its root pose is the settled start pose after every physics step."""
        return bool(self.plant.held[0])

    @held.setter
    def held(self, on: bool) -> None:
        self.plant.hold(0, bool(on), root=self._root0)

    @property
    def i_cmd(self) -> list[float]:
        """A: the current commands the ESCs apply now."""
        return self.plant.target[0].tolist()

    @property
    def motor_current(self) -> np.ndarray:
        """A: each motor's actual torque current (what the C620 reports)."""
        return self.plant.current[0].copy()

    def push(self, impulse, duration: float = 0.01) -> None:
        """Push the body: a world-frame impulse (N s, [x, y] or [x, y, z]) over ``duration`` s, from the next
        physics step on (:meth:`odd_gym.plant.Plant.push`)."""
        self.plant.push(0, impulse, duration)

    def _set_initial_state(self, d: float, pitch: float) -> None:
        """Reset to spacing ``d`` and ``pitch``, then settle the suspension with the body held, so release starts
        from rest."""
        self.plant.reset(0, self._rng, d, pitch)
        self.plant.settle(0, 300)

    def _send(self, due: float, frame_id: int, data: bytes) -> None:
        self._seq += 1
        heapq.heappush(self._outbox, (due, self._seq, frame_id, data))

    def _flush(self, t: float) -> None:
        ob = self._outbox
        while ob and ob[0][0] <= t + 1e-12:
            _, _, fid, data = heapq.heappop(ob)
            try:
                self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            except can.CanError:
                pass

    def _receive(self, t: float) -> None:
        while True:
            try:
                msg = self.bus.recv(0.0)
            except can.CanError:  # a bus error ends this pass (a closed peer would otherwise spin here forever)
                self.bus_errors += 1
                return
            if msg is None:
                return
            if msg.is_error_frame or msg.is_extended_id or msg.arbitration_id != P.C620_COMMAND_ID:
                continue
            try:
                cur = P.decode_currents(bytes(msg.data))
            except ValueError:
                self.rx_bad += 1
                continue
            self.rx_commands.append((t, tuple(cur)))
            self._seq += 1
            heapq.heappush(self._pending, (t + self.latency.cmd_latency, self._seq, tuple(cur)))

    def _apply_commands(self, t: float) -> None:
        # zero-order hold at the 1 ms slot resolution: a command due before the slot's midpoint drives the slot
        pend = self._pending
        while pend and pend[0][0] <= t + 5e-4:
            _, _, cur = heapq.heappop(pend)
            self.plant.target[0] = cur
            if self.held and any(c != 0.0 for c in cur):
                self.held = False
            if self.release_t is None and any(c != 0.0 for c in cur):
                self.release_t = t

    # ------------------------------------------------------------------------------------------
    def advance_to(self, t: float) -> None:
        """Simulate up to time ``t`` (s) in 1 ms slots; frames due by ``t`` are on the bus on return."""
        while (self.ms + 1) * 1e-3 <= t + 1e-9:
            self._slot()
        self._receive(t)
        self._flush(t)

    def _slot(self) -> None:
        """One millisecond: take commands, step the physics, emit the slot's frames."""
        plant, idx = self.plant, self.index
        t0 = self.ms * 1e-3
        self._receive(t0)
        self._flush(t0)
        self._apply_commands(t0)
        for _ in range(self.tick_ms):  # the ESCs apply currents: no speed loop on the robot's side of the bus
            plant.substep(speed_mode=False)
            self.t += self.dt
        self.ms += 1
        t = self.ms * 1e-3
        due = t + self.latency.tx_latency
        truth = plant.read_truth()[0]
        # ESC feedback, all four every ms
        counts, rpm = self.encoders.measure(self.qpos[idx.wheel_qpos], self.qvel[idx.wheel_qvel])
        cur = plant.current[0]
        for i in range(4):
            self._send(due, 0x201 + i, P.encode_feedback(int(counts[i]), int(rpm[i]), float(cur[i]), 30))
        # STM32 slots
        slot = self.ms % 5
        yaw = float(truth[T_YAW])
        if slot == 0:  # new IMU sample (the IMU model applies the 5 ms sensor delay)
            self._t1[0] = t
            x = plant.imu.measure(self._rows, plant.truth[0:1, T_IMU], self._t1, self._imu_out)[0].tolist()
            self._imu = x
            self._imu_yaw = yaw
            self._imu_counter = (self.ms // 5) & 0xFF
            self._send(due, P.IMU_RATES_ID, P.encode_imu_rates(x[2], x[3], x[4], self._imu_counter))
        elif slot == 1 and hasattr(self, "_imu"):
            x = self._imu
            self._send(due, P.IMU_ATTITUDE_ID, P.encode_imu_attitude(x[0], x[1], self._imu_yaw, self._imu_counter))
        elif slot == 2 and hasattr(self, "_imu"):
            x = self._imu
            self._send(due, P.IMU_ACCEL_ID, P.encode_imu_accel(x[5], x[6], x[7], self._imu_counter))
        elif slot == 3 and self.ms % 10 == 3:
            dm = float(plant.draw_wire.measure(self._rows, plant.truth[0:1, T_D], 0.01, self._dw_out)[0, 0])
            self._send(due, P.DRAW_WIRE_ID, P.encode_draw_wire(dm, (self.ms // 10) & 0xFF))
        elif slot == 4:
            if self.ms % 20 == 4:
                cmd = self.command_at(t)
                enable = t >= self.enable_at
                self._send(due, P.COMMAND_INPUT_ID,
                           P.encode_command_input(*cmd, enable, True, (self.ms // 20) & 0x0F))
            elif self.ms % 50 == 9:
                self._send(due, P.HEARTBEAT_ID, P.encode_heartbeat(self.status, (self.ms // 50) & 0xFF))
        if self.ms % 5 == 0 and self.release_t is not None:
            self._record(t, truth)

    def command_at(self, t: float) -> tuple[float, float, float, float]:
        """The operator's command at robot time ``t``: zero until release, then the script."""
        if self.release_t is None:
            return (0.0, 0.0, 0.0, 0.0)
        return self.script(t - self.release_t)

    def _record(self, t: float, truth: np.ndarray) -> None:
        """One row of :attr:`truth` (every 5 ms after release), in the fields of
        :func:`odd_gym.tasks.episode.run_episode`."""
        b, left, right = self.plant.positions(0)
        tr = self.truth
        tr["t"].append(t - self.release_t)
        tr["command"].append(self.script(t - self.release_t - 0.005))
        tr["velocity"].append(tuple(truth[T_VEL:T_VEL + 4].tolist()))
        tr["d"].append(float(truth[T_D]))
        tr["pitch"].append(float(truth[T_PITCH]))
        tr["B"].append(b.tolist())
        tr["L"].append(left.tolist())
        tr["R"].append(right.tolist())
        tr["current"].append(self.plant.current[0].tolist())
        tr["wheel_speed"].append(self.qvel[self.index.wheel_qvel].tolist())

    def log(self) -> dict:
        """:attr:`truth` as arrays (the log of :func:`odd_gym.tasks.episode.run_episode`, for
        :func:`odd_gym.tasks.metrics.evaluate`)."""
        out = {k: np.asarray(v, dtype=float) for k, v in self.truth.items()}
        out["fell"] = np.array(bool(out["pitch"].size and np.abs(out["pitch"]).max() > 0.6))
        out["end_stop"] = np.array(False)
        return out

    @property
    def pitch(self) -> float:
        """rad: the robot's pitch now (before the last physics step's integration, as every reading here)."""
        return float(self.plant.read_truth()[0, T_PITCH])

    # ------------------------------------------------------------------------------------------
    def run_realtime(self, seconds: float, stop: threading.Event | None = None, spin_s: float = 2e-4,
                     yield_spin: bool = True) -> dict:
        """Run in real time from this thread / process: one slot per wall-clock millisecond (sleep until ``spin_s``
        before it, then spin: with ``time.sleep(0)`` turns when sharing the process with the runtime's thread, a
        bare busy-wait in its own process); late slots are caught up at once (the physics never skips time).
        Returns timing figures: slots, how many started > 1 ms late, the largest lateness (ms)."""
        now = time.perf_counter
        t0 = now()
        late_n, late_max = 0, 0.0
        while self.ms * 1e-3 < seconds and not (stop is not None and stop.is_set()):
            target = t0 + (self.ms + 1) * 1e-3
            rest = target - now() - spin_s
            if rest > 0:
                time.sleep(rest)
            if yield_spin:
                while now() < target:
                    time.sleep(0)
            else:
                while now() < target:
                    pass
            t = now() - t0
            lag = t - (self.ms + 1) * 1e-3
            if lag > 1e-3:
                late_n += 1
            late_max = max(late_max, lag)
            self.advance_to(t)
            if getattr(self.bus, "peer_closed", False):  # the runtime ended: so does the robot
                break
        return {"slots": self.ms, "late_slots": late_n, "late_max_ms": late_max * 1e3}

    def summary(self, current_limit: float = 20.0) -> dict:
        """What the runtime's process needs to judge a run: max / final |pitch| after release, fell, frames over
        ``current_limit`` (A)."""
        pitch = np.abs(np.asarray(self.truth["pitch"], dtype=float))
        over = sum(1 for _, c in self.rx_commands if any(abs(i) > current_limit for i in c))
        return {"released": self.release_t is not None, "release_t": self.release_t,
                "max_pitch": float(pitch.max()) if pitch.size else 0.0,
                "final_pitch": float(pitch[-1]) if pitch.size else 0.0,
                "fell": bool(pitch.size and pitch.max() > 0.6), "rx_commands": len(self.rx_commands),
                "over_limit": over, "rx_bad": self.rx_bad,
                "final_B": self.truth["B"][-1][:2] if self.truth["B"] else None}


def make_script(scenario: str | None, command: str = "0,0,0,0") -> CommandScript:
    """A named :mod:`odd_gym.tasks.scenarios` scenario, or a constant command "xdot,ydot,phidot,ddot" (ValueError
    otherwise)."""
    if scenario:
        if scenario not in SCENARIOS:
            raise ValueError(f"--scenario {scenario!r} is not one of {', '.join(SCENARIOS)}")
        return scenario_command(SCENARIOS[scenario])
    return constant_command(parse_command(command))


def build_parser():
    """``python -m simrobot``'s options (errors as one line, exit 2: :class:`deploy.cli.OneLineParser`)."""
    ap = OneLineParser(prog="python -m simrobot", description="simulated ODD robot on a CAN bus")
    ap.add_argument("--fd", type=whole_number("--fd", 0, 2**31 - 1), default=None,
                    help="file descriptor of a PipeBus socket (from the runtime)")
    ap.add_argument("--interface", default="udp_multicast")
    ap.add_argument("--channel", default="239.74.163.2")
    ap.add_argument("--seconds", type=finite_float("--seconds", 0.0, MAX_SECONDS), default=10.0)
    ap.add_argument("--scenario", default=None, help="an odd_gym.tasks.scenarios name (e.g. stand, a_square)")
    ap.add_argument("--command", default="0,0,0,0")
    ap.add_argument("--seed", type=whole_number("--seed", 0, MAX_SEED), default=0)
    ap.add_argument("--init-pitch", type=finite_float("--init-pitch"), default=0.0)
    ap.add_argument("--params", default=None, help="robot parameters YAML (default: the package's)")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO 70 + mlockall where permitted")
    ap.add_argument("--cpu", type=whole_number("--cpu", 0, 4095), default=None, help="pin to this CPU")
    ap.add_argument("--summary", default=None, help="write a JSON summary of the run here")
    ap.add_argument("--current-limit", type=finite_float("--current-limit", 0.0, C620_MAX_CURRENT_A), default=20.0,
                    help="A: frames above this are counted")
    return ap


def _pipe_bus(fd: int):
    """The :class:`~simrobot.pipe_bus.PipeBus` on ``fd``; :class:`deploy.cli.Refused` unless it is an open socket."""
    try:
        mode = os.fstat(fd).st_mode
    except OSError as exc:
        raise Refused(f"--fd {fd}: not an open file descriptor ({exc.strerror})") from None
    if not stat.S_ISSOCK(mode):
        raise Refused(f"--fd {fd}: not a socket (the runtime's end of a PipeBus pair: python -m simrobot.run)")
    return PipeBus(fd)


def main(argv: list[str] | None = None) -> int:
    """``python -m simrobot``: the robot as its own process, the runtime in another -- over the file
    descriptor of a :class:`simrobot.pipe_bus.PipeBus` pair (``--fd``, what ``python -m simrobot.run`` uses) or a
    python-can interface (``--interface udp_multicast --channel GROUP``). A refused start is one line on stderr,
    exit 2 (what :class:`simrobot.process.SimProcess` reports as the reason its child did not start)."""
    try:
        return _main(build_parser().parse_args(argv))
    except Refused as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2


def _main(a) -> int:
    try:
        script = make_script(a.scenario, a.command)
    except ValueError as exc:
        raise Refused(str(exc)) from None
    params = load_params(a.params)
    check_files({"--summary": a.summary}, {"--params": a.params})
    bus = _pipe_bus(a.fd) if a.fd is not None else _open_bus(a.interface, a.channel)
    timing: dict = {}
    robot = None
    try:
        warm = can.Bus(interface="virtual", channel=f"odd-warm-{os.getpid()}", receive_own_messages=False)
        try:  # a throwaway robot runs every kernel once: numba compiles (or loads) them before the clock starts
            SimRobot(warm, params, seed=a.seed).advance_to(0.02)
        finally:
            warm.shutdown()
        robot = SimRobot(bus, params, seed=a.seed, script=script, init_pitch=a.init_pitch)

        notes = realtime_setup(70) if a.realtime else []
        if a.cpu is not None and (fifo_granted() or not a.realtime):  # pinned without FIFO only on request
            notes += pin_cpu(a.cpu)

        gc.collect()
        gc.freeze()
        gc.disable()
        if a.fd is not None and not bus.ready_and_wait():
            return 1
        timing = robot.run_realtime(a.seconds + 0.5, yield_spin=False)
        timing["notes"] = notes
    finally:
        if a.summary and robot is not None:
            with open(a.summary, "w") as f:
                json.dump({**robot.summary(a.current_limit), **timing}, f)
        bus.shutdown()
    return 0
