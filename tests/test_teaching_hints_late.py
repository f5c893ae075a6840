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


# --- notebook 05: the slips of the update, the clipping and the schedule ----------------


def _update_zero_grad_after_step(model, loss, optimizer, grad_clip):
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    optimizer.zero_grad()  # too late: a gradient left before this call is stepped on


def test_an_update_that_clears_the_gradient_after_the_step_fails_with_its_hint():
    result = teaching.check_update(_update_zero_grad_after_step)
    assert not result
    assert result.message.startswith(f"{FAIL_MARK} update: after step 2 the weights differ")
    assert "Hint: clear the gradients before loss.backward(), not after optimizer.step()" in (
        result.message
    )
    from scrnn_lite.teaching import lesson05_training

    never = teaching.check_update(lesson05_training._update_no_zero_grad)
    assert never.message.startswith(f"{FAIL_MARK} update: after step 2 the weights differ")
    assert "Hint: gradients add up over backward() calls" in never.message  # told apart

    def model_zero_grad(model, loss, optimizer, grad_clip):
        model.zero_grad()
        loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimizer.step()

    assert teaching.check_update(model_zero_grad)  # clearing first, either way, passes


def test_the_update_check_hands_over_a_gradient_before_step_2():
    from scrnn_lite.teaching import lesson05_training as lesson

    seen = []

    def watch(model, loss, optimizer, grad_clip):
        seen.append(any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters()))
        optimizer.zero_grad()
        loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimizer.step()

    assert teaching.check_update(watch)
    assert lesson._UPDATE_STALE_GRAD_AT == 2
    assert seen[:3] == [False, True, True]  # step 1 from none; step 2 after the stray one


def test_clipping_values_instead_of_the_norm_is_named_in_both_exercises():
    def clip_values(model, loss, optimizer, grad_clip):
        optimizer.zero_grad()
        loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_value_(model.parameters(), grad_clip)
        optimizer.step()

    update = teaching.check_update(clip_values)
    assert not update and "(SGD with momentum 0.9, grad_clip 0.03)" in update.message
    assert "Hint: clip the norm: clip_grad_norm_" in update.message
    assert "clip_grad_value_ cuts each entry" in update.message
    clamp = teaching.check_clip_grad_norm(lambda grads, c: [g.clamp(-c, c) for g in grads])
    assert not clamp and "Hint: scale every gradient by one factor" in clamp.message
    assert "clip_grad_value_" in clamp.message


