"""Tests of scrnn_lite.losses against the reading notes (item 10) and literal loop oracles."""

from __future__ import annotations

import math

import pytest
import torch

from scrnn_lite.losses import (
    OBJECTIVES,
    gram_pair_loss,
    mse,
    rbf_weights,
    training_loss,
    weighted_gram_loss,
    weighted_gram_matrices,
)

E = math.exp
DTYPE = torch.float64


# ---------------------------------------------------------------- helpers and oracles


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _smooth_frames(batch: int, horizon: int, dim: int, seed: int) -> torch.Tensor:
    """Random-walk frames [B, T', D] with steps small enough that Eq. 26 weights are far
    from 0 (independent Gaussian frames in d = 51 would make I almost the identity)."""
    g = _gen(seed)
    start = torch.randn(batch, 1, dim, generator=g, dtype=DTYPE)
    steps = 0.1 * torch.randn(batch, horizon - 1, dim, generator=g, dtype=DTYPE)
    return torch.cat([start, start + steps.cumsum(1)], dim=1)


def _random_orthogonal(dim: int, seed: int) -> torch.Tensor:
    q, r = torch.linalg.qr(torch.randn(dim, dim, generator=_gen(seed), dtype=DTYPE))
    return q * torch.sign(torch.diagonal(r))  # [D, D], Haar-distributed


def _loop_rbf(x: torch.Tensor, tau: float) -> list[list[float]]:
    """Eq. 26 entry by entry, for one sequence x [T', D]."""
    n = x.shape[0]
    return [
        [math.exp(-float(((x[i] - x[j]) ** 2).sum()) / tau**2) for j in range(n)] for i in range(n)
    ]


def _loop_gram_loss(pred, target, tau, norm, n_observed, weights_from) -> float:
    """Eq. 23-26 literally: per sequence, per t', build A row by row and G = A A^T."""
    losses = []
    for xt, xh in zip(pred, target):  # [T', D] each
        horizon = xt.shape[0]
        I = _loop_rbf(xh if weights_from == "ground_truth" else xt, tau)
        total = 0.0
        for t in range(horizon):  # t' = t + 1
            A_pred = torch.stack([I[i][t] * xt[i] for i in range(t + 1)])  # [t', D]
            A_true = torch.stack([I[i][t] * xh[i] for i in range(t + 1)])
            total += float(((A_pred @ A_pred.T - A_true @ A_true.T) ** 2).sum())
        divisor = {"T_obs": n_observed, "T_future": horizon, "none": 1}[norm]
        losses.append(total / divisor)
    return sum(losses) / len(losses)


def _loop_unweighted_gram_loss(pred, target, n_observed) -> float:
    """(1/T) sum_{t'} ||X~_{1:t'} X~_{1:t'}^T - X^_{1:t'} X^_{1:t'}^T||_F^2, batch mean."""
    losses = []
    for xt, xh in zip(pred, target):
        total = 0.0
        for t in range(1, xt.shape[0] + 1):
            total += float(((xt[:t] @ xt[:t].T - xh[:t] @ xh[:t].T) ** 2).sum())
        losses.append(total / n_observed)
    return sum(losses) / len(losses)


def _loop_pair_loss(pred, target) -> float:
    losses = []
    for xt, xh in zip(pred, target):
        total = 0.0
        for t in range(1, xt.shape[0]):  # t' = 2..T'
            Pt, Ph = xt[t - 1 : t + 1], xh[t - 1 : t + 1]  # [2, D]
            total += float(((Pt @ Pt.T - Ph @ Ph.T) ** 2).sum())
        losses.append(total)
    return sum(losses) / len(losses)


# ---------------------------------------------------------------- the hand-worked example


@pytest.fixture
def example():
    """Item 10's example: d = 2, T' = 3, as [1, 3, 2] (prediction, ground truth)."""
    x_hat = torch.tensor([[[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]], dtype=DTYPE)
    x_tilde = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]], dtype=DTYPE)
    return x_tilde, x_hat


def test_example_rbf_weights(example):
    _, x_hat = example
    I = rbf_weights(x_hat, 1.0)[0]
    closed = torch.tensor([[1, E(-1), E(-2)], [E(-1), 1, E(-1)], [E(-2), E(-1), 1]], dtype=DTYPE)
    printed = torch.tensor(
        [[1, 0.367879, 0.135335], [0.367879, 1, 0.367879], [0.135335, 0.367879, 1]],
        dtype=DTYPE,
    )
    torch.testing.assert_close(I, closed, rtol=0, atol=1e-15)
    torch.testing.assert_close(I, printed, rtol=0, atol=1e-6)
    torch.testing.assert_close(rbf_weights(x_hat, math.inf)[0], torch.ones(3, 3, dtype=DTYPE))


