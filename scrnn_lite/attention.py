"""Skeleton attention (Eq. 5-7), joint attention (Eq. 13-14) and co-attention (Eq. 15-16).

The reference model: the paper's parameter names, one line per equation, shapes in the
comments. (:mod:`scrnn_lite.fast` computes the same with the work reordered.)

Storage convention: the paper's feature map ``F in R^{d x T}`` has one column per observed
frame; we keep it batch-first with frames as rows, ``F`` [B, T, d], so that ``F[:, j]``
is the paper's ``F(:, j)``. Per-joint maps are ``[B, K, 3, T+1]``: ``M[:, k]`` is the
paper's ``M_k``, joint k's three rows of ``F^{t'} = [F, p]`` (Eq. 12).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def uniform_parameter(*shape: int, fan_in: int) -> nn.Parameter:
    """A parameter drawn uniformly in +-1/sqrt(fan_in), PyTorch's default for linear
    layers (reading notes, item 11)."""
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter(torch.empty(shape).uniform_(-bound, bound))


def softmax_with_temperature(beta: torch.Tensor, tau: float, dim: int = -1) -> torch.Tensor:
    """``softmax(beta, tau)_i = exp(beta_i / tau) / sum_j exp(beta_j / tau)``."""
    return torch.softmax(beta / tau, dim=dim)


class SkeletonAttention(nn.Module):
    """Eq. 5-7: attention of the decoder state over the observed frames.

    ``context_norm = "mean_T"`` (literal) divides ``h_a`` by T; ``"none"`` keeps the sum
    (item 3). ``a_e`` is the attention width, ``skel_attn_dim``.
    """

    def __init__(self, H: int, d: int, a_e: int, tau: float, context_norm: str):
        super().__init__()
        self.U_eh = uniform_parameter(a_e, H, fan_in=H)
        self.U_ef = uniform_parameter(a_e, d, fan_in=d)
        self.b_e = uniform_parameter(a_e, fan_in=d)
        self.w_e = uniform_parameter(a_e, fan_in=a_e)
        self.tau = tau
        self.mean_over_T = context_norm == "mean_T"

    def forward(self, h_prev: torch.Tensor, F: torch.Tensor):
        """``alpha^e`` [B, T] and ``h_a`` [B, d] from ``h_{t'-1}`` [B, H] and ``F`` [B, T, d]."""
        e = torch.tanh((h_prev @ self.U_eh.T)[:, None] + F @ self.U_ef.T + self.b_e)  # [B, T, a_e]
        beta_e = e @ self.w_e  # [B, T]                                     (5)
        alpha_e = softmax_with_temperature(beta_e, self.tau)  # [B, T]     (6)
        F_a = alpha_e[:, :, None] * F  # [B, T, d]  F_a(:, j) = alpha^e_j F(:, j)   (7)
        h_a = F_a.sum(1) / F.shape[1] if self.mean_over_T else F_a.sum(1)  # [B, d]  (7)
        return alpha_e, h_a


def uniform_context(F: torch.Tensor, context_norm: str) -> torch.Tensor:
    """Eq. 7 with ``alpha^e_j = 1`` ("w/o skeleton attention"): the mean (or sum) of the
    frames, [B, T, d] -> [B, d]."""
    return F.mean(1) if context_norm == "mean_T" else F.sum(1)


class JointAttention(nn.Module):
    """Eq. 13-14: attention of each query joint ``k`` over the other joints ``l``.

    The joints are compared through their coordinates summed over the T+1 columns,
    ``M_k 1`` (``pool = "sum"``, literal) or averaged (``"mean"``). The bias is one
    shared ``b_c`` [a_c] (``bias = "shared"``) or one per key joint, ``b_l`` [K, a_c]
    (``"per_joint"``, as printed); item 5.
    """

    def __init__(self, K: int, a_c: int, tau: float, pool: str, bias: str):
        super().__init__()
        self.U_cb = uniform_parameter(a_c, 3, fan_in=3)
        self.U_cm = uniform_parameter(a_c, 3, fan_in=3)
        self.b_c = uniform_parameter(*((K, a_c) if bias == "per_joint" else (a_c,)), fan_in=3)
        self.w_c = uniform_parameter(a_c, fan_in=a_c)
        self.tau = tau
        self.pool_mean = pool == "mean"
        self.register_buffer("eye", torch.eye(K, dtype=torch.bool), persistent=False)

    def forward(self, M: torch.Tensor) -> torch.Tensor:
        """``alpha_kl`` [B, K, K] from the joint maps ``M`` [B, K, 3, T+1]; zero diagonal."""
        M1 = M.mean(-1) if self.pool_mean else M.sum(-1)  # [B, K, 3]  M_k 1
        u = M1 @ self.U_cb.T  # [B, K, a_c]  U_cb M_k 1, query joint k
        v = M1 @ self.U_cm.T + self.b_c  # [B, K, a_c]  U_cm M_l 1 + b_l, key joint l
        beta = torch.tanh(u[:, :, None] + v[:, None, :]) @ self.w_c  # [B, K, K]   (13)
        beta = beta.masked_fill(self.eye, float("-inf"))  # the softmax runs over l != k
        return softmax_with_temperature(beta, self.tau)  # [B, K, K]              (14)


def uniform_joint_weights(M: torch.Tensor) -> torch.Tensor:
    """``alpha_kl = 1`` for ``l != k`` ("w/o joint attention"): [B, K, K], zero diagonal."""
    B, K = M.shape[:2]
    ones = torch.ones(K, K, dtype=M.dtype, device=M.device)
    return (ones - torch.eye(K, dtype=M.dtype, device=M.device)).expand(B, K, K)


def co_attention(
    alpha_e: torch.Tensor | None,  # [B, T]  skeleton attention (None: all ones)
    alpha_kl: torch.Tensor,  # [B, K, K]  joint attention, zero diagonal
    M: torch.Tensor,  # [B, K, 3, T+1]  joint maps of F^{t'} = [F, p]
    mean_over_K: bool = True,  # joint_context_norm = "mean_K_minus_1" (item 6)
) -> torch.Tensor:
    """Eq. 15-16: the co-attention context ``O_k`` [B, K, 3, T+1] of every joint k.

    ``F_co^k(l*, j) = alpha^e_j alpha_kl F(l*, j)`` for the observed columns, and
    ``alpha_kl p(l*)`` for the last one; ``O_k = 1/(K-1) sum_{l != k} F_co^k(l*, :)``.
    """
    K = M.shape[1]
    G = M.clone()  # [B, K, 3, T+1]  G_l = [F_a(l*, 1:T), F^{t'}(l*, end)]
    if alpha_e is not None:
        G[..., :-1] = alpha_e[:, None, None, :] * M[..., :-1]  # F_a = alpha^e_j F(:, j)  (7)
    F_co = alpha_kl[:, :, :, None, None] * G[:, None]  # [B, K, K, 3, T+1]  F_co^k(l*, :)   (15)
    O = F_co.sum(2)  # [B, K, 3, T+1]  sum over l (alpha_kk = 0)                (16)
    return O / (K - 1) if mean_over_K else O


class UniformSkeletonAttention(nn.Module):
    """ "w/o skeleton attention" (Sec. 4.3, item 12): ``alpha^e_j = 1``, so ``h_a`` is the
    plain mean (or sum) of the frames; returns ``(None, h_a)``."""

    def __init__(self, context_norm: str):
        super().__init__()
        self.context_norm = context_norm

    def forward(self, h_prev: torch.Tensor, F: torch.Tensor):
        return None, uniform_context(F, self.context_norm)


class CoAttention(nn.Module):
    """Eq. 15-16 as a module of the model (no parameters): :func:`co_attention`;
    ``alpha_kl = None`` stands for ``alpha_kl = 1`` ("w/o joint attention")."""

    def __init__(self, context_norm: str):
        super().__init__()
        self.mean_over_K = context_norm == "mean_K_minus_1"

    def forward(self, alpha_e, alpha_kl, M):
        if alpha_kl is None:
            alpha_kl = uniform_joint_weights(M)
        return co_attention(alpha_e, alpha_kl, M, self.mean_over_K)


class Removed(nn.Module):
    """A part an ablation removes (item 12): it computes nothing and returns ``None``
    (no joint attention weights: all ones; no co-attention context: no ``W_*o`` terms)."""

    def forward(self, *inputs):
        return None
