"""The recurrent cells of SC-RNN: the SA-GRU (Eq. 8-11), the spatial GRU (Eq. 17-20) and
the spatial confidence gate (Eq. 22), and the encoder that runs a cell over the observed
frames (item 4).

The reference model: every parameter of the paper is a parameter of that name, one line
per equation. Both GRUs are written by hand: the paper's reset gate multiplies the state
*before* ``W_ch`` and ``z`` weights the candidate, unlike ``torch.nn.GRUCell``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn

from .attention import uniform_parameter
from .predictor import with_label


class GRUCell(nn.Module):
    """Eq. 8-11 without the context terms: a plain GRU of the SA-GRU's form, for the
    "w/o SCA" ablation and the "separate" encoder. ``h_a`` is accepted and not used."""

    def __init__(self, d: int, H: int):
        super().__init__()
        self.W_zx, self.W_zh, self.b_z = _gate_parameters(d, H)
        self.W_rx, self.W_rh, self.b_r = _gate_parameters(d, H)
        self.W_cx, self.W_ch, self.b_c = _gate_parameters(d, H)

    def forward(self, x: torch.Tensor, h: torch.Tensor, h_a: torch.Tensor | None = None):
        """``x`` [B, d], ``h`` [B, H] -> ``h'`` [B, H]."""
        z = torch.sigmoid(x @ self.W_zx.T + h @ self.W_zh.T + self.b_z)  # (8)
        r = torch.sigmoid(x @ self.W_rx.T + h @ self.W_rh.T + self.b_r)  # (9)
        c = torch.tanh(x @ self.W_cx.T + (r * h) @ self.W_ch.T + self.b_c)  # (10)
        return (1 - z) * h + z * c  # (11)


class SAGRUCell(GRUCell):
    """Eq. 8-11, the skeleton-attention GRU: the context ``h_a`` enters both gates
    (and the candidate with ``context_in_candidate``, item 4)."""

    def __init__(self, d: int, H: int, context_in_candidate: bool = False, n_labels: int = 0):
        super().__init__(d + n_labels, H)  # the input x [B, d] and a label [B, n_labels]
        self.W_za = uniform_parameter(H, d, fan_in=d)
        self.W_ra = uniform_parameter(H, d, fan_in=d)
        self.W_ca = uniform_parameter(H, d, fan_in=d) if context_in_candidate else None

    def forward(self, x: torch.Tensor, h: torch.Tensor, h_a: torch.Tensor | None = None):
        """``x`` [B, d], ``h`` [B, H], ``h_a`` [B, d] -> ``h'`` [B, H]."""
        z = torch.sigmoid(x @ self.W_zx.T + h @ self.W_zh.T + h_a @ self.W_za.T + self.b_z)  # (8)
        r = torch.sigmoid(x @ self.W_rx.T + h @ self.W_rh.T + h_a @ self.W_ra.T + self.b_r)  # (9)
        c_in = x @ self.W_cx.T + (r * h) @ self.W_ch.T + self.b_c
        if self.W_ca is not None:  # skel_context_in_candidate
            c_in = c_in + h_a @ self.W_ca.T
        c = torch.tanh(c_in)  # (10)
        return (1 - z) * h + z * c  # (11)


def _gate_parameters(d: int, H: int) -> tuple[nn.Parameter, nn.Parameter, nn.Parameter]:
    """``W_*x`` [H, d], ``W_*h`` [H, H] and ``b_*`` [H] of one gate, PyTorch's default init
    (the bias as that of the input matrix)."""
    return (
        uniform_parameter(H, d, fan_in=d),
        uniform_parameter(H, H, fan_in=H),
        uniform_parameter(H, fan_in=d),
    )


def encode(
    cell: nn.Module,  # GRUCell or SAGRUCell
    F: torch.Tensor,  # [B, T, d] observed frames
    H: int,
    context: Callable[[torch.Tensor], torch.Tensor | None],  # h -> h_a [B, d]
    label: torch.Tensor | None = None,  # [B, 15] one-hot action (item 11)
) -> torch.Tensor:
    """``h_0`` [B, H]: the cell over ``x_1 .. x_{T-1}`` from ``h = 0`` (item 4); the first
    decoder input is then ``x~_0 = x_T``. ``context(h)`` gives the cell's ``h_a``; a
    ``label`` goes beside every frame."""
    h = F.new_zeros(F.shape[0], H)
    for t in range(F.shape[1] - 1):
        h = cell(with_label(F[:, t], label), h, context(h))
    return h


