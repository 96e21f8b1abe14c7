"""The shared inertialization maths (loci_ecs/kernels/spring.py) against independent references:
scipy's ODE solver for the critically damped spring, scipy Rotation for the quaternion offsets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from loci_ecs.kernels.spring import (apply_rotation_offset, decay_rotation_offset, decay_spring, qmul,
                                     quat_exp_vec, quat_log_vec, store_rotation_offset)

_finite = dict(allow_nan=False, allow_infinity=False)


def test_decay_spring_solves_the_critically_damped_ode():
    """x'' = -y^2 x - 2 y x' with y = 2 ln2 / h, integrated by scipy, matches the closed form."""
    h, x0, v0, t = 0.15, 0.7, -3.0, 0.4
    y = 2.0 * np.log(2.0) / h
    sol = solve_ivp(lambda _t, s: [s[1], -y * y * s[0] - 2.0 * y * s[1]], (0.0, t), [x0, v0],
                    rtol=1e-11, atol=1e-13)
    x, v = decay_spring(x0, v0, h, t)
    assert x == pytest.approx(sol.y[0, -1], abs=1e-8)
    assert v == pytest.approx(sol.y[1, -1], abs=1e-8)
    # negative control: an under-damped spring (other damping) ends elsewhere
    sol2 = solve_ivp(lambda _t, s: [s[1], -y * y * s[0] - 1.0 * y * s[1]], (0.0, t), [x0, v0], rtol=1e-11)
    assert abs(x - sol2.y[0, -1]) > 1e-3


def test_decay_spring_half_life_and_zero_half_life():
    """From rest an offset falls to x0 e^(-ln2 k)(1 + ln2 k) after k half-lives (k=1: 0.8466); h=0 clamps."""
    x, _ = decay_spring(1.0, 0.0, 0.2, 0.1)   # dt = h/2: y t = ln 2
    assert x == pytest.approx(0.5 * (1.0 + np.log(2.0)), rel=1e-9)
    x, v = decay_spring(1.0, 2.0, 0.0, 1.0 / 60.0)
    assert np.isfinite(x) and np.isfinite(v) and abs(x) < 1e-30


@settings(max_examples=60, deadline=None)
@given(st.floats(-5, 5, **_finite), st.floats(-50, 50, **_finite), st.floats(0.01, 1.0, **_finite),
       st.floats(0.0, 0.2, **_finite), st.floats(0.0, 0.2, **_finite))
def test_decay_spring_is_a_semigroup(x, v, h, t1, t2):
    """Decaying over t1 then t2 equals decaying over t1 + t2 (the closed form is exact, not a step)."""
    xa, va = decay_spring(*decay_spring(x, v, h, t1), h, t2)
    xb, vb = decay_spring(x, v, h, t1 + t2)
    assert xa == pytest.approx(xb, abs=1e-9 * (1 + abs(x) + abs(v)))
    assert va == pytest.approx(vb, abs=1e-7 * (1 + abs(x) + abs(v)))


def test_decay_rotation_offset_matches_scalar_decay():
    rng = np.random.default_rng(5)
    off = rng.normal(size=3).astype(np.float32)
    vel = rng.normal(size=3).astype(np.float32)
    want = [decay_spring(float(off[k]), float(vel[k]), 0.1, 1.0 / 60.0) for k in range(3)]
    decay_rotation_offset(off, vel, 0.1, 1.0 / 60.0)
    np.testing.assert_allclose(off, [w[0] for w in want], rtol=1e-6)
    np.testing.assert_allclose(vel, [w[1] for w in want], rtol=1e-6)


def test_quat_log_exp_match_scipy():
    rng = np.random.default_rng(1)
    r = Rotation.random(50, random_state=rng)
    q = r.as_quat()
    rv = np.array([quat_log_vec(*row) for row in q])
    np.testing.assert_allclose(rv, r.as_rotvec(), atol=1e-9)
    back = np.array([quat_exp_vec(*row) for row in r.as_rotvec()])
    assert np.all(np.abs(np.sum(back * q, axis=1)) > 1 - 1e-12)   # same rotation (q or -q)
    a, b = Rotation.random(2, random_state=rng)
    np.testing.assert_allclose(np.abs(np.dot(qmul(*a.as_quat(), *b.as_quat()), (a * b).as_quat())), 1.0, atol=1e-12)


def test_rotation_offset_round_trip_against_scipy():
    """store(src, dst) is the rotation vector of src * dst^-1, and applying it to dst gives src back."""
    rng = np.random.default_rng(2)
    src = Rotation.random(40, random_state=rng)
    dst = Rotation.random(40, random_state=rng)
    off = np.zeros((40, 3))
    for i in range(40):
        store_rotation_offset(src[i].as_quat(), dst[i].as_quat(), off[i])
    np.testing.assert_allclose(off, (src * dst.inv()).as_rotvec(), atol=1e-9)
    got = Rotation.from_quat(np.array([apply_rotation_offset(off[i], dst[i].as_quat()) for i in range(40)]))
    assert np.degrees((got.inv() * src).magnitude()).max() < 1e-6
    # negative control: the offset the other way round does not give src back
    wrong = Rotation.from_quat(np.array([apply_rotation_offset(-off[i], dst[i].as_quat()) for i in range(40)]))
    assert np.degrees((wrong.inv() * src).magnitude()).max() > 1.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-2 * np.pi, 2 * np.pi, **_finite), min_size=3, max_size=3))
def test_fast_exp_equals_scipy_rotvec(v):
    """The polynomial exp map equals scipy's for offsets up to a full turn (past a half-turn it
    falls back to sin/cos)."""
    from loci_ecs.kernels.spring import quat_exp_vec_fast

    got = np.array(quat_exp_vec_fast(*v))
    want = Rotation.from_rotvec(v).as_quat()
    if got @ want < 0.0:
        want = -want
    assert np.abs(got - want).max() < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 2.0, **_finite), st.floats(1e-4, 0.5, **_finite), st.floats(-5, 5, **_finite),
       st.floats(-50, 50, **_finite))
def test_spring_coefficients_are_decay_spring(h, dt, x0, v0):
    from loci_ecs.kernels.spring import spring_coefficients

    cxx, cxv, cvx, cvv = spring_coefficients(h, dt)
    x, v = decay_spring(x0, v0, h, dt)
    assert cxx * x0 + cxv * v0 == pytest.approx(x, rel=1e-9, abs=1e-12)
    assert cvx * x0 + cvv * v0 == pytest.approx(v, rel=1e-9, abs=1e-9)
