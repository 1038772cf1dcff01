"""Tests of odd_gym.kinematics against routes that do not share its formulas.

* a sympy derivation from the world-frame positions of the contact points W_i (rolling constraint of a
  Mecanum roller, differentiated in time), independent of the library's tan-form;
* numpy finite differences of the contact-point positions;
* the paper's eqs. (1)-(8), encoded as printed (they are correct), and its eqs. (9), (10) encoded as
  printed to show which entries are wrong (errata, docs/kinematics.md).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from odd_gym import kinematics as K
from odd_gym.conventions import wheel_lateral_offsets
from odd_gym.errors import InvalidActionError, InvalidParamsError
from odd_gym.params import SINGULAR_TOL, RobotParams

DOC = Path(__file__).resolve().parents[1] / "docs" / "kinematics.md"
DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def params() -> RobotParams:
    return RobotParams.default()


def _random_pattern(rng: np.random.Generator, w: float, d_lo: float = 0.15, d_hi: float = 0.6) -> np.ndarray:
    """Random roller angles (0 < |alpha| < 80 deg) whose sigma_1 stays away from zero over [d_lo, d_hi]."""
    while True:
        a = rng.uniform(10, 80, 4) * rng.choice([-1.0, 1.0], 4) * DEG
        s = K.drive_sigma(np.array([d_lo, d_hi]), w, a)
        if np.sign(s[0]) == np.sign(s[1]) and np.min(np.abs(s)) > 0.05:
            return a


# ---------------------------------------------------------------------------------------------
# geometry of the contact points, written here from the definitions (L = B + d/2 e_y, W1 = L + w/2 e_y ...)
def _contact_offsets_b(d: float, w: float) -> list[tuple[float, float]]:
    """(x, y) in B of W1..W4: L at +d/2, R at -d/2, each group's wheels at +-w/2 about its centre."""
    yl, yr = d / 2, -d / 2
    return [(0.0, yl + w / 2), (0.0, yl - w / 2), (0.0, yr + w / 2), (0.0, yr - w / 2)]


def test_lateral_offsets_match_definition() -> None:
    for d, w in ((0.3, 0.1), (0.2, 0.095), (0.5, 0.02)):
        expect = [p[1] for p in _contact_offsets_b(d, w)]
        assert np.allclose(wheel_lateral_offsets(d, w), expect)
        y = wheel_lateral_offsets(d, w)
        assert y[0] - y[1] == pytest.approx(w) and y[2] - y[3] == pytest.approx(w)  # w: in-group spacing
        assert y[0] - y[3] == pytest.approx(d + w) and y[1] - y[2] == pytest.approx(d - w)  # not w (erratum)


# ---------------------------------------------------------------------------------------------
# independent route 1: sympy, contact points in E differentiated in time
@pytest.fixture(scope="module")
def sympy_drive() -> tuple[sp.Matrix, tuple[sp.Symbol, ...]]:
    """Drive matrix d(theta_dot)/d[xdot_B, ydot_B, phidot_B, ddot] from the rolling constraints in E."""
    t = sp.symbols("t")
    r, w = sp.symbols("r w", positive=True)
    al = sp.symbols("alpha1:5", real=True)
    vx, vy, wz, vd = sp.symbols("vx vy wz vd", real=True)  # body-frame velocity of B, yaw rate, ddot
    x, y, phi, d = (sp.Function(n)(t) for n in ("x", "y", "phi", "d"))
    th = [sp.Function(f"theta{i}")(t) for i in range(1, 5)]
    rot = sp.Matrix([[sp.cos(phi), -sp.sin(phi)], [sp.sin(phi), sp.cos(phi)]])
    b = sp.Matrix([x, y])
    ex, ey = sp.Matrix([1, 0]), sp.Matrix([0, 1])
    lat = [d / 2 + w / 2, d / 2 - w / 2, -d / 2 + w / 2, -d / 2 - w / 2]
    rows = []
    for i in range(4):
        wi = b + rot * (lat[i] * ey)  # contact point W_i in E
        wdot = wi.diff(t)  # velocity of the wheel centre above W_i (hub), in E
        u = rot * sp.Matrix([sp.cos(al[i]), sp.sin(al[i])])  # roller axis in E
        spin = rot * (-r * th[i].diff(t) * ex)  # contact point relative to the hub from the wheel's rolling
        # The roller can turn about u only: the contact point must not slip along u.
        constraint = (u.T * (wdot + spin))[0]
        world_v = rot * sp.Matrix([vx, vy])
        constraint = constraint.subs({x.diff(t): world_v[0], y.diff(t): world_v[1], phi.diff(t): wz, d.diff(t): vd})
        # trigsimp removes the pose (cos^2 + sin^2 = 1) before the solve: 2x faster than simplify() on the result
        thdot = sp.solve(sp.trigsimp(sp.expand(constraint)), th[i].diff(t))[0]
        rows.append([sp.cancel(thdot.diff(v)) for v in (vx, vy, wz, vd)])
    m = sp.Matrix(rows)
    assert not m.has(phi) and not m.has(x) and not m.has(y), "the drive matrix must not depend on the pose"
    return m, (d, r, w, *al)


