"""Tests of scrnn_lite.baselines: the predictor interface, hand-worked special cases, loop
oracles written from the docstrings' equations, teacher forcing, gradients, a training
smoke test and the parameter counts (reading notes, item 13)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from data_tools import protocol
from scrnn_lite import config as config_module
from scrnn_lite.baselines import ERD, LSTM3LR, MHU, ResGRU, ZeroVelocity
from scrnn_lite.config import model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.mapping import default_used_dims
from scrnn_lite.registry import REFERENCE

T = 8  # observed frames (small: the tests are about structure, not the paper's T = 50)
B = 3
H = 16
TRAINABLE = ("resgru", "erd", "lstm3lr", "mhu")
RECURRENT_SMALL = {  # small sizes for every trainable model
    "resgru": {},
    "erd": {"erd_encoder_sizes": (40, 36), "erd_decoder_sizes": (44, 48)},
    "lstm3lr": {},
    "mhu": {},
}


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors gain nothing from threads, and a busy machine makes them slow."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _frames(batch: int, n: int, seed: int, dtype=torch.float32) -> torch.Tensor:
    """Random-walk normalised frames [B, n, 99]: every dim moves, the dropped ones too,
    so that a fill of the wrong value shows."""
    g = _gen(seed)
    start = torch.randn(batch, 1, 99, generator=g, dtype=torch.float64)
    steps = 0.2 * torch.randn(batch, n - 1, 99, generator=g, dtype=torch.float64)
    return torch.cat([start, start + steps.cumsum(1)], 1).to(dtype)


def _build(name: str, seed: int = 0, dtype=torch.float32, used_dims=None, **overrides):
    """A model with small sizes and weights drawn from ``seed`` (global RNG left as is)."""
    untrained = ("zero-velocity", "damped-velocity")
    sizes = {} if name in untrained else {"hidden_size": H, **RECURRENT_SMALL[name]}
    cfg = model_config(name, n_observed=T, **{**sizes, **overrides})
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = MODELS[name](cfg, used_dims)
    return model.to(dtype)


def _n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# ---------------------------------------------------------------- interface


MODELS = {name: cls for name, cls in REFERENCE.items() if name != "scrnn"}


def test_models_dict_covers_every_baseline_name():
    assert set(MODELS) == set(config_module.MODELS) - {"scrnn"}
    assert MODELS["resgru"] is ResGRU and MODELS["zero-velocity"] is ZeroVelocity
    assert MODELS["erd"] is ERD and MODELS["lstm3lr"] is LSTM3LR and MODELS["mhu"] is MHU


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("horizon", [1, 4, 10])
def test_output_shape_and_record(name, horizon):
    model = _build(name)
    observed = _frames(B, T, seed=1)
    out, record = model(observed, horizon, return_attention=True)
    assert out.shape == (B, horizon, 99) and out.dtype == observed.dtype
    assert torch.equal(model(observed, horizon), out)  # deterministic, same with no record
    assert model.mapping.dim == 54 and model.config.joint_set == "all_varying"
    if name == "mhu":
        alpha = record.alpha_skel
        assert alpha.shape == (B, horizon, T)
        torch.testing.assert_close(alpha.sum(-1), torch.ones(B, horizon))
    else:
        assert record is None


def test_config_of_another_model_is_refused():
    with pytest.raises(ConfigError, match="'erd'"):
        ResGRU(model_config("erd", hidden_size=H))


def test_bad_inputs_are_refused():
    model = _build("resgru")
    with pytest.raises(ConfigError, match="at least 2 observed"):
        model(_frames(B, 1, seed=0), 3)
    with pytest.raises(ConfigError, match="horizon"):
        model(_frames(B, T, seed=0), 0)
    with pytest.raises(ConfigError, match="teacher"):
        model(_frames(B, T, seed=0), 5, teacher=_frames(B, 3, seed=0))
    with pytest.raises(ConfigError, match="residual"):
        _build("mhu", residual=True)


# ---------------------------------------------------------------- zero velocity


@pytest.mark.parametrize("fill", ["last_observed", "train_mean"])
def test_zero_velocity_equals_protocol(fill):
    model = _build("zero-velocity", dropped_dims_fill=fill)
    assert _n_params(model) == 0
    observed = _frames(B, T, seed=2, dtype=torch.float64)
    with torch.no_grad():
        out = model(observed, 7)
    np.testing.assert_array_equal(out.numpy(), protocol.zero_velocity(observed.numpy(), 7))
    # with gradients: d sum(out) / d observed is the horizon on the last frame, else 0
    observed.requires_grad_(True)
    model(observed, 7).sum().backward()
    expected = torch.zeros_like(observed)
    expected[:, -1] = 7.0
    assert torch.equal(observed.grad, expected)
    # one observed frame is enough for it
    assert torch.equal(model(observed[:, :1], 2), observed[:, :1].expand(B, 2, 99))


# ---------------------------------------------------------------- Res-GRU


@pytest.mark.parametrize("fill", ["last_observed", "train_mean"])
def test_resgru_with_zero_readout_is_zero_velocity(fill):
    model = _build("resgru", dropped_dims_fill=fill)
    with torch.no_grad():
        model.readout.weight.zero_()
        model.readout.bias.zero_()
    observed = _frames(B, T, seed=3)
    out = model(observed, 6)
    used = torch.as_tensor(default_used_dims())
    dropped = torch.as_tensor(sorted(set(range(99)) - set(default_used_dims().tolist())))
    last = observed[:, -1:].expand(B, 6, 99)
    # x~_n = x~_{n-1} + 0 h_n + 0 = x_T exactly on the model dims
    assert torch.equal(out[..., used], last[..., used])
    if fill == "last_observed":
        assert torch.equal(out, torch.as_tensor(protocol.zero_velocity(observed.numpy(), 6)))
    else:
        assert torch.equal(out[..., dropped], torch.zeros(B, 6, len(dropped)))


def _resgru_oracle(model: ResGRU, observed: torch.Tensor, horizon: int) -> torch.Tensor:
    """Martinez et al.'s loop with one GRUCell: encoder over x_1..x_{T-1}, the decoder
    from x_T, x~_n = x~_{n-1} + W h_n + b, constant dims put back before the feedback."""
    cell = nn.GRUCell(model.d, model.H).to(observed.dtype)
    for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
        getattr(cell, name).data.copy_(getattr(model.gru, f"{name}_l0"))
    varying = model.mapping.varying  # [d]
    x = observed[..., model.mapping.columns]  # [B, T, d]
    h = x.new_zeros(x.shape[0], model.H)
    for t in range(x.shape[1] - 1):
        h = cell(x[:, t], h)
    x_prev, out = x[:, -1], []
    for _ in range(horizon):
        h = cell(x_prev, h)
        x_prev = torch.where(varying, x_prev + model.readout(h), x[:, -1])
        out.append(x_prev)
    return torch.stack(out, 1)


@pytest.mark.parametrize("joint_set", ["all_varying", "paper17"])
@torch.no_grad()
def test_resgru_matches_grucell_loop(joint_set):
    # paper17 has 8 always-zero hinge components among its 51 columns: the loop holds them
    model = _build("resgru", dtype=torch.float64, joint_set=joint_set, joint_order="id")
    assert int((~model.mapping.varying).sum()) == (8 if joint_set == "paper17" else 0)
    observed = _frames(B, T, seed=4, dtype=torch.float64)
    out = model(observed, 5)
    expected = _resgru_oracle(model, observed, 5)
    torch.testing.assert_close(out[..., model.mapping.columns], expected, rtol=0, atol=1e-12)


def test_resgru_parameter_count_at_paper_size():
    model = MODELS["resgru"](model_config("resgru"))  # H = 1024, d = 54
    d, Hs = 54, 1024
    assert model.mapping.dim == d and model.H == Hs
    assert _n_params(model) == 3 * (d * Hs + Hs * Hs + 2 * Hs) + Hs * d + d


def test_constant_model_dims_are_held_through_the_rollout():
    # paper17 has 8 always-zero hinge components among its 51 columns: they must stay at
    # their last observed value in every frame, even though the read-out predicts them
    model = _build("resgru", joint_set="paper17", joint_order="id")
    observed = _frames(B, T, seed=5)
    out = model(observed, 6)
    mapping = model.mapping
    held = mapping.columns[~mapping.varying]
    assert len(held) == 8
    assert torch.equal(out[..., held], observed[:, -1:, held].expand(B, 6, 8))
    moving = mapping.columns[mapping.varying]
    assert (out[..., moving] - observed[:, -1:, moving]).abs().min() > 0


# ---------------------------------------------------------------- ERD and LSTM-3LR


def _lstm_cells(lstm: nn.LSTM) -> list[nn.LSTMCell]:
    """One LSTMCell per layer of ``lstm``, with its weights."""
    cells = []
    for k in range(lstm.num_layers):
        cell = nn.LSTMCell(lstm.input_size if k == 0 else lstm.hidden_size, lstm.hidden_size)
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(cell, name).data = getattr(lstm, f"{name}_l{k}").data.clone()
        cells.append(cell)
    return cells


def _erd_step(model: ERD, cells, state, x):
    """ERD's docstring, one frame: encoder MLP, stacked LSTMs, decoder MLP."""
    u = model.encoder(x)
    for k, cell in enumerate(cells):
        state[k] = cell(u, state[k])
        u = state[k][0]
    return model.decoder(u)


