"""The C walk (scrnn_lite.fast.native) against the PyTorch walk, and its fallbacks."""

from __future__ import annotations

import shutil

import pytest
import torch

from data_tools.skeleton import joint_order
from scrnn_lite.config import ModelConfig
from scrnn_lite.fast import FastSCRNN as SCRNN
from scrnn_lite.fast import native
from scrnn_lite.fast.walk import flat_walk

needs_compiler = pytest.mark.skipif(
    shutil.which("cc") is None, reason="no C compiler `cc` on this machine"
)


def _walk_inputs(B, K, n, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)

    def draw(*shape, scale=1.0):
        return torch.randn(*shape, generator=g, dtype=dtype) * scale

    return (
        draw(B, K, 2 * n),
        draw(B, K, n),
        draw(B, n, scale=0.5),
        draw(n, 2 * n, scale=n**-0.5),
        draw(n, n, scale=n**-0.5),
    )


def _torch_walk(*args):
    """The PyTorch loop of :func:`flat_walk`, with the C walk switched off."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCRNN_NATIVE", "off")
        return flat_walk(*args)


@needs_compiler
@pytest.mark.parametrize("order_name", ["traveling", "id", "surrounding"])
@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-12), (torch.float32, 1e-5)])
# state sizes on both sides of the kernel's 32-wide blocks, up to the default 3 (50 + 1)
@pytest.mark.parametrize("n", [3, 18, 31, 32, 33, 64, 153])
def test_c_walk_equals_the_torch_walk(order_name, B, dtype, tol, n):
    K = 17
    args = _walk_inputs(B, K, n, dtype)
    order = torch.as_tensor(joint_order(order_name, K))
    with torch.no_grad():
        assert native.library() is not None
        got = native.walk(*args, order)
        expected = _torch_walk(*args, order)
    assert got.shape == (len(order), B, n)
    torch.testing.assert_close(got, expected, atol=tol, rtol=tol)


@needs_compiler
def test_flat_walk_takes_the_c_walk_only_where_it_applies(monkeypatch):
    """Small batches without autograd go to C; a gradient or a large batch stay in torch."""
    calls = []
    real = native.walk
    monkeypatch.setattr(native, "walk", lambda *a: calls.append(a[0].shape[0]) or real(*a))
    order = torch.as_tensor(joint_order("traveling", 17))
    small = _walk_inputs(1, 17, 12, torch.float64)
    large = _walk_inputs(native.MAX_WORK // 12**2 + 1, 17, 12, torch.float64)
    with torch.no_grad():
        flat_walk(*small, order)
        flat_walk(*large, order)
    W = small[3].clone().requires_grad_()
    flat_walk(*small[:3], W, small[4], order).sum().backward()
    assert calls == [1]
    assert W.grad is not None


@needs_compiler
@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-12), (torch.float32, 1e-5)])
@pytest.mark.parametrize("reading", ["flatten", "left3x3"])
def test_model_predicts_the_same_with_and_without_the_c_walk(monkeypatch, dtype, tol, reading):
    model = SCRNN(ModelConfig(hidden_size=16, n_observed=12, spatial_weights=reading))
    model = model.to(dtype).eval()
    x = torch.randn(2, 12, 99, dtype=dtype, generator=torch.Generator().manual_seed(3))
    calls = []
    real = native.walk
    monkeypatch.setattr(native, "walk", lambda *a: calls.append(1) or real(*a))
    with torch.no_grad():
        with_c = model(x, 5)
        monkeypatch.setenv("SCRNN_NATIVE", "off")
        without = model(x, 5)
    assert len(calls) == 5  # one walk per predicted frame went to C
    torch.testing.assert_close(with_c, without, atol=tol, rtol=tol)


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv("SCRNN_NATIVE", "off")
    assert native.library() is None
    assert native.status() == "off: SCRNN_NATIVE=off"
    assert not native.usable(*_walk_inputs(1, 17, 12, torch.float32))


def test_no_compiler_falls_back_to_torch(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert native.library() is None
    assert "no C compiler" in native.status() and "no-such-cc" in native.status()
    model = SCRNN(ModelConfig(hidden_size=8, n_observed=4)).eval()
    with torch.no_grad():
        assert torch.isfinite(model(torch.zeros(1, 4, 99), 2)).all()


def test_failing_compiler_is_reported_with_its_command(monkeypatch, tmp_path, isolated_cache):
    cc = tmp_path / "broken-cc"
    cc.write_text("#!/bin/sh\necho 'cc: cannot compile today' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    assert native.library() is None
    assert "broken-cc" in native.status() and "cannot compile today" in native.status()
    folder = isolated_cache / "native"
    leftovers = [p for p in folder.glob("*") if not p.name.startswith("walk-")]
    assert leftovers == []  # the failed build's temporary file is gone


@needs_compiler
def test_built_once_into_the_cache_folder(isolated_cache):
    assert native.library() is not None
    built = list((isolated_cache / "native").glob("walk-*.so"))
    assert len(built) == 1
    stamp = built[0].stat().st_mtime_ns
    native._load.cache_clear()  # a new process: finds the build and does not redo it
    assert native.library() is not None
    assert built[0].stat().st_mtime_ns == stamp


@needs_compiler
def test_inputs_c_cannot_take_are_refused_before_reaching_it():
    pre_zr, pre_c, Q0, W_q, W_c = _walk_inputs(1, 17, 12, torch.float32)
    order = torch.as_tensor(joint_order("id", 17))
    with pytest.raises(ValueError, match="W_c has shape"):
        native.walk(pre_zr, pre_c, Q0, W_q, W_c[:, :-1], order)
    with pytest.raises(ValueError, match="pre_zr has shape"):
        native.walk(torch.cat([pre_zr, pre_zr[..., :1]], -1), pre_c, Q0, W_q, W_c, order)
    with pytest.raises(ValueError, match="Q0 is torch.float64"):
        native.walk(pre_zr, pre_c, Q0.double(), W_q, W_c, order)
    with pytest.raises(ValueError, match="W_q is torch.float32 on meta"):
        native.walk(pre_zr, pre_c, Q0, W_q.to("meta"), W_c, order)
    with pytest.raises(ValueError, match="order must be a 1-D tensor"):
        native.walk(pre_zr, pre_c, Q0, W_q, W_c, order.float())
    with pytest.raises(ValueError, match="order must be a 1-D tensor"):
        native.walk(pre_zr, pre_c, Q0, W_q, W_c, order[None])
    with pytest.raises(IndexError, match="outside 0..16"):
        native.walk(pre_zr, pre_c, Q0, W_q, W_c, order + 1)


@needs_compiler
def test_a_compiler_command_with_arguments(monkeypatch):
    if shutil.which("env") is None:
        pytest.skip("no `env` command")
    monkeypatch.setenv("CC", "env cc")
    assert native.status() == "on: C walk built by `env cc`"


@needs_compiler
def test_a_cache_path_that_is_a_file_falls_back_to_the_users_temporary_folder(
    monkeypatch, tmp_path
):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("SCRNN_CACHE", str(blocker))
    assert native.status().startswith("on:")


@needs_compiler
def test_a_compiler_without_march_native_gets_the_portable_build(monkeypatch, tmp_path):
    cc = tmp_path / "plain-cc"
    cc.write_text(
        '#!/bin/sh\nfor a in "$@"; do [ "$a" = "-march=native" ] && '
        "{ echo 'unknown flag' >&2; exit 1; }; done\nexec cc \"$@\"\n"
    )
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    assert native.status().startswith("on:")
    args = _walk_inputs(1, 17, 12, torch.float64)
    order = torch.as_tensor(joint_order("traveling", 17))
    with torch.no_grad():
        torch.testing.assert_close(native.walk(*args, order), _torch_walk(*args, order))


@needs_compiler
def test_cache_off_builds_in_a_folder_of_its_own(monkeypatch, isolated_cache):
    monkeypatch.setenv("SCRNN_CACHE", "off")
    before = sorted(isolated_cache.rglob("*"))
    assert native.status().startswith("on:")
    assert sorted(isolated_cache.rglob("*")) == before  # nothing written to the cache


@needs_compiler
def test_a_temporary_folder_others_can_write_is_not_used(monkeypatch, tmp_path):
    """Loading a library from a folder that other users can write would run their code."""
    import os

    monkeypatch.setattr(native.tempfile, "gettempdir", lambda: str(tmp_path))
    shared = tmp_path / f"scrnn-native-{os.getuid()}"
    shared.mkdir()
    shared.chmod(0o777)
    assert native._private_temp_folder() != shared
    shared.chmod(0o700)
    assert native._private_temp_folder() == shared