def test_example_gram_matrices(example):
    x_tilde, x_hat = example
    I = rbf_weights(x_hat, 1.0)
    G_pred = weighted_gram_matrices(x_tilde, I)[0]  # [T', T', T']
    G_true = weighted_gram_matrices(x_hat, I)[0]
    expected_pred = [
        [[1.0]],
        [[E(-2), 0], [0, 1]],
        [[E(-4), 0, 0], [0, E(-2), E(-1)], [0, E(-1), 1]],
    ]
    expected_true = [
        [[1.0]],
        [[E(-2), E(-1)], [E(-1), 2]],
        [[E(-4), E(-3), 0], [E(-3), 2 * E(-2), E(-1)], [0, E(-1), 1]],
    ]
    for t in range(3):
        n = t + 1
        want_pred = torch.tensor(expected_pred[t], dtype=DTYPE)
        want_true = torch.tensor(expected_true[t], dtype=DTYPE)
        torch.testing.assert_close(G_pred[t, :n, :n], want_pred, rtol=0, atol=1e-15)
        torch.testing.assert_close(G_true[t, :n, :n], want_true, rtol=0, atol=1e-15)
        # frames after t' do not enter G(x_{t'}): padding is exactly zero
        assert torch.count_nonzero(G_pred[t, n:, :]) == 0
        assert torch.count_nonzero(G_pred[t, :, n:]) == 0
    # printed decimals of t' = 2
    torch.testing.assert_close(
        G_true[1, :2, :2],
        torch.tensor([[0.135335, 0.367879], [0.367879, 2.0]], dtype=DTYPE),
        rtol=0,
        atol=1e-6,
    )


@pytest.mark.parametrize(
    "tau, closed_terms, printed_terms, printed_sum",
    [
        (1.0, (0.0, 2 * E(-2) + 1, 2 * E(-6) + E(-4)), (0.0, 1.270671, 0.023273), 1.293944),
        (2.0, (0.0, 2 * E(-0.5) + 1, 2 * E(-1.5) + E(-1)), (0.0, 2.213061, 0.814140), 3.027201),
    ],
)
def test_example_terms_and_sum(example, tau, closed_terms, printed_terms, printed_sum):
    x_tilde, x_hat = example
    I = rbf_weights(x_hat, tau)
    diff = weighted_gram_matrices(x_tilde, I) - weighted_gram_matrices(x_hat, I)
    terms = (diff**2).sum(dim=(2, 3))[0]  # [T'], ||G~_{t'} - G^_{t'}||_F^2
    torch.testing.assert_close(terms, torch.tensor(closed_terms, dtype=DTYPE), rtol=0, atol=1e-14)
    torch.testing.assert_close(terms, torch.tensor(printed_terms, dtype=DTYPE), rtol=0, atol=1e-6)

    S = weighted_gram_loss(x_tilde, x_hat, tau=tau, norm="none")
    assert S.item() == pytest.approx(sum(closed_terms), abs=1e-14)
    assert S.item() == pytest.approx(printed_sum, abs=1e-6)


def test_example_normalisations(example):
    x_tilde, x_hat = example
    S = 1 + 2 * E(-2) + E(-4) + 2 * E(-6)
    L_obs = weighted_gram_loss(x_tilde, x_hat, tau=1.0, norm="T_obs", n_observed=50)
    L_fut = weighted_gram_loss(x_tilde, x_hat, tau=1.0, norm="T_future")
    assert L_obs.item() == pytest.approx(S / 50, abs=1e-15)
    assert L_fut.item() == pytest.approx(S / 3, abs=1e-15)
    assert L_obs.item() == pytest.approx(0.025879, abs=1e-6)
    assert L_fut.item() == pytest.approx(0.431315, abs=1e-6)
    # n_observed is honoured, not hard-wired to 50
    L_25 = weighted_gram_loss(x_tilde, x_hat, tau=1.0, norm="T_obs", n_observed=25)
    assert L_25.item() == pytest.approx(S / 25, abs=1e-15)


def test_example_mse_and_gram_pair(example):
    x_tilde, x_hat = example
    assert mse(x_tilde, x_hat).item() == pytest.approx(1 / 6, abs=1e-15)
    assert mse(x_tilde, x_hat).item() == pytest.approx(0.166667, abs=1e-6)
    assert gram_pair_loss(x_tilde, x_hat).item() == pytest.approx(4.0, abs=1e-14)
    assert _loop_pair_loss(x_tilde, x_hat) == pytest.approx(4.0, abs=1e-14)


