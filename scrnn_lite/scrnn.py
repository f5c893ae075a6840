"""SC-RNN: the encoder over the observed frames and the decoder that rolls out any horizon.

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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from data_tools.skeleton import joint_order

from .attention import (
    JointAttention,
    SkeletonAttention,
    co_attention_context,
    uniform_context,
    uniform_joint_weights,
)
from .cells import SAGRUCell, SpatialConfidenceGate, SpatialGRU, visit_readout_index
from .config import ModelConfig
from .errors import ConfigError
from .fastpath import SharedWeight
from .mapping import PoseMapping


@dataclass
class AttentionRecord:
    """What one forward pass attended to, per decoding step (for inspection and plots).

    ``alpha_skel`` [B, T', T] (``None`` without skeleton attention), ``alpha_joint``
    [B, T', K, K] (``None`` without joint attention), ``gamma`` [B, T', d].
    """

    alpha_skel: torch.Tensor | None = None
    alpha_joint: torch.Tensor | None = None
    gamma: torch.Tensor | None = None
    steps: dict[str, list[torch.Tensor]] = field(default_factory=dict, repr=False)

    def add(self, name: str, value: torch.Tensor | None) -> None:
        if value is not None:
            self.steps.setdefault(name, []).append(value.detach())

    def finish(self) -> AttentionRecord:
        for name, values in self.steps.items():
            setattr(self, name, torch.stack(values, dim=1))
        self.steps = {}
        return self


class SCRNN(nn.Module):
    """The SC-RNN predictor: normalised frames [B, T, 99] and a horizon -> [B, horizon, 99].

    ``SCRNN(config, used_dims)``: ``config`` holds every switch (see
    :class:`~scrnn_lite.config.ModelConfig`); ``used_dims`` are the modelled dims of the
    normalisation statistics (``NormStats.used_dims``; default: the 54 that move in
    Human3.6M). Inputs and outputs are z-scored with the training statistics
    (:class:`~data_tools.normalization.NormStats`): to predict raw exponential maps, wrap
    the model in :class:`~scrnn_lite.evaluate.ModelPredictor`, or restore a trained one
    with ``load_run(run_dir).predictor()``.

    >>> model = SCRNN(ModelConfig(hidden_size=64))
    >>> model(torch.zeros(2, 50, 99), horizon=10).shape
    torch.Size([2, 10, 99])
    """

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__()
        self.config = config
        self.mapping = PoseMapping(config, used_dims)
        d, K, T = self.mapping.dim, self.mapping.n_joints, config.n_observed
        self.d, self.K, self.T = d, K, T
        self.literal = config.hidden_reading == "literal"
        H = d if self.literal else config.hidden_size
        self.H = H
        use_alpha_skel, use_alpha_joint, skel_ctx, joint_ctx = config.attention_flags
        self.use_alpha_skel = use_alpha_skel and (skel_ctx or joint_ctx)
        self.use_alpha_joint = use_alpha_joint and joint_ctx
        self.skel_context, self.joint_context = skel_ctx, joint_ctx

        self.cell = SAGRUCell(
            d, H, context=skel_ctx, context_in_candidate=config.skel_context_in_candidate
        )
        self.encoder_cell = SAGRUCell(d, H, context=False) if config.encoder == "separate" else None
        a_e = config.skel_attn_dim or d
        self.skeleton_attention = (
            SkeletonAttention(H, d, a_e, config.tau_skel, config.skel_context_norm)
            if self.use_alpha_skel
            else None
        )
        if self.literal:
            self.readout = self.readout_out = None
        else:
            self.readout = nn.Linear(H, d)  # W_p, b_p
            self.readout_out = nn.Linear(H, d) if config.hidden_reading == "readout_split" else None
        self.joint_attention = (
            JointAttention(
                K,
                config.joint_attn_dim,
                config.tau_joint,
                config.joint_pool,
                config.joint_attn_bias,
            )
            if self.use_alpha_joint
            else None
        )
        self.spatial_gru = SpatialGRU(
            T + 1,
            K,
            config.spatial_weights,
            config.spatial_bias,
            config.spatial_weight_sharing,
            context=joint_ctx,
            context_in_candidate=config.joint_context_in_candidate,
        )
        self.gate = SpatialConfidenceGate(d, config.rho, config.rho_learnable)
        self.order = joint_order(config.joint_order, K)
        self._stacked_cache: dict = {}
        self.readout_steps = visit_readout_index(self.order, K, config.revisit_readout)
        # [K, S]: row k averages the walk states that Eq. 21 reads for joint k
        readout = torch.zeros(K, len(self.order), dtype=torch.float64)  # exact 1/n
        for k, steps in enumerate(self.readout_steps):
            readout[k, steps] = 1.0 / len(steps)
        self.register_buffer("readout_matrix", readout, persistent=False)
        # column-wise readings only ever need the last column for the output (item 8)
        self.last_column_only = config.fast_path and self.spatial_gru.column_wise

    # --- pieces of one step --------------------------------------------------------

    def pose(self, h: torch.Tensor) -> torch.Tensor:
        """``p = W_p h + b_p`` [B, d] (item 2); the state itself under "literal"."""
        return h if self.readout is None else self.readout(h)

    def pose_out(self, h: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        """The state term of Eq. 21 (a second read-out under "readout_split")."""
        return p if self.readout_out is None else self.readout_out(h)

    def _state_weight(self, cell: SAGRUCell, attend: bool) -> torch.Tensor:
        """``[W_zh; W_rh]`` stacked with ``U_eh`` when attending: one matmul per step
        gives the gate terms and the attention query. Built once per forward pass."""
        if not attend:
            return cell.W_h.weight
        W_h, U_eh = cell.W_h.weight, self.skeleton_attention.U_eh.weight
        if torch.is_grad_enabled():
            return torch.cat([W_h, U_eh])
        # inference: reuse the stacked copy while neither weight has changed
        key = (id(cell), W_h.data_ptr(), W_h._version, U_eh.data_ptr(), U_eh._version)
        cached = self._stacked_cache.get(key)
        if cached is None:
            cached = torch.cat([W_h, U_eh])
            self._stacked_cache = {key: cached}  # one entry per cell at most
        return cached

    def _shared(self, W: torch.Tensor):
        """``x -> x W^T`` for a weight every step uses; under ``fast_path`` its gradient is
        computed once per backward pass (:class:`~scrnn_lite.fastpath.SharedWeight`)."""
        if self.config.fast_path:
            return SharedWeight(W)
        return lambda x: x @ W.T

    def _state_terms(self, W_state, h: torch.Tensor):
        """``[W_zh h; W_rh h]`` [B, 2H] and the query ``U_eh h`` [B, a_e] (or None)."""
        gq = W_state(h)
        if gq.shape[1] == 2 * self.H:
            return gq, None
        return gq[:, : 2 * self.H], gq[:, 2 * self.H :]

    def _skeleton_context(self, query, keys, F):
        """``alpha^e`` [B, T] and ``h_a`` [B, d] (Eq. 5-7), or their ablated forms."""
        if self.skeleton_attention is None:
            return None, uniform_context(F, self.config.skel_context_norm)
        alpha_skel = self.skeleton_attention.weights(query, keys)
        return alpha_skel, self.skeleton_attention.context(alpha_skel, F)

    # --- encoder -------------------------------------------------------------------

    def encode(self, F: torch.Tensor, keys: torch.Tensor | None) -> torch.Tensor:
        """``h_0`` [B, H]: the SA-GRU over ``x_1 .. x_{T-1}`` (item 4, ``encoder``)."""
        B = F.shape[0]
        h = F.new_zeros(B, self.H)
        how = self.config.encoder
        cell = self.encoder_cell if how == "separate" else self.cell
        with_context = how == "tied_context" and self.skel_context
        attend = with_context and self.skeleton_attention is not None
        # [B, T-1, 3H], hoisted out of the loop; unbind: one view per step, whose backward
        # stacks the gradients once instead of filling a zero tensor per step
        gx_all = cell.input_terms(F[:, :-1]).unbind(1)
        h_a_fixed = None
        if with_context and not attend:  # "w/o skeleton attention": h_a is the plain mean
            h_a_fixed = cell.context_terms(uniform_context(F, self.config.skel_context_norm))
        W_state = self._shared(self._state_weight(cell, attend))
        W_ch = self._shared(cell.W_ch.weight)
        for t in range(F.shape[1] - 1):
            gh, query = self._state_terms(W_state, h)
            ga = None
            if attend:
                _, h_a = self._skeleton_context(query, keys, F)
                ga = cell.context_terms(h_a)
            elif h_a_fixed is not None:
                ga = h_a_fixed
            h = cell.step(gx_all[t], h, gh, ga, W_ch)
        return h

    # --- decoder -------------------------------------------------------------------

    def forward(
        self,
        observed: torch.Tensor,
        horizon: int,
        teacher: torch.Tensor | None = None,
        return_attention: bool = False,
    ):
        """Normalised frames [B, T, 99] -> predictions [B, horizon, 99].

        ``teacher`` [B, horizon, 99]: ground-truth future frames fed to the decoder
        instead of its own predictions when ``decoder_feed = "ground_truth"`` (training
        only; ignored under "prediction").
        With ``return_attention`` also returns an :class:`AttentionRecord`.
        """
        F = self.mapping.select(observed)  # [B, T, d]: row j is the paper's F(:, j)
        feed_truth = teacher is not None and self.config.decoder_feed == "ground_truth"
        teacher_pose = self.mapping.select(teacher) if feed_truth else None
        poses, record = self.forward_pose(F, horizon, teacher_pose, return_attention)
        out = self.mapping.expand(poses, observed)
        return (out, record) if return_attention else out

    def forward_pose(
        self,
        F: torch.Tensor,  # [B, T, d]
        horizon: int,
        teacher: torch.Tensor | None = None,  # [B, horizon, d]
        return_attention: bool = False,
    ):
        """The model in its own dims: [B, T, d] -> [B, horizon, d] (and the record)."""
        B, T, d = F.shape
        if T != self.T:
            raise ConfigError(
                f"the model was built for n_observed = {self.T} observed frames, got {T}"
            )
        K = self.K
        record = AttentionRecord() if return_attention else None
        keys = self.skeleton_attention.keys(F) if self.skeleton_attention is not None else None
        h = self.encode(F, keys)

        # Terms that do not change while decoding, computed once per sequence.
        F_joints = F.reshape(B, T, K, 3).permute(0, 2, 3, 1)  # [B, K, 3, T]  M_k(:, 1:T)
        joint_sums = F_joints.sum(-1)  # [B, K, 3]  observed part of M_k 1
        cols = slice(T, T + 1) if self.last_column_only else None
        sgru = self.spatial_gru
        T1 = 1 if self.last_column_only else T + 1
        flat_fast = self.config.fast_path and sgru.flat_shared
        column_fast = self.last_column_only and sgru.column_shared
        # the joint order as an index tensor, for the fast walks
        order_index = torch.as_tensor(self.order, device=F.device)
        if not self.last_column_only:  # (else the observed columns never reach the output)
            M_obs = torch.cat([F_joints, F_joints.new_zeros(B, K, 3, 1)], -1)  # [B, K, 3, T+1]
            if flat_fast:
                observed_terms = sgru.flat_observed_terms(M_obs)  # [B*K, 3 gates * 3(T+1)]
                flat_weights = sgru.flat_weights(F.device)
            else:
                m_obs_terms = sgru.W_m(M_obs)  # [B, K, 3 gates, 3, T+1]
        use_alpha_skel_ctx = self.skel_context and self.skeleton_attention is not None
        h_a_terms_fixed = None
        if self.skel_context and self.skeleton_attention is None:
            h_a_terms_fixed = self.cell.context_terms(
                uniform_context(F, self.config.skel_context_norm)
            )
        Q_carry = None
        x_prev = F[:, -1]  # x~_0 = x_T
        last_observed = F[:, -1]
        outputs = []
        readout = self.readout_matrix.to(F.dtype)  # [K, S], cast once, not per frame
        W_state = self._shared(self._state_weight(self.cell, self.skeleton_attention is not None))
        W_ch = self._shared(self.cell.W_ch.weight)
        for n in range(horizon):
            # 1. skeleton attention with the query h_{n-1} (Eq. 5-7)
            gh, query = self._state_terms(W_state, h)
            alpha_skel, h_a = self._skeleton_context(query, keys, F)
            # 2. SA-GRU (Eq. 8-11)
            ga = self.cell.context_terms(h_a) if use_alpha_skel_ctx else h_a_terms_fixed
            h = self.cell.step(self.cell.input_terms(x_prev), h, gh, ga, W_ch)
            # 3. pose read-out, 4. feature map (Eq. 12)
            p = self.pose(h)  # [B, d]  = F^{(n)}(:, T+1) = m^joint
            p_joints = p.reshape(B, K, 3)
            # 5. joint attention (Eq. 13-14) and 6. co-attention (Eq. 15-16)
            O, alpha_joint = None, None
            if self.joint_context:
                if self.joint_attention is not None:
                    m_pooled = self.joint_attention.pooled(joint_sums + p_joints, T + 1)
                    alpha_joint = self.joint_attention(m_pooled)  # [B, K, K]
                    alpha_used = alpha_joint
                else:  # "w/o joint attention": alpha_kl = 1
                    alpha_used = uniform_joint_weights(B, K, F)
                G = self._G(F_joints, alpha_skel, p_joints)  # [B, K, 3, T1]
                O = co_attention_context(alpha_used, G, self.config.joint_context_norm)
            # 7. spatial GRU along the joint order (Eq. 17-20)
            Q0 = Q_carry if Q_carry is not None else p.new_zeros(B, 3, T1)
            if flat_fast:
                states = sgru.flat_walk(observed_terms, p_joints, O, Q0, flat_weights, order_index)
            else:
                if self.last_column_only:
                    m_terms = sgru.W_m(p_joints[..., None], columns=cols)  # [B, K, 3, 3, 1]
                else:
                    m_terms = m_obs_terms + sgru.W_m.last_column(p_joints)
                pre = sgru.input_terms(m_terms, O, cols)  # [B, K, 3 gates, 3, T1]
                if column_fast:
                    states = sgru.column_walk(pre, order_index, Q0)
                else:
                    states = sgru.walk(pre, self.order, Q0, cols)
            # states: [S, B, 3, T1], the walk's state after every step
            if self.config.q0_policy == "carry":
                Q_carry = states[-1]
            # 8. output with the spatial confidence gate (Eq. 21-22)
            h_joint = self._h_joint(states, readout)  # [B, d]
            gamma = self.gate(h_joint, p)
            x_n = 0.5 * (self.pose_out(h, p) + gamma * h_joint)
            if self.config.residual:
                x_n = x_prev + x_n
            x_n = self.mapping.hold_constant(x_n, last_observed)
            outputs.append(x_n)
            if record is not None:
                record.add("alpha_skel", alpha_skel)
                record.add("alpha_joint", alpha_joint)
                record.add("gamma", gamma)
            x_prev = teacher[:, n] if teacher is not None else x_n
        poses = torch.stack(outputs, dim=1)  # [B, horizon, d]
        return poses, (record.finish() if record is not None else None)

    def _G(self, F_joints, alpha_skel, p_joints):
        """``G_l = [F_a(l*, 1:T), p(l*)]`` [B, K, 3, T1] (Eq. 15), with
        ``F_a(:, j) = alpha^e_j F(:, j)`` (Eq. 7)."""
        if self.last_column_only:
            return p_joints[..., None]  # only the last column reaches the output
        F_a = F_joints if alpha_skel is None else F_joints * alpha_skel[:, None, None, :]
        return torch.cat([F_a, p_joints[..., None]], -1)

    def _h_joint(self, states: torch.Tensor, readout: torch.Tensor) -> torch.Tensor:
        """``h^joint = [Q_1(:, end); ...; Q_K(:, end)]`` [B, d] under ``revisit_readout``;
        ``readout`` [K, S] is ``self.readout_matrix`` in the states' dtype."""
        S, B = states.shape[:2]
        last = states[..., -1].reshape(S, B * 3)  # last column of every state
        per_joint = (readout @ last).reshape(self.K, B, 3)  # [K, B, 3]
        return per_joint.transpose(0, 1).reshape(B, self.d)
