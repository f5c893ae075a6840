"""The skeleton strips (notebook 01's row of frames, notebook 06's Fig. 5 as stills): a
three-quarter camera, and the MPJPE of every predicted panel written in the panel."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from data_tools.errors import DataError  # noqa: E402
from data_tools.kinematics import forward_kinematics, mpjpe  # noqa: E402
from scrnn_lite import viz  # noqa: E402
from scrnn_lite.viz import skeletons  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _frames(n, seed, scale=0.3):
    return np.random.default_rng(seed).normal(0.0, scale, (n, 99))


def _texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts]


def test_the_fig5_strip_writes_each_models_mpjpe_in_its_panels(capsys):
    truth = _frames(10, seed=20)
    models = {"zero-velocity": np.repeat(truth[:1], 10, 0), "model": _frames(10, seed=21)}
    fig = viz.show_prediction_strip(truth, models, horizons_ms=(80, 400))
    printed = capsys.readouterr().out.splitlines()[1:]
    assert [_texts(ax) for ax in fig.axes[:2]] == [[], []]  # the truth has no error
    for r, pred in enumerate(models.values(), start=1):
        errors = mpjpe(forward_kinematics(pred[[1, 9]]), forward_kinematics(truth[[1, 9]]))
        written = [_texts(ax) for ax in fig.axes[2 * r : 2 * r + 2]]
        assert written == [[f"{e:.0f} mm"] for e in errors]
        assert printed[r - 1].split()[-2:] == [f"{e:.0f}" for e in errors]  # the same numbers
    for ax in fig.axes:
        assert (ax.elev, ax.azim) == (skeletons._STRIP_VIEW["elev"], skeletons._STRIP_VIEW["azim"])


def test_a_strip_is_larger_than_before_and_seen_from_three_quarters():
    fig = viz.plot_sequence_strip(_frames(12, seed=1), every=5)
    assert fig.get_figheight() >= 2.5  # was 2.3 in for three panels of 1.6 in
    assert abs(skeletons._STRIP_VIEW["azim"] + 45.0) <= 15.0  # between the front and the side
    for ax in fig.axes:
        assert (ax.elev, ax.azim) == (skeletons._STRIP_VIEW["elev"], skeletons._STRIP_VIEW["azim"])
        assert _texts(ax) == []  # no errors given: none written
    assert viz.plot_pose(None, np.zeros(99)).azim == skeletons.VIEW["azim"]  # a pose: as before


def test_a_sequence_strip_writes_the_errors_given_one_per_frame():
    frames = _frames(12, seed=1)
    errors = np.arange(12) * 10.0
    fig = viz.plot_sequence_strip(frames, every=5, errors=errors)
    assert [_texts(ax) for ax in fig.axes] == [["0 mm"], ["50 mm"], ["100 mm"]]
    with pytest.raises(DataError, match=r"errors: expected one per frame \[12\]"):
        viz.plot_sequence_strip(frames, every=5, errors=errors[:3])
