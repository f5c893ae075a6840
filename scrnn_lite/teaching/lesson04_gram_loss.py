"""The self-checks of notebook 04 (the weighted gram loss, Eq. 23-26), by exercise:
1 :func:`check_rbf_weights`, 2 :func:`check_weighted_gram`, 3 :func:`check_plane_rotation`;
and the reading notes' hand-worked example the notebook starts from.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from .answers import (
    Case,
    CheckResult,
    _call,
    _report,
    _seeded,
    orthogonal,
    proper_rotation,
    run_check,
    symmetric,
    unit_diagonal,
)

# The hand-worked example of the reading notes, item 10: d = 2, T' = 3.
WORKED_TRUTH = ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
WORKED_PREDICTION = ((1.0, 0.0), (0.0, 1.0), (0.0, 1.0))


def worked_example() -> tuple[torch.Tensor, torch.Tensor]:
    """The reading notes' hand-worked example (item 10): ``(prediction, truth)``, each
    [1, 3, 2] float64, so that every number of the lesson can be checked by hand."""
    as_batch = lambda rows: torch.tensor([rows], dtype=torch.float64)  # noqa: E731
    return as_batch(WORKED_PREDICTION), as_batch(WORKED_TRUTH)


def check_rbf_weights(fn: Callable) -> CheckResult:
    """Exercise (04): ``fn(frames, tau)`` -> Eq. 26's ``I`` [B, T', T'] for frames
    [B, T', D], against :func:`scrnn_lite.losses.rbf_weights`."""
    from ..losses import rbf_weights

    truth = worked_example()[1]
    frames = torch.randn(2, 5, 4, generator=_seeded(3), dtype=torch.float64)
    cases = [
        Case((truth, 1.0), "the worked example, tau = 1"),
        Case((frames, 2.0), "frames of shape (2, 5, 4), tau = 2"),
        Case((frames, 0.5), "frames of shape (2, 5, 4), tau = 0.5"),
    ]

    def sq_dist(x):
        return ((x[:, :, None] - x[:, None]) ** 2).sum(-1)

    mistakes = [
        ("Eq. 26 uses the squared distance ||x_i - x_j||^2",
         lambda x, tau: torch.exp(-sq_dist(x).sqrt() / tau**2)),
        ("divide by tau squared, not tau", lambda x, tau: torch.exp(-sq_dist(x) / tau)),
        ("the exponent is negative: exp(-distance / tau^2)",
         lambda x, tau: torch.exp(sq_dist(x) / tau**2)),
        ("||x_i - x_j||^2 sums the squared differences over the D values (.sum(-1)); "
         ".mean(-1) divides it by D",
         lambda x, tau: torch.exp(-sq_dist(x) / x.shape[-1] / tau**2)),
    ]  # fmt: skip
    return run_check(
        "rbf_weights", fn, cases, rbf_weights, properties=[symmetric, unit_diagonal],
        mistakes=mistakes, rtol=1e-9, atol=1e-12,
    )  # fmt: skip


def _gram_reference(frames: torch.Tensor, I: torch.Tensor, t: int) -> torch.Tensor:
    from ..losses import weighted_gram_matrices

    return weighted_gram_matrices(frames, I)[:, t - 1, :t, :t]


def check_weighted_gram(fn: Callable) -> CheckResult:
    """Exercise (04): ``fn(frames, I, t)`` -> ``G(x_t)`` of Eq. 24, [B, t, t], for frames
    [B, T', D], weights I [B, T', T'] and t = 1..T', against
    :func:`scrnn_lite.losses.weighted_gram_matrices`."""
    from ..losses import rbf_weights

    truth = worked_example()[1]
    frames = torch.randn(2, 6, 4, generator=_seeded(4), dtype=torch.float64)
    I_worked, I_frames = rbf_weights(truth, 1.0), rbf_weights(frames, 2.0)
    cases = [
        Case((truth, I_worked, 2), "the worked example, tau = 1, t' = 2"),
        Case((truth, I_worked, 3), "the worked example, tau = 1, t' = 3"),
        Case((frames, I_frames, 4), "frames of shape (2, 6, 4), tau = 2, t' = 4"),
        Case((frames, I_frames, 1), "frames of shape (2, 6, 4), tau = 2, t' = 1"),
    ]

    def unweighted(x, I, t):
        return x[:, :t] @ x[:, :t].transpose(1, 2)

    def weighted_once(x, I, t):
        return I[:, :t, t - 1, None] * unweighted(x, I, t)

    def next_column(x, I, t):
        if t >= I.shape[-1]:  # I[:, :t, t] is out of range there: no answer to compare
            return torch.full((x.shape[0], t, t), float("nan"), dtype=x.dtype)
        A = I[:, :t, t, None] * x[:, :t]
        return A @ A.transpose(1, 2)

    def squared_weights(x, I, t):
        return I[:, :t, t - 1, None] ** 2 * unweighted(x, I, t)

    def a_transpose_a(x, I, t):
        A = I[:, :t, t - 1, None] * x[:, :t]
        return A.transpose(1, 2) @ A

    mistakes = [
        ("each frame i is weighted by I[i, t'], its similarity to frame t'", unweighted),
        ("A = D X and G = A A^T, so entry (i, j) carries both I[i, t'] and I[j, t']",
         weighted_once),
        ("A = D X and G = A A^T, so entry (i, j) carries I[i, t'] I[j, t'], one weight of each "
         "frame; I[i, t']^2 on row i weighs only the row's frame", squared_weights),
        ("t is 1-based (t' = 1 .. T'), the indices 0-based: frame t' is row and column t - 1 "
         "of I, so its weights are I[:, :t, t - 1]; I[:, :t, t] is the next frame's column",
         next_column),
        ("G = A A^T, one row and one column per frame ([t', t']); A^T A is [D, D], the inner "
         "products of the values over the frames (the same shape here only because D = t')",
         a_transpose_a),
    ]  # fmt: skip
    return run_check(
        "weighted_gram", fn, cases, _gram_reference, properties=[symmetric],
        mistakes=mistakes, rtol=1e-9, atol=1e-12,
    )  # fmt: skip


def plane_rotation(d: int, i: int, j: int, angle: float) -> torch.Tensor:
    """The rotation of R^d by ``angle`` in the plane of axes i and j: [d, d] float64.

    The identity except ``Q[i, i] = Q[j, j] = cos(angle)``, ``Q[i, j] = -sin(angle)`` and
    ``Q[j, i] = sin(angle)``. The reference of notebook 04's exercise, and what the
    lesson uses until the student's version is right.
    """
    if not (0 <= i < d and 0 <= j < d and i != j):
        raise ValueError(f"plane_rotation: axes i = {i}, j = {j} must differ and lie in 0..{d - 1}")
    Q = torch.eye(d, dtype=torch.float64)
    c, s = math.cos(angle), math.sin(angle)
    Q[i, i], Q[j, j], Q[i, j], Q[j, i] = c, c, -s, s
    return Q


def _dtype_problem(fn: Callable, cases) -> str | None:
    """A square tensor of another dtype than float64, in words that fit a function with no
    tensor input (the general check speaks of keeping the input's dtype)."""
    for case in cases:
        got, failure = _call(fn, case)
        if failure is not None:
            return None  # the general check reports it
        d = case.args[0]
        if isinstance(got, torch.Tensor) and got.shape == (d, d) and got.dtype != torch.float64:
            return (
                f"returned dtype {got.dtype}, expected torch.float64 ({case.label}). Hint: "
                "plane_rotation has no tensor input to take a dtype from, and torch makes "
                "float32 unless told: create Q with dtype=torch.float64 (torch.eye(d, "
                "dtype=torch.float64))"
            )
    return None


def check_plane_rotation(fn: Callable) -> CheckResult:
    """Exercise (04): ``fn(d, i, j, angle)`` -> the plane rotation [d, d] float64,
    against :func:`plane_rotation`."""
    cases = [
        Case((2, 0, 1, 0.7), "d = 2, i = 0, j = 1, angle = 0.7"),
        Case((5, 1, 3, -1.2), "d = 5, i = 1, j = 3, angle = -1.2"),
        Case((4, 3, 0, 2.0), "d = 4, i = 3, j = 0, angle = 2.0"),
        Case((43, 0, 1, 0.7), "d = 43, i = 0, j = 1, angle = 0.7"),
    ]
    mistakes = [
        ("that is the rotation by -angle: Q[i, j] = -sin(angle) and Q[j, i] = +sin(angle)",
         lambda d, i, j, a: plane_rotation(d, i, j, -a)),
        ("angle is in radians, as math.cos and math.sin take it: no conversion "
         "(math.radians would read 0.7 as 0.7 degrees)",
         lambda d, i, j, a: plane_rotation(d, i, j, math.radians(a))),
        ("angle is in radians already, as math.cos and math.sin take it: no conversion "
         "(math.degrees turns it into degrees)",
         lambda d, i, j, a: plane_rotation(d, i, j, math.degrees(a))),
    ]  # fmt: skip
    problem = _dtype_problem(fn, cases)
    if problem is not None:
        return _report("plane_rotation", False, problem)
    return run_check(
        "plane_rotation", fn, cases, plane_rotation, properties=[orthogonal, proper_rotation],
        mistakes=mistakes, rtol=1e-12, atol=1e-12,
    )  # fmt: skip
