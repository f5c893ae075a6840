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
from .cells import SAGRUCell
from .config import ModelConfig
from .errors import ConfigError
from .mapping import PoseMapping
from .scrnn import AttentionRecord

# --- the shared interface -------------------------------------------------------------


class _Predictor(nn.Module):
    """The predictor interface: 99-d frames in and out, the model's own dims inside."""

    name = ""  # the config's model name this class implements
    min_observed = 2  # the encoder reads x_1 .. x_{T-1}: at least one frame

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__()
        if config.model != self.name:
            raise ConfigError(
                f"{type(self).__name__} implements model {self.name!r}, "
                f"but the config's model is {config.model!r}"
            )
        self.config = config
        self.mapping = PoseMapping(config, used_dims)
        self.d = self.mapping.dim

    def forward(
        self,
        observed: torch.Tensor,  # [B, T, 99] normalised
        horizon: int,
        teacher: torch.Tensor | None = None,  # [B, horizon, 99] ground-truth future
        return_attention: bool = False,
    ):
        """Normalised frames [B, T, 99] -> predictions [B, horizon, 99].

        With ``return_attention`` also returns the attention record (``None`` for the
        models that do not attend).
        """
        self._check_inputs(observed, horizon, teacher)
        F = self.mapping.select(observed)  # [B, T, d]
        feed_truth = teacher is not None and self.config.decoder_feed == "ground_truth"
        teacher_pose = self.mapping.select(teacher) if feed_truth else None  # [B, horizon, d]
        poses, record = self.forward_pose(F, horizon, teacher_pose, return_attention)
        out = self.mapping.expand(poses, observed)  # [B, horizon, 99]
        return (out, record) if return_attention else out

    def forward_pose(self, F, horizon, teacher=None, return_attention=False):
        """The model in its own dims: [B, T, d] -> ([B, horizon, d], record or None)."""
        raise NotImplementedError

    def _check_inputs(self, observed, horizon, teacher) -> None:
        if observed.dim() != 3:
            raise ConfigError(f"observed must be [B, T, 99], got shape {tuple(observed.shape)}")
        if observed.shape[1] < self.min_observed:
            raise ConfigError(
                f"{type(self).__name__} needs at least {self.min_observed} observed frames, "
                f"got {observed.shape[1]}"
            )
        if horizon < 1:
            raise ConfigError(f"horizon must be >= 1, got {horizon}")
        if teacher is not None and teacher.shape[1] < horizon - 1:
            raise ConfigError(
                f"teacher has {teacher.shape[1]} frames; horizon {horizon} needs at least "
                f"{horizon - 1}"
            )


# --- zero velocity ----------------------------------------------------------------------


class ZeroVelocity(_Predictor):
    """Zero velocity (Martinez et al. 2017; the kit's sanity baseline, item 13).

    ``x~_n = x_T`` for ``n = 1..T'``, in all 99 dims (whatever the joint set and
    ``dropped_dims_fill``): the same predictions as ``data_tools.protocol.zero_velocity``.
    No parameters; the output is differentiable with respect to ``observed``.
    """

    name = "zero-velocity"
    min_observed = 1

    def forward(self, observed, horizon, teacher=None, return_attention=False):
        self._check_inputs(observed, horizon, None)
        B, _, D = observed.shape
        out = observed[:, -1:].expand(B, horizon, D).clone()  # [B, horizon, 99]
        return (out, None) if return_attention else out


# --- encode-then-roll-out recurrent baselines -------------------------------------------


