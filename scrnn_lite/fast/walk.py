"""Fast recurrences: the same numbers as plain autograd loops (the tests check outputs
and gradients against the reference model), with the work done in a different order.

1. :class:`FlatWalk`: the spatial GRU's walk (Eq. 17-20, "flatten" reading, shared
weights) with a hand-written backward pass.
2. :class:`SharedWeight` (with :class:`DeferredWeight`): a weight shared by every step of a
recurrence (the SA-GRU's ``W_zh, W_rh, U_eh``, ``W_ch`` and ``W_a``) whose gradient is computed
once, after the backward pass has gone through all steps.

Why 1. The walk is sequential (33 steps per predicted frame) and its matmuls are small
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

``C`` is computed as ``2 sigmoid(2 c) - 1`` (:func:`tanh_of_addmm`): the same number, at a
third of the cost of PyTorch's CPU ``tanh`` at this size.
"""

from __future__ import annotations

import torch

from . import native, native_train


def tanh_of_addmm(c_in, X, W, minus_one, out=None):
    """``tanh(c_in + X W)`` as ``2 sigmoid(2 c_in + 2 X W) - 1``: the doubling is the
    matmul's own ``alpha`` and ``beta``, the rest one in-place ``add`` (``minus_one``, a
    0-d tensor: a Python -1 costs a conversion per call). PyTorch's CPU ``tanh`` costs
    several times its ``sigmoid`` (29 against 6 us on [32, 153])."""
    s = torch.sigmoid(torch.addmm(c_in, X, W, beta=2, alpha=2), out=out)
    return torch.add(minus_one, s, alpha=2, out=s)


class FlatWalk(torch.autograd.Function):
    """``states = FlatWalk.apply(pre_zr, pre_c, Q0, W_q, W_c, order)``.

    pre_zr [B, K, 2n], pre_c [B, K, n]: the walk's inputs per joint (everything but the
    ``Q`` terms); Q0 [B, n]; W_q [n, 2n] = ``[W_zq; W_rq]^T``; W_c [n, n] = ``W_cq^T``;
    ``order`` a LongTensor [S] of joints. Returns every state, [S, B, n].
    """

    @staticmethod
    def forward(ctx, pre_zr, pre_c, Q0, W_q, W_c, order):
        ctx.K = pre_zr.shape[1]
        ctx.native = native_train.usable(pre_zr, pre_c, Q0, W_q, W_c)
        run = native_train.forward if ctx.native else FlatWalk._forward_loop
        states, ZR, C = run(pre_zr, pre_c, Q0, W_q, W_c, order)
        ctx.save_for_backward(Q0, W_q, W_c, order, states, ZR, C)
        return states

    @staticmethod
    def _forward_loop(pre_zr, pre_c, Q0, W_q, W_c, order):
        """The forward pass in PyTorch: every state [S, B, n], and ``ZR = sigma(a_s)``
        [S, B, 2n] and ``C`` [S, B, n] for the backward pass."""
        S, (B, n) = order.shape[0], Q0.shape
        zr_pre = pre_zr.index_select(1, order).transpose(0, 1)  # [S, B, 2n]
        c_pre = pre_c.index_select(1, order).transpose(0, 1)  # [S, B, n]
        states = Q0.new_empty(S, B, n)  # Q_1 .. Q_S
        ZR = Q0.new_empty(S, B, 2 * n)  # sigma(a_s) = [Z_s, R_s]
        C = Q0.new_empty(S, B, n)  # C_s
        # per-step views made once (indexing inside the loop costs an operation each time)
        steps = zip(zr_pre.unbind(0), c_pre.unbind(0), ZR.unbind(0), ZR[..., :n].unbind(0),
                    ZR[..., n:].unbind(0), C.unbind(0), states.unbind(0))  # fmt: skip
        Q, minus_one = Q0, Q0.new_tensor(-1.0)
        for a, c_in, zr, Z, R, c, q in steps:
            torch.sigmoid(torch.addmm(a, Q, W_q), out=zr)
            tanh_of_addmm(c_in, R * Q, W_c, minus_one, out=c)
            Q = torch.lerp(Q, c, Z, out=q)  # (1 - Z) * Q + Z * C
        return states, ZR, C

    @staticmethod
    def backward(ctx, g_states):
        Q0, W_q, W_c, order, states, ZR, C = ctx.saved_tensors
        S, B, n = states.shape
        prev = torch.cat([Q0[None], states[:-1]])  # Q_{s-1} for every step, [S, B, n]
        if ctx.native:  # the sequential part in C
            d_a, d_c, g = native_train.backward(Q0, W_q, W_c, states, ZR, C, g_states)
        else:
            d_a, d_c, g = FlatWalk._state_chain(Q0, W_q, W_c, prev, ZR, C, g_states)
        R = ZR[..., n:]
        RQ = R * prev
        d_Wq = prev.reshape(S * B, n).T @ d_a.reshape(S * B, 2 * n)
        d_Wc = RQ.reshape(S * B, n).T @ d_c.reshape(S * B, n)
        K = ctx.K
        d_pre_zr = g.new_zeros(K, B, 2 * n).index_add_(0, order, d_a).transpose(0, 1)
        d_pre_c = g.new_zeros(K, B, n).index_add_(0, order, d_c).transpose(0, 1)
        return d_pre_zr, d_pre_c, g, d_Wq, d_Wc, None

    @staticmethod
    def _state_chain(Q0, W_q, W_c, prev, ZR, C, g_states):
        """The sequential part of the backward pass in PyTorch: ``d_a`` [S, B, 2n], ``d_c``
        [S, B, n] and the gradient of ``Q0``."""
        n = Q0.shape[1]
        Z, R = ZR[..., :n], ZR[..., n:]
        dsig = ZR * (1 - ZR)  # sigma'(a_s)
        # everything that does not depend on the incoming gradient, for all steps at once
        dc_by_g = Z * (1 - C * C)  # dc = g * this
        dz_by_g = (C - prev) * dsig[..., :n]  # da_z = g * this
        dr_by_dRQ = prev * dsig[..., n:]  # da_r = d(RQ) * this
        carry = 1 - Z  # dQ_{s-1} = g * this + ...
        d_a = torch.empty_like(ZR)  # [S, B, 2n]
        d_c = torch.empty_like(C)  # [S, B, n]
        W_qT, W_cT = W_q.T, W_c.T
        steps = zip(g_states.unbind(0), dc_by_g.unbind(0), dz_by_g.unbind(0),
                    dr_by_dRQ.unbind(0), carry.unbind(0), R.unbind(0), d_a.unbind(0),
                    d_a[..., :n].unbind(0), d_a[..., n:].unbind(0), d_c.unbind(0))  # fmt: skip
        g = torch.zeros_like(Q0)
        for g_out, dc_g, dz_g, dr_dRQ, carry_s, R_s, da, da_z, da_r, dc in reversed(list(steps)):
            g = g + g_out  # total gradient of Q_s
            torch.mul(g, dc_g, out=dc)
            dRQ = dc @ W_cT
            torch.mul(g, dz_g, out=da_z)
            torch.mul(dRQ, dr_dRQ, out=da_r)
            g = torch.addmm(torch.addcmul(g * carry_s, dRQ, R_s), da, W_qT)
        return d_a, d_c, g


