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
from scrnn_lite.teaching import (
    lesson01_data,
    lesson04_gram_loss,
    lesson05_training,
    lesson06_evaluation,
)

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
    new_api = teaching.check_window_starts(lesson01_data._window_starts_generator)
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
    assert teaching.check_weighted_gram(lesson04_gram_loss._gram_reference)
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
    observed, future = lesson06_evaluation._protocol_window(1)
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
            lambda p, f: lesson06_evaluation._euler_mistake(p, f, **mistake)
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
            lambda p, t: lesson06_evaluation._mpjpe_mistake(p, t, **mistake)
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
            lambda e, h: lesson06_evaluation._scores_mistake(e, h, **mistake)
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


# --- answers in parts, and the checks of notebooks 02 and 03 ------------------------------


def test_run_check_names_the_part_of_a_tuple_answer_that_is_wrong(capsys):
    x = torch.arange(3.0, dtype=torch.float64)
    cases = [teaching.Case((x,), "x = (0, 1, 2)")]

    def reference(x):
        return x.softmax(-1), 2 * x

    def check(fn):
        return teaching.run_check("pair", fn, cases, reference, parts=("weights", "twice"),
                                  properties=[teaching.rows_sum_to_one])  # fmt: skip

    assert check(reference)
    assert check(lambda x: [x.softmax(-1), 2 * x])  # a list is a tuple here
    assert check(lambda x: x).message == (
        "\u2717 pair: returned a Tensor, expected a tuple (weights, twice) (x = (0, 1, 2))"
    )
    assert "returned 1 values, expected a tuple (weights, twice)" in check(lambda x: (x,)).message
    assert "twice: entry [1] is 3, expected 2" in check(lambda x: (x.softmax(-1), 3 * x)).message
    unnormalised = check(lambda x: (x.exp(), 2 * x))
    assert "weights: row [] sums to" in unnormalised.message  # the property, on the first part


def test_zero_diagonal_names_the_first_diagonal_entry_that_is_not_zero():
    a = torch.tensor([[[0.0, 1.0], [1.0, 0.0]], [[0.0, 1.0], [0.5, 0.5]]], dtype=torch.float64)
    assert teaching.zero_diagonal(a) == "diagonal entry [1, 1, 1] is 0.5, not 0"
    assert teaching.zero_diagonal(a[:1]) is None


def _skeleton_attention_by_hand(att, h, F, tau=None, mean=True, weighted=True):
    e = torch.tanh((h @ att.U_eh.T)[:, None] + F @ att.U_ef.T + att.b_e)
    alpha = torch.softmax((e @ att.w_e) / (att.tau if tau is None else tau), -1)
    F_a = alpha[:, :, None] * F if weighted else F
    return alpha, F_a.sum(1) / (F.shape[1] if mean else 1)


def test_check_skeleton_attention(capsys):
    from scrnn_lite.attention import SkeletonAttention

    assert teaching.check_skeleton_attention(SkeletonAttention.forward)
    assert teaching.check_skeleton_attention(_skeleton_attention_by_hand)
    untempered = teaching.check_skeleton_attention(
        lambda a, h, F: _skeleton_attention_by_hand(a, h, F, tau=1.0)
    )
    assert (
        "alpha_e: entry" in untempered.message and "(the same with tau = 0.5)" in untempered.message
    )
    assert "divides the scores by tau" in untempered.message
    summed = teaching.check_skeleton_attention(
        lambda a, h, F: _skeleton_attention_by_hand(a, h, F, mean=False)
    )
    assert summed.message.split(": ")[1] == "h_a" and "mean over the T frames" in summed.message
    unweighted = teaching.check_skeleton_attention(
        lambda a, h, F: _skeleton_attention_by_hand(a, h, F, weighted=False)
    )
    assert "not the frames" in unweighted.message
    only_weights = teaching.check_skeleton_attention(lambda a, h, F: a(h, F)[0])
    assert "expected a tuple (alpha_e, h_a)" in only_weights.message  # fmt: skip


def _joint_attention_by_hand(att, M, *, swap=False, mask=True, dim=-1):
    M1 = M.sum(-1)
    Uq, Uk = (att.U_cm, att.U_cb) if swap else (att.U_cb, att.U_cm)
    beta = torch.tanh((M1 @ Uq.T)[:, :, None] + (M1 @ Uk.T + att.b_c)[:, None]) @ att.w_c
    if mask:
        beta = beta.masked_fill(torch.eye(M.shape[1], dtype=torch.bool), float("-inf"))
    return torch.softmax(beta / att.tau, dim)


