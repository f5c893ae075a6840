"""Rotations: exponential map (axis-angle) <-> rotation matrix <-> Euler angles, and quaternions.

Every function takes a numpy array or a torch tensor with any leading batch shape and
returns the same kind: ``[..., 3]`` axis-angle, ``[..., 3, 3]`` matrices, ``[..., 4]``
quaternions ``(w, x, y, z)``. All are stable near angle 0 (series expansions, no division
by a vanishing angle, finite torch gradients) and near pi (matrix -> quaternion by
Shepperd's method, never through ``acos`` of the trace).

Euler angles use the convention of the evaluation protocol (SRNN / Martinez et al.):
``E1 = atan2(R[1,2], R[2,2])``, ``E2 = -asin(R[0,2])``, ``E3 = atan2(R[0,1], R[0,0])``,
i.e. ``R = Rx(-E1) Ry(-E2) Rz(-E3)``.
"""

from __future__ import annotations

import math

import numpy as np

try:  # torch is optional for data_tools: only the torch variants need it
    import torch
except ImportError:  # pragma: no cover
    torch = None


def _is_torch(x) -> bool:
    return torch is not None and isinstance(x, torch.Tensor)


def _xp(x):
    """The array namespace of ``x``: numpy and torch share the names used below."""
    return torch if _is_torch(x) else np


def _asarray(x):
    return x if _is_torch(x) else np.asarray(x, dtype=np.float64)


def _stack(xp, parts, axis):
    return xp.stack(parts, axis)


def skew(v):
    """Cross-product matrix of ``v``: ``skew(v) @ w == cross(v, w)``. [..., 3] -> [..., 3, 3]."""
    v = _asarray(v)
    xp = _xp(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = xp.zeros_like(x)
    return _stack(
        xp,
        [_stack(xp, [o, -z, y], -1), _stack(xp, [z, o, -x], -1), _stack(xp, [-y, x, o], -1)],
        -2,
    )


def _sinc_terms(theta2, xp):
    """``sin(t)/t`` and ``(1 - cos t)/t^2`` from ``t^2``, with series below 1e-6 rad^2."""
    small = theta2 < 1e-6
    safe2 = xp.where(small, xp.ones_like(theta2), theta2)  # keeps gradients finite
    t = xp.sqrt(safe2)
    a = xp.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, xp.sin(t) / t)
    b = xp.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, (1.0 - xp.cos(t)) / safe2)
    return a, b


def expmap_to_rotmat(r):
    """Rodrigues: ``R = I + sin(t) K + (1 - cos t) K^2`` with ``t = |r|``, ``K = skew(r/t)``.

    [..., 3] -> [..., 3, 3]. Written as ``I + a S + b S^2`` with ``S = skew(r)`` so that
    ``r = 0`` needs no special case.
    """
    r = _asarray(r)
    xp = _xp(r)
    theta2 = (r * r).sum(-1)
    a, b = _sinc_terms(theta2, xp)
    S = skew(r)
    S2 = S @ S
    eye = np.eye(3) if xp is np else torch.eye(3, dtype=r.dtype, device=r.device)
    return eye + a[..., None, None] * S + b[..., None, None] * S2


