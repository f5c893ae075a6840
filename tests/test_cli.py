"""Tests of the ``scrnn`` command, run in-process through ``scrnn_lite.cli.main`` (and
the installed console script once): what each subcommand writes and prints, and the
exit status and one-message errors of the mistakes a user can make."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import open_dataset
from data_tools.errors import DataError
from scrnn_lite import __version__
from scrnn_lite.checkpoint import LAST, load_checkpoint
from scrnn_lite.cli import main
from scrnn_lite.evaluate import (
    evaluate,
    load_run,
    paper_tables,
    results_json,
    zero_velocity_predictor,
)

FOUNDATION_KEYS = {"subject", "windows", "horizons_ms", "actions", "average", "starts",
                   "unscored"}  # fmt: skip

# a tiny SC-RNN run of the command line: 16 units, 10 observed and 4 future frames
TINY = [
    "--data", "synthetic", "--model", "scrnn", "--hidden-size", "16", "--horizon", "4",
    "--set", "n_observed=10", "--batch-size", "4", "--subjects", "1,6,7,8,9",
    "--validation-subject", "11", "--validate-every", "3", "--device", "cpu",
    "--set", "train.log_every=1", "--set", "train.checkpoint_every=3", "--quiet",
]  # fmt: skip


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(err: str, command: str, kind: str = "error") -> str:
    """The error is printed as ``scrnn CMD: error: ...`` without a traceback."""
    assert "Traceback" not in err
    assert err.startswith(f"scrnn {command}: {kind}: ")
    return err


@pytest.fixture(scope="module")
def synthetic():
    return open_dataset("synthetic")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """``scrnn train ... --out DIR`` for 3 steps."""
    run_dir = tmp_path_factory.mktemp("cli-run") / "run"
    assert main(["train", *TINY, "--iterations", "3", "--out", str(run_dir)]) == 0
    return run_dir


def log_rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]


# --- version -------------------------------------------------------------------------


def test_version_in_process(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"scrnn-kit {__version__}"


def test_installed_console_script_prints_the_version():
    script = Path(sys.executable).parent / "scrnn"
    if not script.exists():
        found = shutil.which("scrnn")
        if found is None:
            pytest.skip("the scrnn console script is not installed")
        script = Path(found)
    done = subprocess.run([str(script), "--version"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"scrnn-kit {__version__}"


# --- evaluate ------------------------------------------------------------------------


def test_evaluate_writes_the_json_of_the_protocol(capsys, tmp_path, synthetic):
    out = tmp_path / "zv.json"
    code, stdout, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data",
                                "synthetic", "--subject", "5", "--json", out)  # fmt: skip
    assert code == 0, err
    got = json.loads(out.read_text())
    assert set(got) == FOUNDATION_KEYS | {"mpjpe_mm"}
    want = results_json(evaluate(zero_velocity_predictor(), synthetic, subject=5))
    assert got == json.loads(json.dumps(want))
    assert got["subject"] == 5 and got["horizons_ms"] == list(protocol.HORIZONS_MS)
    assert all(len(s) == 8 for s in got["starts"].values())
    # the printed tables: Euler angles then MPJPE, a row per action and the average
    assert "metric euler" in stdout and "metric mpjpe_mm (mm)" in stdout
    walking = got["actions"]["walking"]
    assert "| walking | zero-velocity | " + " | ".join(
        f"{walking[str(ms)]:.2f}" for ms in protocol.HORIZONS_MS
    ) + " |" in stdout  # fmt: skip
    assert f"wrote {out}" in stdout


def test_evaluate_compare_paper_prints_table_3(capsys):
    code, stdout, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data",
                                "synthetic", "--subject", "5", "--horizons", "short",
                                "--compare", "paper")  # fmt: skip
    assert code == 0, err
    tables = paper_tables()
    assert len(tables["table3"]) == 8
    for row, vals in tables["table3"].items():
        cells = " | ".join(f"{vals[str(ms)]:.2f}" for ms in protocol.SHORT_TERM_MS)
        assert f"| **average** | {row} (paper, Table 3) | {cells} |" in stdout, row
    zv = tables["zero_velocity_martinez2017"]["walking"]
    cells = " | ".join(f"{zv[str(ms)]:.2f}" for ms in protocol.SHORT_TERM_MS)
    assert f"| walking | zero-velocity (Martinez 2017, S5) | {cells} |" in stdout
    assert "Measured on subject 5 (srnn8, 4 actions); paper: subject 5" in stdout
    assert "| **average (4)** | zero-velocity (measured) |" in stdout


def test_evaluate_of_a_bad_horizon_is_exit_2(capsys):
    code, _, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data",
                           "synthetic", "--horizons", "soon")  # fmt: skip
    assert code == 2
    assert "--horizons 'soon'" in assert_one_line_error(err, "evaluate")


def test_a_missing_data_folder_is_exit_2_naming_the_path(capsys, tmp_path):
    missing = tmp_path / "no-such-data"
    code, _, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data", missing)
    assert code == 2
    assert str(missing) in assert_one_line_error(err, "evaluate")
    assert len(err.strip().splitlines()) == 1


# --- data ----------------------------------------------------------------------------


def test_data_synth_then_check(capsys, tmp_path, synthetic):
    root = tmp_path / "ROOT"
    code, stdout, err = run_cli(capsys, "data", "synth", root, "--subjects", "5,11")
    assert code == 0, err
    assert sorted(p.name for p in root.iterdir()) == ["S11", "S5"]
    assert len(list((root / "S5").glob("*.txt"))) == 8  # 4 actions x 2 sub-sequences

    code, stdout, err = run_cli(capsys, "data", "check", root, "--quiet")
    assert code == 0, err
    assert "| action | S5 | S11 |" in stdout
    for action in ("walking", "eating", "discussion", "sittingdown"):
        assert f"| {action} | 1 2 | 1 2 |" in stdout
    assert "| smoking | - - | - - |" in stdout
    assert "16 of 60 recordings present" in stdout

    # the written files hold the motion that --data synthetic generates (7 decimals)
    out = tmp_path / "zv.json"
    code, _, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data", root,
                           "--subject", "5", "--json", out)  # fmt: skip
    assert code == 0, err
    got = json.loads(out.read_text())
    want = results_json(evaluate(zero_velocity_predictor(), synthetic, subject=5))
    assert got["starts"] == json.loads(json.dumps(want["starts"]))
    for action, row in want["actions"].items():
        assert got["actions"][action] == pytest.approx(
            {str(k): v for k, v in row.items()}, abs=1e-5
        )


# --- train and resume ----------------------------------------------------------------


def test_train_writes_a_run_folder(capsys, trained):
    assert {"config.json", "meta.json", "log.jsonl", "metrics.json", LAST, "best.pt",
            "loss.png"} <= {p.name for p in trained.iterdir()}  # fmt: skip
    config = json.loads((trained / "config.json").read_text())
    assert config["model"]["hidden_size"] == 16
    assert config["model"]["n_observed"] == 10 and "n_observed" not in config["train"]
    assert config["train"]["n_future"] == 4 and config["train"]["iterations"] == 3
    assert config["train"]["training_subjects"] == [1, 6, 7, 8, 9]
    assert [r["step"] for r in log_rows(trained) if "loss" in r] == [1, 2, 3]


def test_train_resume_continues_exactly(capsys, trained, tmp_path):
    run_dir = tmp_path / "resumed"
    shutil.copytree(trained, run_dir)
    code, stdout, err = run_cli(capsys, "train", "--resume", run_dir, "--iterations", "5",
                                "--quiet")  # fmt: skip
    assert code == 0, err
    assert f"run folder: {run_dir} (step 5, best validation " in stdout
    assert [r["step"] for r in log_rows(run_dir) if "loss" in r] == [1, 2, 3, 4, 5]
    assert json.loads((run_dir / "config.json").read_text())["train"]["iterations"] == 5

    straight = tmp_path / "straight"
    assert main(["train", *TINY, "--iterations", "5", "--out", str(straight)]) == 0
    capsys.readouterr()
    got = load_checkpoint(run_dir / LAST)["model"]
    want = load_checkpoint(straight / LAST)["model"]
    assert got.keys() == want.keys()
    assert all(torch.equal(got[k], want[k]) for k in want)
    strip = [{k: v for k, v in r.items() if k != "elapsed_s"} for r in log_rows(run_dir)]
    assert strip == [{k: v for k, v in r.items() if k != "elapsed_s"}
                     for r in log_rows(straight)]  # fmt: skip


def test_resume_with_another_config_is_exit_2_naming_the_key(capsys, trained, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--set",
                           "model.hidden_size=32", "--quiet")  # fmt: skip
    assert code == 2
    msg = assert_one_line_error(err, "train")
    assert "--set model.hidden_size=32: model.hidden_size cannot change when resuming" in msg
    assert load_checkpoint(run_dir / LAST)["step"] == 3  # nothing was overwritten


@pytest.mark.parametrize("flag", [["--learning-rate", "0.1"], ["--batch-size", "8"],
                                  ["--model", "resgru"], ["--out", "elsewhere"]])  # fmt: skip
def test_resume_refuses_a_flag_that_cannot_change_naming_it(capsys, trained, tmp_path, flag):
    """Today's flags go through the same path as --set: none is dropped silently."""
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, *flag, "--quiet")
    assert code == 2
    assert flag[0] in assert_one_line_error(err, "train")
    assert load_checkpoint(run_dir / LAST)["step"] == 3


