"""Forward kinematics of the 32-joint H3.6M skeleton (exponential maps -> mm) and MPJPE.

In column-vector form, with ``Rod`` the Rodrigues matrix of a joint's triple:
``W_0 = Rod(-r_0)``, ``p_0 = o_0 (+ root translation)``; for a child ``j`` of ``p``:
``W_j = W_p Rod(-r_j)`` and ``p_j = W_p o_j + p_p``. This is the SRNN / Martinez ``fkl``
written without its row-vector transposes (``Rod(-r) = Rod(r)^T``).

Deliberate difference from the widely copied ``fkl``: that routine adds each joint's
own axis-angle numbers (radians) to its bone offset (mm) before rotating. We do not:
bones keep their length. MPJPE moves by a few tenths of a mm.
"""

from __future__ import annotations

import numpy as np

from .rotations import _asarray, _xp, expmap_to_rotmat
from .skeleton import OFFSETS_32, PARENTS_32

try:
    import torch
except ImportError:  # pragma: no cover
    torch = None


def forward_kinematics(frames, *, root_at_origin: bool = True):
    """Joint positions of 99-d expmap frames. [..., 99] -> [..., 32, 3] (mm).

    ``root_at_origin`` (the protocol's MPJPE choice) ignores values 0-5: the root sits
    at the origin with identity orientation. With ``False`` the root takes the
    rotation of values 3-5 as an absolute orientation and no translation (the data's
    values 0-5 are per-frame increments; integrate them first to draw a trajectory).
    """
    frames = _asarray(frames)
    xp = _xp(frames)
    triples = frames[..., 3:99].reshape(*frames.shape[:-1], 32, 3)
    if root_at_origin:
        mask = xp.ones_like(triples[..., :, :1])
        mask[..., 0, :] = 0.0
        triples = triples * mask
    # Rod(-r) = W-update of each joint: [..., 32, 3, 3]
    local = expmap_to_rotmat(-triples)
    if xp is np:
        offsets = OFFSETS_32
    else:
        # a copy: OFFSETS_32 is read-only, and torch warns when wrapping read-only memory
        offsets = torch.tensor(OFFSETS_32, dtype=frames.dtype, device=frames.device)
    world, pos = [], []
    for j, p in enumerate(PARENTS_32):
        if p < 0:
            world.append(local[..., j, :, :])
            pos.append(xp.zeros_like(triples[..., 0, :]) + offsets[j])
        else:
            W_p = world[p]
            world.append(W_p @ local[..., j, :, :])
            pos.append((W_p @ offsets[j][:, None])[..., 0] + pos[p])
    return xp.stack(pos, -2)


def mpjpe(pred_positions, true_positions):
    """Mean per-joint position error: Euclidean distance averaged over joints.

    [..., J, 3] x [..., J, 3] -> [...].
    """
    d = _asarray(pred_positions) - _asarray(true_positions)
    xp = _xp(d)
    return xp.sqrt((d * d).sum(-1)).mean(-1)


def integrate_root(frames):
    """Absolute root trajectory from the data's per-frame increments (values 0-5).

    Returns ``(R, T)``: root rotation matrices [N, 3, 3] and positions [N, 3] (mm), as the
    public code's ``revert_coordinate_space`` does for visualisation:
    ``R_t = R_diff_t R_{t-1}`` and ``T_t = T_{t-1} + R_{t-1}^T dT_t``. numpy only.
    """
    frames = np.asarray(frames, dtype=np.float64)
    n = frames.shape[0]
    R = np.empty((n, 3, 3))
    T = np.empty((n, 3))
    R_prev, T_prev = np.eye(3), np.zeros(3)
    for t in range(n):
        R_diff = expmap_to_rotmat(frames[t, 3:6])
        R_t = R_diff @ R_prev
        T_t = T_prev + R_prev.T @ frames[t, 0:3]
        R[t], T[t] = R_t, T_t
        R_prev, T_prev = R_t, T_t
    return R, T
