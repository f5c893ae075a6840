"""Tests of scrnn_lite.teaching: setup, the data switch, and the exercises' self-checks,
which must pass a right answer, catch each kind of wrong one and say what is wrong."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import torch

from data_tools import protocol, rotations, skeleton
from data_tools.dataset import MemoryDataset
from data_tools.errors import DataError
from data_tools.h36m import H36MDataset
from data_tools.synthetic import write_dataset
from scrnn_lite import losses, teaching

# --- setup and the data switch -----------------------------------------------------------


@pytest.fixture
def restore_print_options():
    np_options = np.get_printoptions()
    threads = torch.get_num_threads()
    yield
    np.set_printoptions(**np_options)
    torch.set_printoptions(profile="default")
    torch.set_num_threads(threads)


def test_setup_seeds_every_generator_and_fixes_printing(capsys, restore_print_options, monkeypatch):
    monkeypatch.delenv(teaching.DATA_ENV, raising=False)
    teaching.setup(seed=3)
    first = (random.random(), np.random.rand(), torch.rand(1).item())
    teaching.setup(seed=3)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == first
    assert torch.get_num_threads() == 1
    assert str(torch.tensor([1 / 3, 2e-6])) == "tensor([0.3333, 0.0000])"
    assert np.array2string(np.array([1 / 3, 2e-6])) == "[0.3333 0.    ]"
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == lines[1]
    assert lines[0].startswith("setup: seed 3, 1 torch thread, 4 decimals; data: synthetic")


def test_setup_leaves_the_backend_alone_outside_a_kernel(restore_print_options, capsys):
    import matplotlib

    before = matplotlib.get_backend()
    teaching.setup()
    assert matplotlib.get_backend() == before
    assert matplotlib.rcParams["figure.dpi"] == 90


def test_lesson_data_is_synthetic_by_default(monkeypatch):
    monkeypatch.delenv(teaching.DATA_ENV, raising=False)
    data = teaching.lesson_data()
    assert isinstance(data.dataset, MemoryDataset) and not data.real
    assert data.train_subjects == (1, 6, 7, 8, 9) and data.test_subject == 5
    assert data.windows == "srnn8" and data.clip_frames == 125
    assert str(data).startswith("synthetic motion: subjects [1, 5, 6, 7, 8, 9, 11]")
    monkeypatch.setenv(teaching.DATA_ENV, "synthetic")
    assert not teaching.lesson_data().real


def test_lesson_data_reads_the_folder_named_by_scrnn_data(monkeypatch, tmp_path):
    write_dataset(tmp_path, subjects=(1, 11), actions=("walking",), n_frames=400)
    monkeypatch.setenv(teaching.DATA_ENV, str(tmp_path))
    data = teaching.lesson_data()
    assert isinstance(data.dataset, H36MDataset) and data.real
    assert data.test_subject == 11  # no S5 in the folder: the validation subject
    assert data.clip_frames == 250
    assert str(tmp_path) in str(data)


def test_lesson_data_names_the_variable_when_the_folder_is_missing(monkeypatch, tmp_path):
    monkeypatch.setenv(teaching.DATA_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(DataError, match=f"^{teaching.DATA_ENV}=.*nowhere: data folder not found"):
        teaching.lesson_data()


# --- the comparison helpers --------------------------------------------------------------


def test_tensor_problem_names_type_shape_dtype_nan_and_the_first_difference():
    expected = torch.zeros(2, 3, dtype=torch.float64)
    assert teaching.tensor_problem(expected.clone(), expected) is None
    assert "returned a list" in teaching.tensor_problem([0.0], expected)
    assert teaching.tensor_problem(torch.zeros(3, 2, dtype=torch.float64), expected) == (
        "returned shape (3, 2), expected (2, 3)"
    )
    assert "dtype torch.float32, expected torch.float64" in teaching.tensor_problem(
        torch.zeros(2, 3), expected
    )
    got = expected.clone()
    got[1, 0] = float("nan")
    assert teaching.tensor_problem(got, expected) == "entry [1, 0] is nan"
    got = expected.clone()
    got[0, 2], got[1, 1] = 0.5, -0.25
    assert teaching.tensor_problem(got, expected) == (
        "entry [0, 2] is 0.5, expected 0 (off by 0.5); 2 of 6 entries differ"
    )


def test_properties_report_the_first_broken_row_entry_or_matrix():
    weights = torch.tensor([[0.5, 0.5], [0.2, 0.7]], dtype=torch.float64)
    assert teaching.rows_sum_to_one(weights) == "row [1] sums to 0.9, not 1"
    assert teaching.rows_sum_to_one(weights.softmax(-1)) is None
    m = torch.tensor([[1.0, 2.0], [3.0, 1.0]], dtype=torch.float64)
    assert teaching.symmetric(m) == "is not symmetric: entry [0, 1] is 2 but entry [1, 0] is 3"
    assert teaching.symmetric(m + m.T) is None
    assert teaching.unit_diagonal(m) is None
    assert teaching.unit_diagonal(2 * m) == "diagonal entry [0, 0] is 2, not 1"
    shear = torch.tensor([[1.0, 0.5], [0.0, 1.0]], dtype=torch.float64)
    assert "entry [0, 0] of Q Q^T is 1.25, not 1" in teaching.orthogonal(shear)
    assert teaching.orthogonal(teaching.plane_rotation(3, 0, 2, 0.4)) is None
    flip = torch.diag(torch.tensor([1.0, -1.0], dtype=torch.float64))
    assert teaching.orthogonal(flip) is None
    assert teaching.proper_rotation(flip) == "has determinant -1, not 1"


def test_tensor_problem_checks_properties_before_values():
    expected = torch.eye(2, dtype=torch.float64)
    got = torch.tensor([[1.0, 0.0], [0.5, 1.0]], dtype=torch.float64)
    problem = teaching.tensor_problem(got, expected, properties=[teaching.symmetric])
    assert problem.startswith("is not symmetric")


def test_sequence_problem():
    assert teaching.sequence_problem([(1, 2), [2, np.int64(3)]], [(1, 2), (2, 3)]) is None
    assert teaching.sequence_problem([(1, 2)], [(1, 2), (2, 3)], "window") == (
        "returned 1 windows, expected 2: [(1, 2), (2, 3)]"
    )
    assert teaching.sequence_problem([5, 7], [5, 6], "step") == "step 1 is 7, expected 6"
    assert teaching.sequence_problem(3, [5], "step") == "returned a int, expected a list of 1 steps"


# --- check results -----------------------------------------------------------------------


def stub(*args):
    raise NotImplementedError("Exercise: write it")


def test_a_stub_is_reported_as_not_written_yet(capsys):
    result = teaching.check_rodrigues(stub)
    assert not result and result.exercise == "rodrigues"
    out = capsys.readouterr().out
    assert out == result.message + "\n"
    assert out.startswith(
        "\u2717 rodrigues: not written yet: stub still raises NotImplementedError"
    )


def test_a_crash_is_reported_with_the_input_not_raised(capsys):
    result = teaching.check_rbf_weights(lambda frames, tau: frames.no_such_method())
    assert not result
    assert "raised AttributeError" in result.message
    assert "(the worked example, tau = 1)" in result.message


def test_a_check_result_shows_nothing_itself_in_a_notebook():
    result = teaching.CheckResult("x", True, "line")
    assert result._ipython_display_() is None
    assert str(result) == "line" and bool(result)


def test_yours_or_library_falls_back_until_the_check_passes(capsys):
    ok = teaching.CheckResult("e", True, "")
    failed = teaching.CheckResult("e", False, "")
    assert teaching.yours_or_library(stub, skeleton.non_bone_steps, ok) is stub
    assert (
        teaching.yours_or_library(stub, skeleton.non_bone_steps, failed) is skeleton.non_bone_steps
    )
    out = capsys.readouterr().out.splitlines()
    assert out == [
        "using your stub",
        "using data_tools.skeleton.non_bone_steps (your stub is not right yet)",
    ]


# --- each exercise: the right answer passes, the usual wrong ones are caught ---------------


def rodrigues_without_zero_guard(r):
    theta = torch.linalg.norm(r, dim=-1, keepdim=True)
    K = rotations.skew(r / theta)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    return torch.eye(3, dtype=r.dtype) + s * K + (1 - c) * K @ K


def test_check_rodrigues(capsys):
    assert teaching.check_rodrigues(rotations.expmap_to_rotmat)
    assert capsys.readouterr().out == "\u2713 rodrigues: right on all 3 seeded inputs\n"
    nan = teaching.check_rodrigues(rodrigues_without_zero_guard)
    assert not nan
    assert nan.message.startswith("\u2717 rodrigues: entry [2, 0, 0] is nan (r of shape (5, 3)")
    assert nan.message.endswith("Hint: at r = 0 the angle is 0 and r / |r| is 0 / 0; "
                                "give the identity there")  # fmt: skip
    transposed = teaching.check_rodrigues(lambda r: rotations.expmap_to_rotmat(-r))
    assert "entry [0, 1] is 1, expected -1 (off by 2)" in transposed.message
    assert "Hint: that is R^T" in transposed.message
    assert (
        "returned dtype torch.float32"
        in teaching.check_rodrigues(lambda r: rotations.expmap_to_rotmat(r).float()).message
    )
    scaled = teaching.check_rodrigues(lambda r: rotations.expmap_to_rotmat(1.01 * r))
    assert not scaled and "off by" in scaled.message and "Hint" not in scaled.message
    sheared = teaching.check_rodrigues(lambda r: rotations.expmap_to_rotmat(r) * 1.1)
    assert "is not orthogonal" in sheared.message  # the property, before the values


def test_check_non_bone_steps(capsys):
    assert teaching.check_non_bone_steps(skeleton.non_bone_steps)
    one_way = teaching.check_non_bone_steps(
        lambda order, par: [s for s, (a, b) in enumerate(zip(order[:-1], order[1:])) if par[b] != a]
    )
    assert "(the traveling order)" in one_way.message and "in either direction" in one_way.message
    none = teaching.check_non_bone_steps(lambda order, parents: [])
    assert none.message == ("\u2717 non_bone_steps: returned 0 steps, expected 2: [21, 22] "
                            "(the traveling-as-printed order)")  # fmt: skip
    shifted = teaching.check_non_bone_steps(
        lambda order, par: [s + 1 for s in skeleton.non_bone_steps(order, par)]
    )
    assert "counted from 0" in shifted.message


def test_check_window_starts(capsys):
    assert teaching.check_window_starts(protocol.window_starts)
    as_arrays = teaching.check_window_starts(
        lambda lengths, n: np.array(protocol.window_starts(lengths, n))
    )
    assert as_arrays  # numpy rows compare by value
    new_api = teaching.check_window_starts(teaching._window_starts_generator)
    assert "window 0 is (1, 56), expected (1, 18)" in new_api.message
    assert "legacy numpy.random.RandomState(1234567890)" in new_api.message
    plus50 = teaching.check_window_starts(
        lambda lengths, n: [(s, t + 50) for s, t in protocol.window_starts(lengths, n)]
    )
    assert "do not add the 50 observed frames" in plus50.message
    too_few = teaching.check_window_starts(
        lambda lengths, n: protocol.window_starts(lengths, n)[:-1]
    )
    assert "returned 7 windows, expected 8" in too_few.message


def test_check_rbf_weights(capsys):
    assert teaching.check_rbf_weights(losses.rbf_weights)

    def sq(x):
        return ((x[:, :, None] - x[:, None]) ** 2).sum(-1)

    by_tau = teaching.check_rbf_weights(lambda x, tau: torch.exp(-sq(x) / tau))
    assert "(frames of shape (2, 5, 4), tau = 2)" in by_tau.message  # tau = 1 hides it
    assert "divide by tau squared" in by_tau.message
    unsquared = teaching.check_rbf_weights(lambda x, tau: torch.exp(-sq(x).sqrt() / tau**2))
    assert "squared distance" in unsquared.message
    unbatched = teaching.check_rbf_weights(lambda x, tau: losses.rbf_weights(x, tau)[0])
    assert "returned shape (3, 3), expected (1, 3, 3)" in unbatched.message
    off_diagonal = teaching.check_rbf_weights(lambda x, tau: losses.rbf_weights(x, tau) * 0.9)
    assert "diagonal entry [0, 0, 0] is 0.9, not 1" in off_diagonal.message


def test_check_weighted_gram(capsys):
    assert teaching.check_weighted_gram(teaching._gram_reference)
    plain = teaching.check_weighted_gram(lambda x, I, t: x[:, :t] @ x[:, :t].transpose(1, 2))
    assert "entry [0, 0, 0] is 1, expected 0.135335" in plain.message
    assert "weighted by I[i, t']" in plain.message
    once = teaching.check_weighted_gram(
        lambda x, I, t: I[:, :t, t - 1, None] * (x[:, :t] @ x[:, :t].transpose(1, 2))
    )
    assert "both I[i, t'] and I[j, t']" in once.message and "symmetric" in once.message
    all_frames = teaching.check_weighted_gram(lambda x, I, t: x @ x.transpose(1, 2))
    assert "returned shape (1, 3, 3), expected (1, 2, 2)" in all_frames.message


def test_check_plane_rotation(capsys):
    assert teaching.check_plane_rotation(teaching.plane_rotation)
    backwards = teaching.check_plane_rotation(
        lambda d, i, j, a: teaching.plane_rotation(d, i, j, -a)
    )
    assert "rotation by -angle" in backwards.message

    def no_minus(d, i, j, angle):
        Q = torch.eye(d, dtype=torch.float64)
        c, s = math.cos(angle), math.sin(angle)
        Q[i, i], Q[j, j], Q[i, j], Q[j, i] = c, c, s, s
        return Q

    assert "is not orthogonal" in teaching.check_plane_rotation(no_minus).message
    reflection = teaching.check_plane_rotation(
        lambda d, i, j, a: teaching.plane_rotation(d, i, j, a) @ torch.diag(
            torch.tensor([-1.0] + [1.0] * (d - 1), dtype=torch.float64))
    )  # fmt: skip
    assert "has determinant -1, not 1" in reflection.message
    single = teaching.check_plane_rotation(
        lambda d, i, j, a: teaching.plane_rotation(d, i, j, a).float()
    )
    assert "dtype torch.float32" in single.message


# --- notebook 06: the protocol's exercises ---------------------------------------------------


def scratch_euler_error(predicted, future):
    """The protocol's Euler error of one window, written out as a student would."""

    def euler(frames):
        e = rotations.expmap_to_euler(frames[:, 3:].reshape(len(frames), 32, 3))
        e = e.reshape(len(frames), 96)
        e[:, :3] = 0.0  # the root's triple, values 3-5
        return e

    pred, truth = euler(predicted), euler(future)
    keep = truth.std(0) > 1e-4  # over all 100 ground-truth frames
    return np.sqrt((((pred - truth[: len(pred)]) * keep) ** 2).sum(-1))


