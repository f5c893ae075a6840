"""The spatial GRU (Eq. 17-20) on stacked weights, for the fast model.

The reference cell (:class:`scrnn_lite.cells.SpatialGRUCell`) keeps the paper's twelve
matrices apart. Here they are stacked once per forward pass, gates first
(:class:`StackedSpatial`), so that one matmul or einsum serves all gates of all joints,
and the walk runs on terms computed before it:

- ``M`` and ``O`` do not depend on ``Q``: their terms are computed for all joints at once
  (:func:`input_terms`), which leaves two small matmuls per walk step;
- the observed columns of ``M`` do not change while decoding: their terms are computed
  once per sequence, and each step adds the current pose's column (:func:`last_column`);
- under a column-wise reading ("left3x3", "per_column") only the last column reaches the
  output (item 8), so the walk runs on the last column alone (``columns``);
- under shared weights the walk goes through :func:`scrnn_lite.fast.walk.flat_walk`
  (hand-written backward; C for a few sequences at prediction).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from .walk import flat_walk


class StackedSpatial(NamedTuple):
    """The spatial GRU's parameters stacked by gate, ``[(K,) gates, *shape]``, ``shape``
    that of one ``W_*`` under the reading: ``[n, n]`` (n = 3(T+1)), ``[3, 3]`` or
    ``[T+1, 3, 3]``; the leading K under per-joint weights."""

    reading: str
    per_joint: bool
    in_candidate: bool  # joint_context_in_candidate: W_o holds W_co too
    T1: int
    W_m: torch.Tensor  # [(K,) 3, ...]  [W_zm; W_rm; W_cm]
    W_q: torch.Tensor  # [(K,) 2, ...]  [W_zq; W_rq]
    W_cq: torch.Tensor  # [(K,) 1, ...]
    W_o: torch.Tensor | None  # [(K,) 2 | 3, ...]  [W_zo; W_ro (; W_co)], None w/o context
    B: torch.Tensor  # [(K,) 3, 3, T+1 | 1]  [B_z; B_r; B_c]


def stack_spatial(sgru, reading: str, T1: int, in_candidate: bool) -> StackedSpatial:
    """:class:`StackedSpatial` of a reference :class:`~scrnn_lite.cells.SpatialGRU`."""
    per_joint = hasattr(sgru, "cells")
    cells = list(sgru.cells) if per_joint else [sgru.cell]

    def gates(*names: str) -> torch.Tensor:
        stacked = [torch.stack([getattr(c, name) for name in names]) for c in cells]
        return torch.stack(stacked) if per_joint else stacked[0]

    context = cells[0].W_zo is not None
    o_names = ("W_zo", "W_ro", "W_co") if in_candidate else ("W_zo", "W_ro")
    return StackedSpatial(
        reading, per_joint, context and in_candidate, T1,
        W_m=gates("W_zm", "W_rm", "W_cm"),
        W_q=gates("W_zq", "W_rq"),
        W_cq=gates("W_cq"),
        W_o=gates(*o_names) if context else None,
        B=gates("B_z", "B_r", "B_c"),
    )  # fmt: skip


# --- W X for all gates ------------------------------------------------------------


def _weight(W: torch.Tensor, sp: StackedSpatial, joint: int | None, columns: slice | None):
    W = W if joint is None else W[joint]
    if sp.reading == "per_column" and columns is not None:
        W = W[..., columns, :, :]
    return W


def apply(
    sp: StackedSpatial,
    W: torch.Tensor,
    X: torch.Tensor,
    joint: int | None = None,
    columns: slice | None = None,
) -> torch.Tensor:
    """The gates ``W`` applied to ``X`` [B, 3, T1] (one joint; ``joint`` its id under
    per-joint weights) or to ``X`` [B, K, 3, T1] (all joints; per-joint weights pair joint
    ``k`` with its own). Output [..., gates, 3, T1]. ``columns`` restricts a column-wise
    reading to those columns of ``X``."""
    per_joint = sp.per_joint and joint is None
    W = _weight(W, sp, joint if sp.per_joint else None, columns)
    all_joints = X.dim() == 4
    if sp.reading == "flatten":
        flat = X.flatten(-2)  # [..., n]
        if per_joint and all_joints:
            out = torch.einsum("bkm,kgnm->bkgn", flat, W)
        else:
            G, n = W.shape[-3], W.shape[-2]
            out = (flat @ W.reshape(G * n, -1).T).unflatten(-1, (G, n))
        return out.unflatten(-1, (3, X.shape[-1]))
    stacked = per_joint and all_joints  # W [K, ...] paired with X [B, K, ...]
    if sp.reading == "left3x3":
        eq = "kgac,nkcj->nkgaj" if stacked else "gac,...cj->...gaj"
    else:
        eq = "kgjac,nkcj->nkgaj" if stacked else "gjac,...cj->...gaj"
    return torch.einsum(eq, W, X)


def last_column(sp: StackedSpatial, W: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """The gates ``W`` applied to matrices that are zero except for their last column
    ``p`` [B, K, 3]: [B, K, gates, 3, T1]. Adds the current pose to terms computed on the
    observed columns."""
    T1 = sp.T1
    if sp.reading == "flatten":
        last = torch.arange(3, device=p.device) * T1 + (T1 - 1)  # inputs of column T+1
        W_last = W[..., last]  # [(K,) G, n, 3]
        eq = "bkc,kgnc->bkgn" if sp.per_joint else "bkc,gnc->bkgn"
        return torch.einsum(eq, p, W_last).unflatten(-1, (3, T1))
    eq = "bkc,kgac->bkga" if sp.per_joint else "bkc,gac->bkga"
    col = torch.einsum(eq, p, W if sp.reading == "left3x3" else W[..., -1, :, :])
    out = p.new_zeros(*col.shape, T1)
    out[..., -1] = col
    return out


# --- the walk ---------------------------------------------------------------------


def bias(sp: StackedSpatial, columns: slice | None = None) -> torch.Tensor:
    """[B_z; B_r; B_c] as [(K,) 3, 3, T+1] (or the selected columns)."""
    B = sp.B.expand(*sp.B.shape[:-1], sp.T1)
    return B if columns is None else B[..., columns]


def input_terms(sp, m_terms, O, columns=None) -> torch.Tensor:
    """Everything but the ``Q`` terms, per joint and gate: [B, K, 3 gates, 3, T1], from
    ``W_m M`` [B, K, 3, 3, T1] and the context ``O`` [B, K, 3, T1] (or None)."""
    pre = m_terms + bias(sp, columns)
    if O is not None and sp.W_o is not None:
        o = apply(sp, sp.W_o, O, columns=columns)  # [B, K, 2|3, 3, T1]
        if sp.in_candidate:
            pre = pre + o
        else:
            pre = torch.cat([pre[:, :, :2] + o, pre[:, :, 2:]], dim=2)
    return pre


def step(sp, pre_k, Q, joint: int, columns=None) -> torch.Tensor:
    """One walk step, Eq. 17-20: ``pre_k`` [B, 3, 3, T1], ``Q`` [B, 3, T1] -> new ``Q``."""
    zr = torch.sigmoid(pre_k[:, :2] + apply(sp, sp.W_q, Q, joint, columns))  # [B, 2, 3, T1]
    Z, R = zr[:, 0], zr[:, 1]
    C = torch.tanh(pre_k[:, 2] + apply(sp, sp.W_cq, R * Q, joint, columns)[:, 0])
    return torch.lerp(Q, C, Z)  # (1 - Z) * Q + Z * C


def walk(sp, pre, order: tuple[int, ...], Q0, columns=None) -> torch.Tensor:
    """The walk step by step (any reading and sharing): every state, [S, B, 3, T1]."""
    pre_joint = pre.unbind(1)  # one view per joint: cheaper backward than pre[:, k]
    states, Q = [], Q0
    for k in order:
        Q = step(sp, pre_joint[k], Q, k, columns)
        states.append(Q)
    return torch.stack(states)


class FlatWeights(NamedTuple):
    """The shared "flatten" spatial GRU's weights as :func:`flat_walk_terms` uses them
    (n = 3(T+1)), laid out once per forward pass."""

    W_m_last: torch.Tensor  # [3, 3n]  column T+1 of M -> every gate
    W_o_zr: torch.Tensor | None  # [n, 2n]  O -> Z, R
    W_o_c: torch.Tensor | None  # [n, n]  O -> C (joint_context_in_candidate)
    W_q: torch.Tensor  # [n, 2n]  [W_zq; W_rq]^T
    W_c: torch.Tensor  # [n, n]  W_cq^T


def flat_observed_terms(sp: StackedSpatial, M_obs: torch.Tensor) -> torch.Tensor:
    """``W_m vec(M) + B`` with ``M``'s last column zero, every gate: [B, K, 3, T+1] ->
    [B*K, 3n]. The observed columns do not change while decoding: once per sequence."""
    B, K, _, T1 = M_obs.shape
    n = 3 * T1
    W_m = sp.W_m.reshape(3 * n, n)
    return torch.addmm(bias(sp).reshape(3 * n), M_obs.reshape(B * K, n), W_m.T)


def flat_weights(sp: StackedSpatial, device=None) -> FlatWeights:
    """:class:`FlatWeights` of the shared "flatten" reading."""
    n = 3 * sp.T1
    last = torch.arange(3, device=device) * sp.T1 + (sp.T1 - 1)  # inputs of column T+1
    W_o_zr = W_o_c = None
    if sp.W_o is not None:
        W_o = sp.W_o.reshape(-1, n)  # [2n | 3n, n]
        W_o_zr = W_o[: 2 * n].T
        W_o_c = W_o[2 * n :].T if sp.in_candidate else None
    return FlatWeights(
        W_m_last=sp.W_m.reshape(3 * n, n)[:, last].T,  # [3, 3n]
        W_o_zr=W_o_zr,
        W_o_c=W_o_c,
        # contiguous: the walk's matmuls run on [n, 2n] rows (and C needs them so)
        W_q=sp.W_q.reshape(2 * n, n).T.contiguous(),  # [W_zq; W_rq]^T
        W_c=sp.W_cq.reshape(n, n).T.contiguous(),  # W_cq^T
    )


def flat_walk_terms(
    sp: StackedSpatial,
    observed_terms: torch.Tensor,  # [B*K, 3n] from flat_observed_terms
    p_joints: torch.Tensor,  # [B, K, 3]  the current pose, last column of every M_k
    O: torch.Tensor | None,  # [B, K, 3, T1]  co-attention context, or None
    Q0: torch.Tensor,  # [B, 3, T1]
    weights: FlatWeights,
    order: torch.Tensor,  # [S]  the joint order as indices
) -> torch.Tensor:
    """:func:`input_terms` and :func:`walk` for the shared "flatten" reading, on the
    flattened states ``vec(Q)`` [B, n]: each sum of terms one ``addmm``, the walk one
    :func:`~scrnn_lite.fast.walk.flat_walk`. Returns [S, B, 3, T1]."""
    B, K, _ = p_joints.shape
    n = 3 * sp.T1
    pre = torch.addmm(observed_terms, p_joints.reshape(B * K, 3), weights.W_m_last)
    pre_zr, pre_c = pre[:, : 2 * n], pre[:, 2 * n :]  # [BK, 2n], [BK, n]
    if O is not None and weights.W_o_zr is not None:
        O_flat = O.reshape(B * K, n)
        pre_zr = torch.addmm(pre_zr, O_flat, weights.W_o_zr)
        if weights.W_o_c is not None:
            pre_c = torch.addmm(pre_c, O_flat, weights.W_o_c)
    states = flat_walk(
        pre_zr.reshape(B, K, 2 * n), pre_c.reshape(B, K, n), Q0.reshape(B, n),
        weights.W_q, weights.W_c, order,
    )  # fmt: skip
    return states.reshape(len(order), B, 3, sp.T1)


def column_walk(sp: StackedSpatial, pre, order: torch.Tensor, Q0) -> torch.Tensor:
    """:func:`walk` on the last column under a shared column-wise reading: Eq. 17-20 are
    then a GRU on 3-vectors with the column's 3x3 weights, which
    :func:`~scrnn_lite.fast.walk.flat_walk` runs as it runs the "flatten" walk (n = 3).
    ``pre`` [B, K, 3 gates, 3, 1], ``Q0`` [B, 3, 1]; returns [S, B, 3, 1]."""
    B, K = pre.shape[:2]
    W_q, W_cq = sp.W_q, sp.W_cq  # [2 | 1, (T+1,) 3, 3]
    if sp.reading == "per_column":
        W_q, W_cq = W_q[:, -1], W_cq[:, -1]  # the last column's own matrices
    states = flat_walk(
        pre[:, :, :2].reshape(B, K, 6), pre[:, :, 2].reshape(B, K, 3), Q0.reshape(B, 3),
        W_q.reshape(6, 3).T,  # [3, 6]  [W_zq; W_rq]^T
        W_cq.reshape(3, 3).T,  # W_cq^T
        order,
    )  # fmt: skip
    return states.unsqueeze(-1)
