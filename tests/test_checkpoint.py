"""Tests of scrnn_lite.checkpoint: atomic writes, safe loading (weights only), format
version and config checks, and run-folder resolution."""

from __future__ import annotations

import re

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


# --- damaged files -------------------------------------------------------------------


def flip_bytes(data: bytes, n: int, lo: int, hi: int, seed: int = 0) -> bytes:
    """``n`` bytes inverted at random offsets in ``data[lo:hi]``."""
    import numpy as np

    out = bytearray(data)
    for i in np.random.default_rng(seed).integers(lo, hi, n):
        out[i] ^= 0xFF
    return bytes(out)


def largest_storage(path) -> tuple[str, int, int]:
    """The largest tensor storage of a checkpoint: its record name and byte span."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    raw = path.read_bytes()
    name_len, extra_len = struct.unpack(
        "<HH", raw[info.header_offset + 26 : info.header_offset + 30]
    )
    start = info.header_offset + 30 + name_len + extra_len
    return info.filename.split("/", 1)[1], start, start + info.file_size


def all_tensors(obj) -> list[torch.Tensor]:
    """Every tensor in a nested checkpoint, in a fixed order."""
    if torch.is_tensor(obj):
        return [obj]
    if isinstance(obj, dict):
        return [t for k in sorted(obj, key=str) for t in all_tensors(obj[k])]
    if isinstance(obj, list | tuple):
        return [t for v in obj for t in all_tensors(v)]
    return []


def test_flipped_tensor_bytes_are_refused_naming_the_part(run_dir, tmp_path):
    good = (run_dir / LAST).read_bytes()
    part, lo, hi = largest_storage(run_dir / LAST)
    path = tmp_path / LAST
    path.write_bytes(flip_bytes(good, min(2000, (hi - lo) // 2), lo, hi))
    # torch.load alone does not notice: the damaged weights load (the test has teeth)
    loaded = all_tensors(torch.load(path, weights_only=True))
    want = all_tensors(torch.load(run_dir / LAST, weights_only=True))
    assert len(loaded) == len(want)
    assert sum(not torch.equal(a, b) for a, b in zip(loaded, want)) == 1
    with pytest.raises(ConfigError) as err:
        load_checkpoint(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: damaged checkpoint: the bytes of its part {part!r} do not ")
    assert "match the checksum written with them" in msg
    assert path.read_bytes() != good  # nothing was "repaired" behind the user's back


@pytest.mark.parametrize("where", ["start", "end"])
def test_damaged_zip_headers_are_refused(run_dir, tmp_path, where):
    good = (run_dir / LAST).read_bytes()
    path = tmp_path / LAST
    lo, hi = (0, 40) if where == "start" else (len(good) - 40, len(good))
    path.write_bytes(flip_bytes(good, 20, lo, hi))
    with pytest.raises(ConfigError) as err:
        load_checkpoint(path)
    assert str(err.value).startswith(f"{path}: ")
    assert "damaged checkpoint" in str(err.value) or "not a readable checkpoint" in str(err.value)


def test_a_checkpoint_cut_short_is_refused(run_dir, tmp_path):
    path = tmp_path / LAST
    path.write_bytes((run_dir / LAST).read_bytes()[:-100])
    with pytest.raises(ConfigError, match=f"^{path}: not a readable checkpoint"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    "part", ["config", "stats", "model", "optimizer", "step", "rng", "config.model",
             "config.train", "stats.mean", "stats.ignored", "rng[0].numpy",
             "rng[0].torch_noise"],
)  # fmt: skip
def test_a_checkpoint_missing_a_part_names_the_part(run_dir, tmp_path, part):
    ckpt = torch.load(run_dir / LAST, weights_only=True)
    holder, key = ckpt, part
    if "." in part:
        head, key = part.split(".")
        holder = ckpt["rng"][0] if head == "rng[0]" else ckpt[head]
    del holder[key]
    path = tmp_path / "cut.pt"
    torch.save(ckpt, path)
    with pytest.raises(ConfigError) as err:
        load_checkpoint(path)
    assert str(err.value) == (
        f"{path}: the checkpoint lacks its part(s) {part}; it was not written whole by "
        "scrnn-kit: use another checkpoint of the run or train again"
    )


def test_a_random_state_per_process_is_checked(run_dir, tmp_path):
    ckpt = torch.load(run_dir / LAST, weights_only=True)
    ckpt["world_size"] = 2  # two processes wrote it, one state is there
    path = tmp_path / "cut.pt"
    torch.save(ckpt, path)
    with pytest.raises(
        ConfigError, match=re.escape("lacks its part(s) rng (one state per process, 2)")
    ):
        load_checkpoint(path)


def test_atomic_save_into_a_folder_that_is_gone_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError) as err:
        atomic_save({"a": 1}, tmp_path / "gone" / LAST)
    gone = tmp_path / "gone"
    assert str(err.value) == f"{gone / LAST}: the folder {gone} does not exist; create it first"