def test_sympy_contact_points_match_drive_matrix(sympy_drive: tuple[sp.Matrix, tuple]) -> None:
    m, (d_fun, r, w, *al) = sympy_drive
    dd = sp.Symbol("dd")
    f = sp.lambdify((dd, r, w, *al), m.subs(d_fun, dd), "numpy")
    rng = np.random.default_rng(1)
    for _ in range(20):
        d, rr, ww = rng.uniform(0.15, 0.6), rng.uniform(0.03, 0.1), rng.uniform(0.02, 0.12)
        a = rng.uniform(-1.45, 1.45, 4)
        assert np.allclose(np.array(f(d, rr, ww, *a), dtype=float), K.drive_matrix(d, rr, ww, a), rtol=1e-12)


def test_sympy_mecanum_is_omniwheel_of_radius_r_cos_alpha(sympy_drive: tuple[sp.Matrix, tuple]) -> None:
    """r cos(alpha_i) theta_dot_i = u_i . v_hub_i: an omni-wheel of radius r cos(alpha) rolling along u."""
    m, (d_fun, r, w, *al) = sympy_drive
    lat = [d_fun / 2 + w / 2, d_fun / 2 - w / 2, -d_fun / 2 + w / 2, -d_fun / 2 - w / 2]
    s = [1, 1, -1, -1]
    for i in range(4):
        hub = sp.Matrix([[1, 0, -lat[i], 0], [0, 1, 0, sp.Rational(s[i], 2)]])  # hub velocity in B
        u = sp.Matrix([[sp.cos(al[i]), sp.sin(al[i])]])
        assert sp.simplify(r * sp.cos(al[i]) * m[i, :] - u * hub) == sp.zeros(1, 4)


