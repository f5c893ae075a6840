"""The spatial GRU's walk (Eq. 17-20, "flatten" reading, shared weights) with a hand-written
backward pass. Same numbers as the plain autograd loop of :meth:`SpatialGRU.step`; only
the order of the work differs.

Why. The walk is sequential (33 steps per predicted frame) and its matmuls are small
([B, 3(T+1)] x [3(T+1), 6(T+1)]). Under autograd, every step also accumulates its own
weight gradients, ``Q_{s-1}^T dA_s``: 66 tiny matmuls per frame. Here the backward pass
runs the sequential chain for the state gradient only, and computes the weight gradients
once per walk, as one matmul over all steps stacked: ``dW_q = sum_s Q_{s-1}^T dA_s =
[Q_0; ...; Q_{S-1}]^T [dA_1; ...; dA_S]``.

With ``a_s = pre_zr[k_s] + Q_{s-1} W_q`` and ``Z, R = sigma(a_s)``,
``C = tanh(pre_c[k_s] + (R * Q_{s-1}) W_c)``, ``Q_s = Q_{s-1} + Z (C - Q_{s-1})``:

    dZ = g (C - Q_{s-1}),  dC = g Z,  dc = dC (1 - C^2),  d(RQ) = dc W_c^T,
    dR = d(RQ) Q_{s-1},    da = [dZ, dR] sigma'(a),
    dQ_{s-1} = g (1 - Z) + d(RQ) R + da W_q^T  (+ the output gradient of step s-1).
"""

from __future__ import annotations

import torch


class FlatWalk(torch.autograd.Function):
    """``states = FlatWalk.apply(pre_zr, pre_c, Q0, W_q, W_c, order)``.

    pre_zr [B, K, 2n], pre_c [B, K, n]: the walk's inputs per joint (everything but the
    ``Q`` terms); Q0 [B, n]; W_q [n, 2n] = ``[W_zq; W_rq]^T``; W_c [n, n] = ``W_cq^T``;
    ``order`` a LongTensor [S] of joints. Returns every state, [S, B, n].
    """

    @staticmethod
    def forward(ctx, pre_zr, pre_c, Q0, W_q, W_c, order):
        S = order.shape[0]
        n = Q0.shape[1]
        zr_pre = pre_zr.index_select(1, order).transpose(0, 1)  # [S, B, 2n]
        c_pre = pre_c.index_select(1, order).transpose(0, 1)  # [S, B, n]
        states = Q0.new_empty(S, *Q0.shape)
        ZR = Q0.new_empty(S, Q0.shape[0], 2 * n)
        C = Q0.new_empty(S, *Q0.shape)
        Q = Q0
        for s in range(S):
            zr = torch.sigmoid(torch.addmm(zr_pre[s], Q, W_q))
            Z, R = zr[:, :n], zr[:, n:]
            c = torch.tanh(torch.addmm(c_pre[s], R * Q, W_c))
            Q = torch.lerp(Q, c, Z)
            states[s], ZR[s], C[s] = Q, zr, c
        ctx.save_for_backward(Q0, W_q, W_c, order, states, ZR, C)
        ctx.K = pre_zr.shape[1]
        return states

    @staticmethod
    def backward(ctx, g_states):
        Q0, W_q, W_c, order, states, ZR, C = ctx.saved_tensors
        S, B, n = states.shape
        prev = torch.cat([Q0[None], states[:-1]])  # Q_{s-1} for every step, [S, B, n]
        d_a = torch.empty_like(ZR)  # [S, B, 2n]
        d_c = torch.empty_like(C)  # [S, B, n]
        W_qT, W_cT = W_q.T, W_c.T
        g = torch.zeros_like(Q0)
        for s in range(S - 1, -1, -1):
            g = g + g_states[s]  # total gradient of Q_s
            Q, zr, c = prev[s], ZR[s], C[s]
            Z, R = zr[:, :n], zr[:, n:]
            dc = g * Z * (1 - c * c)
            dRQ = dc @ W_cT
            da = torch.cat([g * (c - Q), dRQ * Q], dim=1) * zr * (1 - zr)
            g = torch.addmm(g * (1 - Z) + dRQ * R, da, W_qT)
            d_a[s], d_c[s] = da, dc
        RQ = ZR[:, :, n:] * prev
        d_Wq = prev.reshape(S * B, n).T @ d_a.reshape(S * B, 2 * n)
        d_Wc = RQ.reshape(S * B, n).T @ d_c.reshape(S * B, n)
        K = ctx.K
        d_pre_zr = g.new_zeros(K, B, 2 * n).index_add_(0, order, d_a).transpose(0, 1)
        d_pre_c = g.new_zeros(K, B, n).index_add_(0, order, d_c).transpose(0, 1)
        return d_pre_zr, d_pre_c, g, d_Wq, d_Wc, None