def test_euler_error_is_one_window_of_the_protocol():
    observed, future = teaching._protocol_window(1)
    pred = np.repeat(observed[-1:], 10, 0)
    np.testing.assert_array_equal(
        teaching.euler_error(pred, future), protocol.euler_errors(pred[None], future[None])[0]
    )
    np.testing.assert_allclose(
        scratch_euler_error(pred, future), teaching.euler_error(pred, future), atol=1e-12
    )


def test_check_euler_error(capsys):
    assert teaching.check_euler_error(teaching.euler_error)
    assert teaching.check_euler_error(scratch_euler_error)
    assert capsys.readouterr().out.startswith("\u2713 euler_error: right on all 4 seeded inputs")

    def message(**mistake):
        return teaching.check_euler_error(
            lambda p, f: teaching._euler_mistake(p, f, **mistake)
        ).message

    on_prediction = message(keep_from="prediction")
    assert "(zero-velocity: 10 copies of the last observed frame)" in on_prediction
    assert "expected" in on_prediction and "never in the prediction" in on_prediction
    over_f = message(span=10)
    assert "(a joint still for 60 future frames, then moving; 10 frames)" in over_f
    assert "all 100 ground-truth frames" in over_f
    assert "values 0-5 (the root's displacement and rotation)" in message(root=False)
    assert "not a mean of absolute values" in message(norm="mean_abs")
    assert "not a mean of absolute values" in message(norm="mean_abs_99")
    assert "not the root of their mean" in message(norm="rms")
    assert "compare Euler angles, not the exponential maps" in message(euler=False)
    as_tensor = teaching.check_euler_error(lambda p, f: torch.as_tensor(teaching.euler_error(p, f)))
    assert "returned a torch.Tensor, expected a numpy array of shape (10,)" in as_tensor.message
    single = teaching.check_euler_error(lambda p, f: teaching.euler_error(p, f).astype("float32"))
    assert "returned dtype float32, expected float64" in single.message
    whole = teaching.check_euler_error(lambda p, f: teaching.euler_error(f, f))
    assert "returned shape (100,), expected (10,)" in whole.message
    nothing = teaching.check_euler_error(lambda p, f: None)
    assert "returned a NoneType, expected a numpy array of shape (10,)" in nothing.message


