"""Normalisation statistics: pooled 50 Hz frames, population std, ignored values, the
round trip (numpy and torch) and the JSON file."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from data_tools.errors import DataError
from data_tools.h36m import H36MDataset
from data_tools.normalization import STD_FLOOR, NormStats, compute_stats, stats_from_frames
from data_tools.skeleton import ALWAYS_ZERO_DIMS


def frames_with_quiet_dims(rng, n: int = 40) -> np.ndarray:
    """Frames [n, 99]: dim 5 constant, dim 7 with std 5e-5 (< 1e-4), dim 8 with 2e-4."""
    frames = rng.normal(loc=1.0, scale=0.3, size=(n, 99))
    frames[:, 5] = 0.25
    frames[:, 7] = 3.0 + 5e-5 * np.where(np.arange(n) % 2, 1.0, -1.0)  # std exactly 5e-5
    frames[:, 8] = -1.0 + 2e-4 * np.where(np.arange(n) % 2, 1.0, -1.0)  # std exactly 2e-4
    return frames


def test_stats_of_a_hand_made_array():
    frames = np.zeros((4, 99))
    frames[:, 0] = [1.0, 2.0, 3.0, 6.0]  # mean 3, population var (4 + 1 + 0 + 9) / 4 = 3.5
    stats = stats_from_frames(frames)
    assert stats.mean[0] == 3.0
    assert stats.std[0] == pytest.approx(np.sqrt(3.5), abs=1e-15)
    assert stats.std[0] != pytest.approx(np.std(frames[:, 0], ddof=1))  # not the sample std
    assert stats.ignored.tolist() == [False] + [True] * 98
    assert np.all(stats.std[1:] == 1.0) and np.all(stats.mean[1:] == 0.0)
    assert stats.used_dims.tolist() == [0]


def test_quiet_dims_are_ignored_with_std_one(rng):
    frames = frames_with_quiet_dims(rng)
    stats = stats_from_frames(frames)
    assert STD_FLOOR == 1e-4
    assert np.flatnonzero(stats.ignored).tolist() == [5, 7]
    assert stats.std[5] == 1.0 and stats.std[7] == 1.0
    assert stats.std[8] == pytest.approx(2e-4, rel=1e-9)
    assert stats.mean[5] == 0.25 and stats.mean[7] == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_allclose(stats.mean, frames.mean(0), atol=0)
    kept = ~stats.ignored
    np.testing.assert_allclose(stats.std[kept], frames.std(0)[kept], atol=0)
    assert len(stats.used_dims) == 97


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_normalize_unnormalize_round_trip(rng, backend):
    frames = frames_with_quiet_dims(rng)
    stats = stats_from_frames(frames)
    x = rng.normal(loc=1.0, scale=0.3, size=(3, 7, 99))
    x[..., 7] = 10.0  # an ignored value far from its mean
    xb = torch.tensor(x) if backend == "torch" else x
    z = stats.normalize(xb)
    assert type(z) is type(xb) and z.shape == xb.shape
    zn = z.numpy() if backend == "torch" else z
    np.testing.assert_allclose(zn, (x - stats.mean) / stats.std, atol=1e-12)
    # over the training frames the used values are standardised
    zf = stats.normalize(frames)
    np.testing.assert_allclose(zf.mean(0)[stats.used_dims], 0.0, atol=1e-9)
    np.testing.assert_allclose(zf.std(0)[stats.used_dims], 1.0, atol=1e-9)
    back = stats.unnormalize(z)
    backn = back.numpy() if backend == "torch" else back
    expected = x.copy()
    expected[..., stats.ignored] = stats.mean[stats.ignored]  # ignored values -> their mean
    np.testing.assert_allclose(backn, expected, atol=1e-12)
    assert backn[0, 0, 7] == pytest.approx(stats.mean[7], abs=1e-15)


def test_torch_keeps_dtype_and_gradients(rng):
    stats = stats_from_frames(frames_with_quiet_dims(rng))
    x = torch.randn(2, 99, dtype=torch.float32, requires_grad=True)
    z = stats.normalize(x)
    assert z.dtype == torch.float32
    stats.unnormalize(z).sum().backward()
    # d unnormalize(normalize(x)) / dx is 1 on used values, 0 on ignored ones
    expected = torch.tensor((~stats.ignored).astype(np.float32)).expand(2, 99)
    torch.testing.assert_close(x.grad, expected)


def test_save_load_json_round_trip(rng, tmp_path):
    stats = stats_from_frames(frames_with_quiet_dims(rng))
    path = tmp_path / "norm.json"
    stats.save(path)
    data = json.loads(path.read_text())
    assert set(data) == {"mean", "std", "ignored"}
    assert len(data["mean"]) == len(data["std"]) == len(data["ignored"]) == 99
    assert data["ignored"][5] == 1 and data["ignored"][0] == 0
    back = NormStats.load(path)
    np.testing.assert_array_equal(back.mean, stats.mean)
    np.testing.assert_array_equal(back.std, stats.std)
    np.testing.assert_array_equal(back.ignored, stats.ignored)
    assert back.ignored.dtype == bool
    np.testing.assert_array_equal(back.used_dims, stats.used_dims)


def test_a_file_without_a_key_names_it(tmp_path):
    path = tmp_path / "norm.json"
    path.write_text(json.dumps({"mean": [0.0] * 99, "ignored": [0] * 99}))
    with pytest.raises(DataError, match="std"):
        NormStats.load(path)


def test_compute_stats_pools_every_50hz_frame(tmp_path, rng, write_file):
    parts = {
        (1, "walking", 1): rng.normal(size=(7, 99)),
        (1, "walking", 2): rng.normal(size=(5, 99)) + 2.0,
        (6, "eating", 1): rng.normal(size=(9, 99)) - 1.0,
        (7, "eating", 1): rng.normal(size=(4, 99)) * 10.0,  # not a training subject here
    }
    for (s, a, k), f in parts.items():
        write_file(tmp_path / f"S{s}" / f"{a}_{k}.txt.gz", f)
    ds = H36MDataset(tmp_path)
    stats = compute_stats(ds, [1, 6])
    # the reference: every line of the training files, at 50 Hz, pooled
    pooled = np.concatenate([ds.load(s, a, k, rate=50) for (s, a, k) in parts if s != 7])
    assert len(pooled) == 7 + 5 + 9
    np.testing.assert_allclose(stats.mean, pooled.mean(0), atol=1e-14)
    np.testing.assert_allclose(stats.std, pooled.std(0), atol=1e-14)
    # not the 25 Hz frames, and not a mean of per-file means
    sub = np.concatenate([ds.load(s, a, k) for (s, a, k) in parts if s != 7])
    assert not np.allclose(stats.mean, sub.mean(0))
    # restricted to one action
    only = compute_stats(ds, [1, 6], actions=["walking"])
    np.testing.assert_allclose(only.mean, pooled[:12].mean(0), atol=1e-14)


def test_compute_stats_without_recordings_is_an_error(tmp_path, rng, write_file):
    write_file(tmp_path / "S1" / "walking_1.txt", rng.normal(size=(3, 99)))
    with pytest.raises(DataError, match=r"\[9\]"):
        compute_stats(H36MDataset(tmp_path), [9])


@pytest.mark.real_data
def test_training_stats_ignore_exactly_the_always_zero_dims(h36m_dataset):
    stats = compute_stats(h36m_dataset, [1, 6, 7, 8, 9])
    assert np.flatnonzero(stats.ignored).tolist() == list(ALWAYS_ZERO_DIMS)
    assert len(stats.used_dims) == 54
    assert np.all(stats.mean[list(ALWAYS_ZERO_DIMS)] == 0.0)
    assert np.all(stats.std[list(ALWAYS_ZERO_DIMS)] == 1.0)
