"""Load the ODD model into MJX and MuJoCo Warp and compare their trajectories with CPU MuJoCo (issue 8, item 5).

Neither backend is a project dependency: run this with a Python that has ``mujoco`` plus ``mujoco-mjx`` and ``jax``
and/or ``mujoco-warp`` and ``warp-lang`` (a scratch venv; docs/model.md, "GPU backends", says which versions).
Without a GPU both run on the CPU (JAX's CPU backend; Warp's LLVM CPU backend): the figures then say what loads
and whether it computes the same motion, not how fast a GPU would be. On a GPU machine the same command uses the
GPU (JAX's and Warp's default device).

    # the models built from the project's parameters (odd_gym imports where mujoco, numpy and pyyaml are installed)
    /work/venv-gpu/bin/python tools/check_gpu_backends.py
    # or exported first (XML keeps 6 significant digits: a model within ~1e-6 relative of the project's)
    .venv/bin/python tools/check_gpu_backends.py --export /tmp/odd_xml
    /work/venv-gpu/bin/python tools/check_gpu_backends.py /tmp/odd_xml/odd_virtual.xml /tmp/odd_xml/odd_rollers.xml

For each model it prints the features the model uses, then per backend whether it loads (the exact refusal if
not) and, per scenario, the largest difference from CPU MuJoCo over the run (zero controls, free robot):

* ``stand``: released upright (pitch 0) for 0.2 s;
* ``fall``: released at 0.2 rad pitch for 0.2 s;
* ``floor``: released at 0.2 rad pitch until CPU MuJoCo's touch sensors see the body on the floor, + 0.05 s;
* ``spawn``: as ``stand`` but from the model's spawn pose itself (the others start :data:`SPAWN_SINK` lower).

Columns: root position (m), attitude (rad, angle between the platform quaternions), slide joints (groups and
suspension, m), wheel angles (rad), gyro (rad/s) and accelerometer (m/s^2) readings, the platform tilt from
vertical at the end (deg, CPU / backend), the time of the first body-floor contact by the touch sensors (s, CPU /
backend), and the time per ``step`` (ms, one robot; CPU MuJoCo's ``mj_step`` in the same run).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

REPO = Path(__file__).resolve().parents[1]

try:
    import jax
    import jax.numpy as jnp
    from mujoco import mjx
except ImportError:  # MJX is optional: the check reports it as not installed
    jax = jnp = mjx = None
try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError:  # MuJoCo Warp is optional: the check reports it as not installed
    mjw = wp = None

CONTACT_MODELS = ("virtual", "rollers")
#: Body-floor contact sensors the plant reads (:attr:`odd_gym.model.ModelIndex.touch_adr`): those of the geoms
#: other than wheels and rollers.
TOUCH_PREFIX = "touch_"
WHEEL_GEOM_PREFIXES = ("wheel", "roller")
#: Warp's per-world buffers: enough for a robot lying on the floor (rollers: 48 roller frictionloss rows + 5
#: equalities + limits + up to 10 contacts x 4 pyramid rows).
WARP_NCONMAX = 64
WARP_NJMAX = 256


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A release of the robot with zero controls: initial pitch (rad) and duration (s; None: until the CPU touch
    sensors fire, + ``FLOOR_EXTRA`` s, at most ``FLOOR_MAX`` s)."""

    name: str
    pitch: float
    seconds: float | None
    sink: float = 0.0  # m below the model's spawn pose (:data:`SPAWN_SINK`)


#: m: the model's spawn pose puts the wheels' contacts at distance 0 from the floor; CPU MuJoCo (float64) counts them
#: as touching, float32 collision (MJX, Warp) finds them a few nm above and lets the robot fall freely for one step
#: (a 10 mm/s bounce that would swamp the comparison). The checks start the robot this much lower (about the
#: static penetration of the virtual contacts) so that every backend starts in contact.
SPAWN_SINK = 1e-4
FLOOR_EXTRA = 0.05
FLOOR_MAX = 2.0
SCENARIOS = (Scenario("stand", 0.0, 0.2, SPAWN_SINK), Scenario("fall", 0.2, 0.2, SPAWN_SINK),
             Scenario("floor", 0.2, None, SPAWN_SINK), Scenario("spawn", 0.0, 0.2))