class _Seq2Seq(_Predictor):
    """A recurrent ``core`` run over the encoder frames, then rolled out one frame a step.

    ``core(u, state)``: inputs [B, L, d] and a state (``None`` = zero) -> outputs
    [B, L, d] and the new state; the prediction is ``x~_n = y_n`` or, with
    ``config.residual``, ``x~_n = x~_{n-1} + y_n``.

    When every decoder input is known in advance (``teacher`` given under
    ``decoder_feed = "ground_truth"``) and ``config.fast_path`` is on, the decoder runs
    over ``[x_T, x^_1 .. x^_{T'-1}]`` in one call; the step-by-step loop gives the same
    numbers.
    """

    def core(self, u: torch.Tensor, state):
        raise NotImplementedError

    def _predict(self, y: torch.Tensor, x_prev: torch.Tensor) -> torch.Tensor:
        """``x~_n = y_n`` (+ ``x~_{n-1}`` under ``residual``); any leading shape [..., d]."""
        return x_prev + y if self.config.residual else y

    def forward_pose(self, F, horizon, teacher=None, return_attention=False):
        last_observed = F[:, -1]  # [B, d]
        _, state = self.core(F[:, :-1], None)  # encoder over x_1 .. x_{T-1}
        x_prev = F[:, -1]  # x~_0 = x_T
        if teacher is not None and self.config.fast_path:
            inputs = torch.cat([x_prev[:, None], teacher[:, : horizon - 1]], 1)  # [B, T', d]
            y, _ = self.core(inputs, state)  # [B, T', d]
            poses = self.mapping.hold_constant(self._predict(y, inputs), last_observed[:, None])
            return poses, None
        outputs = []
        for n in range(horizon):
            y, state = self.core(x_prev[:, None], state)  # [B, 1, d]
            x_n = self.mapping.hold_constant(self._predict(y[:, 0], x_prev), last_observed)
            outputs.append(x_n)
            x_prev = x_n if teacher is None or n + 1 == horizon else teacher[:, n]
        return torch.stack(outputs, dim=1), None  # [B, horizon, d]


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
    Their best variant also feeds a one-hot action label (15 dims); the kit's version
    has none. The encoder runs over ``x_1 .. x_{T-1}`` in one ``nn.GRU`` call.
    """

    name = "resgru"

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__(config, used_dims)
        self.H = config.hidden_size
        self.gru = nn.GRU(self.d, self.H, batch_first=True)  # tied: encoder and decoder
        self.readout = nn.Linear(self.H, self.d)  # W, b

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


class MHU(_Predictor):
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
        self.cell = SAGRUCell(d, H, context_in_candidate=config.skel_context_in_candidate)
        self.encoder_cell = SAGRUCell(d, H, context=False) if config.encoder == "separate" else None
        self.skeleton_attention = SkeletonAttention(
            H, d, config.skel_attn_dim or d, config.tau_skel, config.skel_context_norm
        )
        self.W_o = nn.Linear(H + d, d)  # W_o, b_o on [h_n; h_a]
        self.W_g = nn.Linear(H + 2 * d, d)  # W_g, b_g on [h_n; h_a; x~_{n-1}]

    def _attend(self, h_prev, keys, F):
        """``alpha^e`` [B, T] and ``h_a`` [B, d] with the query ``h_{n-1}`` (Eq. 5-7)."""
        att = self.skeleton_attention
        alpha_skel = att.weights(att.query(h_prev), keys)
        return alpha_skel, att.context(alpha_skel, F)

    def encode(self, F: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        """``h_0`` [B, H]: the encoder over ``x_1 .. x_{T-1}`` from ``h = 0`` (item 4)."""
        how = self.config.encoder
        cell = self.encoder_cell if how == "separate" else self.cell
        gx_all = cell.input_terms(F[:, :-1])  # [B, T-1, 3H], hoisted out of the loop
        h = F.new_zeros(F.shape[0], self.H)
        for t in range(F.shape[1] - 1):
            ga = None
            if how == "tied_context":
                _, h_a = self._attend(h, keys, F)
                ga = cell.context_terms(h_a)  # [B, 2H]
            h = cell.step(gx_all[:, t], h, cell.W_h(h), ga)
        return h

    def forward_pose(self, F, horizon, teacher=None, return_attention=False):
        record = AttentionRecord() if return_attention else None
        keys = self.skeleton_attention.keys(F)  # [B, T, a_e], once per sequence
        h = self.encode(F, keys)  # h_0 [B, H]
        x_prev = F[:, -1]  # x~_0 = x_T
        last_observed = F[:, -1]
        outputs = []
        for n in range(horizon):
            alpha_skel, h_a = self._attend(h, keys, F)  # [B, T], [B, d]
            gx = self.cell.input_terms(x_prev)
            h = self.cell.step(gx, h, self.cell.W_h(h), self.cell.context_terms(h_a))
            g = torch.sigmoid(self.W_g(torch.cat([h, h_a, x_prev], -1)))  # [B, d]
            x_n = g * self.W_o(torch.cat([h, h_a], -1)) + (1 - g) * x_prev  # [B, d]
            x_n = self.mapping.hold_constant(x_n, last_observed)
            outputs.append(x_n)
            if record is not None:
                record.add("alpha_skel", alpha_skel)
            x_prev = x_n if teacher is None or n + 1 == horizon else teacher[:, n]
        poses = torch.stack(outputs, dim=1)  # [B, horizon, d]
        return poses, (record.finish() if record is not None else None)


MODELS: dict[str, type[_Predictor]] = {
    cls.name: cls for cls in (ZeroVelocity, ResGRU, ERD, LSTM3LR, MHU)
}
