"""A literal, loop-by-loop transcription of SC-RNN's Eq. 5-22, to test the vectorised model.

What it is for. :class:`scrnn_lite.scrnn.SCRNN` computes the model with fused, batched and
hoisted operations (stacked gate weights, one matmul for the state terms, the joint
attention by broadcasting, the co-attention as one batched matmul, a last-column fast path
under the column-wise readings). This module computes the same function the way the
reading notes write it, sharing none of those code paths: one encoder step, one decoding
step, one observed frame ``j`` (Eq. 5-7), one pair of joints ``(k, l)`` (Eq. 13-16) and
one walk step ``s`` (Eq. 17-20) at a time, with the 3 x (T+1) matrices kept as matrices and
the reading of ``spatial_weights`` applied as item 8 states it. It reads the parameters of
a built model, so the two can be compared on the same weights: outputs, attention weights
and, since everything is torch, gradients.

It is deliberately slow (hundreds of tiny operations per decoding step): use it on tiny
configs in tests, never for training. The batch is the only axis it keeps vectorised:
every operation below acts on each sequence separately.

Conventions: ``F`` [B, T, d] holds the observed frames as rows, so ``F[:, j]`` is the
paper's column ``F(:, j)``; joints and frames are 0-based here (the paper counts from 1).
"""

from __future__ import annotations

import torch
from torch import Tensor


def _mv(W: Tensor, x: Tensor) -> Tensor:
    """``W x`` for every sequence of the batch: W [m, n], x [B, n] -> [B, m]."""
    return (W @ x.unsqueeze(-1)).squeeze(-1)


def _softmax(beta: list[Tensor], tau: float) -> list[Tensor]:
    """``softmax(beta, tau)_i = exp(beta_i / tau) / sum_j exp(beta_j / tau)`` on a list of
    [B] scores. The shift by the maximum cancels in the ratio; it only avoids overflow."""
    top = torch.stack(beta).max(0).values.detach()
    e = [torch.exp(b / tau - top / tau) for b in beta]
    total = sum(e)
    return [e_i / total for e_i in e]


# --------------------------------------------------------------------- Eq. 5-7


def skeleton_attention(model, F: Tensor, h_prev: Tensor, use_alpha: bool):
    """Eq. 5-7 with the query ``h_{t'-1}``: ``(alpha^e, F_a columns, h_a)``.

    ``alpha^e`` is a list of T weights [B] (all 1 under "w/o skeleton attention");
    ``F_a(:, j) = alpha^e_j F(:, j)`` [B, d] each; ``h_a = (1/T) sum_j F_a(:, j)`` under
    ``skel_context_norm = "mean_T"``, the plain sum under "none".
    """
    cfg = model.config
    B, T, d = F.shape
    if use_alpha:
        sa = model.skeleton_attention
        U_eh, U_ef, b_e, w_e = sa.U_eh.weight, sa.U_ef.weight, sa.b_e, sa.w_e
        beta = []
        for j in range(T):
            e_j = torch.tanh(_mv(U_eh, h_prev) + _mv(U_ef, F[:, j]) + b_e)  # [B, a_e]  (5)
            beta.append(_mv(w_e[None, :], e_j)[:, 0])  # [B]  w_e^T tanh(...)
        alpha = _softmax(beta, cfg.tau_skel)  # (6)
    else:
        alpha = [F.new_ones(B) for _ in range(T)]  # alpha^e_j = 1 (Sec. 4.3)
    F_a = [alpha[j][:, None] * F[:, j] for j in range(T)]  # (7), T x [B, d]
    h_a = sum(F_a)
    if cfg.skel_context_norm == "mean_T":
        h_a = h_a / T
    return alpha, F_a, h_a


# --------------------------------------------------------------------- Eq. 8-11


def sa_gru(cell, x: Tensor, h: Tensor, h_a: Tensor | None, in_candidate: bool = False) -> Tensor:
    """Eq. 8-11: one SA-GRU update; ``h_a = None`` drops the context terms;
    ``in_candidate`` adds ``W_ca h_a`` inside Eq. 10 (``skel_context_in_candidate``)."""
    z_pre = _mv(cell.W_zx, x) + _mv(cell.W_zh, h) + cell.b_z
    r_pre = _mv(cell.W_rx, x) + _mv(cell.W_rh, h) + cell.b_r
    if h_a is not None:
        z_pre = z_pre + _mv(cell.W_za, h_a)
        r_pre = r_pre + _mv(cell.W_ra, h_a)
    z = torch.sigmoid(z_pre)  # (8)
    r = torch.sigmoid(r_pre)  # (9)
    c_pre = _mv(cell.W_cx, x) + _mv(cell.W_ch.weight, r * h) + cell.b_c
    if h_a is not None and in_candidate:
        c_pre = c_pre + _mv(cell.W_ca, h_a)
    c = torch.tanh(c_pre)  # (10)
    return (1 - z) * h + z * c  # (11)


