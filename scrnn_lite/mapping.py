"""The input/output mapping between the 99-d frame and a model's own dims.

Every predictor takes normalised 99-d frames and returns normalised 99-d frames; inside,
it works on ``d`` dims chosen by its joint set (reading notes, item 1):

- ``paper17`` (SC-RNN's default): 17 joints, d = 51 columns, joint by joint;
- ``all_varying`` (the baselines' default, as Martinez et al.): every value the
  normalisation statistics do not ignore (54 on H3.6M), no joint structure.

Dims the model does not predict are filled: ``dropped_dims_fill = "last_observed"``
repeats the last observed value (zero velocity for those dims), ``"train_mean"`` puts
the training mean (0 in normalised units). Constant dims inside the model's columns
(the 8 always-zero hinge components of paper17) are held at their last observed value
and left out of the losses when ``mask_constant_dims`` is true.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from data_tools.skeleton import ALWAYS_ZERO_DIMS, FRAME_DIM, joint_layout

from .config import ModelConfig


def default_used_dims() -> np.ndarray:
    """The 54 dims that move in Human3.6M (and in the synthetic data)."""
    return np.array(sorted(set(range(FRAME_DIM)) - set(ALWAYS_ZERO_DIMS)))


class PoseMapping(nn.Module):
    """99-d frames <-> the model's d dims. Holds index buffers only (no parameters)."""

    def __init__(self, config: ModelConfig, used_dims: np.ndarray | None = None):
        super().__init__()
        used = np.asarray(default_used_dims() if used_dims is None else used_dims, dtype=np.int64)
        used_mask = np.zeros(FRAME_DIM, dtype=bool)
        used_mask[used] = True
        if config.joint_set == "all_varying":
            columns = used
            self.parents: tuple[int, ...] = ()
            self.names: tuple[str, ...] = ()
            zero_cols = np.zeros(0, dtype=np.int64)
        else:
            layout = joint_layout(
                config.joint_set,
                config.side_convention,
                config.root_channels,
                config.include_translation,
            )
            columns = np.array(layout.columns, dtype=np.int64)
            self.parents, self.names = layout.parents, layout.names
            zero_cols = np.arange(3) if layout.zero_root else np.zeros(0, dtype=np.int64)
        varying = used_mask[columns]  # [d]
        varying[zero_cols] = False
        if not config.mask_constant_dims:
            varying[:] = True
            varying[zero_cols] = False
        self.dim = len(columns)
        self.n_joints = len(columns) // 3 if config.joint_set != "all_varying" else 0
        self.fill = config.dropped_dims_fill
        self.register_buffer("columns", torch.as_tensor(columns), persistent=False)
        # [d] bool: model dims that move (predicted, in the loss); others held constant
        self.register_buffer("varying", torch.as_tensor(varying), persistent=False)
        self.register_buffer("zero_dims", torch.as_tensor(zero_cols), persistent=False)
        self.register_buffer(
            "loss_columns", torch.as_tensor(columns[varying]), persistent=False
        )  # [d'] columns of the 99-d frame that the losses compare

    def select(self, frames: torch.Tensor) -> torch.Tensor:
        """[..., 99] -> [..., d]; root channels zeroed under root_channels = "zero"."""
        x = frames.index_select(-1, self.columns)
        if len(self.zero_dims):
            x = x.index_fill(-1, self.zero_dims, 0.0)
        return x

    def hold_constant(self, pose: torch.Tensor, last_observed: torch.Tensor) -> torch.Tensor:
        """Put the constant dims of ``pose`` [B, d] back to their last observed value."""
        return torch.where(self.varying, pose, last_observed)

    def expand(self, poses: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
        """Model output [B, T', d] -> 99-d frames [B, T', 99], filling the other dims.

        ``observed`` [B, T, 99] supplies the last observed frame for the fill.
        """
        B, n = poses.shape[:2]
        last = observed[:, -1:, :]  # [B, 1, 99]
        base = last if self.fill == "last_observed" else torch.zeros_like(last)
        out = base.expand(B, n, observed.shape[-1]).clone()
        poses = torch.where(self.varying, poses, self.select(last))
        out[..., self.columns] = poses
        return out
