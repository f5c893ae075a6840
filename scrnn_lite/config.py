"""Configuration dataclasses, saved with every run and checkpoint.

Every reading of an ambiguity in the paper is a field here (the table "Config switches"
of the reading notes); nothing is a silent choice. :class:`ModelConfig` describes any
predictor (SC-RNN, its ablations, the baselines); :class:`TrainConfig` the data,
objective, optimiser and schedule of a training run.

>>> cfg = ModelConfig(ablation="no-joint-attention", joint_order="surrounding")
>>> ModelConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError

MODELS = ("scrnn", "resgru", "erd", "lstm3lr", "mhu", "zero-velocity")
ABLATIONS = ("none", "no-sca", "no-skeleton-attention", "no-joint-attention")
ORDERS = ("id", "traveling", "surrounding", "traveling-as-printed")

# Allowed values of every string-valued switch (reading-notes item in the comment).
CHOICES: dict[str, tuple] = {
    "model": MODELS,
    "joint_set": ("paper17", "paper17_clavicles", "varying21", "all_varying"),  # 1
    "side_convention": ("h36m", "mirrored"),  # 1
    "root_channels": ("rotation_increment", "zero"),  # 1
    "include_translation": (False, "as_joint"),  # 1
    "dropped_dims_fill": ("last_observed", "train_mean"),  # 1
    "hidden_reading": ("readout", "literal", "readout_split"),  # 2
    "skel_context_norm": ("mean_T", "none"),  # 3
    "encoder": ("tied_context", "tied_no_context", "separate"),  # 4
    "decoder_feed": ("prediction", "ground_truth"),  # 4
    "joint_pool": ("sum", "mean"),  # 5
    "joint_attn_bias": ("shared", "per_joint"),  # 5
    "joint_context_norm": ("mean_K_minus_1", "none"),  # 6
    "joint_order": ORDERS,  # 7
    "spatial_weights": ("flatten", "left3x3", "per_column"),  # 8
    "spatial_bias": ("matrix", "vector"),  # 8
    "spatial_weight_sharing": ("shared", "per_joint"),  # 8
    "q0_policy": ("zeros", "carry"),  # 8
    "revisit_readout": ("last", "first", "mean"),  # 8
    "ablation": ABLATIONS,  # 12
    "no_sca_reading": ("drop_contexts", "uniform_attention"),  # 12
    "objective": ("mse+wgram", "wgram", "mse", "mse+gram_pair"),  # 10
    "gram_norm": ("T_obs", "T_future", "none"),  # 10
    "gram_weights_from": ("ground_truth", "prediction"),  # 10
    "loss_space": ("normalized", "raw"),  # 10
    "optimizer": ("sgd", "rmsprop", "adam"),  # 11
    "validation_windows": ("srnn8", "srnn256"),
    "device": ("auto", "cpu", "cuda"),
}


_TYPES = {"str": str, "bool": bool, "int": int, "float": float, "None": type(None)}


def _check_type(f: dataclasses.Field, value) -> None:
    """The value of a field has its annotated type (``int | None``, ``tuple[int, ...]``...):
    a value from JSON or the command line of the wrong kind gets a message naming the key,
    not a failure deep inside the model. An int is accepted for a float."""
    allowed = []
    for part in str(f.type).split("|"):
        part = part.strip()
        allowed.append(tuple if part.startswith("tuple") else _TYPES[part])
    ok = any(
        (t is float and isinstance(value, int | float) and not isinstance(value, bool))
        or (t is int and isinstance(value, int) and not isinstance(value, bool))
        or (t not in (int, float) and isinstance(value, t))
        for t in allowed
    )
    if not ok:
        names = " or ".join(str(f.type).replace("tuple[int, ...]", "list of int").split(" | "))
        raise ConfigError(f"{f.name} = {value!r} is not valid; expected {names}")


class _Serializable:
    """to_dict / from_dict / JSON with a clear error for unknown keys and bad values."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config"):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(
                f"{where}: unknown key(s) {unknown} for {cls.__name__}; known keys: {sorted(names)}"
            )
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name in d:
                v = d[f.name]
                if isinstance(v, list):
                    v = tuple(v)
                kwargs[f.name] = v
        return cls(**kwargs)

    def replace(self, **changes):
        return self.from_dict({**self.to_dict(), **changes}, where=f"{type(self).__name__} change")

    def _check(self) -> None:
        for f in dataclasses.fields(self):
            _check_type(f, getattr(self, f.name))
            if f.name in CHOICES:
                v = getattr(self, f.name)
                if v is None and f.default is None:
                    continue
                if v not in CHOICES[f.name]:
                    raise ConfigError(
                        f"{f.name} = {v!r} is not valid; choose one of {list(CHOICES[f.name])}"
                    )