# ------------------------------------------------------------------------------------------------
# The model
# ------------------------------------------------------------------------------------------------
def build_models() -> dict[str, mujoco.MjModel]:
    """Both contact models from the project's default parameters (needs odd_gym importable)."""
    sys.path.insert(0, str(REPO))
    from odd_gym.model import build_model  # noqa: PLC0415 (the repo is put on sys.path just above)
    from odd_gym.params import RobotParams  # noqa: PLC0415 (the repo is put on sys.path just above)

    return {c: build_model(RobotParams.default(), contact=c) for c in CONTACT_MODELS}


def export(directory: Path) -> None:
    """Write ``odd_<contact>.xml`` for both contact models into ``directory``."""
    sys.path.insert(0, str(REPO))
    from odd_gym.model import build_spec  # noqa: PLC0415 (the repo is put on sys.path just above)
    from odd_gym.params import RobotParams  # noqa: PLC0415 (the repo is put on sys.path just above)

    directory.mkdir(parents=True, exist_ok=True)
    for c in CONTACT_MODELS:
        path = directory / f"odd_{c}.xml"
        path.write_text(build_spec(RobotParams.default(), contact=c).to_xml())
        print(f"wrote {path}")


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the compared quantities live in qpos / sensordata."""

    root_q: int
    slides_q: np.ndarray
    wheels_q: np.ndarray
    gyro: slice
    accel: slice
    touch: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel) -> Layout:
        slides, wheels = [], []
        root = -1
        for j in range(m.njnt):
            name = m.joint(j).name
            adr = int(m.jnt_qposadr[j])
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                root = adr
            elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                slides.append(adr)
            elif name.startswith("wheel"):
                wheels.append(adr)

        def sensor(name: str) -> slice:
            s = m.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))

        touch = []
        for i in range(m.nsensor):
            s = m.sensor(i)
            if s.name.startswith(TOUCH_PREFIX) and not s.name[len(TOUCH_PREFIX):].startswith(WHEEL_GEOM_PREFIXES):
                touch.append(int(s.adr[0]))
        return cls(root, np.array(slides), np.array(wheels), sensor("imu_gyro"), sensor("imu_accel"),
                   np.array(touch))


def features(m: mujoco.MjModel) -> list[str]:
    """The model features a backend must support, one line each."""
    def enum_names(values, enum) -> str:
        kinds: dict[str, int] = {}
        for v in values:
            k = enum(int(v)).name.split("_", 1)[1].lower()
            kinds[k] = kinds.get(k, 0) + 1
        return ", ".join(f"{k} x{n}" for k, n in kinds.items())

    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    filt = []
    for g in range(m.ngeom):
        if g != floor and ((m.geom_contype[g] & m.geom_conaffinity[floor]) or
                           (m.geom_conaffinity[g] & m.geom_contype[floor])):
            filt.append(m.geom_type[g])
    pair_types = [m.geom_type[m.pair_geom2[p]] for p in range(m.npair)]
    opt = m.opt
    lines = [
        f"joints: {enum_names(m.jnt_type, mujoco.mjtJoint)}; frictionloss on {int((m.dof_frictionloss > 0).sum())} "
        f"dofs, damping on {int((m.dof_damping > 0).sum())}, springs on {int((m.jnt_stiffness > 0).sum())}, "
        f"limits on {int(m.jnt_limited.sum())}",
        f"floor contacts by contype/conaffinity: plane-{{{enum_names(filt, mujoco.mjtGeom)}}}",
        f"explicit contact pairs: {m.npair} (plane-{{{enum_names(pair_types, mujoco.mjtGeom)}}}, condim "
        f"{sorted(set(m.pair_dim.tolist()))}, anisotropic friction)" if m.npair else "explicit contact pairs: none",
        f"equalities: {enum_names(m.eq_type, mujoco.mjtEq)}",
        f"sensors: {enum_names(m.sensor_type, mujoco.mjtSensor)}",
        f"actuators: {enum_names(m.actuator_gaintype, mujoco.mjtGain)} gain, "
        f"{enum_names(m.actuator_biastype, mujoco.mjtBias)} bias, ctrlrange on {int(m.actuator_ctrllimited.sum())}",
        f"meshes: {m.nmesh} (visual only)" if m.nmesh else "meshes: none",
        f"options: {mujoco.mjtIntegrator(opt.integrator).name}, {mujoco.mjtSolver(opt.solver).name}, "
        f"{mujoco.mjtCone(opt.cone).name}, impratio {opt.impratio:.3g}, iterations {opt.iterations}, "
        f"ls_iterations {opt.ls_iterations}, tolerance {opt.tolerance:g}, timestep {opt.timestep * 1e3:g} ms, "
        f"disableflags {opt.disableflags:#x}",
        f"sizes: nq {m.nq}, nv {m.nv}, ngeom {m.ngeom}, nsensordata {m.nsensordata}",
    ]
    return lines


def initial_state(m: mujoco.MjModel, pitch: float, sink: float) -> mujoco.MjData:
    """Model defaults with the platform pitched by ``pitch`` rad about world y (as ``ModelIndex.write_pose``) and
    lowered by ``sink`` m."""
    d = mujoco.MjData(m)
    lay = Layout.of(m)
    d.qpos[lay.root_q + 2] -= sink
    d.qpos[lay.root_q + 3:lay.root_q + 7] = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    mujoco.mj_forward(m, d)
    return d


# ------------------------------------------------------------------------------------------------
# Backends
# ------------------------------------------------------------------------------------------------
class Backend:
    """One simulation of the model on a backend: ``load`` once, then ``start``/``step``/``read`` per scenario."""

    name = "?"

    def load(self, m: mujoco.MjModel) -> None:
        raise NotImplementedError

    def start(self, m: mujoco.MjModel, d: mujoco.MjData, nworld: int = 1) -> None:
        """Put ``nworld`` copies of the state ``d`` on the backend (``read`` returns the first)."""
        raise NotImplementedError

    def step(self) -> None:
        raise NotImplementedError

    def sync(self) -> None:
        """Wait for queued work (device backends run asynchronously)."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, sensordata) of the current state, float64 copies on the host."""
        raise NotImplementedError

    def overflow(self) -> str:
        """Non-empty if a fixed-size buffer overflowed (contacts dropped)."""
        return ""


