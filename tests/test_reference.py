"""The fast SC-RNN against the readable reference model (Eq. 5-22), in float64.

For every ablation x joint order, every ``spatial_weights`` reading (the fast model runs
column-wise readings on the last column only), and every other switch at a non-default
value, :class:`scrnn_lite.fast.FastSCRNN` and :class:`scrnn_lite.scrnn.SCRNN` built from
one ``state_dict`` must agree on the predictions, on the attention records (alpha^e,
alpha_kl, gamma) and on the gradients of a random linear function of the predictions
w.r.t. every parameter and the input. Every test name contains "oracle"
(``pytest -k oracle``): the reference is the fast model's oracle.
"""

from __future__ import annotations

import math

import pytest
import torch

from scrnn_lite.cells import SPATIAL_PRODUCTS
from scrnn_lite.config import ABLATIONS, ORDERS, ModelConfig
from scrnn_lite.fast import FastSCRNN
from scrnn_lite.scrnn import SCRNN

DTYPE = torch.float64
B, T, H, HORIZON = 2, 4, 8, 2
# Both implementations do the same float64 arithmetic in a different order: they agree to
# rounding (at most 1e-15 on outputs, 7e-15 on gradients, seen on these sizes).
ATOL = RTOL = 1e-12


def _config(**switches) -> ModelConfig:
    return ModelConfig(**{"hidden_size": H, "n_observed": T, **switches})


def _model(config: ModelConfig, seed: int = 0, cls=FastSCRNN) -> SCRNN:
    """A float64 model whose every parameter is redrawn from an explicit generator.

    Drawing every parameter from one explicit generator (biases included, at a larger
    scale than their default init) makes every term of every equation count. Scales follow
    the default init (1/sqrt(fan-in) for matrices) so that gates and softmaxes stay away
    from saturation.
    """
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = cls(config).double()
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for p in model.parameters():
            bound = 1 / math.sqrt(p.shape[-1]) if p.dim() >= 2 else 0.5
            p.uniform_(-bound, bound, generator=g)
    return model


def _inputs(model: SCRNN, seed: int = 7):
    g = torch.Generator().manual_seed(seed)
    F = torch.randn(B, T, model.d, generator=g, dtype=DTYPE)
    weights = torch.randn(B, HORIZON, model.d, generator=g, dtype=DTYPE)  # loss = <w, x~>
    teacher = torch.randn(B, HORIZON, model.d, generator=g, dtype=DTYPE)
    return F, weights, teacher


def _grads(loss, model: SCRNN, F: torch.Tensor) -> dict[str, torch.Tensor]:
    names, params = zip(*model.named_parameters())
    grads = torch.autograd.grad(loss, [*params, F], allow_unused=True)
    out = {n: (torch.zeros_like(p) if g is None else g) for n, p, g in zip(names, params, grads)}
    out["input F"] = grads[-1]
    return out


def _reference(model: FastSCRNN) -> SCRNN:
    """The reference model with the fast model's weights: one state_dict for both."""
    reference = SCRNN(model.config).double()
    reference.load_state_dict(model.state_dict())
    return reference


def _check_against_oracle(config: ModelConfig, teacher: bool = False, seed: int = 0) -> None:
    """Outputs, attention records and gradients of the fast and the reference model agree."""
    model = _model(config, seed)
    oracle = _reference(model)
    assert model.state_dict().keys() == oracle.state_dict().keys()
    F, weights, gt = _inputs(model, seed + 7)
    gt = gt if teacher else None

    F_model = F.clone().requires_grad_(True)
    x_model, record = model.forward_pose(F_model, HORIZON, gt, return_attention=True)
    g_model = _grads((x_model * weights).sum(), model, F_model)

    F_oracle = F.clone().requires_grad_(True)
    x_oracle, steps = oracle.forward_pose(F_oracle, HORIZON, gt, return_attention=True)
    g_oracle = _grads((x_oracle * weights).sum(), oracle, F_oracle)

    assert x_model.shape == x_oracle.shape == (B, HORIZON, model.d)
    torch.testing.assert_close(x_model, x_oracle, atol=ATOL, rtol=RTOL)
    for name in ("alpha_skel", "alpha_joint", "gamma"):
        ours, theirs = getattr(record, name), getattr(steps, name)
        assert (ours is None) == (theirs is None), name
        if ours is not None:
            torch.testing.assert_close(ours, theirs, atol=ATOL, rtol=RTOL)
    assert g_model.keys() == g_oracle.keys()
    for name in g_model:
        torch.testing.assert_close(
            g_model[name], g_oracle[name], atol=ATOL, rtol=RTOL, msg=lambda m, n=name: f"{n}: {m}"
        )
    # the comparison is not vacuous: the predictions depend on the input and the weights
    assert g_model["input F"].abs().max() > 1e-3
    assert sum(int(g.abs().max() > 0) for g in g_model.values()) > len(g_model) // 2


# ------------------------------------------------------------ ablations x joint orders

