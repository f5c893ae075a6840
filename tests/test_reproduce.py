"""Tests of ``scrnn reproduce``: the study's runs, the tiny preset end to end on synthetic
motion, skipping finished runs, resuming unfinished ones, the report's tables beside the
paper's numbers, and the S11 label when the data has no S5."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import torch

from data_tools import protocol
from data_tools.dataset import MemoryDataset, open_dataset
from data_tools.synthetic import generate
from scrnn_lite.checkpoint import LAST, config_differences, load_checkpoint
from scrnn_lite.cli import main
from scrnn_lite.config import RunConfig, TrainConfig, model_config
from scrnn_lite.errors import ConfigError
from scrnn_lite.evaluate import evaluate, load_run, paper_tables
from scrnn_lite.registry import build_model
from scrnn_lite.study import CORE, PRESETS, RESULTS, reproduce, select, study_runs
from scrnn_lite.study.jobs import threads_per_job
from scrnn_lite.study.running import _segments_seconds
from scrnn_lite.train import train

RUNS = "zero-velocity,resgru,scrnn,scrnn-residual"


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def read(path) -> dict:
    return json.loads(path.read_text())


def runs_by_name(preset: str = "test") -> dict:
    return {r.name: r for r in study_runs(PRESETS[preset], "synthetic")}


@pytest.fixture(scope="module")
def synthetic():
    return open_dataset("synthetic")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The tiny preset's zero-velocity, Res-GRU, SC-RNN and SC-RNN with residual on
    synthetic motion."""
    out = tmp_path_factory.mktemp("study")
    argv = ["reproduce", "--preset", "test", "--out", str(out), "--only", RUNS]
    assert main(argv + ["--data", "synthetic", "--quiet"]) == 0
    return out


# --- the runs ------------------------------------------------------------------------


def test_the_study_has_every_run_the_issue_lists():
    names = set(runs_by_name("paper"))
    assert names == {
        "zero-velocity",
        "damped-velocity",
        "erd",
        "lstm3lr",
        "resgru",
        "mhu",
        "scrnn",
        "scrnn-no-sca",
        "scrnn-no-skeleton-attention",
        "scrnn-no-joint-attention",
        "scrnn-order-id",
        "scrnn-order-surrounding",
        "scrnn-residual",
        "scrnn-left3x3",
        "scrnn-literal",
        "scrnn-mse",
        "scrnn-adam",
        "scrnn-long",
        "resgru-long",
    }
    # under Adam the optimiser comparison is the paper's SGD
    assert "scrnn-sgd" in runs_by_name("cpu") and "scrnn-adam" not in runs_by_name("cpu")
    assert set(CORE) - {"scrnn-base"} <= names  # the base of a preset with base changes


def test_the_paper_preset_is_sec_4_2_with_the_notes_defaults():
    runs = runs_by_name("paper")
    assert runs["scrnn"].run.model == model_config("scrnn")
    assert runs["scrnn"].run.train == TrainConfig(data="synthetic")  # the notes' item 11
    assert runs["resgru"].run.model == model_config("resgru")
    assert runs["erd"].run.model.hidden_size == 1000
    long_ = runs["scrnn-long"].run.train
    assert long_.n_future == 25 and long_.effective_gram_weight == 0.002
    assert runs["resgru-long"].run.train.n_future == 25


@pytest.mark.parametrize("preset", ["paper", "cpu", "test"])
def test_each_comparison_changes_one_switch_of_the_run_it_names(preset):
    runs = runs_by_name(preset)
    expected = {
        "scrnn-residual": ["model.residual"],
        "scrnn-left3x3": ["model.spatial_weights"],
        "scrnn-literal": ["model.hidden_reading"],
        "scrnn-mse": ["train.objective"],
        "scrnn-no-sca": ["model.ablation"],
        "scrnn-no-skeleton-attention": ["model.ablation"],
        "scrnn-no-joint-attention": ["model.ablation"],
        "scrnn-order-id": ["model.joint_order"],
        "scrnn-order-surrounding": ["model.joint_order"],
    }
    for name, keys in expected.items():
        sr = runs[name]
        other = runs[sr.compares_with]
        diffs = config_differences(other.run.to_dict(), sr.run.to_dict())
        assert [d.split(":")[0] for d in diffs] == keys, (name, diffs)
    opt = next(r for n, r in runs.items() if n in ("scrnn-sgd", "scrnn-adam"))
    diffs = config_differences(runs[opt.compares_with].run.to_dict(), opt.run.to_dict())
    keys = {d.split(":")[0] for d in diffs}
    assert "train.optimizer" in keys
    assert keys <= {"train.optimizer", "train.learning_rate", "train.momentum"}