# ---------------------------------------------------------------------------------------------
# independent route 2: finite differences of contact positions
def _contact_world(p0: np.ndarray, phi: float, d: float, w: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    rot = np.array([[c, -s], [s, c]])
    return np.array([p0 + rot @ np.array(o) for o in _contact_offsets_b(d, w)])


def test_finite_differences_of_contact_points() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        r, w, d0 = rng.uniform(0.03, 0.1), rng.uniform(0.02, 0.12), rng.uniform(0.15, 0.6)
        a = rng.uniform(-1.45, 1.45, 4)
        q = rng.normal(size=4)
        p0, phi0 = rng.normal(size=2), rng.uniform(-math.pi, math.pi)
        c, s = math.cos(phi0), math.sin(phi0)
        v_world = np.array([[c, -s], [s, c]]) @ q[:2]
        h = 1e-6

        def pos(tau: float, p0: np.ndarray = p0, phi0: float = phi0, d0: float = d0,
                v_world: np.ndarray = v_world, q: np.ndarray = q, w: float = w) -> np.ndarray:
            return _contact_world(p0 + v_world * tau, phi0 + q[2] * tau, d0 + q[3] * tau, w)

        v_hub = (pos(h) - pos(-h)) / (2 * h)  # (4, 2) in E
        u = np.stack([np.cos(phi0 + a), np.sin(phi0 + a)], axis=-1)  # roller axes in E
        # no slip along u: u . (v_hub - r theta_dot e_x^B) = 0, and u . e_x^B = cos(alpha)
        theta_fd = np.sum(u * v_hub, axis=-1) / (r * np.cos(a))
        assert np.allclose(K.wheel_rates(q, d0, r, w, a), theta_fd, rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# round trips, batches, fast path
@pytest.mark.parametrize("batch", [(), (7,), (3, 5)])
def test_round_trips(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(3 + len(batch))
    for _ in range(10):
        r, w = rng.uniform(0.03, 0.1), rng.uniform(0.02, 0.12)
        a = _random_pattern(rng, w)
        d = rng.uniform(0.15, 0.6, batch) if batch else float(rng.uniform(0.15, 0.6))
        q = rng.normal(size=batch + (4,))
        th = K.wheel_rates(q, d, r, w, a)
        assert th.shape == batch + (4,)
        assert np.allclose(K.body_velocity(th, d, r, w, a), q, atol=1e-10)
        th2 = rng.normal(size=batch + (4,)) * 30
        assert np.allclose(K.wheel_rates(K.body_velocity(th2, d, r, w, a), d, r, w, a), th2, atol=1e-9)
        j = K.drive_matrix(d, r, w, a)
        assert j.shape == batch + (4, 4)
        assert np.allclose(np.einsum("...ij,...j->...i", j, q), th)


def test_batch_alpha_and_scalar_d() -> None:
    rng = np.random.default_rng(4)
    a = np.stack([_random_pattern(rng, 0.1) for _ in range(6)])
    q = rng.normal(size=(6, 4))
    th = K.wheel_rates(q, 0.3, 0.07, 0.1, a)
    assert np.allclose(K.body_velocity(th, 0.3, 0.07, 0.1, a), q)
    for k in range(6):
        assert np.allclose(K.wheel_rates(q[k], 0.3, 0.07, 0.1, a[k]), th[k])


def test_fast_path_matches_batch_path(params: RobotParams) -> None:
    rng = np.random.default_rng(5)
    r, w, a = params.wheel_radius, params.wheel_spacing, params.roller_angles
    q = rng.normal(size=(20, 4))
    d = rng.uniform(params.d_min, params.d_max, 20)
    th = K.wheel_rates(q, d, r, w, a)
    qb = K.body_velocity(th, d, r, w, a)
    for k in range(20):
        one = K.wheel_rates(list(q[k]), d[k], r, w, list(a))
        assert isinstance(one, np.ndarray) and one.shape == (4,)
        assert np.allclose(one, th[k], rtol=1e-14, atol=1e-12)
        assert np.allclose(K.body_velocity(th[k], d[k], r, w, a), qb[k], rtol=1e-13, atol=1e-12)


def test_matches_solve_of_drive_matrix() -> None:
    rng = np.random.default_rng(6)
    for _ in range(20):
        r, w, d = rng.uniform(0.03, 0.1), rng.uniform(0.02, 0.12), rng.uniform(0.15, 0.6)
        a = _random_pattern(rng, w)
        th = rng.normal(size=4)
        assert np.allclose(K.body_velocity(th, d, r, w, a), np.linalg.solve(K.drive_matrix(d, r, w, a), th))


def test_sign_conventions(params: RobotParams) -> None:
    r, w, a, d = params.wheel_radius, params.wheel_spacing, params.roller_angles, 0.3
    assert np.allclose(K.wheel_rates([1, 0, 0, 0], d, r, w, a), np.ones(4) / r)  # forward: all positive
    yaw = K.wheel_rates([0, 0, 1, 0], d, r, w, a)  # CCW: left wheels backward, right forward
    assert np.all(yaw[:2] < 0) and np.all(yaw[2:] > 0)
    assert np.allclose(yaw, -wheel_lateral_offsets(d, w) / r)
    # default pattern (+45, -45, +45, -45 deg): strafing left and spreading the groups
    assert np.allclose(K.wheel_rates([0, 1, 0, 0], d, r, w, a), np.array([1, -1, 1, -1]) / r)
    assert np.allclose(K.wheel_rates([0, 0, 0, 1], d, r, w, a), np.array([1, -1, -1, 1]) / (2 * r))


def test_input_validation() -> None:
    a = (math.pi / 4, -math.pi / 4, math.pi / 4, -math.pi / 4)
    with pytest.raises(InvalidActionError):
        K.wheel_rates([1.0, 2.0, 3.0], 0.3, 0.07, 0.1, a)
    with pytest.raises(InvalidActionError):
        K.body_velocity(np.zeros((3, 5)), 0.3, 0.07, 0.1, a)
    with pytest.raises(InvalidParamsError):
        K.wheel_rates(np.zeros(4), 0.3, 0.0, 0.1, a)
    with pytest.raises(InvalidParamsError):
        K.drive_matrix(0.3, 0.07, 0.1, a[:3])
    with pytest.raises(ValueError):  # InvalidActionError is a ValueError
        K.dd_forward([1.0, 2.0, 3.0], 0.3)


# ---------------------------------------------------------------------------------------------
# DD / OD / ODD (paper eqs. 1-6, as printed) and the group equations (7), (8) (as printed)
def _eq1(d: float) -> np.ndarray:
    return np.array([[0.5, 0.5], [-1 / d, 1 / d]])


def _eq2(d: float) -> np.ndarray:
    return np.array([[1, -d / 2], [1, d / 2]])


def _eq3(d: float) -> np.ndarray:
    return np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [-1 / d, 0, 1 / d, 0]])


def _eq4(d: float) -> np.ndarray:
    return np.array([[1, 0, -d / 2], [0, 1, 0], [1, 0, d / 2], [0, 1, 0]])


def _eq5(d: float) -> np.ndarray:
    return np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [-1 / d, 0, 1 / d, 0], [0, 1, 0, -1]])


