"""SC-RNN computed faster: the same function as the reference
:class:`scrnn_lite.scrnn.SCRNN`, from the same parameters (one ``state_dict`` layout),
with the work reordered. The tests hold outputs and gradients of the two together at
1e-12 in float64, for every reading, ablation and order.

What is done differently, and why:

- the paper's matrices are stacked once per forward pass (:class:`StackedCell`,
  :class:`~scrnn_lite.fast.spatial.StackedSpatial`), so that one matmul serves all
  gates; under inference the stacked copies are reused while no parameter changes;
- the input terms of the encoder frames, the skeleton-attention keys ``U_ef F + b_e``,
  the observed columns' terms of the spatial GRU and the time sums of the joints are
  computed once per sequence; the state terms and the attention query share one matmul;
- the encoder's steps (the tied SA-GRU with its skeleton attention) run in C on
  PyTorch's BLAS, one call forward and one backward (:mod:`scrnn_lite.fast.native_encoder`),
  where a compiler is there; else in PyTorch, step by step;
- weights used by every step of a recurrence get their gradient once per backward pass
  (:class:`~scrnn_lite.fast.walk.SharedWeight`), and the spatial GRU's walk has a
  hand-written backward (:class:`~scrnn_lite.fast.walk.FlatWalk`), in C in training
  (:mod:`scrnn_lite.fast.native_train`) and for a few sequences at prediction
  (:mod:`scrnn_lite.fast.native`);
- under a column-wise reading only the last column of the spatial GRU is computed: the
  others never reach the output (reading notes, item 8);
- ``tanh`` is computed as ``2 sigmoid(2u) - 1`` where it is dear: in the skeleton
  attention (``[B, T, a_e]`` at every step) and in the walk (330 steps a training step at
  T' = 10). PyTorch's CPU ``tanh`` costs about five times its ``sigmoid`` (measured on
  AVX-512, torch 2.13: 430 against 64 us on ``[32, 50, 51]``). The factor 2 is folded into
  weights stacked once per pass, and in the attention the ``- 1`` goes too: the softmax
  does not change when a constant is added to every score.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as nnf

from ..attention import JointAttention, SkeletonAttention, uniform_context
from ..cells import SAGRUCell
from ..config import ModelConfig
from ..errors import ConfigError
from ..predictor import AttentionRecord, drift, next_input
from ..scrnn import SCRNN, PoseReadout
from . import native_encoder, spatial
from .walk import SharedWeight


class StackedCell(NamedTuple):
    """An SA-GRU's matrices stacked by gate (H = state size, d = input size)."""

    W_x: torch.Tensor  # [3H, d]  [W_zx; W_rx; W_cx]
    b_x: torch.Tensor  # [3H]  [b_z; b_r; b_c]
    W_state: torch.Tensor  # [2H (+ a_e), H]  [W_zh; W_rh (; 2 U_eh)]: gates and query at once
    W_ch: torch.Tensor  # [H, H]
    W_a: torch.Tensor | None  # [2H | 3H, d]  [W_za; W_ra (; W_ca)], None without context


def stack_cell(cell, U_eh: torch.Tensor | None) -> StackedCell:
    """:class:`StackedCell` of a reference cell; ``U_eh`` joins the state matrix when the
    cell's steps attend, doubled (the query of :meth:`FastSCRNN._attention` is ``2 U_eh h``)."""
    W_a = None
    if isinstance(cell, SAGRUCell):
        W_a = torch.cat([cell.W_za, cell.W_ra, *([cell.W_ca] if cell.W_ca is not None else [])])
    state = [cell.W_zh, cell.W_rh, *([2 * U_eh] if U_eh is not None else [])]
    return StackedCell(
        W_x=torch.cat([cell.W_zx, cell.W_rx, cell.W_cx]),
        b_x=torch.cat([cell.b_z, cell.b_r, cell.b_c]),
        W_state=torch.cat(state),
        W_ch=cell.W_ch,
        W_a=W_a,
    )