def test_every_reading_run_of_the_metric_preset_changes_only_what_it_says():
    runs = runs_by_name("cpu-metric")
    for name, _model, mc, tc, _ in PRESETS["cpu-metric"].reading_runs:
        sr = runs[name]
        other = runs[sr.compares_with]
        diffs = config_differences(other.run.to_dict(), sr.run.to_dict())
        keys = {f"model.{k}" for k in mc} | {f"train.{k}" for k in tc}
        assert {d.split(":")[0] for d in diffs} == keys, (name, diffs)
    # one named after an earlier reading run is that run plus its change, against it
    no_sca = runs["scrnn-damped-joint-scale-no-sca"]
    assert no_sca.compares_with == "scrnn-damped-joint-scale"
    assert no_sca.run.model.residual_start == "damped" and no_sca.run.model.ablation == "no-sca"
    assert no_sca.row == (
        "SC-RNN (residual_start = damped, start_scale = joint_term, ablation = no-sca)"
    )


def test_the_comparison_base_of_a_preset_that_names_one():
    runs = runs_by_name("cpu")
    assert runs["scrnn"].run.model == model_config("scrnn", hidden_size=256)  # notes' defaults
    assert runs["scrnn-left3x3"].compares_with == "scrnn-residual"
    assert runs["scrnn-left3x3"].run.model.residual is True
    assert runs["scrnn-residual"].table2_row == "Traveling-based sequence"
    assert runs["scrnn-long"].run.model == runs["scrnn-residual"].run.model


def test_every_run_of_the_tiny_preset_builds(synthetic):
    used = np.arange(6, 99)
    for sr in study_runs(PRESETS["test"], "synthetic"):
        model = build_model(sr.run.model, used)
        assert sr.run.model.n_observed == 10, sr.name
        untrained = sr.name in ("zero-velocity", "damped-velocity")
        assert (sum(p.numel() for p in model.parameters()) > 0) == (not untrained)


def test_only_selects_in_study_order_and_names_unknown_runs():
    runs = study_runs(PRESETS["test"], "synthetic")
    assert [r.name for r in select(runs, ["scrnn", "zero-velocity"])] == ["zero-velocity", "scrnn"]
    core = [r.name for r in select(runs, ["core"])]
    present = set(CORE) - {"scrnn-base"}  # the test preset's base is scrnn-residual
    assert sorted(core) == sorted(present) and core == [r.name for r in runs if r.name in CORE]
    with pytest.raises(Exception, match=r"unknown run\(s\) \['scrnn-foo'\]"):
        select(runs, ["scrnn-foo"])


def test_training_seconds_add_up_over_resumes():
    rows = [
        {"step": 1, "elapsed_s": 1.0},
        {"step": 2, "elapsed_s": 3.0},
        {"step": 2, "val": 1},
        {"step": 3, "elapsed_s": 0.5},
        {"step": 4, "elapsed_s": 1.5},
    ]
    assert _segments_seconds(rows) == 4.5


# --- end to end ----------------------------------------------------------------------


def test_each_run_leaves_its_results_and_a_run_folder(study):
    for name in RUNS.split(","):
        r = read(study / name / RESULTS)
        assert r["name"] == name and r["preset"] == "test"
        assert (study / name / LAST).is_file()
        assert r["scoring"]["subject"] == 5 and r["scoring"]["subject_role"] == "test"
        assert set(r["scoring"]["scores"]) == {"srnn8", "srnn256"}
        assert set(r["scoring"]["scores"]["srnn8"]) == {"euler", "mpjpe_mm"}
        assert r["command"] == (
            f"scrnn reproduce --preset test --out {study} --only {name} --data synthetic"
        )
    assert read(study / "resgru" / RESULTS)["budget"]["sequences"] == 4 * 4
    assert read(study / "resgru" / RESULTS)["budget"]["steps"] == 4