# --------------------------------------------------------------------- Eq. 13-16


def joint_attention(model, M: list[Tensor], use_alpha: bool) -> list[list[Tensor | None]]:
    """Eq. 13-14: ``alpha[k][l]`` [B] for ``l != k`` (``None`` on the diagonal).

    ``beta_kl = w_c^T tanh(U_cb M_k 1 + U_cm M_l 1 + b_l)`` with ``1`` the all-ones
    (T+1)-vector (divided by T+1 under ``joint_pool = "mean"``), then a softmax over the
    K-1 joints ``l != k``; all ones under "w/o joint attention".
    """
    cfg = model.config
    K = len(M)
    B, _, T1 = M[0].shape
    if not use_alpha:
        return [[None if l == k else M[0].new_ones(B) for l in range(K)] for k in range(K)]
    ja = model.joint_attention
    U_cb, U_cm, b, w_c = ja.U_cb.weight, ja.U_cm.weight, ja.b_c, ja.w_c
    ones = M[0].new_ones(T1)
    pooled = [_mv(M_k, ones.expand(B, T1)) for M_k in M]  # M_k 1, K x [B, 3]
    if cfg.joint_pool == "mean":
        pooled = [m / T1 for m in pooled]
    u = [_mv(U_cb, pooled[k]) for k in range(K)]  # U_cb M_k 1, query joint k
    # U_cm M_l 1 + b_l, key joint l (one shared b under joint_attn_bias = "shared")
    v = [
        _mv(U_cm, pooled[l]) + (b[l] if cfg.joint_attn_bias == "per_joint" else b) for l in range(K)
    ]
    alpha = []
    for k in range(K):
        others = [l for l in range(K) if l != k]
        beta = []
        for l in others:
            e_kl = torch.tanh(u[k] + v[l])  # (13)
            beta.append((w_c * e_kl).sum(-1))  # w_c^T tanh(...), [B]
        weights = _softmax(beta, cfg.tau_joint)  # (14)
        row: list[Tensor | None] = [None] * K
        for l, a in zip(others, weights):
            row[l] = a
        alpha.append(row)
    return alpha


def co_attention(model, F_a: Tensor, F_n: Tensor, alpha: list[list[Tensor | None]]) -> list[Tensor]:
    """Eq. 15-16: ``O_k`` [B, 3, T+1] for every query joint ``k``.

    ``F_co^k(l*, :) = alpha_kl [F_a(l*, 1:T), F^{t'}(l*, end)]`` for ``l != k`` and
    ``O_k(*, :) = 1/(K-1) sum_{l != k} F_co^k(3l+*, :)`` (no 1/(K-1) under
    ``joint_context_norm = "none"``). ``F_a`` [B, d, T], ``F_n`` = F^{t'} [B, d, T+1].
    """
    K = len(alpha)
    # G_l = [F_a(l*, 1:T), F^{t'}(l*, end)] [B, 3, T+1]: joint l's rows before weighting
    G = [
        torch.cat([F_a[:, 3 * l : 3 * l + 3, :], F_n[:, 3 * l : 3 * l + 3, -1:]], -1)
        for l in range(K)
    ]
    O = []
    for k in range(K):
        F_co = {}  # rows of joint l of the k-th co-attention map, [B, 3, T+1] each (15)
        for l in range(K):
            if l == k:
                continue  # the rows of joint k are undefined and unused
            F_co[l] = alpha[k][l][:, None, None] * G[l]
        O_k = sum(F_co.values())  # (16)
        if model.config.joint_context_norm == "mean_K_minus_1":
            O_k = O_k / (K - 1)
        O.append(O_k)
    return O


# --------------------------------------------------------------------- Eq. 17-20


def spatial_product(reading: str, W: Tensor, X: Tensor) -> Tensor:
    """``W X`` for a 3 x (T+1) matrix ``X`` [B, 3, T+1] under a ``spatial_weights`` reading.

    - "flatten": ``vec(X)`` row-major (entry (c, j) at index c (T+1) + j), ``W`` the
      (3(T+1))^2 matrix, the result reshaped back the same way;
    - "left3x3": ``W`` [3, 3] times the matrix ``X``;
    - "per_column": column ``j`` of the result is ``W[j] X(:, j)``, ``W`` [T+1, 3, 3].
    """
    B, _, T1 = X.shape
    if reading == "flatten":
        vec = torch.cat([X[:, c, :] for c in range(3)], dim=-1)  # [B, 3(T+1)]
        y = _mv(W, vec)
        return torch.stack([y[:, c * T1 : (c + 1) * T1] for c in range(3)], dim=1)
    if reading == "left3x3":
        return W @ X
    return torch.stack([_mv(W[j], X[:, :, j]) for j in range(T1)], dim=-1)