def test_example_blind_spot(example):
    _, x_hat = example
    angle = 0.7
    Q = torch.tensor(
        [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]], dtype=DTYPE
    )
    for x_tilde in (-x_hat, x_hat @ Q):
        assert weighted_gram_loss(x_tilde, x_hat, tau=1.0).item() == pytest.approx(0, abs=1e-14)
    # |x Q - x|^2 = 2 |x|^2 (1 - cos 0.7), sum |x|^2 = 4, over 6 entries
    rotated_mse = mse(x_hat @ Q, x_hat).item()
    assert rotated_mse == pytest.approx(8 * (1 - math.cos(angle)) / 6, abs=1e-15)
    assert rotated_mse == pytest.approx(0.313544, abs=1e-6)


# ---------------------------------------------------------------- the blind spot in d = 51


@pytest.mark.parametrize("transform", ["negate", "orthogonal"])
def test_blind_spot_orthogonal_orbit(transform):
    x_hat = _smooth_frames(2, 10, 51, seed=1)  # [B, T', D]
    Q = -torch.eye(51, dtype=DTYPE) if transform == "negate" else _random_orthogonal(51, 2)
    x_tilde = x_hat @ Q
    for weights_from in ("ground_truth", "prediction"):
        wgram = weighted_gram_loss(x_tilde, x_hat, tau=2.0, weights_from=weights_from)
        assert abs(wgram.item()) < 1e-10
    assert abs(gram_pair_loss(x_tilde, x_hat).item()) < 1e-10
    assert mse(x_tilde, x_hat).item() > 0.1
    # the orbit is the whole zero set: a non-orthogonal map (a scaling) is penalised
    assert weighted_gram_loss(1.1 * x_tilde, x_hat).item() > 1e-3
    assert gram_pair_loss(1.1 * x_tilde, x_hat).item() > 1e-3


def test_wgram_objective_is_degenerate_on_the_orbit():
    x_hat = _smooth_frames(2, 10, 51, seed=3)
    total, terms = training_loss(-x_hat, x_hat, objective="wgram")
    assert abs(total.item()) < 1e-10
    total, terms = training_loss(-x_hat, x_hat, objective="mse+wgram")
    assert total.item() == pytest.approx(terms["mse"], rel=1e-12)
    assert terms["mse"] > 0.1


# ---------------------------------------------------------------- oracles and invariances


def test_infinite_tau_is_the_unweighted_gram_loss():
    pred = _smooth_frames(3, 8, 5, seed=4)
    target = _smooth_frames(3, 8, 5, seed=5)
    assert torch.equal(rbf_weights(target, math.inf), torch.ones(3, 8, 8, dtype=DTYPE))
    got = weighted_gram_loss(pred, target, tau=math.inf, n_observed=50)
    want = _loop_unweighted_gram_loss(pred, target, n_observed=50)
    assert got.item() == pytest.approx(want, rel=1e-12)
    # and a finite tau does weight: the two differ on the same data
    assert weighted_gram_loss(pred, target, tau=2.0).item() < 0.99 * want


@pytest.mark.parametrize("tau", [1.0, 2.0, math.inf])
@pytest.mark.parametrize("norm", ["T_obs", "T_future", "none"])
@pytest.mark.parametrize("weights_from", ["ground_truth", "prediction"])
def test_vectorised_matches_loop(tau, norm, weights_from):
    pred = _smooth_frames(3, 10, 51, seed=6)
    target = _smooth_frames(3, 10, 51, seed=7)
    I = rbf_weights(target, tau)
    off_diagonal = I[:, ~torch.eye(10, dtype=torch.bool)]
    if math.isfinite(tau):  # the weights are really in play, neither ~0 nor ~1
        assert 0.05 < off_diagonal.mean().item() < 0.95
    got = weighted_gram_loss(
        pred, target, tau=tau, norm=norm, n_observed=50, weights_from=weights_from
    )
    want = _loop_gram_loss(pred, target, tau, norm, 50, weights_from)
    assert got.item() == pytest.approx(want, rel=1e-12)


def test_rbf_weights_match_loop():
    frames = _smooth_frames(2, 6, 51, seed=8)
    got = rbf_weights(frames, 1.5)
    for b in range(2):
        want = torch.tensor(_loop_rbf(frames[b], 1.5), dtype=DTYPE)
        torch.testing.assert_close(got[b], want, rtol=1e-13, atol=0)


