"""The self-checks of notebook 03 (the cells: the SA-GRU, Eq. 8-11, and the spatial GRU's
walk, Eq. 17-21), by exercise: 1 :func:`check_sa_gru_step`, 2 :func:`check_spatial_gru_step`,
3 :func:`check_h_joint_of_walk` (its reference :func:`h_joint_from_walk` is what the notebook
uses until the student's is right).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from .answers import Case, CheckResult, _randn, _seeded_module, run_check
from .lesson02_sca_attention import _with_shape_hint


def _sa_gru(cell, x, h, h_a, *, torch_reset=False, swap_z=False, context=True, in_cand=None,
            swap_gates=False, untransposed=False):  # fmt: skip
    """Eq. 8-11 written out, with the switches that make the usual mistakes. ``in_cand``
    names the weight ("W_za" or "W_ra") that brings h_a into the candidate; with
    ``untransposed`` the square [H, H] weights act as ``h @ W`` (no shape error)."""

    def sq(W):
        return W if untransposed else W.T

    a = h_a if context else torch.zeros_like(h_a)
    z = torch.sigmoid(x @ cell.W_zx.T + h @ sq(cell.W_zh) + a @ cell.W_za.T + cell.b_z)
    r = torch.sigmoid(x @ cell.W_rx.T + h @ sq(cell.W_rh) + a @ cell.W_ra.T + cell.b_r)
    if swap_gates:
        z, r = r, z
    reset = r * (h @ sq(cell.W_ch)) if torch_reset else (r * h) @ sq(cell.W_ch)
    c_in = x @ cell.W_cx.T + reset + cell.b_c
    c = torch.tanh(c_in + h_a @ getattr(cell, in_cand).T if in_cand else c_in)
    return z * h + (1 - z) * c if swap_z else (1 - z) * h + z * c


def check_sa_gru_step(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(cell, x, h, h_a)`` -> ``h'`` [B, H], Eq. 8-11, for a
    :class:`~scrnn_lite.cells.SAGRUCell` ``cell`` (``W_zx, W_zh, W_za, b_z, ...``), the
    input ``x`` [B, d], the state ``h`` [B, H] and the context ``h_a`` [B, d], against
    ``cell(x, h, h_a)``."""
    from ..cells import SAGRUCell

    def cell(d, H, seed):
        return _seeded_module(lambda: SAGRUCell(d, H), seed)

    def inputs(B, d, H, seed):
        return (
            _randn(B, d, seed=seed),
            _randn(B, H, seed=seed + 1, scale=0.5),
            _randn(B, d, seed=seed + 2),
        )

    cases = [
        Case((cell(6, 5, 40), *inputs(2, 6, 5, 41)), "d = 6, H = 5, a batch of 2"),
        Case((cell(9, 16, 44), *inputs(3, 9, 16, 45)), "d = 9, H = 16, a batch of 3"),
    ]
    mistakes = [
        ("Eq. 10 resets the state before W_ch: W_ch (r * h), not r * (W_ch h) as "
         "torch.nn.GRUCell does", lambda c, x, h, a: _sa_gru(c, x, h, a, torch_reset=True)),
        ("Eq. 11 is h' = (1 - z) * h + z * c: z weighs the candidate (torch.nn.GRUCell has "
         "it the other way round)", lambda c, x, h, a: _sa_gru(c, x, h, a, swap_z=True)),
        ("h_a enters both gates: W_za h_a in z (Eq. 8) and W_ra h_a in r (Eq. 9)",
         lambda c, x, h, a: _sa_gru(c, x, h, a, context=False)),
        *(("h_a enters the gates only, not the candidate c (Eq. 10)",
           lambda c, x, h, a, w=w: _sa_gru(c, x, h, a, in_cand=w)) for w in ("W_za", "W_ra")),
        ("the update gate z (Eq. 8) uses W_zx, W_zh, W_za, b_z and the reset gate r (Eq. 9) "
         "W_rx, W_rh, W_ra, b_r: yours has the two swapped",
         lambda c, x, h, a: _sa_gru(c, x, h, a, swap_gates=True)),
        ("a weight W [H, H] maps the row vectors h [B, H] as h @ W.T; W_zh, W_rh and W_ch are "
         "square, so h @ W runs without a shape error but is W^T h",
         lambda c, x, h, a: _sa_gru(c, x, h, a, untransposed=True)),
    ]  # fmt: skip
    return _with_shape_hint("sa_gru_step", cases, lambda: run_check(
        "sa_gru_step", fn, cases, lambda c, x, h, a: c(x, h, a), mistakes=mistakes, rtol=1e-9,
        atol=1e-12))  # fmt: skip