def encode_observed(how: str, cell, separate_cell, attention, F: torch.Tensor, H: int,
                    label: torch.Tensor | None = None):  # fmt: skip
    """``h_0`` [B, H] under ``encoder = how`` (item 4): "tied_context", the decoder's cell
    with the skeleton-attention context (``attention(h, F)`` -> ``(alpha^e, h_a)``);
    "tied_no_context", the same cell with ``h_a = 0``; "separate", a cell of its own."""
    if how == "separate":
        return encode(separate_cell, F, H, lambda h: None, label)
    if how == "tied_no_context":
        return encode(cell, F, H, lambda h: F.new_zeros(F.shape[0], F.shape[2]), label)
    return encode(cell, F, H, lambda h: attention(h, F)[1], label)


# --------------------------------------------------------------------- Eq. 17-20


def flatten_product(W: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """``W vec(X)`` reshaped back: ``vec`` row-major (entry (c, j) at ``c (T+1) + j``),
    ``W`` [3(T+1), 3(T+1)], ``X`` [B, 3, T+1] ("flatten", item 8)."""
    return (X.flatten(1) @ W.T).view_as(X)


def left3x3_product(W: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """``W X``, ``W`` [3, 3] from the left, ``X`` [B, 3, T+1] ("left3x3", literal)."""
    return W @ X


def per_column_product(W: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """Column ``j`` of the result is ``W[j] X(:, j)``, ``W`` [T+1, 3, 3] ("per_column")."""
    return torch.einsum("jac,bcj->baj", W, X)


SPATIAL_PRODUCTS = {
    "flatten": flatten_product,
    "left3x3": left3x3_product,
    "per_column": per_column_product,
}


def spatial_weight_shape(reading: str, T1: int) -> tuple[tuple[int, ...], int]:
    """The shape of one ``W_*`` under ``reading`` (T1 = T+1 columns), and its fan-in."""
    n = 3 * T1
    return {"flatten": ((n, n), n), "left3x3": ((3, 3), 3), "per_column": ((T1, 3, 3), 3)}[reading]


class SpatialGRUCell(nn.Module):
    """Eq. 17-20 for one walk step: the cell's twelve parameters (nine without the
    co-attention context). ``M_k``, ``O_k``, ``Q`` and every gate are 3 x (T+1)
    matrices; how ``W X`` reads them is the ``spatial_weights`` reading (item 8).

    ``B_*`` [3, T+1] (``spatial_bias = "matrix"``) or [3, 1], broadcast over the columns
    (``"vector"``).
    """

    def __init__(self, T1: int, reading: str, bias: str, context: bool, context_in_candidate: bool):
        super().__init__()
        self.product = SPATIAL_PRODUCTS[reading]
        shape, fan_in = spatial_weight_shape(reading, T1)
        bias_shape = (3, T1 if bias == "matrix" else 1)
        fan_in_bias = 3 * T1 if reading == "flatten" else 3
        for gate in "zrc":
            setattr(self, f"W_{gate}m", uniform_parameter(*shape, fan_in=fan_in))
            setattr(self, f"W_{gate}q", uniform_parameter(*shape, fan_in=fan_in))
            setattr(self, f"B_{gate}", uniform_parameter(*bias_shape, fan_in=fan_in_bias))
        with_o = ("z", "r", "c") if context_in_candidate else ("z", "r")
        for gate in "zrc":
            W = uniform_parameter(*shape, fan_in=fan_in) if context and gate in with_o else None
            setattr(self, f"W_{gate}o", W)

    def forward(self, M_k: torch.Tensor, O_k: torch.Tensor | None, Q: torch.Tensor):
        """``M_k``, ``O_k`` (None without the context), ``Q_{s-1}`` [B, 3, T+1] -> ``Q_s``."""
        P = self.product
        z_in = P(self.W_zm, M_k) + P(self.W_zq, Q) + self.B_z
        r_in = P(self.W_rm, M_k) + P(self.W_rq, Q) + self.B_r
        if self.W_zo is not None:  # the co-attention context of joint k
            z_in, r_in = z_in + P(self.W_zo, O_k), r_in + P(self.W_ro, O_k)
        Z = torch.sigmoid(z_in)  # (17)
        R = torch.sigmoid(r_in)  # (18)
        c_in = P(self.W_cm, M_k) + P(self.W_cq, R * Q) + self.B_c
        if self.W_co is not None:  # joint_context_in_candidate
            c_in = c_in + P(self.W_co, O_k)
        C = torch.tanh(c_in)  # (19)
        return (1 - Z) * Q + Z * C  # (20)


class SpatialGRU(nn.Module):
    """Eq. 17-20 along a joint order ``Omega`` (Fig. 4, item 7): walk step ``s`` visits
    joint ``k = Omega_s`` and updates ``Q`` with that joint's ``M_k`` and ``O_k``.

    One cell shared by every step (``sharing = "shared"``, the paper's weights carry no
    joint index) or one cell per joint (``"per_joint"``), item 8.
    """

    def __init__(
        self,
        T1: int,  # T + 1 columns
        K: int,
        reading: str = "flatten",
        bias: str = "matrix",
        sharing: str = "shared",
        context: bool = True,
        context_in_candidate: bool = False,
    ):
        super().__init__()

        def make():
            return SpatialGRUCell(T1, reading, bias, context, context_in_candidate)

        if sharing == "per_joint":
            self.cells = nn.ModuleList(make() for _ in range(K))
            self.cell_of = list(self.cells)
        else:
            self.cell = make()
            self.cell_of = [self.cell] * K  # the same cell at every joint

    def forward(
        self,
        M: torch.Tensor,  # [B, K, 3, T+1]  joint maps
        O: torch.Tensor | None,  # [B, K, 3, T+1]  co-attention contexts, or None
        Q0: torch.Tensor,  # [B, 3, T+1]
        order: tuple[int, ...],  # Omega, 0-based joints
    ) -> list[torch.Tensor]:
        """The walk: the state after every step, ``[Q_1, ..., Q_S]``, each [B, 3, T+1]."""
        states, Q = [], Q0
        for k in order:
            Q = self.cell_of[k](M[:, k], None if O is None else O[:, k], Q)  # (17)-(20)
            states.append(Q)
        return states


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


def h_joint_of(states: list[torch.Tensor], visits: list[list[int]]) -> torch.Tensor:
    """``h^joint = [Q_1(:, end); ...; Q_K(:, end)]`` [B, d] (Eq. 21): joint k's ``Q_k`` is
    the state of its visit, or the mean over its visits (``visits`` from
    :func:`visit_readout_index`)."""
    Q_k = [sum(states[s] for s in steps) / len(steps) for steps in visits]  # K x [B, 3, T+1]
    return torch.cat([Q[:, :, -1] for Q in Q_k], dim=-1)  # [B, 3K]


class SpatialConfidenceGate(nn.Module):
    """Eq. 22: ``gamma = chi(f_h - f_m)``, ``chi(theta) = exp(-rho theta^2)``; ``gamma``
    lies in ``(exp(-4 rho), 1]``: it can only damp the joint branch where it disagrees
    with the state's own pose ``m^joint`` (item 9). ``rho`` fixed, or one learned
    positive scalar ``rho = exp(log_rho)``."""

    def __init__(self, d: int, rho: float = 1.0, learnable: bool = False):
        super().__init__()
        self.W_fh = uniform_parameter(d, d, fan_in=d)
        self.b_h = uniform_parameter(d, fan_in=d)
        self.W_fm = uniform_parameter(d, d, fan_in=d)
        self.b_m = uniform_parameter(d, fan_in=d)
        self.learnable = learnable
        self.fixed_rho = rho  # a Python float: exact in any dtype
        if learnable:
            self.log_rho = nn.Parameter(torch.tensor(math.log(rho)))

    @property
    def rho(self) -> torch.Tensor | float:
        return self.log_rho.exp() if self.learnable else self.fixed_rho

    def forward(self, h_joint: torch.Tensor, m_joint: torch.Tensor) -> torch.Tensor:
        """``gamma`` [B, d] from ``h^joint`` [B, d] and ``m^joint`` [B, d]."""
        f_h = torch.tanh(h_joint @ self.W_fh.T + self.b_h)  # (22)
        f_m = torch.tanh(m_joint @ self.W_fm.T + self.b_m)  # (22)
        return torch.exp(-self.rho * (f_h - f_m) ** 2)  # (22)