def _eq6(d: float) -> np.ndarray:
    return np.array([[1, 0, -d / 2, 0], [0, 1, 0, 0.5], [1, 0, d / 2, 0], [0, 1, 0, -0.5]])


def _eq7(d: float, r: float, w: float, t: np.ndarray) -> np.ndarray:
    """theta_dot = eq7 @ [xdot_L, ydot_L, phidot_L, ddot], as printed."""
    return np.array([[1, t[0], -w / 2, 0], [1, t[1], w / 2, 0],
                     [1, t[2], d - w / 2, -t[2]], [1, t[3], d + w / 2, -t[3]]]) / r


def _eq8(d: float, r: float, w: float, t: np.ndarray) -> np.ndarray:
    """theta_dot = eq8 @ [xdot_R, ydot_R, phidot_R, ddot], as printed."""
    return np.array([[1, t[0], -(d + w / 2), t[0]], [1, t[1], -(d - w / 2), t[1]],
                     [1, t[2], -w / 2, 0], [1, t[3], w / 2, 0]]) / r


def test_dd_od_odd_match_printed_equations() -> None:
    rng = np.random.default_rng(7)
    for _ in range(10):
        d = rng.uniform(0.15, 0.6)
        v2, v3, v4 = rng.normal(size=2), rng.normal(size=3), rng.normal(size=4)
        assert np.allclose(K.dd_forward(v2, d), _eq1(d) @ v2)
        assert np.allclose(K.dd_inverse(v2, d), _eq2(d) @ v2)
        assert np.allclose(K.od_forward(v4, d), _eq3(d) @ v4)
        assert np.allclose(K.od_inverse(v3, d), _eq4(d) @ v3)
        assert np.allclose(K.odd_forward(v4, d), _eq5(d) @ v4)
        assert np.allclose(K.odd_inverse(v4, d), _eq6(d) @ v4)
        assert np.allclose(K.odd_forward(K.odd_inverse(v4, d), d), v4)
        assert np.allclose(K.dd_forward(K.dd_inverse(v2, d), d), v2)
        assert np.allclose(K.od_forward(K.od_inverse(v3, d), d), v3)
    # batches, with a batch of d
    d = rng.uniform(0.15, 0.6, 5)
    v = rng.normal(size=(5, 4))
    assert np.allclose(K.odd_inverse(v, d), np.einsum("kij,kj->ki", np.stack([_eq6(x) for x in d]), v))


def test_dd_and_od_are_restrictions_of_odd() -> None:
    rng = np.random.default_rng(8)
    d = 0.33
    xb, yb, ph = rng.normal(size=3)
    odd = K.odd_inverse([xb, yb, ph, 0.0], d)
    assert np.allclose(K.od_inverse([xb, yb, ph], d), odd)
    assert np.allclose(K.dd_inverse([xb, ph], d), odd[[0, 2]])
    assert np.allclose(K.dd_inverse([xb, ph], d), K.odd_inverse([xb, 0.0, ph, 0.0], d)[[0, 2]])


