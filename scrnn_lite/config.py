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
import types
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, NamedTuple, Union, get_args, get_origin, get_type_hints

from .errors import ConfigError

# Allowed values, each a Literal type on the field it governs (reading-notes item in
# the comment there); the tuples are for command-line choices and messages.
Model = Literal["scrnn", "resgru", "erd", "lstm3lr", "mhu", "zero-velocity", "damped-velocity"]
Ablation = Literal["none", "no-sca", "no-skeleton-attention", "no-joint-attention"]
Order = Literal["id", "traveling", "surrounding", "traveling-as-printed"]
Objective = Literal["mse+wgram", "wgram", "mse", "mse+gram_pair", "norm", "norm+wgram", "geodesic"]
GramNorm = Literal["T_obs", "T_future", "none"]
Optimizer = Literal["sgd", "rmsprop", "adam"]
Device = Literal["auto", "cpu", "cuda"]
MODELS, ABLATIONS, ORDERS = get_args(Model), get_args(Ablation), get_args(Order)
OBJECTIVES, GRAM_NORMS = get_args(Objective), get_args(GramNorm)
OPTIMIZERS, DEVICES = get_args(Optimizer), get_args(Device)

# keys that may change when a run is resumed: how long, where, how often it reports
RESUMABLE_KEYS = ("train.iterations", "train.device", "train.validate_every",
                  "train.checkpoint_every", "train.log_every")  # fmt: skip

# keys of configs written by earlier versions that no longer exist: dropped on reading
# (fast_path: the fast model is chosen where the model is built; train.n_observed: one
# n_observed, the model's)
_RETIRED_KEYS = {"ModelConfig": ("fast_path",), "TrainConfig": ("n_observed",)}


def _type_ok(t, value) -> bool:
    """``value`` has the (resolved) annotation ``t``; an int is accepted for a float."""
    origin, args = get_origin(t), get_args(t)
    if origin is Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if origin in (Union, types.UnionType):
        return any(_type_ok(a, value) for a in args)
    if origin is tuple:
        return isinstance(value, tuple) and all(_type_ok(args[0], v) for v in value)
    if t is type(None):
        return value is None
    if t is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if t is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, t)


def _describe(t) -> str:
    """An annotation in words: ``one of ['a', 'b']``, ``int or None``, ``list of int``."""
    origin, args = get_origin(t), get_args(t)
    if origin is Literal:
        return f"one of {list(args)}"
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if origin is tuple:
        return f"list of {_describe(args[0])}"
    return "None" if t is type(None) else t.__name__


def _check_type(name: str, t, value) -> None:
    """A value from JSON or the command line of the wrong kind gets a message naming the
    key, not a failure deep inside the model."""
    if _type_ok(t, value):
        return
    if get_origin(t) is Literal or (
        get_origin(t) in (Union, types.UnionType)
        and any(get_origin(a) is Literal for a in get_args(t))
    ):
        raise ConfigError(f"{name} = {value!r} is not valid; choose {_describe(t)}")
    raise ConfigError(f"{name} = {value!r} is not valid; expected {_describe(t)}")


@dataclass(frozen=True)
class Range:
    """The valid numbers of a field: ``low <= v <= high`` (either end open or absent).
    ``None`` where the field allows it, and each element of a tuple, are checked too."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    finite: bool = True

    def holds(self, v: float) -> bool:
        if self.finite and not math.isfinite(v):
            return False
        if self.low is not None and (v <= self.low if self.open_low else v < self.low):
            return False
        return self.high is None or (v < self.high if self.open_high else v <= self.high)

    def __str__(self) -> str:
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.open_low else '>='} {self.low}")
        if self.high is not None:
            parts.append(f"{'<' if self.open_high else '<='} {self.high}")
        return " and ".join(parts) + ("" if self.finite else " (inf allowed)")


class _Serializable:
    """to_dict / from_dict / JSON with a clear error for unknown keys and bad values."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config"):
        names = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in d.items() if k not in _RETIRED_KEYS.get(cls.__name__, ())}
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
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            _check_type(f.name, hints[f.name], getattr(self, f.name))
        for name, valid in getattr(self, "_ranges", {}).items():
            value = getattr(self, name)
            values = value if isinstance(value, tuple) else () if value is None else (value,)
            if not all(valid.holds(v) for v in values):
                raise ConfigError(f"{name} = {value!r} is out of range; expected {valid}")


