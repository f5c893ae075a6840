"""The recurrent cells of SC-RNN: the SA-GRU (Eq. 8-11), the spatial GRU (Eq. 17-20) and
the spatial confidence gate (Eq. 22).

Both GRUs are written by hand: the paper's reset gate multiplies the state *before*
``W_ch`` and ``z`` weights the candidate, unlike ``torch.nn.GRUCell``.

Weights of the gates are stored stacked (``[z; r; c]``) so that one matmul serves all
gates; the properties ``W_zx``, ``W_rx`` ... give the paper's individual matrices.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn


def _uniform(shape, fan_in: int) -> nn.Parameter:
    """PyTorch's default init, uniform in +-1/sqrt(fan_in) (reading notes, item 11)."""
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter(torch.empty(shape).uniform_(-bound, bound))


class SAGRUCell(nn.Module):
    """Eq. 8-11, the skeleton-attention GRU.

    ``z = sigma(W_zx x + W_zh h + W_za h_a + b_z)``,
    ``r = sigma(W_rx x + W_rh h + W_ra h_a + b_r)``,
    ``c = tanh(W_cx x + W_ch (r * h) + b_c)`` (``+ W_ca h_a`` if ``context_in_candidate``),
    ``h' = (1 - z) * h + z * c``.

    With ``context = False`` the ``W_*a`` terms do not exist (a plain GRU of the same form:
    the "w/o SCA" ablation and the "separate" encoder).
    """

    def __init__(self, d: int, H: int, context: bool = True, context_in_candidate: bool = False):
        super().__init__()
        self.d, self.H = d, H
        self.W_x = nn.Linear(d, 3 * H)  # rows [W_zx; W_rx; W_cx], bias [b_z; b_r; b_c]
        self.W_h = nn.Linear(H, 2 * H, bias=False)  # rows [W_zh; W_rh]
        self.W_ch = nn.Linear(H, H, bias=False)
        self.context = context
        self.context_in_candidate = context and context_in_candidate
        n_ctx = 3 if self.context_in_candidate else 2
        self.W_a = nn.Linear(d, n_ctx * H, bias=False) if context else None  # [W_za; W_ra(; W_ca)]

    # the paper's matrices, for reading and for the oracle
    W_zx = property(lambda s: s.W_x.weight[: s.H])
    W_rx = property(lambda s: s.W_x.weight[s.H : 2 * s.H])
    W_cx = property(lambda s: s.W_x.weight[2 * s.H :])
    b_z = property(lambda s: s.W_x.bias[: s.H])
    b_r = property(lambda s: s.W_x.bias[s.H : 2 * s.H])
    b_c = property(lambda s: s.W_x.bias[2 * s.H :])
    W_zh = property(lambda s: s.W_h.weight[: s.H])
    W_rh = property(lambda s: s.W_h.weight[s.H :])
    W_za = property(lambda s: s.W_a.weight[: s.H])
    W_ra = property(lambda s: s.W_a.weight[s.H : 2 * s.H])
    W_ca = property(lambda s: s.W_a.weight[2 * s.H :])

    def input_terms(self, x: torch.Tensor) -> torch.Tensor:
        """``[W_zx x + b_z, W_rx x + b_r, W_cx x + b_c]`` for any frames: [..., d] -> [..., 3H].

        It does not depend on the recurrence: the encoder computes it for all frames at once.
        """
        return self.W_x(x)

    def context_terms(self, h_a: torch.Tensor) -> torch.Tensor:
        """``[W_za h_a, W_ra h_a(, W_ca h_a)]``: [B, d] -> [B, 2H or 3H]."""
        return self.W_a(h_a)

    def step(
        self,
        gx: torch.Tensor,  # [B, 3H] input terms
        h: torch.Tensor,  # [B, H] previous state
        gh: torch.Tensor,  # [B, 2H] [W_zh h; W_rh h]
        ga: torch.Tensor | None,  # [B, 2H | 3H] context terms, or None
        W_ch=None,  # callable x -> W_ch x (a shared weight with deferred gradient), or None
    ) -> torch.Tensor:
        """One update, Eq. 8-11, from precomputed terms; returns ``h'`` [B, H]."""
        H = self.H
        zr = gx[:, : 2 * H] + gh
        if ga is not None:
            zr = zr + ga[:, : 2 * H]
        z, r = torch.sigmoid(zr).chunk(2, dim=-1)
        c_in = gx[:, 2 * H :]
        if ga is not None and self.context_in_candidate:
            c_in = c_in + ga[:, 2 * H :]
        if W_ch is None:
            c = torch.tanh(torch.addmm(c_in, r * h, self.W_ch.weight.T))
        else:
            c = torch.tanh(c_in + W_ch(r * h))
        return torch.lerp(h, c, z)  # (1 - z) * h + z * c

    def forward(self, x, h, h_a=None):
        """Eq. 8-11 in one call: ``x`` [B, d], ``h`` [B, H], ``h_a`` [B, d] or None."""
        ga = self.context_terms(h_a) if (self.context and h_a is not None) else None
        return self.step(self.input_terms(x), h, self.W_h(h), ga)


