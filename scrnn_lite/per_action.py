"""One model per action (``training_actions = "per_action"``, reading notes item 11).

The paper does not say whether it trains one model for all the actions (the kit's default,
``"all"``) or one per action, as the SRNN code did for its four actions. Under
``"per_action"`` a run is a folder of runs: ``DIR/<action>/`` is an ordinary run of the
same config trained on that action's recordings alone (``actions = (action,)``), for the
config's ``iterations`` each, its checkpoint selected on that action's validation windows;
``DIR/per_action.json`` names the actions and the config. The protocol scores each
action's windows with that action's model (:class:`PerActionPredictor`).

>>> from scrnn_lite.config import TrainConfig, model_config
>>> run = RunConfig(model_config("resgru", hidden_size=8),
...                 TrainConfig(training_actions="per_action", actions=("walking", "eating")))
>>> [r.train.actions for r in action_runs(run, ["walking", "eating"]).values()]
[('walking',), ('eating',)]
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from data_tools import protocol
from data_tools.dataset import as_dataset, open_dataset

from .checkpoint import LAST
from .config import RunConfig, as_run_config
from .errors import ConfigError
from .evaluate import ModelPredictor, load_run
from .outputs import check_output_folder, write_text
from .train import TrainResult, train

PER_ACTION = "per_action.json"  # in the folder of a per-action run


def is_per_action(path: str | os.PathLike) -> bool:
    """Whether ``path`` is the folder of a per-action run."""
    return (Path(path) / PER_ACTION).is_file()


def action_runs(run: RunConfig, actions: list[str]) -> dict[str, RunConfig]:
    """The run of each action: the same config on that action alone."""
    return {a: RunConfig(run.model, run.train.replace(actions=(a,), training_actions="all"))
            for a in actions}  # fmt: skip


def training_actions_of(run: RunConfig, dataset) -> list[str]:
    """The actions a per-action run trains a model for: the config's, or every action
    of the training subjects."""
    if run.train.actions is not None:
        return list(run.train.actions)
    found: list[str] = []
    for s in run.train.training_subjects:
        found += [a for a in dataset.actions(s) if a not in found]
    if not found:
        raise ConfigError(f"{dataset.root}: the training subjects have no actions")
    return found


def check_validation(run: RunConfig, dataset, actions: list[str]) -> None:
    """Each action's model is selected on that action's validation windows: an action the
    validation subject cannot score is refused before any model trains."""
    subject = run.train.validation_subject
    if subject is None:
        return
    windows = protocol.load_windows(dataset, subject, actions, run.train.validation_windows)
    missing = {a: windows.unscored.get(a, "not found") for a in actions if a not in windows.actions}
    if missing:
        why = "; ".join(f"{a}: {w}" for a, w in missing.items())
        raise ConfigError(
            f"one model per action is selected on its action's windows, and validation "
            f"subject {subject} cannot score {sorted(missing)} ({why}); leave them out "
            "(--actions) or train without validation (--validation-subject -1)"
        )


def read_per_action(run_dir: str | os.PathLike) -> tuple[RunConfig, list[str]]:
    """The config and the actions of the per-action run in ``run_dir``."""
    path = Path(run_dir) / PER_ACTION
    try:
        d = json.loads(path.read_text())
        return as_run_config(d["config"], str(path)), list(d["actions"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path}: not the record of a per-action run ({e})") from None


def train_per_action(
    run: RunConfig,
    run_dir: str | os.PathLike,
    resume: bool = False,
    progress: bool = True,
    dataset=None,
    overwrite: bool = False,
) -> TrainResult:
    """Train one model per action into ``run_dir/<action>/`` (or continue them with
    ``resume``: a finished action is kept, an unfinished one continues from its last
    checkpoint, one not begun starts). Returns the folder's result: its best validation
    error is the mean over the actions of each model's best on its own action."""
    run = as_run_config(run)
    if run.train.training_actions != "per_action":
        raise ConfigError("train_per_action: the config's training_actions is not 'per_action'")
    run_dir = check_output_folder(run_dir, "run folder")
    record = run_dir / PER_ACTION
    if record.is_file() and not (resume or overwrite):
        raise ConfigError(
            f"{run_dir} holds a per-action run already; continue it with --resume {run_dir}, "
            "start afresh with --overwrite, or choose another --out"
        )
    if resume and not record.is_file():
        raise ConfigError(f"--resume {run_dir}: no {PER_ACTION} (not a per-action run)")
    seed = run.train.synthetic_seed
    data = as_dataset(dataset if dataset is not None else open_dataset(run.train.data, seed), seed)
    actions = read_per_action(run_dir)[1] if resume else training_actions_of(run, data)
    check_validation(run, data, actions)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text(record, json.dumps({"config": run.to_dict(), "actions": actions}, indent=1))
    results = []
    for i, (action, sub) in enumerate(action_runs(run, actions).items(), 1):
        if progress:
            print(f"[{i}/{len(actions)}] {action}")
        folder = run_dir / action
        started = (folder / LAST).is_file()
        results.append(train(sub, folder, resume=resume and started, progress=progress,
                             dataset=data, overwrite=overwrite))  # fmt: skip
    best = [r.best_val_error for r in results]
    last = [r.last_val_error for r in results]
    return TrainResult(
        run_dir, results[-1].step,
        None if None in best else float(np.mean(best)),
        None if None in last else float(np.mean(last)),
        rank=results[-1].rank,
    )  # fmt: skip


class PerActionPredictor:
    """The models of a per-action run as one protocol predictor: each action's windows go
    to that action's model (``takes_action``: the protocol says which)."""

    takes_action = True

    def __init__(self, predictors: dict[str, ModelPredictor], name: str = ""):
        self.predictors = predictors
        self.name = name or next(iter(predictors.values())).name

    @property
    def actions(self) -> list[str]:
        """The actions it has a model for (what ``scrnn evaluate`` scores by default)."""
        return list(self.predictors)

    def __call__(self, observed: np.ndarray, horizon: int, action=None) -> np.ndarray:
        if not isinstance(action, str):
            raise ConfigError(
                "a per-action run predicts the windows of one action at a time: give action=, "
                f"one of {sorted(self.predictors)}"
            )
        if action not in self.predictors:
            raise ConfigError(
                f"action {action!r}: this per-action run has no model for it; its actions "
                f"are {sorted(self.predictors)}"
            )
        return self.predictors[action](observed, horizon)


def load_per_action(run_dir: str | os.PathLike, device="cpu") -> PerActionPredictor:
    """The predictor of the per-action run in ``run_dir`` (each action's best checkpoint,
    else its last)."""
    _, actions = read_per_action(run_dir)
    runs = {a: load_run(Path(run_dir) / a, device=device) for a in actions}
    first = next(iter(runs.values()))
    return PerActionPredictor({a: r.predictor(device) for a, r in runs.items()},
                              name=f"{first.name} (one per action)")  # fmt: skip