@dataclass(frozen=True)
class ModelConfig(_Serializable):
    """A predictor and every switch that changes what it computes.

    Defaults are the reading notes' defaults for SC-RNN; :func:`model_config` applies the
    per-model defaults of the baselines (e.g. Res-GRU predicts all varying dims with a
    residual connection).
    """

    model: Model = "scrnn"
    # --- item 1: which dims the model reads and predicts
    # "all_varying": every non-ignored dim (54), no joints
    joint_set: Literal["paper17", "paper17_clavicles", "varying21", "all_varying"] = "paper17"
    side_convention: Literal["h36m", "mirrored"] = "h36m"
    root_channels: Literal["rotation_increment", "zero"] = "rotation_increment"
    include_translation: Literal[False, "as_joint"] = False
    mask_constant_dims: bool = True
    dropped_dims_fill: Literal["last_observed", "train_mean"] = "last_observed"
    n_observed: int = 50  # T: the flattened spatial GRU's weights are 3(T+1) wide
    # --- item 2: hidden size and read-out
    hidden_reading: Literal["readout", "literal", "readout_split"] = "readout"
    hidden_size: int = 1024
    # --- item 3: skeleton attention (Eq. 5-7)
    skel_attn_dim: int | None = None  # a_e; None = d
    tau_skel: float = 1.0
    skel_context_norm: Literal["mean_T", "none"] = "mean_T"
    # --- item 4: encoder, SA-GRU (Eq. 8-11), decoder
    encoder: Literal["tied_context", "tied_no_context", "separate"] = "tied_context"
    skel_context_in_candidate: bool = False
    decoder_feed: Literal["prediction", "ground_truth"] = "prediction"
    residual: bool = False
    # where a residual model starts (item 14): "default" (torch's init); "zero": its
    # increment is exactly 0 at step 0, so a fresh model predicts zero-velocity (Res-GRU:
    # a zero read-out; SC-RNN: Eq. 21's term times a per-dim scale that starts at 0);
    # "damped": the same, plus damping^n (x_T - x_{T-1}), so it starts as damped velocity
    residual_start: Literal["default", "zero", "damped"] = "default"
    # SC-RNN under a zero or damped start: what the scale s multiplies. "increment": all of
    # Eq. 21's term; "joint_term": only gamma * h^joint, the pose read-out W_p, b_p
    # starting at 0 instead (it then learns as Res-GRU's read-out does, not through s)
    start_scale: Literal["increment", "joint_term"] = "increment"
    # --- item 5: joint attention (Eq. 13-14)
    joint_pool: Literal["sum", "mean"] = "sum"
    joint_attn_dim: int = 3
    joint_attn_bias: Literal["shared", "per_joint"] = "shared"
    tau_joint: float = 1.0
    # --- item 6: co-attention (Eq. 15-16)
    joint_context_norm: Literal["mean_K_minus_1", "none"] = "mean_K_minus_1"
    # --- item 7-8: joint order and spatial GRU (Eq. 17-20)
    joint_order: Order = "traveling"
    spatial_weights: Literal["flatten", "left3x3", "per_column"] = "flatten"
    spatial_bias: Literal["matrix", "vector"] = "matrix"
    spatial_weight_sharing: Literal["shared", "per_joint"] = "shared"
    q0_policy: Literal["zeros", "carry"] = "zeros"
    revisit_readout: Literal["last", "first", "mean"] = "last"
    joint_context_in_candidate: bool = False
    # --- item 9: spatial confidence gate (Eq. 22)
    rho: float = 1.0
    rho_learnable: bool = False
    # --- item 12: ablations (Table 3)
    ablation: Ablation = "none"
    no_sca_reading: Literal["drop_contexts", "uniform_attention"] = "drop_contexts"
    # --- baselines (item 13)
    num_layers: int = 1  # stacked recurrent layers (ERD: 2, LSTM-3LR: 3)
    erd_encoder_sizes: tuple[int, ...] = (500, 500)
    erd_decoder_sizes: tuple[int, ...] = (500, 100)
    input_noise_std: float = 0.0  # ERD / LSTM-3LR noisy-input training (max std)
    # damped velocity, and residual_start "damped": x_n = x_{n-1} + damping^n (x_T - x_{T-1})
    damping: float = 0.5
    # --- item 11: the window's action as a 15-d one-hot beside every input frame (Martinez
    # et al.'s best model); the model is then called with action= (scrnn and resgru only)
    action_one_hot: bool = False

    _ranges: ClassVar[dict[str, Range]] = {
        "n_observed": Range(2), "hidden_size": Range(1), "skel_attn_dim": Range(1),
        "tau_skel": Range(0, open_low=True), "joint_attn_dim": Range(1),
        "tau_joint": Range(0, open_low=True), "rho": Range(0, open_low=True),
        "num_layers": Range(1), "erd_encoder_sizes": Range(1), "erd_decoder_sizes": Range(1),
        "input_noise_std": Range(0), "damping": Range(0, 1),
    }  # fmt: skip

    def __post_init__(self):
        self._check()
        if self.residual_start != "default" and not (
            self.residual and self.model in ("scrnn", "resgru")
        ):
            raise ConfigError(
                f"residual_start {self.residual_start!r} starts a residual model at zero or "
                "damped velocity: it needs residual = true and model scrnn or resgru (got "
                f"residual = {self.residual}, model {self.model!r})"
            )
        if self.action_one_hot and self.model not in ("scrnn", "resgru"):
            raise ConfigError(
                f"action_one_hot = true feeds the action label to the recurrent cell; it is "
                f"built for model scrnn and resgru, not {self.model!r}"
            )
        if self.model == "scrnn" and self.joint_set == "all_varying":
            raise ConfigError("joint_set 'all_varying' has no joints; SC-RNN needs a joint set")
        if self.start_scale == "joint_term" and self.hidden_reading == "literal":
            raise ConfigError(
                "start_scale 'joint_term' starts the pose read-out at 0; hidden_reading "
                "'literal' has none (p = h): use start_scale 'increment'"
            )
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