def test_check_joint_attention(capsys):
    from scrnn_lite.attention import JointAttention

    assert teaching.check_joint_attention(JointAttention.forward)
    assert teaching.check_joint_attention(_joint_attention_by_hand)
    unmasked = teaching.check_joint_attention(
        lambda a, M: _joint_attention_by_hand(a, M, mask=False)
    )
    assert "diagonal entry [0, 0, 0] is" in unmasked.message and ", not 0" in unmasked.message
    assert "does not attend to itself" in unmasked.message
    zeroed = teaching.check_joint_attention(
        lambda a, M: (
            _joint_attention_by_hand(a, M, mask=False) * (1 - torch.eye(M.shape[1], dtype=M.dtype))
        )
    )
    assert "row [0, 0] sums to" in zeroed.message and "after the softmax" in zeroed.message
    swapped = teaching.check_joint_attention(lambda a, M: _joint_attention_by_hand(a, M, swap=True))
    assert "U_cb acts on the query joint k" in swapped.message
    columns = teaching.check_joint_attention(lambda a, M: _joint_attention_by_hand(a, M, dim=-2))
    assert "sums to" in columns.message and "the last axis" in columns.message  # fmt: skip


def test_check_co_attention_context(capsys):
    from scrnn_lite.attention import co_attention

    assert teaching.check_co_attention_context(co_attention)

    def by_hand(alpha_e, alpha_kl, M, divisor=None, skeleton=True, transpose=False):
        G = M.clone()
        if skeleton:
            G[..., :-1] = G[..., :-1] * alpha_e[:, None, None, :]
        a = alpha_kl.transpose(1, 2) if transpose else alpha_kl
        return torch.einsum("bkl,blcj->bkcj", a, G) / (divisor or M.shape[1] - 1)

    assert teaching.check_co_attention_context(by_hand)
    assert (
        "divide the sum by K - 1"
        in teaching.check_co_attention_context(lambda e, a, M: by_hand(e, a, M, divisor=1)).message
    )
    assert (
        "not over all K"
        in teaching.check_co_attention_context(
            lambda e, a, M: by_hand(e, a, M, divisor=M.shape[1])
        ).message
    )
    assert (
        "not alpha_lk"
        in teaching.check_co_attention_context(
            lambda e, a, M: by_hand(e, a, M, transpose=True)
        ).message
    )
    assert "multiply column j of M_l by alpha^e_j" in teaching.check_co_attention_context(
        lambda e, a, M: by_hand(e, a, M, skeleton=False)).message  # fmt: skip


def test_check_sa_gru_step(capsys):
    from scrnn_lite.cells import SAGRUCell

    assert teaching.check_sa_gru_step(SAGRUCell.forward)

    def by_hand(cell, x, h, h_a, torch_style=False, context=True):
        a = h_a if context else 0 * h_a
        z = torch.sigmoid(x @ cell.W_zx.T + h @ cell.W_zh.T + a @ cell.W_za.T + cell.b_z)
        r = torch.sigmoid(x @ cell.W_rx.T + h @ cell.W_rh.T + a @ cell.W_ra.T + cell.b_r)
        if torch_style:  # torch.nn.GRUCell: reset after the matrix, z on the old state
            c = torch.tanh(x @ cell.W_cx.T + r * (h @ cell.W_ch.T) + cell.b_c)
            return (1 - z) * c + z * h
        c = torch.tanh(x @ cell.W_cx.T + (r * h) @ cell.W_ch.T + cell.b_c)
        return (1 - z) * h + z * c

    assert teaching.check_sa_gru_step(by_hand)
    torch_style = teaching.check_sa_gru_step(lambda *a: by_hand(*a, torch_style=True))
    assert not torch_style and "off by" in torch_style.message
    no_context = teaching.check_sa_gru_step(lambda *a: by_hand(*a, context=False))
    assert "h_a enters both gates" in no_context.message
    assert "returned shape (2, 6), expected (2, 5)" in teaching.check_sa_gru_step(
        lambda cell, x, h, h_a: x).message  # fmt: skip