class CpuBackend(Backend):
    name = "mujoco"

    def load(self, m: mujoco.MjModel) -> None:
        self.m = m

    def start(self, m: mujoco.MjModel, d: mujoco.MjData, nworld: int = 1) -> None:
        if nworld != 1:
            raise ValueError("the CPU reference runs one robot")
        self.d = d

    def step(self) -> None:
        mujoco.mj_step(self.m, self.d)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.d.qpos.copy(), self.d.sensordata.copy()


class MjxBackend(Backend):
    """MJX; ``impl="jax"`` (its own JAX physics) or ``"warp"`` (the JAX API over MuJoCo Warp's kernels)."""

    def __init__(self, impl: str = "jax") -> None:
        self.impl = impl
        self.name = ("mjx-f64" if jax.config.jax_enable_x64 else "mjx-f32") if impl == "jax" else f"mjx-{impl}"
        self._steps = {1: jax.jit(mjx.step)}
        self._step = self._steps[1]
        self._nworld = 1

    def load(self, m: mujoco.MjModel) -> None:
        self.mx = mjx.put_model(m, impl=self.impl)

    def start(self, m: mujoco.MjModel, d: mujoco.MjData, nworld: int = 1) -> None:
        dx = mjx.put_data(m, d, impl=self.impl)
        if nworld > 1 and self.impl != "jax":
            raise NotImplementedError("this tool batches MJX data by broadcasting, which only fits impl='jax'")
        if nworld > 1:
            dx = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (nworld, *x.shape)).copy(), dx)
            if nworld not in self._steps:
                self._steps[nworld] = jax.jit(jax.vmap(mjx.step, in_axes=(None, 0)))
        self._step = self._steps[nworld]
        self._nworld = nworld
        self.dx = dx

    def step(self) -> None:
        self.dx = self._step(self.mx, self.dx)

    def sync(self) -> None:
        jax.block_until_ready(self.dx)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        q, s = np.asarray(self.dx.qpos, dtype=np.float64), np.asarray(self.dx.sensordata, dtype=np.float64)
        return (q[0], s[0]) if self._nworld > 1 else (q, s)