def input_terms(sc: StackedCell, label: torch.Tensor | None, d: int):
    """The input matrix and bias of the frames: ``W_x [x; a] + b_x = W_x[:, :d] x +
    (b_x + W_x[:, d:] a)``, the label's term a bias [B, 3H] per sequence (item 11)."""
    if label is None:
        return sc.W_x, sc.b_x
    return sc.W_x[:, :d], sc.b_x + label @ sc.W_x[:, d:].T


class Stacked(NamedTuple):
    """Every stacked weight of one forward pass."""

    cell: StackedCell  # the decoder's (and the tied encoder's) SA-GRU
    encoder: StackedCell | None  # the "separate" encoder's GRU
    spatial: spatial.StackedSpatial
    w_e2: torch.Tensor | None  # [a_e]  2 w_e (Eq. 5), None without skeleton attention


def gru_step(H: int, in_candidate: bool, gx, h, gh, ga, W_ch) -> torch.Tensor:
    """Eq. 8-11 from precomputed terms: ``gx`` [B, 3H] input terms, ``gh`` [B, 2H]
    ``[W_zh h; W_rh h]``, ``ga`` [B, 2H | 3H] context terms (or None), ``W_ch`` a callable
    ``x -> x W_ch^T``. Returns ``h'`` [B, H]."""
    zr = gx[:, : 2 * H] + gh
    if ga is not None:
        zr = zr + ga[:, : 2 * H]
    z, r = torch.sigmoid(zr).chunk(2, dim=-1)
    c_in = gx[:, 2 * H :]
    if ga is not None and in_candidate:
        c_in = c_in + ga[:, 2 * H :]
    c = torch.tanh(c_in + W_ch(r * h))
    return torch.lerp(h, c, z)  # (1 - z) * h + z * c


