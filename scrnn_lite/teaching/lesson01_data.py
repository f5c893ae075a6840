"""The self-checks of notebook 01 (rotations, the skeleton, the protocol), by exercise:
1 :func:`check_rodrigues`, 2 :func:`check_non_bone_steps`, 3 :func:`check_window_starts`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from .answers import Case, CheckResult, _seeded, orthogonal, proper_rotation, run_check


def _rodrigues_swapped(r: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula with sin and cos swapped, ``I + cos(theta) K + (1 - sin(theta))
    K^2``: a known mistake."""
    theta = torch.linalg.norm(r, dim=-1, keepdim=True)[..., None]  # [..., 1, 1]
    u = r / torch.where(theta[..., 0] > 0, theta[..., 0], torch.ones_like(theta[..., 0]))
    zero = torch.zeros_like(u[..., 0])
    K = torch.stack([torch.stack([zero, -u[..., 2], u[..., 1]], -1),
                     torch.stack([u[..., 2], zero, -u[..., 0]], -1),
                     torch.stack([-u[..., 1], u[..., 0], zero], -1)], -2)  # fmt: skip
    return torch.eye(3, dtype=r.dtype) + torch.cos(theta) * K + (1 - torch.sin(theta)) * K @ K


def check_rodrigues(fn: Callable) -> CheckResult:
    """Exercise (01): ``fn(r)`` axis-angle [..., 3] -> rotation matrices [..., 3, 3]
    (float64 in, float64 out), against :func:`data_tools.rotations.expmap_to_rotmat`.

    Inputs: a quarter turn about z, a seeded batch whose row 2 is the zero rotation,
    and a [2, 2, 3] batch.
    """
    from data_tools.rotations import expmap_to_rotmat

    batch = torch.randn(5, 3, generator=_seeded(1), dtype=torch.float64)
    batch[2] = 0.0
    at_zero = "at r = 0 the angle is 0 and r / |r| is 0 / 0; give the identity there"
    cases = [
        Case((torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64),), "r = (0, 0, pi/2)"),
        Case((batch,), "r of shape (5, 3) whose row 2 is (0, 0, 0), the zero rotation",
             nan_hint=at_zero),
        Case((torch.randn(2, 2, 3, generator=_seeded(2), dtype=torch.float64),),
             "r of shape (2, 2, 3)"),
    ]  # fmt: skip
    mistakes = [
        ("that is R^T, the rotation by -r: check the signs in K", lambda r: expmap_to_rotmat(-r)),
        ("sin and cos are swapped: R = I + sin(theta) K + (1 - cos(theta)) K^2 (a quarter turn "
         "then gives the identity: cos(pi/2) = 0 and 1 - sin(pi/2) = 0)", _rodrigues_swapped),
    ]  # fmt: skip
    return run_check(
        "rodrigues", fn, cases, expmap_to_rotmat, properties=[orthogonal, proper_rotation],
        mistakes=mistakes, rtol=1e-9, atol=1e-12,
    )  # fmt: skip


def check_non_bone_steps(fn: Callable) -> CheckResult:
    """Exercise (01): ``fn(order, parents)`` -> the 0-based steps s where
    ``order[s] -> order[s + 1]`` is not a bone, against
    :func:`data_tools.skeleton.non_bone_steps`, on the four orders of Fig. 4 and a
    three-joint chain."""
    from data_tools.skeleton import joint_layout, joint_order, non_bone_steps

    parents = joint_layout("paper17").parents
    cases = [Case((joint_order(name), parents), f"the {name} order")
             for name in ("traveling", "traveling-as-printed", "surrounding", "id")]  # fmt: skip
    cases.append(Case(((0, 1, 2, 2, 0), (-1, 0, 1)), "order (0, 1, 2, 2, 0) on a chain 0-1-2"))
    mistakes = [
        ("a bone joins a joint and its parent, in either direction: check (a, b) and (b, a)",
         lambda order, par: [s for s, (a, b) in enumerate(zip(order[:-1], order[1:]))
                             if par[b] != a]),
        ("the steps are counted from 0: step s goes from order[s] to order[s + 1]",
         lambda order, par: [s + 1 for s in non_bone_steps(order, par)]),
    ]  # fmt: skip
    return run_check("non_bone_steps", fn, cases, non_bone_steps, mistakes=mistakes, item="step")


def _window_starts_generator(lengths, n_windows=8, bit_generator=np.random.PCG64):
    """The protocol's draws made with numpy's Generator API instead (``default_rng`` is the
    Generator on PCG64; ``Generator(MT19937(seed))`` seeds its Mersenne Twister otherwise
    than the legacy RandomState): a known mistake."""
    rng = np.random.Generator(bit_generator(1234567890))
    return [(k % 2 + 1, int(rng.integers(16, lengths[k % 2] - 150))) for k in range(n_windows)]


def _window_starts_bound(lengths, n_windows=8, high=-150):
    """The protocol's draws with another upper bound ``randint(16, T + high)``: a known
    mistake when ``high`` is -149 or -151."""
    rng = np.random.RandomState(1234567890)
    return [(k % 2 + 1, int(rng.randint(16, lengths[k % 2] + high))) for k in range(n_windows)]


def check_window_starts(fn: Callable) -> CheckResult:
    """Exercise (01): ``fn(lengths, n_windows)`` -> the protocol's ``(sub, start)`` pairs,
    against :func:`data_tools.protocol.window_starts`.

    The lengths (230, 230) leave exactly 64 starts, 16 .. 79: there a bound off by one
    (``T - 149``) changes the legacy generator's bit mask and with it every draw, where
    most lengths would hide it."""
    from data_tools.protocol import window_starts

    cases = [
        Case(((250, 250), 8), "lengths (250, 250), 8 windows"),
        Case(((230, 230), 8), "lengths (230, 230), 8 windows"),
        Case(((1600, 1200), 8), "lengths (1600, 1200), 8 windows"),
        Case(((700, 3000), 4), "lengths (700, 3000), 4 windows"),
    ]
    mistakes = [
        (
            "numpy.random.default_rng draws other numbers from the same seed; the "
            "protocol uses a fresh legacy numpy.random.RandomState(1234567890)",
            _window_starts_generator,
        ),
        (
            "numpy's Generator API draws other numbers from the same seed, even on an MT19937 "
            "(Generator(MT19937(seed)) seeds it otherwise than the legacy generator does); the "
            "protocol uses a fresh legacy numpy.random.RandomState(1234567890) and its randint",
            lambda lengths, n: _window_starts_generator(lengths, n, np.random.MT19937),
        ),
        (
            "the start is the first observed frame; do not add the 50 observed frames",
            lambda lengths, n: [(s, t + 50) for s, t in window_starts(lengths, n)],
        ),
        (
            "window k uses sub-sequence k % 2 + 1 (1, 2, 1, 2, ...)",
            lambda lengths, n: [(3 - s, t) for s, t in window_starts(lengths, n)],
        ),
        (
            "the bound is randint(16, T - 150) exactly: numpy already leaves the upper bound "
            "out, and T - 149 makes the legacy generator draw other numbers",
            lambda lengths, n: _window_starts_bound(lengths, n, -149),
        ),
        (
            "the bound is randint(16, T - 150) exactly (numpy leaves the upper bound out); "
            "T - 151 draws other numbers",
            lambda lengths, n: _window_starts_bound(lengths, n, -151),
        ),
    ]
    return run_check("window_starts", fn, cases, window_starts, mistakes=mistakes, item="window")
