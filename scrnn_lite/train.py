"""Training: random windows of the training subjects, the objective, the optimiser and
schedule of Sec. 4.2, validation with the protocol, checkpoints, resume, data-parallel.

>>> from scrnn_lite.config import RunConfig, TrainConfig, model_config
>>> run = RunConfig(model_config("scrnn", hidden_size=64),
...                 TrainConfig(data="synthetic", iterations=200))
>>> result = train(run, "runs/tiny")                    # doctest: +SKIP

A run folder holds ``config.json``, ``meta.json`` (seed, versions, device, threads),
``log.jsonl`` (one JSON object per logged step or validation), ``metrics.json`` (the
last validation), ``last.pt`` and ``best.pt`` (lowest validation error) and
``loss.png``. ``train(..., resume=True)`` continues a run exactly where its last
checkpoint left it: model, optimiser, step, and the random streams (bit for bit under a
fixed thread count; ``scrnn_lite.threads``).

Under ``torchrun --nproc_per_node N`` the same call trains data-parallel
(DistributedDataParallel; gloo on CPU, nccl on GPU): each process draws its own batches
of ``batch_size`` windows, gradients are averaged, and only rank 0 validates and writes.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from data_tools.dataset import as_dataset, open_dataset
from data_tools.errors import DataError
from data_tools.normalization import NormStats, compute_stats
from data_tools.protocol import load_windows

from . import __version__, threads
from .checkpoint import (
    BEST,
    LAST,
    atomic_save,
    check_same_config,
    load_checkpoint,
    load_model_state,
    make_checkpoint,
)
from .config import RESUMABLE_KEYS, RunConfig, as_run_config, objective_of
from .errors import ConfigError, PackageWarning, RunFileWarning, TrainingStopped
from .evaluate import ModelPredictor, evaluate, model_horizons
from .losses import geodesic_loss, training_loss, weighted_gram_loss
from .outputs import append_line, atomic_output, check_output_folder, write_text
from .registry import build_model, is_trainable
from .run_folder import CONFIG, RunLock, check_config_file, check_fresh_folder

# --- data ----------------------------------------------------------------------------


@dataclass
class TrainingData:
    """Normalised 25 Hz training sequences and a sampler of random windows."""

    sequences: list[np.ndarray]  # each [N_i, 99], float32, normalised
    names: list[str]
    actions: list[str] = field(default_factory=list)  # each recording's action

    @classmethod
    def from_dataset(cls, dataset, subjects, actions, stats: NormStats, length: int):
        seqs, names, acts = [], [], []
        for rid, frames in dataset.iter_recordings(subjects, actions):
            if len(frames) >= length:
                seqs.append(stats.normalize(frames).astype(np.float32))
                names.append(str(rid))
                acts.append(rid.action)
        if not seqs:
            raise DataError(
                f"{dataset.root}: no training recording of subjects {list(subjects)} has "
                f"{length} frames at 25 Hz"
            )
        return cls(seqs, names, acts)

    def sample(self, rng: np.random.Generator, batch: int, length: int) -> np.ndarray:
        """``batch`` windows of ``length`` frames: a recording uniformly, then a start
        uniformly (Martinez et al.'s sampler). [B, length, 99]."""
        return self.sample_labelled(rng, batch, length)[0]

    def sample_labelled(self, rng: np.random.Generator, batch: int, length: int):
        """:meth:`sample` (the same draws) and each window's action: (windows, names)."""
        idx = rng.integers(0, len(self.sequences), size=batch)
        out = np.empty((batch, length, self.sequences[0].shape[1]), dtype=np.float32)
        for b, i in enumerate(idx):
            seq = self.sequences[i]
            s = rng.integers(0, len(seq) - length + 1)
            out[b] = seq[s : s + length]
        return out, [self.actions[i] for i in idx] if self.actions else None


# --- distributed ---------------------------------------------------------------------


@dataclass
class Dist:
    """Where this process stands in a data-parallel run (world size 1 when alone)."""

    rank: int = 0
    world_size: int = 1
    started_here: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, device: torch.device) -> Dist:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        started = False
        if not dist.is_initialized():
            dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
            started = True
        return cls(dist.get_rank(), dist.get_world_size(), started)

    def all_finite(self, value: float) -> bool:
        """True when ``value`` is finite on every process (all stop together)."""
        if self.world_size == 1:
            return math.isfinite(value)
        flag = torch.tensor([0.0 if math.isfinite(value) else 1.0])
        dist.all_reduce(flag)
        return flag.item() == 0

    def gather(self, obj):
        if self.world_size == 1:
            return [obj]
        out = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def barrier(self):
        if self.world_size > 1:
            dist.barrier()

    def close(self):
        if self.started_here:
            dist.destroy_process_group()


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available here")
    if name == "cuda" and "LOCAL_RANK" in os.environ:
        return torch.device("cuda", int(os.environ["LOCAL_RANK"]))
    return torch.device(name)


