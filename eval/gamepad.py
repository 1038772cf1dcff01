"""Gamepad teleoperation for ``odd play``: the Linux joystick interface (``/dev/input/js*``), no extra package.

The kernel's joystick driver (``joydev``) turns every gamepad it knows (Xbox, PlayStation, most USB pads) into a
character device that yields 8-byte events, ``struct js_event`` of ``linux/joystick.h``: ``u32 time`` (ms),
``s16 value`` (an axis in [-32767, 32767], a button 0/1), ``u8 type`` (1 button, 2 axis, | 0x80 for the initial
state sent at open) and ``u8 number``. :class:`GamepadReader` reads them in a thread and drives a
:class:`eval.play.Teleop`: the sticks set the command as a fraction of its limit (absolute, not stepped as the keys
do), the buttons stop, push and reset.

Default mapping (:data:`AXES`, :data:`BUTTONS`; the xpad/hid layout of an Xbox-style pad): left stick forward/back
-> ẋ_B, left stick left/right -> ẏ_B (left is +B_y), right stick left/right -> φ̇_B (left is counter-clockwise),
right stick forward/back -> ḋ (forward widens). A stick axis's own sign on the device: pushed forward or left is
negative, hence the -1 signs. Within :data:`DEADZONE` of centre an axis reads 0.
"""

from __future__ import annotations

import glob
import os
import struct
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

#: ``struct js_event``: u32 time (ms), s16 value, u8 type, u8 number; native byte order (the kernel's).
EVENT = struct.Struct("=IhBB")
JS_EVENT_BUTTON, JS_EVENT_AXIS, JS_EVENT_INIT = 0x01, 0x02, 0x80
AXIS_FULL = 32767
#: share of the full stick travel read as 0 (pads rest a few % off centre).
DEADZONE = 0.12
#: device axis number -> (command index 0..3 = xdot_B, ydot_B, phidot_B, ddot; sign).
AXES: dict[int, tuple[int, float]] = {
    1: (0, -1.0),  # left stick Y (forward is negative) -> xdot_B forward
    0: (1, -1.0),  # left stick X (left is negative) -> ydot_B to the left (+B_y)
    3: (2, -1.0),  # right stick X (left is negative) -> phidot_B counter-clockwise
    4: (3, -1.0),  # right stick Y (forward is negative) -> ddot wider
}
#: device button number -> Teleop key action: (action, argument) as in eval.play.KEYS.
BUTTONS: dict[int, tuple[str, object]] = {
    0: ("stop", None),              # A / cross: zero command
    1: ("push", (0.0, -1.0)),       # B / circle: push to the right (-B_y)
    2: ("push", (0.0, 1.0)),        # X / square: push to the left (+B_y)
    3: ("push", (1.0, 0.0)),        # Y / triangle: push forward (+B_x)
    7: ("reset", None),             # Start / options: new episode
}
HELP = ("gamepad: left stick xdot/ydot, right stick phidot (left/right) and ddot (forward/back) | A stop | "
        "B/X push right/left | Y push forward | Start reset")


class CommandSink(Protocol):
    """What the reader drives (:class:`eval.play.Teleop`)."""

    def set_axis(self, index: int, fraction: float) -> None: ...

    def act(self, action: str, arg: object) -> None: ...


@dataclass(frozen=True)
class JsEvent:
    time_ms: int
    value: int
    type: int
    number: int

    @property
    def is_axis(self) -> bool:
        return bool(self.type & JS_EVENT_AXIS)

    @property
    def is_button(self) -> bool:
        return bool(self.type & JS_EVENT_BUTTON)

    @property
    def is_initial(self) -> bool:
        return bool(self.type & JS_EVENT_INIT)


def parse(raw: bytes) -> Iterator[JsEvent]:
    """The events in ``raw`` (whole 8-byte records; a trailing partial record is an error)."""
    if len(raw) % EVENT.size:
        raise ValueError(f"joystick read of {len(raw)} bytes is not a whole number of {EVENT.size}-byte events")
    for t, v, ty, n in EVENT.iter_unpack(raw):
        yield JsEvent(t, v, ty, n)


def axis_fraction(value: int, deadzone: float = DEADZONE) -> float:
    """A raw axis value as a fraction in [-1, 1], 0 within ``deadzone``, rescaled so the output is continuous."""
    x = max(-1.0, min(1.0, value / AXIS_FULL))
    if abs(x) <= deadzone:
        return 0.0
    return (abs(x) - deadzone) / (1.0 - deadzone) * (1.0 if x > 0 else -1.0)


class PadMapper:
    """Events -> ``sink``: a mapped axis sets its command when its reading (after the dead zone) changes, so a pad
    resting in the hand (jitter inside the dead zone) leaves what the keyboard set alone; a mapped button's press
    (not its release, not the initial state sent at open) acts. Unmapped axes and buttons are ignored."""

    def __init__(self, sink: CommandSink, axes: dict[int, tuple[int, float]] | None = None,
                 buttons: dict[int, tuple[str, object]] | None = None) -> None:
        self.sink = sink
        self.axes = AXES if axes is None else axes
        self.buttons = BUTTONS if buttons is None else buttons
        self._last: dict[int, float] = {}

    def apply(self, event: JsEvent) -> None:
        if event.is_axis and event.number in self.axes:
            index, sign = self.axes[event.number]
            f = sign * axis_fraction(event.value)
            if self._last.get(event.number) != f:
                self._last[event.number] = f
                self.sink.set_axis(index, f)
        elif event.is_button and event.value and not event.is_initial and event.number in self.buttons:
            self.sink.act(*self.buttons[event.number])


def find_device() -> str | None:
    """The first ``/dev/input/js*`` that can be opened for reading, or None."""
    for path in sorted(glob.glob("/dev/input/js*")):
        if os.access(path, os.R_OK):
            return path
    return None


class GamepadReader:
    """Reads a joystick device (or any file descriptor yielding ``js_event`` records) in a daemon thread into a
    :class:`CommandSink`; :meth:`close` stops it. A device that goes away (unplugged) ends the thread, with its
    reason in :attr:`error`; the keyboard keeps working."""

    def __init__(self, sink: CommandSink, path: str | None = None, fd: int | None = None) -> None:
        if (path is None) == (fd is None):
            raise ValueError("GamepadReader: give exactly one of path and fd")
        self.mapper = PadMapper(sink)
        self.path = path or f"fd {fd}"
        self._fd = os.open(path, os.O_RDONLY) if path is not None else int(fd)  # type: ignore[arg-type]
        self._stop = threading.Event()
        self.error: str | None = None
        self.events = 0
        self._thread = threading.Thread(target=self._run, name="gamepad", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buf = b""
        try:
            while not self._stop.is_set():
                chunk = os.read(self._fd, EVENT.size * 16)
                if not chunk:
                    self.error = f"{self.path}: closed"
                    return
                buf += chunk
                whole = len(buf) - len(buf) % EVENT.size
                for ev in parse(buf[:whole]):
                    self.mapper.apply(ev)
                    self.events += 1
                buf = buf[whole:]
        except OSError as exc:
            self.error = f"{self.path}: {exc.strerror or exc}"

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def close(self) -> None:
        """Stop reading (the thread ends at its next event or when the device closes) and close the descriptor."""
        self._stop.set()
        try:
            os.close(self._fd)
        except OSError:
            pass
