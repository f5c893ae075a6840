"""Shipped weights (scrnn_lite/checkpoints): every one loads by name, in the fast and the
reference model, and reproduces the scores recorded in the index; bad names and damaged
files are clear errors."""

from __future__ import annotations

import math
import os
import shutil

import pytest

from data_tools.dataset import open_dataset
from scrnn_lite import pretrained
from scrnn_lite.cli import main
from scrnn_lite.errors import ConfigError
from scrnn_lite.evaluate import evaluate

SHIPPED = pretrained.list_pretrained()


def test_the_kit_ships_a_synthetic_scrnn_and_resgru():
    names = {e["name"] for e in SHIPPED}
    assert {"scrnn-synthetic", "resgru-synthetic"} <= names
    for e in SHIPPED:
        path = pretrained.CHECKPOINT_DIR / e["file"]
        assert path.is_file() and path.stat().st_size < 8_000_000, e["file"]


@pytest.mark.parametrize("entry", SHIPPED, ids=[e["name"] for e in SHIPPED])
def test_a_shipped_checkpoint_reproduces_its_recorded_score(entry):
    data = entry["scores"]["data"]
    if data != "synthetic":
        if not os.environ.get("H36M_ROOT"):
            pytest.skip("H36M_ROOT is not set")
        data = os.environ["H36M_ROOT"]
    subject = int(entry["scores"]["subject"].split()[0][1:])
    recorded = {int(ms): v for ms, v in entry["scores"]["euler"].items()}
    dataset = open_dataset(data)
    run = pretrained.load_pretrained(entry["name"])
    assert run.name == entry["model"]
    got = evaluate(run.predictor(), dataset, subject=subject, horizons_ms=tuple(recorded),
                   metrics=("euler",))["euler"]  # fmt: skip
    for ms, value in recorded.items():
        assert math.isclose(got.average[ms], value, rel_tol=1e-5), (ms, got.average[ms], value)
    # the reference model, from the same file, scores the same (one action: it is slower)
    reference = pretrained.load_pretrained(entry["name"], fast=False)
    action = sorted(got.actions)[0]
    ref = evaluate(reference.predictor(), dataset, subject=subject, actions=[action],
                   horizons_ms=tuple(recorded), metrics=("euler",))["euler"]  # fmt: skip
    for ms, value in got.actions[action].items():
        assert math.isclose(ref.actions[action][ms], value, rel_tol=1e-5), (action, ms)


def test_the_index_records_what_each_checkpoint_was_trained_to_predict():
    for e in SHIPPED:
        run = pretrained.load_pretrained(e["name"])
        assert e["future_frames"] == run.run_config.train.n_future, e["name"]
    rows = {line.split(" | ")[0].lstrip("| "): line for line in pretrained.describe().splitlines()}
    for e in SHIPPED:
        cells = [c.strip() for c in rows[e["name"]].strip("|").split("|")]
        assert cells[3] == str(e["future_frames"])
        want = [f"{e['scores']['euler'][ms]:.3f}" if ms in e["scores"]["euler"] else "-"
                for ms in ("80", "160", "320", "400", "560", "1000")]  # fmt: skip
        assert cells[5:] == want, e["name"]


def test_an_unknown_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="no shipped checkpoint 'nothing'; shipped: .*scrnn"):
        pretrained.load_pretrained("pretrained:nothing")


def test_evaluate_lists_and_scores_the_shipped_models(capsys):
    assert main(["evaluate", "--list-pretrained"]) == 0
    out = capsys.readouterr().out
    assert "| scrnn-synthetic | synthetic motion |" in out
    assert main(["evaluate", "--model", "pretrained:resgru-synthetic", "--data", "synthetic",
                 "--horizons", "80,400", "--actions", "walking"]) == 0  # fmt: skip
    assert "Res-GRU" in capsys.readouterr().out


def test_a_damaged_shipped_checkpoint_says_which_and_why(tmp_path, monkeypatch):
    folder = tmp_path / "checkpoints"
    shutil.copytree(pretrained.CHECKPOINT_DIR, folder)
    entry = pretrained.entry("scrnn-synthetic")
    path = folder / entry["file"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)  # zeros inside the weights
    path.write_bytes(bytes(data))
    monkeypatch.setattr(pretrained, "CHECKPOINT_DIR", folder)
    with pytest.raises(ConfigError, match=str(path)):
        pretrained.load_pretrained("scrnn-synthetic")
    path.write_bytes(bytes(data[:1000]))  # truncated
    with pytest.raises(ConfigError, match=str(path)):
        pretrained.load_pretrained("scrnn-synthetic")


def test_every_entry_records_the_hash_of_its_file():
    for e in SHIPPED:
        assert e["sha256"] == pretrained.sha256_of(pretrained.CHECKPOINT_DIR / e["file"]), e["name"]


def test_a_shipped_file_replaced_by_another_checkpoint_is_refused(tmp_path, monkeypatch):
    """Another valid checkpoint under a shipped name would be scored under that name and
    show its recorded scores: the hash in the index tells them apart."""
    folder = tmp_path / "checkpoints"
    shutil.copytree(pretrained.CHECKPOINT_DIR, folder)
    monkeypatch.setattr(pretrained, "CHECKPOINT_DIR", folder)
    a, b = pretrained.entry("scrnn-synthetic"), pretrained.entry("resgru-synthetic")
    shutil.copy(folder / b["file"], folder / a["file"])
    with pytest.raises(ConfigError, match="SHA-256 differs"):
        pretrained.load_pretrained("scrnn-synthetic")
    (folder / a["file"]).unlink()
    with pytest.raises(ConfigError, match="is missing"):
        pretrained.load_pretrained("scrnn-synthetic")


@pytest.mark.parametrize(
    "text, words",
    [("[]", "not a readable index"), ('{"checkpoints": 3}', "not a list"),
     ('{"checkpoints": [{"name": "x"}]}', "entry 0 has no file"), ("{", "not a readable")],
)  # fmt: skip
def test_a_damaged_index_is_one_clear_error(tmp_path, monkeypatch, text, words):
    index = tmp_path / "index.json"
    index.write_text(text)
    monkeypatch.setattr(pretrained, "INDEX", index)
    with pytest.raises(ConfigError, match=words):
        pretrained.list_pretrained()