class WarpBackend(Backend):
    name = "warp"

    def load(self, m: mujoco.MjModel) -> None:
        self.mw = mjw.put_model(m)

    def start(self, m: mujoco.MjModel, d: mujoco.MjData, nworld: int = 1) -> None:
        self.dw = mjw.put_data(m, d, nworld=nworld, nconmax=WARP_NCONMAX, njmax=WARP_NJMAX)

    def step(self) -> None:
        mjw.step(self.mw, self.dw)

    def sync(self) -> None:
        wp.synchronize()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.dw.qpos.numpy()[0].astype(np.float64), self.dw.sensordata.numpy()[0].astype(np.float64)

    def overflow(self) -> str:
        nacon = int(self.dw.nacon.numpy()[0])
        nefc = int(self.dw.nefc.numpy().max())
        msgs = []
        if nacon > WARP_NCONMAX * self.dw.nworld:
            msgs.append(f"ncon {nacon} > {WARP_NCONMAX * self.dw.nworld}")
        if nefc > WARP_NJMAX:
            msgs.append(f"nefc {nefc} > {WARP_NJMAX}")
        return ", ".join(msgs)


def available_backends(names: list[str]) -> list[tuple[str, Callable[[], Backend] | None, str]]:
    """(name, factory or None, why not) for each requested backend."""
    out = []
    for n in names:
        if n == "mjx":
            ok = mjx is not None
            label = "mjx-f64" if ok and jax.config.jax_enable_x64 else "mjx-f32"
            out.append((label, MjxBackend if ok else None, "" if ok else "mujoco-mjx / jax not installed"))
        elif n == "mjx-warp":
            ok = mjx is not None and mjw is not None
            out.append((n, (lambda: MjxBackend("warp")) if ok else None,
                        "" if ok else "mujoco-mjx / jax / mujoco-warp not installed"))
        elif n == "warp":
            ok = mjw is not None
            out.append(("warp", WarpBackend if ok else None, "" if ok else "mujoco-warp / warp-lang not installed"))
        else:
            raise SystemExit(f"unknown backend {n!r}: choose from mjx, warp, mjx-warp")
    return out


def device_line(backends: list[tuple[str, Callable[[], Backend] | None, str]]) -> str:
    """Versions and devices of the backends that will run."""
    names = {n for n, f, _ in backends if f is not None}
    parts = [f"mujoco {mujoco.__version__}"]
    if names & {"mjx-f32", "mjx-f64", "mjx-warp"}:
        parts.append(f"mujoco-mjx {importlib.metadata.version('mujoco-mjx')} + jax {jax.__version__} "
                     f"on {jax.devices()[0]}{' (x64)' if jax.config.jax_enable_x64 else ' (float32)'}")
    if names & {"warp", "mjx-warp"}:
        wp.config.quiet = True
        wp.init()
        parts.append(f"mujoco-warp {mjw.__version__} + warp {wp.__version__} on {wp.get_device()} (float32)")
    return "; ".join(parts)


# ------------------------------------------------------------------------------------------------
# Runs
# ------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Run:
    qpos: np.ndarray  # (n + 1, nq)
    sensordata: np.ndarray  # (n + 1, nsensordata)
    seconds_first: float  # wall time of the first step (includes a JIT compile)


def run(backend: Backend, m: mujoco.MjModel, sc: Scenario, nstep: int) -> Run:
    """``nstep`` steps from the release of scenario ``sc``, reading the state after each."""
    backend.start(m, initial_state(m, sc.pitch, sc.sink))
    q0, s0 = backend.read()
    qs, ss = [q0], [s0]
    t0 = time.perf_counter()
    for i in range(nstep):
        backend.step()
        if i == 0:
            backend.sync()
            first = time.perf_counter() - t0
        q, s = backend.read()
        qs.append(q)
        ss.append(s)
    return Run(np.array(qs), np.array(ss), first)


