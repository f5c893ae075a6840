"""The action's one-hot beside every input frame (``action_one_hot``, reading notes item 11):
what it computes, how the label reaches the model, and the errors of a missing or wrong one.

The one-hot is constant over a window, so ``W [x; a] + b = W_x x + (b + W_a a)``: a model
that reads the label is the model without it whose input biases are moved by the label's
column. The tests below hold the kit's SC-RNN (reference and fast) and Res-GRU to that
identity, to 1e-12 in float64.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import open_dataset
from data_tools.h36m import ACTIONS
from scrnn_lite.checkpoint import check_same_config
from scrnn_lite.config import RunConfig, TrainConfig, model_config, with_defaults
from scrnn_lite.errors import ConfigError
from scrnn_lite.evaluate import ModelPredictor
from scrnn_lite.predictor import N_ACTIONS, action_indices, one_hot_labels
from scrnn_lite.registry import build_model
from scrnn_lite.scrnn import SCRNN
from scrnn_lite.train import Trainer, TrainingData, train

ATOL = 1e-12


def _observed(seed=0, B=3, T=12):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(B, T, 99, generator=g, dtype=torch.float64) * 0.1).cumsum(1)


def _redrawn(model, seed=1):
    """Every parameter drawn again (biases too), so that every term counts."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            bound = 1 / math.sqrt(p.shape[-1]) if p.dim() >= 2 else 0.5
            p.uniform_(-bound, bound, generator=g)
    return model


def _scrnn_cfg(**switches):
    return model_config("scrnn", hidden_size=8, n_observed=12, residual=True, **switches)


# --- the labels -----------------------------------------------------------------------


def test_one_name_several_names_and_indices_give_the_same_labels():
    walking = ACTIONS.index("walking")
    assert action_indices("walking", 2).tolist() == [walking, walking]
    assert action_indices(["posing", "eating"], 2).tolist() == [7, 1]
    assert action_indices(np.array([7, 1]), 2).tolist() == [7, 1]
    assert action_indices(torch.tensor([7, 1]), 2).tolist() == [7, 1]
    assert action_indices([7, 1], 2).tolist() == [7, 1]
    labels = one_hot_labels(["walkingtogether", "walking"], 2)
    assert labels.shape == (2, N_ACTIONS) == (2, 15)
    assert labels[0, 14] == 1 and labels[1, 0] == 1 and labels.sum() == 2


@pytest.mark.parametrize(
    "action, words",
    [(None, "give action="), ("jogging", "'jogging'"), (["walking"], "1 labels for 2"),
     (np.array([0, 15]), "0..14"), (torch.tensor([-1, 0]), "0..14")],
    ids=["missing", "unknown", "too-few", "too-high", "negative"],
)  # fmt: skip
def test_a_missing_or_wrong_action_is_an_error_saying_what_is_expected(action, words):
    model = build_model(_scrnn_cfg(action_one_hot=True)).double()
    with pytest.raises(ConfigError, match=words):
        model(_observed(B=2), 3, action=action)


@pytest.mark.parametrize("name", ["erd", "lstm3lr", "mhu", "zero-velocity"])
def test_only_scrnn_and_resgru_take_the_label(name):
    with pytest.raises(ConfigError, match="action_one_hot.*scrnn and resgru"):
        model_config(name, action_one_hot=True)


def test_a_model_without_the_label_ignores_an_action_given():
    model = build_model(_scrnn_cfg()).double()
    x = _observed()
    torch.testing.assert_close(model(x, 4, action="posing"), model(x, 4), atol=0, rtol=0)


# --- what the label computes ----------------------------------------------------------


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize(
    "switches",
    [{}, {"ablation": "no-sca"}, {"encoder": "separate"}, {"spatial_weights": "left3x3"}],
    ids=["base", "no-sca", "separate-encoder", "left3x3"],
)
def test_scrnn_label_is_a_bias_of_the_input_terms(switches, fast):
    """SC-RNN with the one-hot of action k = SC-RNN without it whose ``b_z, b_r, b_c``
    (of every cell that reads frames) are moved by the label's column k of ``W_*x``."""
    cfg = _scrnn_cfg(action_one_hot=True, **switches)
    labelled = _redrawn(build_model(cfg, fast=fast).double())
    plain = build_model(cfg.replace(action_one_hot=False), fast=fast).double()
    k, d = ACTIONS.index("phoning"), plain.d
    state = {}
    for name, value in labelled.state_dict().items():
        gate = name.rsplit(".", 1)[-1]
        if gate in ("W_zx", "W_rx", "W_cx"):
            value = value[:, :d]  # the frame's columns
        state[name] = value
    for cell in ("cell", "encoder_cell"):
        for g in "zrc":
            W = labelled.state_dict().get(f"{cell}.W_{g}x")
            if W is not None:
                state[f"{cell}.b_{g}"] = state[f"{cell}.b_{g}"] + W[:, d + k]
    plain.load_state_dict(state)
    x = _observed()
    got = labelled(x, 5, action="phoning")
    torch.testing.assert_close(got, plain(x, 5), atol=ATOL, rtol=0)
    # ... and another action predicts otherwise
    assert (labelled(x, 5, action="posing") - got).abs().max() > 1e-4


