"""The training walk in C (scrnn_lite.fast.native_train) against the PyTorch walk: states
and every gradient, the numerical gradient, and the checks that decide when it is used."""

from __future__ import annotations

import platform
import shutil

import pytest
import torch

from data_tools.skeleton import joint_order
from scrnn_lite.fast import native_train
from scrnn_lite.fast.walk import FlatWalk

needs_compiler = pytest.mark.skipif(
    shutil.which("cc") is None, reason="no C compiler `cc` on this machine"
)
# PyTorch's x86 Linux wheels carry MKL and export its sgemm_ and dgemm_
on_x86_linux = platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64")


def _inputs(B, K, n, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)

    def draw(*shape, scale=1.0):
        return (torch.randn(*shape, generator=g, dtype=torch.float64) * scale).to(dtype)

    return [
        draw(B, K, 2 * n),
        draw(B, K, n),
        draw(B, n, scale=0.5),
        draw(n, 2 * n, scale=n**-0.5),
        draw(n, n, scale=n**-0.5),
    ]


def _states_and_grads(args, order, g_out):
    leaves = [a.clone().requires_grad_() for a in args]
    states = FlatWalk.apply(*leaves, order)
    return states.detach(), torch.autograd.grad(states, leaves, g_out)


def _counting(monkeypatch):
    """Counts the calls of the C forward and backward."""
    calls = {"forward": 0, "backward": 0}
    for name in calls:
        original = getattr(native_train, name)

        def counted(*a, _name=name, _original=original):
            calls[_name] += 1
            return _original(*a)

        monkeypatch.setattr(native_train, name, counted)
    return calls


@needs_compiler
@pytest.mark.skipif(not on_x86_linux, reason="PyTorch's BLAS symbols checked on x86 Linux")
def test_status_is_on_for_both_dtypes():
    assert native_train.status().startswith("on: float32, float64, through PyTorch's ?gemm_")


@needs_compiler
@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-12), (torch.float32, 1e-5)])
@pytest.mark.parametrize("B", [1, 5])
# a column's 3, a small state, and the default 3 (50 + 1)
@pytest.mark.parametrize("n", [3, 18, 153])
def test_c_training_walk_equals_the_torch_walk(monkeypatch, dtype, tol, B, n):
    K = 17
    args = _inputs(B, K, n, dtype)
    order = torch.as_tensor(joint_order("traveling", K))
    if not native_train.usable(*args):
        pytest.skip(native_train.status())
    g_out = torch.randn(len(order), B, n, generator=torch.Generator().manual_seed(1))
    g_out = g_out.to(dtype)
    calls = _counting(monkeypatch)
    got, got_grads = _states_and_grads(args, order, g_out)
    assert calls == {"forward": 1, "backward": 1}  # the C walk did run
    with monkeypatch.context() as mp:
        mp.setenv("SCRNN_NATIVE", "off")
        expected, expected_grads = _states_and_grads(args, order, g_out)
    assert calls == {"forward": 1, "backward": 1}  # and this time it did not
    torch.testing.assert_close(got, expected, atol=tol, rtol=tol)
    names = ("pre_zr", "pre_c", "Q0", "W_q", "W_c")
    for name, a, b in zip(names, got_grads, expected_grads):
        torch.testing.assert_close(a, b, atol=tol, rtol=tol, msg=lambda m, n=name: f"{n}: {m}")


@needs_compiler
def test_c_training_walk_passes_gradcheck():
    args = [a.requires_grad_() for a in _inputs(2, 4, 5, torch.float64, seed=3)]
    if not native_train.usable(*args):
        pytest.skip(native_train.status())
    order = torch.tensor([2, 0, 3, 0, 1])  # a joint visited twice: its gradients add up
    assert torch.autograd.gradcheck(lambda *a: FlatWalk.apply(*a, order), args)


@needs_compiler
def test_an_order_outside_the_joints_is_refused():
    args = _inputs(2, 4, 5, torch.float64)
    if not native_train.usable(*args):
        pytest.skip(native_train.status())
    with pytest.raises(IndexError, match=r"outside 0\.\.3"):
        native_train.forward(*args, torch.tensor([0, 4]))


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv("SCRNN_NATIVE", "off")
    assert not native_train.usable(*_inputs(2, 4, 5, torch.float64))
    assert native_train.status() == "off: no C walk (off: SCRNN_NATIVE=off)"


def test_mixed_dtypes_and_integer_tensors_stay_in_torch():
    args = _inputs(2, 4, 5, torch.float64)
    assert not native_train.usable(*args[:4], args[4].float())
    assert not native_train.usable(*(a.long() for a in args))


@needs_compiler
def test_a_blas_that_gets_the_product_wrong_is_not_trusted(monkeypatch):
    lib = native_train.native.library()
    if lib is None or not native_train._gemm_pointers()[0]:
        pytest.skip(native_train.status())
    real = native_train.forward

    def wrong(*args):
        states, ZR, C = real(*args)
        return states + 1e-3, ZR, C

    monkeypatch.setattr(native_train, "forward", wrong)
    native_train._checked.cache_clear()
    try:
        assert not native_train._checked(lib, torch.float64)
        assert "did not compute a product correctly" in native_train.status()
        assert not native_train.usable(*_inputs(2, 4, 5, torch.float64))
    finally:
        native_train._checked.cache_clear()  # the next caller checks the real one again