def test_check_mpjpe_error(capsys):
    from data_tools.kinematics import forward_kinematics

    assert teaching.check_mpjpe_error(teaching.mpjpe_error)
    scratch = teaching.check_mpjpe_error(
        lambda p, t: np.linalg.norm(forward_kinematics(p) - forward_kinematics(t), axis=-1).mean(-1)
    )
    assert scratch and scratch.message.endswith("right on all 3 seeded inputs")

    def message(**mistake):
        return teaching.check_mpjpe_error(
            lambda p, t: teaching._mpjpe_mistake(p, t, **mistake)
        ).message

    assert "not their squares" in message(reduce="mean_sq")
    assert "root of the mean squared distance" in message(reduce="rms")
    assert "not the sum" in message(reduce="sum")
    assert "not the mean of |dx|, |dy|, |dz|" in message(reduce="mean_abs")
    unpinned = message(root_at_origin=False)
    assert "(zero-velocity: 10 copies of the last observed frame)" in unpinned
    assert "the protocol pins the root" in unpinned
    rounded = teaching.check_mpjpe_error(lambda p, t: np.round(teaching.mpjpe_error(p, t)))
    assert "off by" in rounded.message and "Hint" not in rounded.message


def test_horizon_scores_reads_single_frames_and_averages_over_actions():
    errors = {"walking": np.array([[0.0, 1.0, 2.0, 3.0], [2.0, 3.0, 4.0, 5.0]]),
              "eating": np.array([[10.0, 20.0, 30.0, 40.0]])}  # fmt: skip
    table = teaching.horizon_scores(errors, (40, 80, 160))
    # walking: window means 1, 2, 3, 4 at frames 0..3; eating: 10, 20, 30, 40
    np.testing.assert_array_equal(table, [[1.0, 2.0, 4.0], [10.0, 20.0, 40.0], [5.5, 11.0, 22.0]])
    assert table.dtype == np.float64