def _vec_product(W, X, column_major=False, untransposed=False):
    """``W vec(X)`` reshaped back; row-major (the kit's vec) or column-major; with
    ``untransposed``, ``W^T vec(X)`` (``X.flatten(1) @ W``)."""
    if untransposed:
        return (X.flatten(1) @ W).view_as(X)
    if not column_major:
        return (X.flatten(1) @ W.T).view_as(X)
    Xt = X.transpose(1, 2)  # [B, T+1, 3]
    return (Xt.flatten(1) @ W.T).view_as(Xt).transpose(1, 2)


def _spatial_flat(cell, M, O, Q, *, column_major=False, torch_reset=False, swap_z=False,
                  context=True, swap_gates=False, untransposed=False, o_in_cand=None):  # fmt: skip
    """Eq. 17-20 under "flatten" written out, with the switches of the usual mistakes.
    ``o_in_cand`` brings O into the candidate: through "W_zo" or "W_ro", or "plain" (O
    itself)."""

    def P(W, X):
        return _vec_product(W, X, column_major, untransposed)

    Oc = O if context else torch.zeros_like(O)
    Z = torch.sigmoid(P(cell.W_zm, M) + P(cell.W_zq, Q) + P(cell.W_zo, Oc) + cell.B_z)
    R = torch.sigmoid(P(cell.W_rm, M) + P(cell.W_rq, Q) + P(cell.W_ro, Oc) + cell.B_r)
    if swap_gates:
        Z, R = R, Z
    reset = R * P(cell.W_cq, Q) if torch_reset else P(cell.W_cq, R * Q)
    C_in = P(cell.W_cm, M) + reset + cell.B_c
    if o_in_cand is not None:
        C_in = C_in + (O if o_in_cand == "plain" else P(getattr(cell, o_in_cand), O))
    C = torch.tanh(C_in)
    return Z * Q + (1 - Z) * C if swap_z else (1 - Z) * Q + Z * C


def check_spatial_gru_step(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(cell, M_k, O_k, Q)`` -> ``Q_s`` [B, 3, T+1], Eq. 17-20 under
    the "flatten" reading (``vec`` row-major), for a
    :class:`~scrnn_lite.cells.SpatialGRUCell` ``cell`` (``W_zm, W_zq, W_zo, B_z, ...``:
    weights [3(T+1), 3(T+1)], biases [3, T+1]) and ``M_k``, ``O_k``, ``Q`` [B, 3, T+1],
    against ``cell(M_k, O_k, Q)``."""
    from ..cells import SpatialGRUCell

    def cell(T1, seed):
        return _seeded_module(lambda: SpatialGRUCell(T1, "flatten", "matrix", True, False), seed)

    def inputs(B, T1, seed):
        return tuple(_randn(B, 3, T1, seed=seed + i) for i in range(3))

    cases = [
        Case((cell(4, 50), *inputs(2, 4, 51)), "T + 1 = 4 columns, a batch of 2"),
        Case((cell(2, 54), *inputs(1, 2, 55)), "T + 1 = 2 columns, a batch of 1"),
        Case((cell(51, 58), *inputs(2, 51, 59)), "T + 1 = 51 columns, a batch of 2"),
    ]
    mistakes = [
        ("vec is row-major here: entry (c, j) of a 3 x (T+1) matrix is element c (T+1) + j "
         "of the vector, as X.flatten(1) gives; X.transpose(1, 2).flatten(1) is column-major",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, column_major=True)),
        ("Eq. 19 resets the state before W_cq: W_cq vec(R * Q), not R * (W_cq vec(Q))",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, torch_reset=True)),
        ("Eq. 20 is Q_s = (1 - Z) * Q_{s-1} + Z * C: Z weighs the candidate",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, swap_z=True)),
        ("O_k enters both gates: W_zo in Z (Eq. 17) and W_ro in R (Eq. 18)",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, context=False)),
        ("the update gate Z (Eq. 17) uses W_zm, W_zq, W_zo, B_z and the reset gate R (Eq. 18) "
         "W_rm, W_rq, W_ro, B_r: yours has the two swapped",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, swap_gates=True)),
        ("W vec(X) on the row vectors X.flatten(1) is X.flatten(1) @ W.T; the weights are "
         "square [3(T+1), 3(T+1)], so @ W runs without a shape error but is W^T vec(X)",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, untransposed=True)),
    ]  # fmt: skip
    o_in_candidate = "O_k enters the gates only, not the candidate C (Eq. 19 has W_cm and W_cq)"
    mistakes += [(o_in_candidate, lambda c, M, O, Q, how=how: _spatial_flat(c, M, O, Q,
                                                                           o_in_cand=how))
                 for how in ("W_zo", "W_ro", "plain")]  # fmt: skip
    return run_check("spatial_gru_step", fn, cases, lambda c, M, O, Q: c(M, O, Q),
                     mistakes=mistakes, rtol=1e-9, atol=1e-12)  # fmt: skip


def h_joint_from_walk(states, order, K: int, how: str = "last") -> torch.Tensor:
    """``h^joint`` [B, 3K] (Eq. 21) from the walk's states ``[Q_1, ..., Q_S]`` (each
    [B, 3, T+1]) along ``order`` (0-based joints) of ``K`` joints: joint by joint, the
    last column of the state of its last visit (``how``: a ``revisit_readout``, item 8).
    The reference of notebook 03's exercise, and what the lesson uses until the
    student's version is right."""
    from ..cells import h_joint_of, visit_readout_index

    return h_joint_of(list(states), visit_readout_index(tuple(order), K, how))