def time_per_step(backend: Backend, m: mujoco.MjModel, nstep: int, rounds: int = 3, nworld: int = 1) -> float:
    """Best of ``rounds`` of the mean wall time (s) of a ``step`` of ``nworld`` robots over ``nstep`` steps of the
    upright release (after two warm-up steps, which compile; no reads in between)."""
    best = math.inf
    for _ in range(rounds):
        backend.start(m, initial_state(m, 0.0, SPAWN_SINK), nworld)
        backend.step()
        backend.step()
        backend.sync()
        t0 = time.perf_counter()
        for _ in range(nstep):
            backend.step()
        backend.sync()
        best = min(best, (time.perf_counter() - t0) / nstep)
    return best


def first_touch(r: Run, lay: Layout, dt: float) -> float | None:
    hit = np.nonzero((r.sensordata[:, lay.touch] > 0).any(axis=1))[0]
    return float(hit[0] * dt) if len(hit) else None


def tilt_deg(qpos: np.ndarray, lay: Layout) -> float:
    """Angle (deg) of the platform z axis from the world z axis."""
    _, x, y, _ = qpos[lay.root_q + 3:lay.root_q + 7] / np.linalg.norm(qpos[lay.root_q + 3:lay.root_q + 7])
    return math.degrees(math.acos(float(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))))