ABLATION_CASES = [(a, "drop_contexts") for a in ABLATIONS] + [("no-sca", "uniform_attention")]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize(
    "ablation, reading", ABLATION_CASES, ids=[f"{a}-{r}" for a, r in ABLATION_CASES]
)
def test_oracle_every_ablation_and_order(ablation, reading, order):
    _check_against_oracle(_config(ablation=ablation, no_sca_reading=reading, joint_order=order))


# ------------------------------------------------------------ spatial_weights readings


@pytest.mark.parametrize("spatial_weights", ["flatten", "left3x3", "per_column"])
def test_oracle_spatial_weights_reading(spatial_weights):
    _check_against_oracle(_config(spatial_weights=spatial_weights))


# The fast model's last-column walk meets every switch of the spatial GRU that touches
# columns.
FAST_PATH_SWITCHES = [
    {"spatial_weight_sharing": "per_joint"},
    {"spatial_bias": "vector"},
    {"q0_policy": "carry"},
    {"joint_context_in_candidate": True},
    {"revisit_readout": "mean"},
    {"ablation": "no-joint-attention"},
    {"ablation": "no-skeleton-attention", "q0_policy": "carry"},
    {"ablation": "no-sca"},
    {"spatial_weight_sharing": "per_joint", "spatial_bias": "vector", "q0_policy": "carry"},
]


@pytest.mark.parametrize(
    "switches", FAST_PATH_SWITCHES, ids=lambda s: "+".join(map(str, s.values()))
)
@pytest.mark.parametrize("spatial_weights", ["left3x3", "per_column"])
def test_oracle_column_wise_fast_path(spatial_weights, switches):
    _check_against_oracle(_config(spatial_weights=spatial_weights, **switches))


# ------------------------------------------------------------ every other switch

SWITCHES = [
    {"hidden_reading": "literal"},
    {"hidden_reading": "readout_split"},
    {"skel_attn_dim": 5},
    {"tau_skel": 0.5},
    {"skel_context_norm": "none"},
    {"encoder": "tied_no_context"},
    {"encoder": "separate"},
    {"skel_context_in_candidate": True},
    {"residual": True},
    {"joint_pool": "mean"},
    {"joint_attn_dim": 4},
    {"joint_attn_bias": "per_joint"},
    {"tau_joint": 2.0},
    {"joint_context_norm": "none"},
    {"spatial_bias": "vector"},
    {"spatial_weight_sharing": "per_joint"},
    {"q0_policy": "carry"},
    {"revisit_readout": "first"},
    {"revisit_readout": "mean"},
    {"joint_context_in_candidate": True},
    {"rho": 0.3},
    {"rho_learnable": True},
    {"mask_constant_dims": False},
    {"root_channels": "zero"},
    {"joint_set": "varying21", "joint_order": "id"},
    {"hidden_reading": "literal", "residual": True, "encoder": "separate"},
    {"ablation": "no-sca", "no_sca_reading": "uniform_attention", "q0_policy": "carry"},
    {"residual": True, "residual_start": "zero"},
    {"residual": True, "residual_start": "damped", "damping": 0.7},
    {"residual": True, "residual_start": "zero", "start_scale": "joint_term"},
    {
        "residual": True,
        "residual_start": "zero",
        "start_scale": "joint_term",
        "hidden_reading": "readout_split",
    },
]


@pytest.mark.parametrize(
    "switches", SWITCHES, ids=lambda s: "+".join(f"{k}={v}" for k, v in s.items())
)
def test_oracle_other_switches(switches):
    _check_against_oracle(_config(**switches))


@pytest.mark.parametrize("switches", [{}, {"residual": True, "q0_policy": "carry"}], ids=str)
def test_oracle_teacher_forcing(switches):
    """decoder_feed = "ground_truth": the teacher's frames replace the fed-back predictions."""
    _check_against_oracle(_config(decoder_feed="ground_truth", **switches), teacher=True)


# ------------------------------------------------------------ the 99-d interface


@pytest.mark.parametrize("switches", [{}, {"root_channels": "zero"}], ids=str)
def test_oracle_full_frame_forward(switches):
    """``model(observed [B, T, 99])`` = the reference on the selected columns, written back
    into the last observed frame (``dropped_dims_fill = "last_observed"``)."""
    model = _model(_config(**switches))
    oracle = _reference(model)
    g = torch.Generator().manual_seed(3)
    observed = torch.randn(B, T, 99, generator=g, dtype=DTYPE)
    columns = model.mapping.columns
    F = observed[..., columns].clone()
    F[..., model.mapping.zero_dims] = 0.0  # root_channels = "zero": joint 1 is zero
    poses, _ = oracle.forward_pose(F, HORIZON)
    expected = observed[:, -1:].repeat(1, HORIZON, 1)
    expected[..., columns] = poses
    torch.testing.assert_close(model(observed, HORIZON), expected, atol=ATOL, rtol=RTOL)


# ------------------------------------------------------------ the reference's own pieces


def spatial_product(reading, W, X):
    return SPATIAL_PRODUCTS[reading](W, X)


