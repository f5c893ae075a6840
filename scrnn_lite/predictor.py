"""The one predictor interface that SC-RNN and every baseline implement.

A predictor is built as ``Model(config, used_dims)`` and called as
``model(observed, horizon, teacher=None, return_attention=False)``: normalised frames
[B, T, 99] in, normalised frames [B, horizon, 99] out. Inside, a model works on the ``d``
dims of its joint set (``mapping.select``, reading notes item 1) and the other dims are
filled on the way out (``mapping.expand``). A model implements only
:meth:`Predictor.forward_pose`, the model in its own dims.

``action`` (models built with ``action_one_hot``, item 11): the action of each window, a
name of ``data_tools.h36m.ACTIONS`` for all of them, one name per window, or their indices
[B]; the model sees it as a 15-d one-hot beside every input frame.

``teacher`` [B, horizon, 99] (training only): under ``decoder_feed = "ground_truth"`` the
ground-truth future frames replace the fed-back predictions, ``x~_{n-1} := x^_{n-1}`` for
``n >= 2``; under ``"prediction"`` it is ignored.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from data_tools.h36m import ACTIONS
from data_tools.skeleton import FRAME_DIM

from .config import ModelConfig
from .errors import ConfigError
from .mapping import PoseMapping


@dataclass
class AttentionRecord:
    """What one forward pass attended to, per decoding step (for inspection and plots).

    ``alpha_skel`` [B, T', T] (``None`` without skeleton attention), ``alpha_joint``
    [B, T', K, K] (``None`` without joint attention), ``gamma`` [B, T', d] (SC-RNN only).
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


class Predictor(nn.Module):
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
        action=None,  # the windows' actions, for a model built with action_one_hot
    ):
        """Normalised frames [B, T, 99] -> predictions [B, horizon, 99].

        With ``return_attention`` also returns the :class:`AttentionRecord` (``None`` for
        the models that do not attend).
        """
        observed, horizon, teacher = self.prepare_inputs(observed, horizon, teacher)
        label = self.label_of(action, observed)  # [B, 15] or None
        F = self.mapping.select(observed)  # [B, T, d]: row j is the paper's F(:, j)
        feed_truth = teacher is not None and self.config.decoder_feed == "ground_truth"
        teacher_pose = self.mapping.select(teacher) if feed_truth else None  # [B, horizon, d]
        poses, record = self.forward_pose(F, horizon, teacher_pose, return_attention, label)
        out = self.mapping.expand(poses, observed)  # [B, horizon, 99]
        return (out, record) if return_attention else out

    def forward_pose(self, F, horizon, teacher=None, return_attention=False, label=None):
        """The model in its own dims: [B, T, d] -> ([B, horizon, d], record or None);
        ``label`` [B, 15] the one-hot actions under ``action_one_hot`` (None otherwise)."""
        raise NotImplementedError

    def label_of(self, action, observed: torch.Tensor) -> torch.Tensor | None:
        """The one-hot action labels [B, 15] the model reads (None: it reads none)."""
        if not self.config.action_one_hot:
            return None
        return one_hot_labels(action, observed.shape[0]).to(observed)

    def prepare_inputs(self, observed, horizon, teacher=None):
        """The inputs as the model computes with them: arrays (numpy, lists) become
        tensors, of the model's dtype and on its device (float64 frames into a float32
        model are the usual case); then :meth:`check_inputs`. Returns
        ``(observed, horizon, teacher)``."""
        observed = self._as_frames(observed, "observed")
        teacher = None if teacher is None else self._as_frames(teacher, "teacher")
        try:
            horizon = operator.index(horizon)
        except TypeError:
            raise ConfigError(
                f"horizon must be a whole number of frames, got {horizon!r}"
            ) from None
        self.check_inputs(observed, horizon, teacher)
        return observed, horizon, teacher

    def _as_frames(self, x, name: str) -> torch.Tensor:
        if not isinstance(x, torch.Tensor):
            try:
                x = torch.as_tensor(np.asarray(x))
            except (TypeError, ValueError, RuntimeError) as e:
                raise ConfigError(
                    f"{name} must be frames [B, T, {FRAME_DIM}] (a tensor or an array of "
                    f"numbers), got {type(x).__name__} ({e})"
                ) from None
        p = next(self.parameters(), None)
        dtype = p.dtype if p is not None else x.dtype
        if not dtype.is_floating_point:  # a parameterless model given integer frames
            dtype = torch.get_default_dtype()
        return x.to(dtype=dtype, device=p.device if p is not None else x.device)

    def check_inputs(self, observed, horizon, teacher=None) -> None:
        """Shapes a user can get wrong, named in the message."""
        if observed.dim() != 3 or observed.shape[-1] != FRAME_DIM:
            raise ConfigError(
                f"observed must be [B, T, {FRAME_DIM}] ({FRAME_DIM} values per frame: the "
                f"exponential maps of data_tools.skeleton), got shape {tuple(observed.shape)}"
            )
        if observed.shape[1] < self.min_observed:
            raise ConfigError(
                f"{type(self).__name__} needs at least {self.min_observed} observed frames, "
                f"got {observed.shape[1]}"
            )
        if horizon < 1:
            raise ConfigError(f"horizon must be >= 1, got {horizon}")
        if teacher is not None and (teacher.dim() != 3 or teacher.shape[-1] != FRAME_DIM
                                    or teacher.shape[0] != observed.shape[0]):  # fmt: skip
            raise ConfigError(
                f"teacher must be [B, horizon, {FRAME_DIM}] with the B of observed "
                f"({observed.shape[0]}), got shape {tuple(teacher.shape)}"
            )
        if teacher is not None and teacher.shape[1] < horizon - 1:
            raise ConfigError(
                f"teacher has {teacher.shape[1]} frames; horizon {horizon} needs at least "
                f"{horizon - 1}"
            )