def attitude_difference(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions (rows [w, x, y, z]), from the vector part of conj(qa) qb
    (accurate for small angles, where an arccos of the dot product loses half the digits)."""
    wa, va = qa[:, :1], qa[:, 1:]
    wb, vb = qb[:, :1], qb[:, 1:]
    w = (wa * wb + (va * vb).sum(axis=1, keepdims=True))[:, 0]
    v = wa * vb - wb * va - np.cross(va, vb)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


def compare(ref: Run, got: Run, lay: Layout, dt: float) -> dict[str, str]:
    """The largest differences of ``got`` from ``ref`` over the run (see the module docstring)."""
    rq, gq = ref.qpos, got.qpos
    r0 = lay.root_q
    qa = rq[:, r0 + 3:r0 + 7] / np.linalg.norm(rq[:, r0 + 3:r0 + 7], axis=1, keepdims=True)
    qb = gq[:, r0 + 3:r0 + 7] / np.linalg.norm(gq[:, r0 + 3:r0 + 7], axis=1, keepdims=True)
    att = attitude_difference(qa, qb)

    def mx(a: np.ndarray) -> str:
        return f"{float(np.max(np.abs(a))):.1e}" if np.all(np.isfinite(a)) else "nan"

    def touch(r: Run) -> str:
        t = first_touch(r, lay, dt)
        return "-" if t is None else f"{t:.4f}"

    return {
        "root m": mx(gq[:, r0:r0 + 3] - rq[:, r0:r0 + 3]),
        "att rad": mx(att),
        "slides m": mx(gq[:, lay.slides_q] - rq[:, lay.slides_q]),
        "wheels rad": mx(gq[:, lay.wheels_q] - rq[:, lay.wheels_q]),
        "gyro": mx(got.sensordata[:, lay.gyro] - ref.sensordata[:, lay.gyro]),
        "accel": mx(got.sensordata[:, lay.accel] - ref.sensordata[:, lay.accel]),
        "tilt deg": f"{tilt_deg(rq[-1], lay):.2f}/{tilt_deg(gq[-1], lay):.2f}",
        "touch s": f"{touch(ref)}/{touch(got)}",
    }


def check_model(label: str, m: mujoco.MjModel, backends: list[tuple[str, Callable[[], Backend] | None, str]],
                timing_steps: int, nworld: int) -> list[dict[str, str]]:
    """All scenarios of one model on every backend; rows of the result table."""
    dt = float(m.opt.timestep)
    lay = Layout.of(m)
    cpu = CpuBackend()
    cpu.load(m)
    refs: dict[str, Run] = {}
    for sc in SCENARIOS:
        if sc.seconds is not None:
            refs[sc.name] = run(cpu, m, sc, int(round(sc.seconds / dt)))
        else:
            probe = run(cpu, m, sc, int(round(FLOOR_MAX / dt)))
            t = first_touch(probe, lay, dt)
            n = int(round(((t if t is not None else FLOOR_MAX - FLOOR_EXTRA) + FLOOR_EXTRA) / dt))
            refs[sc.name] = Run(probe.qpos[:n + 1], probe.sensordata[:n + 1], probe.seconds_first)
    cpu_ms = time_per_step(cpu, m, max(timing_steps, 200)) * 1e3

    rows = []
    for name, factory, why in backends:
        base = {"model": label, "backend": name}
        if factory is None:
            rows.append({**base, "result": why})
            continue
        be = factory()
        try:
            be.load(m)
        except Exception as e:  # the refusal is the finding: report it verbatim
            rows.append({**base, "result": f"put_model refused: {type(e).__name__}: {e}"})
            continue
        for sc in SCENARIOS:
            ref = refs[sc.name]
            try:
                got = run(be, m, sc, len(ref.qpos) - 1)
            except Exception as e:  # as above
                rows.append({**base, "scenario": sc.name, "result": f"step failed: {type(e).__name__}: {e}"})
                break
            row = {**base, "scenario": sc.name, "steps": str(len(ref.qpos) - 1), **compare(ref, got, lay, dt)}
            if sc is SCENARIOS[0]:
                row["1st step s"] = f"{got.seconds_first:.1f}"
                row["ms/step"] = f"{time_per_step(be, m, timing_steps) * 1e3:.2f}"
                row["cpu ms/step"] = f"{cpu_ms:.3f}"
                if nworld > 1:
                    try:
                        row[f"ms/step x{nworld}"] = f"{time_per_step(be, m, timing_steps, nworld=nworld) * 1e3:.2f}"
                    except NotImplementedError as e:
                        row[f"ms/step x{nworld}"] = "n/a"
                        row["result"] = f"not batched: {e}"
            if over := be.overflow():
                row["result"] = f"overflow: {over}"
            rows.append(row)
    return rows


COLUMNS = ("model", "backend", "scenario", "steps", "root m", "att rad", "slides m", "wheels rad", "gyro", "accel",
           "tilt deg", "touch s", "1st step s", "ms/step", "cpu ms/step", "result")


def print_table(rows: list[dict[str, str]]) -> None:
    """A Markdown table of ``rows`` (columns ``COLUMNS``, then any others; missing cells empty)."""
    extra = list(dict.fromkeys(c for r in rows for c in r if c not in COLUMNS))
    cols = [c for c in COLUMNS if c != "result" and any(c in r for r in rows)] + extra
    cols += ["result"] if any("result" in r for r in rows) else []
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    for r in rows:
        print("| " + " | ".join(r.get(c, "") for c in cols) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="*", type=Path, help="model XML files (default: build both from odd_gym)")
    ap.add_argument("--export", type=Path, metavar="DIR", help="write odd_virtual.xml and odd_rollers.xml, then stop")
    ap.add_argument("--backends", default="mjx,warp", help="comma-separated: mjx (MJX's JAX physics), warp (MuJoCo "
                    "Warp), mjx-warp (MJX's API on Warp's kernels); default mjx,warp")
    ap.add_argument("--x64", action="store_true", help="MJX in float64 (jax_enable_x64), to separate precision "
                    "from algorithm; a GPU would run float32")
    ap.add_argument("--timing-steps", type=int, default=100, help="steps per timing round (default 100)")
    ap.add_argument("--nworld", type=int, default=1, help="also time a step of this many robots at once (Warp's "
                    "nworld, MJX's vmap); default 1: no batched timing")
    args = ap.parse_args(argv)
    if args.nworld < 1:
        raise SystemExit(f"--nworld must be >= 1, got {args.nworld}")
    if args.export is not None:
        export(args.export)
        return 0
    if args.x64:
        if jax is None:
            raise SystemExit("--x64 needs jax")
        jax.config.update("jax_enable_x64", True)
    backends = available_backends([b.strip() for b in args.backends.split(",") if b.strip()])
    if args.models:
        models = {}
        for p in args.models:
            if not p.is_file():
                raise SystemExit(f"no such model file: {p}")
            models[p.stem] = mujoco.MjModel.from_xml_path(str(p))
    else:
        models = {f"odd_{c}": mdl for c, mdl in build_models().items()}
    print(device_line(backends))
    rows = []
    for label, m in models.items():
        print(f"\n{label}:")
        for line in features(m):
            print(f"  {line}")
        rows += check_model(label, m, backends, args.timing_steps, args.nworld)
    print()
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