def test_resume_applies_and_says_a_flag_that_may_change(capsys, trained, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--iterations", "4", "--quiet")
    assert code == 0
    assert "resuming with train.iterations = 4 (was 3)" in err
    assert load_checkpoint(run_dir / LAST)["step"] == 4


def edit_config(run_dir: Path, section: str, key: str, value) -> bytes:
    config = json.loads((run_dir / "config.json").read_text())
    config[section][key] = value
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    return (run_dir / "config.json").read_bytes()


def test_resume_refuses_an_edited_config_file_naming_the_keys(capsys, trained, tmp_path):
    """--resume takes the config from last.pt and rewrites config.json: an edit of the
    file is refused rather than lost; the flags it names make the change."""
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    edit_config(run_dir, "train", "iterations", 5)
    edited = edit_config(run_dir, "model", "hidden_size", 32)
    before = snapshot(run_dir)
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--quiet")
    assert code == 2
    path = run_dir / "config.json"
    assert err == (
        f"scrnn train: error: {path}: edited since the run wrote it (model.hidden_size is 32 "
        "in the file, 16 in the run; train.iterations is 5 in the file, 3 in the run); a "
        "resumed run takes its config from last.pt and rewrites this file, so the edit would "
        "be lost. To make the change, resume with --set train.iterations=5 or train a new run "
        f"for model.hidden_size (--config {path} --out NEW); else undo the edit\n"
    )
    assert snapshot(run_dir) == before and path.read_bytes() == edited
    edit_config(run_dir, "model", "hidden_size", 16)  # the edit a resume can make
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--quiet")
    assert code == 2 and "--set train.iterations=5 or" not in err
    assert err.endswith("To make the change, resume with --set train.iterations=5; else undo "
                        "the edit\n")  # fmt: skip
    code, stdout, err = run_cli(capsys, "train", "--resume", run_dir, "--set",
                                "train.iterations=5", "--quiet")  # fmt: skip
    assert code == 0, err
    assert f"run folder: {run_dir} (step 5, " in stdout
    assert json.loads(path.read_text())["train"]["iterations"] == 5


def test_a_resumed_run_stopped_before_its_checkpoint_leaves_config_json_as_last_pt(
    capsys, trained, tmp_path, monkeypatch
):
    """The file follows last.pt: a resume stopped before its first checkpoint resumes
    again without a word about the file."""
    from scrnn_lite import train as train_module

    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    config = (run_dir / "config.json").read_bytes()

    def stop(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_module.Trainer, "train_step", stop)
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--iterations", "5", "--quiet")
    assert code == 130
    assert (run_dir / "config.json").read_bytes() == config
    monkeypatch.undo()
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--quiet")
    assert code == 0, err


@pytest.mark.parametrize("flag, key", [(["--hidden-size", "0"], "hidden_size"),
                                       (["--iterations", "-1"], "iterations"),
                                       (["--set", "train.lr_decay_every=0"], "lr_decay_every"),
                                       (["--set", "train.grad_clip=-1"], "grad_clip")])  # fmt: skip
def test_a_value_out_of_range_is_exit_2_naming_flag_and_range(capsys, tmp_path, flag, key):
    """0 is a value, not "not given"; every numeric key has its range."""
    code, _, err = run_cli(capsys, "train", *flag, "--out", tmp_path / "r", "--quiet")
    assert code == 2
    msg = assert_one_line_error(err, "train")
    assert flag[0] in msg and f"{key} = " in msg and "out of range; expected" in msg
    assert not (tmp_path / "r").exists()


def test_resume_of_a_folder_without_checkpoint_is_exit_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "--resume", tmp_path, "--quiet")
    assert code == 2
    assert f"--resume {tmp_path}: no last.pt" in assert_one_line_error(err, "train")