class FastSCRNN(SCRNN):
    """:class:`~scrnn_lite.scrnn.SCRNN` with the fast decoder: the same parameters, the
    same predictions (to rounding), faster. :func:`scrnn_lite.registry.build_model`
    builds it by default."""

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        K = self.K
        self.attends = isinstance(self.skeleton_attention, SkeletonAttention)
        self.skel_context = isinstance(self.cell, SAGRUCell)
        self.joint_context = config.attention_flags[3]
        self.learned_joint = isinstance(self.joint_attention, JointAttention)
        self.column_wise = config.spatial_weights != "flatten"
        self.shared_spatial = config.spatial_weight_sharing == "shared"
        # [K, S]: row k averages the walk states that Eq. 21 reads for joint k
        readout = torch.zeros(K, len(self.order), dtype=torch.float64)  # exact 1/n
        for k, steps in enumerate(self.visits):
            readout[k, steps] = 1.0 / len(steps)
        self.register_buffer("readout_matrix", readout, persistent=False)
        self._inference_cache: tuple | None = None

    # --- weights -------------------------------------------------------------------

    def stacked(self) -> Stacked:
        """The stacked weights; under inference, reused while no parameter changed."""
        if torch.is_grad_enabled():
            return self._stack()
        key = tuple((p.data_ptr(), p._version, p.dtype, p.device) for p in self.parameters())
        if self._inference_cache is None or self._inference_cache[0] != key:
            with torch.no_grad():
                self._inference_cache = (key, self._stack())
        return self._inference_cache[1]

    def _stack(self) -> Stacked:
        U_eh = self.skeleton_attention.U_eh if self.attends else None
        c = self.config
        return Stacked(
            cell=stack_cell(self.cell, U_eh),
            encoder=stack_cell(self.encoder_cell, None) if self.encoder_cell is not None else None,
            spatial=spatial.stack_spatial(self.spatial_gru, c.spatial_weights, self.T + 1,
                                          c.joint_context_in_candidate),
            w_e2=2 * self.skeleton_attention.w_e if self.attends else None,
        )  # fmt: skip

    # --- pieces of one step --------------------------------------------------------

    def _attention(self, query2, keys2, F, w_e2):
        """``alpha^e`` [B, T] and ``h_a`` [B, d] (Eq. 5-7) from the doubled query ``2 U_eh h``
        [B, a_e], keys ``2 (U_ef F + b_e)`` [B, T, a_e] and ``2 w_e``. With ``tanh u = 2
        sigmoid(2u) - 1``, Eq. 5's score is ``beta = w_e^T tanh u = 2 w_e^T sigmoid(2u) -
        sum(w_e)``; the softmax drops the constant, so it is not computed."""
        beta = torch.sigmoid(query2[:, None, :] + keys2) @ w_e2  # [B, T]  beta + sum(w_e)
        tau = self.config.tau_skel
        alpha = torch.softmax(beta if tau == 1 else beta / tau, dim=-1)
        h_a = (alpha[:, None, :] @ F)[:, 0]  # [B, d]
        return alpha, (h_a / F.shape[1] if self.config.skel_context_norm == "mean_T" else h_a)

    def _joint_weights(self, m_sum):
        """``alpha_kl`` [B, K, K] (Eq. 13-14) from ``M_k 1`` [B, K, 3]."""
        ja = self.joint_attention
        m = m_sum / (self.T + 1) if self.config.joint_pool == "mean" else m_sum
        u = nnf.linear(m, ja.U_cb)  # [B, K, a_c]
        v = nnf.linear(m, ja.U_cm) + ja.b_c  # [B, K, a_c]
        beta = torch.tanh(u[:, :, None, :] + v[:, None, :, :]) @ ja.w_c  # [B, K, K]
        beta = beta.masked_fill(ja.eye, float("-inf"))
        tau = self.config.tau_joint
        return torch.softmax(beta if tau == 1 else beta / tau, dim=-1)

    def _context(self, alpha_kl, G):
        """Eq. 15-16 as one batched matmul (the zero diagonal drops l = k)."""
        K = alpha_kl.shape[-1]
        O = alpha_kl @ G.reshape(*G.shape[:2], -1)  # [B, K, 3(T+1)]
        if self.config.joint_context_norm == "mean_K_minus_1":
            O = O / (K - 1)
        return O.reshape(G.shape)

    @staticmethod
    def _readout(readout, h):
        """``W_p h + b_p`` in one operation (the state itself under "literal")."""
        return nnf.linear(h, readout.W_p, readout.b_p) if isinstance(readout, PoseReadout) else h

    def _h_joint(self, states, readout):
        S, B = states.shape[:2]
        last = states[..., -1].reshape(S, B * 3)  # last column of every state
        per_joint = (readout @ last).reshape(self.K, B, 3)  # [K, B, 3]
        return per_joint.transpose(0, 1).reshape(B, self.d)

    # --- encoder -------------------------------------------------------------------

    def _encode(self, F, keys2, W: Stacked, label=None) -> torch.Tensor:
        how = self.config.encoder
        sc = W.encoder if how == "separate" else W.cell
        in_candidate = how != "separate" and self.config.skel_context_in_candidate
        with_context = how == "tied_context" and self.skel_context
        attend = with_context and self.attends
        h = F.new_zeros(F.shape[0], self.H)
        W_x, b_x = input_terms(sc, label, self.d)
        # the frames' input terms [B, T-1, 3H], hoisted out of the loop
        gx = (nnf.linear(F[:, :-1], W_x, b_x) if label is None
              else nnf.linear(F[:, :-1], W_x) + b_x[:, None])  # fmt: skip
        if attend and native_encoder.usable(gx, keys2, F, sc.W_state, sc.W_a, sc.W_ch):
            scale = 1 / F.shape[1] if self.config.skel_context_norm == "mean_T" else 1.0
            inv_tau = 1 / self.config.tau_skel
            args = (gx, keys2, F, sc.W_state, sc.W_a, sc.W_ch, W.w_e2, inv_tau, scale)
            return native_encoder.Encoder.apply(*args)  # all steps in C
        # unbind: one view per step, whose backward stacks the gradients once instead of
        # filling a zero tensor per step
        gx_all = gx.unbind(1)
        ga_fixed = None
        if with_context and not attend:  # "w/o skeleton attention": h_a is the plain mean
            ga_fixed = nnf.linear(uniform_context(F, self.config.skel_context_norm), sc.W_a)
        W_state = SharedWeight(sc.W_state if attend else sc.W_state[: 2 * self.H])
        W_ch = SharedWeight(sc.W_ch)
        W_a = SharedWeight(sc.W_a) if attend else None
        for t in range(F.shape[1] - 1):
            gq = W_state(h)
            ga = ga_fixed
            if attend:
                _, h_a = self._attention(gq[:, 2 * self.H :], keys2, F, W.w_e2)
                ga = W_a(h_a)
            h = gru_step(self.H, in_candidate, gx_all[t], h, gq[:, : 2 * self.H], ga, W_ch)
        return h

    # --- decoder -------------------------------------------------------------------

    def forward_pose(self, F, horizon, teacher=None, return_attention=False, label=None):
        B, T, d = F.shape
        if T != self.T:
            raise ConfigError(f"the model was built for n_observed = {self.T} frames, got {T}")
        K, H, c = self.K, self.H, self.config
        W = self.stacked()
        sp, sc = W.spatial, W.cell
        record = AttentionRecord() if return_attention else None
        sa = self.skeleton_attention
        # doubled, as _attention takes them: 2 (U_ef F + b_e), [B, T, a_e]
        keys2 = nnf.linear(F, 2 * sa.U_ef, 2 * sa.b_e) if self.attends else None
        h = self._encode(F, keys2, W, label)
        W_x, b_x = input_terms(sc, label, d)  # the label's terms: a bias per sequence

        # Terms that do not change while decoding, computed once per sequence.
        F_joints = F.reshape(B, T, K, 3).permute(0, 2, 3, 1)  # [B, K, 3, T]  M_k(:, 1:T)
        joint_sums = F_joints.sum(-1)  # [B, K, 3]  observed part of M_k 1
        last_only = self.column_wise  # only the last column reaches the output
        cols = slice(T, T + 1) if last_only else None
        T1 = 1 if last_only else T + 1
        flat_fast = not self.column_wise and self.shared_spatial
        column_fast = last_only and self.shared_spatial
        order_index = torch.as_tensor(self.order, device=F.device)
        if not last_only:
            M_obs = torch.cat([F_joints, F_joints.new_zeros(B, K, 3, 1)], -1)  # [B, K, 3, T+1]
            if flat_fast:
                observed_terms = spatial.flat_observed_terms(sp, M_obs)  # [B*K, 3 * 3(T+1)]
                flat_weights = spatial.flat_weights(sp, F.device)
            else:
                m_obs_terms = spatial.apply(sp, sp.W_m, M_obs)  # [B, K, 3 gates, 3, T+1]
        ga_fixed = None
        if self.skel_context and not self.attends:
            ga_fixed = nnf.linear(uniform_context(F, self.config.skel_context_norm), sc.W_a)
        Q_carry = None
        x_prev = F[:, -1]  # x~_0 = x_T
        last_observed = F[:, -1]
        damped = drift(c, F, horizon)  # [B, horizon, d] or None (residual_start "damped")
        outputs = []
        readout = self.readout_matrix.to(F.dtype)  # [K, S], cast once, not per frame
        W_state = SharedWeight(sc.W_state)
        W_ch = SharedWeight(sc.W_ch)
        W_a = SharedWeight(sc.W_a) if self.skel_context and self.attends else None
        for n in range(horizon):
            # 1. skeleton attention with the query h_{n-1} (Eq. 5-7)
            gq = W_state(h)
            alpha_skel = None
            if self.attends:
                alpha_skel, h_a = self._attention(gq[:, 2 * H :], keys2, F, W.w_e2)
            # 2. SA-GRU (Eq. 8-11)
            ga = W_a(h_a) if W_a is not None else ga_fixed
            gx = nnf.linear(x_prev, W_x, b_x) if label is None else nnf.linear(x_prev, W_x) + b_x
            h = gru_step(H, c.skel_context_in_candidate, gx, h, gq[:, : 2 * H], ga, W_ch)
            # 3. pose read-out, 4. feature map (Eq. 12)
            p = self._readout(self.readout, h)  # [B, d]  = F^{(n)}(:, T+1) = m^joint
            p_joints = p.reshape(B, K, 3)
            # 5. joint attention (Eq. 13-14) and 6. co-attention (Eq. 15-16)
            O, alpha_joint = None, None
            if self.joint_context:
                if self.learned_joint:
                    alpha_joint = self._joint_weights(joint_sums + p_joints)  # [B, K, K]
                    alpha_used = alpha_joint
                else:  # "w/o joint attention": alpha_kl = 1
                    eye = torch.eye(K, dtype=F.dtype, device=F.device)
                    alpha_used = (torch.ones_like(eye) - eye).expand(B, K, K)
                if last_only:
                    G = p_joints[..., None]  # only the last column reaches the output
                else:
                    F_a = F_joints if alpha_skel is None else F_joints * alpha_skel[:, None, None]
                    G = torch.cat([F_a, p_joints[..., None]], -1)  # [B, K, 3, T+1]
                O = self._context(alpha_used, G)
            # 7. spatial GRU along the joint order (Eq. 17-20)
            Q0 = Q_carry if Q_carry is not None else p.new_zeros(B, 3, T1)
            if flat_fast:
                states = spatial.flat_walk_terms(sp, observed_terms, p_joints, O, Q0,
                                                 flat_weights, order_index)  # fmt: skip
            else:
                if last_only:
                    m_terms = spatial.apply(sp, sp.W_m, p_joints[..., None], columns=cols)
                else:
                    m_terms = m_obs_terms + spatial.last_column(sp, sp.W_m, p_joints)
                pre = spatial.input_terms(sp, m_terms, O, cols)  # [B, K, 3 gates, 3, T1]
                if column_fast:
                    states = spatial.column_walk(sp, pre, order_index, Q0)
                else:
                    states = spatial.walk(sp, pre, self.order, Q0, cols)
            # states: [S, B, 3, T1], the walk's state after every step
            if c.q0_policy == "carry":
                Q_carry = states[-1]
            # 8. output with the spatial confidence gate (Eq. 21-22)
            h_joint = self._h_joint(states, readout)  # [B, d]
            g = self.gate
            f_h = torch.tanh(nnf.linear(h_joint, g.W_fh, g.b_h))
            f_m = torch.tanh(nnf.linear(p, g.W_fm, g.b_m))
            gamma = torch.exp(-g.rho * (f_h - f_m) ** 2)
            state_term = p if self.readout_out is None else self._readout(self.readout_out, h)
            s = self.increment_scale
            if s is not None and c.start_scale == "joint_term":
                x_n = 0.5 * (state_term + s * gamma * h_joint)
            else:
                x_n = 0.5 * (state_term + gamma * h_joint)
                x_n = x_n if s is None else s * x_n
            if damped is not None:
                x_n = x_n + damped[:, n]
            if c.residual:
                x_n = x_prev + x_n
            x_n = self.mapping.hold_constant(x_n, last_observed)
            outputs.append(x_n)
            if record is not None:
                record.add("alpha_skel", alpha_skel)
                record.add("alpha_joint", alpha_joint)
                record.add("gamma", gamma)
            x_prev = next_input(x_n, teacher, n)
        poses = torch.stack(outputs, dim=1)  # [B, horizon, d]
        return poses, (record.finish() if record is not None else None)
