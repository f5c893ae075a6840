"""SC-RNN, the reference model: the encoder over the observed frames and the decoder that
rolls out any horizon, one line per step of the paper's recipe.

One decoding step ``n = 1..T'`` (reading notes, overview and item 4; the kit's index
convention: step ``n`` consumes ``x~_{n-1}`` and ``h_{n-1}`` and produces ``x~_n``):

1. skeleton attention, query ``h_{n-1}`` -> ``alpha^e`` [B, T], ``h_a`` [B, d] (Eq. 5-7);
2. SA-GRU -> ``h_n`` [B, H] (Eq. 8-11);
3. pose read-out ``p_n = W_p h_n + b_p`` [B, d] (item 2; ``p_n = h_n`` when H = d);
4. feature map ``F^{(n)} = [F, p_n]``, per joint ``M_k`` [B, K, 3, T+1] (Eq. 12);
5. joint attention ``alpha_kl`` [B, K, K] (Eq. 13-14);
6. co-attention context ``O_k`` [B, K, 3, T+1] (Eq. 15-16);
7. spatial GRU along the joint order -> ``Q_k`` (Eq. 17-20);
8. ``h^joint`` = last columns of ``Q_k``; gate ``gamma`` (Eq. 22);
   ``x~_n = (1/2)(p_n + gamma * h^joint)`` (Eq. 21), fed back as the next input.

The encoder ("tied_context") runs the same SA-GRU over ``x_1 .. x_{T-1}`` from ``h = 0``;
its last state is ``h_0`` and the first decoder input is ``x~_0 = x_T``.

Every reading and ablation is chosen once, in ``__init__``, by the modules it builds:
e.g. "w/o joint attention" builds no ``JointAttention`` (a :class:`Removed` part whose
``None`` means ``alpha_kl = 1``). :class:`scrnn_lite.fast.FastSCRNN` computes the same
function from the same parameters, faster; the tests hold the two together.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from data_tools.skeleton import joint_order

from .attention import (
    CoAttention,
    JointAttention,
    Removed,
    SkeletonAttention,
    UniformSkeletonAttention,
    uniform_parameter,
)
from .cells import (
    GRUCell,
    SAGRUCell,
    SpatialConfidenceGate,
    SpatialGRU,
    encode_observed,
    h_joint_of,
    visit_readout_index,
)
from .config import ModelConfig
from .errors import ConfigError
from .predictor import N_ACTIONS, AttentionRecord, Predictor, drift, next_input, with_label


class PoseReadout(nn.Module):
    """``p = W_p h + b_p`` [B, d] (item 2): the pose a state ``h`` [B, H] stands for."""

    def __init__(self, H: int, d: int):
        super().__init__()
        self.W_p = uniform_parameter(d, H, fan_in=H)
        self.b_p = uniform_parameter(d, fan_in=H)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return h @ self.W_p.T + self.b_p


class SCRNN(Predictor):
    """The SC-RNN predictor: normalised frames [B, T, 99] and a horizon -> [B, horizon, 99].

    ``SCRNN(config, used_dims)``: ``config`` holds every switch (see
    :class:`~scrnn_lite.config.ModelConfig`); ``used_dims`` are the modelled dims of the
    normalisation statistics (``NormStats.used_dims``; default: the 54 that move in
    Human3.6M). To predict raw exponential maps, wrap the model in
    :class:`~scrnn_lite.evaluate.ModelPredictor`, or restore a trained one with
    ``load_run(run_dir).predictor()``.

    >>> model = SCRNN(ModelConfig(hidden_size=64))
    >>> model(torch.zeros(2, 50, 99), horizon=10).shape
    torch.Size([2, 10, 99])
    """

    name = "scrnn"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        c = config
        d, K, T = self.d, self.mapping.n_joints, c.n_observed
        self.K, self.T = K, T
        self.H = H = d if c.hidden_reading == "literal" else c.hidden_size
        use_alpha_skel, use_alpha_joint, skel_ctx, joint_ctx = c.attention_flags
        # 1-2: skeleton attention and the SA-GRU (a plain GRU "w/o SCA")
        self.skeleton_attention = (
            SkeletonAttention(H, d, c.skel_attn_dim or d, c.tau_skel, c.skel_context_norm)
            if use_alpha_skel
            else UniformSkeletonAttention(c.skel_context_norm)
        )
        A = N_ACTIONS if c.action_one_hot else 0  # a one-hot action beside x (item 11)
        self.cell = (
            SAGRUCell(d, H, c.skel_context_in_candidate, A) if skel_ctx else GRUCell(d + A, H)
        )
        self.encoder_cell = GRUCell(d + A, H) if c.encoder == "separate" else None
        # 3: the pose read-out (none under "literal"; a second one for Eq. 21 under "split")
        self.readout = nn.Identity() if c.hidden_reading == "literal" else PoseReadout(H, d)
        self.readout_out = PoseReadout(H, d) if c.hidden_reading == "readout_split" else None
        # 5-6: joint attention and co-attention
        self.joint_attention = (
            JointAttention(K, c.joint_attn_dim, c.tau_joint, c.joint_pool, c.joint_attn_bias)
            if use_alpha_joint
            else Removed()
        )
        self.co_attention = CoAttention(c.joint_context_norm) if joint_ctx else Removed()
        # 7: the spatial GRU and its walk; 8: the gate
        self.spatial_gru = SpatialGRU(
            T + 1, K, c.spatial_weights, c.spatial_bias, c.spatial_weight_sharing,
            context=joint_ctx, context_in_candidate=c.joint_context_in_candidate,
        )  # fmt: skip
        self.order = joint_order(c.joint_order, K)  # Omega, 0-based
        self.visits = visit_readout_index(self.order, K, c.revisit_readout)
        self.gate = SpatialConfidenceGate(d, c.rho, c.rho_learnable)
        # residual_start "zero" / "damped" (item 14): s [d] scales Eq. 21's increment and
        # starts at 0, so a fresh model predicts zero (or damped) velocity
        self.increment_scale = (
            None if c.residual_start == "default" else nn.Parameter(torch.zeros(d))
        )
        if self.increment_scale is not None and c.start_scale == "joint_term":
            for r in (self.readout, self.readout_out):  # p from 0; s gates the joint term
                if r is not None:
                    nn.init.zeros_(r.W_p), nn.init.zeros_(r.b_p)

    # --- the encoder (item 4) --------------------------------------------------------

    def encode(self, F: torch.Tensor, label: torch.Tensor | None = None) -> torch.Tensor:
        """``h_0`` [B, H] from the observed frames ``F`` [B, T, d] (item 4)."""
        return encode_observed(self.config.encoder, self.cell, self.encoder_cell,
                               self.skeleton_attention, F, self.H, label)  # fmt: skip

    # --- the decoder -----------------------------------------------------------------

    def forward_pose(self, F, horizon, teacher=None, return_attention=False, label=None):
        """The model in its own dims: ``F`` [B, T, d] -> [B, horizon, d] (and the record).
        ``teacher`` [B, horizon, d]: frames fed back instead of the predictions; ``label``
        [B, 15]: the one-hot action beside every input (``action_one_hot``)."""
        B, T, d = F.shape
        if T != self.T:
            raise ConfigError(f"the model was built for n_observed = {self.T} frames, got {T}")
        record = AttentionRecord() if return_attention else None
        F_joints = F.reshape(B, T, self.K, 3).permute(0, 2, 3, 1)  # [B, K, 3, T]  M_k(:, 1:T)
        h = self.encode(F, label)  # h_0
        x = F[:, -1]  # x~_0 = x_T
        Q_S = F.new_zeros(B, 3, T + 1)  # the last walk state (q0_policy = "carry")
        poses = []
        for n in range(horizon):
            alpha_e, h_a = self.skeleton_attention(h, F)  # [B, T], [B, d]        (5)-(7)
            h = self.cell(with_label(x, label), h, h_a)  # [B, H]                 (8)-(11)
            p = self.readout(h)  # [B, d]  p_n = F^{(n)}(:, T+1) = m^joint        item 2
            M = torch.cat([F_joints, p.reshape(B, self.K, 3, 1)], -1)  # [B, K, 3, T+1]  (12)
            alpha_kl = self.joint_attention(M)  # [B, K, K]                       (13)-(14)
            O = self.co_attention(alpha_e, alpha_kl, M)  # [B, K, 3, T+1]        (15)-(16)
            states = self.spatial_gru(M, O, self.initial_walk_state(Q_S), self.order)  # (17)-(20)
            h_joint = h_joint_of(states, self.visits)  # [B, d]                  (21)
            gamma = self.gate(h_joint, p)  # [B, d]                              (22)
            x_n = self.output(x, h, p, gamma, h_joint, F[:, -1], self.drift_at(F, n))  # (21)
            Q_S = states[-1]
            poses.append(x_n)
            if record is not None:
                for name, value in (("alpha_skel", alpha_e), ("alpha_joint", alpha_kl),
                                    ("gamma", gamma)):  # fmt: skip
                    record.add(name, value)
            x = next_input(x_n, teacher, n)
        return torch.stack(poses, 1), (record.finish() if record is not None else None)

    def initial_walk_state(self, Q_S: torch.Tensor) -> torch.Tensor:
        """``Q_0`` of a walk: zeros, or the last state of the previous step's walk under
        ``q0_policy = "carry"`` (item 8; zeros at the first step)."""
        return Q_S if self.config.q0_policy == "carry" else torch.zeros_like(Q_S)

    def drift_at(self, F: torch.Tensor, n: int) -> torch.Tensor | None:
        """Step ``n``'s (from 0) damped drift [B, d] under ``residual_start = "damped"``."""
        damped = drift(self.config, F, n + 1)  # [B, n + 1, d] or None
        return None if damped is None else damped[:, n]

    def output(self, x_prev, h, p, gamma, h_joint, last_observed, damped=None) -> torch.Tensor:
        """Eq. 21: ``x~_n = (1/2)(p_n + gamma * h^joint)``; ``+ x~_{n-1}`` under
        ``residual`` (item 4); the state term is a second read-out under
        "readout_split"; constant dims are held at their last observed value. Under
        ``residual_start`` "zero" or "damped" the increment is ``s * (21)``, ``s`` [d]
        from 0 (``start_scale = "joint_term"``: ``(1/2)(p_n + s * gamma * h^joint)`` with
        ``W_p, b_p`` from 0), and "damped" adds the step's drift ``damped`` [B, d]."""
        state_term = p if self.readout_out is None else self.readout_out(h)
        s = self.increment_scale
        if s is not None and self.config.start_scale == "joint_term":
            x_n = 0.5 * (state_term + s * gamma * h_joint)  # (21), s on the joint term
        else:
            x_n = 0.5 * (state_term + gamma * h_joint)  # (21)
            x_n = x_n if s is None else s * x_n
        if damped is not None:
            x_n = x_n + damped
        if self.config.residual:
            x_n = x_prev + x_n
        return self.mapping.hold_constant(x_n, last_observed)
