"""Predictors through the evaluation protocol of :mod:`data_tools.protocol`.

A trained model works on normalised frames in torch; the protocol hands raw 99-d numpy
frames to any callable. :class:`ModelPredictor` sits between the two: normalise, predict
in eval mode without gradients, un-normalise.

>>> from data_tools.dataset import synthetic_dataset                    # doctest: +SKIP
>>> results = evaluate(zero_velocity_predictor(), synthetic_dataset(), subject=5)  # doctest: +SKIP
>>> print(results["euler"].to_markdown())                               # doctest: +SKIP
"""

from __future__ import annotations

import json
import operator
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from data_tools import protocol
from data_tools.dataset import as_dataset
from data_tools.normalization import NormStats
from data_tools.skeleton import FRAME_DIM

from . import threads
from .checkpoint import load_checkpoint, load_model_state
from .config import ModelConfig, RunConfig
from .errors import ConfigError
from .predictor import action_indices
from .registry import build_model

HORIZON_SETS = {
    "short": protocol.SHORT_TERM_MS,
    "long": protocol.LONG_TERM_MS,
    "all": protocol.HORIZONS_MS,
}


def horizons(spec: str | int | Iterable[int], flag: str = "--horizons") -> tuple[int, ...]:
    """``"short"`` (80-400 ms), ``"long"`` (560-1000 ms), ``"all"``, or explicit ms (one
    number, a list, or text like ``"80,400"``). ``flag`` names the argument in errors."""
    usage = "use short, long, all or horizons in ms like 80,160,400"
    if isinstance(spec, str):
        if spec in HORIZON_SETS:
            return HORIZON_SETS[spec]
        try:
            spec = [int(v) for v in spec.split(",")]
        except ValueError:
            raise ConfigError(f"{flag} {spec!r}: {usage}") from None
    if isinstance(spec, int | np.integer):
        spec = [spec]
    try:
        out = tuple(operator.index(v) for v in spec)
    except TypeError:
        raise ConfigError(f"{flag} {spec!r}: {usage}") from None
    reach = protocol.N_FUTURE * protocol.FRAME_MS  # the ground truth of a window, in ms
    for ms in out:
        if ms % protocol.FRAME_MS or ms < protocol.FRAME_MS:
            raise ConfigError(f"{flag}: horizon {ms} ms is not a multiple of 40 ms (25 Hz)")
        if ms > reach:
            raise ConfigError(
                f"{flag}: horizon {ms} ms is past the {reach} ms of ground truth of a "
                f"window ({protocol.N_FUTURE} frames); choose horizons from 40 to {reach} ms"
            )
    return out


def model_horizons(n_future: int) -> tuple[int, ...]:
    """The horizons a model trained for ``n_future`` frames reports (item 11, "separate"):
    80-400 ms for T' = 10, 560-1000 ms for T' = 25, otherwise those it reaches."""
    if n_future == 10:
        return protocol.SHORT_TERM_MS
    if n_future == 25:
        return protocol.LONG_TERM_MS
    reach = [ms for ms in protocol.HORIZONS_MS if protocol.horizon_index(ms) < n_future]
    return tuple(reach) or (protocol.FRAME_MS * n_future,)


class ModelPredictor:
    """A model as a protocol predictor: raw frames [W, T, 99] (numpy) -> raw [W, horizon, 99]."""

    def __init__(
        self,
        model: torch.nn.Module,
        stats: NormStats | dict,
        device: str | torch.device = "cpu",
        batch_size: int = 256,
        name: str = "",
    ):
        if not isinstance(model, torch.nn.Module):
            raise ConfigError(
                f"ModelPredictor: model must be a torch model (build_model, load_run), got "
                f"{type(model).__name__}"
            )
        if isinstance(stats, dict):
            stats = NormStats.from_dict(stats)
        if not isinstance(stats, NormStats):
            raise ConfigError(
                "ModelPredictor: stats must be the NormStats the model was trained with (a "
                f"run's stats.json, or load_run(...).stats), got {type(stats).__name__}"
            )
        self.model, self.stats = model, stats
        self.device = torch.device(device)
        self.batch_size = batch_size
        self.name = name or getattr(getattr(model, "config", None), "model", "model")

    def _dtype(self) -> torch.dtype:
        p = next(self.model.parameters(), None)
        return p.dtype if p is not None else torch.float32

    @property
    def takes_action(self) -> bool:
        """Whether the model reads the windows' action (``action_one_hot``): the protocol
        then calls it with ``action=`` the action's name."""
        return bool(getattr(getattr(self.model, "config", None), "action_one_hot", False))

    @torch.inference_mode()
    def __call__(self, observed: np.ndarray, horizon: int, action=None) -> np.ndarray:
        return self.predict(observed, horizon, action=action)[0]

    @torch.inference_mode()
    def predict(self, observed: np.ndarray, horizon: int, return_attention: bool = False,
                action=None):  # fmt: skip
        """Predictions (raw, float64 numpy) and, if asked, the attention records per batch.

        ``observed`` [W, T_obs, 99] may be longer than the model's ``n_observed``: the
        model sees the last ``n_observed`` frames. ``action``: the windows' action (one
        name, or one per window), for a model built with ``action_one_hot``."""
        observed = raw_frames(observed)
        labels = None
        if self.takes_action:
            labels = action_indices(action, len(observed))
        # a model trained on T observed frames reads the last T of the protocol's 50
        T = getattr(getattr(self.model, "config", None), "n_observed", None)
        if T is not None and observed.shape[1] > T:
            observed = observed[:, -T:]  # [W, T, 99]
        was_training = self.model.training
        self.model.eval()
        outs, records = [], []
        try:
            for i in range(0, len(observed), self.batch_size):
                threads.tick()
                x = torch.as_tensor(
                    self.stats.normalize(np.asarray(observed[i : i + self.batch_size])),
                    dtype=self._dtype(),
                    device=self.device,
                )
                a = None if labels is None else labels[i : i + self.batch_size]
                if return_attention:
                    y, rec = self.model(x, horizon, return_attention=True, action=a)
                    records.append(rec)
                else:
                    y = self.model(x, horizon, action=a)
                outs.append(self.stats.unnormalize(y.double().cpu().numpy()))
        finally:
            self.model.train(was_training)
        return np.concatenate(outs), records