@pytest.mark.parametrize(
    "setting, named",
    [("model.foo=1", "--set model.foo"), ("train.foo=1", "--set train.foo"),
     ("foo=1", "--set foo"), ("hidden_size", "--set 'hidden_size': expected key=value")],
)  # fmt: skip
def test_an_unknown_set_key_is_exit_2_naming_the_key(capsys, tmp_path, setting, named):
    code, _, err = run_cli(capsys, "train", "--set", setting, "--out", tmp_path / "r")
    assert code == 2
    assert named in assert_one_line_error(err, "train")
    assert not (tmp_path / "r").exists()


def test_a_bad_set_value_is_exit_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "--set", "model.joint_order=spiral", "--out",
                           tmp_path / "r")  # fmt: skip
    assert code == 2
    assert "joint_order = 'spiral' is not valid" in assert_one_line_error(err, "train")


def test_a_nan_loss_is_exit_3_with_one_line(capsys, tmp_path):
    run_dir = tmp_path / "nan"
    code, _, err = run_cli(
        capsys, "train", "--data", "synthetic", "--model", "resgru", "--hidden-size", "16",
        "--horizon", "4", "--set", "n_observed=10", "--batch-size", "4", "--iterations", "6",
        "--validation-subject", "-1", "--device", "cpu", "--set", "learning_rate=1e30",
        "--set", "grad_clip=null", "--set", "checkpoint_every=1", "--quiet",
        "--out", run_dir,
    )  # fmt: skip
    assert code == 3
    assert_one_line_error(err, "train", kind="stopped")
    assert len(err.strip().splitlines()) == 1
    step = load_checkpoint(run_dir / LAST)["step"]
    assert f"at step {step + 1}; stopped. The last good checkpoint is {run_dir / LAST}" in err
    ckpt = load_checkpoint(run_dir / LAST)
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values() if v.is_floating_point())


# --- checkpoints a user might hand over ----------------------------------------------


class Payload:
    def __reduce__(self):
        return print, ("unpickled!",)


