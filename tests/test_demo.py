"""``scrnn demo`` end to end on a two-step budget: every output is written, and the
table holds the three predictors on the same windows."""

import json

from PIL import Image

from scrnn_lite.demo import run_demo


def test_demo_writes_its_outputs(tmp_path):
    euler = run_demo(tmp_path, iterations=2, progress=False)
    assert set(euler) == {"zero-velocity", "SC-RNN", "Res-GRU"}
    for name in ("results.md", "results.json", "errors.png", "attention.png", "walking.gif"):
        assert (tmp_path / name).stat().st_size > 0, name
    for run in ("scrnn", "resgru"):
        assert (tmp_path / "runs" / run / "last.pt").is_file()
    results = json.loads((tmp_path / "results.json").read_text())
    starts = {name: r["starts"] for name, r in results.items()}
    assert starts["SC-RNN"] == starts["zero-velocity"] == starts["Res-GRU"]  # same windows
    assert list(results["SC-RNN"]["actions"]["walking"]) == ["80", "160", "320", "400"]
    table = (tmp_path / "results.md").read_text()
    assert all(f"| walking | {name} |" in table for name in euler)
    with Image.open(tmp_path / "walking.gif") as gif:
        assert gif.n_frames > 10