def spatial_gru_step(model, k: int, M_k: Tensor, O_k: Tensor | None, Q: Tensor) -> Tensor:
    """Eq. 17-20: one walk step visiting joint ``k``; ``M_k``, ``O_k``, ``Q`` [B, 3, T+1]."""
    cfg = model.config
    sg = model.spatial_gru
    reading = cfg.spatial_weights
    T1 = M_k.shape[-1]

    def weights(lin):  # gates of one SpatialLinear, for joint k under per-joint sharing
        W = lin.weight
        return W[k] if cfg.spatial_weight_sharing == "per_joint" else W

    W_m, W_q, W_cq = weights(sg.W_m), weights(sg.W_q), weights(sg.W_cq)
    W_zm, W_rm, W_cm = W_m[0], W_m[1], W_m[2]
    W_zq, W_rq = W_q[0], W_q[1]

    def bias(g):  # B_z, B_r, B_c: a 3 x (T+1) matrix, or a 3-vector added to every column
        B = sg.B[k] if cfg.spatial_weight_sharing == "per_joint" else sg.B  # joint k's cell
        if cfg.spatial_bias == "matrix":
            return B[g]
        return B[g][:, 0:1].expand(3, T1)

    def P(W, X):
        return spatial_product(reading, W, X)

    z_pre = P(W_zm, M_k) + P(W_zq, Q) + bias(0)
    r_pre = P(W_rm, M_k) + P(W_rq, Q) + bias(1)
    if O_k is not None:
        W_o = weights(sg.W_o)
        z_pre = z_pre + P(W_o[0], O_k)
        r_pre = r_pre + P(W_o[1], O_k)
    Z = torch.sigmoid(z_pre)  # (17)
    R = torch.sigmoid(r_pre)  # (18)
    c_pre = P(W_cm, M_k) + P(W_cq[0], R * Q) + bias(2)
    if O_k is not None and cfg.joint_context_in_candidate:
        c_pre = c_pre + P(weights(sg.W_o)[2], O_k)
    C = torch.tanh(c_pre)  # (19)
    return (1 - Z) * Q + Z * C  # (20)


# --------------------------------------------------------------------- Eq. 21-22


def h_joint_readout(order, Q_steps: list[Tensor], K: int, how: str) -> Tensor:
    """``h^joint = [Q_1(:, end); ...; Q_K(:, end)]`` [B, d], ``Q_k`` the state after the
    last ("last") / first ("first") visit of joint k, or the mean over its visits."""
    parts = []
    for k in range(K):
        visits = [s for s in range(len(order)) if order[s] == k]
        if how == "last":
            Q_k = Q_steps[visits[-1]]
        elif how == "first":
            Q_k = Q_steps[visits[0]]
        else:
            Q_k = sum(Q_steps[s] for s in visits) / len(visits)
        parts.append(Q_k[:, :, -1])  # [B, 3]
    return torch.cat(parts, dim=-1)


def confidence_gate(model, h_joint: Tensor, m_joint: Tensor) -> Tensor:
    """Eq. 22: ``gamma = exp(-rho (f_h - f_m)^2)``, ``f_h = tanh(W_fh h^joint + b_h)``,
    ``f_m = tanh(W_fm m^joint + b_m)``."""
    g = model.gate
    f_h = torch.tanh(_mv(g.W_fh.weight, h_joint) + g.W_fh.bias)
    f_m = torch.tanh(_mv(g.W_fm.weight, m_joint) + g.W_fm.bias)
    rho = g.log_rho.exp() if model.config.rho_learnable else model.config.rho  # rho > 0
    return torch.exp(-rho * (f_h - f_m) ** 2)


# --------------------------------------------------------------------- the model


def encoder(model, F: Tensor, use_alpha_skel: bool, skel_ctx: bool) -> Tensor:
    """``h_0`` [B, H]: from ``h = 0``, one update per frame ``x_1 .. x_{T-1}`` (item 4).

    "tied_context": the decoder's SA-GRU with the skeleton-attention context (query = the
    previous state, keys = all T observed frames); "tied_no_context": the same cell with
    ``h_a = 0``; "separate": the independent plain GRU ``encoder_cell``.
    """
    cfg = model.config
    B, T, d = F.shape
    h = F.new_zeros(B, d if cfg.hidden_reading == "literal" else cfg.hidden_size)
    for t in range(T - 1):
        if cfg.encoder == "separate":
            h = sa_gru(model.encoder_cell, F[:, t], h, None)
        elif cfg.encoder == "tied_no_context" or not skel_ctx:
            h = sa_gru(model.cell, F[:, t], h, None)
        else:
            _, _, h_a = skeleton_attention(model, F, h, use_alpha_skel)
            h = sa_gru(model.cell, F[:, t], h, h_a, cfg.skel_context_in_candidate)
    return h