def test_bad_checkpoints_are_exit_2(capsys, trained, tmp_path):
    ckpt = torch.load(trained / LAST, weights_only=True)
    future = tmp_path / "future.pt"
    torch.save({**ckpt, "format_version": 99}, future)
    code, _, err = run_cli(capsys, "evaluate", "--model", future, "--data", "synthetic",
                           "--device", "cpu")  # fmt: skip
    assert code == 2
    assert f"{future}: checkpoint format 99" in assert_one_line_error(err, "evaluate")

    evil = tmp_path / "evil.pt"
    torch.save({**ckpt, "extra": Payload()}, evil)
    code, out, err = run_cli(capsys, "evaluate", "--model", evil, "--data", "synthetic",
                             "--device", "cpu")  # fmt: skip
    assert code == 2
    assert f"{evil}: not a readable checkpoint" in assert_one_line_error(err, "evaluate")
    assert "unpickled!" not in out

    code, _, err = run_cli(capsys, "evaluate", "--model", tmp_path / "nothing.pt", "--data",
                           "synthetic")  # fmt: skip
    assert code == 2
    assert "no such checkpoint or run folder" in assert_one_line_error(err, "evaluate")


# --- predict and animate -------------------------------------------------------------


def test_predict_writes_observed_truth_and_prediction(capsys, trained, tmp_path, synthetic):
    windows = protocol.load_windows(synthetic, 5, ["walking"]).actions["walking"]
    out = tmp_path / "pred.npz"
    code, stdout, err = run_cli(capsys, "predict", "--model", trained, "--data", "synthetic",
                                "--subject", "5", "--action", "walking", "--window", "0,2",
                                "--horizon", "6", "--device", "cpu", "--out", out)  # fmt: skip
    assert code == 0, err
    with np.load(out) as npz:
        assert npz["observed"].shape == (2, 50, 99)
        assert npz["ground_truth"].shape == npz["prediction"].shape == (2, 6, 99)
        np.testing.assert_array_equal(npz["observed"], windows.observed[[0, 2]])
        np.testing.assert_array_equal(npz["ground_truth"], windows.future[[0, 2], :6])
        np.testing.assert_array_equal(npz["starts"], np.array(windows.starts)[[0, 2]])
        want = load_run(trained).predictor()(windows.observed[[0, 2]], 6)
        np.testing.assert_array_equal(npz["prediction"], want)
        assert str(npz["model"]) == "SC-RNN" and int(npz["subject"]) == 5
    assert f"wrote {out}: 2 window(s) of walking, 6 frames ahead" in stdout


def test_predict_every_window_with_zero_velocity(capsys, tmp_path, synthetic):
    windows = protocol.load_windows(synthetic, 5, ["eating"]).actions["eating"]
    out = tmp_path / "zv.npz"
    code, _, err = run_cli(capsys, "predict", "--model", "zero-velocity", "--data",
                           "synthetic", "--subject", "5", "--action", "eating", "--horizon",
                           "3", "--out", out)  # fmt: skip
    assert code == 0, err
    with np.load(out) as npz:
        assert npz["observed"].shape == (8, 50, 99)
        assert npz["ground_truth"].shape == npz["prediction"].shape == (8, 3, 99)
        np.testing.assert_array_equal(
            npz["prediction"], np.repeat(windows.observed[:, -1:], 3, axis=1)
        )


def test_predict_of_an_action_the_data_lacks_is_exit_2(capsys, tmp_path):
    code, _, err = run_cli(capsys, "predict", "--model", "zero-velocity", "--data",
                           "synthetic", "--subject", "5", "--action", "smoking", "--out",
                           tmp_path / "p.npz")  # fmt: skip
    assert code == 2
    assert "action smoking of S5 cannot be scored" in assert_one_line_error(err, "predict")


def test_animate_writes_a_gif(capsys, tmp_path):
    from PIL import Image

    out = tmp_path / "x.gif"
    code, stdout, err = run_cli(capsys, "animate", "--model", "zero-velocity", "--data",
                                "synthetic", "--subject", "5", "--out", out, "--horizon",
                                "5")  # fmt: skip
    assert code == 0, err
    assert out.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with Image.open(out) as gif:
        assert gif.n_frames > 5
    assert f"wrote {out}" in stdout


# --- real data -----------------------------------------------------------------------


@pytest.mark.real_data
def test_evaluate_zero_velocity_on_s11_matches_the_reference(capsys, h36m_root, expected_dir,
                                                             tmp_path):  # fmt: skip
    out = tmp_path / "zv11.json"
    code, _, err = run_cli(capsys, "evaluate", "--model", "zero-velocity", "--data", h36m_root,
                           "--subject", "11", "--json", out)  # fmt: skip
    assert code == 0, err
    got = json.loads(out.read_text())
    want = json.loads((Path(h36m_root).parent.parent / "expected" /
                       "zero_velocity_S11.json").read_text())  # fmt: skip
    assert set(got) == set(want) | {"mpjpe_mm"}
    assert got["subject"] == want["subject"] and got["windows"] == want["windows"]
    assert got["horizons_ms"] == want["horizons_ms"]
    assert got["starts"] == want["starts"]
    assert set(got["unscored"]) == set(want["unscored"])
    assert list(got["actions"]) == list(want["actions"])
    for action, row in want["actions"].items():
        for ms, v in row.items():
            assert math.isclose(got["actions"][action][ms], v, abs_tol=1e-3), (action, ms)
    for ms, v in want["average"].items():
        assert math.isclose(got["average"][ms], v, abs_tol=1e-3), ms
    mpjpe = expected_dir / "zero_velocity_S11_mpjpe.json"
    if mpjpe.is_file():
        want_mm = json.loads(mpjpe.read_text())
        for ms, v in want_mm["average"].items():
            assert math.isclose(got["mpjpe_mm"]["average"][ms], v, abs_tol=1e-3), ms


# --- mistakes a user makes ------------------------------------------------------------


def test_training_into_a_folder_that_holds_a_run_is_refused(capsys, trained, tmp_path):
    run_dir = tmp_path / "kept"
    shutil.copytree(trained, run_dir)
    before = (run_dir / LAST).read_bytes()
    code, _, err = run_cli(capsys, "train", *TINY, "--iterations", "1", "--out", run_dir)
    assert code == 2 and "--resume" in assert_one_line_error(err, "train")
    assert (run_dir / LAST).read_bytes() == before  # the old run is untouched
    code, _, err = run_cli(capsys, "train", *TINY, "--iterations", "1", "--out", run_dir,
                           "--overwrite", "--validation-subject", "-1")  # fmt: skip
    assert code == 0, err
    assert load_checkpoint(run_dir)["step"] == 1
    assert not (run_dir / "best.pt").exists()  # nothing of the old run is left to be taken


@pytest.mark.parametrize("text", ["False", "false", "FALSE"])
def test_set_reads_python_and_json_booleans(capsys, tmp_path, text):
    from scrnn_lite.cli import _parse_value

    assert _parse_value(text) is False
    assert _parse_value("None") is None and _parse_value("[1, 6]") == [1, 6]


@pytest.mark.parametrize(
    "setting, named",
    [("model.residual=no", "residual"), ("model.hidden_size=abc", "hidden_size"),
     ("train.learning_rate=1e-3x", "learning_rate"), ("model.hidden_size=32.5", "hidden_size")],
)  # fmt: skip
def test_a_value_of_the_wrong_type_is_exit_2_naming_the_key(capsys, tmp_path, setting, named):
    code, _, err = run_cli(capsys, "train", *TINY, "--out", tmp_path / "x", "--set", setting)
    assert code == 2 and named in assert_one_line_error(err, "train")


def test_sc_rnn_switches_on_a_baseline_are_refused(capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "--model", "resgru", "--ablation", "no-sca",
                           "--out", tmp_path / "x", "--quiet")  # fmt: skip
    assert code == 2 and "resgru" in assert_one_line_error(err, "train")


def test_config_file_and_model_flag_together_are_refused(capsys, trained, tmp_path):
    code, _, err = run_cli(capsys, "train", "--config", trained / "config.json", "--model",
                           "resgru", "--out", tmp_path / "x", "--quiet")  # fmt: skip
    assert code == 2 and "--config" in assert_one_line_error(err, "train")


# --- bad invocations: one line, exit 2, nothing of the user's touched -------------------

ZV = ["--model", "zero-velocity", "--data", "synthetic"]
NO_ROOM = "the disk is full (no space left on device)"