def test_resgru_label_is_a_bias_of_the_gru_input():
    cfg = model_config("resgru", hidden_size=8, n_observed=12, action_one_hot=True)
    labelled = _redrawn(build_model(cfg).double())
    plain = build_model(cfg.replace(action_one_hot=False)).double()
    k, d = ACTIONS.index("sitting"), plain.d
    state = dict(labelled.state_dict())
    W = state["gru.weight_ih_l0"]
    state["gru.weight_ih_l0"] = W[:, :d]
    state["gru.bias_ih_l0"] = state["gru.bias_ih_l0"] + W[:, d + k]
    plain.load_state_dict(state)
    x = _observed()
    torch.testing.assert_close(labelled(x, 6, action="sitting"), plain(x, 6), atol=ATOL, rtol=0)
    # under teacher forcing too (the decoder in one call)
    tcfg = cfg.replace(decoder_feed="ground_truth")
    t_lab, t_plain = build_model(tcfg).double(), build_model(tcfg.replace(action_one_hot=False))
    t_lab.load_state_dict(labelled.state_dict())
    t_plain.double().load_state_dict(state)
    teacher = _observed(seed=3)[:, :5]
    torch.testing.assert_close(t_lab(x, 6, teacher, action="sitting"), t_plain(x, 6, teacher),
                               atol=ATOL, rtol=0)  # fmt: skip


def test_fast_and_reference_scrnn_agree_on_outputs_and_gradients_with_labels():
    cfg = _scrnn_cfg(action_one_hot=True)
    fast = _redrawn(build_model(cfg, fast=True).double())
    ref = SCRNN(cfg).double()
    ref.load_state_dict(fast.state_dict())
    x = _observed()
    w = torch.randn(3, 5, 99, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    actions = ["walking", "greeting", "walkingdog"]
    losses = [(m(x, 5, action=actions) * w).sum() for m in (fast, ref)]
    torch.testing.assert_close(losses[0], losses[1], atol=ATOL, rtol=0)
    grads = [torch.autograd.grad(loss, list(m.parameters()))
             for loss, m in zip(losses, (fast, ref))]  # fmt: skip
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, atol=ATOL, rtol=1e-10)


@pytest.mark.parametrize("name, switches", [("resgru", {}), ("scrnn", {"residual": True})])
def test_a_fresh_labelled_model_still_starts_at_zero_velocity(name, switches):
    cfg = model_config(name, hidden_size=16, residual_start="zero", action_one_hot=True,
                       **switches)  # fmt: skip
    model = build_model(cfg).double()
    x = _observed(T=50)
    y = model(x, 10, action=["walking", "eating", "smoking"])
    torch.testing.assert_close(y, x[:, -1:].expand_as(y), atol=1e-12, rtol=0)


# --- the label's way from the data to the model ---------------------------------------


@pytest.fixture(scope="module")
def dataset():
    return open_dataset("synthetic")


class _Recorder:
    """A predictor that reads the action and records what the protocol told it."""

    takes_action = True

    def __init__(self):
        self.calls: list[str] = []

    def __call__(self, observed, horizon, action=None):
        self.calls.append(action)
        return protocol.zero_velocity(observed, horizon)


def test_the_protocol_tells_a_predictor_that_reads_it_each_windows_action(dataset):
    windows = protocol.load_windows(dataset, subject=5)
    rec = _Recorder()
    protocol.score(rec, windows, metrics=("euler",))
    assert rec.calls == list(windows.actions)