def test_the_scores_are_those_of_the_selected_checkpoint(study, synthetic):
    for name, sets in (("resgru", ("srnn8", "srnn256")), ("scrnn", ("srnn8",))):
        r = read(study / name / RESULTS)
        loaded = load_run(study / name)
        assert r["scoring"]["step"] == loaded.checkpoint["step"]
        assert r["training"]["best_step"] == loaded.checkpoint["step"]
        for windows in sets:
            res = evaluate(loaded.predictor(), synthetic, 5, windows, protocol.SHORT_TERM_MS)
            got = r["scoring"]["scores"][windows]["euler"]["average"]
            assert got == {str(k): v for k, v in res["euler"].average.items()}
            got_mm = r["scoring"]["scores"][windows]["mpjpe_mm"]["average"]
            assert got_mm == {str(k): v for k, v in res["mpjpe_mm"].average.items()}


def test_zero_velocity_is_scored_at_every_horizon_as_the_protocol_does(study, synthetic):
    r = read(study / "zero-velocity" / RESULTS)
    direct = evaluate(protocol.zero_velocity, synthetic, 5, "srnn8")["euler"].average
    got = r["scoring"]["scores"]["srnn8"]["euler"]["average"]
    assert list(got) == [str(ms) for ms in protocol.HORIZONS_MS]
    for ms, v in direct.items():  # the run's predictor works in float32: normalised frames
        assert got[str(ms)] == pytest.approx(v, abs=1e-6)


def _table_row(report: str, first: str, source: str) -> list[str]:
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) > 2 and cells[0] == first and cells[1] == source:
            return cells[2:]
    raise AssertionError(f"no row {first!r} / {source!r}")


def test_the_report_puts_the_papers_rows_beside_the_measured_ones(study):
    report = (study / "report.md").read_text()
    paper = paper_tables()
    for heading in (
        "## Table 3",
        "## Table 2",
        "## Table 4",
        "## Readings that matter",
        "## 8 against 256 windows",
        "## MPJPE",
        "## Runs",
        "## Not run",
    ):
        assert heading in report
    t3 = paper["table3"]["Res-GRU [1]"]
    assert _table_row(report, "**Res-GRU [1]**", "paper, S5") == [
        f"{t3[str(ms)]:.2f}" for ms in protocol.HORIZONS_MS
    ]
    measured = read(study / "resgru" / RESULTS)["scoring"]["scores"]["srnn8"]["euler"]["average"]
    assert _table_row(report, "Res-GRU", "measured, S5") == [
        f"{measured[str(ms)]:.2f}" if str(ms) in measured else "-" for ms in protocol.HORIZONS_MS
    ]
    t2 = paper["table2"]["ID-based sequence"]
    assert _table_row(report, "**ID-based sequence**", "paper, S5") == [
        f"{t2[str(ms)]:.2f}" for ms in (80, 400, 720, 1000)
    ]
    # Table 4: action, method, source, values
    walking = paper["table4"]["SC-RNN"]["walking"]
    row = next(
        line
        for line in report.splitlines()
        if line.startswith("| walking | **SC-RNN** | paper, S5 |")
    )
    assert row.split("|")[4:-1] == [f" {walking[str(ms)]:.2f} " for ms in protocol.HORIZONS_MS]
    sc = read(study / "scrnn" / RESULTS)["scoring"]["scores"]["srnn8"]["euler"]["actions"]
    row = next(
        line
        for line in report.splitlines()
        if line.startswith("| walking | SC-RNN (notes' defaults) | measured, S5 |")
    )
    assert row.split("|")[4:8] == [f" {sc['walking'][str(ms)]:.2f} " for ms in (80, 160, 320, 400)]
    zv = paper["zero_velocity_martinez2017"]["walking"]
    row = next(
        line
        for line in report.splitlines()
        if line.startswith("| walking | zero-velocity | Martinez 2017, S5 |")
    )
    assert row.split("|")[4:8] == [f" {zv[str(ms)]:.2f} " for ms in (80, 160, 320, 400)]


def test_the_report_lists_the_runs_not_run_with_their_commands(study):
    report = (study / "report.md").read_text()
    tail = report.split("## Not run", 1)[1]
    for sr in study_runs(PRESETS["test"], "synthetic"):
        cmd = f"scrnn reproduce --preset test --out {study} --only {sr.name} --data synthetic"
        assert (f"`{cmd}`" in tail) == (sr.name not in RUNS.split(",")), sr.name
    summary = read(study / "results.json")
    assert sorted(summary["runs"]) == sorted(RUNS.split(","))
    assert summary["subject"] == 5 and summary["subject_role"] == "test"
    for plot in (
        "errors_average.png",
        "errors_per_action.png",
        "windows.png",
        "mpjpe.png",
        "validation.png",
        "errors_scrnn.png",
    ):
        assert (study / plot).stat().st_size > 1000
        assert f"]({plot})" in report