def rotmat_to_quat(R):
    """Rotation matrix -> unit quaternion ``(w, x, y, z)`` with ``w >= 0``. [..., 3, 3] -> [..., 4].

    Shepperd's method: of the four candidate formulas the one with the largest divisor is
    taken, so the result is accurate for every angle, pi included.
    """
    R = _asarray(R)
    xp = _xp(R)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # 4 q_i^2 for each component, each formula exact when its own component is largest
    cand = _stack(
        xp,
        [
            _stack(xp, [1 + trace, m21 - m12, m02 - m20, m10 - m01], -1),
            _stack(xp, [m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            _stack(xp, [m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            _stack(xp, [m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # [..., 4, 4]: row i is 4 q_i q
    diag = _stack(
        xp, [1 + trace, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    best = diag.argmax(-1)  # [...]
    if xp is np:
        row = np.take_along_axis(cand, best[..., None, None].repeat(4, -1), -2)[..., 0, :]
        div = np.take_along_axis(diag, best[..., None], -1)
    else:
        idx = best[..., None, None].expand(*best.shape, 1, 4)
        row = torch.gather(cand, -2, idx)[..., 0, :]
        div = torch.gather(diag, -1, best[..., None])
    q = row / (2.0 * xp.sqrt(xp.clip(div, 1e-300, None)))
    sign = xp.where(q[..., :1] < 0, -xp.ones_like(q[..., :1]), xp.ones_like(q[..., :1]))
    return q * sign


def quat_to_rotmat(q):
    """Unit quaternion ``(w, x, y, z)`` -> rotation matrix. [..., 4] -> [..., 3, 3]."""
    q = _asarray(q)
    xp = _xp(q)
    q = q / xp.sqrt((q * q).sum(-1))[..., None]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _stack(
        xp,
        [
            _stack(xp, [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            _stack(xp, [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            _stack(xp, [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def expmap_to_quat(r):
    """Axis-angle -> unit quaternion ``(cos(t/2), sin(t/2) u)``. [..., 3] -> [..., 4]."""
    r = _asarray(r)
    xp = _xp(r)
    theta2 = (r * r).sum(-1)
    small = theta2 < 1e-6
    safe = xp.sqrt(xp.where(small, xp.ones_like(theta2), theta2))
    # sin(t/2)/t and cos(t/2), with their series for small t (to t^4: the first dropped
    # term, t^6 / 46080, is below float64 resolution for t^2 < 1e-6)
    s = xp.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, xp.sin(safe / 2) / safe)
    w = xp.where(small, 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0, xp.cos(safe / 2))
    return xp.concatenate([w[..., None], s[..., None] * r], -1)


def quat_to_expmap(q):
    """Unit quaternion -> axis-angle with angle in [0, pi]. [..., 4] -> [..., 3].

    ``t = 2 atan2(|v|, w)`` after flipping ``q`` to ``w >= 0``; ``atan2`` keeps full
    precision both near 0 and near pi.
    """
    q = _asarray(q)
    xp = _xp(q)
    sign = xp.where(q[..., :1] < 0, -xp.ones_like(q[..., :1]), xp.ones_like(q[..., :1]))
    q = q * sign
    w, v = q[..., 0], q[..., 1:]
    n2 = (v * v).sum(-1)
    small = n2 < 1e-12
    n = xp.sqrt(xp.where(small, xp.ones_like(n2), n2))
    # 2 atan(x) / x with x = |v| / w, by its series 1 - x^2 / 3 (next term x^4 / 5) for small x
    w_safe = xp.where(small, w, xp.ones_like(w))
    series = (2.0 / w_safe) * (1.0 - n2 / (3.0 * w_safe * w_safe))
    scale = xp.where(small, series, 2.0 * xp.atan2(n, w) / n)
    return scale[..., None] * v


def rotmat_to_expmap(R):
    """Rotation matrix -> axis-angle, angle in [0, pi]. [..., 3, 3] -> [..., 3]."""
    return quat_to_expmap(rotmat_to_quat(R))


def rotmat_to_euler(R):
    """Rotation matrix -> the protocol's Euler angles ``(E1, E2, E3)``. [..., 3, 3] -> [..., 3].

    ``E1 = atan2(R12, R22)``, ``E2 = -asin(R02)``, ``E3 = atan2(R01, R00)``; when ``R02`` is
    exactly +-1 (gimbal lock): ``E3 = 0``, ``E1 = atan2(R01, R02)``, ``E2 = -+pi/2``.
    """
    R = _asarray(R)
    xp = _xp(R)
    r02 = R[..., 0, 2]
    e1 = xp.atan2(R[..., 1, 2], R[..., 2, 2])
    e2 = -xp.asin(xp.clip(r02, -1.0, 1.0))
    e3 = xp.atan2(R[..., 0, 1], R[..., 0, 0])
    locked = (r02 == 1.0) | (r02 == -1.0)
    e1 = xp.where(locked, xp.atan2(R[..., 0, 1], r02), e1)
    e2 = xp.where(locked, -r02 * (math.pi / 2), e2)
    e3 = xp.where(locked, xp.zeros_like(e3), e3)
    return _stack(xp, [e1, e2, e3], -1)


def _elementary(angle, axis: int, xp):
    c, s = xp.cos(angle), xp.sin(angle)
    one, zero = xp.ones_like(angle), xp.zeros_like(angle)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return _stack(xp, [_stack(xp, r, -1) for r in rows], -2)


def euler_to_rotmat(e):
    """The protocol's Euler angles -> rotation matrix: ``R = Rx(-E1) Ry(-E2) Rz(-E3)``."""
    e = _asarray(e)
    xp = _xp(e)
    return (
        _elementary(-e[..., 0], 0, xp)
        @ _elementary(-e[..., 1], 1, xp)
        @ _elementary(-e[..., 2], 2, xp)
    )


def expmap_to_euler(r):
    """Axis-angle -> the protocol's Euler angles. [..., 3] -> [..., 3]."""
    return rotmat_to_euler(expmap_to_rotmat(r))


def euler_to_expmap(e):
    """The protocol's Euler angles -> axis-angle. [..., 3] -> [..., 3]."""
    return rotmat_to_expmap(euler_to_rotmat(e))


def quat_multiply(a, b):
    """Hamilton product ``a b`` of quaternions ``(w, x, y, z)``. [..., 4] x [..., 4] -> [..., 4]."""
    a, b = _asarray(a), _asarray(b)
    xp = _xp(a)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _stack(
        xp,
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )
