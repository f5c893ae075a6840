"""Skeleton attention (Eq. 5-7), joint attention (Eq. 13-14) and co-attention (Eq. 15-16).

Storage convention: the paper's feature map ``F in R^{d x T}`` has one column per observed
frame; we keep it batch-first with frames as rows, ``F`` [B, T, d], so that ``F[:, j]``
is the paper's ``F(:, j)``. Per-joint maps are ``[B, K, 3, T+1]`` as in the design notes.
"""

from __future__ import annotations

import torch
from torch import nn


def softmax_with_temperature(beta: torch.Tensor, tau: float, dim: int = -1) -> torch.Tensor:
    """``softmax(beta, tau)_i = exp(beta_i / tau) / sum_j exp(beta_j / tau)``."""
    if tau != 1:  # (beta / 1 is beta: the division is skipped, not approximated)
        beta = beta / tau
    return torch.softmax(beta, dim=dim)


class SkeletonAttention(nn.Module):
    """Eq. 5-7: attention of the decoder state over the observed frames.

    ``beta^e_j = w_e^T tanh(U_eh h_{t'-1} + U_ef F(:, j) + b_e)``,
    ``alpha^e = softmax(beta^e, tau_1)``, ``F_a(:, j) = alpha^e_j F(:, j)``,
    ``h_a = (1/T) sum_j F_a(:, j)`` (``skel_context_norm = "mean_T"``, literal) or the
    plain sum (``"none"``).

    ``U_ef F`` depends only on the observed window: :meth:`keys` computes it once per
    sequence. ``U_eh h`` is fused into the SA-GRU's state matmul by the caller when it
    can (:meth:`query`).
    """

    def __init__(self, hidden_size: int, d: int, attn_dim: int, tau: float, context_norm: str):
        super().__init__()
        self.U_eh = nn.Linear(hidden_size, attn_dim, bias=False)
        self.U_ef = nn.Linear(d, attn_dim, bias=False)
        self.b_e = nn.Parameter(torch.empty(attn_dim).uniform_(-(d**-0.5), d**-0.5))
        self.w_e = nn.Parameter(torch.empty(attn_dim).uniform_(-(attn_dim**-0.5), attn_dim**-0.5))
        self.tau = tau
        self.context_norm = context_norm

    def keys(self, F: torch.Tensor) -> torch.Tensor:
        """``U_ef F(:, j) + b_e`` for every observed frame: [B, T, d] -> [B, T, a_e]."""
        return self.U_ef(F) + self.b_e

    def query(self, h_prev: torch.Tensor) -> torch.Tensor:
        """``U_eh h_{t'-1}``: [B, H] -> [B, a_e]."""
        return self.U_eh(h_prev)

    def weights(self, query: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        """Eq. 5-6: ``alpha^e`` [B, T] from ``U_eh h`` [B, a_e] and the keys [B, T, a_e]."""
        beta_skel = torch.tanh(query[:, None, :] + keys) @ self.w_e  # [B, T]
        return softmax_with_temperature(beta_skel, self.tau)

    def context(self, alpha_skel: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
        """Eq. 7: ``h_a = (1/T) sum_j alpha^e_j F(:, j)``: [B, T], [B, T, d] -> [B, d]."""
        h_a = (alpha_skel[:, None, :] @ F)[:, 0]  # [B, d]
        return h_a / F.shape[1] if self.context_norm == "mean_T" else h_a


def uniform_context(F: torch.Tensor, context_norm: str) -> torch.Tensor:
    """Eq. 7 with ``alpha^e_j = 1`` ("w/o skeleton attention"): the mean (or sum) of the frames."""
    return F.mean(1) if context_norm == "mean_T" else F.sum(1)


class JointAttention(nn.Module):
    """Eq. 13-14: attention of each query joint ``k`` over the other joints ``l``.

    ``beta_kl = w_c^T tanh(U_cb M_k 1 + U_cm M_l 1 + b)``, ``1 in R^{T+1}``: the joints are
    compared through their coordinates summed over the T+1 columns (``joint_pool = "sum"``,
    literal) or averaged (``"mean"``). ``alpha_k = softmax_{l != k}(beta_k, tau_2)``: the
    diagonal is excluded, so ``alpha`` [B, K, K] has zeros on it and rows summing to 1.
    The bias is one shared ``b_c`` (``joint_attn_bias = "shared"``) or one per key joint
    ``b_l`` (``"per_joint"``, as printed).
    """

    def __init__(self, n_joints: int, attn_dim: int, tau: float, pool: str, bias: str):
        super().__init__()
        self.U_cb = nn.Linear(3, attn_dim, bias=False)
        self.U_cm = nn.Linear(3, attn_dim, bias=False)
        shape = (n_joints, attn_dim) if bias == "per_joint" else (attn_dim,)
        self.b_c = nn.Parameter(torch.empty(shape).uniform_(-(3**-0.5), 3**-0.5))
        self.w_c = nn.Parameter(torch.empty(attn_dim).uniform_(-(attn_dim**-0.5), attn_dim**-0.5))
        self.tau = tau
        self.pool = pool
        self.register_buffer("eye", torch.eye(n_joints, dtype=torch.bool), persistent=False)

    def pooled(self, joint_sums: torch.Tensor, n_columns: int) -> torch.Tensor:
        """``M_k 1`` [B, K, 3] (or its mean over the ``n_columns`` = T+1 columns)."""
        return joint_sums / n_columns if self.pool == "mean" else joint_sums

    def forward(self, m_pooled: torch.Tensor) -> torch.Tensor:
        """``alpha_kl`` [B, K, K] from the pooled joint coordinates ``M_k 1`` [B, K, 3]."""
        u = self.U_cb(m_pooled)  # [B, K, a_c]  query term, joint k
        v = self.U_cm(m_pooled) + self.b_c  # [B, K, a_c]  key term (+ bias b_l), joint l
        beta_joint = torch.tanh(u[:, :, None, :] + v[:, None, :, :]) @ self.w_c  # [B, K, K]
        beta_joint = beta_joint.masked_fill(self.eye, float("-inf"))
        return softmax_with_temperature(beta_joint, self.tau)


def uniform_joint_weights(batch: int, n_joints: int, like: torch.Tensor) -> torch.Tensor:
    """``alpha_kl = 1`` for ``l != k`` ("w/o joint attention"): [B, K, K], zero diagonal."""
    ones = torch.ones(n_joints, n_joints, dtype=like.dtype, device=like.device)
    return (ones - torch.eye(n_joints, dtype=like.dtype, device=like.device)).expand(
        batch, n_joints, n_joints
    )


def co_attention_context(
    alpha_joint: torch.Tensor, G: torch.Tensor, context_norm: str
) -> torch.Tensor:
    """Eq. 15-16: ``O_k = (1/(K-1)) sum_{l != k} alpha_kl G_l``.

    ``G_l = [F_a(l*, 1:T), F^{t'}(l*, end)]`` [B, K, 3, T+1] (or flattened [B, K, 3(T+1)]):
    joint ``l``'s rows of the skeleton-attention map, with the current pose as the last
    column. Entry ``(l*, j)`` of the co-attention map thus carries ``alpha^e_j alpha_kl``.
    ``alpha_joint`` [B, K, K] has a zero diagonal, so the sum over ``l != k`` is a plain
    batched matmul; the K maps ``F_co^{t',k}`` are never materialised.
    """
    K = alpha_joint.shape[-1]
    flat = G.reshape(*G.shape[:2], -1)  # [B, K, 3(T+1)]
    O = alpha_joint @ flat  # [B, K, 3(T+1)]
    if context_norm == "mean_K_minus_1":
        O = O / (K - 1)
    return O.reshape(G.shape)