# (argv with {tmp} for the test's folder, a part of the one-line message)
BAD_INVOCATIONS = [
    # output destinations
    (["evaluate", *ZV, "--json", "{tmp}"], "--json {tmp}: is a folder; give a file name"),
    (["evaluate", *ZV, "--csv", "{tmp}/gone/x.csv"],
     "--csv {tmp}/gone/x.csv: the folder {tmp}/gone does not exist; create it first"),
    (["evaluate", *ZV, "--markdown", "{tmp}/afile/x.md"],
     "--markdown {tmp}/afile/x.md: {tmp}/afile is not a folder"),
    (["evaluate", *ZV, "--json", "{tmp}/mine.json", "--csv", "{tmp}/mine.json"],
     "--json and --csv name the same file {tmp}/mine.json"),
    (["predict", *ZV, "--out", "{tmp}"], "--out {tmp}: is a folder"),
    (["animate", *ZV, "--out", "{tmp}/gone/x.gif"], "the folder {tmp}/gone does not exist"),
    (["bench", "--json", "{tmp}/gone/b.json"], "--json {tmp}/gone/b.json: the folder"),
    (["train", "--data", "synthetic", "--quiet", "--out", "{tmp}/afile"],
     "--out {tmp}/afile: is a file, not a folder"),
    (["data", "synth", "{tmp}/afile"], "{tmp}/afile: is a file, not a folder"),
    (["demo", "--out", "{tmp}/afile/demo"],
     "--out {tmp}/afile/demo: cannot be created: {tmp}/afile is a file, not a folder"),
    # indices and horizons
    (["evaluate", *ZV, "--horizons", "80,4040"],
     "--horizons: horizon 4040 ms is past the 4000 ms of ground truth of a window"),
    (["predict", *ZV, "--window", "99", "--out", "{tmp}/p.npz"],
     "--window 99: walking of S5 has 8 windows (srnn8); choose from 0 to 7"),
    (["predict", *ZV, "--window", "0,-1", "--out", "{tmp}/p.npz"], "--window -1: walking of S5"),
    (["predict", *ZV, "--horizon", "0", "--out", "{tmp}/p.npz"],
     "--horizon 0: choose from 1 to 100 frames (a window holds 4000 ms of ground truth"),
    (["predict", *ZV, "--horizon", "101", "--out", "{tmp}/p.npz"], "--horizon 101: choose from"),
    (["animate", *ZV, "--window", "8", "--out", "{tmp}/x.gif"], "--window 8: walking of S5"),
    (["animate", *ZV, "--window", "0,1", "--out", "{tmp}/x.gif"],
     "--window 0,1: animate draws one window; give one index from 0 to 7"),
    (["animate", *ZV, "--horizon", "101", "--out", "{tmp}/x.gif"], "--horizon 101: choose"),
    # formats
    (["animate", *ZV, "--out", "{tmp}/x.mp4"],
     "{tmp}/x.mp4: .mp4 is not an animation format; supported: .gif, .html, .htm"),
    (["animate", *ZV, "--out", "{tmp}/x"], "{tmp}/x: no extension; supported: .gif, .html"),
    (["train", "--config", "{tmp}/bad.json", "--out", "{tmp}/run"],
     "--config {tmp}/bad.json, line 3, column 3: not valid JSON (Expecting property name"),
    (["train", "--config", "{tmp}/list.json", "--out", "{tmp}/run"],
     '--config {tmp}/list.json: expected a JSON object with "model" and "train", got a list'),
    # data folders
    (["data", "check", "{tmp}/empty"], "{tmp}/empty: no recordings (expected ROOT/S1/"),
    (["evaluate", "--model", "zero-velocity", "--data", "{tmp}/empty"], "no recordings"),
]  # fmt: skip


def user_folder(tmp_path: Path) -> Path:
    """A folder of the user's: files the bad invocations must leave as they are."""
    (tmp_path / "afile").write_text("mine")
    (tmp_path / "mine.json").write_text('{"mine": 1}')
    (tmp_path / "empty").mkdir()
    (tmp_path / "bad.json").write_text('{"model": {"model": "resgru"},\n "train": {\n  ,}}')
    (tmp_path / "list.json").write_text("[1, 2]")
    return tmp_path


def snapshot(folder: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None
            for p in sorted(folder.rglob("*"))}  # fmt: skip


@pytest.mark.parametrize("argv, message", BAD_INVOCATIONS)
def test_a_bad_invocation_is_one_line_exit_2_and_touches_nothing(capsys, tmp_path, argv,
                                                                 message):  # fmt: skip
    folder = user_folder(tmp_path)
    before = snapshot(folder)
    code, out, err = run_cli(capsys, *[a.format(tmp=folder) for a in argv])
    assert code == 2, err
    assert_one_line_error(err, argv[0])
    assert len(err.strip().splitlines()) == 1
    assert message.format(tmp=folder) in err
    assert snapshot(folder) == before  # nothing written, nothing removed, nothing left over


