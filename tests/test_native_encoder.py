"""SC-RNN's encoder in C (scrnn_lite.fast.native_encoder) against the PyTorch encoder of
the same fast model: the encoded state and every parameter's gradient, for the switches
the encoder meets, and the numerical gradient."""

from __future__ import annotations

import shutil

import pytest
import torch

from scrnn_lite.config import model_config
from scrnn_lite.fast import native_encoder, native_train
from scrnn_lite.registry import build_model

needs_compiler = pytest.mark.skipif(
    shutil.which("cc") is None, reason="no C compiler `cc` on this machine"
)

ENCODER_SWITCHES = [
    {},
    {"skel_context_in_candidate": True},
    {"tau_skel": 0.5, "skel_context_norm": "none"},
    {"skel_attn_dim": 5},
    {"action_one_hot": True},
]


def _encoded_and_grads(model, F, label):
    """The encoder's last state through the model's own path, and its parameters' grads."""
    model.zero_grad(set_to_none=True)
    W = model.stacked()
    sa = model.skeleton_attention
    keys2 = torch.nn.functional.linear(F, 2 * sa.U_ef, 2 * sa.b_e)
    h = model._encode(F, keys2, W, label)
    (h * torch.linspace(-1, 1, h.shape[-1], dtype=h.dtype)).sum().backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    return h.detach(), grads


@needs_compiler
@pytest.mark.parametrize("switches", ENCODER_SWITCHES, ids=lambda s: str(s) or "defaults")
@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-12), (torch.float32, 2e-5)])
def test_c_encoder_equals_the_torch_encoder(monkeypatch, switches, dtype, tol):
    torch.manual_seed(0)
    model = build_model(model_config("scrnn", hidden_size=12, n_observed=6, **switches))
    model = model.to(dtype).train()
    F = (torch.randn(3, 6, model.d, dtype=dtype) * 0.3).cumsum(1)
    label = torch.eye(15, dtype=dtype)[[0, 4, 9]] if switches.get("action_one_hot") else None
    if not native_encoder.usable(F):
        pytest.skip(native_train.status())
    calls = []
    real = native_encoder.Encoder.forward
    monkeypatch.setattr(
        native_encoder.Encoder, "forward", staticmethod(lambda *a: calls.append(1) or real(*a))
    )
    got, got_grads = _encoded_and_grads(model, F, label)
    assert calls == [1]  # the C encoder ran
    monkeypatch.setattr(native_encoder, "usable", lambda *t: False)
    expected, expected_grads = _encoded_and_grads(model, F, label)
    assert calls == [1]  # and this time the PyTorch one
    torch.testing.assert_close(got, expected, atol=tol, rtol=tol)
    assert got_grads.keys() == expected_grads.keys()
    for name in expected_grads:
        torch.testing.assert_close(got_grads[name], expected_grads[name], atol=tol, rtol=tol,
                                   msg=lambda m, n=name: f"{n}: {m}")  # fmt: skip


@needs_compiler
@pytest.mark.parametrize("G_over_H", [2, 3])
def test_c_encoder_passes_gradcheck(G_over_H):
    g = torch.Generator().manual_seed(G_over_H)
    B, S, T, H, A, d = 2, 3, 4, 3, 2, 5

    def draw(*shape, scale=0.5):
        return (torch.randn(*shape, generator=g, dtype=torch.float64) * scale).requires_grad_()

    args = [draw(B, S, 3 * H), draw(B, T, A), draw(B, T, d), draw(2 * H + A, H),
            draw(G_over_H * H, d), draw(H, H), draw(A)]  # fmt: skip
    if not native_encoder.usable(*args):
        pytest.skip(native_train.status())
    assert torch.autograd.gradcheck(
        lambda *a: native_encoder.Encoder.apply(*a, 1 / 0.7, 1 / T), args
    )


@needs_compiler
def test_without_gradients_the_c_encoder_gives_the_same_state():
    torch.manual_seed(1)
    model = build_model(model_config("scrnn", hidden_size=12, n_observed=6)).double()
    x = (torch.randn(2, 6, 99, dtype=torch.float64) * 0.1).cumsum(1)
    if not native_encoder.usable(x):
        pytest.skip(native_train.status())
    with torch.no_grad():  # keeps one step's attention at a time
        inferred = model(x, 3)
    torch.testing.assert_close(model(x, 3).detach(), inferred, atol=1e-12, rtol=1e-12)