def raw_frames(observed) -> np.ndarray:
    """Observed raw frames [W, T, 99] as a float64 array (a tensor or a list is fine)."""
    if isinstance(observed, torch.Tensor):
        observed = observed.detach().cpu().numpy()
    try:
        observed = np.asarray(observed, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"observed must be raw frames [W, T, 99] of numbers ({e})") from None
    if observed.ndim != 3 or observed.shape[-1] != FRAME_DIM:
        raise ConfigError(
            f"observed must be raw frames [W, T, {FRAME_DIM}] ({FRAME_DIM} values per frame), "
            f"got shape {observed.shape}"
        )
    return observed


def zero_velocity_predictor() -> protocol.Predictor:
    """The protocol's zero-velocity predictor (no model, no statistics needed)."""
    return protocol.zero_velocity


def damped_velocity_predictor() -> protocol.Predictor:
    """The parameter-free damped velocity (``data_tools.protocol.damped_velocity``, decay
    0.5): the bar a model has to clear to have learned the basic dynamics."""
    return protocol.damped_velocity


UNTRAINED = {"zero-velocity": zero_velocity_predictor, "damped-velocity": damped_velocity_predictor}


@dataclass
class LoadedRun:
    """A model restored from a checkpoint, with what it was trained with."""

    model: torch.nn.Module
    stats: NormStats
    run_config: RunConfig
    checkpoint: dict

    @property
    def name(self) -> str:
        return display_name(self.run_config.model)

    def predictor(self, device="cpu") -> ModelPredictor:
        return ModelPredictor(self.model.to(device), self.stats, device, name=self.name)


def load_run(path: str | Path, device="cpu", fast: bool = True) -> LoadedRun:
    """Rebuild a model from a run folder (best checkpoint, else last) or a checkpoint file;
    ``fast=False`` loads the weights into the readable reference model (same layout)."""
    ckpt = load_checkpoint(path, map_location=device)
    run_config = RunConfig.from_dict(ckpt["config"], where=ckpt["path"])
    stats = NormStats.from_dict(ckpt["stats"])
    model = build_model(run_config.model, stats.used_dims, fast=fast)
    load_model_state(model, ckpt)
    model.to(device).eval()
    return LoadedRun(model, stats, run_config, ckpt)


def display_name(cfg: ModelConfig) -> str:
    """A table row name: "SC-RNN", "SC-RNN w/o SCA", "Res-GRU", ..."""
    base = {
        "scrnn": "SC-RNN", "resgru": "Res-GRU", "erd": "ERD", "lstm3lr": "LSTM-3LR",
        "mhu": "MHU", "zero-velocity": "zero-velocity", "damped-velocity": "damped velocity",
    }[cfg.model]  # fmt: skip
    if cfg.model == "scrnn" and cfg.ablation != "none":
        base += {
            "no-sca": " w/o SCA",
            "no-skeleton-attention": " w/o skeleton attention",
            "no-joint-attention": " w/o joint attention",
        }[cfg.ablation]
    return base