def test_text_errata_lateral_not_longitudinal() -> None:
    """OD forces ydot_L == ydot_R (not xdot_L == xdot_R); ODD's ddot is ydot_L - ydot_R (not x)."""
    rng = np.random.default_rng(9)
    d = 0.3
    for _ in range(10):
        v_lr = K.od_inverse(rng.normal(size=3), d)
        assert v_lr[1] == pytest.approx(v_lr[3])  # lateral velocities always equal in OD
    v_lr = K.od_inverse([0.0, 0.0, 1.0], d)  # turning on the spot: xdot_L != xdot_R, nothing slips
    assert v_lr[0] != pytest.approx(v_lr[2])
    v4 = rng.normal(size=4)
    assert K.odd_forward(v4, d)[3] == pytest.approx(v4[1] - v4[3])
    v4x = v4 + np.array([0.7, 0, -0.2, 0])  # changing the x difference leaves ddot unchanged
    assert K.odd_forward(v4x, d)[3] == pytest.approx(K.odd_forward(v4, d)[3])


def test_group_equations_7_and_8_agree_with_drive_map() -> None:
    rng = np.random.default_rng(10)
    for _ in range(20):
        r, w, d = rng.uniform(0.03, 0.1), rng.uniform(0.02, 0.12), rng.uniform(0.15, 0.6)
        a = _random_pattern(rng, w)
        t = np.tan(a)
        q = rng.normal(size=4)
        xl, yl, xr, yr = K.odd_inverse(q, d)
        th = K.wheel_rates(q, d, r, w, a)
        assert np.allclose(_eq7(d, r, w, t) @ [xl, yl, q[2], q[3]], th)
        assert np.allclose(_eq8(d, r, w, t) @ [xr, yr, q[2], q[3]], th)
        assert np.allclose(K.group_velocities(th, d, r, w, a), [xl, yl, xr, yr])


# ---------------------------------------------------------------------------------------------
# errata of eqs. (9), (10): printed matrices vs the correct ones
T1, T2, T3, T4, dS, wS = sp.symbols("T1 T2 T3 T4 d w")
# sigma_1 as printed under eq. (9)
S1 = T1 * T3 * dS - T1 * T4 * dS + T1 * T4 * wS - T2 * T3 * dS - T2 * T3 * wS + T2 * T4 * dS
S2, S3, S4, S5 = 2 * dS + wS, 2 * dS - wS, dS - wS, dS + wS

#: Numerator of eq. (9) as printed (factor r / (2 sigma_1) left out); the obvious missing ")" of entry
#: (2,1) "2(T_3d - T_4\sigma_4" is closed after sigma_4.
EQ9_PRINTED = sp.Matrix([
    [-T2 * T3 * S2 + T2 * T4 * S3, T1 * T3 * S2 - T1 * T4 * S3, T4 * T1 * wS + T4 * T2 * wS,
     -T3 * T1 * wS - T3 * T2 * wS],
    [2 * (T3 * dS - T4 * S4), -2 * (T3 * S5 - T4 * dS), -2 * T4 * wS, 2 * T3 * wS],
    [-T2 * T3 * wS - T2 * T4 * wS, T1 * T3 * wS + T1 * T4 * wS, -T4 * T1 * S3 + T4 * T2 * S2,
     T3 * T1 * S3 - T3 * T2 * S2],
    [2 * T2 * wS, -2 * T1 * wS, 2 * (T1 * dS - T2 * S5), -2 * (T1 * S4 - T2 * dS)],
])
#: Numerator of eq. (10) as printed (factor r / (2 sigma_1) left out).
EQ10_PRINTED = sp.Matrix([
    [-T2 * T3 * S5 + T2 * T4 * S4, T1 * T3 * S4 - T1 * T4 * S4, -T4 * T1 * S4 + T4 * T2 * S4,
     T3 * T1 * S4 - T3 * T2 * S4],
    [T2 * wS + T3 * dS - T4 * S4, -T1 * wS - T3 * S4 + T4 * dS, T1 * dS - T2 * S4 - T4 * wS,
     -T1 * S4 + T2 * dS + T3 * wS],
    [2 * T2 * (T3 - T4), 2 * T1 * (-T3 + T4), 2 * T4 * (-T1 + T2), 2 * T3 * (T1 - T2)],
    [2 * (-T2 * wS + T3 * dS - T4 * S4), 2 * (T1 * wS - T3 * S5 + T4 * dS),
     2 * (-T1 * dS + T2 * S4 - T4 * wS), 2 * (T1 * S4 - T2 * dS + T3 * wS)],
])
#: The entries of eq. (10) that are wrong (1-based); each has sigma_4 = d - w printed where
#: sigma_5 = d + w belongs.
EQ10_WRONG = {(1, 2), (1, 3), (1, 4), (2, 2), (2, 3), (4, 3)}