@dataclass(frozen=True)
class ModelConfig(_Serializable):
    """A predictor and every switch that changes what it computes.

    Defaults are the reading notes' defaults for SC-RNN; :func:`model_config` applies the
    per-model defaults of the baselines (e.g. Res-GRU predicts all varying dims with a
    residual connection).
    """

    model: str = "scrnn"
    # --- item 1: which dims the model reads and predicts
    joint_set: str = "paper17"  # "all_varying": every non-ignored dim (54), no joints
    side_convention: str = "h36m"
    root_channels: str = "rotation_increment"
    include_translation: bool | str = False
    mask_constant_dims: bool = True
    dropped_dims_fill: str = "last_observed"
    n_observed: int = 50  # T: the flattened spatial GRU's weights are 3(T+1) wide
    # --- item 2: hidden size and read-out
    hidden_reading: str = "readout"
    hidden_size: int = 1024
    # --- item 3: skeleton attention (Eq. 5-7)
    skel_attn_dim: int | None = None  # a_e; None = d
    tau_skel: float = 1.0
    skel_context_norm: str = "mean_T"
    # --- item 4: encoder, SA-GRU (Eq. 8-11), decoder
    encoder: str = "tied_context"
    skel_context_in_candidate: bool = False
    decoder_feed: str = "prediction"
    residual: bool = False
    # --- item 5: joint attention (Eq. 13-14)
    joint_pool: str = "sum"
    joint_attn_dim: int = 3
    joint_attn_bias: str = "shared"
    tau_joint: float = 1.0
    # --- item 6: co-attention (Eq. 15-16)
    joint_context_norm: str = "mean_K_minus_1"
    # --- item 7-8: joint order and spatial GRU (Eq. 17-20)
    joint_order: str = "traveling"
    spatial_weights: str = "flatten"
    spatial_bias: str = "matrix"
    spatial_weight_sharing: str = "shared"
    q0_policy: str = "zeros"
    revisit_readout: str = "last"
    joint_context_in_candidate: bool = False
    # --- item 9: spatial confidence gate (Eq. 22)
    rho: float = 1.0
    rho_learnable: bool = False
    # --- item 12: ablations (Table 3)
    ablation: str = "none"
    no_sca_reading: str = "drop_contexts"
    # --- baselines (item 13)
    num_layers: int = 1  # stacked recurrent layers (ERD: 2, LSTM-3LR: 3)
    erd_encoder_sizes: tuple[int, ...] = (500, 500)
    erd_decoder_sizes: tuple[int, ...] = (500, 100)
    input_noise_std: float = 0.0  # ERD / LSTM-3LR noisy-input training (max std)
    # --- implementation (no change in results; tested against the oracle)
    fast_path: bool = True  # e.g. last-column-only spatial GRU under "left3x3"

    def __post_init__(self):
        self._check()
        if self.hidden_size < 1 or self.n_observed < 2:
            raise ConfigError("hidden_size must be >= 1 and n_observed >= 2")
        for name in ("tau_skel", "tau_joint", "rho"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
                raise ConfigError(f"{name} = {v!r} must be a finite number > 0")
        if self.model == "scrnn" and self.joint_set == "all_varying":
            raise ConfigError("joint_set 'all_varying' has no joints; SC-RNN needs a joint set")
        if self.joint_order != "id" and (
            self.joint_set not in ("paper17", "paper17_clavicles") or self.include_translation
        ):
            if self.model == "scrnn":
                raise ConfigError(
                    f"joint_order {self.joint_order!r} is a tour of the paper's 17 joints; "
                    f"with joint_set {self.joint_set!r} / include_translation "
                    f"{self.include_translation!r} use joint_order 'id'"
                )

    @property
    def attention_flags(self) -> tuple[bool, bool, bool, bool]:
        """(use alpha_skel, use alpha_joint, skeleton context, joint context) of the ablation.

        Sec. 4.3 / reading-notes item 12 and 16: "w/o skeleton attention" sets
        alpha^e_j = 1, "w/o joint attention" alpha_kl = 1; "w/o SCA" removes both
        context terms ("drop_contexts") or sets both factors to 1 ("uniform_attention").
        """
        a = self.ablation
        if a == "no-sca":
            if self.no_sca_reading == "drop_contexts":
                return False, False, False, False
            return False, False, True, True
        return a != "no-skeleton-attention", a != "no-joint-attention", True, True


_MODEL_DEFAULTS: dict[str, dict[str, Any]] = {
    "scrnn": {},
    # Martinez et al.: tied GRU seq2seq on all varying dims, residual, sampling-based
    "resgru": {"joint_set": "all_varying", "residual": True},
    # Fragkiadaki et al. as in the SRNN code: 2 x LSTM 1000, noisy teacher-forced inputs
    "erd": {"joint_set": "all_varying", "hidden_size": 1000, "num_layers": 2,
            "decoder_feed": "ground_truth", "input_noise_std": 0.75},
    "lstm3lr": {"joint_set": "all_varying", "hidden_size": 1000, "num_layers": 3,
                "decoder_feed": "ground_truth", "input_noise_std": 0.75},
    # Tang et al. (assumed form, reading notes item 13)
    "mhu": {"joint_set": "all_varying"},
    "zero-velocity": {"joint_set": "all_varying"},
}  # fmt: skip


def model_config(model: str = "scrnn", **overrides) -> ModelConfig:
    """The config of ``model`` with its own defaults, then ``overrides``."""
    if model not in _MODEL_DEFAULTS:
        raise ConfigError(f"unknown model {model!r}; choose one of {list(MODELS)}")
    return ModelConfig(model=model, **{**_MODEL_DEFAULTS[model], **overrides})


@dataclass(frozen=True)
class TrainConfig(_Serializable):
    """A training run: data, windows, objective, optimiser, schedule, validation.

    Defaults follow Sec. 4.2 and the reading notes (item 10, 11).
    """

    data: str = "synthetic"  # a dataset root, or "synthetic" (generated, seeded)
    training_subjects: tuple[int, ...] = (1, 6, 7, 8, 9)
    validation_subject: int | None = 11
    actions: tuple[str, ...] | None = None  # None = all actions present
    n_observed: int = 50  # T
    n_future: int = 10  # T' (10 short term, 25 long term)
    # --- objective (item 10)
    objective: str | None = None  # None: the model's own ("mse+wgram" for SC-RNN)
    gram_weight: float | None = None  # None: 0.01 for T' = 10, 0.002 for T' = 25
    gram_rbf_tau: float = 2.0
    gram_norm: str = "T_obs"
    gram_weights_from: str = "ground_truth"
    loss_space: str = "normalized"
    mhu_gram_weight: float = 0.01  # weight of the pair gram loss in "mse+gram_pair" (item 13)
    # --- optimiser and schedule (item 11)
    optimizer: str = "sgd"
    learning_rate: float = 5e-4
    momentum: float = 0.9
    lr_decay: float = 0.95
    lr_decay_every: int = 10000
    batch_size: int = 32
    iterations: int = 100000
    grad_clip: float | None = 5.0
    input_noise_ramp: int = 3300  # steps over which ERD / LSTM-3LR input noise grows
    # --- validation and logging
    validate_every: int = 1000
    validation_windows: str = "srnn8"
    checkpoint_every: int = 1000
    log_every: int = 50
    # --- reproducibility
    seed: int = 0
    device: str = "auto"
    synthetic_seed: int = 0

    def __post_init__(self):
        self._check()
        if self.n_future < 1 or self.n_observed < 2:
            raise ConfigError("n_future must be >= 1 and n_observed >= 2")
        if self.batch_size < 1 or self.iterations < 0:
            raise ConfigError("batch_size must be >= 1 and iterations >= 0")
        if self.validate_every < 1 or self.checkpoint_every < 1 or self.log_every < 1:
            raise ConfigError("validate_every, checkpoint_every and log_every must be >= 1")
        if not self.gram_rbf_tau > 0:
            raise ConfigError(f"gram_rbf_tau = {self.gram_rbf_tau!r} must be > 0 (inf: unweighted)")
        for name in ("gram_weight", "mhu_gram_weight"):
            v = getattr(self, name)
            if v is not None and not v >= 0:
                raise ConfigError(f"{name} = {v!r} must be >= 0")

    @property
    def effective_gram_weight(self) -> float:
        """lambda of the default objective: 0.01 for T' <= 10, 0.002 beyond (item 10)."""
        if self.gram_weight is not None:
            return self.gram_weight
        return 0.01 if self.n_future <= 10 else 0.002


@dataclass(frozen=True)
class RunConfig(_Serializable):
    """Everything saved with a run: the model and the training config."""

    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config"):
        unknown = sorted(set(d) - {"model", "train"})
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown}; expected 'model' and 'train'")
        return cls(
            ModelConfig.from_dict(d.get("model", {}), f"{where} [model]"),
            TrainConfig.from_dict(d.get("train", {}), f"{where} [train]"),
        )
