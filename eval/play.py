"""A live view of ``ODD-v0``: MuJoCo's viewer with keyboard teleoperation, or an mp4 of a scenario, headless.

``python -m eval.play [--policy pid|learned|lqr|FILE.onnx] [--scenario NAME]`` (``./odd play``) opens MuJoCo's passive
viewer on the env and runs it in real time with the chosen policy. The keyboard sets the command
``[xdot_B, ydot_B, phidot_B, ddot]`` (held until changed, limited to the env's command ranges) and pushes the
robot (:data:`KEYS`; the viewer's own keys still work, e.g. F1 for its help). A gamepad, where one is present
(``/dev/input/js*``, or ``--gamepad DEVICE``), sets the command with its sticks and pushes with its buttons
(eval/gamepad.py). With ``--scenario`` the robot
follows that scenario's commands (the push keys still work) and starts over at its end. A fall or a slide end stop
resets the episode. A status line prints once a second.

``python -m eval.play --video out.mp4 --scenario NAME [--policy ...]`` renders the scenario offscreen (MUJOCO_GL,
default osmesa) at ``--fps`` (25) into an H.264 mp4 (imageio with imageio-ffmpeg, the ``sim`` extra); no display needed.

A machine without a display gets one line saying so (and how to write a video instead), not a GLFW error.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

import odd_gym
import policies
from eval import gamepad as gamepad_mod
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import SCENARIOS, Scenario, get

#: GLFW key codes (glfw.KEY_*) -> (action, argument). Commands change by the step given here per key press.
KEYS: dict[int, tuple[str, Any]] = {
    265: ("command", (0, +0.1)),    # Up: xdot_B + 0.1 m/s (forward)
    264: ("command", (0, -0.1)),    # Down: xdot_B - 0.1 m/s
    263: ("command", (1, +0.1)),    # Left: ydot_B + 0.1 m/s (to the left, +B_y)
    262: ("command", (1, -0.1)),    # Right: ydot_B - 0.1 m/s
    266: ("command", (2, +0.25)),   # Page Up: phidot_B + 0.25 rad/s (counter-clockwise)
    267: ("command", (2, -0.25)),   # Page Down: phidot_B - 0.25 rad/s
    268: ("command", (3, +0.02)),   # Home: ddot + 0.02 m/s (wider)
    269: ("command", (3, -0.02)),   # End: ddot - 0.02 m/s (narrower)
    257: ("stop", None),             # Enter: zero command
    260: ("push", (1.0, 0.0)),       # Insert: push forward (+B_x)
    261: ("push", (-1.0, 0.0)),      # Delete: push backward (-B_x)
    91: ("push", (0.0, 1.0)),        # [: push to the left (+B_y)
    93: ("push", (0.0, -1.0)),       # ]: push to the right (-B_y)
    301: ("reset", None),            # F12: new episode
}
KEY_HELP = ("Up/Down xdot +-0.1 m/s | Left/Right ydot +-0.1 m/s | PgUp/PgDn phidot +-0.25 rad/s | "
            "Home/End ddot +-0.02 m/s | Enter stop | Insert/Delete push forward/backward | [ ] push left/right | "
            "F12 reset")
#: m: ddot is zeroed this close to a slide end stop it moves towards (the env's own margin for drawn commands).
D_MARGIN = 0.02


class NoDisplayError(RuntimeError):
    """The viewer cannot open a window on this machine."""


@dataclass
class Teleop:
    """Teleop state shared between the viewer's thread (:meth:`on_key`), the gamepad's (:meth:`set_axis`,
    :meth:`act`; eval/gamepad.py) and the control loop (:meth:`take`)."""

    limits: tuple[float, float, float, float]
    """|xdot_B|, |ydot_B|, |phidot_B|, |ddot| limits (m/s, m/s, rad/s, m/s)."""
    push_impulse: float = 8.0
    """N s of one push."""
    command: np.ndarray = field(default_factory=lambda: np.zeros(4))
    _push: np.ndarray | None = None
    _reset: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def on_key(self, keycode: int) -> None:
        """The viewer's key callback (GLFW key code of a pressed key)."""
        action, arg = KEYS.get(int(keycode), (None, None))
        if action is not None:
            self.act(action, arg)

    def set_axis(self, index: int, fraction: float) -> None:
        """A gamepad stick: command ``index`` (0..3) at ``fraction`` (clipped to [-1, 1]) of its limit."""
        with self._lock:
            lim = self.limits[index]
            self.command[index] = float(np.clip(fraction, -1.0, 1.0)) * lim

    def act(self, action: str, arg: Any) -> None:
        """One teleop action (a :data:`KEYS` value, or a gamepad button's: ``eval.gamepad.BUTTONS``)."""
        with self._lock:
            if action == "command":
                i, step = arg
                lim = self.limits[i]
                self.command[i] = float(np.clip(round(self.command[i] + step, 6), -lim, lim))
            elif action == "stop":
                self.command[:] = 0.0
            elif action == "push":
                self._push = self.push_impulse * np.asarray(arg, dtype=float)
            elif action == "reset":
                self._reset = True

    def take(self) -> tuple[np.ndarray, np.ndarray | None, bool]:
        """(command, a pending push in B's [x, y] (N s) or None, a pending reset), clearing the pending ones."""
        with self._lock:
            out = self.command.copy(), self._push, self._reset
            self._push, self._reset = None, False
        return out