@pytest.fixture(scope="module")
def correct_numerators() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """(M, 2 sigma_1/r A J^-1, 2 sigma_1/r J^-1), M = r J built from the printed (correct) eqs. 6, 7."""
    # theta_dot = eq7 [xdot_L, ydot_L, phidot, ddot], [xdot_L, ydot_L] from eq. 6: J = eq7 * P
    m7 = sp.Matrix([[1, T1, -wS / 2, 0], [1, T2, wS / 2, 0],
                    [1, T3, dS - wS / 2, -T3], [1, T4, dS + wS / 2, -T4]])
    a6 = sp.Matrix([[1, 0, -dS / 2, 0], [0, 1, 0, sp.Rational(1, 2)], [1, 0, dS / 2, 0],
                    [0, 1, 0, -sp.Rational(1, 2)]])
    p = sp.Matrix([a6[0, :], a6[1, :], [0, 0, 1, 0], [0, 0, 0, 1]])
    m = (m7 * p).applyfunc(sp.expand)
    det = sp.expand(m.det())
    assert sp.expand(det + S1) == 0  # det(r J) = -sigma_1
    # J^-1 = r M^-1 = r adj(M) / det(M) = -r adj(M) / sigma_1, so 2 sigma_1 / r * J^-1 = -2 adj(M)
    n10 = (-2 * m.adjugate()).applyfunc(sp.expand)
    n9 = (a6 * n10).applyfunc(sp.expand)
    return m, n9, n10


def _wrong_entries(printed: sp.Matrix, correct: sp.Matrix) -> set[tuple[int, int]]:
    return {(i + 1, j + 1) for i in range(4) for j in range(4)
            if sp.expand(printed[i, j] - correct[i, j]) != 0}


def test_drive_matrix_from_printed_eq7_matches_library(correct_numerators: tuple) -> None:
    m, _, _ = correct_numerators
    f = sp.lambdify((T1, T2, T3, T4, dS, wS), m, "numpy")
    rng = np.random.default_rng(11)
    for _ in range(5):
        a, d, w, r = rng.uniform(-1.4, 1.4, 4), rng.uniform(0.15, 0.6), rng.uniform(0.02, 0.12), 0.07
        assert np.allclose(np.array(f(*np.tan(a), d, w), dtype=float) / r, K.drive_matrix(d, r, w, a))


def test_errata_eq9_only_the_missing_parenthesis(correct_numerators: tuple) -> None:
    _, n9, _ = correct_numerators
    assert _wrong_entries(EQ9_PRINTED, n9) == set()


def test_errata_eq10_wrong_entries(correct_numerators: tuple) -> None:
    _, _, n10 = correct_numerators
    assert _wrong_entries(EQ10_PRINTED, n10) == EQ10_WRONG
    # the fix: sigma_5 in place of sigma_4 in the T2-term of (1,3), (2,3), (4,3), the T2T3-term of (1,4)
    # and the T3-terms of (1,2), (2,2)
    fixed = EQ10_PRINTED.copy()
    fixed[0, 1] = T1 * T3 * S5 - T1 * T4 * S4
    fixed[0, 2] = -T4 * T1 * S4 + T4 * T2 * S5
    fixed[0, 3] = T3 * T1 * S4 - T3 * T2 * S5
    fixed[1, 1] = -T1 * wS - T3 * S5 + T4 * dS
    fixed[1, 2] = T1 * dS - T2 * S5 - T4 * wS
    fixed[3, 2] = 2 * (-T1 * dS + T2 * S5 - T4 * wS)
    assert _wrong_entries(fixed, n10) == set()
    # (10) must equal (5) applied to (9): the corrected matrices are consistent with the paper's own chain
    half = sp.Rational(1, 2)
    a5 = sp.Matrix([[half, 0, half, 0], [0, half, 0, half], [-1 / dS, 0, 1 / dS, 0], [0, 1, 0, -1]])
    assert (a5 * EQ9_PRINTED - fixed).applyfunc(sp.simplify) == sp.zeros(4, 4)


