"""Forward kinematics of the 32-joint skeleton and MPJPE: hand-computed poses, bone
lengths, numpy/torch agreement."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from data_tools.kinematics import forward_kinematics, integrate_root, mpjpe
from data_tools.rotations import expmap_to_rotmat
from data_tools.skeleton import OFFSETS_32, PARENTS_32


def zero_pose(*batch: int) -> np.ndarray:
    return np.zeros((*batch, 99))


def set_joint(frame: np.ndarray, j: int, r) -> np.ndarray:
    frame[..., 3 + 3 * j : 6 + 3 * j] = r
    return frame


def test_zero_pose_puts_joints_at_the_cumulative_offsets():
    pos = forward_kinematics(zero_pose())
    assert pos.shape == (32, 3)
    # by hand from the offset table
    np.testing.assert_array_equal(pos[0], [0, 0, 0])
    np.testing.assert_allclose(pos[1], [-132.948591, 0, 0], atol=1e-9)
    # right foot: hip + thigh + shin
    np.testing.assert_allclose(pos[3], [-132.948591, -442.894612 - 454.206447, 0], atol=1e-9)
    # right toe base: + foot offset along z
    np.testing.assert_allclose(
        pos[4], [-132.948591, -442.894612 - 454.206447, 162.767078], atol=1e-9
    )
    # head: 0.1 + spine1 + neck + head offsets, all along y
    np.testing.assert_allclose(
        pos[14], [0, 0.1 + 233.383263 + 257.077681 + 121.134938, 0], atol=1e-9
    )
    # left hand: through the clavicle j16, which sits where the neck base j13 sits
    np.testing.assert_allclose(pos[16], pos[13], atol=0)
    np.testing.assert_allclose(
        pos[19],
        [0, 0.1 + 233.383263 + 257.077681 + 151.034226 + 278.882773 + 251.733451, 0],
        atol=1e-9,
    )
    # the general statement: each joint is the sum of the offsets along its chain
    for j in range(32):
        total, k = np.zeros(3), j
        while k >= 0:
            total += OFFSETS_32[k]
            k = PARENTS_32[k]
        np.testing.assert_allclose(pos[j], total, atol=1e-9)


def test_a_90_degree_turn_of_the_right_hip_moves_its_children_as_by_hand():
    frame = set_joint(zero_pose(), 1, [math.pi / 2, 0, 0])
    pos = forward_kinematics(frame)
    rest = forward_kinematics(zero_pose())
    # W_1 = Rod(-r_1) = Rx(-90 deg) maps (0, y, 0) to (0, 0, -y):
    # the knee offset (0, -442.894612, 0) becomes (0, 0, 442.894612)
    np.testing.assert_allclose(pos[1], rest[1], atol=1e-12)  # the hip itself does not move
    np.testing.assert_allclose(pos[2], [-132.948591, 0, 442.894612], atol=1e-9)
    np.testing.assert_allclose(pos[3], [-132.948591, 0, 442.894612 + 454.206447], atol=1e-9)
    # the toe offset (0, 0, 162.767078) becomes (0, 162.767078, 0)
    np.testing.assert_allclose(
        pos[4], [-132.948591, 162.767078, 442.894612 + 454.206447], atol=1e-9
    )
    # nothing outside the right leg moves
    others = [j for j in range(32) if j not in (2, 3, 4, 5)]
    np.testing.assert_allclose(pos[others], rest[others], atol=1e-12)


def test_a_90_degree_turn_of_the_right_elbow_about_z():
    frame = set_joint(zero_pose(), 26, [0, 0, math.pi / 2])
    pos = forward_kinematics(frame)
    rest = forward_kinematics(zero_pose())
    # Rz(-90 deg) maps (0, y, 0) to (y, 0, 0): the forearm now points along +x
    np.testing.assert_allclose(pos[26], rest[26], atol=1e-12)
    np.testing.assert_allclose(pos[27], rest[26] + [251.728680, 0, 0], atol=1e-9)
    np.testing.assert_allclose(pos[30], rest[26] + [251.728680 + 137.499922, 0, 0], atol=1e-9)


def test_rotations_compose_down_the_chain():
    # a quarter turn at the shoulder and another at the elbow, both about x: Rx(-90 deg)
    # takes the upper arm from +y to -z, and the forearm, turned twice, from +y to -y
    frame = set_joint(zero_pose(), 25, [math.pi / 2, 0, 0])
    frame = set_joint(frame, 26, [math.pi / 2, 0, 0])
    pos = forward_kinematics(frame)
    rest = forward_kinematics(zero_pose())
    np.testing.assert_allclose(pos[26] - pos[25], [0, 0, -278.892924], atol=1e-9)
    np.testing.assert_allclose(pos[27] - pos[26], [0, -251.728680, 0], atol=1e-9)
    np.testing.assert_allclose(pos[25], rest[25], atol=1e-12)


def test_bone_lengths_are_preserved_under_random_rotations(rng):
    frames = rng.normal(scale=1.5, size=(20, 99))
    pos = forward_kinematics(frames)
    for j, p in enumerate(PARENTS_32):
        if p < 0:
            continue
        length = np.linalg.norm(pos[:, j] - pos[:, p], axis=-1)
        np.testing.assert_allclose(length, np.linalg.norm(OFFSETS_32[j]), atol=1e-9)


def test_root_at_origin_ignores_values_0_to_5(rng):
    frames = rng.normal(size=(6, 99))
    cleared = frames.copy()
    cleared[:, :6] = 0.0
    np.testing.assert_array_equal(forward_kinematics(frames), forward_kinematics(cleared))
    # the input is not modified
    assert not np.array_equal(frames[:, :6], cleared[:, :6])


def test_absolute_root_rotates_the_whole_body_and_ignores_translation(rng):
    frames = rng.normal(size=(5, 99))
    at_origin = forward_kinematics(frames)
    absolute = forward_kinematics(frames, root_at_origin=False)
    W0 = expmap_to_rotmat(-frames[:, 3:6])  # [5, 3, 3]
    np.testing.assert_allclose(absolute, at_origin @ W0.transpose(0, 2, 1), atol=1e-9)
    shifted = frames.copy()
    shifted[:, :3] += 1000.0
    np.testing.assert_array_equal(forward_kinematics(shifted, root_at_origin=False), absolute)


def test_torch_fk_does_not_warn():
    # torch warns (once per process) when it wraps the read-only offset table
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        forward_kinematics(torch.zeros(2, 99, dtype=torch.float64))


@pytest.mark.parametrize("root_at_origin", [True, False])
def test_numpy_and_torch_agree(rng, root_at_origin):
    frames = rng.normal(size=(3, 4, 99))
    pos_np = forward_kinematics(frames, root_at_origin=root_at_origin)
    t = torch.tensor(frames, requires_grad=True)
    pos_t = forward_kinematics(t, root_at_origin=root_at_origin)
    assert pos_t.shape == pos_np.shape == (3, 4, 32, 3)
    np.testing.assert_allclose(pos_t.detach().numpy(), pos_np, rtol=0, atol=1e-9)
    pos_t.sum().backward()
    assert torch.isfinite(t.grad).all()
    # values 0-2 never matter, 3-5 only with an absolute root
    assert torch.all(t.grad[..., :3] == 0)
    assert bool(torch.all(t.grad[..., 3:6] == 0)) is root_at_origin


def test_mpjpe_of_identical_poses_is_zero_and_of_a_shift_is_the_shift(rng):
    pos = forward_kinematics(rng.normal(size=(4, 99)))
    assert np.array_equal(mpjpe(pos, pos), np.zeros(4))
    shift = np.array([3.0, -4.0, 12.0])  # length 13
    np.testing.assert_allclose(mpjpe(pos + shift, pos), 13.0, atol=1e-12)
    # the mean over joints, not the norm of all: one joint off by 32 mm gives 1 mm
    off = pos.copy()
    off[:, 5, 0] += 32.0
    np.testing.assert_allclose(mpjpe(off, pos), 1.0, atol=1e-12)
    t = torch.tensor(pos)
    np.testing.assert_allclose(mpjpe(t + torch.tensor(shift), t).numpy(), 13.0, atol=1e-12)


def test_integrate_root_follows_the_increment_formulas():
    # two frames turning 90 deg about y each, moving 10 mm along x each
    frames = np.zeros((3, 99))
    frames[:, 0] = 10.0
    frames[:, 4] = math.pi / 2
    R, T = integrate_root(frames)
    Ry90 = expmap_to_rotmat(np.array([0, math.pi / 2, 0]))
    np.testing.assert_allclose(R[0], Ry90, atol=1e-12)
    np.testing.assert_allclose(R[1], Ry90 @ Ry90, atol=1e-12)
    # T_t = T_{t-1} + R_{t-1}^T dT_t with R_{-1} = I
    np.testing.assert_allclose(T[0], [10, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[1], [10, 0, 0] + Ry90.T @ [10, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[2], T[1] + (Ry90 @ Ry90).T @ [10, 0, 0], atol=1e-12)