N_ACTIONS = len(ACTIONS)  # the width of the one-hot label (item 11)


def action_indices(action, batch: int) -> torch.Tensor:
    """``action`` as indices into ``ACTIONS`` [batch]: one name for every window, one name
    per window, or indices."""
    if action is None:
        raise ConfigError(
            "this model was built with action_one_hot = true: give action=, the action of "
            "the windows (a name of data_tools.h36m.ACTIONS, one per window, or indices)"
        )
    if isinstance(action, str):
        action = [action] * batch
    if isinstance(action, torch.Tensor):
        action = action.detach().cpu().numpy()
    if isinstance(action, list | tuple) and all(isinstance(a, int | np.integer) for a in action):
        action = np.asarray(action, dtype=np.int64)
    if isinstance(action, np.ndarray) and action.dtype.kind in "iu":
        idx = torch.as_tensor(action.reshape(-1), dtype=torch.long)
    else:
        names = list(action)
        unknown = sorted({a for a in names if a not in ACTIONS}, key=str)
        if unknown:
            raise ConfigError(f"action {unknown}: not an action of Human3.6M; one of {ACTIONS}")
        idx = torch.as_tensor([ACTIONS.index(a) for a in names], dtype=torch.long)
    if idx.numel() != batch:
        raise ConfigError(f"action: {idx.numel()} labels for {batch} windows")
    if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= N_ACTIONS):
        raise ConfigError(
            f"action indices must be 0..{N_ACTIONS - 1} (into ACTIONS), got {idx.tolist()}"
        )
    return idx


def one_hot_labels(action, batch: int) -> torch.Tensor:
    """The one-hot labels [batch, 15] of ``action`` (:func:`action_indices`)."""
    return torch.nn.functional.one_hot(action_indices(action, batch), N_ACTIONS).double()


def with_label(x: torch.Tensor, label: torch.Tensor | None) -> torch.Tensor:
    """``[x; a]``: the input frames [B, (L,) d] and the one-hot label [B, 15] beside each
    (item 11); ``x`` itself without a label."""
    if label is None:
        return x
    if x.dim() == 3:
        label = label[:, None].expand(-1, x.shape[1], -1)
    return torch.cat([x, label], -1)


def drift(config: ModelConfig, F: torch.Tensor, horizon: int) -> torch.Tensor | None:
    """``damping^n (x_T - x_{T-1})`` [B, horizon, d] for n = 1..horizon, the damped
    velocity a model under ``residual_start = "damped"`` adds to its increment (None
    otherwise): a fresh model then predicts damped velocity, and learns the difference."""
    if config.residual_start != "damped":
        return None
    n = torch.arange(1, horizon + 1, dtype=F.dtype, device=F.device)
    return (config.damping**n)[None, :, None] * (F[:, -1] - F[:, -2])[:, None]


def next_input(x_n: torch.Tensor, teacher: torch.Tensor | None, n: int) -> torch.Tensor:
    """``x~_n``, the input of decoding step n + 1: the prediction, or the teacher's frame
    ``x^_n`` (0-based ``teacher[:, n]``) when teacher forcing; the last step's input is
    never used, so a teacher of ``horizon - 1`` frames is enough."""
    if teacher is None or n >= teacher.shape[1]:
        return x_n
    return teacher[:, n]
