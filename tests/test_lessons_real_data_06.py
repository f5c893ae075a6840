"""Notebook 06 on Human3.6M (``SCRNN_DATA=$H36M_ROOT``): it runs, and every number its text
cites is the one computed here, independently, from the same data; no sentence of the
stored synthetic run is left. Skipped without the data."""

from __future__ import annotations

import re

import numpy as np
import pytest

from data_tools import protocol
from scrnn_lite import notebooks

pytestmark = [pytest.mark.real_data, pytest.mark.slow]

LESSON = notebooks.default_folder() / "06_evaluation.ipynb"

# sentences of the synthetic run that must not come back on other data
SYNTHETIC_ONLY = ("about 22 cm", "about 2 cm", "zero-velocity's 13 mm", "up to 0.07",
                  "hidden size 64", "1,200", "four synthetic actions", "the stored run",
                  "stored numbers")  # fmt: skip


@pytest.fixture(scope="module")
def real_run(run_on_h36m):
    """The notebook run on Human3.6M: (all printed and rendered text, the notebook)."""
    return run_on_h36m(LESSON)


@pytest.fixture(scope="module")
def windows(h36m_dataset):
    test = 5 if 5 in h36m_dataset.subjects else 11
    return h36m_dataset, protocol.load_windows(h36m_dataset, test, windows="srnn8")


def test_it_runs_on_human36m_and_keeps_no_synthetic_sentence(real_run):
    text, nb = real_run
    assert "data: Human3.6M from SCRNN_DATA=" in text
    prose = text + "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for stale in SYNTHETIC_ONLY:
        assert stale not in prose, stale


def test_the_distances_of_the_frozen_pose_are_this_windows(real_run, windows):
    text, _ = real_run
    _, w = windows
    walking = w.actions["walking"]
    zv = protocol.zero_velocity(walking.observed[:1], 25)
    m0 = protocol.mpjpe_errors(zv, walking.future[:1, :25])[0]
    said = re.search(r"on average ([\d.]+) cm from where they truly are in this window; at 80 ms "
                     r"([\d.]+) cm", text)  # fmt: skip
    assert said, text
    assert said.groups() == (f"{m0[9] / 10:.1f}", f"{m0[1] / 10:.1f}")


def test_eight_against_256_windows_is_the_gap_computed(real_run, windows):
    from scrnn_lite.evaluate import evaluate, zero_velocity_predictor

    text, _ = real_run
    dataset, w = windows
    scores = {
        name: evaluate(zero_velocity_predictor(), dataset, w.subject, windows=name,
                       metrics=["euler"])["euler"].average
        for name in ("srnn8", "srnn256")
    }  # fmt: skip
    gap = max(abs(scores["srnn8"][ms] - scores["srnn256"][ms]) for ms in protocol.HORIZONS_MS)
    assert f"differs from the 256-window one by up to {gap:.2f} rad here" in text


def test_the_data_and_models_are_described_as_the_shipped_human36m_ones(real_run, windows):
    from scrnn_lite.pretrained import entry, load_pretrained

    text, _ = real_run
    _, w = windows
    assert f"- **the data**: here {len(w.actions)} actions of Human3.6M, subject {w.subject};" in (
        text
    )
    line = next(s for s in text.splitlines() if s.startswith("- **the models**"))
    for name in ("scrnn-h36m", "resgru-h36m"):
        cfg = load_pretrained(name).run_config
        assert f"(`{name}`): hidden size {cfg.model.hidden_size}, " in line
        assert f"{cfg.train.iterations:,} Adam steps" in line
        kept = entry(name)["step"]
        said = f"(kept: the checkpoint of step {kept:,})"
        assert (said in line) == (kept != cfg.train.iterations), (name, line)
        assert entry(name)["data"] in line
    assert "hidden size 256" in line and "3,000 Adam steps" in line
    objective = "the geodesic angle of each joint's rotation from a damped-velocity start"
    assert f"trained on {objective}" in line
    assert "synthetic" not in line


def test_the_counts_against_the_paper_are_those_of_the_shipped_scrnn(real_run, windows):
    from scrnn_lite.evaluate import evaluate, paper_tables
    from scrnn_lite.pretrained import load_pretrained

    text, _ = real_run
    dataset, w = windows
    run = load_pretrained("scrnn-h36m")
    result = evaluate(run.predictor(), dataset, w.subject, protocol_windows=w,
                      metrics=["euler"], name="SC-RNN")["euler"]  # fmt: skip
    tables = paper_tables()
    per_action = [(row[ms], tables["table4"]["SC-RNN"][a][str(ms)])
                  for a, row in result.actions.items() if a in tables["table4"]["SC-RNN"]
                  for ms in protocol.HORIZONS_MS]  # fmt: skip
    lower = sum(m < p for m, p in per_action)
    assert f"of the {len(per_action)} entries per action" in text
    assert f"{lower} are lower and {len(per_action) - lower} higher" in text
    avg_lower = [ms for ms in protocol.HORIZONS_MS
                 if result.average[ms] < tables["table3"]["SC-RNN"][str(ms)]]  # fmt: skip
    said = re.search(r"the measured average row is lower than the paper's ([^;]+);", text)
    assert said, text
    if not avg_lower:
        assert said.group(1) == "at no horizon"
    elif avg_lower == list(protocol.HORIZONS_MS):
        assert said.group(1) == "at every horizon"
    else:
        assert str(avg_lower[-1]) in said.group(1) or str(avg_lower[0]) in said.group(1)


def test_zero_velocity_beside_martinez_is_measured_here(real_run, windows):
    from scrnn_lite.evaluate import paper_tables

    text, _ = real_run
    _, w = windows
    published = paper_tables()["zero_velocity_martinez2017"]
    same = total = 0
    for action, paper in published.items():
        if action not in w.actions:
            continue
        win = w.actions[action]
        errors = protocol.euler_errors(protocol.zero_velocity(win.observed, 25), win.future)
        here = {ms: errors.mean(0)[protocol.horizon_index(ms)] for ms in protocol.SHORT_TERM_MS}
        line = next(s for s in text.splitlines() if s.strip().startswith(action + " "))
        assert line.endswith(f"| x{here[400] / paper['400']:.2f}"), line
        same += sum(f"{here[ms]:.2f}" == f"{paper[str(ms)]:.2f}" for ms in here)
        total += len(here)
    assert f"equal to two decimals: {same} of {total} entries" in text


def test_the_slowest_action_of_the_verdict_is_the_data_s(real_run, windows):
    text, _ = real_run
    _, w = windows
    at80 = {}
    for action, win in w.actions.items():
        errors = protocol.euler_errors(protocol.zero_velocity(win.observed, 25), win.future)
        at80[action] = errors.mean(0)[protocol.horizon_index(80)]
    slowest = min(at80, key=at80.get)
    assert f"On {slowest}, the slowest action here by zero-velocity's error at 80 ms" in text
    assert np.isfinite(at80[slowest])


def test_the_shipped_scrnn_is_said_to_run_the_literal_left3x3_spatial_gru(real_run):
    from scrnn_lite.pretrained import load_pretrained

    text, _ = real_run
    assert load_pretrained("scrnn-h36m").run_config.model.spatial_weights == "left3x3"
    line = next(s for s in text.splitlines() if s.startswith("- **the spatial GRU**"))
    assert "`scrnn-h36m` runs the spatial GRU under the literal `left3x3` reading" in line
    assert "the history in the co-attention map cannot reach the prediction" in line