def test_the_readings_table_compares_with_the_named_run(study):
    report = (study / "report.md").read_text()
    section = report.split("## Readings that matter", 1)[1].split("\n## ", 1)[0]
    row = next(line for line in section.splitlines() if line.startswith("| scrnn-residual |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    scores = [read(study / n / RESULTS)["scoring"]["scores"] for n in ("scrnn-residual", "scrnn")]
    m8 = [np.mean(list(s["srnn8"]["euler"]["average"].values())) for s in scores]
    m256 = [np.mean(list(s["srnn256"]["euler"]["average"].values())) for s in scores]
    assert cells[:3] == ["scrnn-residual", "residual = True", "scrnn"]
    assert cells[7:] == [f"{m8[0]:.3f}", f"{m8[0] - m8[1]:+.3f}", f"{m256[0]:.3f}",
                         f"{m256[0] - m256[1]:+.3f}"]  # fmt: skip


def test_the_claims_are_counted_horizon_by_horizon(study):
    report = (study / "report.md").read_text()
    section = report.split("## The paper's claims", 1)[1].split("\n## ", 1)[0]
    rows = {
        cells[0]: cells[1:]
        for line in section.splitlines()
        if line.startswith("| ") and not line.startswith("| claim ")
        for cells in [[c.strip() for c in line.strip("|").split("|")]]
        if not set(cells[0]) <= {"-"}
    }
    sc, rg = (read(study / n / RESULTS)["scoring"]["scores"] for n in ("scrnn-residual", "resgru"))
    a, b = sc["srnn8"]["euler"]["average"], rg["srnn8"]["euler"]["average"]
    a256, b256 = sc["srnn256"]["euler"]["average"], rg["srnn256"]["euler"]["average"]
    row = rows["SC-RNN better than Res-GRU"]
    # the paper's Table 3 has SC-RNN below Res-GRU at all 8 horizons
    assert row[0] == "8 of 8"
    assert row[1] == f"{sum(a[ms] < b[ms] for ms in a)} of {len(a)}"
    assert row[2] == f"{sum(a256[ms] < b256[ms] for ms in a256)} of {len(a256)}"
    assert row[3:7] == [f"{a[str(ms)] - b[str(ms)]:+.3f}" for ms in protocol.SHORT_TERM_MS]
    assert row[7:] == [""] * 4  # no long-term run in this study
    assert rows["SC-RNN better than MHU"][1:3] == ["not run", "not run"]
    assert rows["SC-RNN better than zero-velocity"][0] == "not reported"
    assert "8 not measured (runs not run)." in section  # only two claims have both runs


def test_the_runs_table_gives_each_runs_budget_and_none_to_zero_velocity(study):
    report = (study / "report.md").read_text()
    section = report.split("## Runs", 1)[1].split("\n## ", 1)[0]
    rows = {
        cells[0]: cells
        for line in section.splitlines()
        if line.startswith("| ") and not line.startswith("| run ")
        for cells in [[c.strip() for c in line.strip("|").split("|")]]
        if not set(cells[0]) <= {"-"}
    }
    assert sorted(rows) == sorted(RUNS.split(","))
    # steps, batch x processes, sequences, optimiser, hidden
    assert rows["zero-velocity"][2:7] == ["0", "4 x 1", "0", "-", "-"]
    assert rows["resgru"][2:7] == ["4", "4 x 1", "16", "adam, 0.001", "8"]
    threads = torch.get_num_threads()
    assert f", {threads} thread{'s' if threads != 1 else ''}, cpu" in rows["resgru"][-1]


def test_the_sgd_run_says_its_change_once():
    sgd = runs_by_name("cpu")["scrnn-sgd"]
    assert sgd.change == "optimizer = sgd, learning_rate = 0.0005, momentum = 0.9"


# --- several runs at once ----------------------------------------------------------


def _scores(path) -> dict:
    return read(path / RESULTS)["scoring"]["scores"]


def test_jobs_run_side_by_side_and_score_as_one_at_a_time(study, tmp_path, capsys):
    """Two processes of one thread give each run the scores it has when the runs go one
    after another (the same seeds; only the threads' summation order may differ)."""
    out = tmp_path / "side-by-side"
    shutil.copytree(study / "zero-velocity", out / "zero-velocity")  # finished: skipped
    code, printed, _ = run_cli(capsys, "reproduce", "--preset", "test", "--out", out, "--only",
                               RUNS, "--data", "synthetic", "--jobs", "2", "--quiet")  # fmt: skip
    assert code == 0
    assert "[1/4] zero-velocity: finished already; skipped" in printed
    assert "3 run(s), 2 at a time, " in printed
    for name in ("resgru", "scrnn", "scrnn-residual"):
        assert re.search(rf"\[\d/4\] {name}: done: trained in ", printed), name
        got, want = _scores(out / name), _scores(study / name)
        for w in ("srnn8", "srnn256"):
            for m in ("euler", "mpjpe_mm"):
                g, e = got[w][m]["average"], want[w][m]["average"]
                assert g.keys() == e.keys()
                assert list(g.values()) == pytest.approx(list(e.values()), rel=1e-5), (name, w)
        assert read(out / name / RESULTS)["hardware"]["torch_threads"] == threads_per_job(2)
    assert (out / "zero-velocity" / RESULTS).read_bytes() == (
        study / "zero-velocity" / RESULTS
    ).read_bytes()
    assert sorted(read(out / "results.json")["runs"]) == sorted(RUNS.split(","))


def test_jobs_must_be_a_positive_count(tmp_path, capsys):
    code, _, err = run_cli(capsys, "reproduce", "--preset", "test", "--out", tmp_path,
                           "--data", "synthetic", "--jobs", "0")  # fmt: skip
    assert code == 2
    assert "--jobs 0" in err and ">= 1" in err


def test_each_job_gets_its_share_of_the_cores(monkeypatch):
    import scrnn_lite.study.jobs as rp

    monkeypatch.setattr(rp.os, "sched_getaffinity", lambda _: set(range(16)), raising=False)
    assert [threads_per_job(j) for j in (1, 2, 3, 16, 32)] == [16, 8, 5, 1, 1]


# --- skip and resume -----------------------------------------------------------------


def test_a_finished_run_is_skipped_not_retrained(study, capsys):
    before = {
        n: (
            (study / n / "log.jsonl").read_bytes(),
            (study / n / LAST).stat().st_mtime_ns,
            (study / n / RESULTS).read_bytes(),
        )
        for n in RUNS.split(",")
    }
    code, out, _ = run_cli(
        capsys,
        "reproduce",
        "--preset",
        "test",
        "--out",
        study,
        "--only",
        RUNS,
        "--data",
        "synthetic",
        "--quiet",
    )
    assert code == 0
    for i, n in enumerate(RUNS.split(","), 1):
        assert f"[{i}/4] {n}: finished already" in out
        after = (
            (study / n / "log.jsonl").read_bytes(),
            (study / n / LAST).stat().st_mtime_ns,
            (study / n / RESULTS).read_bytes(),
        )
        assert after == before[n], n


def test_an_unfinished_run_continues_from_its_checkpoint(tmp_path, capsys, synthetic):
    sr = runs_by_name()["resgru"]
    cut = RunConfig(sr.run.model, sr.run.train.replace(iterations=2))
    train(cut, tmp_path / "study" / "resgru", progress=False, dataset=synthetic)  # killed at 2
    assert load_checkpoint(tmp_path / "study" / "resgru" / LAST)["step"] == 2
    code, out, _ = run_cli(
        capsys,
        "reproduce",
        "--preset",
        "test",
        "--out",
        tmp_path / "study",
        "--only",
        "resgru",
        "--data",
        "synthetic",
        "--quiet",
    )
    assert code == 0
    assert "[1/1] resgru: Res-GRU; baseline; continuing from its last checkpoint" in out
    rows = [
        json.loads(x)
        for x in (tmp_path / "study" / "resgru" / "log.jsonl").read_text().splitlines()
    ]
    assert [r["step"] for r in rows if "loss" in r] == [1, 2, 3, 4]  # steps 1-2 not redone
    assert read(tmp_path / "study" / "resgru" / RESULTS)["training"]["resumed_at_step"] == 2
    # the same weights as a run never interrupted
    train(sr.run, tmp_path / "straight", progress=False, dataset=synthetic)
    a = load_checkpoint(tmp_path / "study" / "resgru" / LAST)["model"]
    b = load_checkpoint(tmp_path / "straight" / LAST)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_stopped_before_its_first_checkpoint_starts_again(tmp_path, capsys, synthetic):
    """What a stop in the first steps leaves (the run's files, no last.pt) does not block
    "run the command again": the run starts afresh; a file of the user's still blocks."""
    run_dir = tmp_path / "study" / "resgru"
    run_dir.mkdir(parents=True)
    for name in ("config.json", "meta.json", "stats.json", "log.jsonl"):
        (run_dir / name).write_text("{}\n" if name != "log.jsonl" else "")
    args = ("reproduce", "--preset", "test", "--out", tmp_path / "study", "--only", "resgru",
            "--data", "synthetic", "--quiet")  # fmt: skip
    code, out, err = run_cli(capsys, *args)
    assert code == 0, err
    assert read(run_dir / RESULTS)["training"]["resumed_at_step"] is None
    assert load_checkpoint(run_dir / LAST)["step"] == 4
    other = tmp_path / "study" / "mhu"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code, out, err = run_cli(capsys, *args[:6], "mhu", *args[7:])
    assert code == 3 and "notes.txt" in out and (other / "notes.txt").read_text() == "mine"
    assert err.startswith("scrnn reproduce: stopped: mhu")


def test_a_finished_run_of_another_config_is_refused_naming_the_key(study, tmp_path, capsys):
    out = tmp_path / "s"
    shutil.copytree(study, out)
    path = out / "zero-velocity" / RESULTS
    r = read(path)
    r["config"]["train"]["seed"] = 7
    path.write_text(json.dumps(r))
    code, said, err = run_cli(
        capsys,
        "reproduce",
        "--preset",
        "test",
        "--out",
        out,
        "--only",
        "zero-velocity",
        "--data",
        "synthetic",
    )
    assert code == 3 and "Traceback" not in err  # that run stops; a study would go on
    assert err.startswith("scrnn reproduce: stopped: zero-velocity")
    assert "[1/1] zero-velocity: stopped: " in said and "train.seed: 7 -> 0" in said


def test_only_an_unknown_run_is_exit_2(capsys, tmp_path):
    code, _, err = run_cli(
        capsys,
        "reproduce",
        "--preset",
        "test",
        "--out",
        tmp_path,
        "--only",
        "scrnn-nope",
        "--data",
        "synthetic",
    )
    assert code == 2 and "scrnn-nope" in err and "Traceback" not in err


def test_list_prints_the_runs(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "reproduce", "--preset", "cpu", "--out", tmp_path, "--list")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert names == [r.name for r in study_runs(PRESETS["cpu"], "ROOT")]
    assert re.search(r"^scrnn-left3x3\s+core ", out, re.M)


# --- without S5 ----------------------------------------------------------------------


def test_without_s5_the_report_says_s11_is_the_validation_subject(tmp_path):
    no_s5 = MemoryDataset(generate(subjects=(1, 6, 7, 8, 9, 11)), name="synthetic-no-s5")
    lines = []
    reproduce(
        "test",
        tmp_path,
        "synthetic",
        only=["zero-velocity"],
        dataset=no_s5,
        progress=False,
        say=lines.append,
    )
    r = read(tmp_path / "zero-velocity" / RESULTS)
    assert r["scoring"]["subject"] == 11 and r["scoring"]["subject_role"] == "validation"
    report = (tmp_path / "report.md").read_text()
    assert "S11, the validation subject, which also selected the checkpoints" in report
    assert "S5, the paper's test subject, is not in this data" in report
    assert "| zero-velocity | measured, S11 |" in report and "measured, S5" not in report
    assert any("S11 (validation) srnn8" in line for line in lines)


def test_under_torchrun_each_process_draws_its_share_of_the_batch():
    p = PRESETS["cpu"]
    for world in (1, 2):
        runs = study_runs(p, "ROOT", world_size=world)
        assert {r.run.train.batch_size for r in runs} == {p.batch_size // world}
    with pytest.raises(Exception, match="does not split over 3 processes"):
        study_runs(PRESETS["test"], "ROOT", world_size=3)


def test_a_scaled_preset_keeps_its_schedule_in_proportion_and_says_so():
    from pathlib import Path

    from scrnn_lite.study import PRESETS, command

    cpu = PRESETS["cpu"]
    half = cpu.scaled(cpu.iterations // 2)
    assert half.iterations == cpu.iterations // 2 and half.scaled_from == cpu.iterations
    assert half.lr_decay_every * 2 == cpu.lr_decay_every
    assert half.validate_every * 2 == cpu.validate_every
    assert "scaled to" in half.description and half.name == "cpu"
    line = command(half, Path("study"), "resgru", "ROOT", 1)
    assert line.endswith(f"--data ROOT --iterations {half.iterations}")
    assert "--iterations" not in command(cpu, Path("study"), "resgru", "ROOT", 1)


def test_a_log_line_cut_by_a_kill_does_not_stop_the_study(tmp_path, capsys, synthetic):
    """A kill while the log was written leaves a cut last line: the study continues the
    run (the line is dropped with a warning), as ``train --resume`` does."""
    sr = runs_by_name()["resgru"]
    cut = RunConfig(sr.run.model, sr.run.train.replace(iterations=2))
    run_dir = tmp_path / "study" / "resgru"
    train(cut, run_dir, progress=False, dataset=synthetic)
    with open(run_dir / "log.jsonl", "a") as f:
        f.write('{"step": 3, "loss": 0.1')  # no newline: cut short
    code, out, err = run_cli(capsys, "reproduce", "--preset", "test", "--out",
                             tmp_path / "study", "--only", "resgru", "--data", "synthetic",
                             "--quiet")  # fmt: skip
    assert code == 0, err
    assert "continuing from its last checkpoint" in out
    assert "cut short" in err
    assert read(run_dir / RESULTS)["training"]["resumed_at_step"] == 2


@pytest.mark.parametrize("text", ["[]", "{}", '{"name": "resgru"}', "\xff"])
def test_a_result_file_that_is_no_runs_result_is_named(tmp_path, capsys, text):
    run_dir = tmp_path / "study" / "resgru"
    run_dir.mkdir(parents=True)
    (run_dir / RESULTS).write_bytes(text.encode("latin-1"))
    code, out, err = run_cli(capsys, "reproduce", "--preset", "test", "--out",
                             tmp_path / "study", "--only", "resgru", "--data", "synthetic",
                             "--quiet")  # fmt: skip
    assert code == 3 and err.startswith("scrnn reproduce: stopped: resgru")
    assert str(run_dir / RESULTS) in out and "delete it to score the run again" in out


def test_the_python_api_takes_the_obvious_forms_and_names_the_others(tmp_path):
    say = []
    assert reproduce("test", tmp_path / "a", "synthetic", only="zero-velocity,damped-velocity",
                     progress=False, say=say.append, jobs="1", seed="0") == {}  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "a").iterdir() if p.is_dir()) == [
        "damped-velocity", "zero-velocity"]  # fmt: skip
    for kw, words in ((dict(jobs="two"), "jobs='two': give a whole number"),
                      (dict(iterations=2.5), "iterations=2.5: give a whole number"),
                      (dict(seed=True), "seed=True: give a whole number")):  # fmt: skip
        with pytest.raises(ConfigError, match=re.escape(words)):
            reproduce("test", tmp_path / "b", "synthetic", only=["zero-velocity"], **kw)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_damaged_record_stops_its_run_alone_and_the_report_says_why(tmp_path, jobs):
    """A damaged checkpoint or an unreadable results.json of one run: that run stops with
    what to do, every other run goes on, and the report lists it with the reason."""
    out, say = tmp_path / "study", []
    assert reproduce("test", out, "synthetic", only="zero-velocity,resgru", progress=False,
                     say=say.append) == {}  # fmt: skip
    (out / "zero-velocity" / RESULTS).write_text("junk")
    (out / "resgru" / RESULTS).unlink()
    last = out / "resgru" / LAST
    data = bytearray(last.read_bytes())
    data[len(data) // 2] ^= 0xFF
    last.write_bytes(bytes(data))
    failed = reproduce("test", out, "synthetic", only="zero-velocity,resgru,damped-velocity",
                       progress=False, say=say.append, jobs=jobs)  # fmt: skip
    assert set(failed) == {"zero-velocity", "resgru"}
    assert "results.json: not readable JSON" in failed["zero-velocity"]
    assert "damaged checkpoint" in failed["resgru"]
    assert failed["resgru"].endswith(f"to train resgru again from the start, delete its "
                                     f"folder {out / 'resgru'}")  # fmt: skip
    assert (out / "damped-velocity" / RESULTS).is_file()  # the others went on
    report = (out / "report.md").read_text()
    assert "- `resgru`: Res-GRU; baseline (stopped: " in report
    assert "- `zero-velocity`: zero-velocity; baseline (stopped: " in report