def test_gram_pair_matches_loop():
    pred = _smooth_frames(3, 10, 51, seed=9)
    target = _smooth_frames(3, 10, 51, seed=10)
    assert gram_pair_loss(pred, target).item() == pytest.approx(
        _loop_pair_loss(pred, target), rel=1e-12
    )
    # a single frame has no pair
    assert gram_pair_loss(pred[:, :1], target[:, :1]).item() == 0.0


def test_shared_orthogonal_transform_leaves_losses_unchanged():
    pred = _smooth_frames(3, 10, 51, seed=11)
    target = _smooth_frames(3, 10, 51, seed=12)
    Q = _random_orthogonal(51, 13)
    for weights_from in ("ground_truth", "prediction"):
        before = weighted_gram_loss(pred, target, weights_from=weights_from)
        after = weighted_gram_loss(pred @ Q, target @ Q, weights_from=weights_from)
        assert before.item() > 1e-3
        assert after.item() == pytest.approx(before.item(), rel=1e-10)
    assert gram_pair_loss(pred @ Q, target @ Q).item() == pytest.approx(
        gram_pair_loss(pred, target).item(), rel=1e-10
    )
    assert mse(pred @ Q, target @ Q).item() == pytest.approx(mse(pred, target).item(), rel=1e-10)


@pytest.mark.parametrize(
    "loss",
    [
        lambda p, t: weighted_gram_loss(p, t),
        lambda p, t: weighted_gram_loss(p, t, norm="T_future", weights_from="prediction"),
        gram_pair_loss,
        mse,
        lambda p, t: training_loss(p, t)[0],
        lambda p, t: training_loss(p, t, objective="mse+gram_pair")[0],
    ],
    ids=["wgram", "wgram_pred", "gram_pair", "mse", "default", "mhu"],
)
def test_batch_loss_is_mean_of_sequence_losses(loss):
    pred = _smooth_frames(4, 10, 7, seed=14)
    target = _smooth_frames(4, 10, 7, seed=15)
    singles = [loss(pred[b : b + 1], target[b : b + 1]).item() for b in range(4)]
    assert len(set(singles)) == 4  # the sequences really differ
    assert loss(pred, target).item() == pytest.approx(sum(singles) / 4, rel=1e-12)


# ---------------------------------------------------------------- gradients


def _manual_wgram(pred, target, I, n_observed=50):
    diff = weighted_gram_matrices(pred, I) - weighted_gram_matrices(target, I)
    return (diff**2).sum(dim=(1, 2, 3)).mean() / n_observed


def _grads(fn, pred, target):
    p = pred.clone().requires_grad_(True)
    t = target.clone().requires_grad_(True)
    gp, gt = torch.autograd.grad(fn(p, t), (p, t))
    return gp, gt


def test_no_gradient_through_ground_truth_weights():
    pred = _smooth_frames(2, 6, 5, seed=16)
    target = _smooth_frames(2, 6, 5, seed=17)
    got = _grads(lambda p, t: weighted_gram_loss(p, t), pred, target)
    detached = _grads(lambda p, t: _manual_wgram(p, t, rbf_weights(t, 2.0).detach()), pred, target)
    attached = _grads(lambda p, t: _manual_wgram(p, t, rbf_weights(t, 2.0)), pred, target)
    for g, d in zip(got, detached):
        torch.testing.assert_close(g, d, rtol=1e-12, atol=1e-14)
    # the check can fail: differentiating I would change the target's gradient
    assert not torch.allclose(got[1], attached[1], rtol=1e-3, atol=1e-6)


def test_prediction_weights_are_differentiated():
    pred = _smooth_frames(2, 6, 5, seed=18)
    target = _smooth_frames(2, 6, 5, seed=19)
    got = _grads(lambda p, t: weighted_gram_loss(p, t, weights_from="prediction"), pred, target)
    attached = _grads(lambda p, t: _manual_wgram(p, t, rbf_weights(p, 2.0)), pred, target)
    detached = _grads(lambda p, t: _manual_wgram(p, t, rbf_weights(p, 2.0).detach()), pred, target)
    ground_truth = _grads(lambda p, t: weighted_gram_loss(p, t), pred, target)
    for g, a in zip(got, attached):
        torch.testing.assert_close(g, a, rtol=1e-12, atol=1e-14)
    assert not torch.allclose(got[0], detached[0], rtol=1e-3, atol=1e-6)
    assert not torch.allclose(got[0], ground_truth[0], rtol=1e-3, atol=1e-6)


