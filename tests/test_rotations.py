"""Rotations: property tests (numpy and torch), the explicit Rodrigues formula, stability at
angle 0 and pi, and the Euler conventions of the evaluation protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from data_tools.rotations import (
    euler_to_expmap,
    euler_to_rotmat,
    expmap_to_euler,
    expmap_to_quat,
    expmap_to_rotmat,
    quat_multiply,
    quat_to_expmap,
    quat_to_rotmat,
    rotmat_to_euler,
    rotmat_to_expmap,
    rotmat_to_quat,
    skew,
)

PROPERTY = settings(max_examples=60, deadline=None)
BACKENDS = ["numpy", "torch"]

coord = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)
vectors = st.tuples(coord, coord, coord).map(np.array)
# axis-angle vectors with angle below pi, where the vector itself is unique
principal = vectors.filter(lambda r: np.linalg.norm(r) < math.pi - 1e-6)
unit_coord = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = (
    st.tuples(unit_coord, unit_coord, unit_coord, unit_coord)
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
)
# the protocol's Euler ranges: E1, E3 in (-pi, pi), E2 in (-pi/2, pi/2), away from the edges
eulers = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)).map(np.array)


def as_backend(x: np.ndarray, backend: str):
    return torch.tensor(x, dtype=torch.float64) if backend == "torch" else x


def to_np(x) -> np.ndarray:
    return x.detach().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def rodrigues_explicit(r: np.ndarray) -> np.ndarray:
    """The protocol's formula, written out: R = I + sin(t) K + (1 - cos t) K^2."""
    t = np.linalg.norm(r)
    if t == 0:
        return np.eye(3)
    ux, uy, uz = r / t
    K = np.array([[0.0, -uz, uy], [uz, 0.0, -ux], [-uy, ux, 0.0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def same_up_to_sign(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    return np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol)


# --- properties, numpy and torch ---------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=vectors)
def test_expmap_to_rotmat_is_a_rotation(backend, r):
    R = to_np(expmap_to_rotmat(as_backend(r, backend)))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=vectors)
def test_rodrigues_matches_the_explicit_formula(backend, r):
    R = to_np(expmap_to_rotmat(as_backend(r, backend)))
    np.testing.assert_allclose(R, rodrigues_explicit(r), atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=vectors)
def test_expmap_rotmat_round_trip_as_rotations(backend, r):
    R = expmap_to_rotmat(as_backend(r, backend))
    r2 = rotmat_to_expmap(R)
    assert np.linalg.norm(to_np(r2)) <= math.pi + 1e-12
    np.testing.assert_allclose(to_np(expmap_to_rotmat(r2)), to_np(R), atol=1e-10)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=principal)
def test_expmap_rotmat_round_trip_as_vectors_below_pi(backend, r):
    r2 = to_np(rotmat_to_expmap(expmap_to_rotmat(as_backend(r, backend))))
    np.testing.assert_allclose(r2, r, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(e=eulers)
def test_euler_round_trip(backend, e):
    R = euler_to_rotmat(as_backend(e, backend))
    np.testing.assert_allclose(to_np(rotmat_to_euler(R)), e, atol=1e-10)
    # and R -> E -> R for a generic rotation
    np.testing.assert_allclose(to_np(euler_to_rotmat(rotmat_to_euler(R))), to_np(R), atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=principal)
def test_expmap_euler_round_trip(backend, r):
    rb = as_backend(r, backend)
    np.testing.assert_allclose(to_np(euler_to_expmap(expmap_to_euler(rb))), r, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(q=quaternions)
def test_quaternion_rotmat_round_trip(backend, q):
    q = q / np.linalg.norm(q)
    R = quat_to_rotmat(as_backend(q, backend))
    Rn = to_np(R)
    np.testing.assert_allclose(Rn @ Rn.T, np.eye(3), atol=1e-12)
    q2 = to_np(rotmat_to_quat(R))
    assert q2[0] >= 0
    assert np.linalg.norm(q2) == pytest.approx(1.0, abs=1e-12)
    assert same_up_to_sign(q2, q, atol=1e-10)


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(r=principal)
def test_expmap_quaternion_round_trip(backend, r):
    q = expmap_to_quat(as_backend(r, backend))
    t = np.linalg.norm(r)
    qn = to_np(q)
    assert qn[0] == pytest.approx(math.cos(t / 2), abs=1e-12)
    np.testing.assert_allclose(to_np(quat_to_expmap(q)), r, atol=1e-9)
    # the quaternion and the matrix describe the same rotation
    np.testing.assert_allclose(
        to_np(quat_to_rotmat(q)), to_np(expmap_to_rotmat(as_backend(r, backend))), atol=1e-12
    )


@pytest.mark.parametrize("backend", BACKENDS)
@PROPERTY
@given(a=quaternions, b=quaternions)
def test_quat_multiply_composes_rotations(backend, a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    ab = quat_multiply(as_backend(a, backend), as_backend(b, backend))
    np.testing.assert_allclose(
        to_np(quat_to_rotmat(ab)),
        to_np(quat_to_rotmat(as_backend(a, backend)))
        @ to_np(quat_to_rotmat(as_backend(b, backend))),
        atol=1e-12,
    )


@PROPERTY
@given(r=vectors, w=vectors)
def test_skew_is_the_cross_product(r, w):
    np.testing.assert_allclose(skew(r) @ w, np.cross(r, w), atol=1e-12)


@PROPERTY
@given(r=vectors)
def test_numpy_and_torch_give_the_same_numbers(r):
    rt = torch.tensor(r, dtype=torch.float64)
    for f in (expmap_to_rotmat, expmap_to_quat, expmap_to_euler):
        np.testing.assert_allclose(to_np(f(rt)), f(r), rtol=0, atol=1e-14)
    R = expmap_to_rotmat(r)
    Rt = torch.tensor(R)
    for f in (rotmat_to_quat, rotmat_to_expmap, rotmat_to_euler):
        np.testing.assert_allclose(to_np(f(Rt)), f(R), rtol=0, atol=1e-13)


def test_batches_keep_their_leading_shape(rng):
    r = rng.normal(size=(4, 5, 3))
    assert expmap_to_rotmat(r).shape == (4, 5, 3, 3)
    assert expmap_to_quat(r).shape == (4, 5, 4)
    assert expmap_to_euler(r).shape == (4, 5, 3)
    assert rotmat_to_expmap(expmap_to_rotmat(r)).shape == (4, 5, 3)
    # each batch element is what it would be alone
    np.testing.assert_allclose(expmap_to_rotmat(r)[2, 3], expmap_to_rotmat(r[2, 3]), atol=0)
    Rt = expmap_to_rotmat(torch.tensor(r))
    assert Rt.shape == (4, 5, 3, 3) and Rt.dtype == torch.float64


# --- angle 0 -----------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_angle_is_exactly_the_identity(backend):
    z = as_backend(np.zeros(3), backend)
    assert np.array_equal(to_np(expmap_to_rotmat(z)), np.eye(3))
    assert np.array_equal(to_np(expmap_to_quat(z)), [1.0, 0.0, 0.0, 0.0])
    assert np.array_equal(to_np(rotmat_to_expmap(as_backend(np.eye(3), backend))), np.zeros(3))
    assert np.array_equal(
        to_np(quat_to_expmap(as_backend(np.array([1.0, 0, 0, 0]), backend))), np.zeros(3)
    )
    assert np.array_equal(np.abs(to_np(expmap_to_euler(z))), np.zeros(3))


# around the switches to the series: t^2 = 1e-6 (matrix, quaternion), |v| = 1e-6 (log)
@pytest.mark.parametrize("angle", [1e-12, 1e-8, 1.5e-6, 1.99e-6, 2.01e-6, 1e-4, 9.99e-4, 1.001e-3])
def test_small_angles_are_accurate_to_the_last_digits(angle):
    u = np.array([0.36, -0.48, 0.8])
    r = angle * u
    np.testing.assert_allclose(expmap_to_rotmat(r), rodrigues_explicit(r), rtol=0, atol=4e-16)
    q_exact = np.array([math.cos(angle / 2), *(math.sin(angle / 2) * u)])
    np.testing.assert_allclose(expmap_to_quat(r), q_exact, rtol=0, atol=4e-16)
    np.testing.assert_allclose(quat_to_expmap(q_exact), r, rtol=1e-15, atol=0)
    np.testing.assert_allclose(rotmat_to_expmap(expmap_to_rotmat(r)), r, rtol=1e-9, atol=0)


def test_torch_gradients_are_finite_at_zero():
    fns = [
        expmap_to_rotmat,
        expmap_to_quat,
        expmap_to_euler,
        lambda r: rotmat_to_expmap(expmap_to_rotmat(r)),
        lambda r: quat_to_expmap(expmap_to_quat(r)),
    ]
    for f in fns:
        r = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        f(r).sum().backward()
        assert torch.isfinite(r.grad).all()
    # d R / d r at 0 is skew: dR/dr_x . e = e_x x (.)
    r = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    J = torch.autograd.functional.jacobian(expmap_to_rotmat, r)  # [3, 3, 3]
    for i in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[i] = 1.0
        assert torch.equal(J[..., i], skew(e))
    # the log of the exp is the identity map: its Jacobian at 0 is I
    r = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    J = torch.autograd.functional.jacobian(lambda v: rotmat_to_expmap(expmap_to_rotmat(v)), r)
    torch.testing.assert_close(J, torch.eye(3, dtype=torch.float64), atol=1e-12, rtol=0)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-4, 1e-2, 0.7, 2.0])
def test_gradcheck_float64(angle):
    u = torch.tensor([0.36, -0.48, 0.8], dtype=torch.float64)
    r = (angle * u).requires_grad_()
    for f in (expmap_to_rotmat, expmap_to_quat, expmap_to_euler):
        assert torch.autograd.gradcheck(f, (r,), eps=1e-6, atol=1e-5)
    # the inverse maps, on the manifold
    assert torch.autograd.gradcheck(
        lambda v: rotmat_to_expmap(expmap_to_rotmat(v)), (r,), eps=1e-6, atol=1e-5
    )
    assert torch.autograd.gradcheck(
        lambda v: quat_to_expmap(expmap_to_quat(v)), (r,), eps=1e-6, atol=1e-5
    )


# --- angle pi ----------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("angle", [math.pi - 1e-9, math.pi])
@pytest.mark.parametrize("axis", [(0.36, -0.48, 0.8), (1.0, 0.0, 0.0), (0.0, 0.6, -0.8)])
def test_near_and_at_pi(backend, angle, axis):
    r = angle * np.array(axis)
    R = expmap_to_rotmat(as_backend(r, backend))
    np.testing.assert_allclose(to_np(R), rodrigues_explicit(r), atol=1e-12)
    r2 = to_np(rotmat_to_expmap(R))
    assert np.isfinite(r2).all()
    np.testing.assert_allclose(
        to_np(expmap_to_rotmat(as_backend(r2, backend))), to_np(R), atol=1e-12
    )
    assert np.linalg.norm(r2) == pytest.approx(angle, abs=1e-12)
    if angle < math.pi:
        np.testing.assert_allclose(r2, r, atol=1e-9)  # the vector is still unique
    else:
        assert same_up_to_sign(r2, r, atol=1e-12)  # r and -r are the same rotation
    q = to_np(expmap_to_quat(as_backend(r, backend)))
    assert same_up_to_sign(to_np(rotmat_to_quat(R)), q, atol=1e-12)


# --- the protocol's Euler convention -----------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("a", [-2.5, -0.3, 1e-6, 0.4, 1.2, 3.0])
def test_rotation_about_x_gives_minus_a(backend, a):
    e = to_np(expmap_to_euler(as_backend(np.array([a, 0.0, 0.0]), backend)))
    np.testing.assert_allclose(e, [-a, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("a", [-1.0, 0.5])
def test_rotations_about_y_and_z(a):
    # R = Rx(-E1) Ry(-E2) Rz(-E3) with one axis: E = -a on that axis
    np.testing.assert_allclose(expmap_to_euler(np.array([0.0, a, 0.0])), [0, -a, 0], atol=1e-15)
    np.testing.assert_allclose(expmap_to_euler(np.array([0.0, 0.0, a])), [0, 0, -a], atol=1e-15)


@PROPERTY
@given(e=eulers)
def test_euler_to_rotmat_is_rx_ry_rz_of_minus_e(e):
    expected = Rx(-e[0]) @ Ry(-e[1]) @ Rz(-e[2])
    np.testing.assert_allclose(euler_to_rotmat(e), expected, atol=1e-14)
    # and the three defining formulas hold on it
    R = expected
    got = rotmat_to_euler(R)
    assert got[0] == pytest.approx(math.atan2(R[1, 2], R[2, 2]), abs=1e-15)
    assert got[1] == pytest.approx(-math.asin(R[0, 2]), abs=1e-15)
    assert got[2] == pytest.approx(math.atan2(R[0, 1], R[0, 0]), abs=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gimbal_lock_branch(backend):
    # R[0,2] exactly +1: Ry(+90 deg) with exact entries, then a turn about x before it
    c, s = 0.6, 0.8  # an exact cos/sin pair
    plus = np.array([[0.0, 0.0, 1.0], [s, c, 0.0], [-c, s, 0.0]])
    assert np.allclose(plus @ plus.T, np.eye(3)) and np.linalg.det(plus) == pytest.approx(1)
    e = to_np(rotmat_to_euler(as_backend(plus, backend)))
    # E3 = 0, E1 = atan2(R01, R02), E2 = -pi/2
    assert e[2] == 0.0
    assert e[0] == math.atan2(0.0, 1.0) == 0.0
    assert e[1] == -math.pi / 2
    # R[0,2] exactly -1: E2 = +pi/2, and E1 = atan2(R01, R02) = atan2(0, -1) = pi, where the
    # generic formula would give atan2(R12, R22) = atan2(0, 0) = 0
    minus = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    e = to_np(rotmat_to_euler(as_backend(minus, backend)))
    assert e[2] == 0.0
    assert e[0] == math.pi
    assert e[1] == math.pi / 2
    # one ulp away from +-1 the generic formulas are used
    near = minus.copy()
    near[0, 2] = np.nextafter(-1.0, 0.0)
    e = to_np(rotmat_to_euler(as_backend(near, backend)))
    assert e[0] == math.atan2(0.0, 1.0)
    assert e[1] == -math.asin(near[0, 2])