# --- the loop ------------------------------------------------------------------------


@dataclass
class TrainResult:
    """Where a run ended: its folder, its step, the best and last validation errors
    (mean Euler-angle error in radians over the model's horizons; None without
    validation), the log rows, and the process's rank (0 when alone)."""

    run_dir: Path
    step: int
    best_val_error: float | None
    last_val_error: float | None
    log: list[dict] = field(default_factory=list)
    rank: int = 0


def learning_rate(step: int, cfg) -> float:
    """``lr * decay^(step // every)``: the step decay of Sec. 4.2 (item 11)."""
    return cfg.learning_rate * cfg.lr_decay ** (step // cfg.lr_decay_every)


def make_optimizer(params, cfg) -> torch.optim.Optimizer:
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.learning_rate, momentum=cfg.momentum)
    if cfg.optimizer == "rmsprop":
        return torch.optim.RMSprop(params, lr=cfg.learning_rate, momentum=cfg.momentum)
    return torch.optim.Adam(params, lr=cfg.learning_rate)


class NonFiniteLoss(Exception):
    """The loss of a training step is NaN or infinite (no update was made)."""


def train_step(model, observed, future, objective, optimizer, grad_clip=None, teacher=None,
               is_finite: Callable[[float], bool] = math.isfinite,
               action=None) -> dict:  # fmt: skip
    """One optimisation step on one batch: predict, score, backpropagate, clip, update.

    ``observed`` [B, T, 99] and ``future`` [B, T', 99] normalised; ``objective(pred,
    future)`` -> ``(loss, terms)`` (:func:`make_objective`); ``teacher`` the frames fed
    back under ``decoder_feed = "ground_truth"`` (default: ``future``); ``action`` the
    windows' actions, for a model built with ``action_one_hot``. Returns the loss terms
    (floats), the gradient norm before clipping among them.
    """
    teacher = future if teacher is None else teacher
    prediction = model(observed, future.shape[1], teacher, action=action)
    loss, terms = objective(prediction, future)
    if not is_finite(loss.item()):
        raise NonFiniteLoss(loss.item())
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip is not None:
        terms["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip))
    optimizer.step()
    return terms


SCORED_FROM = 6  # dims 0-5 (the root's translation and rotation) are zeroed when scoring


def objective_columns(loss_columns: torch.Tensor, loss_dims: str) -> torch.Tensor:
    """The dims the objective compares: the model's loss columns, or (``"scored"``) only
    those the protocol scores."""
    if loss_dims == "scored":
        return loss_columns[loss_columns >= SCORED_FROM]
    return loss_columns


def make_objective(run: RunConfig, loss_columns: torch.Tensor, stats: NormStats):
    """The training objective of ``run`` (item 10) as ``objective(pred, future) -> (loss,
    terms)`` on normalised frames [B, T', 99]: the model's loss columns (or the scored ones
    among them, ``loss_dims``), in normalised or raw units (``loss_space``). Under
    ``gram_on = "velocities"`` the weighted gram compares frame-to-frame differences.
    "geodesic" compares the rotations of joints 1-31 (raw exponential maps) by angle."""
    cfg, name = run.train, objective_of(run)
    weight = cfg.mhu_gram_weight if name == "mse+gram_pair" else cfg.effective_gram_weight
    cols = objective_columns(loss_columns, cfg.loss_dims)
    std_all, mean_all = torch.as_tensor(stats.std), torch.as_tensor(stats.mean)

    def raw(x: torch.Tensor, c) -> torch.Tensor:
        return x * std_all[c].to(x) + mean_all[c].to(x)

    if name == "geodesic":
        joints = torch.arange(SCORED_FROM, 99)  # joints 1..31, three dims each

        def geodesic(pred: torch.Tensor, future: torch.Tensor):
            B, n = pred.shape[:2]
            p = raw(pred[..., joints], joints).reshape(B, n, -1, 3)
            t = raw(future[..., joints], joints).reshape(B, n, -1, 3)
            loss = geodesic_loss(p, t)
            return loss, {"geodesic": float(loss.detach()), "total": float(loss.detach())}

        return geodesic

    def objective(pred: torch.Tensor, future: torch.Tensor):
        p, t = pred[..., cols], future[..., cols]
        if cfg.loss_space == "raw":
            p, t = raw(p, cols), raw(t, cols)
        if cfg.gram_on == "velocities" and "wgram" in name:
            return _with_velocity_gram(p, t, name, weight, cfg, run.model.n_observed)
        return training_loss(
            p, t, objective=name, gram_weight=weight, gram_rbf_tau=cfg.gram_rbf_tau,
            gram_norm=cfg.gram_norm, n_observed=run.model.n_observed,
            gram_weights_from=cfg.gram_weights_from,
        )  # fmt: skip

    return objective


def _with_velocity_gram(p, t, name, weight, cfg, n_observed):
    """The objective's frame term on the frames, its weighted gram on the velocities
    ``x_{t'+1} - x_{t'}`` [B, T'-1, D] (the motion, not the pose it happens around)."""
    frame_term = name.split("+")[0]  # "mse" or "norm"
    loss, terms = training_loss(p, t, objective=frame_term)
    gram = weighted_gram_loss(p.diff(dim=1), t.diff(dim=1), tau=cfg.gram_rbf_tau,
                              norm=cfg.gram_norm, n_observed=n_observed,
                              weights_from=cfg.gram_weights_from)  # fmt: skip
    total = loss + weight * gram
    terms.update(wgram=float(gram.detach()), total=float(total.detach()))
    return total, terms


def input_noise_std(step: int, model_cfg, train_cfg) -> float:
    """Noisy-input curriculum of ERD / LSTM-3LR: std from 0.01 to the maximum over
    ``input_noise_ramp`` steps (the SRNN code's schedule), 0 for other models."""
    top = model_cfg.input_noise_std
    if top <= 0:
        return 0.0
    frac = min(1.0, step / max(1, train_cfg.input_noise_ramp))
    return 0.01 + (top - 0.01) * frac


def _rng_state(np_rng: np.random.Generator, noise_gen: torch.Generator) -> dict:
    return {"numpy": np_rng.bit_generator.state, "torch_noise": noise_gen.get_state()}


def _set_rng_state(state: dict, np_rng: np.random.Generator, noise_gen: torch.Generator):
    np_rng.bit_generator.state = state["numpy"]
    noise_gen.set_state(state["torch_noise"])


def read_log(path: Path) -> list[dict]:
    """The rows of a run's ``log.jsonl``.

    A last line cut short (what a kill while it was written leaves) is dropped with a
    :class:`RunFileWarning`; any other damage is a ``ConfigError`` naming the line, since
    resuming rewrites the log from these rows."""
    lines = path.read_bytes().split(b"\n")
    rows = []
    for n, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            row = json.loads(raw.decode("utf-8"))
            if not isinstance(row, dict) or not isinstance(row.get("step"), int):
                raise ValueError("a log row is a JSON object with an integer 'step'")
        except ValueError as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            if n == len(lines):  # no newline after it: the write was cut short
                warnings.warn(
                    f"{path}, line {n}: the last line was cut short (the run was stopped "
                    "while writing it); it is dropped",
                    RunFileWarning,
                    stacklevel=2,
                )
                break
            raise ConfigError(
                f"{path}, line {n}: damaged ({e}); repair or delete that line, then resume"
            ) from None
        rows.append(row)
    return rows


def can_draw() -> bool:
    """Whether the loss curve can be drawn; said at the start, not after the training."""
    try:
        import matplotlib.figure  # noqa: F401
    except ImportError as e:
        warnings.warn(
            f"matplotlib does not import ({e}): the run trains, but without its loss.png; "
            "install matplotlib to have it drawn",
            PackageWarning,
            stacklevel=3,
        )
        return False
    return True


class Trainer:
    """One training run. ``run()`` trains to ``config.train.iterations`` steps."""

    def __init__(
        self,
        run: RunConfig,
        run_dir: str | os.PathLike,
        resume: bool = False,
        progress: bool = True,
        dataset=None,
        on_validation: Callable[[int, float], None] | None = None,
        overwrite: bool = False,
    ):
        run = as_run_config(run)
        if run.train.training_actions == "per_action":  # a folder of runs, one per action
            raise ConfigError("training_actions 'per_action': use per_action.train_per_action")
        self.run_cfg, self.cfg = run, run.train
        self.run_dir = check_output_folder(run_dir, "run folder")
        if dataset is None or isinstance(dataset, str | os.PathLike):  # a folder we read
            from .inputs import data_inputs
            from .outputs import check_folder_not_input

            data = str(dataset if dataset is not None else self.cfg.data)
            check_folder_not_input(self.run_dir, "run folder", data_inputs(data))
        self.progress = progress
        self.on_validation = on_validation
        self.device = resolve_device(self.cfg.device)
        self.dist = Dist.from_env(self.device)
        if self.dist.world_size > 1 and self.device.type == "cuda":
            self.device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        self.n_observed = run.model.n_observed
        self.length = self.n_observed + self.cfg.n_future
        self.fresh_start = not resume
        self.lock = RunLock(self.run_dir)
        made = self._claim_folder(overwrite) if self.dist.is_main else []
        self._draws = self.dist.is_main and can_draw()
        try:
            self._prepare(run, dataset, resume)
        except BaseException:
            self._let_go(made)
            raise

    def _claim_folder(self, overwrite: bool) -> list[Path]:
        """Make the run folder, take its lock, and only then look at what it holds: a
        training that started earlier but loads its data for longer can neither delete
        the run of one that finished meanwhile, nor slip in between. Returns the folders
        made here (removed again when the training cannot start)."""
        missing = [p for p in (self.run_dir, *self.run_dir.parents) if not p.exists()]
        self.run_dir.mkdir(parents=True, exist_ok=True)
        try:
            self.lock.acquire()
            if self.fresh_start:
                check_fresh_folder(self.run_dir, overwrite)
        except BaseException:
            self._let_go(missing)
            raise
        return missing

    def _let_go(self, made: list[Path]) -> None:
        self.lock.release()
        for folder in made:  # deepest first; one that holds anything stays
            try:
                folder.rmdir()
            except OSError:
                break

    def _prepare(self, run: RunConfig, dataset, resume: bool) -> None:
        cfg = self.cfg
        if dataset is None:
            dataset = open_dataset(cfg.data, seed=cfg.synthetic_seed)
        self.dataset = as_dataset(dataset, seed=cfg.synthetic_seed)
        ckpt = self._resume_checkpoint() if resume else None
        if ckpt is not None:
            self.stats = NormStats.from_dict(ckpt["stats"])
        else:
            self.stats = compute_stats(self.dataset, cfg.training_subjects, cfg.actions)
        self.data = TrainingData.from_dataset(
            self.dataset, cfg.training_subjects, cfg.actions, self.stats, self.length
        )
        with torch.random.fork_rng(devices=[]):  # model init: seeded, global RNG untouched
            torch.manual_seed(cfg.seed)
            self.model = build_model(run.model, self.stats.used_dims).to(self.device)
        self.objective = make_objective(run, self.model.mapping.loss_columns, self.stats)
        self.trainable = is_trainable(self.model)
        self.optimizer = make_optimizer(self.model.parameters(), cfg) if self.trainable else None
        self.np_rng = np.random.default_rng([cfg.seed, self.dist.rank])
        self.noise_gen = torch.Generator().manual_seed(cfg.seed * 1000 + self.dist.rank)
        self.step = 0
        self.best_val = math.inf
        self.last_val: float | None = None
        self.log_rows: list[dict] = []
        self._val_step: int | None = None  # the step of the last finite validation
        self._best_step: int | None = None
        self._last_saved_val: float | None = None  # last.pt's own validation, if any
        self._bad_val: float | None = None
        self._config_written: str | None = None
        self._val_windows = self._validation_windows()
        if ckpt is not None:
            self._restore(ckpt)
        self.net = self.model
        if self.dist.world_size > 1 and self.trainable:
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.net = DistributedDataParallel(self.model, device_ids=ids)

    # --- checkpoints ---------------------------------------------------------------

    def _resume_checkpoint(self) -> dict:
        path = self.run_dir / LAST
        if not path.is_file():
            raise ConfigError(f"--resume {self.run_dir}: no {LAST} to resume from")
        ckpt = load_checkpoint(path)
        check_same_config(ckpt, self.run_cfg, ignore=RESUMABLE_KEYS)
        check_config_file(self.run_dir / CONFIG, ckpt, self.run_cfg)
        saved_world = ckpt.get("world_size", 1)
        if saved_world != self.dist.world_size:
            raise ConfigError(
                f"{path}: written by a run of {saved_world} process(es); resume it with "
                f"the same number (now {self.dist.world_size})"
            )
        return ckpt

    def _restore(self, ckpt: dict) -> None:
        load_model_state(self.model, ckpt)
        if self.optimizer is not None and ckpt["optimizer"] is not None:
            try:
                self.optimizer.load_state_dict(ckpt["optimizer"])
            except (ValueError, KeyError, RuntimeError) as e:
                raise ConfigError(
                    f"{ckpt['path']}: its optimizer part does not fit the optimizer of its "
                    f"config ({type(e).__name__}: {e})"
                ) from None
        self.step = int(ckpt["step"])
        self.best_val = float(ckpt.get("best_val_error", math.inf))
        self.last_val = ckpt.get("val_error")
        _set_rng_state(ckpt["rng"][self.dist.rank], self.np_rng, self.noise_gen)
        log = self.run_dir / "log.jsonl"
        if log.is_file():  # keep the log consistent with the checkpoint's step
            self.log_rows = [r for r in read_log(log) if r["step"] <= self.step]

    def save(self, name: str = LAST) -> None:
        """Write a checkpoint; rank 0 writes.

        ``last.pt`` holds every process's random streams (all processes join the gather),
        so a data-parallel run resumes exactly; ``best.pt`` is written by rank 0 alone,
        right after its validation, and is for evaluation.
        """
        if not all(torch.isfinite(p).all() for p in self.model.parameters()):
            raise self._stopped(f"the weights became non-finite at step {self.step}")
        own = _rng_state(self.np_rng, self.noise_gen)
        states = self.dist.gather(own) if name == LAST else [own]
        if not self.dist.is_main:
            return
        ckpt = make_checkpoint(
            self.run_cfg, self.stats, self.model, self.optimizer, self.step, states,
            val_error=self.last_val, best_val_error=self.best_val,
            world_size=self.dist.world_size,
        )  # fmt: skip
        atomic_save(ckpt, self.run_dir / name)
        if name == LAST:
            self._write_config()
        if name == BEST:
            self._best_step = self.step

    def _stopped(self, reason: str) -> TrainingStopped:
        """The stop of a run gone non-finite, naming the checkpoints left to use."""
        return TrainingStopped(
            f"{reason}; stopped. {self._checkpoint_note()}; lower learning_rate or set grad_clip"
        )

    def _checkpoint_note(self) -> str:
        """last.pt (finite weights: :meth:`save` refuses others) and best.pt (the lowest
        finite validation), each with its step and its own validation when known."""
        notes = []
        last, best = self.run_dir / LAST, self.run_dir / BEST
        if last.is_file():
            own = self._last_saved_val
            val = f", validation {own:.3f} rad" if own is not None else ", not validated"
            if self.cfg.validation_subject is None:
                val = ""
            notes.append(f"The last good checkpoint is {last} (step {self._last_saved_step}{val})")
        if best.is_file() and not math.isinf(self.best_val):
            step = self._best_step
            if step is None:  # a resumed run: best.pt was written before it
                try:
                    step = load_checkpoint(best)["step"]
                except ConfigError:
                    step = "?"
            lead = "the best is" if notes else "The best checkpoint is"
            notes.append(f"{lead} {best} (step {step}, validation {self.best_val:.3f} rad)")
        return "; ".join(notes) or "no checkpoint was written yet"

    # --- one step ------------------------------------------------------------------

    def split(self, batch: torch.Tensor):
        """A batch [B, T+T', 99] as ``(observed, future, teacher)``: the noisy-input
        curriculum (ERD, LSTM-3LR) perturbs the inputs, never the targets."""
        T = self.n_observed
        observed, future = batch[:, :T], batch[:, T:]
        std = input_noise_std(self.step, self.run_cfg.model, self.cfg)
        if std == 0:
            return observed, future, future
        noise = torch.randn(batch.shape, generator=self.noise_gen).to(batch) * std
        return observed + noise[:, :T], future, future + noise[:, T:]

    def train_step(self) -> dict:
        cfg = self.cfg
        threads.tick()
        windows, actions = self.data.sample_labelled(self.np_rng, cfg.batch_size, self.length)
        batch = torch.as_tensor(windows, device=self.device)
        labels = actions if self.run_cfg.model.action_one_hot else None
        for g in self.optimizer.param_groups:
            g["lr"] = learning_rate(self.step, cfg)
        observed, future, teacher = self.split(batch)
        try:
            terms = train_step(self.net, observed, future, self.objective, self.optimizer,
                               cfg.grad_clip, teacher, is_finite=self.dist.all_finite,
                               action=labels)  # fmt: skip
        except NonFiniteLoss as e:
            raise self._stopped(f"the loss became {e.args[0]} at step {self.step + 1}") from None
        self.step += 1
        return {**terms, "lr": self.optimizer.param_groups[0]["lr"],
                "grad_norm": terms.get("grad_norm")}  # fmt: skip

    # --- validation ----------------------------------------------------------------

    def validate(self) -> float | None:
        """Protocol (srnn8) on the validation subject: mean Euler error over the scored
        actions and the model's horizons. Rank 0 only."""
        subject = self.cfg.validation_subject
        if subject is None or not self.dist.is_main:
            return None
        hz = model_horizons(self.cfg.n_future)
        predictor = ModelPredictor(self.model, self.stats, self.device)
        res = evaluate(predictor, None, horizons_ms=hz, metrics=("euler",),
                       protocol_windows=self._val_windows)["euler"]  # fmt: skip
        if not res.actions:
            return None
        avg = res.average
        err = float(np.mean([avg[ms] for ms in hz]))
        row = {"step": self.step, "val_error": err, "val": {str(k): v for k, v in avg.items()}}
        self._log(row)
        if not math.isfinite(err):  # the run stops (all processes: _stop_on_bad_validation)
            self._bad_val = err
            return None
        self.last_val, self._val_step = err, self.step
        improved = err < self.best_val
        if improved:
            self.best_val = err
        msg = (
            f"step {self.step}: validation S{subject} mean {err:.3f} rad (best "
            f"{self.best_val:.3f}) | " + " ".join(f"{ms}ms {avg[ms]:.2f}" for ms in hz)
        )
        self._print(msg)
        if self.on_validation:
            self.on_validation(self.step, err)
        return err if improved else None

    def _validation_windows(self):
        """The validation windows, cut before the first step: a missing validation
        subject or a bad file of it shows now, not at the first validation."""
        subject = self.cfg.validation_subject
        if subject is None:
            return None
        try:
            w = load_windows(self.dataset, subject, self.cfg.actions, self.cfg.validation_windows)
        except DataError as e:
            raise DataError(f"validation_subject {subject}: {e}") from None
        if not w.actions:
            action, why = next(iter(w.unscored.items()), ("-", "no actions"))
            raise DataError(
                f"validation_subject {subject}: none of its actions can be scored (e.g. "
                f"{action}: {why}); choose another validation subject, or none"
            )
        return w

    def _stop_on_bad_validation(self) -> None:
        """Every process stops when rank 0's validation was not finite."""
        bad = self._bad_val
        if not self.dist.all_finite(0.0 if bad is None else bad):
            shown = bad if bad is not None else "non-finite"
            raise self._stopped(f"the validation error became {shown} at step {self.step}")

    # --- bookkeeping ---------------------------------------------------------------

    def _print(self, msg: str) -> None:
        if self.progress:
            from tqdm.auto import tqdm

            tqdm.write(msg)

    def _log(self, row: dict) -> None:
        self.log_rows.append(row)
        append_line(self.run_dir / "log.jsonl", json.dumps(row), "run folder")

    def _write_meta(self) -> None:
        meta = {
            "seed": self.cfg.seed,
            "library_version": __version__,
            "torch_version": torch.__version__,
            "numpy_version": np.__version__,
            "python": platform.python_version(),
            "device": str(self.device),
            "threads": torch.get_num_threads(),
            "thread_policy": threads.installed().name if threads.installed() else "torch's",
            "world_size": self.dist.world_size,
            "objective": objective_of(self.run_cfg),
            "parameters": sum(p.numel() for p in self.model.parameters()),
            "training_recordings": len(self.data.sequences),
        }
        if self.fresh_start:  # a resumed run's file follows its last.pt (save)
            self._write_config()
        write_text(self.run_dir / "meta.json", json.dumps(meta, indent=1), "run folder")
        write_text(self.run_dir / "stats.json", json.dumps(self.stats.to_dict()), "run folder")

    def _write_config(self) -> None:
        """config.json: the config of last.pt (a run killed before its first checkpoint
        leaves the file as its last.pt has it)."""
        text = self.run_cfg.to_json()
        if text != self._config_written:
            write_text(self.run_dir / CONFIG, text, "run folder")
            self._config_written = text

    def _rewrite_log(self) -> None:
        text = "".join(json.dumps(row) + "\n" for row in self.log_rows)
        write_text(self.run_dir / "log.jsonl", text, "run folder")

    def _finish(self) -> None:
        if self.last_val is not None:
            step = self._val_step if self._val_step is not None else self.step  # the validation's
            metrics = {"step": step, "val_error": self.last_val,
                       "best_val_error": self.best_val}  # fmt: skip
            last_val_row = next((r for r in reversed(self.log_rows) if "val" in r), None)
            if last_val_row:
                metrics["val"] = last_val_row["val"]
            write_text(self.run_dir / "metrics.json", json.dumps(metrics, indent=1), "run folder")
        rows = [r for r in self.log_rows if "loss" in r or "val_error" in r]
        if rows and self._draws:
            # a Figure outside pyplot: the caller's backend and figures are left alone (a
            # notebook that trains goes on drawing inline)
            from matplotlib.figure import Figure

            from .viz import plot_loss_curves

            fig = Figure(figsize=(6.0, 3.5))
            plot_loss_curves(rows, fig.subplots())
            with atomic_output(self.run_dir / "loss.png", "run folder") as tmp:
                fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight")

    # --- the run -------------------------------------------------------------------

    def run(self) -> TrainResult:
        try:
            return self._run()
        finally:
            self.lock.release()

    def _run(self) -> TrainResult:
        cfg = self.cfg
        if self.dist.is_main:
            if self.fresh_start:  # nothing of an overwritten run may be taken for this one's
                for name in (LAST, BEST, "metrics.json", "loss.png"):
                    (self.run_dir / name).unlink(missing_ok=True)
            self._write_meta()
            self._rewrite_log()
        self._last_saved_step = self.step
        if not self.trainable:
            if self.step == 0:
                self.validate()
            self.save(LAST)
            if self.dist.is_main:
                self._finish()
            return self._result()
        if self.step >= cfg.iterations and self.dist.is_main:
            self._print(
                f"{self.run_dir} is at step {self.step} of {cfg.iterations} already; "
                "nothing to train (give more iterations to continue)"
            )
        bar = None
        if self.progress and self.dist.is_main:
            from tqdm.auto import tqdm

            bar = tqdm(total=cfg.iterations, initial=self.step, desc="training",
                       unit="step", dynamic_ncols=True)  # fmt: skip
        t0 = time.perf_counter()
        self.net.train()
        try:
            while self.step < cfg.iterations:
                out = self.train_step()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{out['total']:.4f}", refresh=False)
                if self.dist.is_main and (self.step % cfg.log_every == 0 or self.step == 1):
                    self._log({"step": self.step, "loss": out["total"], **{
                        k: v for k, v in out.items() if k != "total"},
                        "elapsed_s": round(time.perf_counter() - t0, 3),
                        "threads": torch.get_num_threads()})  # fmt: skip
                done = self.step == cfg.iterations
                if self.step % cfg.validate_every == 0 or done:
                    improved = self.validate()
                    self._stop_on_bad_validation()
                    if improved is not None:
                        self.save(BEST)
                if self.step % cfg.checkpoint_every == 0 or done:
                    self.save(LAST)
                    self._last_saved_step = self.step
                    self._last_saved_val = self.last_val if self._val_step == self.step else None
        finally:
            if bar is not None:
                bar.close()
            if self.dist.is_main:
                self._finish()
        self.dist.barrier()
        return self._result()

    def _result(self) -> TrainResult:
        return TrainResult(self.run_dir, self.step, self.best_val_or_none, self.last_val,
                           self.log_rows, self.dist.rank)  # fmt: skip

    @property
    def best_val_or_none(self) -> float | None:
        return None if math.isinf(self.best_val) else self.best_val

    def close(self) -> None:
        self.lock.release()
        self.net = self.model  # DDP's reducer goes before the process group it works in
        self.dist.close()


def train(
    run: RunConfig,
    run_dir: str | os.PathLike,
    resume: bool = False,
    progress: bool = True,
    dataset=None,
    overwrite: bool = False,
) -> TrainResult:
    """Train ``run`` into ``run_dir`` (or continue it with ``resume=True``).

    ``run`` is a :class:`~scrnn_lite.config.RunConfig` or its dict; ``dataset`` (a
    :class:`~data_tools.h36m.H36MDataset`, an in-memory dataset, a data folder or
    ``"synthetic"``) replaces ``run.train.data``; a folder that holds a run is refused
    unless ``resume`` or ``overwrite``.
    """
    trainer = Trainer(run, run_dir, resume=resume, progress=progress, dataset=dataset,
                      overwrite=overwrite)  # fmt: skip
    try:
        return trainer.run()
    finally:
        trainer.close()
