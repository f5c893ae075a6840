"""The baselines of Table 3 behind SC-RNN's predictor interface (reading notes, item 13).

Every model here is built as ``Model(config, used_dims)`` and called as
``model(observed, horizon, teacher=None, return_attention=False)``: normalised frames
[B, T, 99] in, normalised frames [B, horizon, 99] out. Inside, a model works on the
``d`` dims of its joint set (``mapping.select``; the baselines default to
``joint_set = "all_varying"``, the 54 varying dims as in Martinez et al.) and the other
dims are filled on the way out (``mapping.expand``, ``dropped_dims_fill``).

The recurrent baselines share the encoder convention of Martinez et al. (item 4): the
encoder reads the observed frames ``x_1 .. x_{T-1}`` from a zero state, and the decoder
starts from ``x~_0 = x_T``. Decoding step ``n = 1..T'`` consumes ``x~_{n-1}`` and the
state, and produces ``x~_n``. Each predicted frame has its constant dims put back to
their last observed value (``mapping.hold_constant``) before it is fed back.

``decoder_feed = "prediction"``: the decoder always consumes its own predictions (the
sampling-based loss of Martinez et al.; ``teacher`` is ignored). ``"ground_truth"``: a
``teacher`` given (the ground-truth future, training only) replaces the fed-back
prediction, ``x~_{n-1} := x^_{n-1}`` for ``n >= 2`` (ERD and LSTM-3LR as trained in
the Structural-RNN code).

The noisy-input curriculum of ERD and LSTM-3LR (``config.input_noise_std``) corrupts
the inputs, observed frames and teacher frames alike; the trainer applies it, the
models never draw random numbers.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .attention import SkeletonAttention
from .cells import GRUCell, SAGRUCell, encode_observed
from .config import ModelConfig
from .errors import ConfigError
from .predictor import N_ACTIONS, AttentionRecord, Predictor, drift, next_input, with_label

# --- zero velocity ----------------------------------------------------------------------


class ZeroVelocity(Predictor):
    """Zero velocity (Martinez et al. 2017; the kit's sanity baseline, item 13).

    ``x~_n = x_T`` for ``n = 1..T'``, in all 99 dims (whatever the joint set and
    ``dropped_dims_fill``): the same predictions as ``data_tools.protocol.zero_velocity``.
    No parameters; the output is differentiable with respect to ``observed``.
    """

    name = "zero-velocity"
    min_observed = 1

    def forward(self, observed, horizon, teacher=None, return_attention=False, action=None):
        observed, horizon, _ = self.prepare_inputs(observed, horizon)
        B, _, D = observed.shape
        out = observed[:, -1:].expand(B, horizon, D).clone()  # [B, horizon, 99]
        return (out, None) if return_attention else out


class DampedVelocity(Predictor):
    """Damped velocity: the last observed velocity, halved at every step (no parameters).

    ``x~_n = x~_{n-1} + a^n (x_T - x_{T-1})`` for ``n = 1..T'``, ``x~_0 = x_T``, with
    ``a = config.damping`` (0.5), in all 99 dims; the pose drifts on by at most
    ``a / (1 - a)`` times the last step and then stands. A bar above zero-velocity: a
    model that does not beat it has not learned the basic dynamics of motion.
    """

    name = "damped-velocity"

    def forward(self, observed, horizon, teacher=None, return_attention=False, action=None):
        observed, horizon, _ = self.prepare_inputs(observed, horizon)
        a = self.config.damping
        v = observed[:, -1] - observed[:, -2]  # [B, 99], the last observed velocity
        n = torch.arange(1, horizon + 1, dtype=observed.dtype, device=observed.device)
        reach = (a**n).cumsum(0)  # [horizon]: sum_{m <= n} a^m
        out = observed[:, -1:] + reach[None, :, None] * v[:, None]  # [B, horizon, 99]
        return (out, None) if return_attention else out


# --- encode-then-roll-out recurrent baselines -------------------------------------------


class _Seq2Seq(Predictor):
    """A recurrent ``core`` run over the encoder frames, then rolled out one frame a step.

    ``core(u, state)``: inputs [B, L, d] and a state (``None`` = zero) -> outputs
    [B, L, d] and the new state; the prediction is ``x~_n = y_n`` or, with
    ``config.residual``, ``x~_n = x~_{n-1} + y_n``.

    When every decoder input is known in advance (``teacher`` given under
    ``decoder_feed = "ground_truth"``), the decoder runs over ``[x_T, x^_1 .. x^_{T'-1}]``
    in one call; :meth:`roll_out`, the step-by-step loop, gives the same numbers.
    """

    def core(self, u: torch.Tensor, state):
        raise NotImplementedError

    def _predict(self, y: torch.Tensor, x_prev: torch.Tensor) -> torch.Tensor:
        """``x~_n = y_n`` (+ ``x~_{n-1}`` under ``residual``); any leading shape [..., d]."""
        return x_prev + y if self.config.residual else y

    def forward_pose(self, F, horizon, teacher=None, return_attention=False, label=None):
        if teacher is None:
            return self.roll_out(F, horizon, label=label), None
        _, state = self.core(with_label(F[:, :-1], label), None)  # encoder: x_1 .. x_{T-1}
        inputs = torch.cat([F[:, -1:], teacher[:, : horizon - 1]], 1)  # [B, T', d]
        y, _ = self.core(with_label(inputs, label), state)  # [B, T', d], in one call
        d = drift(self.config, F, horizon)  # [B, T', d] or None
        y = y if d is None else y + d
        return self.mapping.hold_constant(self._predict(y, inputs), F[:, -1:]), None

    def roll_out(self, F, horizon: int, teacher=None, label=None) -> torch.Tensor:
        """The decoder step by step: [B, T, d] -> [B, horizon, d]; a one-hot ``label``
        [B, 15] goes beside every input frame (``action_one_hot``)."""
        _, state = self.core(with_label(F[:, :-1], label), None)  # encoder: x_1 .. x_{T-1}
        x_prev = F[:, -1]  # x~_0 = x_T
        d = drift(self.config, F, horizon)  # [B, horizon, d] or None
        outputs = []
        for n in range(horizon):
            y, state = self.core(with_label(x_prev[:, None], label), state)  # [B, 1, d]
            y = y[:, 0] if d is None else y[:, 0] + d[:, n]
            x_n = self.mapping.hold_constant(self._predict(y, x_prev), F[:, -1])
            outputs.append(x_n)
            x_prev = next_input(x_n, teacher, n)
        return torch.stack(outputs, dim=1)  # [B, horizon, d]


class ResGRU(_Seq2Seq):
    """Res-GRU, the residual sequence-to-sequence GRU of Martinez, Black and Romero
    (CVPR 2017); all of it from their code (item 13).

    One GRU of ``H = hidden_size`` (1024) units shared by the encoder and the decoder
    ("tied"), a linear read-out ``H -> d`` and a residual connection, trained with the
    sampling-based loss (``decoder_feed = "prediction"``)::

        r_n = sigma(W_ir x~_{n-1} + b_ir + W_hr h_{n-1} + b_hr)
        z_n = sigma(W_iz x~_{n-1} + b_iz + W_hz h_{n-1} + b_hz)
        c_n = tanh(W_ic x~_{n-1} + b_ic + r_n * (W_hc h_{n-1} + b_hc))
        h_n = (1 - z_n) * c_n + z_n * h_{n-1}
        x~_n = x~_{n-1} + W h_n + b          (residual = True; x~_n = W h_n + b otherwise)

    These are ``torch.nn.GRU``'s equations; TensorFlow's ``GRUCell`` of the original
    code applies ``r`` before ``W_hc`` and has one bias per gate, 3H parameters fewer.
    Their best variant also feeds a one-hot action label (15 dims) beside every input
    frame: ``action_one_hot = true`` (item 11; off by default). The encoder runs over
    ``x_1 .. x_{T-1}`` in one ``nn.GRU`` call.
    """

    name = "resgru"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        self.H = config.hidden_size
        A = N_ACTIONS if config.action_one_hot else 0  # [x; a]: a one-hot action (item 11)
        self.gru = nn.GRU(self.d + A, self.H, batch_first=True)  # tied: encoder and decoder
        self.readout = nn.Linear(self.H, self.d)  # W, b
        if config.residual_start != "default":  # the increment is 0 at step 0
            nn.init.zeros_(self.readout.weight)
            nn.init.zeros_(self.readout.bias)

    def core(self, u, state):
        h_seq, h = self.gru(u, state)  # [B, L, H], [1, B, H]
        return self.readout(h_seq), h  # [B, L, d]


def _mlp(sizes: list[int], relu_last: bool) -> nn.Sequential:
    """Linear layers ``sizes[0] -> sizes[1] -> ...`` with a ReLU between them (and after
    the last one when ``relu_last``)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if relu_last or i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ERD(_Seq2Seq):
    """ERD, the Encoder-Recurrent-Decoder of Fragkiadaki et al. (ICCV 2015), in the form
    of the Structural-RNN code's Human3.6M version (code, item 13).

    With the default sizes ``erd_encoder_sizes = (500, 500)``, ``num_layers = 2``,
    ``hidden_size = 1000``, ``erd_decoder_sizes = (500, 100)``::

        e_n = W_e2 relu(W_e1 x~_{n-1} + b_e1) + b_e2                 (FC 500 ReLU, FC 500)
        h^1_n, c^1_n = LSTM_1(e_n, h^1_{n-1}, c^1_{n-1})             (2 x LSTM 1000)
        h^2_n, c^2_n = LSTM_2(h^1_n, h^2_{n-1}, c^2_{n-1})
        x~_n = W_d3 relu(W_d2 relu(W_d1 h^2_n + b_d1) + b_d2) + b_d3 (FC 500 ReLU, FC 100
                                                                      ReLU, linear to d)

    (``+ x~_{n-1}`` with ``residual``, off by default.) The paper trains it to predict
    the next frame from ground-truth inputs: ``decoder_feed = "ground_truth"`` by
    default. The inputs are corrupted by Gaussian noise on a curriculum
    (``config.input_noise_std``); the trainer does that, not the model.
    """

    name = "erd"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        self.H = config.hidden_size
        enc = [self.d, *config.erd_encoder_sizes]
        self.encoder = _mlp(enc, relu_last=False)  # d -> 500 -> 500
        self.lstm = nn.LSTM(enc[-1], self.H, num_layers=config.num_layers, batch_first=True)
        dec = [self.H, *config.erd_decoder_sizes]
        self.decoder = nn.Sequential(  # H -> 500 -> 100 -> d
            _mlp(dec, relu_last=True), nn.Linear(dec[-1], self.d)
        )

    def core(self, u, state):
        e = self.encoder(u)  # [B, L, 500]
        h_seq, state = self.lstm(e, state)  # [B, L, H]; (h, c) [num_layers, B, H] each
        return self.decoder(h_seq), state  # [B, L, d]


class LSTM3LR(_Seq2Seq):
    """LSTM-3LR of Fragkiadaki et al. (ICCV 2015): three stacked LSTM layers with a
    linear read-out (paper); 1000 units per layer, skip connections from the input to
    every layer and from every layer to the output (Structural-RNN code, item 13).

    With ``L = num_layers`` (3) layers of ``H = hidden_size`` (1000) units::

        h^1_n = LSTM_1(x~_{n-1}, h^1_{n-1})
        h^l_n = LSTM_l([x~_{n-1}; h^{l-1}_n], h^l_{n-1}),       l = 2..L
        x~_n = W [h^1_n; ...; h^L_n] + b                        (W [d, L H])

    (cell states left out; ``+ x~_{n-1}`` with ``residual``, off by default.) Trained
    like ERD on noisy ground-truth inputs (``decoder_feed = "ground_truth"``); the noise
    (``config.input_noise_std``) is applied by the trainer, not by the model.
    """

    name = "lstm3lr"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        self.H = H = config.hidden_size
        d = self.d
        self.layers = nn.ModuleList(
            nn.LSTM(d if l == 0 else d + H, H, batch_first=True) for l in range(config.num_layers)
        )
        self.readout = nn.Linear(config.num_layers * H, d)  # W, b

    def core(self, u, state):
        states = state if state is not None else [None] * len(self.layers)
        h_seq, outputs, new_states = None, [], []
        for layer, s in zip(self.layers, states):
            inp = u if h_seq is None else torch.cat([u, h_seq], -1)  # [B, L, d (+ H)]
            h_seq, s = layer(inp, s)  # [B, L, H]
            outputs.append(h_seq)
            new_states.append(s)
        return self.readout(torch.cat(outputs, -1)), new_states  # [B, L, d]


# --- MHU ---------------------------------------------------------------------------------


class MHU(Predictor):
    """MHU of Tang, Ma, Liu and Zheng (IJCAI 2018), in the kit's assumed form (item 13).

    From the paper: a motion context that summarises all observed frames with respect to
    the current prediction (an attention over the history), and a modified highway unit
    that estimates the next pose from that context while able to leave motionless joints
    unchanged. Assumed, since the paper gives no equations: the SA-GRU encoder/decoder of
    item 4 (``H = hidden_size``, 1024) with SC-RNN's skeleton attention (Eq. 5-7), and a
    highway output with a carry gate. Decoding step ``n``::

        alpha^e = softmax(w_e^T tanh(U_eh h_{n-1} + U_ef x_j + b_e), tau_1)      (Eq. 5-6)
        h_a = (1/T) sum_j alpha^e_j x_j                                            (Eq. 7)
        h_n = SA-GRU(x~_{n-1}, h_{n-1}, h_a)                                  (Eq. 8-11)
        g = sigma(W_g [h_n; h_a; x~_{n-1}] + b_g)                 (carry gate, assumed)
        x~_n = g * (W_o [h_n; h_a] + b_o) + (1 - g) * x~_{n-1}        (highway, assumed)

    ``g -> 0`` carries the previous frame over (a motionless joint); ``g -> 1`` takes the
    read-out of the state and the context. The encoder follows ``config.encoder`` as in
    SC-RNN (default ``"tied_context"``: the same cell over ``x_1 .. x_{T-1}``, with the
    context). Also assumed: the initialisation (PyTorch's defaults, ``b_g`` included),
    and the gram loss it is trained with is in :mod:`scrnn_lite.losses` (item 10).
    ``return_attention`` gives a record with ``alpha_skel`` [B, horizon, T].
    """

    name = "mhu"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        if config.residual:
            raise ConfigError(
                "residual = true is not defined for mhu: its carry gate already mixes in "
                "the previous frame"
            )
        d, H = self.d, config.hidden_size
        self.H = H
        self.cell = SAGRUCell(d, H, config.skel_context_in_candidate)
        self.encoder_cell = GRUCell(d, H) if config.encoder == "separate" else None
        self.skeleton_attention = SkeletonAttention(
            H, d, config.skel_attn_dim or d, config.tau_skel, config.skel_context_norm
        )
        self.W_o = nn.Linear(H + d, d)  # W_o, b_o on [h_n; h_a]
        self.W_g = nn.Linear(H + 2 * d, d)  # W_g, b_g on [h_n; h_a; x~_{n-1}]

    def encode(self, F: torch.Tensor) -> torch.Tensor:
        """``h_0`` [B, H] from the observed frames ``F`` [B, T, d] (item 4)."""
        return encode_observed(self.config.encoder, self.cell, self.encoder_cell,
                               self.skeleton_attention, F, self.H)  # fmt: skip

    def forward_pose(self, F, horizon, teacher=None, return_attention=False, label=None):
        record = AttentionRecord() if return_attention else None
        h = self.encode(F)  # h_0 [B, H]
        x_prev = F[:, -1]  # x~_0 = x_T
        outputs = []
        for n in range(horizon):
            alpha_skel, h_a = self.skeleton_attention(h, F)  # [B, T], [B, d]   (5)-(7)
            h = self.cell(x_prev, h, h_a)  # (8)-(11)
            g = torch.sigmoid(self.W_g(torch.cat([h, h_a, x_prev], -1)))  # [B, d]
            x_n = g * self.W_o(torch.cat([h, h_a], -1)) + (1 - g) * x_prev  # [B, d]
            x_n = self.mapping.hold_constant(x_n, F[:, -1])
            outputs.append(x_n)
            if record is not None:
                record.add("alpha_skel", alpha_skel)
            x_prev = next_input(x_n, teacher, n)
        poses = torch.stack(outputs, dim=1)  # [B, horizon, d]
        return poses, (record.finish() if record is not None else None)
