"""Model names -> classes, built from the classes themselves (each names its model).

Every model takes a :class:`~scrnn_lite.config.ModelConfig` and the modelled dims of the
normalisation statistics, and is a :class:`~scrnn_lite.predictor.Predictor`: normalised
frames [B, T, 99] and a horizon in, [B, horizon, 99] out. SC-RNN comes in two
implementations of one function and one parameter layout: the readable reference
(:class:`~scrnn_lite.scrnn.SCRNN`) and the fast model
(:class:`~scrnn_lite.fast.FastSCRNN`), which training, evaluation and the benchmark use.
"""

from __future__ import annotations

import numpy as np

from . import baselines
from .config import MODELS, ModelConfig
from .errors import ConfigError
from .fast import FastSCRNN
from .predictor import Predictor
from .scrnn import SCRNN

REFERENCE: dict[str, type[Predictor]] = {
    cls.name: cls
    for cls in (SCRNN, baselines.ZeroVelocity, baselines.DampedVelocity, baselines.ResGRU,
                baselines.ERD, baselines.LSTM3LR, baselines.MHU)
}  # fmt: skip
FAST: dict[str, type[Predictor]] = {**REFERENCE, FastSCRNN.name: FastSCRNN}
assert set(REFERENCE) == set(MODELS), "every model name has a class"


def model_class(name: str, fast: bool = True) -> type[Predictor]:
    """The class behind a model name (the fast implementation where there is one)."""
    classes = FAST if fast else REFERENCE
    if name not in classes:
        raise ConfigError(f"unknown model {name!r}; choose one of {list(MODELS)}")
    return classes[name]


def build_model(
    config: ModelConfig, used_dims: np.ndarray | None = None, fast: bool = True
) -> Predictor:
    """Build the predictor that ``config.model`` names; ``fast=False`` gives the
    reference implementation (same parameters, same state_dict, same function)."""
    return model_class(config.model, fast)(config, used_dims)


def is_trainable(model) -> bool:
    return any(p.requires_grad for p in model.parameters())
