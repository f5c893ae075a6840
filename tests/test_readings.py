"""The readings that make the models learn the dynamics: a start at zero-velocity, the
damped-velocity bar, objectives closer to the metric, the gram term on velocities, and
the preset that holds them."""

import math

import numpy as np
import pytest
import torch

from data_tools.normalization import NormStats
from data_tools.rotations import expmap_to_rotmat
from scrnn_lite.config import ModelConfig, RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.losses import frame_norm, geodesic_loss, training_loss, weighted_gram_loss
from scrnn_lite.registry import build_model
from scrnn_lite.study import PRESETS, command, study_runs
from scrnn_lite.train import make_objective, objective_columns


def _observed(seed=0, B=3, T=50):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(B, T, 99, generator=g, dtype=torch.float64) * 0.1).cumsum(1)


# --- a start at zero-velocity ----------------------------------------------------------


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize(
    "name, switches",
    [("resgru", {}), ("scrnn", {"residual": True}),
     ("scrnn", {"residual": True, "ablation": "no-sca"}),
     ("scrnn", {"residual": True, "spatial_weights": "left3x3"}),
     ("scrnn", {"residual": True, "start_scale": "joint_term"})],
    ids=["resgru", "scrnn", "scrnn-no-sca", "scrnn-left3x3", "scrnn-joint-term"],
)  # fmt: skip
def test_a_fresh_model_predicts_zero_velocity(name, switches, fast):
    torch.manual_seed(0)
    cfg = model_config(name, hidden_size=16, residual_start="zero", **switches)
    model = build_model(cfg, fast=fast).double()
    x = _observed()
    y = model(x, 12)
    torch.testing.assert_close(y, x[:, -1:].expand_as(y), atol=1e-12, rtol=0)
    # ... and not with the default start
    default = build_model(cfg.replace(residual_start="default"), fast=fast).double()
    assert (default(x, 12) - x[:, -1:]).abs().max() > 1e-3


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("name, switches", [("resgru", {}), ("scrnn", {"residual": True})])
def test_a_fresh_damped_start_predicts_damped_velocity(name, switches, fast):
    """residual_start "damped": the fresh model is the damped-velocity baseline in the
    dims it predicts (the others it holds at the last frame, as zero-velocity does)."""
    torch.manual_seed(0)
    cfg = model_config(name, hidden_size=16, residual_start="damped", damping=0.6, **switches)
    model = build_model(cfg, fast=fast).double()
    x = _observed()
    baseline = build_model(model_config("damped-velocity", damping=0.6))
    moving = model.mapping.loss_columns
    held = torch.ones(99, dtype=torch.bool)
    held[moving] = False
    y = model(x, 9)
    torch.testing.assert_close(y[..., moving], baseline(x, 9)[..., moving], atol=1e-12, rtol=0)
    torch.testing.assert_close(y[..., held], x[:, -1:, held].expand(-1, 9, -1), atol=0, rtol=0)


def test_damped_start_under_teacher_forcing():
    """Fed the true frames, a fresh damped-start Res-GRU adds the same drift to each."""
    cfg = model_config("resgru", hidden_size=16, residual_start="damped",
                       decoder_feed="ground_truth")  # fmt: skip
    model = build_model(cfg).double()
    x, teacher = _observed(), _observed(seed=5)[:, :9]
    y = model(x, 9, teacher)
    moving = model.mapping.loss_columns
    v = (x[:, -1] - x[:, -2])[:, None, moving]
    previous = torch.cat([x[:, -1:], teacher[:, :8]], 1)[..., moving]
    drift = (0.5 ** torch.arange(1, 10, dtype=x.dtype))[None, :, None] * v
    torch.testing.assert_close(y[..., moving], previous + drift, atol=1e-12, rtol=0)


def test_zero_start_still_learns():
    """The start is a point, not a trap: one step of gradient moves the prediction."""
    torch.manual_seed(0)
    for name, sw in (("resgru", {}), ("scrnn", {"residual": True})):
        model = build_model(model_config(name, hidden_size=16, residual_start="zero",
                                         n_observed=40, **sw))  # fmt: skip
        x = _observed().float()
        loss = (model(x[:, :40], 10) - x[:, 40:]).square().mean()
        loss.backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert any(g.abs().sum() > 0 for g in grads), name


@pytest.mark.parametrize(
    "switches", [{"model": "resgru", "residual": False}, {"model": "scrnn"},
                 {"model": "erd", "residual": True}],
)  # fmt: skip
def test_zero_start_needs_a_residual_model(switches):
    with pytest.raises(ConfigError, match="residual_start"):
        ModelConfig(residual_start="zero", joint_set="all_varying", **switches)