class SpatialLinear(nn.Module):
    """A linear map on a joint's ``3 x (T+1)`` matrix, for ``n_gates`` gates at once.

    The reading of the spatial GRU's products ``W X`` (reading notes, item 8):

    - ``"flatten"`` (default): ``X`` read as ``vec(X)`` in R^{3(T+1)} (row-major: entry
      ``(c, j)`` at ``c (T+1) + j``) and ``W`` in R^{3(T+1) x 3(T+1)}; every column mixes
      into every other, so the history reaches the last column;
    - ``"left3x3"`` (literal): ``W`` in R^{3x3} multiplying from the left, column by column;
    - ``"per_column"``: an untied 3x3 matrix for each column ``j``.

    ``n_joints`` given: one map per joint (``spatial_weight_sharing = "per_joint"``).
    Input ``X`` [..., 3, T+1] -> output [..., n_gates, 3, T+1].
    """

    def __init__(self, reading: str, n_columns: int, n_gates: int, n_joints: int | None = None):
        super().__init__()
        self.reading, self.T1, self.n_gates = reading, n_columns, n_gates
        n = 3 * n_columns
        lead = (n_joints,) if n_joints else ()
        if reading == "flatten":
            self.weight = _uniform((*lead, n_gates, n, n), n)  # [(K,) G, out, in]
        elif reading == "left3x3":
            self.weight = _uniform((*lead, n_gates, 3, 3), 3)
        else:
            self.weight = _uniform((*lead, n_gates, n_columns, 3, 3), 3)
        self.per_joint = n_joints is not None

    def _weight(self, joint, columns: slice | None):
        W = self.weight if joint is None else self.weight[joint]
        if self.reading == "per_column" and columns is not None:
            W = W[..., columns, :, :]
        return W

    def forward(
        self, X: torch.Tensor, joint: int | None = None, columns: slice | None = None
    ) -> torch.Tensor:
        """Apply to ``X`` [B, 3, T+1] (one joint, ``joint`` its id when per-joint) or to
        ``X`` [B, K, 3, T+1] (all joints; per-joint maps pair joint ``k`` with map ``k``).

        ``columns`` restricts a column-wise reading to those columns of ``X`` (fast path).
        """
        W = self._weight(joint, columns)
        all_joints = X.dim() == 4
        if self.reading == "flatten":
            flat = X.flatten(-2)  # [..., n]
            if self.per_joint and all_joints:
                out = torch.einsum("bkm,kgnm->bkgn", flat, W)
            else:
                G, n = W.shape[-3], W.shape[-2]
                out = (flat @ W.reshape(G * n, -1).T).unflatten(-1, (G, n))
            return out.unflatten(-1, (3, X.shape[-1]))
        stacked = self.per_joint and all_joints  # W [K, ...] paired with X [B, K, ...]
        if self.reading == "left3x3":
            eq = "kgac,nkcj->nkgaj" if stacked else "gac,...cj->...gaj"
        else:
            eq = "kgjac,nkcj->nkgaj" if stacked else "gjac,...cj->...gaj"
        return torch.einsum(eq, W, X)

    def last_column(self, p: torch.Tensor, joint: int | None = None) -> torch.Tensor:
        """The map applied to a matrix that is zero except for its last column ``p``.

        ``p`` [B, K, 3] -> [B, K, n_gates, 3, T+1]; used to add the current pose's
        contribution to terms precomputed on the observed columns.
        """
        W = self._weight(joint, None)
        T1 = self.T1
        if self.reading == "flatten":
            last = torch.arange(3, device=p.device) * T1 + (T1 - 1)  # inputs of column T+1
            W_last = W[..., last]  # [(K,) G, n, 3]
            if self.per_joint:
                out = torch.einsum("bkc,kgnc->bkgn", p, W_last)
            else:
                out = torch.einsum("bkc,gnc->bkgn", p, W_last)
            return out.unflatten(-1, (3, T1))
        if self.reading == "left3x3":
            eq = "bkc,kgac->bkga" if self.per_joint else "bkc,gac->bkga"
            col = torch.einsum(eq, p, W)
        else:
            eq = "bkc,kgac->bkga" if self.per_joint else "bkc,gac->bkga"
            col = torch.einsum(eq, p, W[..., -1, :, :])
        out = p.new_zeros(*col.shape, T1)
        out[..., -1] = col
        return out


class SpatialGRU(nn.Module):
    """Eq. 17-20: a GRU whose steps walk the joints in a fixed order ``Omega`` (Fig. 4).

    At walk step ``s`` visiting joint ``k = Omega_s``:
    ``Z_s = sigma(W_zm M_k + W_zq Q_{s-1} + W_zo O_k + B_z)``,
    ``R_s = sigma(W_rm M_k + W_rq Q_{s-1} + W_ro O_k + B_r)``,
    ``C_s = tanh(W_cm M_k + W_cq (R_s * Q_{s-1}) + B_c)`` (``+ W_co O_k`` if
    ``context_in_candidate``), ``Q_s = (1 - Z_s) * Q_{s-1} + Z_s * C_s``;
    all of ``M``, ``O``, ``Q`` are 3 x (T+1) matrices.

    ``M`` and ``O`` do not depend on ``Q``: their terms are computed for all joints at
    once before the walk (:meth:`input_terms`), which leaves two small matmuls per step.
    """

    def __init__(
        self,
        n_columns: int,  # T + 1
        n_joints: int,
        reading: str = "flatten",
        bias: str = "matrix",
        sharing: str = "shared",
        context: bool = True,
        context_in_candidate: bool = False,
    ):
        super().__init__()
        per_joint = n_joints if sharing == "per_joint" else None
        self.reading, self.T1 = reading, n_columns
        self.context = context
        self.context_in_candidate = context and context_in_candidate
        self.W_m = SpatialLinear(reading, n_columns, 3, per_joint)  # [W_zm; W_rm; W_cm]
        self.W_q = SpatialLinear(reading, n_columns, 2, per_joint)  # [W_zq; W_rq]
        self.W_cq = SpatialLinear(reading, n_columns, 1, per_joint)
        n_ctx = 3 if self.context_in_candidate else 2
        self.W_o = SpatialLinear(reading, n_columns, n_ctx, per_joint) if context else None
        # B_z, B_r, B_c: a 3 x (T+1) matrix each ("matrix"), or a 3-vector over columns;
        # one set per joint under "per_joint" sharing (one cell per joint id)
        lead = (n_joints,) if per_joint is not None else ()
        fan_in = 3 * n_columns if reading == "flatten" else 3
        self.B = _uniform((*lead, 3, 3, n_columns if bias == "matrix" else 1), fan_in)
        self.per_joint = per_joint is not None

    @property
    def column_wise(self) -> bool:
        """True when every operation acts column by column ("left3x3", "per_column")."""
        return self.reading != "flatten"

    def bias(self, columns: slice | None = None) -> torch.Tensor:
        """[B_z; B_r; B_c] as [3, 3, T+1] ([K, 3, 3, T+1] per joint; or the selected columns)."""
        B = self.B.expand(*self.B.shape[:-1], self.T1)
        return B if columns is None else B[..., columns]

    def input_terms(
        self,
        m_terms: torch.Tensor,  # [B, K, 3, 3, T1]  W_m M for every joint
        O: torch.Tensor | None,  # [B, K, 3, T1]  co-attention context, or None
        columns: slice | None = None,
    ) -> torch.Tensor:
        """Everything but the ``Q`` terms, per joint and gate: [B, K, 3 gates, 3, T1]."""
        pre = m_terms + self.bias(columns)
        if O is not None and self.context:
            o = self.W_o(O, columns=columns)  # [B, K, 2|3, 3, T1]
            if self.context_in_candidate:
                pre = pre + o
            else:
                pre = torch.cat([pre[:, :, :2] + o, pre[:, :, 2:]], dim=2)
        return pre

    def step(
        self, pre_k: torch.Tensor, Q: torch.Tensor, joint: int, columns: slice | None = None
    ) -> torch.Tensor:
        """One walk step, Eq. 17-20: ``pre_k`` [B, 3, 3, T1], ``Q`` [B, 3, T1] -> new ``Q``."""
        j = joint if self.per_joint else None
        zr = torch.sigmoid(pre_k[:, :2] + self.W_q(Q, j, columns))  # [B, 2, 3, T1]
        Z, R = zr[:, 0], zr[:, 1]
        C = torch.tanh(pre_k[:, 2] + self.W_cq(R * Q, j, columns)[:, 0])
        return torch.lerp(Q, C, Z)  # (1 - Z) * Q + Z * C

    def walk(
        self,
        pre: torch.Tensor,  # [B, K, 3, 3, T1]
        order: tuple[int, ...],
        Q0: torch.Tensor,  # [B, 3, T1]
        columns: slice | None = None,
    ) -> torch.Tensor:
        """Run the walk step by step; returns the state after every step: [S, B, 3, T1]."""
        pre_joint = pre.unbind(1)  # one view per joint: cheaper backward than pre[:, k]
        states = []
        Q = Q0
        for k in order:
            Q = self.step(pre_joint[k], Q, k, columns)
            states.append(Q)
        return torch.stack(states)

    # --- the fast path of the shared "flatten" reading --------------------------------

    @property
    def flat_shared(self) -> bool:
        """True under the shared "flatten" reading, where :meth:`flat_walk` applies."""
        return self.reading == "flatten" and not self.per_joint

    def flat_observed_terms(self, M_obs: torch.Tensor) -> torch.Tensor:
        """``W_m vec(M) + B`` with ``M``'s last column zero, every gate: [B, K, 3, T+1] ->
        [B*K, 3n] (n = 3(T+1)). The observed columns do not change while decoding:
        computed once per sequence."""
        B, K, _, T1 = M_obs.shape
        n = 3 * T1
        W_m = self.W_m.weight.reshape(3 * n, n)
        return torch.addmm(self.bias().reshape(3 * n), M_obs.reshape(B * K, n), W_m.T)

    def flat_weights(self, device=None) -> FlatWeights:
        """The weights of :meth:`flat_walk` in the layout its matmuls take, made once per
        forward pass instead of once per predicted frame."""
        n = 3 * self.T1
        last = torch.arange(3, device=device) * self.T1 + (self.T1 - 1)  # inputs of column T+1
        W_o_zr = W_o_c = None
        if self.context:
            W_o = self.W_o.weight.reshape(-1, n)  # [2n | 3n, n]
            W_o_zr = W_o[: 2 * n].T
            W_o_c = W_o[2 * n :].T if self.context_in_candidate else None
        return FlatWeights(
            W_m_last=self.W_m.weight.reshape(3 * n, n)[:, last].T,  # [3, 3n]
            W_o_zr=W_o_zr,
            W_o_c=W_o_c,
            # contiguous: the walk's matmuls run on [n, 2n] rows (and C needs them so)
            W_q=self.W_q.weight.reshape(2 * n, n).T.contiguous(),  # [W_zq; W_rq]^T
            W_c=self.W_cq.weight.reshape(n, n).T.contiguous(),  # W_cq^T
        )

    def flat_walk(
        self,
        observed_terms: torch.Tensor,  # [B*K, 3n] from flat_observed_terms
        p_joints: torch.Tensor,  # [B, K, 3]  the current pose, last column of every M_k
        O: torch.Tensor | None,  # [B, K, 3, T1]  co-attention context, or None
        Q0: torch.Tensor,  # [B, 3, T1]
        weights: FlatWeights,  # from flat_weights
        order: torch.Tensor,  # [S]  the joint order as indices
    ) -> torch.Tensor:
        """:meth:`input_terms` and :meth:`walk` for the shared "flatten" reading, on the
        flattened states ``vec(Q)`` [B, n]: the same Eq. 17-20 with each sum of terms done
        by one ``addmm`` and the walk by :func:`~scrnn_lite.fastpath.flat_walk` (a
        hand-written backward). Returns [S, B, 3, T1]."""
        from .fastpath import flat_walk

        B, K, _ = p_joints.shape
        T1 = self.T1
        n = 3 * T1
        pre = torch.addmm(observed_terms, p_joints.reshape(B * K, 3), weights.W_m_last)
        pre_zr, pre_c = pre[:, : 2 * n], pre[:, 2 * n :]  # [BK, 2n], [BK, n]
        if O is not None and self.context:
            O_flat = O.reshape(B * K, n)
            pre_zr = torch.addmm(pre_zr, O_flat, weights.W_o_zr)
            if self.context_in_candidate:
                pre_c = torch.addmm(pre_c, O_flat, weights.W_o_c)
        states = flat_walk(
            pre_zr.reshape(B, K, 2 * n),
            pre_c.reshape(B, K, n),
            Q0.reshape(B, n),
            weights.W_q,
            weights.W_c,
            order,
        )
        return states.reshape(len(order), B, 3, T1)

    # --- the fast path of a shared column-wise reading, on the last column only -------

    def column_walk(
        self,
        pre: torch.Tensor,  # [B, K, 3 gates, 3, 1]  input_terms of the last column
        order: torch.Tensor,  # [S]  the joint order as indices
        Q0: torch.Tensor,  # [B, 3, 1]
    ) -> torch.Tensor:
        """:meth:`walk` on the last column under a shared column-wise reading ("left3x3",
        "per_column"): there Eq. 17-20 are a GRU on 3-vectors with the column's 3x3
        weights, which :func:`~scrnn_lite.fastpath.flat_walk` runs as it runs the
        "flatten" walk (with n = 3). Returns [S, B, 3, 1]."""
        from .fastpath import flat_walk

        B, K = pre.shape[:2]
        W_q, W_cq = self.W_q.weight, self.W_cq.weight  # [2 | 1, (T+1,) 3, 3]
        if self.reading == "per_column":
            W_q, W_cq = W_q[:, -1], W_cq[:, -1]  # the last column's own matrices
        states = flat_walk(
            pre[:, :, :2].reshape(B, K, 6),
            pre[:, :, 2].reshape(B, K, 3),
            Q0.reshape(B, 3),
            W_q.reshape(6, 3).T,  # [3, 6]  [W_zq; W_rq]^T
            W_cq.reshape(3, 3).T,  # W_cq^T
            order,
        )
        return states.unsqueeze(-1)

    @property
    def column_shared(self) -> bool:
        """True under a shared column-wise reading, where :meth:`column_walk` applies."""
        return self.column_wise and not self.per_joint


class FlatWeights(NamedTuple):
    """The shared "flatten" spatial GRU's weights as :meth:`SpatialGRU.flat_walk` uses
    them (n = 3(T+1))."""

    W_m_last: torch.Tensor  # [3, 3n]  column T+1 of M -> every gate
    W_o_zr: torch.Tensor | None  # [n, 2n]  O -> Z, R
    W_o_c: torch.Tensor | None  # [n, n]  O -> C (joint_context_in_candidate)
    W_q: torch.Tensor  # [n, 2n]  [W_zq; W_rq]^T
    W_c: torch.Tensor  # [n, n]  W_cq^T


def visit_readout_index(order: tuple[int, ...], n_joints: int, how: str) -> list[list[int]]:
    """For each joint, the walk steps whose states Eq. 21 reads (item 8, revisit_readout).

    ``"last"``: the step of its last visit; ``"first"``: its first; ``"mean"``: all of them
    (averaged by the caller). A joint the order never visits is an error.
    """
    visits = [[s for s, k in enumerate(order) if k == j] for j in range(n_joints)]
    for j, v in enumerate(visits):
        if not v:
            raise ValueError(f"joint order never visits joint {j + 1}")
    if how == "last":
        return [v[-1:] for v in visits]
    if how == "first":
        return [v[:1] for v in visits]
    return visits