def test_check_horizon_scores(capsys):
    assert teaching.check_horizon_scores(teaching.horizon_scores)
    assert capsys.readouterr().out == "\u2713 horizon_scores: right on all 3 seeded inputs\n"

    def message(**mistake):
        return teaching.check_horizon_scores(
            lambda e, h: teaching._scores_mistake(e, h, **mistake)
        ).message

    assert "not the mean of the frames up to it" in message(frame="running")
    assert "80 ms is frame 1" in message(offset=0)
    pooled = message(pooled=True)
    assert "(3 actions of 8, 4 and 2 windows" in pooled  # equal windows hide it
    assert "each action counting once" in pooled
    assert "mean over all its windows" in message(first_window=True)
    no_average = teaching.check_horizon_scores(lambda e, h: teaching.horizon_scores(e, h)[:-1])
    assert "returned shape (2, 4), expected (3, 4)" in no_average.message
    as_list = teaching.check_horizon_scores(lambda e, h: teaching.horizon_scores(e, h).tolist())
    assert as_list  # a list of rows of numbers is an array


def test_lesson_checkpoints_are_the_synthetic_ones_for_the_synthetic_lesson(monkeypatch, capsys):
    monkeypatch.delenv(teaching.DATA_ENV, raising=False)
    from scrnn_lite import pretrained

    entries = [
        {"name": "scrnn-synthetic", "model": "SC-RNN", "data": "synthetic motion"},
        {"name": "scrnn-synthetic-long", "model": "SC-RNN", "data": "synthetic motion"},
        {"name": "resgru-synthetic", "model": "Res-GRU", "data": "synthetic motion"},
        {"name": "scrnn-h36m", "model": "SC-RNN", "data": "Human3.6M S1, S6, S7, S8, S9"},
    ]
    monkeypatch.setattr(pretrained, "list_pretrained", lambda: entries)
    synthetic = teaching.LessonData(None, False, (1,), 5, "srnn8", 125)
    real = teaching.LessonData(None, True, (1,), 5, "srnn8", 250)
    assert teaching.lesson_checkpoints(synthetic) == ["scrnn-synthetic", "resgru-synthetic"]
    assert capsys.readouterr().out == (
        "shipped checkpoints trained on synthetic motion: "
        "scrnn-synthetic (SC-RNN), resgru-synthetic (Res-GRU)\n"
    )
    assert teaching.lesson_checkpoints(real) == ["scrnn-h36m"]
    assert capsys.readouterr().out.endswith("on Human3.6M: scrnn-h36m (SC-RNN)\n")
    monkeypatch.setattr(pretrained, "list_pretrained", lambda: entries[:3])
    assert teaching.lesson_checkpoints(real) == ["scrnn-synthetic", "resgru-synthetic"]
    out = capsys.readouterr().out
    assert out.startswith("no shipped checkpoint was trained on Human3.6M: the synthetic ones")


def test_lesson_checkpoints_of_the_shipped_index(capsys):
    from scrnn_lite.pretrained import list_pretrained

    synthetic = teaching.LessonData(None, False, (1,), 5, "srnn8", 125)
    names = teaching.lesson_checkpoints(synthetic)
    assert names and set(names) <= {e["name"] for e in list_pretrained()}
    assert {"scrnn-synthetic", "resgru-synthetic"} <= set(names)


def test_plane_rotation_is_the_rotation_of_one_plane():
    Q = teaching.plane_rotation(4, 1, 3, math.pi / 2)
    e1 = torch.zeros(4, dtype=torch.float64)
    e1[1] = 1.0
    torch.testing.assert_close(Q @ e1, torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="must differ"):
        teaching.plane_rotation(3, 1, 1, 0.5)


def test_worked_example_gives_the_reading_notes_numbers():
    pred, truth = teaching.worked_example()
    assert pred.shape == truth.shape == (1, 3, 2) and pred.dtype == torch.float64
    loss = losses.weighted_gram_loss(pred, truth, tau=1.0)
    assert loss.item() == pytest.approx(
        (1 + 2 * math.exp(-2) + math.exp(-4) + 2 * math.exp(-6)) / 50
    )