def test_model_predictor_passes_each_batchs_labels(dataset):
    """Through ModelPredictor in batches of 2: the same as the model called on all."""
    from data_tools.normalization import compute_stats

    stats = compute_stats(dataset, (1, 6, 7, 8, 9))
    cfg = model_config("resgru", hidden_size=8, action_one_hot=True)
    model = _redrawn(build_model(cfg, stats.used_dims).double())
    pred = ModelPredictor(model, stats, batch_size=2)
    assert pred.takes_action
    observed = protocol.load_windows(dataset, subject=5).actions["walking"].observed[:5]
    actions = ["walking", "eating", "walking", "posing", "eating"]
    got = pred(observed, 4, action=actions)
    x = torch.as_tensor(stats.normalize(observed))
    want = stats.unnormalize(model(x, 4, action=actions).detach().numpy())
    np.testing.assert_allclose(got, want, atol=1e-12, rtol=0)
    with pytest.raises(ConfigError, match="give action="):
        pred(observed, 4)


def test_sampled_windows_carry_their_recordings_action(dataset):
    from data_tools.normalization import compute_stats

    stats = compute_stats(dataset, (1,))
    data = TrainingData.from_dataset(dataset, (1,), None, stats, 20)
    windows, actions = data.sample_labelled(np.random.default_rng(3), 16, 20)
    again = data.sample(np.random.default_rng(3), 16, 20)  # the same draws
    np.testing.assert_array_equal(windows, again)
    for w, a in zip(windows, actions):
        sequences = [s for s, act in zip(data.sequences, data.actions) if act == a]
        assert any((np.lib.stride_tricks.sliding_window_view(s, (20, 99))[:, 0] == w)
                   .all(axis=(1, 2)).any() for s in sequences)  # fmt: skip


def test_a_labelled_model_trains_validates_and_resumes(dataset, tmp_path):
    """Four steps, stopped, then two more from the checkpoint: the same weights as six
    steps in one go; the label's columns of the cell moved, so labels reached it."""
    model = model_config("scrnn", hidden_size=8, n_observed=10, residual=True,
                         residual_start="zero", action_one_hot=True)  # fmt: skip
    train_cfg = TrainConfig(data="synthetic", n_future=4, batch_size=4, iterations=6,
                            validate_every=2, checkpoint_every=2, log_every=1,
                            validation_subject=11)  # fmt: skip
    straight = Trainer(RunConfig(model, train_cfg), tmp_path / "a", progress=False,
                       dataset=dataset)  # fmt: skip
    d = straight.model.d
    label_columns = straight.model.cell.W_zx.detach()[:, d:].clone()
    assert label_columns.shape[1] == N_ACTIONS
    result = straight.run()
    assert result.best_val_error is not None and math.isfinite(result.best_val_error)
    assert (straight.model.cell.W_zx.detach()[:, d:] - label_columns).abs().max() > 0
    four = RunConfig(model, train_cfg.replace(iterations=4))
    train(four, tmp_path / "b", progress=False, dataset=dataset)
    resumed = Trainer(RunConfig(model, train_cfg), tmp_path / "b", resume=True, progress=False,
                      dataset=dataset)  # fmt: skip
    resumed.run()
    for k, v in straight.model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k


def test_a_config_written_before_a_key_existed_compares_as_its_default():
    run = RunConfig(model_config("resgru", hidden_size=8), TrainConfig())
    old = run.to_dict()
    del old["model"]["action_one_hot"]
    assert with_defaults(old) == run.to_dict()
    check_same_config({"config": old}, run)  # no difference
    with pytest.raises(ConfigError, match="action_one_hot"):
        check_same_config({"config": old}, RunConfig(run.model.replace(action_one_hot=True),
                                                     run.train))  # fmt: skip


def test_scrnn_predict_tells_a_labelled_model_the_action(dataset, tmp_path):
    from scrnn_lite.cli import main
    from scrnn_lite.evaluate import load_run

    run = RunConfig(
        model_config("resgru", hidden_size=8, action_one_hot=True),
        TrainConfig(data="synthetic", batch_size=4, iterations=2, validate_every=2,
                    checkpoint_every=2, validation_subject=None),
    )  # fmt: skip
    train(run, tmp_path / "run", progress=False, dataset=dataset)
    out = tmp_path / "p.npz"
    assert main(["predict", "--model", str(tmp_path / "run"), "--data", "synthetic",
                 "--subject", "11", "--action", "eating", "--horizon", "5",
                 "--out", str(out)]) == 0  # fmt: skip
    saved = np.load(out)
    predictor = load_run(tmp_path / "run").predictor()
    want = predictor(saved["observed"], 5, action="eating")
    np.testing.assert_allclose(saved["prediction"], want, atol=0, rtol=0)
    other = predictor(saved["observed"], 5, action="walking")
    assert np.abs(other - want).max() > 0  # the label counts
