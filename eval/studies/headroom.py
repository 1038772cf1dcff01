"""How much tracking and push headroom is there on top of the tuned PID? Hand-made probes, no learning.

The learned-policy issue asks for <= 0.7x the PID's tracking RMSE. Before spending training budget, this script
measures what simple, explicit changes of the PID's loops buy on the nominal robot (virtual contacts):

1. ``gains``: the balance loop's pitch PD (kp, kd) and speed gain (kp_v) scaled by 1 / 1.5 / 2.5 each (27 PIDs);
2. ``feedback``: a pitch-reference correction ``clip(k1 e_v + k2 pitch + k3 pitch_rate, +-0.15 rad)`` from the
   speed error and the tilt (what a stateless network on the ``loops`` channel can express), by a (1+1) random
   search of ``--iters`` steps;
3. ``pulse``: an open-loop pitch-reference pulse of A rad for T s after every xdot command step (feedforward);
4. ``push``: the largest +y / -y impulse survived with a spacing-rate reaction ``ddot += clip(-K ddot_meas, lim)``.

Tracking figure: ``sqrt(rmse_xdot^2 + rmse_ydot^2)`` averaged over ``a_square`` and ``e_d_change_x`` (the speed
steps are where 99 % of the PID's squared error is, ``python -m eval.limits``).
Usage: ``python -m eval.studies.headroom [--iters 60] [--only push]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import time

import numpy as np

from eval.push import PushSpec, trial
from eval.runner import make_env, run_episode
from odd_gym import layout
from odd_gym.tasks import metrics
from odd_gym.tasks import scenarios as sc
from odd_gym.tasks.scenarios import Scenario
from policies.pid import CascadePid, load_gains

SCENARIOS = ("a_square", "e_d_change_x")


def _tracking(env, make_policy, scenarios) -> float:
    p = env.params
    errs = []
    for s in scenarios:
        log = run_episode(env, make_policy(), s, 0)
        if bool(log["fell"]):
            return float("inf")
        m = metrics.evaluate(log, s, env.dt, p.phase_resistance, p.back_emf_constant)
        errs.append(float(np.hypot(m["rmse_xdot"], m["rmse_ydot"])))
    return float(np.mean(errs))


class _Corrected:
    """The tuned PID with a hand-made ``correction`` (no washout) from ``fn(obs, state) -> [rad, m/s, m/s]``."""

    def __init__(self, params, dt, fn) -> None:
        self.pid = CascadePid(params, dt, correction_washout_s=np.inf)
        self.fn, self.dt = fn, dt

    def reset(self) -> None:
        self.pid.reset()
        self.state = {"k": 0, "last_cmd": None, "since": np.inf, "sign": 0.0}

    def act(self, obs):
        st = self.state
        cmd = float(obs[0])
        if st["last_cmd"] is not None and cmd != st["last_cmd"]:
            st["since"], st["sign"] = 0.0, (cmd - st["last_cmd"]) / 0.4
        st["last_cmd"] = cmd
        c = self.fn(obs, st)
        st["since"] += self.dt
        return self.pid.act(obs, correction=c)


def probe_gains(env, scenarios) -> list[tuple[float, float, float, float]]:
    g0 = load_gains()
    out = []
    for a, b, c in itertools.product((1.0, 1.5, 2.5), repeat=3):
        gb = dataclasses.replace(g0.balance, kp=g0.balance.kp * a, kd=g0.balance.kd * b, kp_v=g0.balance.kp_v * c)
        g = dataclasses.replace(g0, balance=gb)
        out.append((_tracking(env, lambda g=g: CascadePid(env.params, env.dt, g), scenarios), a, b, c))
    return sorted(out)


def probe_feedback(env, scenarios, iters: int, seed: int = 0) -> tuple[float, np.ndarray]:
    r = env.params.wheel_radius

    def make(k):
        def fn(obs, _st):
            o = layout.split_observation(obs)
            v = r * (float(np.mean(o["wheel_speed"])) + float(o["gyro"][1]))
            c0 = k[0] * (float(o["command"][0]) - v) + k[1] * float(o["tilt"][0]) + k[2] * float(o["gyro"][1])
            return [float(np.clip(c0, -0.15, 0.15)), 0.0, 0.0]
        return lambda: _Corrected(env.params, env.dt, fn)

    rng = np.random.default_rng(seed)
    best_k = np.zeros(3)
    best = _tracking(env, make(best_k), scenarios)
    for _ in range(iters):
        k = best_k + rng.normal(0.0, [0.3, 0.5, 0.05])
        c = _tracking(env, make(k), scenarios)
        if c < best:
            best, best_k = c, k
    return best, best_k


def probe_pulse(env, scenarios) -> list[tuple[float, float, float]]:
    def make(amp, dur):
        def fn(_obs, st):
            return [st["sign"] * amp if st["since"] < dur else 0.0, 0.0, 0.0]
        return lambda: _Corrected(env.params, env.dt, fn)

    return sorted((_tracking(env, make(a, t), scenarios), a, t) for a in (0.05, 0.1, 0.2) for t in (0.1, 0.2, 0.35))


def probe_push(env, impulses=(11.0, 11.5, 12.5, 14.0, 16.0, 18.0)) -> list[tuple[float, ...]]:
    """(K, lim, largest +y survived, largest -y survived, mean |current| A standing 3 s without a push) of the
    listed impulses, rising until the first fall. The last figure shows what the reflex costs at rest: it feeds
    back the noisy draw-wire rate."""
    still = Scenario(name="stand", title="stand 3 s", paper="", d0=env.params.d_init,
                     segments=((3.0, (0.0, 0.0, 0.0, 0.0)),))
    out = []
    for k, lim in ((0.0, 0.0), (2.0, 0.3), (10.0, 0.6), (20.0, 1.0)):
        def fn(obs, _st, k=k, lim=lim):
            d_rate = float(layout.split_observation(obs)["spacing_rate"][0])
            return [0.0, 0.0, float(np.clip(-k * d_rate, -lim, lim))]

        pol = _Corrected(env.params, env.dt, fn)
        row = [k, lim]
        log = run_episode(env, pol, still, 0)
        amps = [float(np.mean(np.abs(c))) for c in log["current"][1:]]
        for sign in (1.0, -1.0):
            best = 0.0
            for j in impulses:
                if not trial(env, pol, np.array([0.0, sign * j]), PushSpec(policy="probe", direction="+y")):
                    break
                best = j
            row.append(best)
        out.append((*row, float(np.mean(amps))))
    return out


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "osmesa")

    ap = argparse.ArgumentParser(prog="python -m eval.studies.headroom", description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=60, help="random-search steps of the feedback probe")
    ap.add_argument("--only", choices=("all", "push"), default="all", help="run every probe, or the push probe")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    env = make_env()
    scen = sc.get(list(SCENARIOS))
    if args.only == "all":
        _tracking_probes(env, scen, args.iters)
    print("push along y with a spacing-rate reaction (K, lim m/s -> largest +y / -y survived N s; mean |I| standing):")
    for k_, lim, up, down, amps in probe_push(env):
        print(f"  K {k_:4.1f} lim {lim:.1f} -> {up:.1f} / {down:.1f} N s; {amps:.2f} A")
    env.close()
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def _tracking_probes(env, scen, iters: int) -> None:
    base = _tracking(env, lambda: CascadePid(env.params, env.dt), scen)
    print(f"tuned PID: tracking {base:.4f} m/s over {', '.join(SCENARIOS)} (nominal robot, virtual contacts)")
    g = probe_gains(env, scen)
    print("gains (kp x, kd x, kp_v x -> tracking / PID), best 4 of 27:")
    for c, a, b, k in g[:4]:
        print(f"  {a:.1f} {b:.1f} {k:.1f} -> {c:.4f} ({c / base:.3f})")
    best, k = probe_feedback(env, scen, iters)
    print(f"feedback pitch-reference correction, {iters} search steps: {best:.4f} ({best / base:.3f}), "
          f"k = {np.round(k, 3).tolist()}")
    p = probe_pulse(env, scen)
    print("pulse (A rad, T s -> tracking / PID), best 3 of 9:")
    for c, a, t in p[:3]:
        print(f"  {a:.2f} {t:.2f} -> {c:.4f} ({c / base:.3f})")


if __name__ == "__main__":
    raise SystemExit(main())