def flat_walk(pre_zr, pre_c, Q0, W_q, W_c, order: torch.Tensor) -> torch.Tensor:
    """:class:`FlatWalk` when a backward pass is needed; else the same loop without keeping
    anything for it (inference), in C for a few sequences on the CPU
    (:mod:`scrnn_lite.fast.native`)."""
    needs_grad = torch.is_grad_enabled() and any(
        t.requires_grad for t in (pre_zr, pre_c, Q0, W_q, W_c)
    )
    if needs_grad:
        return FlatWalk.apply(pre_zr, pre_c, Q0, W_q, W_c, order)
    if native.usable(pre_zr, pre_c, Q0, W_q, W_c):  # a few sequences: the whole walk in C
        return native.walk(pre_zr, pre_c, Q0, W_q, W_c, order)
    n = Q0.shape[1]
    zr_pre = pre_zr.index_select(1, order).unbind(1)  # S x [B, 2n]
    c_pre = pre_c.index_select(1, order).unbind(1)  # S x [B, n]
    states, Q, minus_one = [], Q0, Q0.new_tensor(-1.0)
    for a, c in zip(zr_pre, c_pre):
        zr = torch.sigmoid(torch.addmm(a, Q, W_q))
        Z, R = zr[:, :n], zr[:, n:]
        Q = torch.lerp(Q, tanh_of_addmm(c, R * Q, W_c, minus_one), Z)
        states.append(Q)
    return torch.stack(states)


class _Deferred:
    """What the steps of one forward pass leave for the weight gradient: inputs and
    output gradients, one pair per use."""

    def __init__(self):
        self.inputs: list[torch.Tensor] = []
        self.grads: list[torch.Tensor] = []


class DeferredWeight(torch.autograd.Function):
    """``W_used, store = DeferredWeight.apply(W)``-style alias of a shared weight.

    Why 2. Under autograd, each step ``y_t = x_t W^T`` of a recurrence adds its own
    ``dy_t^T x_t`` (a matmul with an inner size of only B) into the weight's gradient:
    75 full-size gradient tensors per training step for a 1024-unit GRU. Here the steps
    (:class:`SharedWeight` calls) only hand back ``dx_t`` and keep ``(x_t, dy_t)``; this node
    runs after all of them (autograd runs a node once every use of its output is done)
    and computes ``dW = [dy_1; ...; dy_n]^T [x_1; ...; x_n]``: one large matmul.
    """

    @staticmethod
    def forward(ctx, W, store: _Deferred):
        ctx.store = store
        return W.view_as(W)

    @staticmethod
    def backward(ctx, g):
        store = ctx.store
        dW = torch.cat(store.grads).T @ torch.cat(store.inputs)  # [out, N] @ [N, in]
        store.inputs, store.grads = [], []
        return dW + g, None


class _DeferredLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, W, store: _Deferred):
        ctx.save_for_backward(x, W)
        ctx.store = store
        return x @ W.T

    @staticmethod
    def backward(ctx, dy):
        x, W = ctx.saved_tensors
        ctx.store.inputs.append(x)
        ctx.store.grads.append(dy)
        return dy @ W, None, None  # the weight's gradient comes from DeferredWeight


class SharedWeight:
    """A weight used by every step of a recurrence: ``lin = SharedWeight(W)``, then
    ``lin(x)`` is ``x @ W^T`` with the weight gradient deferred (see :class:`DeferredWeight`).
    Outside autograd (no_grad, or W without gradient) it is a plain matmul."""

    def __init__(self, W: torch.Tensor):
        self.deferred = torch.is_grad_enabled() and W.requires_grad
        if self.deferred:
            self.store = _Deferred()
            self.W = DeferredWeight.apply(W, self.store)
        else:
            self.W = W

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.deferred:
            return _DeferredLinear.apply(x, self.W, self.store)
        return torch.nn.functional.linear(x, self.W)  # x W^T in one operation
