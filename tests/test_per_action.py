"""One model per action (``training_actions = "per_action"``, reading notes item 11): each
action's model is exactly the ordinary run on that action alone, the protocol scores each
action with its own model, and a per-action run resumes and refuses as a run does."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import open_dataset
from scrnn_lite.cli import main
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.evaluate import evaluate, load_run
from scrnn_lite.per_action import (
    PER_ACTION,
    action_runs,
    load_per_action,
    read_per_action,
    train_per_action,
)
from scrnn_lite.train import Trainer, train

ACTIONS = ("walking", "eating")


def _run(**changes) -> RunConfig:
    train_cfg = {"data": "synthetic", "n_future": 4, "batch_size": 4, "iterations": 4,
                 "validate_every": 2, "checkpoint_every": 2, "log_every": 1,
                 "validation_subject": 11, "actions": ACTIONS,
                 "training_actions": "per_action", **changes}  # fmt: skip
    return RunConfig(model_config("resgru", hidden_size=8, n_observed=10), TrainConfig(**train_cfg))


@pytest.fixture(scope="module")
def dataset():
    return open_dataset("synthetic")


@pytest.fixture(scope="module")
def per_action_run(tmp_path_factory, dataset):
    out = tmp_path_factory.mktemp("per-action") / "run"
    result = train_per_action(_run(), out, progress=False, dataset=dataset)
    return out, result


def _weights(run_dir):
    return load_run(run_dir / "last.pt").model.state_dict()


def test_each_action_run_is_the_config_on_that_action_alone():
    run = _run()
    runs = action_runs(run, list(ACTIONS))
    assert list(runs) == list(ACTIONS)
    for action, sub in runs.items():
        assert sub.train.actions == (action,) and sub.train.training_actions == "all"
        assert sub.model == run.model
        assert sub.train.replace(actions=ACTIONS, training_actions="per_action") == run.train


def test_each_model_is_the_ordinary_run_on_its_action(per_action_run, dataset, tmp_path):
    out, result = per_action_run
    config, actions = read_per_action(out)
    assert actions == list(ACTIONS) and config == _run()
    bests = []
    for action in ACTIONS:
        alone = train(RunConfig(config.model, config.train.replace(actions=(action,),
                                                                   training_actions="all")),
                      tmp_path / action, progress=False, dataset=dataset)  # fmt: skip
        got, want = _weights(out / action), _weights(tmp_path / action)
        assert all(torch.equal(got[k], want[k]) for k in want)
        bests.append(alone.best_val_error)
    assert result.best_val_error == pytest.approx(float(np.mean(bests)), abs=1e-12)


def test_the_protocol_scores_each_action_with_its_own_model(per_action_run, dataset):
    out, _ = per_action_run
    predictor = load_per_action(out)
    assert predictor.takes_action and predictor.actions == list(ACTIONS)
    together = evaluate(predictor, dataset, 11, actions=list(ACTIONS), metrics=("euler",))
    for action in ACTIONS:
        alone = evaluate(load_run(out / action).predictor(), dataset, 11, actions=[action],
                         metrics=("euler",))  # fmt: skip
        assert together["euler"].actions[action] == alone["euler"].actions[action]
    other = protocol.load_windows(dataset, 11, ["discussion"]).actions["discussion"]
    with pytest.raises(ConfigError, match="'discussion': this per-action run has no model"):
        predictor(other.observed, 4, action="discussion")
    with pytest.raises(ConfigError, match="give action="):
        predictor(other.observed, 4)


def test_a_per_action_run_resumes_the_actions_not_finished(per_action_run, dataset, tmp_path):
    """The second action's folder lost (as if the run was killed before it began), and the
    first's last steps lost: resuming gives the uninterrupted run's weights."""
    straight, _ = per_action_run
    out = tmp_path / "run"
    train_per_action(_run(iterations=2), out, progress=False, dataset=dataset)
    shutil.rmtree(out / "eating")
    record = json.loads((out / PER_ACTION).read_text())
    assert record["actions"] == list(ACTIONS)
    train_per_action(_run(), out, resume=True, progress=False, dataset=dataset)
    for action in ACTIONS:
        got, want = _weights(out / action), _weights(straight / action)
        assert all(torch.equal(got[k], want[k]) for k in want), action


def test_a_folder_holding_a_per_action_run_is_refused_without_resume(per_action_run, dataset):
    out, _ = per_action_run
    with pytest.raises(ConfigError, match="holds a per-action run already.*--resume"):
        train_per_action(_run(), out, progress=False, dataset=dataset)


def test_a_single_trainer_refuses_a_per_action_config(tmp_path, dataset):
    with pytest.raises(ConfigError, match="per_action.train_per_action"):
        Trainer(_run(), tmp_path / "t", progress=False, dataset=dataset)


def test_resume_of_a_folder_that_is_not_a_per_action_run(tmp_path, dataset):
    with pytest.raises(ConfigError, match="not a per-action run"):
        train_per_action(_run(), tmp_path, resume=True, progress=False, dataset=dataset)


def test_the_command_line_trains_and_evaluates_one_model_per_action(tmp_path, capsys):
    out = tmp_path / "pa"
    assert main(["train", "--model", "resgru", "--hidden-size", "8", "--iterations", "2",
                 "--validate-every", "2", "--set", "training_actions=per_action",
                 "--actions", "walking,eating", "--out", str(out), "--quiet"]) == 0  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["eating", PER_ACTION, "walking"]
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out), "--data", "synthetic", "--subject", "11"]) == 0
    table = capsys.readouterr().out
    rows = [line.split(" | ")[0].lstrip("| ") for line in table.splitlines()
            if "(one per action)" in line]  # fmt: skip
    assert rows[:2] == ["walking", "eating"]  # only the actions it has models for


def test_an_action_the_validation_subject_cannot_score_is_refused_before_training(tmp_path):
    """Synthetic S11 without its second walking sub-sequence: walking cannot be scored."""
    from data_tools.dataset import MemoryDataset

    full = open_dataset("synthetic")
    recordings = {k: v for k, v in full.recordings.items() if k != (11, "walking", 2)}
    data = MemoryDataset(recordings)
    with pytest.raises(ConfigError, match=r"cannot score \['walking'\].*--actions"):
        train_per_action(_run(), tmp_path / "run", progress=False, dataset=data)
    assert not (tmp_path / "run").exists()  # nothing trained, nothing written