def test_rounding_the_number_of_drops_is_told_it_is_floor_division():
    rounded = teaching.check_step_decay(lambda s, lr, d, e: lr * d ** round(s / e))
    assert not rounded and "at step 9 (lr 0.5, decay 0.1, every 10)" in rounded.message
    assert "floor division" in rounded.message and "round(step / every)" in rounded.message
    assert "the first drop comes at step `every`" not in rounded.message  # (step + 1) // every's
    ceiling = teaching.check_step_decay(lambda s, lr, d, e: lr * d ** math.ceil(s / e))
    assert "floor division" in ceiling.message and "math.ceil" in ceiling.message
    early = teaching.check_step_decay(lambda s, lr, d, e: lr * d ** ((s + 1) // e))
    assert "the first drop comes at step `every`" in early.message  # its own hint still


def test_one_minus_decay_is_named():
    result = teaching.check_step_decay(lambda s, lr, d, e: lr * (1 - d) ** (s // e))
    assert not result and "at step 10 (lr 0.5, decay 0.1, every 10)" in result.message
    assert "Hint: decay is the factor each drop multiplies the rate by" in result.message
    assert "not (1 - decay)" in result.message


# --- notebook 06: the root, the norm, the axis, the unit, the joints, the frame -------------


def _euler_of_all_33_triples(frames):
    from data_tools.rotations import expmap_to_euler

    f = np.asarray(frames, dtype=np.float64)
    return expmap_to_euler(f.reshape(len(f), 33, 3)).reshape(f.shape)


def _masked(pred, truth):
    keep = truth.std(axis=0) > 1e-4
    return (pred - truth[: len(pred)]) * keep  # [F, 99]


def test_the_root_counted_gets_the_hint_the_exercise_promises():
    from data_tools import protocol

    def all_33(predicted, future):
        diff = _masked(_euler_of_all_33_triples(predicted), _euler_of_all_33_triples(future))
        return np.sqrt((diff**2).sum(-1))

    def root_put_back(predicted, future):
        pred, truth = protocol.to_euler(predicted), protocol.to_euler(future)
        pred[:, :6], truth[:, :6] = predicted[:, :6], future[:, :6]
        return np.sqrt((_masked(pred, truth) ** 2).sum(-1))

    for wrong in (all_33, root_put_back):
        result = teaching.check_euler_error(wrong)
        assert not result
        assert "(zero-velocity: 10 copies of the last observed frame)" in result.message
        assert "Hint: values 0-5 (the root's displacement and rotation) are set to zero" in (
            result.message
        )
        assert "expmap_to_euler on all 33 triples" in result.message


def test_an_euler_error_without_the_square_root_or_on_the_wrong_axis_is_named():
    from data_tools import protocol

    def squares(predicted, future, axis=-1, root=True):
        diff = _masked(protocol.to_euler(predicted), protocol.to_euler(future))
        total = (diff**2).sum(axis)
        return np.sqrt(total) if root else total

    no_root = teaching.check_euler_error(lambda p, f: squares(p, f, root=False))
    assert not no_root and "take the square root of their sum of squares" in no_root.message
    frames_axis = teaching.check_euler_error(lambda p, f: squares(p, f, axis=0))
    assert frames_axis.message.startswith(
        f"{FAIL_MARK} euler_error: returned shape (99,), expected (10,) (zero-velocity"
    )
    assert "Hint: one error per predicted frame" in frames_axis.message
    assert "(axis=-1, the last), not over the frames (axis=0)" in frames_axis.message
    one_number = teaching.check_euler_error(lambda p, f: squares(p, f, axis=None))
    assert "not one number for the whole window" in one_number.message
    assert teaching.check_euler_error(squares)


def test_mpjpe_in_cm_or_over_17_joints_is_named():
    from data_tools.kinematics import forward_kinematics
    from data_tools.skeleton import joint_layout

    def distances(predicted, truth):
        return np.linalg.norm(forward_kinematics(predicted) - forward_kinematics(truth), axis=-1)

    cm = teaching.check_mpjpe_error(lambda p, t: distances(p, t).mean(-1) / 10)
    assert not cm and "Hint: MPJPE is in mm" in cm.message and "the value in cm" in cm.message
    metres = teaching.check_mpjpe_error(lambda p, t: distances(p, t).mean(-1) / 1000)
    assert "the value in m)" in metres.message
    seventeen = list(joint_layout("paper17").joints_32)
    joints17 = teaching.check_mpjpe_error(lambda p, t: distances(p, t)[:, seventeen].mean(-1))
    assert not joints17 and "Hint: the mean over all 32 joints" in joints17.message
    assert "not over the 17 the model predicts" in joints17.message


def test_a_horizon_two_frames_early_is_named():
    def table(errors, horizons_ms):
        rows = [e.mean(axis=0)[[ms // 40 - 2 for ms in horizons_ms]] for e in errors.values()]
        return np.array(rows + [np.mean(rows, axis=0)])

    result = teaching.check_horizon_scores(table)
    assert not result and "raised" not in result.message
    assert "Hint: future frame 0 is already 40 ms ahead: h ms is frame h / 40 - 1" in (
        result.message
    )


def test_the_error_curves_of_06_name_the_unit_of_their_axis():
    import matplotlib.pyplot as plt

    from data_tools.protocol import ProtocolResult
    from scrnn_lite import viz

    curve = np.linspace(0.1, 1.0, 25)
    horizons = (80, 400, 1000)
    result = ProtocolResult(5, "srnn8", "euler", horizons,
                            {"walking": {ms: float(curve[ms // 40 - 1]) for ms in horizons}},
                            {}, {}, {"walking": curve})  # fmt: skip
    for metric, label in (("euler", "Euler-angle error (rad)"), ("mpjpe_mm", "MPJPE (mm)")):
        fig = viz.show_error_curves({"zero-velocity": {metric: result}}, metric=metric)
        assert fig.axes[0].get_ylabel() == label
        plt.close(fig)


# --- notebook 06: the sentences about the shipped models ---------------------------------


def test_the_spatial_gru_of_each_shipped_scrnn_is_said_from_its_config():
    from scrnn_lite.pretrained import load_pretrained
    from scrnn_lite.teaching.lesson06_evaluation import _spatial_gru_in_words as words

    runs = {name: load_pretrained(name) for name in ("scrnn-synthetic", "resgru-synthetic")}
    assert runs["scrnn-synthetic"].run_config.model.spatial_weights == "flatten"
    flatten = words(runs)
    assert flatten.startswith("`scrnn-synthetic` runs the spatial GRU under the kit's default "
                              "`flatten` reading (config `spatial_weights`)")  # fmt: skip
    assert "reaches the prediction" in flatten and "resgru" not in flatten
    shipped = load_pretrained("scrnn-h36m")
    assert shipped.run_config.model.spatial_weights == "left3x3"
    literal = words({"scrnn-h36m": shipped})
    assert literal.startswith("`scrnn-h36m` runs the spatial GRU under the literal `left3x3`")
    assert "the history in the co-attention map cannot reach the prediction" in literal
    assert "only the last column of the spatial GRU's state is read" in literal
    assert words({"resgru-synthetic": runs["resgru-synthetic"]}) == ""