def oracle_forward(model, F: Tensor, horizon: int, teacher: Tensor | None = None):
    """SC-RNN in its own dims, step by step: ``F`` [B, T, d] -> poses [B, horizon, d].

    ``teacher`` [B, horizon, d]: ground-truth frames fed back instead of the predictions
    (``decoder_feed = "ground_truth"``). Returns ``(poses, record)``, ``record`` a dict of
    per-step lists: ``alpha_skel`` (T' x [B, T]), ``alpha_joint`` (T' x [B, K, K], zero
    diagonal) and ``gamma`` (T' x [B, d]); an attention the ablation removes is ``None``.
    """
    cfg = model.config
    B, T, d = F.shape
    K = d // 3
    use_alpha_skel, use_alpha_joint, skel_ctx, joint_ctx = cfg.attention_flags
    need_skel = skel_ctx or joint_ctx  # alpha^e enters h_a (Eq. 8-9) and F_a (Eq. 15)
    record = {
        "alpha_skel": [] if use_alpha_skel and need_skel else None,
        "alpha_joint": [] if use_alpha_joint and joint_ctx else None,
        "gamma": [],
    }
    varying = model.mapping.varying  # [d] bool; the other dims stay at x_T
    order = model.order

    h = encoder(model, F, use_alpha_skel, skel_ctx)  # h_0
    x_prev = F[:, T - 1]  # x~_0 = x_T
    Q_carry = None
    poses = []
    for n in range(horizon):
        # Eq. 5-7, query h_{n-1}
        alpha_e, F_a_cols, h_a = skeleton_attention(model, F, h, use_alpha_skel)
        # Eq. 8-11
        h = sa_gru(model.cell, x_prev, h, h_a if skel_ctx else None, cfg.skel_context_in_candidate)
        # item 2: p_n = W_p h_n + b_p (h_n itself under "literal")
        if cfg.hidden_reading == "literal":
            p = h
        else:
            p = _mv(model.readout.weight, h) + model.readout.bias
        # Eq. 12: F^{(n)} = [F, p_n], M_k its rows 3k, 3k+1, 3k+2
        F_n = torch.stack([F[:, j] for j in range(T)] + [p], dim=-1)  # [B, d, T+1]
        M = [F_n[:, 3 * k : 3 * k + 3, :] for k in range(K)]
        # Eq. 13-16
        O = [None] * K
        alpha_kl = None
        if joint_ctx:
            alpha_kl = joint_attention(model, M, use_alpha_joint)
            F_a = torch.stack(F_a_cols, dim=-1)  # [B, d, T]
            O = co_attention(model, F_a, F_n, alpha_kl)
        # Eq. 17-20 along the walk
        Q = Q_carry if Q_carry is not None else F.new_zeros(B, 3, T + 1)
        Q_steps = []
        for s in range(len(order)):
            k = order[s]
            Q = spatial_gru_step(model, k, M[k], O[k], Q)
            Q_steps.append(Q)
        if cfg.q0_policy == "carry":
            Q_carry = Q
        # Eq. 21-22
        h_joint = h_joint_readout(order, Q_steps, K, cfg.revisit_readout)
        m_joint = torch.cat([M[k][:, :, -1] for k in range(K)], dim=-1)  # = p_n
        gamma = confidence_gate(model, h_joint, m_joint)
        if cfg.hidden_reading == "readout_split":  # Eq. 21's own read-out
            state_term = _mv(model.readout_out.weight, h) + model.readout_out.bias
        else:
            state_term = p
        x_n = 0.5 * (state_term + gamma * h_joint)  # (21)
        if cfg.residual:
            x_n = x_prev + x_n
        x_n = torch.where(varying, x_n, F[:, T - 1])  # constant dims held at x_T
        poses.append(x_n)

        if record["alpha_skel"] is not None:
            record["alpha_skel"].append(torch.stack(alpha_e, dim=-1))
        if record["alpha_joint"] is not None:
            zero = F.new_zeros(B)
            rows = [
                torch.stack([zero if a is None else a for a in alpha_kl[k]], -1) for k in range(K)
            ]
            record["alpha_joint"].append(torch.stack(rows, dim=1))
        record["gamma"].append(gamma)
        x_prev = teacher[:, n] if teacher is not None else x_n
    return torch.stack(poses, dim=1), record