def test_joint_term_scale_needs_a_read_out():
    with pytest.raises(ConfigError, match="start_scale"):
        ModelConfig(residual=True, residual_start="zero", start_scale="joint_term",
                    hidden_reading="literal")  # fmt: skip


# --- damped velocity -------------------------------------------------------------------


def test_damped_velocity_by_hand():
    """Last frame 1, velocity 2 (from 1 - (-1)): 1 + 2 * (1/2, 3/4, 7/8)."""
    observed = torch.zeros(1, 5, 99, dtype=torch.float64)
    observed[0, -2], observed[0, -1] = -1.0, 1.0
    model = build_model(model_config("damped-velocity"))
    y = model(observed, 3)
    expected = torch.tensor([2.0, 2.5, 2.75], dtype=torch.float64)
    torch.testing.assert_close(y[0, :, 40], expected, atol=1e-15, rtol=0)
    half = build_model(model_config("damped-velocity", damping=1.0))  # constant velocity
    torch.testing.assert_close(half(observed, 3)[0, :, 7], torch.tensor([3.0, 5.0, 7.0],
                               dtype=torch.float64))  # fmt: skip
    assert list(model.parameters()) == []


def test_damping_zero_is_zero_velocity():
    x = _observed()
    y = build_model(model_config("damped-velocity", damping=0.0))(x, 4)
    torch.testing.assert_close(y, x[:, -1:].expand_as(y), atol=0, rtol=0)


# --- objectives ------------------------------------------------------------------------


def test_frame_norm_by_hand():
    pred = torch.tensor([[[3.0, 4.0], [0.0, 0.0]]])  # errors 5 and 0
    target = torch.zeros(1, 2, 2)
    assert frame_norm(pred, target).item() == pytest.approx(2.5, abs=1e-6)
    pred.requires_grad_(True)
    frame_norm(pred, target).backward()
    assert torch.isfinite(pred.grad).all()  # finite where the error is exactly 0
    torch.testing.assert_close(pred.grad[0, 0], torch.tensor([0.3, 0.4]))  # 1/2 * e/|e|


def test_norm_objectives_in_training_loss():
    g = torch.Generator().manual_seed(0)
    p, t = torch.randn(2, 10, 6, generator=g), torch.randn(2, 10, 6, generator=g)
    total, terms = training_loss(p, t, objective="norm")
    assert total.item() == pytest.approx(frame_norm(p, t).item())
    total, terms = training_loss(p, t, objective="norm+wgram", gram_weight=0.1)
    expected = frame_norm(p, t) + 0.1 * weighted_gram_loss(p, t)
    assert total.item() == pytest.approx(expected.item(), rel=1e-6)
    assert set(terms) == {"norm", "wgram", "total"}


def test_geodesic_angle_about_one_axis():
    """Rotations about z by 0.3 and by -0.5: 0.8 rad apart; and by 3.0 and -3.0: the
    short way round is 2 pi - 6."""
    z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    pred = torch.stack([0.3 * z, 3.0 * z]).reshape(1, 1, 2, 3)
    true = torch.stack([-0.5 * z, -3.0 * z]).reshape(1, 1, 2, 3)
    expected = (0.8 + (2 * math.pi - 6.0)) / 2
    assert geodesic_loss(pred, true).item() == pytest.approx(expected, abs=1e-9)
    exact = true.clone().requires_grad_(True)
    geodesic_loss(exact, true).backward()  # zero error: a finite gradient
    assert torch.isfinite(exact.grad).all()


