"""Tests of scrnn_lite.evaluate: the JSON of a result, models as protocol predictors,
restoring a run, the horizons of a model and the names of the tables."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import open_dataset
from data_tools.normalization import compute_stats
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.evaluate import (
    ModelPredictor,
    display_name,
    evaluate,
    horizons,
    load_run,
    model_horizons,
    paper_tables,
    results_json,
    zero_velocity_predictor,
)
from scrnn_lite.registry import build_model
from scrnn_lite.train import Trainer

FOUNDATION_KEYS = {"subject", "windows", "horizons_ms", "actions", "average", "starts",
                   "unscored"}  # fmt: skip


@pytest.fixture(scope="module")
def dataset():
    return open_dataset("synthetic")


@pytest.fixture(scope="module")
def windows(dataset):
    return protocol.load_windows(dataset, subject=5)


@pytest.fixture(scope="module")
def stats(dataset):
    return compute_stats(dataset, (1, 6, 7, 8, 9))


def zero_velocity_model(stats, dtype=torch.float64):
    """Res-GRU with its residual connection and a zeroed read-out: x~_n = x~_{n-1} = x_T."""
    model = build_model(model_config("resgru", hidden_size=8), stats.used_dims).to(dtype)
    with torch.no_grad():
        model.readout.weight.zero_()
        model.readout.bias.zero_()
    return model


# --- the JSON of a result ------------------------------------------------------------


def test_results_json_has_exactly_the_shape_of_expected(dataset, windows):
    results = evaluate(zero_velocity_predictor(), dataset, subject=5, name="zero-velocity")
    out = json.loads(json.dumps(results_json(results)))  # plain JSON, no numpy types
    assert set(out) == FOUNDATION_KEYS | {"mpjpe_mm"}
    assert out["subject"] == 5 and out["windows"] == "srnn8"
    assert out["horizons_ms"] == list(protocol.HORIZONS_MS)
    hz = [str(ms) for ms in protocol.HORIZONS_MS]
    assert list(out["actions"]) == list(windows.actions)  # the synthetic four
    for action, row in out["actions"].items():
        assert list(row) == hz
        assert row == {str(k): v for k, v in results["euler"].actions[action].items()}
    for ms in hz:  # the plain mean over the scored actions
        assert out["average"][ms] == pytest.approx(
            np.mean([row[ms] for row in out["actions"].values()]), abs=1e-12
        )
    assert out["starts"] == {a: [list(p) for p in w.starts] for a, w in windows.actions.items()}
    assert all(len(s) == 8 and all(len(p) == 2 for p in s) for s in out["starts"].values())
    assert out["unscored"] == windows.unscored == {}  # all four synthetic actions scored
    assert set(out["mpjpe_mm"]) == {"actions", "average"}
    assert out["mpjpe_mm"]["average"] == {str(k): v for k, v in results["mpjpe_mm"].average.items()}


def test_results_json_of_the_euler_metric_alone_with_an_unscored_action(dataset):
    results = evaluate(zero_velocity_predictor(), dataset, subject=5, metrics=("euler",),
                       horizons_ms=(80, 400), actions=("walking", "smoking"))  # fmt: skip
    out = results_json(results)
    assert set(out) == FOUNDATION_KEYS
    assert out["horizons_ms"] == [80, 400]
    assert list(out["actions"]) == ["walking"] and list(out["starts"]) == ["walking"]
    assert list(out["actions"]["walking"]) == ["80", "400"]
    assert out["average"] == out["actions"]["walking"]
    assert list(out["unscored"]) == ["smoking"]
    assert "missing S5/smoking_1, S5/smoking_2" in out["unscored"]["smoking"]


# --- models as predictors ------------------------------------------------------------


def test_a_zero_velocity_model_through_model_predictor_is_zero_velocity(windows, stats):
    predictor = ModelPredictor(zero_velocity_model(stats), stats)
    for aw in windows.actions.values():
        got = predictor(aw.observed, 25)  # raw frames [8, 25, 99]
        want = protocol.zero_velocity(aw.observed, 25)
        assert got.shape == want.shape == (8, 25, 99)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    # float32 (as trained) within float32 rounding of values of up to tens of mm
    predictor32 = ModelPredictor(zero_velocity_model(stats, torch.float32), stats)
    aw = windows.actions["walking"]
    np.testing.assert_allclose(
        predictor32(aw.observed, 10), protocol.zero_velocity(aw.observed, 10), rtol=1e-6, atol=1e-5
    )


def test_the_protocol_scores_a_zero_velocity_model_as_zero_velocity(windows, stats):
    model = ModelPredictor(zero_velocity_model(stats), stats, batch_size=3)
    got = protocol.score(model, windows, metrics=("euler",))["euler"]
    want = protocol.score(protocol.zero_velocity, windows, metrics=("euler",))["euler"]
    for action, row in want.actions.items():
        assert got.actions[action] == pytest.approx(row, abs=1e-9)


def test_model_predictor_batches_and_restores_the_training_mode(windows, stats):
    torch.manual_seed(0)
    model = build_model(model_config("resgru", hidden_size=8), stats.used_dims)
    obs = windows.actions["walking"].observed
    model.train()
    whole = ModelPredictor(model, stats, batch_size=256)(obs, 5)
    pieces = ModelPredictor(model, stats, batch_size=3)(obs, 5)
    np.testing.assert_allclose(pieces, whole, rtol=1e-6, atol=1e-6)  # float32 batch sums
    assert model.training
    # the predictor is the model on normalised frames, un-normalised
    with torch.no_grad():
        z = model.eval()(torch.as_tensor(stats.normalize(obs), dtype=torch.float32), 5)
    np.testing.assert_allclose(whole, stats.unnormalize(z.double().numpy()), atol=1e-12)


def test_a_model_trained_on_fewer_frames_reads_the_last_of_the_window(windows, stats):
    torch.manual_seed(0)
    model = build_model(model_config("scrnn", hidden_size=8, n_observed=10), stats.used_dims)
    predictor = ModelPredictor(model, stats)
    obs = windows.actions["walking"].observed  # [8, 50, 99]
    np.testing.assert_array_equal(predictor(obs, 4), predictor(obs[:, -10:], 4))
    assert not np.array_equal(predictor(obs, 4), predictor(obs[:, -11:-1], 4))


def test_load_run_restores_the_trained_predictions(dataset, windows, tmp_path):
    run = RunConfig(
        model_config("scrnn", hidden_size=16, n_observed=10),
        TrainConfig(data="synthetic", n_future=4, batch_size=4, iterations=2,
                    validate_every=2, checkpoint_every=2, log_every=1, device="cpu"),
    )  # fmt: skip
    trainer = Trainer(run, tmp_path, progress=False, dataset=dataset)
    trainer.run()
    trainer.close()
    obs = windows.actions["walking"].observed
    want = ModelPredictor(trainer.model, trainer.stats)(obs, 6)

    loaded = load_run(tmp_path)  # the folder: best.pt (here the last step too)
    assert loaded.checkpoint["path"] == str(tmp_path / "best.pt")
    assert loaded.run_config == run
    assert loaded.name == "SC-RNN"
    np.testing.assert_array_equal(loaded.stats.mean, trainer.stats.mean)
    np.testing.assert_array_equal(loaded.predictor()(obs, 6), want)
    np.testing.assert_array_equal(load_run(tmp_path / "last.pt").predictor()(obs, 6), want)
    assert not loaded.model.training
    # and a freshly initialised model predicts something else
    other = ModelPredictor(build_model(run.model, trainer.stats.used_dims), trainer.stats)
    assert not np.allclose(other(obs, 6), want)
    # the checkpoint trained by the fast model evaluates the same in the reference model
    reference = load_run(tmp_path, fast=False)
    assert type(reference.model).__name__ == "SCRNN" and type(loaded.model).__name__ == "FastSCRNN"
    fast_table = evaluate(loaded.predictor(), dataset, subject=5, horizons_ms=(80, 160))
    ref_table = evaluate(reference.predictor(), dataset, subject=5, horizons_ms=(80, 160))
    for metric in ("euler", "mpjpe_mm"):
        fast_rows, ref_rows = fast_table[metric].actions, ref_table[metric].actions
        assert fast_rows.keys() == ref_rows.keys() and fast_rows
        for action, row in fast_rows.items():
            for ms, error in row.items():
                assert abs(error - ref_rows[action][ms]) <= 1e-5 * max(1.0, error), (action, ms)


def test_load_run_of_a_missing_path_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="no such checkpoint or run folder"):
        load_run(tmp_path / "nothing")


# --- horizons ------------------------------------------------------------------------


def test_model_horizons():
    assert model_horizons(10) == (80, 160, 320, 400)
    assert model_horizons(25) == (560, 640, 720, 1000)
    assert model_horizons(4) == (80, 160)  # 320 ms is the 8th future frame
    assert model_horizons(8) == (80, 160, 320)
    assert model_horizons(1) == (40,)  # no table horizon: the one frame it predicts


def test_horizon_specs():
    assert horizons("short") == (80, 160, 320, 400)
    assert horizons("long") == (560, 640, 720, 1000)
    assert horizons("all") == protocol.HORIZONS_MS
    assert horizons("80,400") == (80, 400)
    assert horizons([160, 1000]) == (160, 1000)
    with pytest.raises(ConfigError, match="--horizons 'soon': use short, long, all"):
        horizons("soon")
    with pytest.raises(ConfigError, match="horizon 100 ms is not a multiple of 40 ms"):
        horizons("80,100")
    with pytest.raises(ConfigError, match="horizon 0 ms"):
        horizons([0])


# --- names and the paper's tables ----------------------------------------------------


def test_display_names_match_the_paper_rows():
    assert display_name(model_config("scrnn")) == "SC-RNN"
    assert display_name(model_config("scrnn", ablation="no-sca")) == "SC-RNN w/o SCA"
    assert display_name(model_config("scrnn", ablation="no-joint-attention")) == (
        "SC-RNN w/o joint attention"
    )
    assert display_name(model_config("resgru")) == "Res-GRU"
    assert display_name(model_config("zero-velocity")) == "zero-velocity"
    table3 = paper_tables()["table3"]
    for name in ("SC-RNN", "SC-RNN w/o SCA", "SC-RNN w/o skeleton attention",
                 "SC-RNN w/o joint attention"):  # fmt: skip
        assert name in table3


def test_rows_are_named_after_the_predictor():
    from data_tools.dataset import synthetic_dataset

    data = synthetic_dataset(0, subjects=(5,), actions=("walking",))
    res = evaluate(zero_velocity_predictor(), data, subject=5, metrics=("euler",))
    assert res["euler"].name == "zero-velocity"
    assert "| walking | zero-velocity |" in res["euler"].to_markdown()
    assert "(rad)" in res["euler"].to_markdown()


def test_a_misspelled_action_is_an_error_naming_it():
    from data_tools.dataset import synthetic_dataset
    from data_tools.errors import DataError
    from data_tools.protocol import load_windows

    data = synthetic_dataset(0, subjects=(5,), actions=("walking",))
    with pytest.raises(DataError, match="walkin"):
        load_windows(data, 5, ["walkin"])
    # a known action the dataset lacks is unscored, with the reason, not an error
    assert "smoking" in load_windows(data, 5, ["walking", "smoking"]).unscored


# --- the arguments people give -------------------------------------------------------

MODELS = ["scrnn", "resgru", "zero-velocity", "damped-velocity"]


def tiny_model(name: str):
    changes = {"hidden_size": 8} if name in ("scrnn", "resgru") else {}
    return build_model(model_config(name, n_observed=10, **changes))


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("width", [98, 96, 100])
def test_a_model_refuses_frames_of_other_than_99_values(name, width):
    model = tiny_model(name)
    with pytest.raises(ConfigError) as refused:
        model(torch.zeros(2, 10, width), 4)
    assert str(refused.value) == (
        "observed must be [B, T, 99] (99 values per frame: the exponential maps of "
        f"data_tools.skeleton), got shape (2, 10, {width})"
    )


def test_a_teacher_of_other_than_99_values_is_refused():
    with pytest.raises(ConfigError, match=r"teacher must be \[B, horizon, 99\] with the B of "
                                          r"observed \(2\), got shape \(2, 4, 98\)"):  # fmt: skip
        tiny_model("scrnn")(torch.zeros(2, 10, 99), 4, torch.zeros(2, 4, 98))


@pytest.mark.parametrize("name", MODELS)
def test_numpy_float64_frames_into_a_model_are_its_own_dtype(name, windows):
    """The protocol's frames are float64 numpy: a model takes them as tensors of its
    weights' dtype (a model without weights, of the frames' own)."""
    model = tiny_model(name)
    frames = windows.actions["walking"].observed[:, -10:] / 10  # float64 numpy [8, 10, 99]
    weights = list(model.parameters())
    dtype = weights[0].dtype if weights else torch.float64
    want = model(torch.as_tensor(frames, dtype=dtype), 4)
    got = model(frames, np.int64(4))
    assert got.dtype == dtype and torch.equal(got, want)
    assert torch.equal(model(torch.as_tensor(frames), 4), want)  # a float64 tensor too


def test_a_horizon_that_is_no_whole_number_is_refused():
    with pytest.raises(ConfigError, match=r"horizon must be a whole number of frames, got 2.5"):
        tiny_model("scrnn")(torch.zeros(1, 10, 99), 2.5)


def test_model_predictor_refuses_raw_frames_of_other_than_99_values(stats):
    predictor = ModelPredictor(tiny_model("scrnn"), stats)
    with pytest.raises(ConfigError) as refused:
        predictor(np.zeros((2, 50, 96)), 4)
    assert str(refused.value) == (
        "observed must be raw frames [W, T, 99] (99 values per frame), got shape (2, 50, 96)"
    )


def test_evaluate_takes_a_dataset_name_and_horizons_as_people_write_them(dataset):
    zv = zero_velocity_predictor()
    want = evaluate(zv, dataset, horizons_ms=protocol.SHORT_TERM_MS)["euler"]
    assert evaluate(zv, "synthetic", horizons_ms="short")["euler"].to_json() == want.to_json()
    one = evaluate(zv, dataset, horizons_ms=80)["euler"]
    assert one.horizons_ms == (80,) and one.average[80] == want.average[80]
    assert evaluate(zv, dataset, horizons_ms="80,400")["euler"].horizons_ms == (80, 400)
    with pytest.raises(ConfigError, match=r"^horizons_ms 'soon': use short, long, all or "):
        evaluate(zv, dataset, horizons_ms="soon")


def test_evaluate_of_a_bare_torch_model_names_what_wraps_it(dataset):
    with pytest.raises(ConfigError) as refused:
        evaluate(tiny_model("scrnn"), dataset)
    assert str(refused.value) == (
        "evaluate: FastSCRNN is a torch model, which works on normalised frames; give a "
        "predictor of raw frames: ModelPredictor(model, stats) with the run's statistics, or "
        "load_run(run_folder).predictor()"
    )
    with pytest.raises(ConfigError, match=r"evaluate: predictor must be a callable .* got str"):
        evaluate("zero-velocity", dataset)


def test_evaluate_of_something_that_is_no_dataset_says_what_it_expected():
    from data_tools.errors import DataError

    with pytest.raises(DataError) as refused:
        evaluate(zero_velocity_predictor(), 5)
    assert str(refused.value) == (
        "dataset must be a dataset (data_tools.dataset.open_dataset), a data folder or "
        "'synthetic'; got int, which has no subjects, actions, has, load, iter_recordings"
    )


def test_model_predictor_refuses_what_is_no_model_and_reads_stats_from_a_dict(stats):
    model = tiny_model("scrnn")
    from_dict = ModelPredictor(model, stats.to_dict())
    obs = np.zeros((1, 10, 99))
    np.testing.assert_array_equal(from_dict(obs, 2), ModelPredictor(model, stats)(obs, 2))
    with pytest.raises(ConfigError, match="ModelPredictor: model must be a torch model"):
        ModelPredictor(zero_velocity_predictor(), stats)
    with pytest.raises(ConfigError, match="ModelPredictor: stats must be the NormStats"):
        ModelPredictor(model, [0.0, 1.0])
