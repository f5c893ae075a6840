"""``scrnn demo`` end to end on a two-step budget: every output is written, and the
table holds the four predictors on the same windows."""

import json

from PIL import Image

from scrnn_lite.demo import run_demo


def test_demo_writes_its_outputs(tmp_path):
    euler = run_demo(tmp_path, iterations=2, progress=False)
    assert set(euler) == {"zero-velocity", "damped velocity", "SC-RNN", "Res-GRU"}
    for name in ("results.md", "results.json", "errors.png", "attention.png", "walking.gif"):
        assert (tmp_path / name).stat().st_size > 0, name
    for run in ("scrnn", "resgru"):
        assert (tmp_path / "runs" / run / "last.pt").is_file()
    results = json.loads((tmp_path / "results.json").read_text())
    starts = {name: r["starts"] for name, r in results.items()}
    assert (starts["SC-RNN"] == starts["zero-velocity"] == starts["damped velocity"]
            == starts["Res-GRU"])  # same windows  # fmt: skip
    assert list(results["SC-RNN"]["actions"]["walking"]) == ["80", "160", "320", "400"]
    table = (tmp_path / "results.md").read_text()
    assert all(f"| walking | {name} |" in table for name in euler)
    with Image.open(tmp_path / "walking.gif") as gif:
        assert gif.n_frames > 10


def test_the_demo_runs_again_over_its_own_folder(tmp_path, capsys):
    """Run again (after an interruption, or to look again), it continues its runs from
    their last checkpoints; with another budget it goes on to it."""
    from scrnn_lite.checkpoint import load_checkpoint

    first = run_demo(tmp_path, iterations=2, progress=False)
    again = run_demo(tmp_path, iterations=2, progress=False)
    assert {n: r.average for n, r in again.items()} == {n: r.average for n, r in first.items()}
    run_demo(tmp_path, iterations=3, progress=False)
    for run in ("scrnn", "resgru"):
        assert load_checkpoint(tmp_path / "runs" / run / "last.pt")["step"] == 3


def test_the_verdict_summarises_every_horizon_against_each_baseline():
    from types import SimpleNamespace

    from scrnn_lite.demo import verdict

    def result(*errors, subject=5, windows="srnn8", metric="euler"):
        return SimpleNamespace(average=dict(zip((80, 160, 320, 400), errors)),
                               actions={"walking": {}, "eating": {}}, subject=subject,
                               windows=windows, metric=metric)  # fmt: skip

    text = verdict({"zero-velocity": result(0.2, 0.4, 0.6, 0.8),
                    "SC-RNN": result(0.1, 0.3, 0.7, 0.9),
                    "Res-GRU": result(0.3, 0.5, 0.8, 1.0)})  # fmt: skip
    lines = text.splitlines()
    assert lines[0] == ("SC-RNN against the baselines, mean Euler error over the 2 actions "
                        "(rad, lower is better; subject 5, 8 windows each):")  # fmt: skip
    assert lines[1] == (
        "- against zero-velocity: better at 80, 160 ms only (80 ms 0.100 vs "
        "0.200, 160 ms 0.300 vs 0.400, 320 ms 0.700 vs 0.600, 400 ms 0.900 vs 0.800)"
    )
    assert lines[2].startswith("- against Res-GRU: better at every horizon")


def test_the_verdict_names_the_metric_subject_and_windows_of_its_results():
    from types import SimpleNamespace

    from scrnn_lite.demo import verdict

    def result(*errors):
        return SimpleNamespace(average=dict(zip((80, 1000), errors)), actions={"walking": {}},
                               subject=11, windows="srnn256", metric="mpjpe_mm")  # fmt: skip

    lines = verdict({"SC-RNN": result(20.04, 90.0), "Res-GRU": result(25.0, 80.0)}).splitlines()
    assert lines == [
        "SC-RNN against the baselines, mean MPJPE over the 1 actions (mm, lower is better; "
        "subject 11, 256 windows each):",
        "- against Res-GRU: better at 80 ms only (80 ms 20.0 vs 25.0, 1000 ms 90.0 vs 80.0)",
    ]
