"""The self-checks of notebooks 04-06 name each usual slip: every slip below is fed to its
check, which must fail it with the hint that names the idea (never a bare "entry [0, 0]
is x" or a raw exception)."""

from __future__ import annotations

import math

import numpy as np
import torch

from scrnn_lite import teaching
from scrnn_lite.teaching import FAIL_MARK, PASS_MARK

# --- notebook 04 ---------------------------------------------------------------------


def test_a_transpose_a_is_named_even_where_its_shape_is_right(capsys):
    def a_transpose_a(frames, I, t):
        A = I[:, :t, t - 1, None] * frames[:, :t]
        return A.transpose(1, 2) @ A  # [B, D, D]: with D = t' = 2 the shape matches

    result = teaching.check_weighted_gram(a_transpose_a)
    assert not result
    assert "(the worked example, tau = 1, t' = 2)" in result.message
    assert "Hint: G = A A^T, one row and one column per frame" in result.message
    assert "A^T A is [D, D]" in result.message


def _rotation(d, i, j, angle, dtype=torch.float64):
    Q = torch.eye(d, dtype=dtype)
    c, s = math.cos(angle), math.sin(angle)
    Q[i, i], Q[j, j], Q[i, j], Q[j, i] = c, c, -s, s
    return Q


def test_degrees_for_radians_is_named_both_ways():
    as_degrees = teaching.check_plane_rotation(
        lambda d, i, j, a: _rotation(d, i, j, math.radians(a))
    )
    assert not as_degrees and "Hint: angle is in radians" in as_degrees.message
    assert "math.radians" in as_degrees.message
    to_degrees = teaching.check_plane_rotation(
        lambda d, i, j, a: _rotation(d, i, j, a * 180 / math.pi)
    )
    assert not to_degrees and "math.degrees" in to_degrees.message


def test_float32_rotation_is_told_there_is_no_input_dtype_to_keep():
    single = teaching.check_plane_rotation(
        lambda d, i, j, a: _rotation(d, i, j, a, dtype=torch.float32)
    )
    assert not single
    assert single.message.startswith(
        f"{FAIL_MARK} plane_rotation: returned dtype torch.float32, expected torch.float64 "
        "(d = 2, i = 0, j = 1, angle = 0.7). Hint: plane_rotation has no tensor input"
    )
    assert "keep the dtype of the input" not in single.message
    assert "dtype=torch.float64" in single.message
    assert teaching.check_plane_rotation(_rotation)  # the same function in float64 passes


# --- notebook 05 ---------------------------------------------------------------------


def _factor(grads, max_norm, norm):
    return [g * min(1.0, max_norm / norm) for g in grads]


def test_a_global_norm_without_its_square_root_is_named():
    no_root = teaching.check_clip_grad_norm(
        lambda grads, c: _factor(grads, c, sum((g**2).sum() for g in grads).item())
    )
    assert not no_root
    assert "(three gradients of norm 3.455, max_norm 1)" in no_root.message
    assert "Hint: the global norm is the square root of the sum of" in no_root.message
    assert "without the root" in no_root.message


def test_clipping_in_place_fails_though_its_values_are_right(capsys):
    def in_place(grads, max_norm):
        norm = torch.sqrt(sum((g**2).sum() for g in grads)).item()
        for g in grads:
            g.mul_(min(1.0, max_norm / norm))
        return grads

    def in_place_new_list(grads, max_norm):
        norm = torch.sqrt(sum((g**2).sum() for g in grads)).item()
        for g in grads:
            g *= min(1.0, max_norm / norm)
        return list(grads)

    for wrong in (in_place, in_place_new_list):
        result = teaching.check_clip_grad_norm(wrong)
        assert not result
        assert result.message.startswith(
            f"{FAIL_MARK} clip_grad_norm: changed the gradients it was given (gradient 0 first;"
        )
        assert "Hint: return new tensors and leave the ones given as they were" in result.message
    right = teaching.check_clip_grad_norm(
        lambda grads, c: _factor(grads, c, torch.sqrt(sum((g**2).sum() for g in grads)).item())
    )
    assert right.message.startswith(f"{PASS_MARK} clip_grad_norm")


# --- notebook 06 ---------------------------------------------------------------------


def test_an_euler_error_without_a_mask_gets_the_mask_hint():
    from data_tools import protocol

    def no_mask(predicted, future):
        truth, pred = protocol.to_euler(future), protocol.to_euler(predicted)
        return np.sqrt(((pred - truth[: len(pred)]) ** 2).sum(-1))

    result = teaching.check_euler_error(no_mask)
    assert not result
    assert "Hint: apply the mask m" in result.message
    assert "never in the prediction" not in result.message  # that is another slip's hint


def test_the_mask_from_the_prediction_keeps_its_own_hint():
    from scrnn_lite.teaching import lesson06_evaluation

    result = teaching.check_euler_error(
        lambda p, f: lesson06_evaluation._euler_mistake(p, f, keep_from="prediction")
    )
    assert "(zero-velocity: 10 copies of the last observed frame)" in result.message
    assert "never in the prediction" in result.message


def test_the_norm_over_the_joints_axis_is_named():
    from data_tools.kinematics import forward_kinematics

    def over_joints(predicted, truth):
        gap = forward_kinematics(predicted) - forward_kinematics(truth)  # [F, 32, 3]
        return np.linalg.norm(gap, axis=1).mean(-1)  # shape [F] all the same

    result = teaching.check_mpjpe_error(over_joints)
    assert not result
    assert "Hint: a joint's distance is the norm over its x, y, z" in result.message
    assert "norm over the joints (axis 1)" in result.message


def test_a_horizon_index_off_by_one_is_a_hint_not_a_raw_index_error():
    def table(errors, horizons_ms, shift):
        rows = [e.mean(axis=0)[[ms // 40 - 1 + shift for ms in horizons_ms]]
                for e in errors.values()]  # fmt: skip
        return np.array(rows + [np.mean(rows, axis=0)])

    for shift in (1, 2):  # ms // 40, and ms // 40 + 1
        result = teaching.check_horizon_scores(lambda e, h, s=shift: table(e, h, s))
        assert not result
        assert "raised IndexError" in result.message
        assert "(3 actions of 8, 4 and 2 windows, 25 frames; horizons 80, 160, 400, 1000 ms)" in (
            result.message
        )
        assert (
            "Hint: frames are counted from 0, so h ms is frame h / 40 - 1: 1000 ms is frame 24, "
            "and 25 frames end at index 24"
        ) in result.message
    assert teaching.check_horizon_scores(lambda e, h: table(e, h, 0))


def test_another_error_of_a_table_is_left_to_the_general_check():
    def broken(errors, horizons_ms):
        raise KeyError("walking")

    result = teaching.check_horizon_scores(broken)
    assert "raised KeyError" in result.message and "Hint" not in result.message


def test_06s_sentences_name_the_horizons_in_words():
    from scrnn_lite.teaching.lesson06_evaluation import _horizons_in_words as words

    hz = (80, 160, 320, 400, 560, 640, 720, 1000)
    assert words([], hz) == "at no horizon"
    assert words(hz, hz) == "at every horizon"
    assert words([80, 160, 320, 400, 560], hz) == "up to 560 ms"
    assert words([400, 560, 640, 720, 1000], hz) == "from 400 ms on"
    assert words([320, 400, 560, 640, 720], hz) == "from 320 to 720 ms"
    assert words([80, 160, 1000], hz) == "at 80, 160 and 1000 ms"
    assert words([560], hz) == "at 560 ms only"