def evaluate(
    predictor: protocol.Predictor,
    dataset,
    subject: int = 5,
    windows: str = "srnn8",
    horizons_ms: Iterable[int] = protocol.HORIZONS_MS,
    actions: Iterable[str] | None = None,
    metrics: Iterable[str] = ("euler", "mpjpe_mm"),
    name: str = "",
    protocol_windows: protocol.ProtocolWindows | None = None,
) -> dict[str, protocol.ProtocolResult]:
    """Score ``predictor`` with the protocol on ``subject``: the Euler-angle error (rad,
    the paper's "mean angle error") and MPJPE (mm), keyed ``"euler"`` and ``"mpjpe_mm"``.
    The table row is ``name``, else the predictor's own ``name``.

    ``dataset`` may be a dataset, a data folder or ``"synthetic"``; ``horizons_ms`` what
    :func:`horizons` reads (``"short"``, ``80``, ``(80, 400)``)."""
    check_predictor(predictor)
    hz = horizons(horizons_ms, "horizons_ms")
    if isinstance(actions, str):
        actions = [actions]
    w = protocol_windows or protocol.load_windows(as_dataset(dataset), subject, actions, windows)
    name = name or getattr(predictor, "name", "")
    return protocol.score(predictor, w, hz, metrics, name=name)


def check_predictor(predictor) -> None:
    """A protocol predictor maps raw frames to raw frames: a bare torch model works on
    normalised ones, so it is refused, naming what wraps it."""
    if isinstance(predictor, torch.nn.Module):
        raise ConfigError(
            f"evaluate: {type(predictor).__name__} is a torch model, which works on "
            "normalised frames; give a predictor of raw frames: ModelPredictor(model, stats) "
            "with the run's statistics, or load_run(run_folder).predictor()"
        )
    if not callable(predictor):
        raise ConfigError(
            "evaluate: predictor must be a callable (observed [W, T, 99], horizon) -> [W, "
            f"horizon, 99], e.g. zero_velocity_predictor() or load_run(...).predictor(); got "
            f"{type(predictor).__name__}"
        )


# the top-level keys of a protocol result in ``expected/`` (and nothing else)
RESULT_KEYS = ("subject", "windows", "horizons_ms", "actions", "average", "starts", "unscored")


def results_json(results: dict[str, protocol.ProtocolResult]) -> dict:
    """The kit's JSON: the Euler result at the top level (the shape of ``expected/``),
    the MPJPE result under ``"mpjpe_mm"``."""
    euler = results["euler"].to_json() if "euler" in results else {}
    out = {k: euler[k] for k in RESULT_KEYS if k in euler}
    for metric, r in results.items():
        if metric != "euler":
            out[metric] = {k: v for k, v in r.to_json().items() if k in ("actions", "average")}
    return out


def paper_tables() -> dict:
    """The paper's published tables (and Martinez et al.'s zero-velocity), as printed."""
    text = resources.files("scrnn_lite").joinpath("paper_tables.json").read_text()
    return json.loads(text)


_PAPER_ROWS = {
    "SC-RNN": "SC-RNN", "SC-RNN w/o SCA": "SC-RNN w/o SCA",
    "SC-RNN w/o skeleton attention": "SC-RNN w/o skeleton attention",
    "SC-RNN w/o joint attention": "SC-RNN w/o joint attention",
    "Res-GRU": "Res-GRU [1]", "MHU": "MHU [20]", "ERD": "ERD [18]", "LSTM-3LR": "LSTM-3LR [18]",
}  # fmt: skip


def paper_comparison(result: protocol.ProtocolResult, digits: int = 2) -> str:
    """Markdown: measured rows beside the paper's published rows (Table 3 average and
    Table 4 per action), matched by name. The paper reports subject 5; say which subject
    was measured."""
    tables = paper_tables()
    hz = result.horizons_ms
    head = "| action | row | " + " | ".join(f"{ms}ms" for ms in hz) + " |"
    n_actions = len(result.actions)
    lines = [
        f"Measured on subject {result.subject} ({result.windows}, {n_actions} actions); "
        "paper: subject 5, 8 windows, 15 actions (Table 4 lists 14).",
        "",
        head,
        "|---|---|" + "---:|" * len(hz),
    ]

    def cells(vals):
        return " | ".join(
            "-" if vals.get(str(ms)) is None else f"{vals[str(ms)]:.{digits}f}" for ms in hz
        )

    measured_name = result.name or "measured"
    paper_row = _PAPER_ROWS.get(measured_name)
    t4_name = paper_row.split(" [")[0] if paper_row else None
    for action, vals in result.actions.items():
        lines.append(
            f"| {action} | {measured_name} (measured) | "
            + cells({str(k): v for k, v in vals.items()})
            + " |"
        )
        paper_vals = tables["table4"].get(t4_name or "", {}).get(action)
        if paper_vals:
            lines.append(f"| {action} | {t4_name} (paper) | " + cells(paper_vals) + " |")
        zv = tables["zero_velocity_martinez2017"].get(action)
        if measured_name == "zero-velocity" and zv:
            lines.append(f"| {action} | zero-velocity (Martinez 2017, S5) | " + cells(zv) + " |")
    avg = {str(k): v for k, v in result.average.items()}
    lines.append(f"| **average ({n_actions})** | {measured_name} (measured) | " + cells(avg) + " |")
    for row, vals in tables["table3"].items():
        lines.append(f"| **average** | {row} (paper, Table 3) | " + cells(vals) + " |")
    return "\n".join(lines)