def test_geodesic_agrees_with_the_rotation_matrices():
    g = torch.Generator().manual_seed(3)
    a = torch.randn(4, 2, 5, 3, generator=g, dtype=torch.float64)
    b = torch.randn(4, 2, 5, 3, generator=g, dtype=torch.float64)
    R = expmap_to_rotmat(a).transpose(-1, -2) @ expmap_to_rotmat(b)
    cos = ((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    assert geodesic_loss(a, b).item() == pytest.approx(torch.arccos(cos).mean().item(), abs=1e-6)


def _stats():
    mean = np.linspace(-1, 1, 99)
    std = np.linspace(0.5, 2.0, 99)
    return NormStats(mean=mean, std=std, ignored=np.zeros(99, dtype=bool))


def test_scored_dims_drop_the_root():
    cols = torch.arange(0, 20)
    assert objective_columns(cols, "scored").tolist() == list(range(6, 20))
    assert objective_columns(cols, "modelled").tolist() == list(range(20))


def test_make_objective_norm_raw_scored():
    stats = _stats()
    train = TrainConfig(objective="norm", loss_space="raw", loss_dims="scored")
    run = RunConfig(model_config("resgru"), train)
    cols = torch.arange(99)
    objective = make_objective(run, cols, stats)
    g = torch.Generator().manual_seed(0)
    pred, fut = torch.randn(2, 10, 99, generator=g), torch.randn(2, 10, 99, generator=g)
    loss, _ = objective(pred, fut)
    std = torch.as_tensor(stats.std, dtype=torch.float32)
    raw_err = ((pred - fut) * std)[..., 6:]  # the means cancel
    assert loss.item() == pytest.approx(raw_err.norm(dim=-1).mean().item(), rel=1e-5)
    # the root dims do not count
    pred2 = pred.clone()
    pred2[..., :6] += 100
    assert objective(pred2, fut)[0].item() == pytest.approx(loss.item(), rel=1e-6)


def test_make_objective_gram_on_velocities():
    stats = _stats()
    run = RunConfig(model_config("resgru"), TrainConfig(objective="norm+wgram", gram_weight=0.1,
                                                        gram_on="velocities"))  # fmt: skip
    cols = torch.arange(6, 30)
    g = torch.Generator().manual_seed(1)
    pred, fut = torch.randn(2, 10, 99, generator=g), torch.randn(2, 10, 99, generator=g)
    loss, terms = make_objective(run, cols, stats)(pred, fut)
    p, t = pred[..., cols], fut[..., cols]
    gram = weighted_gram_loss(p.diff(dim=1), t.diff(dim=1))
    assert terms["wgram"] == pytest.approx(gram.item(), rel=1e-6)
    assert loss.item() == pytest.approx((frame_norm(p, t) + 0.1 * gram).item(), rel=1e-6)
    # a shared offset of all predicted frames moves no velocity
    _, shifted = make_objective(run, cols, stats)(pred + 3.0, fut)
    assert shifted["wgram"] == pytest.approx(terms["wgram"], rel=1e-5)


def test_make_objective_geodesic():
    stats = NormStats(mean=np.zeros(99), std=np.ones(99), ignored=np.zeros(99, dtype=bool))
    run = RunConfig(model_config("resgru"), TrainConfig(objective="geodesic"))
    fut = torch.zeros(1, 2, 99)
    pred = fut.clone()
    pred[..., 3:6] = 5.0  # the root's rotation: not scored
    pred[0, 0, 8] = 0.6  # joint 1 turned 0.6 rad about z in the first frame
    loss, terms = make_objective(run, torch.arange(99), stats)(pred, fut)
    assert loss.item() == pytest.approx(0.6 / (31 * 2), abs=1e-6)


# --- the preset ------------------------------------------------------------------------


def test_cpu_metric_preset_carries_its_readings():
    p = PRESETS["cpu-metric"]
    runs = {r.name: r for r in study_runs(p, "ROOT")}
    base = runs["scrnn-base"].run
    assert base.model.residual and base.model.residual_start == "zero"
    assert runs["resgru"].run.model.residual_start == "zero"
    t = base.train
    assert (t.objective, t.loss_space, t.loss_dims, t.validation_windows) == (
        "norm",
        "raw",
        "scored",
        "srnn256",
    )
    assert runs["scrnn-no-sca"].run.model.residual_start == "zero"
    # the reading rows undo one reading each
    assert runs["scrnn-default-start"].run.model.residual_start == "default"
    assert runs["scrnn-default-start"].compares_with == "scrnn-base"
    assert runs["resgru-default-start"].compares_with == "resgru"
    assert runs["scrnn-velocity-gram"].run.train.gram_on == "velocities"
    assert "damped-velocity" in runs
    # the old presets keep their readings
    old = {r.name: r for r in study_runs(PRESETS["cpu"], "ROOT")}
    assert old["resgru"].run.model.residual_start == "default"
    assert old["resgru"].run.train.objective is None


def test_a_second_seed_is_in_its_command():
    p = PRESETS["cpu-metric"].with_seed(1)
    assert all(r.run.train.seed == 1 for r in study_runs(p, "ROOT"))
    assert "--seed 1" in command(p, "out", "resgru", "ROOT", 1)
    assert "--seed" not in command(PRESETS["cpu-metric"], "out", "resgru", "ROOT", 1)
    with pytest.raises(ConfigError, match="--seed"):
        PRESETS["cpu"].with_seed(-1)
