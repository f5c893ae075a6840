"""Model names -> constructors: ``scrnn``, ``resgru``, ``erd``, ``lstm3lr``, ``mhu``,
``zero-velocity``. Every model takes a :class:`~scrnn_lite.config.ModelConfig` and the
modelled dims of the normalisation statistics, and is a predictor: normalised frames
[B, T, 99] and a horizon in, [B, horizon, 99] out."""

from __future__ import annotations

import numpy as np
from torch import nn

from .config import MODELS, ModelConfig
from .errors import ConfigError


def model_class(name: str) -> type[nn.Module]:
    """The class behind a model name."""
    from . import baselines
    from .scrnn import SCRNN

    classes = {
        "scrnn": SCRNN,
        "resgru": baselines.ResGRU,
        "erd": baselines.ERD,
        "lstm3lr": baselines.LSTM3LR,
        "mhu": baselines.MHU,
        "zero-velocity": baselines.ZeroVelocity,
    }
    if name not in classes:
        raise ConfigError(f"unknown model {name!r}; choose one of {list(MODELS)}")
    return classes[name]


def build_model(config: ModelConfig, used_dims: np.ndarray | None = None) -> nn.Module:
    """Build the predictor that ``config.model`` names."""
    return model_class(config.model)(config, used_dims)


def is_trainable(model: nn.Module) -> bool:
    return any(p.requires_grad for p in model.parameters())