def check_h_joint_of_walk(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(states, order, K)`` -> ``h^joint`` [B, 3K] (Eq. 21): for each
    joint k = 0..K-1, the last column of the walk state right after the joint's last
    visit, stacked joint by joint. ``states`` is the walk's list ``[Q_1, ..., Q_S]``
    (each [B, 3, T+1]), ``order`` its 0-based joints. Against
    :func:`scrnn_lite.cells.h_joint_of` with ``revisit_readout = "last"``."""
    from data_tools.skeleton import joint_order

    def walk(order, B, T1, seed):
        return [_randn(B, 3, T1, seed=seed + s) for s in range(len(order))]

    traveling, ids, small = joint_order("traveling"), joint_order("id"), (0, 1, 0, 2, 1)
    cases = [
        Case(
            (walk(traveling, 2, 4, 60), traveling, 17),
            "the traveling order (33 steps, 17 joints), T + 1 = 4",
        ),
        Case((walk(ids, 1, 3, 100), ids, 17), "the id order (17 steps), T + 1 = 3"),
        Case((walk(small, 2, 2, 130), small, 3), "the order (0, 1, 0, 2, 1) of 3 joints"),
    ]

    def last_visits(order, K):
        return [max(s for s, k in enumerate(order) if k == j) for j in range(K)]

    def last_row(states, order, K):
        return torch.cat([states[s][:, -1, :] for s in last_visits(order, K)], -1)

    def first_column(states, order, K):
        return torch.cat([states[s][:, :, 0] for s in last_visits(order, K)], -1)

    def before_the_visit(states, order, K):
        # states[s] is Q_{s+1}, the state the visit of step s leaves; states[s - 1] is the
        # one it found
        return torch.cat([states[s - 1][:, :, -1] for s in last_visits(order, K)], -1)

    def by_first_visit(states, order, K):
        # a dict keeps its keys in the order they first came: the walk's order
        last = {k: s for s, k in enumerate(order)}
        return torch.cat([states[s][:, :, -1] for s in last.values()], -1)

    def by_last_visit(states, order, K):
        return torch.cat([states[s][:, :, -1] for s in sorted(last_visits(order, K))], -1)

    walk_order = ("stack the joints in joint order, k = 0, 1, ..., K-1 (joint k's three values "
                  "at 3k .. 3k+2), not in the order the walk visits them")  # fmt: skip

    mistakes = [
        ("Eq. 21 reads each joint's state right after its last visit (a joint is visited "
         "up to five times)", lambda st, o, K: h_joint_from_walk(st, o, K, "first")),
        ("take the state right after the joint's last visit, not the mean over its visits",
         lambda st, o, K: h_joint_from_walk(st, o, K, "mean")),
        ("each joint has its own state, the one right after the walk last visited it, not "
         "the walk's final state", lambda st, o, K: torch.cat([st[-1][:, :, -1]] * K, -1)),
        ("Q_k(:, end) is the last column of the 3 x (T+1) state, Q[:, :, -1] (three values)",
         last_row),
        ("Q_k(:, end) is the last column, Q[:, :, -1], the column of the current pose; "
         "Q[:, :, 0] is the first, the oldest observed frame", first_column),
        ("states[s] is the state the visit of step s leaves (states = [Q_1, ..., Q_S]); "
         "states[s - 1] is the one it found, from before the visit", before_the_visit),
        (walk_order, by_first_visit),
        (walk_order, by_last_visit),
    ]  # fmt: skip
    return run_check("h_joint_of_walk", fn, cases, h_joint_from_walk, mistakes=mistakes,
                     rtol=1e-12, atol=1e-12)  # fmt: skip
