"""Tests of scrnn_lite.checkpoint: atomic writes, safe loading (weights only), format
version and config checks, and run-folder resolution."""

from __future__ import annotations

import re

import numpy as np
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
    make_checkpoint,
    resolve,
)
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.registry import build_model
from scrnn_lite.train import train


def tiny_run(**model_changes) -> RunConfig:
    return RunConfig(
        model_config("resgru", **{"hidden_size": 16, "n_observed": 10, **model_changes}),
        TrainConfig(data="synthetic", n_future=4, batch_size=4, iterations=2,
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


# --- format 1 (gates stacked) ----------------------------------------------------------


def _as_format_1(state: dict) -> dict:
    """A format-2 SC-RNN or MHU state dict written the way format 1 stored it: each cell's
    gates stacked in ``nn.Linear`` weights, the spatial GRU's gates in one tensor each."""
    out, rest = {}, dict(state)
    for c in ("cell", "encoder_cell"):
        if f"{c}.W_zx" not in rest:
            continue

        def pop(*names, c=c):
            return torch.cat([rest.pop(f"{c}.{n}") for n in names])

        out[f"{c}.W_x.weight"] = pop("W_zx", "W_rx", "W_cx")
        out[f"{c}.W_x.bias"] = pop("b_z", "b_r", "b_c")
        out[f"{c}.W_h.weight"] = pop("W_zh", "W_rh")
        out[f"{c}.W_ch.weight"] = rest.pop(f"{c}.W_ch")
        ctx = [n for n in ("W_za", "W_ra", "W_ca") if f"{c}.{n}" in rest]
        if ctx:
            out[f"{c}.W_a.weight"] = pop(*ctx)
    joints = sorted({int(k.split(".")[2]) for k in rest if k.startswith("spatial_gru.cells.")})
    cells = [f"spatial_gru.cells.{k}." for k in joints] or ["spatial_gru.cell."]
    groups = {"W_m.weight": ("W_zm", "W_rm", "W_cm"), "W_q.weight": ("W_zq", "W_rq"),
              "W_cq.weight": ("W_cq",), "W_o.weight": ("W_zo", "W_ro", "W_co"),
              "B": ("B_z", "B_r", "B_c")}  # fmt: skip
    for old, names in groups.items():
        present = [n for n in names if cells[0] + n in rest]
        if present:
            per_cell = [torch.stack([rest.pop(c + n) for n in present]) for c in cells]
            out[f"spatial_gru.{old}"] = torch.stack(per_cell) if joints else per_cell[0]
    linear = {"readout.W_p": "readout.weight", "readout.b_p": "readout.bias",
              "gate.W_fh": "gate.W_fh.weight", "gate.b_h": "gate.W_fh.bias",
              "gate.W_fm": "gate.W_fm.weight", "gate.b_m": "gate.W_fm.bias",
              "skeleton_attention.U_eh": "skeleton_attention.U_eh.weight",
              "skeleton_attention.U_ef": "skeleton_attention.U_ef.weight",
              "joint_attention.U_cb": "joint_attention.U_cb.weight",
              "joint_attention.U_cm": "joint_attention.U_cm.weight"}  # fmt: skip
    for key, value in rest.items():
        out[linear.get(key, key)] = value
    return out


@pytest.mark.parametrize(
    "model, switches",
    [("scrnn", {}), ("scrnn", {"spatial_weight_sharing": "per_joint", "spatial_bias": "vector",
                               "joint_context_in_candidate": True, "encoder": "separate"}),
     ("scrnn", {"spatial_weights": "per_column", "skel_context_in_candidate": True}),
     ("scrnn", {"ablation": "no-sca"}), ("mhu", {}), ("resgru", {})],
    ids=["scrnn", "per-joint", "per-column", "no-sca", "mhu", "resgru"],
)  # fmt: skip
def test_a_format_1_state_dict_upgrades_to_the_same_weights(model, switches):
    from scrnn_lite.checkpoint import upgrade_state_v1

    built = build_model(model_config(model, hidden_size=8, n_observed=4, **switches))
    state = built.state_dict()
    upgraded = upgrade_state_v1(_as_format_1(state))
    assert upgraded.keys() == state.keys()
    for key in state:
        assert torch.equal(upgraded[key], state[key]), key


def test_a_format_1_checkpoint_loads_and_predicts_as_before(tmp_path):
    model = build_model(model_config("scrnn", hidden_size=8, n_observed=4))
    stats = NormStats(np.zeros(99), np.ones(99), np.zeros(99, dtype=bool))
    rng = [{"numpy": np.random.default_rng(0).bit_generator.state,
            "torch_noise": torch.Generator().get_state()}]  # fmt: skip
    ckpt = make_checkpoint(RunConfig(model.config, TrainConfig()), stats, model, None, 3, rng)
    old_config = ckpt["config"]
    old_config["train"]["n_observed"] = 4  # what format 1 wrote
    atomic_save({**ckpt, "format_version": 1, "model": _as_format_1(ckpt["model"]),
                 "config": old_config}, tmp_path / "old.pt")  # fmt: skip
    loaded = load_checkpoint(tmp_path / "old.pt")
    assert loaded["format_version"] == 2 and "n_observed" not in loaded["config"]["train"]
    fresh = build_model(model.config)
    load_model_state(fresh, loaded)
    x = torch.randn(2, 4, 99)
    with torch.no_grad():
        assert torch.equal(fresh(x, 3), model(x, 3))