def test_errata_eq10_numerically_wrong_for_default_robot(params: RobotParams) -> None:
    """Printed eq. (10) does not invert the drive map of the default robot; the library does."""
    r, w, a = params.wheel_radius, params.wheel_spacing, params.roller_angles
    t = np.tan(a)
    f = sp.lambdify((T1, T2, T3, T4, dS, wS), EQ10_PRINTED * (1 / (2 * S1)), "numpy")
    d = params.d_init
    q = np.array([0.4, 0.3, 0.5, 0.1])
    th = K.wheel_rates(q, d, r, w, a)
    q_printed = r * np.array(f(*t, d, w), dtype=float) @ th
    assert not np.allclose(q_printed, q, atol=1e-3)
    assert np.allclose(K.body_velocity(th, d, r, w, a), q)


# ---------------------------------------------------------------------------------------------
# determinant, singular roller patterns, RobotParams
def test_drive_determinant_consistent_with_params(params: RobotParams) -> None:
    rng = np.random.default_rng(12)
    ds = np.linspace(params.d_min, params.d_max, 5)
    j = K.drive_matrix(ds, params.wheel_radius, params.wheel_spacing, params.roller_angles)
    assert np.allclose(-np.linalg.det(params.wheel_radius * j), params.drive_determinant(ds))
    for _ in range(20):
        a = _random_pattern(rng, params.wheel_spacing, params.d_min, params.d_max)
        p = params.replace(roller_angles=tuple(a))
        dd = rng.uniform(0.1, 0.7, 6)
        rj = p.wheel_radius * K.drive_matrix(dd, p.wheel_radius, p.wheel_spacing, a)
        assert np.allclose(-np.linalg.det(rj), p.drive_determinant(dd))
        assert np.allclose(K.drive_sigma(dd, p.wheel_spacing, a), p.drive_determinant(dd))


def test_pattern_1_1_m1_m1_singular_for_all_d(params: RobotParams) -> None:
    a = (45 * DEG, 45 * DEG, -45 * DEG, -45 * DEG)
    r, w = params.wheel_radius, params.wheel_spacing
    ds = np.linspace(0.1, 1.0, 10)
    assert np.allclose(K.drive_sigma(ds, w, a), 0.0, atol=1e-12)
    assert np.all(np.linalg.matrix_rank(K.drive_matrix(ds, r, w, a)) == 3)
    assert np.all(K.condition_number(ds, r, w, a) > 1e12)
    with pytest.raises(InvalidParamsError):
        K.body_velocity(np.ones(4), 0.3, r, w, a)
    with pytest.raises(InvalidParamsError, match="singular"):
        params.replace(roller_angles=a)
    # symbolically: sigma_1 vanishes identically iff T1 = T2 and T3 = T4
    assert sp.expand(S1.subs({T2: T1, T4: T3})) == 0
    # the lost direction, for every d: driving backward while spreading, xdot_B = -ddot/2 (phidot = ydot = 0)
    for d in (0.2, 0.3, 0.5):
        j = K.drive_matrix(d, r, w, a)
        assert np.allclose(j @ np.array([-1.0, 0.0, 0.0, 2.0]), 0.0, atol=1e-12)


def test_pattern_1_m1_1_1_never_singular(params: RobotParams) -> None:
    """One group with equal rollers: (T1-T2)(T3-T4) = 0, sigma_1 = (T1T4 - T2T3) w = 2w for every d."""
    a = (45 * DEG, -45 * DEG, 45 * DEG, 45 * DEG)
    w = params.wheel_spacing
    ds = np.linspace(0.1, 1.0, 10)
    assert np.allclose(K.drive_sigma(ds, w, a), 2 * w)
    p = params.replace(roller_angles=a)  # accepted
    assert np.allclose(p.drive_determinant(ds), 2 * w)
    th = K.wheel_rates([0.1, 0.2, 0.3, 0.4], 0.3, p.wheel_radius, w, a)
    assert np.allclose(K.body_velocity(th, 0.3, p.wheel_radius, w, a), [0.1, 0.2, 0.3, 0.4])