def limit_spacing_rate(command: np.ndarray, d: float, d_min: float, d_max: float) -> np.ndarray:
    """``command`` with ddot zeroed within :data:`D_MARGIN` of the end stop it moves towards."""
    c = np.array(command, dtype=float)
    if (c[3] < 0 and d < d_min + D_MARGIN) or (c[3] > 0 and d > d_max - D_MARGIN):
        c[3] = 0.0
    return c


def body_to_world(v_body: np.ndarray, yaw: float) -> np.ndarray:
    """A horizontal vector [x, y] in B's heading frame as world [x, y] (yaw counter-clockwise, rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1]])


def _yaw(info: dict) -> float:
    """Heading of B (rad) from the world positions of L and R (B_y points from R to L)."""
    v = np.asarray(info["position_L"])[:2] - np.asarray(info["position_R"])[:2]
    return math.atan2(v[1], v[0]) - 0.5 * math.pi


def has_display() -> bool:
    """Whether a window can be opened here (an X11 or Wayland display on Linux; assumed elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _no_display_message() -> str:
    return ("no display: MuJoCo's viewer needs a window (set DISPLAY, or run it on a desktop); on this machine write "
            "a video instead: python -m eval.play --video out.mp4 --scenario a_square")


def _open_viewer(model: Any, data: Any, key_callback: Any) -> Any:
    """``mujoco.viewer.launch_passive`` after checking a window can be opened (GLFW initialises)."""
    if not has_display():
        raise NoDisplayError(_no_display_message())
    try:
        import glfw  # noqa: PLC0415 (a display's window system: only for the live view)
        import mujoco.viewer  # noqa: PLC0415 (a display's window system: only for the live view)
    except (ImportError, RuntimeError) as exc:
        raise NoDisplayError(f"MuJoCo's viewer cannot start: {exc}") from exc
    # launch_passive initialises GLFW in a thread and would wait forever if that failed: try it here first.
    if not glfw.init():
        raise NoDisplayError(_no_display_message())
    return mujoco.viewer.launch_passive(model, data, key_callback=key_callback)


def _make(policy: str, contact: str, render: bool = False, width: int = 640, height: int = 480):
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo after MUJOCO_GL is set: glfw or osmesa)

    env = OddEnv(contact=contact, render_mode="rgb_array" if render else None, width=width, height=height)
    try:
        pol = policies.make(policy, env)
    except Exception:
        env.close()
        raise
    return env, pol