def _lstm3lr_step(model: LSTM3LR, cells, state, x):
    """LSTM-3LR's docstring, one frame: input skips into layers 2..L, all layers read out."""
    hs = []
    for k, cell in enumerate(cells):
        inp = x if k == 0 else torch.cat([x, hs[-1]], -1)
        state[k] = cell(inp, state[k])
        hs.append(state[k][0])
    return model.readout(torch.cat(hs, -1))


def _rollout_oracle(step, model, cells, observed, horizon, teacher=None):
    """Encoder over x_1..x_{T-1}, decoder from x_T; teacher frames fed back if given."""
    x = observed[..., default_used_dims()]
    zeros = x.new_zeros(x.shape[0], model.H)
    state = [(zeros, zeros) for _ in cells]
    for t in range(x.shape[1] - 1):
        step(model, cells, state, x[:, t])
    x_prev, out = x[:, -1], []
    for n in range(horizon):
        x_n = step(model, cells, state, x_prev)
        out.append(x_n)
        x_prev = x_n if teacher is None else teacher[:, n, default_used_dims()]
    return torch.stack(out, 1)


@pytest.mark.parametrize("feed", ["prediction", "ground_truth"])
@torch.no_grad()
def test_erd_matches_loop_oracle(feed):
    model = _build("erd", dtype=torch.float64, decoder_feed=feed)
    cells = [c.double() for c in _lstm_cells(model.lstm)]
    assert len(cells) == 2 and cells[0].input_size == 36
    observed = _frames(B, T, seed=6, dtype=torch.float64)
    teacher = _frames(B, 5, seed=7, dtype=torch.float64) if feed == "ground_truth" else None
    out = model(observed, 5, teacher=teacher)
    expected = _rollout_oracle(_erd_step, model, cells, observed, 5, teacher)
    torch.testing.assert_close(out[..., default_used_dims()], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("feed", ["prediction", "ground_truth"])
@torch.no_grad()
def test_lstm3lr_matches_loop_oracle(feed):
    model = _build("lstm3lr", dtype=torch.float64, decoder_feed=feed)
    cells = [c.double() for layer in model.layers for c in _lstm_cells(layer)]
    assert len(cells) == 3
    observed = _frames(B, T, seed=8, dtype=torch.float64)
    teacher = _frames(B, 5, seed=9, dtype=torch.float64) if feed == "ground_truth" else None
    out = model(observed, 5, teacher=teacher)
    expected = _rollout_oracle(_lstm3lr_step, model, cells, observed, 5, teacher)
    torch.testing.assert_close(out[..., default_used_dims()], expected, rtol=0, atol=1e-12)


def test_erd_and_lstm3lr_parameter_counts():
    d, h = 54, H
    lstm = lambda n_in: 4 * (n_in * h + h * h + 2 * h)  # noqa: E731
    erd = MODELS["erd"](model_config("erd", hidden_size=h))  # FC 500, 500 / 500, 100
    assert erd.config.num_layers == 2
    expected = (d * 500 + 500) + (500 * 500 + 500) + lstm(500) + lstm(h)
    expected += (h * 500 + 500) + (500 * 100 + 100) + (100 * d + d)
    assert _n_params(erd) == expected
    lstm3lr = MODELS["lstm3lr"](model_config("lstm3lr", hidden_size=h))
    assert lstm3lr.config.num_layers == 3
    assert _n_params(lstm3lr) == lstm(d) + 2 * lstm(d + h) + (3 * h * d + d)


# ---------------------------------------------------------------- MHU


def _mhu_oracle(model: MHU, observed: torch.Tensor, horizon: int):
    """MHU's docstring frame by frame, the attention written out per observed frame j."""
    att, cell = model.skeleton_attention, model.cell
    x = observed[..., default_used_dims()]  # [B, T, d]
    n_obs = x.shape[1]

    def context(h):  # Eq. 5-7 with the query h_{n-1}
        beta = torch.stack(
            [
                torch.tanh(h @ att.U_eh.T + x[:, j] @ att.U_ef.T + att.b_e) @ att.w_e
                for j in range(n_obs)
            ],
            1,
        )  # [B, T]
        alpha = torch.softmax(beta / model.config.tau_skel, -1)
        return alpha, sum(alpha[:, j, None] * x[:, j] for j in range(n_obs)) / n_obs

    h = x.new_zeros(x.shape[0], model.H)
    for t in range(n_obs - 1):  # tied encoder with the context
        h = cell(x[:, t], h, context(h)[1])
    x_prev, out, alphas = x[:, -1], [], []
    for _ in range(horizon):
        alpha, h_a = context(h)
        h = cell(x_prev, h, h_a)
        g = torch.sigmoid(model.W_g(torch.cat([h, h_a, x_prev], -1)))
        x_prev = g * model.W_o(torch.cat([h, h_a], -1)) + (1 - g) * x_prev
        out.append(x_prev)
        alphas.append(alpha)
    return torch.stack(out, 1), torch.stack(alphas, 1)


@torch.no_grad()
def test_mhu_matches_loop_oracle():
    model = _build("mhu", dtype=torch.float64, tau_skel=0.5)
    observed = _frames(B, T, seed=20, dtype=torch.float64)
    out, record = model(observed, 5, return_attention=True)
    expected, alpha = _mhu_oracle(model, observed, 5)
    torch.testing.assert_close(out[..., default_used_dims()], expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(record.alpha_skel, alpha, rtol=0, atol=1e-12)


def test_mhu_closed_carry_gate_reproduces_the_previous_frame():
    model = _build("mhu")
    with torch.no_grad():
        model.W_g.bias.fill_(-1e4)  # g = sigmoid(-1e4) = 0 exactly in float32
    observed = _frames(B, T, seed=10)
    out = model(observed, 6)
    # x~_n = 0 * (...) + 1 * x~_{n-1} = x_T for every n: zero velocity, bit for bit
    assert torch.equal(out, torch.as_tensor(protocol.zero_velocity(observed.numpy(), 6)))
    # teacher-forced, x~_{n-1} is the ground truth: the output is the teacher one frame late
    forced = _build("mhu", decoder_feed="ground_truth")
    forced.load_state_dict(model.state_dict())
    teacher = _frames(B, 6, seed=19)
    out = forced(observed, 6, teacher=teacher)
    used = default_used_dims()
    assert torch.equal(out[:, 0], observed[:, -1])
    assert torch.equal(out[:, 1:, used], teacher[:, :5, used])


def test_mhu_open_carry_gate_gives_the_readout():
    model = _build("mhu")
    c = torch.linspace(-1.0, 1.0, model.d)
    with torch.no_grad():
        model.W_g.bias.fill_(1e4)  # g = 1
        model.W_o.weight.zero_()
        model.W_o.bias.copy_(c)  # W_o [h_n; h_a] + b_o = c
    observed = _frames(B, T, seed=11)
    out = model(observed, 4)
    assert torch.equal(out[..., default_used_dims()], c.expand(B, 4, model.d))


def test_mhu_parameter_count():
    model = _build("mhu")
    d, h = 54, H
    sagru = (3 * h * d + 3 * h) + 3 * h * h + 2 * h * d  # W_*x, b_*, W_*h, W_za, W_ra
    attention = d * h + d * d + 2 * d  # U_eh, U_ef, b_e, w_e (a_e = d)
    highway = ((h + d) * d + d) + ((h + 2 * d) * d + d)  # W_o, W_g
    assert _n_params(model) == sagru + attention + highway


def test_mhu_separate_encoder_is_an_independent_cell():
    tied = _build("mhu", seed=3)
    separate = _build("mhu", seed=3, encoder="separate")
    assert separate.encoder_cell is not None and not hasattr(separate.encoder_cell, "W_za")
    # copying the decoder cell's gate weights into the separate encoder and dropping the
    # context gives the "tied_no_context" encoder
    no_context = _build("mhu", seed=3, encoder="tied_no_context")
    no_context.load_state_dict(tied.state_dict())
    separate.load_state_dict(
        {**tied.state_dict(), **{f"encoder_cell.{k}": v for k, v in _plain(tied).items()}}
    )
    observed = _frames(B, T, seed=12)
    with torch.no_grad():
        torch.testing.assert_close(separate(observed, 3), no_context(observed, 3))
        assert not torch.allclose(tied(observed, 3), no_context(observed, 3))


def _plain(model: MHU) -> dict[str, torch.Tensor]:
    """The decoder cell's weights without the context terms."""
    return {k: v for k, v in model.cell.state_dict().items() if k not in ("W_za", "W_ra")}


# ---------------------------------------------------------------- teacher forcing


@pytest.mark.parametrize("name", TRAINABLE)
def test_teacher_forcing_follows_decoder_feed(name):
    observed = _frames(B, T, seed=13)
    teacher = _frames(B, 5, seed=14)
    with torch.no_grad():
        sampled = _build(name, decoder_feed="prediction")
        assert torch.equal(sampled(observed, 5, teacher=teacher), sampled(observed, 5))

        forced = _build(name, decoder_feed="ground_truth")
        free = forced(observed, 5)
        out = forced(observed, 5, teacher=teacher)
        # the first frame comes from x_T either way; later ones from the teacher's frames
        torch.testing.assert_close(out[:, 0], free[:, 0])
        assert (out[:, 1:] - free[:, 1:]).abs().amax(-1).min() > 1e-4
        # the last teacher frame is never an input
        changed = teacher.clone()
        changed[:, -1] += 1.0
        torch.testing.assert_close(forced(observed, 5, teacher=changed), out)
        # fed its own predictions as teacher, it reproduces its free rollout
        torch.testing.assert_close(forced(observed, 5, teacher=free), free)


@pytest.mark.parametrize("name", ["resgru", "erd", "lstm3lr"])
def test_one_pass_teacher_forcing_equals_the_loop(name):
    observed = _frames(B, T, seed=15, dtype=torch.float64)
    teacher = _frames(B, 6, seed=16, dtype=torch.float64)
    model = _build(name, dtype=torch.float64, decoder_feed="ground_truth")
    F, F_teacher = model.mapping.select(observed), model.mapping.select(teacher)
    with torch.no_grad():
        one_pass, _ = model.forward_pose(F, 6, F_teacher)
        torch.testing.assert_close(one_pass, model.roll_out(F, 6, F_teacher))


# ---------------------------------------------------------------- training


@pytest.mark.parametrize("name", TRAINABLE)
def test_every_parameter_receives_gradient(name):
    model = _build(name)
    observed, future = _frames(B, T + 4, seed=17).split([T, 4], dim=1)
    out = model(observed, 4, teacher=future)
    ((out - future) ** 2).mean().backward()
    for pname, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, pname


@pytest.mark.parametrize("name", TRAINABLE)
def test_a_few_adam_steps_reduce_the_mse(name):
    model = _build(name, hidden_size=32)
    observed, future = _frames(8, T + 5, seed=18).split([T, 5], dim=1)
    used = default_used_dims()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)

    def loss() -> torch.Tensor:
        out = model(observed, 5, teacher=future)
        return ((out - future)[..., used] ** 2).mean()

    first = loss().item()
    for _ in range(25):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    assert loss().item() < 0.7 * first


def test_damped_velocity_model_is_the_protocol_predictor():
    """The model (normalised frames, torch) and the protocol's numpy predictor (raw
    frames) give the same future: the rule is linear, so normalising commutes with it."""
    from data_tools import protocol

    observed = _frames(B, T, seed=4).double()
    ours = _build("damped-velocity", dtype=torch.float64)(observed, 7)
    theirs = protocol.damped_velocity(observed.numpy(), 7)
    np.testing.assert_allclose(ours.numpy(), theirs, atol=1e-12, rtol=0)