def test_gradcheck_weighted_gram_loss():
    g = _gen(20)
    pred = (0.5 * torch.randn(2, 4, 3, generator=g, dtype=DTYPE)).requires_grad_(True)
    target = 0.5 * torch.randn(2, 4, 3, generator=g, dtype=DTYPE)
    # ground-truth weights: I is a constant, so only pred is an input of the function
    assert torch.autograd.gradcheck(lambda p: weighted_gram_loss(p, target, tau=1.0), (pred,))
    # prediction weights: differentiable in both arguments
    target_var = target.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda p, t: weighted_gram_loss(p, t, tau=1.0, weights_from="prediction"),
        (pred, target_var),
    )
    assert torch.autograd.gradcheck(gram_pair_loss, (pred, target_var))


# ---------------------------------------------------------------- objectives and options


def test_objectives_combine_the_documented_terms():
    assert OBJECTIVES == ("mse+wgram", "wgram", "mse", "mse+gram_pair", "norm", "norm+wgram")
    pred = _smooth_frames(3, 10, 51, seed=21)
    target = _smooth_frames(3, 10, 51, seed=22)
    options = dict(gram_rbf_tau=1.5, gram_norm="T_future", n_observed=50)
    m = mse(pred, target).item()
    w = weighted_gram_loss(pred, target, tau=1.5, norm="T_future").item()
    w_pred = weighted_gram_loss(
        pred, target, tau=1.5, norm="T_future", weights_from="prediction"
    ).item()
    p = gram_pair_loss(pred, target).item()
    assert len({m, w, w_pred, p}) == 4

    expected = {
        "mse+wgram": ({"mse": m, "wgram": w}, m + 0.3 * w),
        "wgram": ({"wgram": w}, w),
        "mse": ({"mse": m}, m),
        "mse+gram_pair": ({"mse": m, "gram_pair": p}, m + 0.3 * p),
    }
    for objective, (want_terms, want_total) in expected.items():
        total, terms = training_loss(pred, target, objective=objective, gram_weight=0.3, **options)
        assert set(terms) == set(want_terms) | {"total"}
        for name, value in want_terms.items():
            assert isinstance(terms[name], float)
            assert terms[name] == pytest.approx(value, rel=1e-12)
        assert total.item() == pytest.approx(want_total, rel=1e-12)
        assert terms["total"] == pytest.approx(want_total, rel=1e-12)

    _, terms = training_loss(
        pred, target, gram_weight=0.3, gram_weights_from="prediction", **options
    )
    assert terms["wgram"] == pytest.approx(w_pred, rel=1e-12)


def test_default_objective_defaults():
    pred = _smooth_frames(2, 10, 51, seed=23)
    target = _smooth_frames(2, 10, 51, seed=24)
    total, terms = training_loss(pred, target)
    want_w = weighted_gram_loss(pred, target, tau=2.0, norm="T_obs", n_observed=50)
    assert terms["wgram"] == pytest.approx(want_w.item(), rel=1e-12)
    assert total.item() == pytest.approx(mse(pred, target).item() + 0.01 * want_w.item(), rel=1e-12)
    assert total.requires_grad is False  # inputs had no grad; with grad it backpropagates
    p = pred.clone().requires_grad_(True)
    training_loss(p, target)[0].backward()
    assert p.grad is not None and torch.count_nonzero(p.grad) > 0


@pytest.mark.parametrize(
    "call, option",
    [
        (lambda p, t: training_loss(p, t, objective="gram"), "objective"),
        (lambda p, t: weighted_gram_loss(p, t, norm="T"), "gram_norm"),
        (lambda p, t: weighted_gram_loss(p, t, weights_from="target"), "gram_weights_from"),
        (lambda p, t: weighted_gram_loss(p, t, tau=0.0), "gram_rbf_tau"),
        (lambda p, t: weighted_gram_loss(p, t, n_observed=0), "n_observed"),
    ],
)
def test_unknown_options_raise(call, option):
    x = torch.zeros(1, 3, 2, dtype=DTYPE)
    with pytest.raises(ValueError, match=option):
        call(x, x)


def test_unknown_option_message_lists_allowed_values():
    x = torch.zeros(1, 3, 2, dtype=DTYPE)
    with pytest.raises(ValueError) as info:
        training_loss(x, x, objective="gram")
    for name in OBJECTIVES:
        assert name in str(info.value)
    with pytest.raises(ValueError, match="T_obs, T_future, none"):
        weighted_gram_loss(x, x, norm="T")


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="B, T', D"):
        mse(torch.zeros(1, 3, 2), torch.zeros(1, 3, 3))
    with pytest.raises(ValueError, match="B, T', D"):
        weighted_gram_loss(torch.zeros(3, 2), torch.zeros(3, 2))