def play(policy: str = "pid", scenario: str | None = None, contact: str = "virtual", seed: int = 0,
         push_impulse: float = 8.0, seconds: float | None = None, gamepad: str | None = "auto") -> int:
    """The live view (see the module docstring). ``seconds`` ends it after that much simulated time. ``gamepad``:
    a joystick device (``/dev/input/jsN``), ``"auto"`` (the first one present, if any) or None (keyboard only)."""
    os.environ["MUJOCO_GL"] = "glfw"  # a window, not an offscreen context; before MuJoCo is imported
    os.environ.pop("PYOPENGL_PLATFORM", None)

    sc = get(scenario)[0] if scenario else None
    env, pol = _make(policy, contact)
    cr = env.config.commands
    teleop = Teleop(limits=(cr.xdot_max, cr.ydot_max, cr.phidot_max, cr.ddot_max), push_impulse=push_impulse)
    p = env.params
    schedule = sc.step_commands(env.dt) if sc is not None else None

    def reset():
        d0, yaw0 = (sc.d0, sc.yaw0) if sc is not None else (p.d_init, 0.0)
        obs, info = env.reset(seed=seed, options={"command": np.zeros(4), "d": d0, "pitch": 0.0, "yaw": yaw0})
        pol.reset()
        return obs, info

    obs, info = reset()
    try:
        viewer = _open_viewer(env.model, env.data, teleop.on_key)
    except NoDisplayError:
        env.close()
        raise
    print(KEY_HELP)
    pad = None
    device = gamepad_mod.find_device() if gamepad == "auto" else gamepad
    if device is not None:
        try:
            pad = gamepad_mod.GamepadReader(teleop, path=device)
            print(f"{device}: {gamepad_mod.HELP}")
        except OSError as exc:
            print(f"gamepad {device}: {exc.strerror or exc}; keyboard only")
    k, last_print = 0, 0.0
    try:
        with viewer:
            while viewer.is_running() and (seconds is None or info["time"] < seconds):
                t_wall = time.perf_counter()
                cmd, push, want_reset = teleop.take()
                if want_reset:
                    obs, info = reset()
                    k = 0
                if schedule is not None:
                    cmd = schedule[k % len(schedule)]
                    if k and k % len(schedule) == 0:
                        obs, info = reset()
                cmd = limit_spacing_rate(cmd, float(info["d"]), p.d_min, p.d_max)
                env.set_command(cmd)
                if push is not None:
                    env.push(body_to_world(push, _yaw(info)), 0.02)
                with viewer.lock():
                    obs, _, terminated, _, info = env.step(pol.act(obs))
                k += 1
                if terminated:
                    print(f"t={info['time']:.2f} s: {'fell' if info['fell'] else 'slide end stop'}; new episode")
                    obs, info = reset()
                    k = 0
                viewer.sync()
                if info["time"] - last_print >= 1.0 or info["time"] < last_print:
                    v = info["body_velocity"]
                    print(f"t={info['time']:6.2f} s  command [{cmd[0]:+.2f} {cmd[1]:+.2f} {cmd[2]:+.2f} {cmd[3]:+.3f}]"
                          f"  true [{v[0]:+.2f} {v[1]:+.2f} {v[2]:+.2f} {v[3]:+.3f}]  d {info['d']:.3f} m"
                          f"  pitch {info['pitch']:+.3f} rad  |i| max {np.max(np.abs(info['wheel_currents'])):.1f} A")
                    last_print = info["time"]
                if pad is not None and pad.error is not None:
                    print(f"gamepad {pad.error}; keyboard only")
                    pad = None
                time.sleep(max(0.0, env.dt - (time.perf_counter() - t_wall)))  # real time
    finally:
        if pad is not None:
            pad.close()
        env.close()
    return 0


