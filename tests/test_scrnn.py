"""Properties of the reference SC-RNN that the equations fix exactly (reading notes,
items 2-9 and 12): shapes, normalised attention weights, what each ablation removes, the
column-wise consequence of "left3x3", m^joint = p, the range of gamma, the literal hidden
reading, gradients, determinism, config errors; and a training smoke test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from data_tools.skeleton import FRAME_DIM
from data_tools.synthetic import generate_recording
from scrnn_lite.attention import CoAttention, Removed, UniformSkeletonAttention
from scrnn_lite.cells import GRUCell
from scrnn_lite.config import ABLATIONS, ORDERS, ModelConfig
from scrnn_lite.errors import ConfigError
from scrnn_lite.fast import FastSCRNN
from scrnn_lite.losses import mse
from scrnn_lite.scrnn import SCRNN

DTYPE = torch.float64
B, T, H, HORIZON = 2, 4, 8, 3


def _config(**switches) -> ModelConfig:
    return ModelConfig(**{"hidden_size": H, "n_observed": T, **switches})


def _model(config: ModelConfig, seed: int = 0, dtype=DTYPE, cls=SCRNN) -> SCRNN:
    """A model built from ``seed`` (PyTorch's default init) without touching the global RNG."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return cls(config).to(dtype)


def _frames(model: SCRNN, seed: int = 1, scale: float = 1.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return scale * torch.randn(B, T, model.d, generator=g, dtype=DTYPE)  # [B, T, d]


class _Capture:
    """Records input ``arg`` (pre-hook) or the output (hook; its item ``item`` when it is a
    tuple) of a module at every call."""

    def __init__(self, module, output: bool = False, arg: int = 0, item: int | None = None):
        self.values: list[torch.Tensor] = []
        self.arg, self.item = arg, item
        if output:
            self.handle = module.register_forward_hook(self._out)
        else:
            self.handle = module.register_forward_pre_hook(self._in)

    def _in(self, module, args):
        self.values.append(args[self.arg].detach().clone())

    def _out(self, module, args, out):
        out = out if self.item is None else out[self.item]
        self.values.append(out.detach().clone())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.handle.remove()


def _G(F: torch.Tensor, alpha_skel: torch.Tensor | None, p: torch.Tensor) -> torch.Tensor:
    """``G_l = [F_a(l*, 1:T), p(l*)]`` [B, K, 3, T+1] written out from Eq. 7 and 15."""
    Bn, Tn, d = F.shape
    F_a = F if alpha_skel is None else alpha_skel[:, :, None] * F  # [B, T, d]
    cols = torch.cat([F_a, p[:, None, :]], dim=1)  # [B, T+1, d]
    return cols.reshape(Bn, Tn + 1, d // 3, 3).permute(0, 2, 3, 1)


# ------------------------------------------------------------ shapes and attention


SHAPE_CONFIGS = [
    {},
    {"hidden_reading": "literal"},
    {"hidden_reading": "readout_split"},
    {"spatial_weights": "left3x3"},
    {"spatial_weights": "per_column"},
    {"joint_set": "varying21", "joint_order": "id"},
    *({"ablation": a} for a in ABLATIONS),
    {"ablation": "no-sca", "no_sca_reading": "uniform_attention"},
    *({"joint_order": o} for o in ORDERS),
]


@pytest.mark.parametrize("switches", SHAPE_CONFIGS, ids=str)
def test_output_and_record_shapes(switches):
    model = _model(_config(**switches))
    d, K = model.d, model.K
    observed = torch.randn(B, T, FRAME_DIM, generator=torch.Generator().manual_seed(0))
    out, record = model(observed.to(DTYPE), HORIZON, return_attention=True)
    assert out.shape == (B, HORIZON, FRAME_DIM)
    assert model(observed.to(DTYPE), HORIZON + 2).shape == (B, HORIZON + 2, FRAME_DIM)
    assert d == 3 * K == (63 if switches.get("joint_set") == "varying21" else 51)
    use_skel, use_joint, skel_ctx, joint_ctx = model.config.attention_flags
    if use_skel and (skel_ctx or joint_ctx):
        assert record.alpha_skel.shape == (B, HORIZON, T)
    else:
        assert record.alpha_skel is None
    if use_joint and joint_ctx:
        assert record.alpha_joint.shape == (B, HORIZON, K, K)
    else:
        assert record.alpha_joint is None
    assert record.gamma.shape == (B, HORIZON, d)


@pytest.mark.parametrize(
    "switches", [{}, {"joint_attn_bias": "per_joint", "tau_joint": 0.5, "tau_skel": 3.0}], ids=str
)
def test_attention_weights_are_distributions(switches):
    """alpha^e sums to 1 over the T observed frames (Eq. 6); alpha_k. sums to 1 over the
    joints l != k and is exactly 0 on the diagonal (Eq. 14)."""
    model = _model(_config(**switches))
    _, record = model.forward_pose(_frames(model, scale=3.0), HORIZON, return_attention=True)
    a_e, a_kl = record.alpha_skel, record.alpha_joint
    assert (a_e > 0).all()
    torch.testing.assert_close(a_e.sum(-1), torch.ones(B, HORIZON, dtype=DTYPE))
    eye = torch.eye(model.K, dtype=torch.bool)
    assert (a_kl[..., eye] == 0).all()
    assert (a_kl[..., ~eye] > 0).all()
    torch.testing.assert_close(a_kl.sum(-1), torch.ones(B, HORIZON, model.K, dtype=DTYPE))
    # not uniform: the weights depend on the frames and joints
    assert a_e.std() > 1e-3 and a_kl[..., ~eye].std() > 1e-3


# ------------------------------------------------------------ ablations


@pytest.mark.parametrize("skel_ablated", [False, True], ids=["skeleton-attention", "none"])
def test_without_joint_attention_context_is_mean_of_other_joints(skel_ablated):
    """alpha_kl = 1: O_k = 1/(K-1) sum_{l != k} [F_a(l*, 1:T), p(l*)] (Eq. 15-16)."""
    ablation = "no-sca" if skel_ablated else "no-joint-attention"
    config = _config(ablation=ablation, no_sca_reading="uniform_attention")
    model = _model(config)
    assert isinstance(model.joint_attention, Removed)
    assert not any(n.startswith("joint_attention") for n, _ in model.named_parameters())
    F = _frames(model)
    with _Capture(model.co_attention, output=True) as O, _Capture(model.readout, output=True) as p:
        _, record = model.forward_pose(F, HORIZON, return_attention=True)
    assert record.alpha_joint is None
    assert len(O.values) == len(p.values) == HORIZON
    K = model.K
    for n in range(HORIZON):
        alpha = None if skel_ablated else record.alpha_skel[:, n]
        G = _G(F, alpha, p.values[n])  # [B, K, 3, T+1]
        expected = (G.sum(1, keepdim=True) - G) / (K - 1)  # mean over the other joints
        torch.testing.assert_close(O.values[n], expected, atol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("norm", ["mean_T", "none"])
def test_without_skeleton_attention_context_is_plain_mean(norm):
    """alpha^e_j = 1: h_a = (1/T) sum_j x_j (Eq. 7; the sum under "none"), the same in the
    encoder and at every decoding step; F_a = F inside the co-attention map; no
    skeleton-attention parameters exist."""
    model = _model(_config(ablation="no-skeleton-attention", skel_context_norm=norm))
    assert isinstance(model.skeleton_attention, UniformSkeletonAttention)
    assert not any("skeleton_attention" in n for n, _ in model.named_parameters())
    F = _frames(model)
    h_a_hook = _Capture(model.skeleton_attention, output=True, item=1)
    with h_a_hook as h_a, _Capture(model.co_attention, output=True) as O:
        with _Capture(model.readout, output=True) as p:
            _, record = model.forward_pose(F, HORIZON, return_attention=True)
    assert record.alpha_skel is None
    assert len(h_a.values) >= 2  # encoder and decoder
    expected = F.mean(1) if norm == "mean_T" else F.sum(1)
    for value in h_a.values:
        torch.testing.assert_close(value, expected, atol=1e-14, rtol=1e-14)
    K = model.K
    for n in range(HORIZON):
        G = _G(F, None, p.values[n])
        alpha = record.alpha_joint[:, n]  # [B, K, K]
        expected_O = torch.einsum("bkl,blcj->bkcj", alpha, G) / (K - 1)
        torch.testing.assert_close(O.values[n], expected_O, atol=1e-12, rtol=1e-12)


def test_without_sca_drop_contexts_has_no_context_weights():
    """ "no-sca" / "drop_contexts": no W_a (Eq. 8-9) and no W_o (Eq. 17-18), no attention
    modules; both branches and the gate remain."""
    model = _model(_config(ablation="no-sca", no_sca_reading="drop_contexts"))
    assert type(model.cell) is GRUCell and model.spatial_gru.cell.W_zo is None
    assert isinstance(model.skeleton_attention, UniformSkeletonAttention)
    assert isinstance(model.joint_attention, Removed) and isinstance(model.co_attention, Removed)
    names = [n for n, _ in model.named_parameters()]
    context = ("W_za", "W_ra", "W_zo", "W_ro", "skeleton_attention", "joint_attention")
    assert not any(part in n for n in names for part in context)
    assert {"spatial_gru.cell.W_zm", "gate.W_fh", "cell.W_zh"} <= set(names)
    _, record = model.forward_pose(_frames(model), HORIZON, return_attention=True)
    assert record.alpha_skel is None and record.alpha_joint is None
    assert record.gamma is not None
    full = _model(_config())
    assert full.cell.W_za is not None and full.spatial_gru.cell.W_zo is not None
    assert isinstance(full.co_attention, CoAttention)
    uniform = _model(_config(ablation="no-sca", no_sca_reading="uniform_attention"))
    assert uniform.cell.W_za is not None and uniform.spatial_gru.cell.W_zo is not None


# ------------------------------------------------------------ item 8's consequence


@pytest.mark.parametrize("cls", [SCRNN, FastSCRNN], ids=["reference", "fast"])
@pytest.mark.parametrize(
    "spatial_weights, reaches", [("left3x3", False), ("per_column", False), ("flatten", True)]
)
def test_history_in_co_attention_map_reaches_prediction_only_under_flatten(
    spatial_weights, reaches, cls
):
    """With W_za = W_ra = 0 the skeleton attention acts only through F_a(:, 1:T), the
    observed columns of the co-attention map. Changing its parameters changes alpha^e, and
    the prediction changes under "flatten" but not under the column-wise readings
    (item 8): in the reference, which computes every column, and in the fast model, which
    computes the last one only."""
    model = _model(_config(spatial_weights=spatial_weights), cls=cls)
    with torch.no_grad():
        model.cell.W_za.zero_()  # h_a no longer reaches the SA-GRU state
        model.cell.W_ra.zero_()
    F = _frames(model)
    before, rec_before = model.forward_pose(F, HORIZON, return_attention=True)
    with torch.no_grad():
        g = torch.Generator().manual_seed(5)
        sa = model.skeleton_attention
        sa.U_ef.add_(torch.randn(sa.U_ef.shape, generator=g, dtype=DTYPE))
        sa.w_e.add_(torch.randn(sa.w_e.shape, generator=g, dtype=DTYPE))
    after, rec_after = model.forward_pose(F, HORIZON, return_attention=True)
    assert (rec_after.alpha_skel - rec_before.alpha_skel).abs().max() > 1e-2
    if reaches:
        assert (after - before).abs().max() > 1e-6
    else:
        assert torch.equal(after, before)


# ------------------------------------------------------------ Eq. 21-22 and item 2


@pytest.mark.parametrize("reading", ["readout", "readout_split"])
def test_m_joint_is_the_pose_readout(reading):
    """m^joint = [M_1(:, end); ...; M_K(:, end)] = p_n (Eq. 12, 22; item 9): the gate's
    W_fm sees the read-out W_p h_n + b_p (not the second read-out of "readout_split")."""
    model = _model(_config(hidden_reading=reading))
    with _Capture(model.gate, arg=1) as m_joint, _Capture(model.readout, output=True) as p:
        model.forward_pose(_frames(model), HORIZON)
    assert len(m_joint.values) == len(p.values) == HORIZON
    for m, pose in zip(m_joint.values, p.values):
        assert torch.equal(m, pose)
    if reading == "readout_split":
        assert model.readout_out is not None
        with _Capture(model.readout_out, output=True) as q:
            model.forward_pose(_frames(model), 1)
        assert not torch.allclose(q.values[0], p.values[0])


@pytest.mark.parametrize("rho", [0.25, 1.0, 3.0])
def test_gamma_lies_in_its_range(rho):
    """gamma = exp(-rho (f_h - f_m)^2) with f_h - f_m in (-2, 2): gamma in (exp(-4 rho), 1]."""
    model = _model(_config(rho=rho))
    with torch.no_grad():  # spread the gate so the range is exercised, not just gamma ~ 1
        model.gate.W_fh.mul_(20.0)
        model.gate.W_fm.mul_(-20.0)
    _, record = model.forward_pose(_frames(model, scale=2.0), HORIZON, return_attention=True)
    gamma = record.gamma
    assert (gamma > math.exp(-4 * rho)).all() and (gamma <= 1).all()
    assert gamma.min() < math.exp(-rho)  # some |f_h - f_m| > 1 was reached
    # by hand: W_fh = 3 I, W_fm = -3 I, no biases, h^joint = m^joint = 1
    gate = model.gate
    with torch.no_grad():
        for W, b, s in ((gate.W_fh, gate.b_h, 3.0), (gate.W_fm, gate.b_m, -3.0)):
            W.copy_(s * torch.eye(model.d, dtype=DTYPE))
            b.zero_()
    ones = torch.ones(1, model.d, dtype=DTYPE)
    expected = math.exp(-rho * (2 * math.tanh(3.0)) ** 2)
    torch.testing.assert_close(gate(ones, ones), torch.full_like(ones, expected))
    with torch.no_grad():
        gate.W_fm.copy_(gate.W_fh)
    assert torch.equal(gate(ones, ones), torch.ones_like(ones))  # agreement: gamma = 1


@pytest.mark.parametrize("learnable", [False, True])
def test_rho_is_the_configured_value(learnable):
    """Eq. 22's rho starts at config.rho, fixed (exactly) or learned (a parameter)."""
    model = _model(_config(rho=0.3, rho_learnable=learnable))
    is_param = any(n == "gate.log_rho" for n, _ in model.named_parameters())
    assert is_param == learnable
    if learnable:  # a float32 log at build time, then .double(): float32 rounding
        assert model.gate.rho.item() == pytest.approx(0.3, rel=1e-7)
    else:
        assert model.gate.rho == 0.3


def test_literal_hidden_reading_has_pose_sized_state_and_bounded_output():
    """ "literal": H = d, no read-out; |x~| < 1 on every predicted dim (item 2 (b)), however
    large the input, since h, h^joint in (-1, 1) and gamma <= 1."""
    model = _model(_config(hidden_reading="literal", hidden_size=1024))
    assert model.H == model.d == 51
    assert isinstance(model.readout, torch.nn.Identity) and model.readout_out is None
    assert not any("readout" in n for n, _ in model.named_parameters())
    assert model.cell.W_zh.shape == (51, 51) and model.skeleton_attention.U_eh.shape[1] == 51
    F = _frames(model, scale=50.0)
    x = model.forward_pose(F, HORIZON)[0]
    varying = model.mapping.varying
    assert (x[..., varying].abs() < 1).all()
    assert torch.equal(x[..., ~varying], F[:, -1:, ~varying].expand(B, HORIZON, -1))
    residual = _model(_config(hidden_reading="literal", residual=True))
    assert (residual.forward_pose(F, HORIZON)[0][..., varying].abs() > 1).any()


# ------------------------------------------------------------ gradients


GRAD_CONFIGS = [
    {
        "hidden_reading": "readout_split",
        "rho_learnable": True,
        "skel_context_in_candidate": True,
        "joint_context_in_candidate": True,
        "joint_attn_bias": "per_joint",
    },
    {"encoder": "separate", "q0_policy": "carry"},
    {"hidden_reading": "literal"},
    {"spatial_weights": "left3x3", "spatial_weight_sharing": "per_joint"},
    {"spatial_weights": "per_column", "spatial_bias": "vector"},
    {"joint_order": "id", "revisit_readout": "mean"},
    *({"ablation": a} for a in ABLATIONS if a != "none"),
    {"ablation": "no-sca", "no_sca_reading": "uniform_attention"},
]


@pytest.mark.parametrize("switches", GRAD_CONFIGS, ids=str)
def test_every_parameter_receives_a_gradient(switches):
    """Every parameter of every config (default init) moves the prediction: no dead weights."""
    model = _model(_config(**switches))
    g = torch.Generator().manual_seed(2)
    x = model.forward_pose(_frames(model), HORIZON)[0]
    (x * torch.randn(x.shape, generator=g, dtype=DTYPE)).sum().backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert dead == []
    if switches.get("spatial_weight_sharing") == "per_joint":  # every joint's own cell
        assert all(cell.W_zq.grad.abs().sum() > 0 for cell in model.spatial_gru.cells)


def test_gradcheck_wrt_input():
    """float64 finite differences agree with autograd for the input frames."""
    model = _model(ModelConfig(hidden_size=4, n_observed=3, joint_order="id"))
    F = _frames(model)[:1, :3].clone().requires_grad_(True)  # [1, 3, 51]
    assert torch.autograd.gradcheck(lambda F: model.forward_pose(F, 2)[0], (F,), eps=1e-6)


# ------------------------------------------------------------ determinism and errors


def test_same_seed_builds_the_same_model():
    config = _config()
    a, b, c = _model(config, seed=3), _model(config, seed=3), _model(config, seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert sa.keys() == sb.keys() == sc.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    F = _frames(a)
    assert torch.equal(a.forward_pose(F, HORIZON)[0], b.forward_pose(F, HORIZON)[0])


def test_changed_observed_frame_count_raises_config_error():
    model = _model(_config())
    with pytest.raises(ConfigError, match="n_observed = 4"):
        model.forward_pose(torch.zeros(B, T + 1, model.d, dtype=DTYPE), HORIZON)
    with pytest.raises(ConfigError, match="got 3"):
        model(torch.zeros(B, T - 1, FRAME_DIM, dtype=DTYPE), HORIZON)


def test_joint_orders_are_the_reading_notes_lists():
    """Item 7, 1-based as printed there; the model walks them 0-based."""
    lists = {
        "id": list(range(1, 18)),
        "traveling": [9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1, 8, 9, 10, 11, 10, 9,
                      15, 16, 17, 16, 15, 9, 12, 13, 14, 13, 12, 9],
        "surrounding": [9, 15, 16, 17, 16, 15, 9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1,
                        8, 9, 12, 13, 14, 13, 12, 9, 10, 11, 10, 9],
        "traveling-as-printed": [9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1, 8, 9, 10, 11,
                                 10, 9, 15, 15, 17, 16, 15, 9, 12, 13, 14, 13, 12, 9],
    }  # fmt: skip
    for name, walk in lists.items():
        assert list(_model(_config(joint_order=name)).order) == [k - 1 for k in walk]


@pytest.mark.parametrize(
    "switches, constant",
    [
        ({}, [7, 8, 16, 17, 37, 38, 46, 47]),  # y, z of paper joints 3, 6, 13, 16 (item 1)
        ({"root_channels": "zero"}, [0, 1, 2, 7, 8, 16, 17, 37, 38, 46, 47]),
        ({"mask_constant_dims": False}, []),
    ],
    ids=["paper17", "zero-root", "unmasked"],
)
def test_constant_dims_are_held_at_the_last_observed_frame(switches, constant):
    """The dims that never move (item 1) are not predicted: they repeat x_T exactly."""
    model = _model(_config(**switches))
    assert torch.nonzero(~model.mapping.varying).flatten().tolist() == constant
    F = _frames(model)
    x = model.forward_pose(F, HORIZON)[0]
    assert torch.equal(x[..., constant], F[:, -1:, constant].expand(B, HORIZON, -1))
    moving = model.mapping.varying
    assert (x[..., moving] != F[:, -1:, moving]).all()


# ------------------------------------------------------------ training smoke test


def _synthetic_batch(n_windows: int = 4, horizon: int = HORIZON):
    """Windows of T + horizon frames of synthetic walking at 25 Hz, z-scored per dim
    (std < 1e-4 -> 1, as the normalisation of the reading notes)."""
    frames = generate_recording("walking", 1, 1, seed=0, n_frames=200)[::2]  # [100, 99]
    std = frames.std(0)
    z = (frames - frames.mean(0)) / np.where(std < 1e-4, 1.0, std)
    length = T + horizon
    starts = np.linspace(0, len(z) - length, n_windows).astype(int)
    windows = torch.as_tensor(np.stack([z[s : s + length] for s in starts]), dtype=torch.float32)
    return windows[:, :T], windows[:, T:]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("ablation", ABLATIONS)
def test_adam_steps_reduce_the_mse(ablation, order):
    observed, future = _synthetic_batch()
    model = _model(_config(ablation=ablation, joint_order=order), dtype=torch.float32)
    cols = model.mapping.loss_columns

    def loss() -> torch.Tensor:
        return mse(model(observed, HORIZON)[..., cols], future[..., cols])

    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = loss()
    for _ in range(8):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    with torch.no_grad():
        last = loss()
    assert last < 0.9 * first.detach()


def test_inference_reuses_stacked_weights_only_while_they_are_unchanged():
    """The fast model's no-grad path caches its stacked weights (e.g. [W_zh; W_rh; U_eh]);
    an in-place update of one (an optimiser step, load_state_dict) must not be served from
    a stale copy."""
    model = FastSCRNN(ModelConfig(hidden_size=8, n_observed=6)).eval()
    x = torch.randn(2, 6, 99, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        before = model(x, 3)
        model.skeleton_attention.U_eh.add_(0.5)
        after = model(x, 3)
    fresh = FastSCRNN(ModelConfig(hidden_size=8, n_observed=6)).eval()
    fresh.load_state_dict(model.state_dict())
    with torch.no_grad():
        assert not torch.equal(before, after)
        assert torch.equal(after, fresh(x, 3))
        assert torch.equal(after, model(x, 3))  # and the cache gives the same again