@pytest.mark.parametrize(
    "argv",
    [["evaluate", *ZV], ["predict", *ZV, "--out", "{tmp}/p.npz"],
     ["animate", *ZV, "--out", "{tmp}/x.gif"], ["train", *TINY, "--out", "{tmp}/run"],
     ["bench", "--configs", "workshop"]],
)  # fmt: skip
def test_device_cuda_without_cuda_says_so(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    argv = [a.format(tmp=tmp_path) for a in argv]
    code, _, err = run_cli(capsys, *argv, "--device", "cuda")
    assert code == 2
    assert "--device cuda: no CUDA device is available here" in assert_one_line_error(err, argv[0])
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_keeps_the_previous_results(capsys, tmp_path, monkeypatch):
    import errno
    import os

    out = tmp_path / "zv.json"
    out.write_text("the previous results")

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    code, _, err = run_cli(capsys, "evaluate", *ZV, "--horizons", "80", "--json", out)
    assert code == 2
    assert f"--json {out}: {NO_ROOM}" in assert_one_line_error(err, "evaluate")
    assert snapshot(tmp_path) == {"zv.json": b"the previous results"}


def test_predict_writes_the_path_it_names_and_says_it(capsys, tmp_path):
    out = tmp_path / "predictions"  # no .npz: numpy alone would write predictions.npz
    code, stdout, err = run_cli(capsys, "predict", *ZV, "--horizon", "100", "--window", "7",
                                "--out", out)  # fmt: skip
    assert code == 0, err
    assert [p.name for p in tmp_path.iterdir()] == ["predictions"]
    assert stdout.startswith(f"wrote {out}: 1 window(s) of walking, 100 frames ahead")
    with np.load(out) as npz:  # the longest horizon: every frame of the ground truth
        assert npz["ground_truth"].shape == npz["prediction"].shape == (1, 100, 99)


def test_a_damaged_checkpoint_is_refused_by_evaluate_and_resume(capsys, trained, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    data = bytearray((run_dir / LAST).read_bytes())
    rng = np.random.default_rng(0)
    for i in rng.integers(len(data) // 3, 2 * len(data) // 3, 2000):
        data[i] ^= 0xFF
    (run_dir / LAST).write_bytes(bytes(data))
    before = snapshot(run_dir)
    for argv in (["evaluate", "--model", run_dir / LAST, "--data", "synthetic"],
                 ["train", "--resume", run_dir, "--iterations", "6", "--quiet"]):  # fmt: skip
        code, _, err = run_cli(capsys, *argv)
        assert code == 2
        msg = assert_one_line_error(err, argv[0])
        assert f"{run_dir / LAST}: " in msg and "damaged" in msg
    assert snapshot(run_dir) == before


def test_a_log_line_cut_short_is_repaired_with_one_warning(capsys, trained, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    log = run_dir / "log.jsonl"
    n = len(log.read_text().splitlines())
    with open(log, "a") as f:
        f.write('{"step": 4, "lo')
    code, _, err = run_cli(capsys, "train", "--resume", run_dir, "--iterations", "4", "--quiet")
    assert code == 0, err
    assert err.splitlines() == [
        "resuming with train.iterations = 4 (was 3)",
        f"scrnn train: warning: {log}, line {n + 1}: the last line was cut short "
        "(the run was stopped while writing it); it is dropped",
    ]
    assert [r["step"] for r in log_rows(run_dir) if "loss" in r] == [1, 2, 3, 4]


def test_data_check_reports_the_layout_and_exits_1(capsys, tmp_path):
    root = tmp_path / "ROOT"
    assert main(["data", "synth", str(root), "--subjects", "5"]) == 0
    (root / "S6.tar").write_bytes(b"")
    code, stdout, err = run_cli(capsys, "data", "check", root, "--quiet")
    assert code == 1, err
    assert (
        "layout: S6.tar: named like a subject but not a folder S{n}; the reader skips it" in stdout
    )


@pytest.mark.parametrize(
    "argv",
    [["data", "check", "{root}"], ["evaluate", "--model", "zero-velocity", "--data", "{root}"]],
)
def test_a_subject_folder_that_may_not_be_read_is_one_line(capsys, tmp_path, deny_access, argv):
    root = tmp_path / "ROOT"
    assert main(["data", "synth", str(root), "--subjects", "5,6", "--frames", "400"]) == 0
    deny_access(root / "S6")  # simulated under root (see the fixture)
    code, _, err = run_cli(capsys, *[a.format(root=root) for a in argv])
    assert code == 2
    assert f"{root / 'S6'}: permission denied: this user may not read the folder" in (
        assert_one_line_error(err, argv[0])
    )


def test_scrnn_debug_shows_the_traceback_of_a_user_error(monkeypatch, tmp_path):
    assert main(["evaluate", "--model", "zero-velocity", "--data", str(tmp_path / "no")]) == 2
    monkeypatch.setenv("SCRNN_DEBUG", "1")
    with pytest.raises(DataError):
        main(["evaluate", "--model", "zero-velocity", "--data", str(tmp_path / "no")])


# --- an output never replaces an input ------------------------------------------------

# (argv, the output's flag and path, what the message calls the input); {run} is a copy of
# a trained run, {root} a data folder, {link} a link to the run's best.pt
OUTPUT_ON_INPUT = [
    (["evaluate", "--model", "{run}", "--data", "synthetic", "--json", "{run}/best.pt"],
     "--json {run}/best.pt", "a file of the run folder --model {run}"),
    (["evaluate", "--model", "{run}", "--data", "synthetic", "--csv", "{run}/metrics.json"],
     "--csv {run}/metrics.json", "a file of the run folder --model {run}"),
    (["evaluate", "--model", "{run}", "--data", "synthetic", "--markdown", "{run}/loss.png"],
     "--markdown {run}/loss.png", "a file of the run folder --model {run}"),
    (["evaluate", "--model", "{run}/last.pt", "--data", "synthetic", "--json", "{run}/last.pt"],
     "--json {run}/last.pt", "the checkpoint --model {run}/last.pt"),
    (["evaluate", "--model", "{run}/best.pt", "--data", "synthetic", "--json", "{run}/log.jsonl"],
     "--json {run}/log.jsonl", "a file of the run folder of --model {run}/best.pt"),
    (["evaluate", "--model", "{run}", "--data", "synthetic", "--json", "{link}"],
     "--json {link}", "a file of the run folder --model {run}"),
    (["evaluate", "--model", "run", "--data", "synthetic", "--json", "run/../run/best.pt"],
     "--json run/../run/best.pt", "a file of the run folder --model run"),
    (["evaluate", "--model", "zero-velocity", "--data", "{root}", "--json",
      "{root}/S5/walking_1.txt"],
     "--json {root}/S5/walking_1.txt", "a file of the data folder --data {root}"),
    (["evaluate", "--model", "zero-velocity", "--data", "{root}", "--csv",
      "{root}/S5/posing_1.txt.gz"],
     "--csv {root}/S5/posing_1.txt.gz", "a file of the data folder --data {root}"),
    (["evaluate", "--model", "zero-velocity", "--data", "{root}", "--csv", "{root}/notes.md"],
     "--csv {root}/notes.md", "a file of the data folder --data {root}"),
    (["predict", "--model", "{run}", "--data", "synthetic", "--out", "{run}/last.pt"],
     "--out {run}/last.pt", "a file of the run folder --model {run}"),
    (["predict", "--model", "zero-velocity", "--data", "{root}", "--out",
      "{root}/S5/walking_2.txt"],
     "--out {root}/S5/walking_2.txt", "a file of the data folder --data {root}"),
    (["animate", "--model", "zero-velocity", "--model", "{run}", "--data", "synthetic", "--out",
      "{run}/config.json"],
     "--out {run}/config.json", "a file of the run folder --model {run}"),
]  # fmt: skip


@pytest.mark.parametrize("argv, output, what", OUTPUT_ON_INPUT)
def test_an_output_naming_an_input_is_refused(capsys, trained, tmp_path, monkeypatch, argv,
                                              output, what):  # fmt: skip
    run, root = tmp_path / "run", tmp_path / "root"
    shutil.copytree(trained, run)
    from data_tools.synthetic import write_dataset

    write_dataset(root, subjects=(5,), n_frames=400)
    (root / "notes.md").write_text("mine")
    (tmp_path / "link").symlink_to(run / "best.pt")
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    names = {"run": run, "root": root, "link": tmp_path / "link"}
    code, out, err = run_cli(capsys, *[a.format(**names) for a in argv])
    assert code == 2, err
    assert err == (
        f"scrnn {argv[0]}: error: {output.format(**names)}: that is {what.format(**names)}, "
        "which this command reads; an output never replaces an input: choose another file\n"
    )
    assert snapshot(tmp_path) == before


OUTPUT_FOLDER_IN_DATA = [
    (["train", "--data", "{root}", "--model", "zero-velocity", "--out", "{root}/runs/zv"],
     "--out {root}/runs/zv", "lies in {real}, which is"),
    (["train", "--data", "{root}", "--model", "resgru", "--out", "{root}"],
     "--out {root}", "is"),
    (["reproduce", "--preset", "test", "--data", "{root}", "--out", "{root}/S5",
      "--only", "zero-velocity", "--quiet"],
     "--out {root}/S5", "lies in {real}, which is"),
]  # fmt: skip


@pytest.mark.parametrize("argv, output, where", OUTPUT_FOLDER_IN_DATA)
def test_an_output_folder_in_the_data_folder_is_refused(capsys, tmp_path, monkeypatch, argv,
                                                        output, where):  # fmt: skip
    """Run folders inside the data would mix with the recordings (the reader then meets
    folders where it expects S{n}/ and files): refused before anything is written."""
    from data_tools.synthetic import write_dataset

    root = tmp_path / "root"
    write_dataset(root, subjects=(5,), n_frames=400)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    names = {"root": "root", "real": root}
    code, _, err = run_cli(capsys, *[a.format(**names) for a in argv])
    assert code == 2, err
    assert err == (
        f"scrnn {argv[0]}: error: {output.format(**names)}: that {where.format(**names)} the "
        "data folder --data root, which this command reads; an output never goes into an "
        "input: choose a folder outside it\n"
    )
    assert snapshot(tmp_path) == before


def test_a_run_folder_in_the_data_folder_is_refused_from_python_too(tmp_path):
    from data_tools.synthetic import write_dataset
    from scrnn_lite.config import RunConfig, TrainConfig, model_config
    from scrnn_lite.errors import ConfigError
    from scrnn_lite.train import train

    root = write_dataset(tmp_path / "root", subjects=(5,), n_frames=400)
    run = RunConfig(model_config("zero-velocity"), TrainConfig(data=str(root), iterations=1))
    with pytest.raises(ConfigError, match="an output never goes into an input"):
        train(run, root / "S5" / "run", progress=False)
    assert not (root / "S5" / "run").exists()


def test_an_output_beside_a_run_is_not_an_input(capsys, trained, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    code, _, err = run_cli(capsys, "evaluate", "--model", run, "--data", "synthetic",
                           "--horizons", "80", "--json", run / "eval.json")  # fmt: skip
    assert code == 0, err
    assert json.loads((run / "eval.json").read_text())["horizons_ms"] == [80]


def test_the_shipped_checkpoint_is_never_an_output(capsys, tmp_path):
    from scrnn_lite.pretrained import pretrained_path

    link = tmp_path / "shipped.pt"  # through a link: the shipped file itself stays out of reach
    link.symlink_to(pretrained_path("scrnn-synthetic"))
    code, _, err = run_cli(capsys, "evaluate", "--model", "pretrained:scrnn-synthetic", "--data",
                           "synthetic", "--json", link)  # fmt: skip
    assert code == 2
    assert err == (
        f"scrnn evaluate: error: --json {link}: that is the shipped checkpoint --model "
        "pretrained:scrnn-synthetic, which this command reads; an output never replaces an "
        "input: choose another file\n"
    )
    assert link.is_symlink()