def test_check_spatial_gru_step(capsys):
    from scrnn_lite.cells import SpatialGRUCell

    assert teaching.check_spatial_gru_step(SpatialGRUCell.forward)

    def by_hand(cell, M, O, Q, column_major=False):
        def P(W, X):
            Y = X.transpose(1, 2) if column_major else X
            out = (Y.flatten(1) @ W.T).view_as(Y)
            return out.transpose(1, 2) if column_major else out

        Z = torch.sigmoid(P(cell.W_zm, M) + P(cell.W_zq, Q) + P(cell.W_zo, O) + cell.B_z)
        R = torch.sigmoid(P(cell.W_rm, M) + P(cell.W_rq, Q) + P(cell.W_ro, O) + cell.B_r)
        C = torch.tanh(P(cell.W_cm, M) + P(cell.W_cq, R * Q) + cell.B_c)
        return (1 - Z) * Q + Z * C

    assert teaching.check_spatial_gru_step(by_hand)
    column_major = teaching.check_spatial_gru_step(lambda *a: by_hand(*a, column_major=True))
    assert "vec is row-major here" in column_major.message
    assert "(T + 1 = 4 columns, a batch of 2)" in column_major.message


def test_check_h_joint_and_its_reference(capsys):
    order = (0, 1, 0, 2, 1)
    states = [torch.full((1, 3, 2), float(s), dtype=torch.float64) for s in range(len(order))]
    states[2][0, :, -1] = torch.tensor([20.0, 21.0, 22.0], dtype=torch.float64)
    got = teaching.h_joint_from_walk(states, order, 3)
    # joint 0: step 2, joint 1: step 4, joint 2: step 3 (0-based), last columns
    assert got.tolist() == [[20.0, 21.0, 22.0, 4.0, 4.0, 4.0, 3.0, 3.0, 3.0]]
    assert teaching.h_joint_from_walk(states, order, 3, "first")[0, :3].tolist() == [0.0] * 3
    assert teaching.check_h_joint_of_walk(teaching.h_joint_from_walk)

    def first_visits(states, order, K):
        return torch.cat([states[list(order).index(k)][:, :, -1] for k in range(K)], -1)

    assert "after its last visit" in teaching.check_h_joint_of_walk(first_visits).message
    final_state = teaching.check_h_joint_of_walk(
        lambda st, o, K: torch.cat([st[-1][:, :, -1]] * K, -1)
    )
    assert "not the walk's final state" in final_state.message
    rows = teaching.check_h_joint_of_walk(
        lambda st, o, K: torch.cat([st[max(s for s, j in enumerate(o) if j == k)][:, -1]
                                    for k in range(K)], -1))  # fmt: skip
    assert "returned shape (2, 68), expected (2, 51)" in rows.message
    assert "the last column of the 3 x (T+1) state" in rows.message


# --- notebook 05: training ------------------------------------------------------------------


