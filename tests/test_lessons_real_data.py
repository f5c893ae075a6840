"""Notebook 01 on Human3.6M (``SCRNN_DATA=$H36M_ROOT``): it runs, and every number its text
cites is the one computed here, independently, from the same data; the frames it shows
are past the calibration pose that opens the test subject's walk. Skipped without the
data; the prose checks at the end need none."""

from __future__ import annotations

import re

import nbformat
import numpy as np
import pytest

from data_tools import protocol
from data_tools.kinematics import forward_kinematics
from data_tools.skeleton import ALWAYS_ZERO_DIMS, JOINT_NAMES_32
from scrnn_lite import notebooks

LESSON = notebooks.default_folder() / "01_data.ipynb"
SHOWN = 50  # the frame the notebook draws, and where its clip starts

# sentences that hold on the synthetic motion only
SYNTHETIC_ONLY = ("six zeros", "frame 10", "exactly the 45", "two\norders", "two orders")


def _hand_span(frames) -> np.ndarray:
    """Hand to hand along x (mm) of every frame."""
    hands = [JOINT_NAMES_32.index("LeftHand"), JOINT_NAMES_32.index("RightHand")]
    return np.ptp(forward_kinematics(frames)[:, hands, 0], axis=1)


@pytest.fixture(scope="module")
def real_run(run_on_h36m):
    """The notebook run on Human3.6M: all printed text."""
    return run_on_h36m(LESSON)[0]


@pytest.fixture(scope="module")
def walk(h36m_dataset):
    test = 5 if 5 in h36m_dataset.subjects else 11
    return test, h36m_dataset.load(test, "walking", 1, rate=50)


@pytest.mark.real_data
@pytest.mark.slow
def test_01_runs_on_human36m(real_run):
    assert "data: Human3.6M from SCRNN_DATA=" in real_run


@pytest.mark.real_data
@pytest.mark.slow
def test_the_first_line_and_the_values_that_never_move_are_this_recordings(real_run, walk):
    _, raw = walk
    first = np.abs(raw[0, :6]).max()
    said = "all 0" if first == 0 else f"at most {first:.1g} in size"
    assert f"first line, columns 0-5: {said}\n" in real_run
    frames = raw[::2]
    moving = np.flatnonzero(frames.std(0) > 1e-4)
    assert sorted(set(range(99)) - set(moving)) == sorted(ALWAYS_ZERO_DIMS)
    assert f"{len(moving)} values move; the others are ALWAYS_ZERO_DIMS: True" in real_run


@pytest.mark.real_data
@pytest.mark.slow
def test_the_calibration_pose_is_counted_and_the_shown_frames_are_past_it(real_run, walk):
    test, raw = walk
    span = _hand_span(raw[::2])
    opening = int(np.argmax(span <= 1000))
    said = re.search(rf"walking of subject {test}: (\d+) opening frames \(([\d.]+) s\)", real_run)
    assert said, real_run
    assert said.groups() == (str(opening), f"{opening / 25:.1f}")
    assert opening < SHOWN and span[SHOWN] <= 1000  # frame 50, the clip's first: arms down
    clip = raw[::2][SHOWN:]
    pos = forward_kinematics(clip[0])
    x, y, z = np.round(pos[JOINT_NAMES_32.index("LeftHand")]).astype(int)
    assert f"frame 0 of 0..249 (0.00 s), mm: LeftHand ({x}, {y}, {z})" in real_run


@pytest.mark.real_data
@pytest.mark.slow
def test_the_normalisation_numbers_are_the_training_subjects(real_run, h36m_dataset):
    from data_tools.normalization import compute_stats

    stats = compute_stats(h36m_dataset, (1, 6, 7, 8, 9))
    ignored = np.flatnonzero(stats.ignored)
    same = np.array_equal(ignored, sorted(ALWAYS_ZERO_DIMS))
    assert (
        f"{len(ignored)} values ignored, {len(stats.used_dims)} used; the ignored ones are "
        f"ALWAYS_ZERO_DIMS: {same}"
    ) in real_run
    used = stats.std[stats.used_dims]
    angles = stats.std[[i for i in stats.used_dims if i >= 3]]
    assert (
        f"std of the translation (columns 0-2): {stats.std[:3].min():.2f} to "
        f"{stats.std[:3].max():.2f} mm; of the used rotations: {angles.min():.4f} to "
        f"{angles.max():.2f} rad; largest / smallest used: {used.max() / used.min():.0f}"
    ) in real_run
    assert used.max() / used.min() > 100  # "orders of magnitude"


@pytest.mark.real_data
@pytest.mark.slow
def test_the_windows_are_the_protocols(real_run, h36m_dataset, walk):
    test, _ = walk
    lengths = tuple(len(h36m_dataset.load(test, "walking", sub)) for sub in (1, 2))
    assert f"walking, lengths {lengths} -> {protocol.window_starts(lengths)}" in real_run


@pytest.mark.real_data
@pytest.mark.slow
def test_no_sentence_of_the_synthetic_run_is_printed_on_human36m(real_run):
    for stale in SYNTHETIC_ONLY:
        assert stale not in real_run, stale


def test_the_prose_holds_on_any_data():
    """No sentence of the lesson states a property of the synthetic motion alone."""
    nb = nbformat.read(LESSON, as_version=4)
    prose = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for stale in SYNTHETIC_ONLY:
        assert stale not in prose, stale
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert "frames[10" not in code and f"frames[{SHOWN}" in code