def record(out: str | Path, scenario: str, policy: str = "pid", contact: str = "virtual", seed: int = 0,
           fps: int = 25, width: int = 640, height: int = 480, seconds: float | None = None) -> dict[str, Any]:
    """Render ``scenario`` with ``policy`` offscreen into the mp4 ``out`` (the first ``seconds`` of it, or all);
    return a summary (path, frames, fps, seconds simulated, fell, end_stop). A frame every round(1 / (fps dt))
    policy steps: 25 fps is every 8th step at 200 Hz."""
    odd_gym.use_headless_gl()
    import imageio.v2 as imageio  # noqa: PLC0415 (imageio: only for a video)

    sc = get(scenario)[0]
    env, pol = _make(policy, contact, render=True, width=width, height=height)
    every = max(1, int(round(1.0 / (fps * env.dt))))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = 0
    try:
        writer = imageio.get_writer(str(out), fps=1.0 / (every * env.dt), codec="libx264", quality=7,
                                    macro_block_size=8, ffmpeg_log_level="error")
    except (ImportError, ValueError, RuntimeError) as exc:
        env.close()
        raise RuntimeError(f"cannot write {out}: {exc} (the sim extra installs imageio-ffmpeg)") from exc
    if seconds is not None:
        sc = first_steps(sc, max(1, int(round(seconds / env.dt))), env.dt)

    def on_step(k: int, _obs: np.ndarray, _info: dict, terminated: bool) -> None:
        nonlocal frames
        if k % every == 0 or terminated:
            writer.append_data(env.render())
            frames += 1

    try:
        log = run_episode(env, pol, sc, seed, on_step)
    finally:
        writer.close()
        env.close()
    return {"path": out, "frames": frames, "fps": 1.0 / (every * env.dt), "seconds": float(log["t"][-1]),
            "fell": bool(log["fell"]), "end_stop": bool(log["end_stop"])}


def first_steps(sc: Scenario, n: int, dt: float) -> Scenario:
    """``sc`` cut after its first ``n`` policy steps of ``dt`` (its segments cut on the step grid)."""
    segments, left = [], n
    for count, (_, cmd) in zip(sc.step_counts(dt), sc.segments, strict=True):
        if left <= 0:
            break
        segments.append((min(count, left) * dt, cmd))
        left -= count
    return replace(sc, segments=tuple(segments))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="odd play", description=__doc__.splitlines()[0],
                                 epilog="keys: " + KEY_HELP + ". scenarios: " + ", ".join(SCENARIOS))
    ap.add_argument("--policy", default="pid",
                    help="a name policies.make knows (pid, learned, lqr) or an exported policy file (default pid)")
    ap.add_argument("--scenario", default=None, help="follow this scenario's commands (needed with --video)")
    ap.add_argument("--video", type=Path, default=None, help="write an mp4 of --scenario headless, no viewer")
    ap.add_argument("--fps", type=int, default=25, help="video frame rate (default 25)")
    ap.add_argument("--size", default="640x480", help="video WIDTHxHEIGHT (default 640x480)")
    ap.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--push", type=float, default=8.0, help="impulse of one push key press, N s (default 8)")
    ap.add_argument("--seconds", type=float, default=None, help="end after this much simulated time (view or video)")
    ap.add_argument("--gamepad", default="auto",
                    help="a joystick device (/dev/input/jsN), 'auto' (the first present; default) or 'none'")
    a = ap.parse_args(argv)
    if a.scenario is not None and a.scenario not in SCENARIOS:
        ap.error(f"unknown scenario {a.scenario!r}; known: {', '.join(SCENARIOS)}")
    if a.seconds is not None and not a.seconds > 0:
        ap.error("--seconds must be > 0")
    if not 0 < a.push <= 50:
        ap.error("--push must be in (0, 50] N s")
    try:
        if a.video is not None:
            if a.scenario is None:
                ap.error("--video needs --scenario NAME")
            if not 1 <= a.fps <= 200:
                ap.error("--fps must be in [1, 200]")
            try:
                w, h = (int(x) for x in a.size.lower().split("x"))
            except ValueError:
                ap.error(f"--size must be WIDTHxHEIGHT, got {a.size!r}")
            res = record(a.video, a.scenario, a.policy, a.contact, a.seed, a.fps, w, h, a.seconds)
            state = "fell" if res["fell"] else ("slide end stop" if res["end_stop"] else "completed")
            print(f"wrote {res['path']}: {res['frames']} frames at {res['fps']:.0f} fps, {res['seconds']:.1f} s "
                  f"simulated ({state})")
            return 0
        return play(a.policy, a.scenario, a.contact, a.seed, a.push, a.seconds,
                    None if a.gamepad == "none" else a.gamepad)
    except NoDisplayError as exc:
        print(f"odd play: {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError, RuntimeError) as exc:  # a bad policy file, an unwritable video path
        print(f"odd play: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