class ModelDefaults(NamedTuple):
    """What a model changes of the :class:`ModelConfig` defaults, and the objective it is
    trained with when ``TrainConfig.objective`` is None (item 10)."""

    config: dict[str, Any]
    objective: Objective = "mse"


MODEL_DEFAULTS: dict[str, ModelDefaults] = {
    "scrnn": ModelDefaults({}, "mse+wgram"),
    # Martinez et al.: tied GRU seq2seq on all varying dims, residual, sampling-based
    "resgru": ModelDefaults({"joint_set": "all_varying", "residual": True}),
    # Fragkiadaki et al. as in the SRNN code: 2 x LSTM 1000, noisy teacher-forced inputs
    "erd": ModelDefaults({"joint_set": "all_varying", "hidden_size": 1000, "num_layers": 2,
                          "decoder_feed": "ground_truth", "input_noise_std": 0.75}),
    "lstm3lr": ModelDefaults({"joint_set": "all_varying", "hidden_size": 1000, "num_layers": 3,
                              "decoder_feed": "ground_truth", "input_noise_std": 0.75}),
    # Tang et al. (assumed form, reading notes item 13), with the pair gram loss
    "mhu": ModelDefaults({"joint_set": "all_varying"}, "mse+gram_pair"),
    "zero-velocity": ModelDefaults({"joint_set": "all_varying"}),
    "damped-velocity": ModelDefaults({"joint_set": "all_varying"}),
}  # fmt: skip


def model_config(model: Model = "scrnn", **overrides) -> ModelConfig:
    """The config of ``model`` with its own defaults, then ``overrides``."""
    if model not in MODEL_DEFAULTS:
        raise ConfigError(f"unknown model {model!r}; choose one of {list(MODELS)}")
    return ModelConfig(model=model, **{**MODEL_DEFAULTS[model].config, **overrides})