def test_check_step_decay(capsys):
    right = teaching.check_step_decay(lambda step, lr, decay, every: lr * decay ** (step // every))
    assert right and right.message == "\u2713 step_decay: right at all 21 steps of 3 schedules"
    every_step = teaching.check_step_decay(lambda step, lr, decay, every: lr * decay**step)
    assert every_step.message == (
        "\u2717 step_decay: at step 1 (lr 0.5, decay 0.1, every 10) the rate is 0.05, expected "
        "0.5. Hint: the rate drops once every `every` steps, not at every step: "
        "decay ** (step // every)"
    )
    smooth = teaching.check_step_decay(lambda step, lr, decay, every: lr * decay ** (step / every))
    assert "floor division" in smooth.message
    early = teaching.check_step_decay(
        lambda step, lr, decay, every: lr * decay ** ((step + 1) // every)
    )
    assert "at step 9 " in early.message and "the first drop comes at step `every`" in early.message
    as_tensor = teaching.check_step_decay(
        lambda step, lr, decay, every: torch.tensor(lr * decay ** (step // every))
    )
    assert "returned a Tensor, expected a float" in as_tensor.message
    numpy_float = teaching.check_step_decay(
        lambda step, lr, decay, every: np.float64(lr) * decay ** (step // every)
    )
    assert numpy_float
    off = teaching.check_step_decay(lambda step, lr, decay, every: 0.5 * decay ** (step // every))
    assert off.message.startswith("\u2717 step_decay: at step 0 (lr 0.0005, decay 0.95, every "
                                  "10000) the rate is 0.5, expected 0.0005")  # fmt: skip
    assert "Hint" not in off.message


def test_step_decay_is_the_trainers_learning_rate():
    from scrnn_lite.config import TrainConfig
    from scrnn_lite.train import learning_rate

    paper = TrainConfig()
    for step in (0, 9999, 10000, 99999):
        assert teaching.step_decay(step, 5e-4, 0.95, 10000) == learning_rate(step, paper)
    assert teaching.step_decay(25000, 5e-4, 0.95, 10000) == pytest.approx(5e-4 * 0.95**2)


def right_clip(grads, max_norm):
    norm = torch.sqrt(sum((g**2).sum() for g in grads))
    return [g * min(1.0, max_norm / norm.item()) for g in grads]


def test_check_clip_grad_norm(capsys):
    assert teaching.check_clip_grad_norm(right_clip)  # without torch's 1e-6: still right
    in_place = teaching.check_clip_grad_norm(
        lambda grads, c: (torch.nn.utils.clip_grad_norm_(
            [torch.nn.Parameter(torch.zeros_like(g)) for g in grads], c), grads)[1]
    )  # fmt: skip
    assert not in_place  # the parameters' gradients were never set: nothing was clipped
    per_tensor = teaching.check_clip_grad_norm(
        lambda grads, c: [g * min(1.0, c / g.norm().item()) for g in grads]
    )
    assert per_tensor.message.startswith("\u2717 clip_grad_norm: gradient 0: entry [0, 0]")
    assert "(three gradients of norm 3.455, max_norm 1)" in per_tensor.message
    assert "one norm over every entry of every tensor" in per_tensor.message
    always = teaching.check_clip_grad_norm(
        lambda grads, c: [g * c / torch.sqrt(sum((x**2).sum() for x in grads)) for g in grads]
    )
    assert "max_norm 100" in always.message and "min(1, max_norm / norm)" in always.message
    sum_of_norms = teaching.check_clip_grad_norm(
        lambda grads, c: [g * min(1.0, c / sum(x.norm().item() for x in grads)) for g in grads]
    )
    assert "not the sum of the tensors' norms" in sum_of_norms.message
    flat = teaching.check_clip_grad_norm(lambda grads, c: torch.cat([g.flatten() for g in grads]))
    assert "returned a Tensor, expected a list of 3 tensors" in flat.message
    fewer = teaching.check_clip_grad_norm(lambda grads, c: right_clip(grads, c)[:-1])
    assert "returned 2 tensors, expected 3, one per gradient" in fewer.message


def test_clip_reference_is_torch_and_leaves_its_input_alone():
    grads = [torch.tensor([3.0, 4.0]).double(), torch.tensor([12.0]).double()]
    clipped = teaching.clip_reference(grads, 1.3)  # global norm 13
    torch.testing.assert_close(clipped[0], torch.tensor([0.3, 0.4], dtype=torch.float64))
    torch.testing.assert_close(clipped[1], torch.tensor([1.2], dtype=torch.float64))
    assert grads[0].tolist() == [3.0, 4.0]


def right_update(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()


def update_clip_after_step(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)


def update_zero_after_backward(model, loss, optimizer, grad_clip):
    loss.backward()
    optimizer.zero_grad()
    optimizer.step()


def update_always_clip(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()


def test_check_update(capsys):
    right = teaching.check_update(right_update)
    assert right.message == (
        "\u2713 update: the same weights as train_step after 3 steps of SGD with clipping "
        "and of Adam without clipping"
    )
    no_zero = teaching.check_update(lesson05_training._update_no_zero_grad)
    assert no_zero.message.startswith(
        "\u2717 update: after step 2 the weights differ from train_step's in "
    )  # step 1 is right: the gradients start at zero
    assert "call optimizer.zero_grad() before loss.backward()" in no_zero.message
    for wrong in (lesson05_training._update_no_clip, update_clip_after_step):
        message = teaching.check_update(wrong).message
        assert "after step 1" in message and "(SGD with momentum 0.9, grad_clip 0.03)" in message
        assert "clip the gradients between loss.backward() and optimizer.step()" in message
    each = teaching.check_update(lesson05_training._update_clip_each)
    assert "one global norm, not one per tensor" in each.message
    wiped = teaching.check_update(update_zero_after_backward)
    assert "the weights did not move" in wiped.message
    no_none = teaching.check_update(update_always_clip)
    assert no_none.message.startswith("\u2717 update: update_always_clip raised TypeError")
    assert no_none.message.endswith("(Adam, grad_clip None (no clipping))")
    assert "not written yet" in teaching.check_update(stub).message


def test_check_update_leaves_the_global_random_state_alone():
    before = torch.random.get_rng_state()
    teaching.check_update(right_update)
    assert torch.equal(torch.random.get_rng_state(), before)