def test_pattern_singular_at_one_spacing(params: RobotParams) -> None:
    """tan pattern (1, 0.8, 1, -1): sigma_1 = 0.4 d - 1.8 w, singular at d* = 4.5 w (0.4275 m by default)."""
    a = (45 * DEG, math.atan(0.8), 45 * DEG, -45 * DEG)
    r, w = params.wheel_radius, params.wheel_spacing
    t = np.tan(a)
    d_star = w * (t[1] * t[2] - t[0] * t[3]) / ((t[0] - t[1]) * (t[2] - t[3]))
    assert d_star == pytest.approx(4.5 * w)
    assert params.d_min < d_star < params.d_max
    assert K.drive_sigma(d_star, w, a) == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.matrix_rank(K.drive_matrix(d_star, r, w, a)) == 3
    with pytest.raises(InvalidParamsError):
        K.body_velocity(np.ones(4), d_star, r, w, a)
    with pytest.raises(InvalidParamsError):  # one singular element poisons the batch
        K.body_velocity(np.ones((3, 4)), np.array([0.25, d_star, 0.3]), r, w, a)
    for d in (d_star - 0.02, d_star + 0.02):
        q = np.array([0.3, -0.2, 0.4, 0.05])
        assert np.allclose(K.body_velocity(K.wheel_rates(q, d, r, w, a), d, r, w, a), q)
    # conditioning blows up toward d*
    c = K.condition_number(np.array([d_star - 0.1, d_star - 0.01, d_star - 1e-4]), r, w, a)
    assert c[0] < c[1] < c[2]
    # RobotParams: refused when d* lies in [d_min, d_max], accepted when the slide range avoids it
    with pytest.raises(InvalidParamsError, match="singular"):
        params.replace(roller_angles=a)
    ok = params.replace(roller_angles=a, d_max=0.40, d_init=0.30)
    assert np.sign(ok.drive_determinant(ok.d_min)) == np.sign(ok.drive_determinant(ok.d_max))
    assert np.allclose(ok.drive_determinant(np.array([0.2, 0.4])), K.drive_sigma(np.array([0.2, 0.4]), w, a))


def test_singular_threshold_matches_params() -> None:
    """body_velocity refuses exactly where |sigma_1| < SINGULAR_TOL, the RobotParams threshold."""
    a = (45 * DEG, math.atan(0.8), 45 * DEG, -45 * DEG)
    w = 0.095
    slope = 0.4  # d sigma_1 / d d for this pattern
    d_star = 4.5 * w
    K.body_velocity(np.ones(4), d_star + 2 * SINGULAR_TOL / slope, 0.07, w, a)
    with pytest.raises(InvalidParamsError):
        K.body_velocity(np.ones(4), d_star + 0.5 * SINGULAR_TOL / slope, 0.07, w, a)


# ---------------------------------------------------------------------------------------------
# conditioning and the printed table
def test_condition_number(params: RobotParams) -> None:
    r, w, a = params.wheel_radius, params.wheel_spacing, params.roller_angles
    ds = np.linspace(params.d_min, params.d_max, 4)
    c = K.condition_number(ds, r, w, a)
    assert np.allclose(c, np.linalg.cond(K.drive_matrix(ds, r, w, a)))
    assert K.condition_number(0.3, 2 * r, w, a) == pytest.approx(K.condition_number(0.3, r, w, a))
    assert np.all(np.diff(c) < 0)  # default pattern: wider is better conditioned (sigma_1 = 4 d)


def test_main_table_is_in_docs(capsys: pytest.CaptureFixture[str]) -> None:
    """The conditioning table in docs/kinematics.md is the output of ``python -m odd_gym.kinematics``."""
    K.main()
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if re.match(r"^\| [\d(]", line)]
    assert len(rows) >= 7 + 16
    doc = DOC.read_text()
    for line in rows:
        assert line in doc, f"docs/kinematics.md is out of date: missing {line!r}"
