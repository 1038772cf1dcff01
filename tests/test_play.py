"""``./odd play``: keyboard mapping, the headless message, and a video of a scenario written offscreen."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval import gamepad as g
from eval import play

ROOT = Path(__file__).resolve().parent.parent


def test_keys_set_the_command_within_the_limits():
    t = play.Teleop(limits=(0.8, 0.5, 1.5, 0.12), push_impulse=6.0)
    up, left, pgup, home, enter, insert, bracket = 265, 263, 266, 268, 257, 260, 91
    for _ in range(3):
        t.on_key(up)
    t.on_key(left)
    t.on_key(pgup)
    t.on_key(home)
    cmd, push, reset = t.take()
    np.testing.assert_allclose(cmd, [0.3, 0.1, 0.25, 0.02])
    assert push is None and not reset
    for _ in range(20):
        t.on_key(up)
    assert t.take()[0][0] == pytest.approx(0.8)  # the env's xdot range
    t.on_key(enter)
    assert np.all(t.take()[0] == 0)
    t.on_key(insert)
    np.testing.assert_allclose(t.take()[1], [6.0, 0.0])
    assert t.take()[1] is None  # a push is taken once
    t.on_key(bracket)
    np.testing.assert_allclose(t.take()[1], [0.0, 6.0])
    t.on_key(ord("A"))  # not ours: ignored (the viewer's own binding)
    assert np.all(t.take()[0] == 0)


def test_pushes_are_along_the_heading():
    np.testing.assert_allclose(play.body_to_world(np.array([1.0, 0.0]), math.pi / 2), [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(play.body_to_world(np.array([0.0, 1.0]), math.pi / 2), [-1.0, 0.0], atol=1e-12)


def test_spacing_rate_stops_at_the_end_stops():
    c = np.array([0.0, 0.0, 0.0, -0.05])
    assert play.limit_spacing_rate(c, 0.215, 0.2, 0.5)[3] == 0.0
    assert play.limit_spacing_rate(c, 0.30, 0.2, 0.5)[3] == -0.05
    assert play.limit_spacing_rate(-c, 0.49, 0.2, 0.5)[3] == 0.0


def test_no_display_gives_one_clear_line():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "eval.play", "--seconds", "1"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--video" in lines[0], r.stderr
    assert "GLFW" not in r.stderr and "Traceback" not in r.stderr


def test_cli_refusals(capsys):
    for argv, words in ((["--video", "x.mp4"], "needs --scenario"), (["--scenario", "nosuch"], "unknown scenario"),
                        (["--seconds", "nan"], "--seconds")):
        with pytest.raises(SystemExit):
            play.main(argv)
        assert words in capsys.readouterr().err


@pytest.mark.integration  # renders and encodes a video, ~6 s
def test_video_of_a_scenario(tmp_path):
    """The CLI end to end, in its own process (an offscreen GL context of its own, as a user runs it)."""
    pytest.importorskip("imageio_ffmpeg")
    pytest.importorskip("mujoco")
    import imageio.v2 as imageio  # noqa: PLC0415 (imageio: after the importorskip of its ffmpeg)

    out = tmp_path / "v.mp4"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "osmesa"))
    r = subprocess.run([sys.executable, "-m", "eval.play", "--video", str(out), "--scenario", "a_square",
                        "--seconds", "0.4", "--size", "160x120", "--fps", "25"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "11 frames at 25 fps" in r.stdout and "completed" in r.stdout, r.stdout
    reader = imageio.get_reader(str(out))
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    assert meta["fps"] == pytest.approx(25.0) and frames[0].shape == (120, 160, 3) and len(frames) == 11
    assert np.std(frames[-1]) > 5  # a rendered scene, not a blank frame


def _ev(value: int, type_: int, number: int, t: int = 0) -> bytes:
    return g.EVENT.pack(t, value, type_, number)


def test_gamepad_events_drive_the_teleop():
    """Linux joystick events (struct js_event) -> the command as a fraction of its limit, buttons -> actions."""
    t = play.Teleop(limits=(0.8, 0.5, 1.5, 0.12), push_impulse=6.0)
    m = g.PadMapper(t)
    raw = b"".join([
        _ev(0, g.JS_EVENT_AXIS | g.JS_EVENT_INIT, 1),   # the state sent at open: centred
        _ev(-32767, g.JS_EVENT_AXIS, 1),                # left stick fully forward -> xdot +0.8
        _ev(32767, g.JS_EVENT_AXIS, 0),                 # left stick fully right -> ydot -0.5 (right is -B_y)
        _ev(-16384, g.JS_EVENT_AXIS, 3),                # right stick half left -> phidot > 0 (CCW)
        _ev(-32767, g.JS_EVENT_AXIS, 2),                # left trigger at rest: unmapped, ignored
    ])
    for ev in g.parse(raw):
        m.apply(ev)
    cmd, push, reset = t.take()
    half = (16384 / 32767 - g.DEADZONE) / (1 - g.DEADZONE)
    np.testing.assert_allclose(cmd, [0.8, -0.5, 1.5 * half, 0.0])
    assert push is None and not reset
    # a stick resting inside the dead zone reads 0, and jitter there does not overwrite what the keyboard set
    m.apply(next(g.parse(_ev(1000, g.JS_EVENT_AXIS, 4))))
    t.on_key(268)  # Home: ddot + 0.02
    m.apply(next(g.parse(_ev(-900, g.JS_EVENT_AXIS, 4))))
    assert t.take()[0][3] == pytest.approx(0.02)
    # buttons act on press only, not on release nor on the initial state
    for ev in g.parse(_ev(1, g.JS_EVENT_BUTTON | g.JS_EVENT_INIT, 3) + _ev(1, g.JS_EVENT_BUTTON, 2)
                      + _ev(0, g.JS_EVENT_BUTTON, 2)):
        m.apply(ev)
    np.testing.assert_allclose(t.take()[1], [0.0, 6.0])  # X: one push to the left
    m.apply(next(g.parse(_ev(1, g.JS_EVENT_BUTTON, 0))))  # A: stop
    assert np.all(t.take()[0] == 0)
    m.apply(next(g.parse(_ev(1, g.JS_EVENT_BUTTON, 7))))  # Start: reset
    assert t.take()[2]
    with pytest.raises(ValueError, match="8-byte"):
        list(g.parse(b"\x00" * 12))


def test_gamepad_reader_thread_reads_a_device_and_reports_its_end():
    """The reader on a pipe standing in for /dev/input/js0: events split across reads, then the device goes away."""
    t = play.Teleop(limits=(0.8, 0.5, 1.5, 0.12))
    r, w = os.pipe()
    reader = g.GamepadReader(t, fd=r)
    data = _ev(-32767, g.JS_EVENT_AXIS, 1) + _ev(1, g.JS_EVENT_BUTTON, 7)
    os.write(w, data[:5])
    os.write(w, data[5:])
    os.close(w)  # unplugged
    reader.join(5.0)
    assert reader.error is not None and "closed" in reader.error
    assert reader.events == 2
    cmd, _, reset = t.take()
    assert cmd[0] == pytest.approx(0.8) and reset
    reader.close()
    with pytest.raises(ValueError, match="exactly one"):
        g.GamepadReader(t)
