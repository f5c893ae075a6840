"""Tests of scrnn_lite.checkpoint: atomic writes, safe loading (weights only), format
version and config checks, and run-folder resolution."""

from __future__ import annotations

import pytest
import torch

from data_tools.dataset import open_dataset
from data_tools.normalization import NormStats
from scrnn_lite import checkpoint
from scrnn_lite.checkpoint import (
    BEST,
    FORMAT,
    FORMAT_VERSION,
    LAST,
    atomic_save,
    check_same_config,
    config_differences,
    load_checkpoint,
    load_model_state,
    resolve,
)
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.registry import build_model
from scrnn_lite.train import train


def tiny_run(**model_changes) -> RunConfig:
    return RunConfig(
        model_config("resgru", **{"hidden_size": 16, "n_observed": 10, **model_changes}),
        TrainConfig(data="synthetic", n_observed=10, n_future=4, batch_size=4, iterations=2,
                    validate_every=2, checkpoint_every=1, log_every=1, validation_subject=11,
                    device="cpu"),
    )  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished two-step run (last.pt and best.pt)."""
    folder = tmp_path_factory.mktemp("run")
    train(tiny_run(), folder, progress=False, dataset=open_dataset("synthetic"))
    return folder


def leftovers(folder, names) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in names)


# --- atomic writes -------------------------------------------------------------------


def test_atomic_save_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / LAST
    atomic_save({"a": torch.arange(3)}, path)
    atomic_save({"a": torch.arange(5)}, path)
    assert torch.equal(torch.load(path, weights_only=True)["a"], torch.arange(5))
    assert leftovers(tmp_path, {LAST}) == []


def test_an_interrupted_write_keeps_the_previous_checkpoint(run_dir, tmp_path, monkeypatch):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / LAST).write_bytes((run_dir / LAST).read_bytes())
    before = (folder / LAST).read_bytes()
    real_save = torch.save

    def save_half_then_fail(obj, f, *args, **kwargs):
        real_save(obj, f, *args, **kwargs)
        data = open(f, "rb").read()
        with open(f, "wb") as out:  # a write cut off halfway: truncated bytes on disk
            out.write(data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint.torch, "save", save_half_then_fail)
    ckpt = load_checkpoint(folder / LAST)
    ckpt["step"] = 99
    with pytest.raises(ConfigError) as err:  # one plain line naming the file
        atomic_save(ckpt, folder / LAST)
    assert str(err.value) == f"{folder / LAST}: the disk is full (no space left on device)"
    monkeypatch.undo()

    assert (folder / LAST).read_bytes() == before
    assert load_checkpoint(folder / LAST)["step"] == 2
    assert leftovers(folder, {LAST}) == []  # the partial temporary file is gone


def test_a_write_interrupted_by_ctrl_c_keeps_the_previous_checkpoint(run_dir, tmp_path,
                                                                    monkeypatch):  # fmt: skip
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / BEST).write_bytes((run_dir / BEST).read_bytes())
    before = (folder / BEST).read_bytes()

    def interrupted(obj, f, *args, **kwargs):
        with open(f, "wb") as out:
            out.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint.torch, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_save({"x": 1}, folder / BEST)
    assert (folder / BEST).read_bytes() == before
    assert leftovers(folder, {BEST}) == []


# --- safe loading --------------------------------------------------------------------

MARKER = []


def _side_effect(path):
    """Would run at unpickling time if a loader executed pickled code."""
    MARKER.append(path)
    return 0


class Payload:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return _side_effect, (self.path,)


def test_a_checkpoint_with_a_pickled_object_is_refused_without_running_it(run_dir, tmp_path):
    ckpt = torch.load(run_dir / LAST, weights_only=True)
    ckpt["extra"] = Payload(str(tmp_path))
    path = tmp_path / "evil.pt"
    torch.save(ckpt, path)
    with pytest.raises(ConfigError) as err:
        load_checkpoint(path)
    assert str(path) in str(err.value)
    assert "not a readable checkpoint" in str(err.value)
    assert MARKER == []
    # the same file does run the code when loaded without weights_only: the test has teeth
    torch.load(path, weights_only=False)
    assert MARKER == [str(tmp_path)]
    MARKER.clear()


def test_a_wrong_format_version_is_a_clear_error(run_dir, tmp_path):
    ckpt = torch.load(run_dir / LAST, weights_only=True)
    ckpt["format_version"] = FORMAT_VERSION + 1
    ckpt["library_version"] = "9.9.9"
    path = tmp_path / "future.pt"
    torch.save(ckpt, path)
    with pytest.raises(ConfigError) as err:
        load_checkpoint(path)
    msg = str(err.value)
    assert str(path) in msg
    assert f"checkpoint format {FORMAT_VERSION + 1} written by scrnn-kit 9.9.9" in msg
    assert f"(format {FORMAT_VERSION})" in msg


def test_files_that_are_not_checkpoints(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ConfigError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"format": "someone-else", "model": {}}, other)
    with pytest.raises(ConfigError, match="not a scrnn-kit checkpoint"):
        load_checkpoint(other)
    torch.save([1, 2, 3], other)
    with pytest.raises(ConfigError, match="not a scrnn-kit checkpoint"):
        load_checkpoint(other)


def test_a_checkpoint_holds_the_documented_keys(run_dir):
    ckpt = load_checkpoint(run_dir / LAST)
    assert ckpt["format"] == FORMAT and ckpt["format_version"] == FORMAT_VERSION
    assert {"library_version", "config", "stats", "model", "optimizer", "step", "rng",
            "val_error", "best_val_error", "world_size"} <= set(ckpt)  # fmt: skip
    assert RunConfig.from_dict(ckpt["config"]) == tiny_run()
    assert ckpt["step"] == 2 and ckpt["world_size"] == 1
    assert ckpt["path"] == str(run_dir / LAST)


# --- resolution and config checks ----------------------------------------------------


def test_resolve_prefers_best_then_last(run_dir, tmp_path):
    assert resolve(run_dir) == run_dir / BEST
    only_last = tmp_path / "only-last"
    only_last.mkdir()
    (only_last / LAST).write_bytes((run_dir / LAST).read_bytes())
    assert resolve(only_last) == only_last / LAST
    assert resolve(run_dir / LAST) == run_dir / LAST
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match=f"{empty}: run folder holds no checkpoint"):
        resolve(empty)
    with pytest.raises(ConfigError, match="no such checkpoint or run folder"):
        resolve(tmp_path / "missing")


def test_config_differences_name_nested_keys():
    a = tiny_run().to_dict()
    b = tiny_run(hidden_size=32).to_dict()
    b["train"]["actions"] = ["walking"]
    assert config_differences(a, b) == [
        "model.hidden_size: 16 -> 32",
        "train.actions: None -> ['walking']",
    ]
    assert config_differences(a, a) == []
    # a tuple and the list JSON made of it are the same value
    c = tiny_run().to_dict()
    c["model"]["erd_encoder_sizes"] = list(c["model"]["erd_encoder_sizes"])
    assert config_differences(a, c) == []


def test_check_same_config_ignores_the_resumable_keys(run_dir):
    ckpt = load_checkpoint(run_dir / LAST)
    run = tiny_run()
    more = RunConfig(run.model, run.train.replace(iterations=10, device="auto"))
    check_same_config(ckpt, more, ignore=("train.iterations", "train.device"))
    with pytest.raises(ConfigError) as err:
        check_same_config(ckpt, more)
    assert "train.iterations: 2 -> 10" in str(err.value)
    assert "train.device: 'cpu' -> 'auto'" in str(err.value)


def test_weights_that_do_not_fit_the_model_are_a_config_error(run_dir):
    ckpt = load_checkpoint(run_dir / LAST)
    used_dims = NormStats.from_dict(ckpt["stats"]).used_dims
    load_model_state(build_model(tiny_run().model, used_dims), ckpt)  # the same config fits
    bigger = build_model(tiny_run(hidden_size=32).model, used_dims)
    with pytest.raises(ConfigError, match="weights do not fit the model built from its config"):
        load_model_state(bigger, ckpt)
