"""A fault-injecting wrapper around a python-can bus, for the runtime's side of the bus.

``FaultyBus(bus, FaultSpec.parse("drop=0.05,jitter=0.002"), clock)`` behaves like ``bus`` but, on the frames
the runtime *receives*:

============  ================================================================================================
``drop=p``       drop each frame with probability p
``delay=s``      deliver every frame s seconds late
``jitter=s``     add a uniform 0..s delay per frame (large jitter also reorders)
``dup=p``        deliver a frame twice with probability p
``reorder=p``    hold a frame back 1.5 ms with probability p, so later frames overtake it
``corrupt=p``    flip one random payload bit with probability p (what a faulty sender would put on the bus; the
                 CAN CRC would catch a corruption on the wire)
``unknown=p``    after a frame, inject a frame with a foreign id (0x300..0x6FF) with probability p
``badlen=p``     truncate / extend a frame's payload by one byte with probability p
``errframe=p``   after a frame, inject an error frame with probability p
``buserror=p``   make a ``recv`` call raise ``can.CanError`` with probability p
``silence=SRC@T`` from T s on, drop every frame of SRC
``freeze=SRC@T``  from T s on, repeat SRC's last frame (same payload, same counter) instead of new ones
``burst=T:D``    drop every frame between T and T + D s (cable unplugged for a while)
``gap=SRC@T:D``  drop every frame of SRC between T and T + D s (one source silent for a while)
``busoff=T``     from T s on, every ``recv`` and ``send`` raises ``can.CanError`` (the controller went bus-off)
``hot=ESC@T:C``  from T s on, ESC (``esc1``..``esc4``, ``esc``) reports a motor temperature of C deg C
                 (0..255: the feedback frame's temperature byte)
``current=ESC@T:A`` from T s on, ESC reports a torque current of A amperes whatever it is commanded (a dead
                 phase, a broken current sensor: feedback contradicting the commands); signed, within the C620's
                 +-20 A
``txdrop=p``     drop each frame the runtime *sends* with probability p
``txerror=p``    make a ``send`` call raise ``can.CanError`` with probability p
``NAME=V@T``     any of the above from T s on (``delay=0.004@1.5``)
============  ================================================================================================

SRC: ``esc1``..``esc4``, ``esc`` (all four), ``imu`` (the three IMU frames), ``draw_wire``, ``cmd``,
``heartbeat``, ``all``. Times are on the injected clock (the runtime's), counted from the wrapper's creation.
Several faults combine: ``--inject drop=0.05,jitter=0.002``. Deterministic given ``seed``.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field

import can

from deploy import protocol as P
from odd_gym.params import C620_MAX_CURRENT_A

SOURCE_IDS = {
    "esc1": {0x201}, "esc2": {0x202}, "esc3": {0x203}, "esc4": {0x204},
    "esc": {0x201, 0x202, 0x203, 0x204},
    "imu": {P.IMU_RATES_ID, P.IMU_ATTITUDE_ID, P.IMU_ACCEL_ID},
    "draw_wire": {P.DRAW_WIRE_ID}, "cmd": {P.COMMAND_INPUT_ID}, "heartbeat": {P.HEARTBEAT_ID},
}
SOURCE_IDS["all"] = set().union(*SOURCE_IDS.values())

_SCHEDULED = ("silence=SRC@T", "freeze=SRC@T", "burst=T:D", "gap=SRC@T:D", "busoff=T", "hot=ESC@T:C",
              "current=ESC@T:A")


def _finite(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError
    return v


def _time(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise ValueError
    return v


def _ids(src: str) -> frozenset:
    if src not in SOURCE_IDS:
        raise ValueError
    return frozenset(SOURCE_IDS[src])


_PROBS = ("drop", "dup", "reorder", "corrupt", "unknown", "badlen", "errframe", "buserror", "txdrop", "txerror")
_TIMES = ("delay", "jitter")


@dataclass
class FaultSpec:
    """The parsed ``--inject`` string."""

    probs: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)
    silence: list = field(default_factory=list)  # [(ids, t)]
    freeze: list = field(default_factory=list)  # [(ids, t)]
    bursts: list = field(default_factory=list)  # [(t, duration)]
    onsets: dict = field(default_factory=dict)  # probability / time fault -> the time it starts (s)
    gaps: list = field(default_factory=list)  # [(ids, t, duration)]
    busoff: float | None = None
    hot: list = field(default_factory=list)  # [(ids, t, deg C)]
    current: list = field(default_factory=list)  # [(ids, t, A)]
    text: str = ""

    @classmethod
    def parse(cls, text: str | None) -> FaultSpec:
        spec = cls(text=text or "")
        if not text:
            return spec
        for item in text.split(","):
            item = item.strip()
            if not item:
                continue
            if "=" not in item:
                raise ValueError(f"--inject: {item!r} is not NAME=VALUE")
            name, value = item.split("=", 1)
            name = name.strip()
            try:
                if name in _PROBS or name in _TIMES:
                    if "@" in value:  # NAME=VALUE@T: from T s on
                        value, t = value.split("@")
                        spec.onsets[name] = _time(t)
                    v = _finite(value)
                    if v < 0 or (name in _PROBS and v > 1.0):
                        raise ValueError
                    (spec.probs if name in _PROBS else spec.times)[name] = v
                elif name in ("silence", "freeze"):
                    src, t = value.split("@")
                    getattr(spec, name).append((_ids(src), _time(t)))
                elif name == "burst":
                    t, d = value.split(":")
                    spec.bursts.append((_time(t), _time(d)))
                elif name == "gap":
                    src, rest = value.split("@")
                    t, d = rest.split(":")
                    spec.gaps.append((_ids(src), _time(t), _time(d)))
                elif name == "busoff":
                    spec.busoff = _time(value)
                elif name in ("hot", "current"):
                    src, rest = value.split("@")
                    t, level = rest.split(":")
                    ids = _ids(src)
                    if not ids <= SOURCE_IDS["esc"]:
                        raise ValueError
                    val = _finite(level)
                    if name == "hot" and not 0 <= val <= 255:  # the temperature byte: a negative one is no reading
                        raise ValueError
                    if name == "current" and not abs(val) <= C620_MAX_CURRENT_A:
                        raise ValueError
                    getattr(spec, name).append((ids, _time(t), val))
                else:
                    raise KeyError(name)
            except KeyError:
                raise ValueError(f"--inject: unknown fault {name!r}; known: {', '.join(_PROBS + _TIMES)}, "
                                 f"{', '.join(_SCHEDULED)}") from None
            except ValueError:
                raise ValueError(f"--inject: bad value in {item!r} (sources: {', '.join(SOURCE_IDS)}; "
                                 f"times in s, finite, >= 0; probabilities in [0, 1]; hot C in 0..255; "
                                 f"current A within +-{C620_MAX_CURRENT_A:g})") from None
        return spec

    def onset(self) -> float | None:
        """Earliest time at which a scheduled fault (``@T``, silence, freeze, burst, gap, ...) starts, or None."""
        ts = (list(self.onsets.values()) + [t for _, t in self.silence] + [t for _, t in self.freeze]
              + [t for t, _ in self.bursts] + [t for _, t, _ in self.gaps] + [t for _, t, _ in self.hot]
              + [t for _, t, _ in self.current] + ([self.busoff] if self.busoff is not None else []))
        return min(ts) if ts else None


class FaultyBus:
    """Wraps a bus; see the module docstring. Only ``recv``, ``send`` and ``shutdown`` are used by the runtime."""

    def __init__(self, bus, spec: FaultSpec | str, clock, seed: int = 0) -> None:
        self.bus = bus
        self.spec = FaultSpec.parse(spec) if isinstance(spec, str) else spec
        self.clock = clock
        self.t0 = clock.now()
        self.rng = random.Random(seed)
        self._heap: list = []
        self._seq = 0
        self._last: dict[int, can.Message] = {}
        self.stats = dict.fromkeys(("dropped", "delayed", "duplicated", "reordered", "corrupted", "unknown",
                                    "badlen", "errframes", "buserrors", "silenced", "frozen", "txdropped",
                                    "txerrors", "rewritten"), 0)

    def _p(self, name: str) -> bool:
        p = self.spec.probs.get(name, 0.0)
        if p <= 0.0:
            return False
        on = self.spec.onsets.get(name)
        if on is not None and self.clock.now() - self.t0 < on:
            return False
        return self.rng.random() < p

    def _t(self, name: str, rel: float) -> float:
        v = self.spec.times.get(name, 0.0)
        on = self.spec.onsets.get(name)
        return 0.0 if on is not None and rel < on else v

    def _push(self, t: float, msg: can.Message) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (t, self._seq, msg))

    def _ingest(self, msg: can.Message, now: float) -> None:
        s, rng, st = self.spec, self.rng, self.stats
        rel = now - self.t0
        fid = msg.arbitration_id
        for t, d in s.bursts:
            if t <= rel < t + d:
                st["dropped"] += 1
                return
        for ids, t in s.silence:
            if rel >= t and fid in ids:
                st["silenced"] += 1
                return
        for ids, t, d in s.gaps:
            if t <= rel < t + d and fid in ids:
                st["silenced"] += 1
                return
        frozen = False
        for ids, t in s.freeze:
            if fid in ids:
                if rel >= t and fid in self._last:
                    msg = self._last[fid]
                    st["frozen"] += 1
                    frozen = True
                break
        if not frozen and not msg.is_error_frame:
            self._last[fid] = msg
        if self._p("drop"):
            st["dropped"] += 1
            return
        data = bytearray(msg.data)
        if len(data) == 8:
            for ids, t, v in s.hot:
                if rel >= t and fid in ids:
                    data[6] = max(0, min(255, int(v)))
                    st["rewritten"] += 1
            for ids, t, v in s.current:
                if rel >= t and fid in ids:
                    data[4:6] = P.encode_feedback(0, 0, v, 0)[4:6]
                    st["rewritten"] += 1
        if data and self._p("corrupt"):
            bit = rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << (bit % 8)
            st["corrupted"] += 1
        if self._p("badlen"):
            data = data[:-1] if len(data) > 1 and rng.random() < 0.5 else data + b"\x00"
            data = data[:8]
            st["badlen"] += 1
        out = can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=msg.is_extended_id,
                          is_error_frame=msg.is_error_frame, timestamp=msg.timestamp)
        when = now + self._t("delay", rel)
        j = self._t("jitter", rel)
        if j > 0:
            when += rng.uniform(0.0, j)
            st["delayed"] += 1
        if self._p("reorder"):
            when += 1.5e-3
            st["reordered"] += 1
        self._push(when, out)
        if self._p("dup"):
            self._push(when, out)
            st["duplicated"] += 1
        if self._p("unknown"):
            self._push(when, can.Message(arbitration_id=rng.randrange(0x300, 0x700),
                                         data=bytes(rng.randrange(256) for _ in range(8)), is_extended_id=False))
            st["unknown"] += 1
        if self._p("errframe"):
            self._push(when, can.Message(is_error_frame=True, arbitration_id=0, data=b""))
            st["errframes"] += 1

    def _bus_off(self) -> bool:
        b = self.spec.busoff
        return b is not None and self.clock.now() - self.t0 >= b

    def recv(self, timeout: float | None = None):
        if self._bus_off():
            self.stats["buserrors"] += 1
            raise can.CanError("injected bus-off")
        if self._p("buserror"):
            self.stats["buserrors"] += 1
            raise can.CanError("injected bus error")
        now = self.clock.now()
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            self._ingest(msg, now)
        h = self._heap
        if h and h[0][0] <= now + 1e-12:
            return heapq.heappop(h)[2]
        return None

    def send(self, msg, timeout: float | None = None) -> None:
        if self._bus_off():
            self.stats["txerrors"] += 1
            raise can.CanError("injected bus-off")
        if self._p("txerror"):
            self.stats["txerrors"] += 1
            raise can.CanError("injected send error")
        if self._p("txdrop"):
            self.stats["txdropped"] += 1
            return
        self.bus.send(msg, timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()