class SpatialConfidenceGate(nn.Module):
    """Eq. 22: ``gamma = chi(f_h - f_m)``, ``chi(theta) = exp(-rho theta^2)``,
    ``f_h = tanh(W_fh h^joint + b_h)``, ``f_m = tanh(W_fm m^joint + b_m)``.

    ``gamma`` lies in ``(exp(-4 rho), 1]``: it can only damp the joint branch where it
    disagrees with the state's own pose ``m^joint``.
    """

    def __init__(self, d: int, rho: float = 1.0, learnable: bool = False):
        super().__init__()
        self.W_fh = nn.Linear(d, d)  # bias b_h
        self.W_fm = nn.Linear(d, d)  # bias b_m
        self.learnable = learnable
        self.fixed_rho = rho  # a Python float: exact in any dtype
        if learnable:  # one learned positive scalar: rho = exp(log_rho)
            self.log_rho = nn.Parameter(torch.tensor(math.log(rho)))

    @property
    def rho(self) -> torch.Tensor | float:
        return self.log_rho.exp() if self.learnable else self.fixed_rho

    def forward(self, h_joint: torch.Tensor, m_joint: torch.Tensor) -> torch.Tensor:
        """``gamma`` [B, d] from ``h^joint`` [B, d] and ``m^joint`` [B, d]."""
        f_h = torch.tanh(self.W_fh(h_joint))
        f_m = torch.tanh(self.W_fm(m_joint))
        return torch.exp(-self.rho * (f_h - f_m) ** 2)