def test_oracle_spatial_product_readings_by_hand():
    """Item 8 on a hand-made 3 x 2 matrix: vec is row-major; left3x3 is a matrix product;
    per_column uses one 3x3 per column."""
    X = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]], dtype=DTYPE)  # [1, 3, 2]
    # "flatten": vec(X) = (1, 2, 3, 4, 5, 6); a permutation matrix that swaps the columns
    P = torch.zeros(6, 6, dtype=DTYPE)
    for c in range(3):
        P[2 * c, 2 * c + 1] = P[2 * c + 1, 2 * c] = 1.0
    swapped = torch.tensor([[[2.0, 1.0], [4.0, 3.0], [6.0, 5.0]]], dtype=DTYPE)
    assert torch.equal(spatial_product("flatten", P, X), swapped)
    # a single entry: output (0, 1) reads input (2, 0), i.e. index 0 * 2 + 1 <- 2 * 2 + 0
    E = torch.zeros(6, 6, dtype=DTYPE)
    E[1, 4] = 1.0
    assert torch.equal(
        spatial_product("flatten", E, X), torch.tensor([[[0.0, 5.0], [0.0, 0.0], [0.0, 0.0]]])
    )
    W = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=DTYPE)
    rolled = torch.tensor([[[3.0, 4.0], [5.0, 6.0], [1.0, 2.0]]], dtype=DTYPE)
    assert torch.equal(spatial_product("left3x3", W, X), rolled)
    per_col = torch.stack([W, 2 * torch.eye(3, dtype=DTYPE)])  # [2 columns, 3, 3]
    expected = torch.tensor([[[3.0, 4.0], [5.0, 8.0], [1.0, 12.0]]], dtype=DTYPE)
    assert torch.equal(spatial_product("per_column", per_col, X), expected)


def test_oracle_disagrees_with_a_changed_model():
    """The comparison can fail: the reference with one changed spatial weight differs from
    the unchanged fast model's prediction."""
    model = _model(_config())
    oracle = _reference(model)
    F, _, _ = _inputs(model)
    before = model.forward_pose(F, HORIZON)[0]
    with torch.no_grad():
        oracle.spatial_gru.cell.W_rq[0, 0] += 0.5  # one entry of W_rq
    after, _ = oracle.forward_pose(F, HORIZON)
    assert (before - after).abs().max() > 1e-6


def test_oracle_a_checkpoint_of_either_loads_into_the_other():
    """One state_dict layout: the reference's weights drive the fast model and back, and
    the paper's names are the parameters' names."""
    reference = _model(_config(spatial_weight_sharing="per_joint"), cls=SCRNN)
    fast = FastSCRNN(reference.config).double()
    fast.load_state_dict(reference.state_dict())
    F, _, _ = _inputs(fast)
    torch.testing.assert_close(
        fast.forward_pose(F, HORIZON)[0],
        reference.forward_pose(F, HORIZON)[0],
        atol=ATOL,
        rtol=RTOL,
    )
    names = dict(reference.named_parameters())
    for name in (
        "cell.W_zx",
        "cell.W_rh",
        "cell.W_za",
        "cell.b_c",
        "skeleton_attention.U_eh",
        "joint_attention.U_cb",
        "spatial_gru.cells.3.W_zm",
        "spatial_gru.cells.3.W_ro",
        "spatial_gru.cells.3.B_c",
        "gate.W_fh",
        "gate.b_m",
        "readout.W_p",
    ):
        assert name in names, name
    assert names["cell.W_zx"].shape == (H, 51) and names["cell.W_zh"].shape == (H, H)
    assert names["spatial_gru.cells.3.W_zm"].shape == (3 * (T + 1),) * 2


# ------------------------------------------------------- inference (no autograd) paths


@pytest.mark.parametrize("native", ["on", "off"])
@pytest.mark.parametrize("reading", ["flatten", "left3x3", "per_column"])
def test_oracle_agrees_without_autograd(reading, native, monkeypatch):
    """Under ``torch.no_grad`` the fast model takes other code paths (the walk keeps
    nothing for a backward pass, in C where it can (``SCRNN_NATIVE``,
    :mod:`scrnn_lite.fast.native`); the stacked weights are cached): same outputs as the
    reference, twice in a row (the second call served from the cache), and again after a
    weight changes (the cache notices)."""
    monkeypatch.setenv("SCRNN_NATIVE", native)
    model = _model(_config(spatial_weights=reading))
    F, _, _ = _inputs(model)
    with torch.no_grad():
        expected, _ = _reference(model).forward_pose(F, HORIZON)
        for _ in range(2):
            got, _ = model.forward_pose(F, HORIZON)
            torch.testing.assert_close(got, expected, atol=ATOL, rtol=RTOL)
        model.cell.W_zh.add_(0.25)
        expected, _ = _reference(model).forward_pose(F, HORIZON)
        torch.testing.assert_close(
            model.forward_pose(F, HORIZON)[0], expected, atol=ATOL, rtol=RTOL
        )
