"""Tests of scrnn_lite.train: exact resume, the NaN guard, the run folder, seeds,
data-parallel training on two CPU processes, and a short run on the real data."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import open_dataset
from data_tools.errors import DataError
from data_tools.h36m import ACTIONS
from scrnn_lite import __version__, run_folder
from scrnn_lite import train as train_module
from scrnn_lite.checkpoint import BEST, LAST, load_checkpoint
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError, TrainingStopped
from scrnn_lite.evaluate import evaluate
from scrnn_lite.registry import build_model
from scrnn_lite.train import (
    Trainer,
    learning_rate,
    make_objective,
    make_optimizer,
    train,
    train_step,
)

# --- tiny runs -----------------------------------------------------------------------


def tiny_run(model: str = "scrnn", model_changes: dict | None = None, **train_changes):
    """A run of seconds: 16 hidden units, 10 observed and 4 future frames, 6 steps,
    validation and a checkpoint every 3 steps, every step logged."""
    train_cfg = {
        "data": "synthetic", "n_future": 4, "batch_size": 4,
        "iterations": 6, "validate_every": 3, "checkpoint_every": 3, "log_every": 1,
        "validation_subject": 11, "device": "cpu", **train_changes,
    }  # fmt: skip
    return RunConfig(
        model_config(model, **{"hidden_size": 16, "n_observed": 10, **(model_changes or {})}),
        TrainConfig(**train_cfg),
    )


ADAM = {"optimizer": "adam", "learning_rate": 1e-3}
CASES = {"scrnn-sgd": ("scrnn", {}), "resgru-adam": ("resgru", ADAM)}


@pytest.fixture(scope="module")
def dataset():
    return open_dataset("synthetic")


def params(state: dict) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if torch.is_floating_point(v)}


def assert_same_params(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def log_rows(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]


def without_time(rows: list[dict]) -> list[dict]:
    """Log rows without the wall-clock field (the only one that may differ)."""
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


@pytest.fixture(scope="module")
def straight(tmp_path_factory, dataset):
    """Each case trained 6 steps without interruption: ``{case: run folder}``."""
    out = {}
    for case, (model, changes) in CASES.items():
        run_dir = tmp_path_factory.mktemp(f"straight-{case}")
        train(tiny_run(model, **changes), run_dir, progress=False, dataset=dataset)
        out[case] = run_dir
    return out


@pytest.fixture(scope="module")
def three_steps(tmp_path_factory, dataset):
    """Each case trained 3 steps (``iterations=3``): ``{case: run folder}``."""
    out = {}
    for case, (model, changes) in CASES.items():
        run_dir = tmp_path_factory.mktemp(f"three-{case}")
        train(tiny_run(model, **{**changes, "iterations": 3}), run_dir, progress=False,
              dataset=dataset)  # fmt: skip
        out[case] = run_dir
    return out


# --- resume --------------------------------------------------------------------------


@pytest.mark.parametrize("case", list(CASES))
def test_resume_equals_an_uninterrupted_run(case, straight, three_steps, dataset, tmp_path):
    model, changes = CASES[case]
    run_dir = tmp_path / "resumed"
    shutil.copytree(three_steps[case], run_dir)
    assert load_checkpoint(run_dir / LAST)["step"] == 3

    result = train(tiny_run(model, **changes), run_dir, resume=True, progress=False,
                   dataset=dataset)  # fmt: skip

    assert result.step == 6
    want = load_checkpoint(straight[case] / LAST)
    got = load_checkpoint(run_dir / LAST)
    assert_same_params(params(got["model"]), params(want["model"]))
    assert got["optimizer"]["state"].keys() == want["optimizer"]["state"].keys()
    for k, state in want["optimizer"]["state"].items():  # momentum / Adam moments too
        for name, value in state.items():
            assert torch.equal(got["optimizer"]["state"][k][name], value), (k, name)
    rows, want_rows = without_time(log_rows(run_dir)), without_time(log_rows(straight[case]))
    losses = {r["step"]: r["loss"] for r in rows if "loss" in r}
    want_losses = {r["step"]: r["loss"] for r in want_rows if "loss" in r}
    assert [losses[s] for s in (4, 5, 6)] == [want_losses[s] for s in (4, 5, 6)]
    assert rows == want_rows  # the whole log: every loss term, lr, gradient norm, validation
    assert result.last_val_error == want["val_error"]


def test_the_three_step_run_is_the_first_half_of_the_straight_run(straight, three_steps):
    # the runs differ in the loss of steps 4-6 only because they trained further: the
    # first three steps are the same numbers (no state leaks from the iteration count)
    for case in CASES:
        short = without_time(log_rows(three_steps[case]))
        full = without_time(log_rows(straight[case]))
        assert short == [r for r in full if r["step"] <= 3]


def test_resume_after_a_kill_between_checkpoints_drops_the_later_log_rows(
    straight, dataset, tmp_path, monkeypatch
):
    # killed after step 5 (last checkpoint at step 3, log rows up to step 5)
    run = tiny_run("resgru", **ADAM)
    real_step = Trainer.train_step

    def step_then_die(self):
        if self.step == 5:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(Trainer, "train_step", step_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(run, tmp_path, progress=False, dataset=dataset)
    monkeypatch.undo()
    assert max(r["step"] for r in log_rows(tmp_path)) == 5
    assert load_checkpoint(tmp_path / LAST)["step"] == 3

    train(run, tmp_path, resume=True, progress=False, dataset=dataset)

    want = straight["resgru-adam"]
    assert without_time(log_rows(tmp_path)) == without_time(log_rows(want))
    assert_same_params(
        params(load_checkpoint(tmp_path / LAST)["model"]),
        params(load_checkpoint(want / LAST)["model"]),
    )


def test_resume_with_another_model_config_names_the_differing_key(three_steps, dataset,
                                                                  tmp_path):  # fmt: skip
    run_dir = tmp_path / "run"
    shutil.copytree(three_steps["scrnn-sgd"], run_dir)
    other = tiny_run(model_changes={"hidden_size": 32})
    with pytest.raises(ConfigError) as err:
        train(other, run_dir, resume=True, progress=False, dataset=dataset)
    assert "model.hidden_size: 16 -> 32" in str(err.value)
    assert str(run_dir / LAST) in str(err.value)
    # two differing keys, both named; more iterations alone is allowed (not listed)
    both = RunConfig(other.model, other.train.replace(batch_size=8, iterations=9))
    with pytest.raises(ConfigError) as err:
        train(both, run_dir, resume=True, progress=False, dataset=dataset)
    assert "model.hidden_size: 16 -> 32" in str(err.value)
    assert "train.batch_size: 4 -> 8" in str(err.value)
    assert "iterations" not in str(err.value)


def test_resume_without_a_checkpoint_is_a_config_error(tmp_path, dataset):
    with pytest.raises(ConfigError, match="no last.pt to resume from"):
        train(tiny_run(), tmp_path, resume=True, progress=False, dataset=dataset)


def test_a_config_of_an_earlier_version_reads_without_its_retired_keys():
    """Earlier configs held ``train.n_observed`` (now the model's alone) and
    ``model.fast_path`` (the fast model is chosen where the model is built)."""
    run = tiny_run()
    old = run.to_dict()
    old["train"]["n_observed"] = run.model.n_observed
    old["model"]["fast_path"] = False
    assert RunConfig.from_dict(old) == run


# --- NaN guard -----------------------------------------------------------------------


def nan_objective_at(call: int, monkeypatch) -> None:
    """Make the training objective's ``call``-th evaluation (training step ``call``) NaN."""
    real = train_module.make_objective

    def make(*args, **kwargs):
        objective, calls = real(*args, **kwargs), []

        def nan_once(pred, future):
            calls.append(None)
            loss, terms = objective(pred, future)
            return (loss * math.nan, terms) if len(calls) == call else (loss, terms)

        return nan_once

    monkeypatch.setattr(train_module, "make_objective", make)


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(
    three_steps, dataset, tmp_path, monkeypatch
):
    nan_objective_at(5, monkeypatch)
    with pytest.raises(TrainingStopped) as err:
        train(tiny_run(), tmp_path, progress=False, dataset=dataset)
    msg = str(err.value)
    assert "nan at step 5" in msg
    # both checkpoints named with their step and their own (finite) validation
    val3 = next(r["val_error"] for r in log_rows(tmp_path) if "val_error" in r)
    assert (
        f"The last good checkpoint is {tmp_path / LAST} (step 3, validation {val3:.3f} rad); "
        f"the best is {tmp_path / BEST} (step 3, validation {val3:.3f} rad)"
    ) in msg
    assert math.isfinite(val3)
    assert "\n" not in msg

    ckpt = load_checkpoint(tmp_path / LAST)
    assert ckpt["step"] == 3
    assert all(torch.isfinite(v).all() for v in params(ckpt["model"]).values())
    # it is the model of step 3 exactly (the same as a run that stopped there)
    want = load_checkpoint(three_steps["scrnn-sgd"] / LAST)
    assert_same_params(params(ckpt["model"]), params(want["model"]))
    assert max(r["step"] for r in log_rows(tmp_path)) == 4  # the NaN step is not logged


def test_exploding_weights_stop_at_the_first_non_finite_loss(dataset, tmp_path):
    run = tiny_run("resgru", learning_rate=1e30, grad_clip=None, checkpoint_every=1)
    with pytest.raises(TrainingStopped) as err:
        train(run, tmp_path, progress=False, dataset=dataset)
    step = load_checkpoint(tmp_path / LAST)["step"]
    assert f"at step {step + 1};" in str(err.value)
    # step 1 was checkpointed but not validated (validation every 3 steps): said so
    assert f"{tmp_path / LAST} (step {step}, not validated)" in str(err.value)
    ckpt = load_checkpoint(tmp_path / LAST)
    assert all(torch.isfinite(v).all() for v in params(ckpt["model"]).values())


def test_a_nan_before_any_checkpoint_says_none_was_written(dataset, tmp_path, monkeypatch):
    nan_objective_at(1, monkeypatch)
    with pytest.raises(TrainingStopped) as err:
        train(tiny_run("resgru"), tmp_path, progress=False, dataset=dataset)
    assert "at step 1" in str(err.value)
    assert "no checkpoint was written yet" in str(err.value)
    assert not (tmp_path / LAST).exists()


def test_a_non_finite_validation_stops_naming_the_checkpoints_with_finite_ones(
    dataset, tmp_path, monkeypatch
):
    import scrnn_lite.train as train_module

    real_evaluate, calls = train_module.evaluate, []

    def nan_at_the_second_validation(*args, **kwargs):
        results = real_evaluate(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:  # step 6
            for errors in results["euler"].actions.values():
                errors.update({ms: math.nan for ms in errors})
        return results

    monkeypatch.setattr(train_module, "evaluate", nan_at_the_second_validation)
    with pytest.raises(TrainingStopped) as err:
        train(tiny_run("resgru"), tmp_path, progress=False, dataset=dataset)
    val3 = next(r["val_error"] for r in log_rows(tmp_path) if r["step"] == 3 and "val" in r)
    assert str(err.value) == (
        f"the validation error became nan at step 6; stopped. The last good checkpoint is "
        f"{tmp_path / LAST} (step 3, validation {val3:.3f} rad); the best is {tmp_path / BEST} "
        f"(step 3, validation {val3:.3f} rad); lower learning_rate or set grad_clip"
    )
    # the checkpoints are those named, their validations finite; metrics.json says step 3
    assert load_checkpoint(tmp_path / LAST)["step"] == load_checkpoint(tmp_path / BEST)["step"] == 3
    assert math.isfinite(load_checkpoint(tmp_path / BEST)["val_error"])
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["step"] == 3 and metrics["val_error"] == val3


def test_non_finite_weights_are_never_checkpointed(dataset, tmp_path, monkeypatch):
    real_step = Trainer.train_step

    def inf_weights_after_step_2(self):
        out = real_step(self)
        if self.step == 2:
            with torch.no_grad():
                next(self.model.parameters()).fill_(math.inf)
        return out

    monkeypatch.setattr(Trainer, "train_step", inf_weights_after_step_2)
    run = tiny_run("resgru", validation_subject=None, checkpoint_every=1)
    with pytest.raises(TrainingStopped) as err:
        train(run, tmp_path, progress=False, dataset=dataset)
    assert str(err.value).startswith(
        f"the weights became non-finite at step 2; stopped. The last good checkpoint is "
        f"{tmp_path / LAST} (step 1); "
    )
    ckpt = load_checkpoint(tmp_path / LAST)
    assert ckpt["step"] == 1
    assert all(torch.isfinite(v).all() for v in params(ckpt["model"]).values())


# --- damaged run files ---------------------------------------------------------------


def test_a_log_line_cut_short_by_a_kill_is_dropped_with_a_warning(straight, three_steps,
                                                                  dataset, tmp_path):  # fmt: skip
    from scrnn_lite.errors import RunFileWarning

    run_dir = tmp_path / "run"
    shutil.copytree(three_steps["resgru-adam"], run_dir)
    log = run_dir / "log.jsonl"
    n_lines = len(log.read_text().splitlines())
    with open(log, "a") as f:  # a kill in the middle of writing step 4's row
        f.write('{"step": 4, "loss": 0.71, "mse"')
    with pytest.warns(RunFileWarning) as caught:
        train(tiny_run("resgru", **ADAM), run_dir, resume=True, progress=False, dataset=dataset)
    assert [str(w.message) for w in caught] == [
        f"{log}, line {n_lines + 1}: the last line was cut short (the run was stopped while "
        "writing it); it is dropped"
    ]
    # nothing else lost: the resumed run's log and weights are the uninterrupted run's
    want = straight["resgru-adam"]
    assert without_time(log_rows(run_dir)) == without_time(log_rows(want))
    assert_same_params(params(load_checkpoint(run_dir / LAST)["model"]),
                       params(load_checkpoint(want / LAST)["model"]))  # fmt: skip


@pytest.mark.parametrize(
    "line, why",
    [
        ('{"step": 2, "loss": 0.5', "Expecting ',' delimiter"),
        ('{"loss": 0.5}', "a log row is a JSON object with an integer 'step'"),
        ("[2, 0.5]", "a log row is a JSON object with an integer 'step'"),
    ],
)
def test_other_damage_to_the_log_is_an_error_naming_the_line(three_steps, dataset, tmp_path,
                                                             line, why):  # fmt: skip
    run_dir = tmp_path / "run"
    shutil.copytree(three_steps["resgru-adam"], run_dir)
    log = run_dir / "log.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    lines[1] = line + "\n"  # a complete line (it ends in a newline), but not a row
    log.write_text("".join(lines))
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    with pytest.raises(ConfigError) as err:
        train(tiny_run("resgru", **ADAM), run_dir, resume=True, progress=False, dataset=dataset)
    assert str(err.value).startswith(f"{log}, line 2: damaged (")
    assert why in str(err.value)
    assert str(err.value).endswith("); repair or delete that line, then resume")
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before  # nothing touched


def test_an_optimizer_part_that_does_not_fit_is_a_config_error(three_steps, dataset, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(three_steps["resgru-adam"], run_dir)
    ckpt = torch.load(run_dir / LAST, weights_only=True)
    ckpt["optimizer"]["param_groups"] = []
    torch.save(ckpt, run_dir / LAST)
    with pytest.raises(ConfigError) as err:
        train(tiny_run("resgru", **ADAM), run_dir, resume=True, progress=False, dataset=dataset)
    assert str(err.value).startswith(
        f"{run_dir / LAST}: its optimizer part does not fit the optimizer of its config ("
    )


# --- what only the first validation would show, checked before the first step --------


def test_a_missing_validation_subject_is_an_error_before_any_step(dataset, tmp_path):
    with pytest.raises(DataError) as err:
        train(tiny_run(validation_subject=3), tmp_path / "run", progress=False, dataset=dataset)
    assert str(err.value) == (
        "validation_subject 3: synthetic(seed=0): no folder S3 (subjects present: "
        "[1, 5, 6, 7, 8, 9, 11])"
    )
    assert not (tmp_path / "run").exists()  # refused before the run folder was made


def test_a_bad_validation_file_is_an_error_before_any_step(tmp_path):
    from data_tools.synthetic import write_dataset

    root = write_dataset(tmp_path / "data", subjects=(1, 11), actions=("walking",))
    bad = root / "S11" / "walking_2.txt"
    lines = bad.read_text().splitlines(keepends=True)
    lines[6] = "0.1,0.2\n"
    bad.write_text("".join(lines))
    run = tiny_run(data=str(root), training_subjects=(1,), actions=("walking",))
    with pytest.raises(DataError) as err:
        train(run, tmp_path / "run", progress=False)
    assert str(err.value).startswith(f"validation_subject 11: {bad}, line 7: line has 2 values")
    assert not (tmp_path / "run").exists()


def test_a_validation_subject_without_a_scorable_action_is_an_error(tmp_path):
    from data_tools.dataset import MemoryDataset
    from data_tools.synthetic import generate

    recordings = generate(0, subjects=(1,), actions=("walking",))
    recordings.update(generate(0, subjects=(11,), actions=("walking",), n_frames=300))
    with pytest.raises(DataError) as err:
        train(tiny_run(training_subjects=(1,), actions=("walking",)), tmp_path / "run",
              progress=False, dataset=MemoryDataset(recordings))  # fmt: skip
    assert str(err.value) == (
        "validation_subject 11: none of its actions can be scored (e.g. walking: sub-sequence "
        "1 has 150 frames at 25 Hz; a protocol window needs more than 166); choose another "
        "validation subject, or none"
    )


def test_a_run_folder_that_cannot_be_made_is_refused_before_any_work(dataset, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    cases = [
        (afile, "is a file, not a folder"),
        (afile / "run", f"cannot be created: {afile} is a file, not a folder"),
    ]
    for run_dir, why in cases:
        with pytest.raises(ConfigError) as err:
            train(tiny_run(), run_dir, progress=False, dataset=dataset)
        assert str(err.value) == f"run folder {run_dir}: {why}"
    assert afile.read_text() == "mine"


# --- the run folder ------------------------------------------------------------------


def test_run_folder_files(straight):
    run_dir = straight["scrnn-sgd"]
    run = tiny_run()
    assert {p.name for p in run_dir.iterdir()} >= {
        "config.json", "meta.json", "log.jsonl", "metrics.json", LAST, BEST, "loss.png",
    }  # fmt: skip
    assert RunConfig.from_dict(json.loads((run_dir / "config.json").read_text())) == run

    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["seed"] == 0
    assert meta["library_version"] == __version__
    assert meta["torch_version"] == torch.__version__
    assert meta["device"] == "cpu"
    assert meta["threads"] == torch.get_num_threads()
    assert meta["world_size"] == 1

    rows = log_rows(run_dir)
    assert [r["step"] for r in rows if "loss" in r] == [1, 2, 3, 4, 5, 6]
    assert all(math.isfinite(r["loss"]) for r in rows if "loss" in r)
    assert [r["lr"] for r in rows if "loss" in r] == [run.train.learning_rate] * 6
    val = [r for r in rows if "val_error" in r]
    assert [r["step"] for r in val] == [3, 6]
    for r in val:  # the mean of the model's horizons (T' = 4: 80 and 160 ms)
        assert list(r["val"]) == ["80", "160"]
        assert r["val_error"] == pytest.approx(np.mean(list(r["val"].values())), abs=1e-12)

    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["step"] == 6
    assert metrics["val_error"] == val[-1]["val_error"]
    assert metrics["val"] == val[-1]["val"]
    assert metrics["best_val_error"] == min(r["val_error"] for r in val)
    assert (run_dir / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_best_checkpoint_is_the_lowest_validation_error(dataset, tmp_path):
    # validation every step with a large SGD step: the error falls, then rises again
    run = tiny_run("resgru", learning_rate=0.5, validate_every=1)
    snapshots = {}

    def keep(step, err):
        snapshots[step] = {k: v.clone() for k, v in trainer.model.state_dict().items()}

    trainer = Trainer(run, tmp_path, progress=False, dataset=dataset, on_validation=keep)
    trainer.run()
    val = {r["step"]: r["val_error"] for r in log_rows(tmp_path) if "val_error" in r}
    assert sorted(val) == [1, 2, 3, 4, 5, 6]
    best_step = min(val, key=val.get)
    assert best_step != 6, "the example should have its best validation before the end"

    best = load_checkpoint(tmp_path / BEST)
    assert best["step"] == best_step
    assert best["val_error"] == val[best_step] == best["best_val_error"]
    assert_same_params(params(best["model"]), params(snapshots[best_step]))
    last = load_checkpoint(tmp_path / LAST)
    assert last["step"] == 6 and last["best_val_error"] == val[best_step]
    assert json.loads((tmp_path / "metrics.json").read_text())["best_val_error"] == val[best_step]


def test_a_model_without_parameters_is_validated_once(dataset, tmp_path):
    result = train(tiny_run("zero-velocity"), tmp_path, progress=False, dataset=dataset)
    assert result.step == 0
    want = evaluate(protocol.zero_velocity, dataset, 11, horizons_ms=(80, 160),
                    metrics=("euler",))["euler"].average  # fmt: skip
    [row] = log_rows(tmp_path)
    assert row["step"] == 0
    assert row["val"] == pytest.approx({"80": want[80], "160": want[160]}, abs=1e-6)
    assert load_checkpoint(tmp_path / LAST)["optimizer"] is None


# --- seeds ---------------------------------------------------------------------------


def test_same_seed_same_numbers_another_seed_others(straight, dataset, tmp_path):
    want = params(load_checkpoint(straight["resgru-adam"] / LAST)["model"])
    # the global random streams are disturbed on purpose: the run must not read them
    torch.manual_seed(12345)
    np.random.seed(12345)
    train(tiny_run("resgru", **ADAM), tmp_path / "same", progress=False, dataset=dataset)
    same = params(load_checkpoint(tmp_path / "same" / LAST)["model"])
    assert_same_params(same, want)

    train(tiny_run("resgru", **ADAM, seed=1), tmp_path / "other", progress=False,
          dataset=dataset)  # fmt: skip
    other = params(load_checkpoint(tmp_path / "other" / LAST)["model"])
    assert all(not torch.equal(other[k], want[k]) for k in want)


def test_training_leaves_the_global_random_state_alone(dataset, tmp_path):
    torch.manual_seed(7)
    before = torch.random.get_rng_state()
    np.random.seed(7)
    np_before = np.random.get_state()[1].copy()
    train(tiny_run("resgru", iterations=2, validation_subject=None), tmp_path,
          progress=False, dataset=dataset)  # fmt: skip
    assert torch.equal(torch.random.get_rng_state(), before)
    assert np.array_equal(np.random.get_state()[1], np_before)


def test_training_leaves_the_plotting_backend_and_figures_alone(dataset, tmp_path):
    """A notebook that trains goes on drawing inline: the loss curve of the run folder is
    drawn without pyplot."""
    import matplotlib
    import matplotlib.pyplot as plt

    before = matplotlib.get_backend()
    try:
        plt.switch_backend("svg")
        figures = plt.get_fignums()
        train(tiny_run("resgru", iterations=2, validation_subject=None), tmp_path,
              progress=False, dataset=dataset)  # fmt: skip
        assert matplotlib.get_backend() == "svg"
        assert plt.get_fignums() == figures
        assert (tmp_path / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        plt.switch_backend(before)


def test_learning_rate_steps_down_every_lr_decay_every_steps():
    cfg = TrainConfig(learning_rate=0.5, lr_decay=0.1, lr_decay_every=10)
    assert [learning_rate(s, cfg) for s in (0, 9, 10, 19, 20)] == pytest.approx(
        [0.5, 0.5, 0.05, 0.05, 0.005], rel=1e-12
    )


# --- data-parallel -------------------------------------------------------------------

DDP_WORKER = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import torch

    from scrnn_lite import train as train_module
    from scrnn_lite.config import RunConfig

    torch.set_num_threads(1)
    out, rank = Path(sys.argv[1]), sys.argv[2]
    real_run = train_module.Trainer.run

    def run_and_save(self):
        initial = {k: v.clone() for k, v in self.model.state_dict().items()}
        torch.save(initial, out / f"initial{rank}.pt")
        result = real_run(self)
        torch.save(self.model.state_dict(), out / f"final{rank}.pt")
        return result

    train_module.Trainer.run = run_and_save
    import json

    config = RunConfig.from_dict(json.loads((out / "config.json").read_text()))
    train_module.train(config, out / f"run{rank}", progress=False)
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_data_parallel_two_cpu_processes(tmp_path):
    """Two gloo processes, each writing to its own folder: gradients are averaged (the
    ranks end with the same weights) and only rank 0 writes a run folder."""
    run = tiny_run(iterations=3)
    (tmp_path / "config.json").write_text(run.to_json())
    (tmp_path / "worker.py").write_text(DDP_WORKER)
    port = _free_port()
    procs = []
    for rank in (0, 1):
        env = {
            **os.environ, "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port),
            "RANK": str(rank), "WORLD_SIZE": "2", "LOCAL_RANK": str(rank),
            "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg",
        }  # fmt: skip
        procs.append(subprocess.Popen(
            [sys.executable, str(tmp_path / "worker.py"), str(tmp_path), str(rank)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        ))  # fmt: skip
    outputs = []
    try:
        for p in procs:
            outputs.append(p.communicate(timeout=180)[0])
    except subprocess.TimeoutExpired:
        pytest.fail("data-parallel run did not finish in 180 s (hung?)")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, out in zip(procs, outputs):
        assert p.returncode == 0, out

    final0 = torch.load(tmp_path / "final0.pt", weights_only=True)
    final1 = torch.load(tmp_path / "final1.pt", weights_only=True)
    initial = torch.load(tmp_path / "initial0.pt", weights_only=True)
    assert_same_params(final0, final1)
    trained = [name for name, _ in build_model(run.model).named_parameters()]
    # training moved the weights (a parameter whose gradient is exactly zero on these
    # batches, e.g. the joint-attention bias behind a saturated tanh, may stay put)
    changed = [k for k in trained if not torch.equal(final0[k], initial[k])]
    assert len(changed) >= 0.9 * len(trained), sorted(set(trained) - set(changed))
    assert_same_params(initial, torch.load(tmp_path / "initial1.pt", weights_only=True))

    assert not (tmp_path / "run1").exists()  # rank 1 writes nothing
    run0 = tmp_path / "run0"
    assert {"config.json", "meta.json", "log.jsonl", LAST, "loss.png"} <= {
        p.name for p in run0.iterdir()
    }
    ckpt = load_checkpoint(run0 / LAST)
    assert ckpt["world_size"] == 2 and len(ckpt["rng"]) == 2  # both ranks' streams
    assert ckpt["rng"][0] != ckpt["rng"][1]  # each rank draws its own batches
    assert_same_params(params(ckpt["model"]), params(final0))
    assert json.loads((run0 / "meta.json").read_text())["world_size"] == 2


# --- real data -----------------------------------------------------------------------


@pytest.mark.real_data
def test_short_training_on_human36m(h36m_dataset, h36m_root, tmp_path):
    run = tiny_run(
        data=str(h36m_root), training_subjects=(1, 6, 7, 8, 9), validation_subject=11,
        iterations=3, validate_every=3,
    )  # fmt: skip
    result = train(run, tmp_path, progress=False, dataset=h36m_dataset)
    assert result.step == 3
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["step"] == 3
    assert math.isfinite(metrics["val_error"]) and metrics["val_error"] > 0
    assert list(metrics["val"]) == ["80", "160"]
    meta = json.loads((tmp_path / "meta.json").read_text())
    # every recording of the training subjects is long enough to train on
    assert meta["training_recordings"] == sum(
        h36m_dataset.has(s, a, k) for s in (1, 6, 7, 8, 9) for a in ACTIONS for k in (1, 2)
    )


# --- the plain training step ---------------------------------------------------------


def test_a_loop_of_train_step_is_what_the_trainer_does(tmp_path, dataset):
    """The loop a notebook writes in one cell (sample, train_step) gives the Trainer's
    weights bit for bit: the Trainer adds checkpoints, validation and logging around it."""
    run = tiny_run(validate_every=100, checkpoint_every=100)
    trainer = Trainer(run, tmp_path / "t", progress=False, dataset=dataset)
    model = build_model(run.model, trainer.stats.used_dims)
    model.load_state_dict(trainer.model.state_dict())
    optimizer = make_optimizer(model.parameters(), run.train)
    objective = make_objective(run, model.mapping.loss_columns, trainer.stats)
    rng = np.random.default_rng([run.train.seed, 0])  # the Trainer's stream
    T = run.model.n_observed
    for step in range(run.train.iterations):
        batch = torch.as_tensor(trainer.data.sample(rng, run.train.batch_size, trainer.length))
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(step, run.train)
        terms = train_step(model, batch[:, :T], batch[:, T:], objective, optimizer,
                           run.train.grad_clip)  # fmt: skip
        assert math.isfinite(terms["total"]) and terms["grad_norm"] > 0
    trainer.run()
    got, want = model.state_dict(), trainer.model.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)


# --- nothing of the user's lost: the run folder ---------------------------------------


@pytest.mark.parametrize("present", [["best.pt"], ["config.json"], ["log.jsonl", "metrics.json"]])
def test_a_folder_holding_any_part_of_a_run_is_refused(tmp_path, dataset, present):
    for name in present:
        (tmp_path / name).write_text("the user's")
    listed = re.escape(f"holds a run already ({', '.join(sorted(present))})")
    with pytest.raises(ConfigError, match=listed):
        train(tiny_run(), tmp_path, progress=False, dataset=dataset)
    assert all((tmp_path / n).read_text() == "the user's" for n in present)


def test_a_folder_holding_files_the_kit_did_not_write_is_refused_even_with_overwrite(
    tmp_path, dataset
):
    (tmp_path / "notes.txt").write_text("mine")
    for overwrite in (False, True):
        with pytest.raises(ConfigError, match=r"files the kit did not write \(notes.txt\)"):
            train(tiny_run(), tmp_path, progress=False, dataset=dataset, overwrite=overwrite)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_a_second_training_into_a_locked_folder_is_refused(tmp_path, dataset):
    """The lock of a live process refuses the second run; a lock left by a process that is
    gone (a kill) is taken over, and that run's temporary files are removed."""
    tmp_path.mkdir(exist_ok=True)
    lock = tmp_path / run_folder.LOCK
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock.write_text(f"{sleeper.pid}\n")  # the process id alone: by hand (or an older kit)
        with pytest.raises(ConfigError) as refused:
            train(tiny_run(iterations=1), tmp_path, progress=False, dataset=dataset)
        assert f"another training (process {sleeper.pid}) is writing" in str(refused.value)
        assert str(refused.value).endswith(f"remove its lock: rm {lock}")
    finally:
        sleeper.kill()
        sleeper.wait()
    leftover = tmp_path / ".scrnn-tmp-last.pt.abc"
    leftover.write_bytes(b"half a checkpoint")
    result = train(tiny_run(iterations=1), tmp_path, progress=False, dataset=dataset)
    assert result.step == 1
    assert not lock.exists() and not leftover.exists()


REPO = Path(__file__).resolve().parents[1]

# `scrnn train` whose data take until the file GO exists to load; LOADING marks the wait
SLOW_TRAINING = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path

    from scrnn_lite import train
    from scrnn_lite.cli import main

    loading, go, argv = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
    real_open = train.open_dataset

    def slow_open(*args, **kwargs):
        loading.touch()
        while not go.exists():
            time.sleep(0.05)
        return real_open(*args, **kwargs)

    train.open_dataset = slow_open
    sys.exit(main(argv))
    """
)

CLI_TINY = [
    "train", "--data", "synthetic", "--hidden-size", "16", "--horizon", "4",
    "--set", "n_observed=10", "--batch-size", "4", "--iterations", "3",
    "--validation-subject", "11", "--validate-every", "3", "--device", "cpu", "--quiet",
]  # fmt: skip


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_training_still_loading_its_data_keeps_a_second_one_out(tmp_path, capsys):
    """The first `scrnn train --out F` holds F's lock from its start, while it loads its
    data: the second is refused at once, and neither deletes the other's run."""
    from scrnn_lite.cli import main

    out, loading, go = tmp_path / "race", tmp_path / "loading", tmp_path / "go"
    first = subprocess.Popen(
        [sys.executable, "-c", SLOW_TRAINING, str(loading), str(go), *CLI_TINY, "--out", str(out)],
        env=kit_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        for _ in range(1200):
            if loading.exists() or first.poll() is not None:
                break
            time.sleep(0.05)
        assert loading.exists(), first.communicate()[0]
        assert main([*CLI_TINY, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err == (
            f"scrnn train: error: {out}: another training (process {first.pid}) is writing to "
            "this folder; wait for it to end or choose another --out. If no training runs "
            f"there, remove its lock: rm {out / run_folder.LOCK}\n"
        )
        assert list(folder_bytes(out)) == [run_folder.LOCK]  # the second wrote nothing
        go.touch()
        said = first.communicate(timeout=300)[0]
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, said
    assert load_checkpoint(out / LAST)["step"] == 3
    finished = folder_bytes(out)
    assert run_folder.LOCK not in finished and {LAST, BEST, "metrics.json"} <= set(finished)
    assert main([*CLI_TINY, "--out", str(out)]) == 2  # and afterwards: the run is there
    assert f"{out} holds a run already" in capsys.readouterr().err
    assert folder_bytes(out) == finished


def hold_lock(folder: Path, text: str) -> Path:
    lock = folder / run_folder.LOCK
    lock.write_text(text)
    return lock


@pytest.mark.skipif(run_folder.process_start(os.getpid()) is None, reason="no /proc here")
def test_a_lock_whose_process_id_now_names_another_process_is_taken_over(tmp_path, dataset):
    """A lock records its process's start time: the same id on a process started at
    another time is a reused id, and the lock is stale."""
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        start, host = run_folder.process_start(sleeper.pid), socket.gethostname()
        lock = hold_lock(tmp_path, f"{sleeper.pid} {start} {host}\n")
        with pytest.raises(ConfigError) as refused:
            train(tiny_run(iterations=1), tmp_path, progress=False, dataset=dataset)
        assert str(refused.value) == (
            f"{tmp_path}: another training (process {sleeper.pid}) is writing to this "
            "folder; wait for it to end or choose another --out. If no training runs "
            f"there, remove its lock: rm {lock}"
        )
        hold_lock(tmp_path, f"{sleeper.pid} {start} elsewhere\n")  # cannot be seen from here
        with pytest.raises(ConfigError, match=f"another training \\(process {sleeper.pid} on "
                                              "elsewhere\\)"):  # fmt: skip
            train(tiny_run(iterations=1), tmp_path, progress=False, dataset=dataset)
        hold_lock(tmp_path, f"{sleeper.pid} {start - 1} {host}\n")
        result = train(tiny_run(iterations=1), tmp_path, progress=False, dataset=dataset)
    finally:
        sleeper.kill()
        sleeper.wait()
    assert result.step == 1 and not lock.exists()


def test_the_lock_names_the_process_its_start_and_the_host_while_the_trainer_lives(
    tmp_path, dataset
):
    trainer = Trainer(tiny_run(iterations=1), tmp_path / "run", progress=False, dataset=dataset)
    lock = tmp_path / "run" / run_folder.LOCK
    pid = os.getpid()
    start = run_folder.process_start(pid)
    want = f"{pid} {'-' if start is None else start} {socket.gethostname()}\n"
    assert lock.read_text() == want
    del trainer  # dropped without run() or close(): the lock goes with it
    assert not lock.exists()


def test_a_training_that_cannot_start_leaves_no_folder_and_no_lock(tmp_path, dataset):
    with pytest.raises(ConfigError, match="no last.pt to resume from"):
        train(tiny_run(), tmp_path / "new" / "run", resume=True, progress=False, dataset=dataset)
    assert list(tmp_path.iterdir()) == []


# --- the arguments people give -------------------------------------------------------


def test_train_takes_a_config_dict_and_a_dataset_name(tmp_path, straight):
    """``train(run.to_dict(), out, dataset="synthetic")``: the run of a RunConfig."""
    run = tiny_run(**CASES["scrnn-sgd"][1])
    result = train(run.to_dict(), tmp_path, progress=False, dataset="synthetic")
    assert result.step == 6
    assert (tmp_path / "config.json").read_text() == run.to_json()
    assert_same_params(params(load_checkpoint(tmp_path / LAST)["model"]),
                       params(load_checkpoint(straight["scrnn-sgd"] / LAST)["model"]))  # fmt: skip


def test_train_of_what_is_no_config_or_dataset_says_what_it_expected(tmp_path, dataset):
    with pytest.raises(ConfigError) as refused:
        train("scrnn", tmp_path / "a", progress=False, dataset=dataset)
    assert str(refused.value) == (
        "run: expected a RunConfig (e.g. RunConfig(model_config('scrnn'), TrainConfig())) or "
        "its dict, got str"
    )
    with pytest.raises(DataError, match=r"^dataset must be a dataset .* got list, which has no"):
        train(tiny_run(), tmp_path / "b", progress=False, dataset=[1, 2])
    assert list(tmp_path.iterdir()) == []


# --- the environment a training meets ------------------------------------------------


def kit_env(**changes) -> dict[str, str]:
    """This environment, with this checkout's packages first and ``changes``."""
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg", **changes}


# `scrnn ...` where matplotlib is not installed, as Python finds it then
WITHOUT_MATPLOTLIB = textwrap.dedent(
    """
    import sys

    class NotInstalled:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "matplotlib":
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    sys.meta_path.insert(0, NotInstalled())
    from scrnn_lite.cli import main

    sys.exit(main(sys.argv[1:]))
    """
)


def test_training_without_matplotlib_runs_to_the_end_without_its_picture(tmp_path):
    """Said once at the start; the run and its checkpoints are all there."""
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", WITHOUT_MATPLOTLIB, *CLI_TINY, "--out", str(out)],
                          env=kit_env(), cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stderr == (
        "scrnn train: warning: matplotlib does not import (No module named 'matplotlib'): the "
        "run trains, but without its loss.png; install matplotlib to have it drawn\n"
    )
    assert done.stdout.startswith(f"run folder: {out} (step 3, best validation ")
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [LAST, BEST, "config.json", "meta.json", "stats.json", "log.jsonl", "metrics.json"]
    )


def test_a_run_folder_named_in_any_script_is_printed_under_an_ascii_locale(tmp_path):
    """LANG=C without UTF-8 mode: the name's bytes go out as they came in."""
    env = kit_env(LC_ALL="C", LANG="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0",
                  SCRNN_CACHE="off")  # fmt: skip
    env.pop("PYTHONIOENCODING", None)
    done = subprocess.run([sys.executable, "-m", "scrnn_lite.cli", *CLI_TINY, "--out",
                           "runs/été"], env=env, cwd=tmp_path, capture_output=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("run folder: runs/été (step 3, ".encode())
    assert (tmp_path / "runs" / "été" / LAST).is_file()


def test_a_name_stdout_cannot_encode_is_printed_escaped(tmp_path, monkeypatch):
    """The training is done when its folder is printed: the print must not fail."""
    import io

    from scrnn_lite.cli import main

    raw = io.BytesIO()
    stdout = io.TextIOWrapper(raw, encoding="ascii")
    monkeypatch.setattr(sys, "stdout", stdout)
    assert main([*CLI_TINY, "--out", str(tmp_path / "été")]) == 0
    stdout.flush()
    assert (
        raw.getvalue()
        .decode("ascii")
        .startswith(f"run folder: {tmp_path}/\\xe9t\\xe9 (step 3, best validation ")
    )
    assert stdout.errors == "strict"  # the stream is handed back as it was