@dataclass(frozen=True)
class TrainConfig(_Serializable):
    """A training run: data, windows, objective, optimiser, schedule, validation.

    Defaults follow Sec. 4.2 and the reading notes (item 10, 11).
    """

    data: str = "synthetic"  # a dataset root, or "synthetic" (generated, seeded)
    training_subjects: tuple[int, ...] = (1, 6, 7, 8, 9)
    validation_subject: int | None = 11
    actions: tuple[str, ...] | None = None  # None = all actions present
    # item 11: one model for all the actions, or one per action, each trained on its
    # action's recordings alone, in DIR/<action>/, for iterations steps each
    training_actions: Literal["all", "per_action"] = "all"
    n_future: int = 10  # T' (10 short term, 25 long term); T is the model's n_observed
    # --- objective (item 10)
    objective: Objective | None = None  # None: the model's own ("mse+wgram" for SC-RNN)
    gram_weight: float | None = None  # None: 0.01 for T' = 10, 0.002 for T' = 25
    gram_rbf_tau: float = 2.0
    gram_norm: GramNorm = "T_obs"
    gram_weights_from: Literal["ground_truth", "prediction"] = "ground_truth"
    loss_space: Literal["normalized", "raw"] = "normalized"
    # which of the model's dims the objective sees: all it models, or only the scored
    # ones (dims 6 and up: the protocol zeroes the root's translation and rotation)
    loss_dims: Literal["modelled", "scored"] = "modelled"
    gram_on: Literal["poses", "velocities"] = "poses"  # what the weighted gram compares
    mhu_gram_weight: float = 0.01  # weight of the pair gram loss in "mse+gram_pair" (item 13)
    # --- optimiser and schedule (item 11)
    optimizer: Optimizer = "sgd"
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
    validation_windows: Literal["srnn8", "srnn256"] = "srnn8"
    checkpoint_every: int = 1000
    log_every: int = 50
    # --- reproducibility
    seed: int = 0
    device: Device = "auto"
    synthetic_seed: int = 0

    _ranges: ClassVar[dict[str, Range]] = {
        "training_subjects": Range(1), "validation_subject": Range(1), "n_future": Range(1),
        "gram_weight": Range(0), "gram_rbf_tau": Range(0, open_low=True, finite=False),
        "mhu_gram_weight": Range(0), "learning_rate": Range(0, open_low=True),
        "momentum": Range(0, 1, open_high=True), "lr_decay": Range(0, 1, open_low=True),
        "lr_decay_every": Range(1), "batch_size": Range(1), "iterations": Range(0),
        # a negative clip would turn descent into ascent; None switches clipping off
        "grad_clip": Range(0, open_low=True), "input_noise_ramp": Range(0),
        "validate_every": Range(1), "checkpoint_every": Range(1), "log_every": Range(1),
        "seed": Range(0), "synthetic_seed": Range(0),
    }  # fmt: skip

    def __post_init__(self):
        self._check()
        if not self.training_subjects:
            raise ConfigError("training_subjects = (): name at least one subject")

    @property
    def effective_gram_weight(self) -> float:
        """lambda of the default objective: 0.01 for T' <= 10, 0.002 beyond (item 10)."""
        if self.gram_weight is not None:
            return self.gram_weight
        return 0.01 if self.n_future <= 10 else 0.002


def objective_of(run: RunConfig) -> Objective:
    """The objective a run trains with: its own, else its model's default."""
    return run.train.objective or MODEL_DEFAULTS[run.model.model].objective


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


def with_defaults(d: dict[str, Any]) -> dict[str, Any]:
    """A run's config dict with every key it lacks at its default: a key added to the
    configs after the run was written defaults to what the run did. A dict that is not
    a run's config comes back as it is, for the caller's own message."""
    try:
        return RunConfig.from_dict(d).to_dict()
    except (ConfigError, TypeError, AttributeError):
        return d


def as_run_config(run, where: str = "run") -> RunConfig:
    """``run`` as a :class:`RunConfig`: itself, or read from its dict (the form of a run's
    ``config.json``); anything else is a ConfigError saying what was expected."""
    if isinstance(run, RunConfig):
        return run
    if isinstance(run, dict):
        return RunConfig.from_dict(run, where=where)
    raise ConfigError(
        f"{where}: expected a RunConfig (e.g. RunConfig(model_config('scrnn'), TrainConfig())) "
        f"or its dict, got {type(run).__name__}"
    )
