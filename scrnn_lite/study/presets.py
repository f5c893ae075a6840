"""The budgets a study runs under (``scrnn reproduce --preset``), and which of its runs
form the core set. Each preset is a :class:`Preset`: hidden size, batch, optimiser,
schedule, and the readings its base and all its runs add to the reading notes' defaults.

>>> PRESETS["cpu-metric"].train_config("ROOT", 10).objective
'norm'
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..config import TrainConfig, model_config
from ..errors import ConfigError

TRAINING_SUBJECTS = (1, 6, 7, 8, 9)
VALIDATION_SUBJECT = 11


@dataclass(frozen=True)
class Preset:
    """The budget and schedule every run of the study shares."""

    name: str
    description: str
    hidden_size: int | None  # None: each model's own (1024; ERD and LSTM-3LR 1000)
    batch_size: int  # in all: each of N processes under torchrun draws batch_size / N
    optimizer: str
    learning_rate: float
    lr_decay: float
    lr_decay_every: int
    iterations: int
    grad_clip: float | None
    validate_every: int
    checkpoint_every: int
    log_every: int = 50
    momentum: float = 0.9
    n_observed: int = 50
    short_future: int = 10
    long_future: int = 25
    input_noise_ramp: int = 3300  # ERD / LSTM-3LR noisy inputs (item 13)
    windows: tuple[str, ...] = ("srnn8", "srnn256")
    validation_windows: str = "srnn8"  # the windows of S11 that select the checkpoint
    # training switches every run of the preset takes (e.g. the objective); empty: none
    train_changes: Mapping[str, Any] = field(default_factory=dict)
    # runs that change one of the preset's readings: (name, model, model changes, train
    # changes, words); each compares with the run of its model ("scrnn": the base), or
    # with the earlier reading run named as its model, which it changes
    reading_runs: tuple[tuple[str, str, Mapping[str, Any], Mapping[str, Any], str], ...] = ()
    # model switches the comparison base adds to the notes' defaults (empty: none)
    base_changes: Mapping[str, Any] = field(default_factory=dict)
    # the optimiser of the optimiser comparison run, with its own settings
    other_optimizer: Mapping[str, Any] = field(default_factory=dict)
    # per-model changes (e.g. smaller ERD layers in the test preset)
    model_changes: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    seed: int = 0
    scaled_from: int | None = None  # the preset's own steps, when --iterations changed them

    def scaled(self, iterations: int) -> Preset:
        """The preset with ``iterations`` steps, its schedule (decay, validation,
        checkpoints, noise ramp) scaled in proportion; its name stays, and the commands
        and the report carry the number."""
        if iterations < 1:
            raise ConfigError(f"--iterations {iterations}: give a number of steps >= 1")
        f = iterations / self.iterations

        def at(n: int) -> int:
            return max(1, round(n * f))

        return dataclasses.replace(
            self, iterations=iterations, lr_decay_every=at(self.lr_decay_every),
            validate_every=at(self.validate_every), checkpoint_every=at(self.checkpoint_every),
            input_noise_ramp=at(self.input_noise_ramp), scaled_from=self.iterations,
            description=f"{self.description}; here scaled to {iterations} steps",
        )  # fmt: skip

    def with_seed(self, seed: int) -> Preset:
        """The preset with every run seeded by ``seed`` (a second seed of the study)."""
        if seed < 0:
            raise ConfigError(f"--seed {seed}: give a seed >= 0")
        return dataclasses.replace(self, seed=seed)

    def per_process_batch(self, world_size: int) -> int:
        if self.batch_size % world_size:
            raise ConfigError(
                f"preset {self.name}: batch {self.batch_size} does not split over "
                f"{world_size} processes; use a number of processes that divides it"
            )
        return self.batch_size // world_size

    def train_config(self, data: str, n_future: int, world_size: int = 1) -> TrainConfig:
        return self._train_config(data, n_future, world_size).replace(**self.train_changes)

    def _train_config(self, data: str, n_future: int, world_size: int) -> TrainConfig:
        return TrainConfig(
            data=data,
            training_subjects=TRAINING_SUBJECTS,
            validation_subject=VALIDATION_SUBJECT,
            n_future=n_future,
            optimizer=self.optimizer,
            learning_rate=self.learning_rate,
            momentum=self.momentum,
            lr_decay=self.lr_decay,
            lr_decay_every=self.lr_decay_every,
            batch_size=self.per_process_batch(world_size),
            iterations=self.iterations,
            grad_clip=self.grad_clip,
            input_noise_ramp=self.input_noise_ramp,
            validate_every=self.validate_every,
            checkpoint_every=self.checkpoint_every,
            log_every=self.log_every,
            seed=self.seed,
            validation_windows=self.validation_windows,
        )

    def model(self, name: str, **changes) -> Any:
        own = dict(self.model_changes.get(name, {}))
        if self.hidden_size is not None and name not in UNTRAINED:
            own.setdefault("hidden_size", self.hidden_size)
        return model_config(name, n_observed=self.n_observed, **{**own, **changes})


PAPER_SGD = {"optimizer": "sgd", "learning_rate": 5e-4, "momentum": 0.9}
ADAM = {"optimizer": "adam", "learning_rate": 1e-3}

PRESETS: dict[str, Preset] = {
    # Sec. 4.2 as the notes read it (item 11): a GPU, or a cluster with torchrun
    "paper": Preset(
        name="paper",
        description="Sec. 4.2 as the reading notes read it: 1024 units (ERD and LSTM-3LR "
        "1000), batch 32, SGD with momentum 0.9 at 5e-4 times 0.95 every 10,000 steps, "
        "100,000 steps, gradient clip 5, validation every 1,000 steps",
        hidden_size=None,
        batch_size=32,
        optimizer="sgd",
        learning_rate=5e-4,
        lr_decay=0.95,
        lr_decay_every=10000,
        iterations=100000,
        grad_clip=5.0,
        validate_every=1000,
        checkpoint_every=1000,
        other_optimizer=ADAM,
    ),
    # sized from the throughput measured on 2 CPU cores (see REPRODUCTION.md)
    "cpu": Preset(
        name="cpu",
        description="2 CPU cores, about two hours for the core set: hidden 256, batch 32, "
        "Adam at 1e-3 halved every 2,500 steps, 5,000 steps, gradient clip 5, validation "
        "every 250 steps",
        hidden_size=256,
        batch_size=32,
        optimizer="adam",
        learning_rate=1e-3,
        lr_decay=0.5,
        lr_decay_every=2500,
        iterations=5000,
        grad_clip=5.0,
        validate_every=250,
        checkpoint_every=250,
        input_noise_ramp=1000,
        base_changes={"residual": True},
        other_optimizer=PAPER_SGD,
    ),
    # the cpu budget with the readings that make the models learn the dynamics (the
    # study in REPRODUCTION.md, "Models that beat standing still"); the shipped weights'
    "cpu-metric": Preset(
        name="cpu-metric",
        description="hidden 256, batch 32, Adam at 1e-3 halved every 1,500 steps, 3,000 "
        "steps, clip 5, validation every 250 steps (about 20 minutes of one core for "
        "SC-RNN, 6 for Res-GRU), with four readings: the residual models start at "
        "zero-velocity (residual_start = zero), "
        "the objective is the mean un-squared per-frame norm of the error in raw radians "
        "over the scored dims (objective = norm, loss_space = raw, loss_dims = scored), "
        "no gram term, and checkpoints are selected on S11's 256 windows",
        hidden_size=256,
        batch_size=32,
        optimizer="adam",
        learning_rate=1e-3,
        lr_decay=0.5,
        lr_decay_every=1500,
        iterations=3000,
        grad_clip=5.0,
        validate_every=250,
        checkpoint_every=250,
        input_noise_ramp=600,
        validation_windows="srnn256",
        base_changes={"residual": True, "residual_start": "zero"},
        model_changes={"resgru": {"residual_start": "zero"}},
        train_changes={"objective": "norm", "loss_space": "raw", "loss_dims": "scored"},
        reading_runs=(
            (
                "resgru-default-start",
                "resgru",
                {"residual_start": "default"},
                {},
                "residual_start = default",
            ),
            (
                "scrnn-default-start",
                "scrnn",
                {"residual_start": "default"},
                {},
                "residual_start = default",
            ),
            (
                "scrnn-velocity-gram",
                "scrnn",
                {},
                {"objective": "norm+wgram", "gram_on": "velocities", "gram_weight": 0.01},
                "objective = norm+wgram, gram_on = velocities, gram_weight = 0.01",
            ),
            ("scrnn-geodesic", "scrnn", {}, {"objective": "geodesic"}, "objective = geodesic"),
            ("resgru-geodesic", "resgru", {}, {"objective": "geodesic"}, "objective = geodesic"),
            # a start one step further: damped velocity instead of standing still
            (
                "resgru-damped-start",
                "resgru",
                {"residual_start": "damped"},
                {},
                "residual_start = damped",
            ),
            (
                "scrnn-damped-start",
                "scrnn",
                {"residual_start": "damped"},
                {},
                "residual_start = damped",
            ),
            # the scale on the spatial GRU's term only: the pose read-out from 0 learns
            # directly, as Res-GRU's does, instead of through a product with s
            (
                "scrnn-joint-scale",
                "scrnn",
                {"start_scale": "joint_term"},
                {},
                "start_scale = joint_term",
            ),
            (
                "scrnn-damped-joint-scale",
                "scrnn",
                {"residual_start": "damped", "start_scale": "joint_term"},
                {},
                "residual_start = damped, start_scale = joint_term",
            ),
            # the ablations again at the readings of the shipped SC-RNN
            (
                "scrnn-damped-joint-scale-no-sca",
                "scrnn-damped-joint-scale",
                {"ablation": "no-sca"},
                {},
                "ablation = no-sca",
            ),
            (
                "scrnn-damped-joint-scale-left3x3",
                "scrnn-damped-joint-scale",
                {"spatial_weights": "left3x3"},
                {},
                "spatial_weights = left3x3",
            ),
            (
                "resgru-velocity-gram",
                "resgru",
                {},
                {"objective": "norm+wgram", "gram_on": "velocities", "gram_weight": 0.01},
                "objective = norm+wgram, gram_on = velocities, gram_weight = 0.01",
            ),
            # the action's one-hot beside every input (item 11), at the shipped readings
            (
                "scrnn-damped-joint-scale-left3x3-one-hot",
                "scrnn-damped-joint-scale-left3x3",
                {"action_one_hot": True},
                {},
                "action_one_hot = true",
            ),
            (
                "resgru-damped-start-one-hot",
                "resgru-damped-start",
                {"action_one_hot": True},
                {},
                "action_one_hot = true",
            ),
            # the geodesic objective at the shipped readings
            (
                "scrnn-damped-joint-scale-left3x3-geodesic",
                "scrnn-damped-joint-scale-left3x3",
                {},
                {"objective": "geodesic"},
                "objective = geodesic",
            ),
            (
                "resgru-damped-start-geodesic",
                "resgru-damped-start",
                {},
                {"objective": "geodesic"},
                "objective = geodesic",
            ),
            # at 0.01 the velocity gram term is 0.05% of the loss; at 10 it outweighs the norm
            (
                "resgru-velocity-gram-10",
                "resgru",
                {},
                {"objective": "norm+wgram", "gram_on": "velocities", "gram_weight": 10.0},
                "objective = norm+wgram, gram_on = velocities, gram_weight = 10",
            ),  # fmt: skip
        ),  # fmt: skip
        other_optimizer=PAPER_SGD,
    ),
    # seconds per run, for the tests: tiny models on synthetic motion
    "test": Preset(
        name="test",
        description="tests only: hidden 8, T = 10, 4 steps of Adam",
        hidden_size=8,
        batch_size=4,
        optimizer="adam",
        learning_rate=1e-3,
        lr_decay=1.0,
        lr_decay_every=1000,
        iterations=4,
        grad_clip=5.0,
        validate_every=2,
        checkpoint_every=2,
        log_every=1,
        n_observed=10,
        input_noise_ramp=2,
        base_changes={"residual": True},
        other_optimizer=PAPER_SGD,
        model_changes={"erd": {"erd_encoder_sizes": (8,), "erd_decoder_sizes": (8,)}},
    ),
}
CORE = (
    "zero-velocity",
    "damped-velocity",
    "resgru",
    "scrnn",
    "scrnn-residual",
    "scrnn-base",
    "scrnn-left3x3",
    "scrnn-no-sca",
)
UNTRAINED = ("zero-velocity", "damped-velocity")  # the predictors with nothing to train


def preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ConfigError(f"--preset {name!r}: choose one of {list(PRESETS)}")
    return PRESETS[name]
