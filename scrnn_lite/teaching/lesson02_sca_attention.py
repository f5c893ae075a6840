"""The self-checks of notebook 02 (the skeleton, joint and co-attention, Eq. 5-7 and 13-16),
by exercise: 1 :func:`check_skeleton_attention`, 2 :func:`check_joint_attention`,
3 :func:`check_co_attention_context`.
"""

from __future__ import annotations

import contextlib
import io
import re
from collections.abc import Callable, Sequence

import torch

from .answers import (
    FAIL_MARK,
    Case,
    CheckResult,
    _call,
    _randn,
    _report,
    _seeded_module,
    rows_sum_to_one,
    run_check,
    zero_diagonal,
)

_NOT_MULTIPLIABLE = re.compile(r"cannot be multiplied \((\d+)x(\d+) and (\d+)x(\d+)\)")


def _with_shape_hint(exercise: str, cases: Sequence[Case], run: Callable[[], CheckResult]):
    """``run()`` (a check), with a hint added when the answer raised torch's "cannot be
    multiplied" on a case: it names the weight not transposed (the parameters of the
    case's first argument, a module, whose shape is the second matrix's). The line is
    printed once, amended or as ``run`` printed it."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        result = run()
    found = None if result.ok else _NOT_MULTIPLIABLE.search(result.message)
    case = next((c for c in cases if f"({c.label})" in result.message), None)
    if found is None or case is None or " raised RuntimeError: " not in result.message:
        print(printed.getvalue(), end="")
        return result
    rows, cols = int(found[3]), int(found[4])
    module = case.args[0]
    names = [name for name, p in getattr(module, "named_parameters", list)()
             if tuple(p.shape) == (rows, cols)]  # fmt: skip
    which = f"{', '.join(names)} ([{rows}, {cols}])" if names else "a weight W"
    verb = "map" if len(names) > 1 else "maps"
    hint = (
        f"{which} {verb} a batch of row vectors x [..., {cols}] as x @ W.T, to [..., {rows}]; "
        f"x @ W multiplies by W untransposed, whose {rows} rows do not fit the {cols} values "
        "of x"
    )
    text = result.message.removeprefix(f"{FAIL_MARK} {exercise}: ")
    return _report(exercise, False, f"{text}. Hint: {hint}")


def _skeleton_parts(att, h_prev, F, *, tau=None, mean=True, weighted=True, dim=-1):
    """Eq. 5-7 written out, with the switches that make the usual mistakes."""
    e = torch.tanh((h_prev @ att.U_eh.T)[:, None] + F @ att.U_ef.T + att.b_e)  # [B, T, a_e]
    beta = e @ att.w_e  # [B, T]
    alpha = torch.softmax(beta / (att.tau if tau is None else tau), dim=dim)
    F_a = alpha[:, :, None] * F if weighted else F
    h_a = F_a.sum(1) / F.shape[1] if mean else F_a.sum(1)
    return alpha, h_a


def check_skeleton_attention(fn: Callable) -> CheckResult:
    """Exercise (02): ``fn(att, h_prev, F)`` -> ``(alpha_e, h_a)``, Eq. 5-7, for a
    :class:`~scrnn_lite.attention.SkeletonAttention` ``att`` (its ``U_eh, U_ef, b_e,
    w_e, tau``), ``h_prev`` [B, H] and ``F`` [B, T, d]: ``alpha_e`` [B, T], ``h_a``
    [B, d] (the mean over T), against ``att(h_prev, F)``."""
    from ..attention import SkeletonAttention

    def att(H, d, a_e, tau, seed):
        return _seeded_module(lambda: SkeletonAttention(H, d, a_e, tau, "mean_T"), seed)

    cases = [
        Case((att(5, 6, 4, 1.0, 10), _randn(2, 5, seed=11), _randn(2, 7, 6, seed=12)),
             "H = 5, d = 6, a_e = 4, T = 7, tau = 1"),
        Case((att(5, 6, 4, 0.5, 10), _randn(2, 5, seed=11), _randn(2, 7, 6, seed=12)),
             "the same with tau = 0.5"),
        Case((att(8, 9, 9, 2.0, 13), _randn(3, 8, seed=14), _randn(3, 50, 9, seed=15)),
             "H = 8, d = 9, a_e = 9, T = 50, tau = 2"),
    ]  # fmt: skip
    mistakes = [
        ("softmax(beta, tau) divides the scores by tau before the softmax (att.tau)",
         lambda a, h, F: _skeleton_parts(a, h, F, tau=1.0)),
        ("softmax(beta, tau) divides the scores by tau: beta / att.tau, not beta * att.tau "
         "(a small tau sharpens the weights)",
         lambda a, h, F: _skeleton_parts(a, h, F, tau=1.0 / a.tau)),
        ("Eq. 7 takes the mean over the T frames: h_a = (1/T) sum_j alpha^e_j F(:, j)",
         lambda a, h, F: _skeleton_parts(a, h, F, mean=False)),
        ("h_a averages the weighted frames F_a(:, j) = alpha^e_j F(:, j), not the frames",
         lambda a, h, F: _skeleton_parts(a, h, F, weighted=False)),
        ("the softmax runs over the T frames, the last axis of beta [B, T]",
         lambda a, h, F: _skeleton_parts(a, h, F, dim=0)),
    ]  # fmt: skip
    return _with_shape_hint("skeleton_attention", cases, lambda: run_check(
        "skeleton_attention", fn, cases, lambda a, h, F: a(h, F), properties=[rows_sum_to_one],
        mistakes=mistakes, rtol=1e-9, atol=1e-12, parts=("alpha_e", "h_a"),
    ))  # fmt: skip


def _joint_weights(att, M, *, swap=False, mean=False, tau=None, mask="before", dim=-1,
                   untransposed=()):  # fmt: skip
    """Eq. 13-14 written out, with the switches that make the usual mistakes;
    ``untransposed`` names the weights ("query", "key") used as ``M1 @ U`` (square
    [3, 3] when a_c = 3, so no shape error)."""
    M1 = M.mean(-1) if mean else M.sum(-1)  # [B, K, 3]
    U_query, U_key = (att.U_cm, att.U_cb) if swap else (att.U_cb, att.U_cm)
    U_query = U_query if "query" in untransposed else U_query.T
    U_key = U_key if "key" in untransposed else U_key.T
    u, v = M1 @ U_query, M1 @ U_key + att.b_c  # [B, K, a_c]
    beta = torch.tanh(u[:, :, None] + v[:, None, :]) @ att.w_c  # [B, K, K]
    eye = torch.eye(M.shape[1], dtype=torch.bool)
    if mask == "before":
        beta = beta.masked_fill(eye, float("-inf"))
    alpha = torch.softmax(beta / (att.tau if tau is None else tau), dim=dim)
    return alpha.masked_fill(eye, 0.0) if mask == "after" else alpha


def check_joint_attention(fn: Callable) -> CheckResult:
    """Exercise (02): ``fn(att, M)`` -> ``alpha_kl`` [B, K, K], Eq. 13-14, for a
    :class:`~scrnn_lite.attention.JointAttention` ``att`` (``U_cb, U_cm, b_c, w_c,
    tau``; the shared bias, time sums) and joint maps ``M`` [B, K, 3, T+1]: zero
    diagonal, each row summing to 1 over l != k, against ``att(M)``."""
    from ..attention import JointAttention

    def att(K, a_c, tau, seed):
        return _seeded_module(lambda: JointAttention(K, a_c, tau, "sum", "shared"), seed)

    cases = [
        Case((att(5, 3, 1.0, 20), _randn(2, 5, 3, 6, seed=21, scale=0.3)),
             "K = 5 joints, a_c = 3, T + 1 = 6 columns, tau = 1"),
        Case((att(5, 3, 0.5, 20), _randn(2, 5, 3, 6, seed=21, scale=0.3)),
             "the same with tau = 0.5"),
        Case((att(17, 4, 1.0, 22), _randn(1, 17, 3, 51, seed=23, scale=0.2)),
             "K = 17, a_c = 4, T + 1 = 51, tau = 1"),
    ]  # fmt: skip
    mask_first = "set beta_kk = -inf before the softmax (Tensor.masked_fill)"
    mistakes = [
        (f"a joint does not attend to itself (Eq. 14 runs over l != k): {mask_first}",
         lambda a, M: _joint_weights(a, M, mask="none")),
        (f"zeroing alpha_kk after the softmax leaves rows that sum to less than 1: {mask_first}",
         lambda a, M: _joint_weights(a, M, mask="after")),
        ("U_cb acts on the query joint k (the row), U_cm and b_c on the key joint l (the column)",
         lambda a, M: _joint_weights(a, M, swap=True)),
        ("Eq. 13 sums the T+1 columns (M_k 1, with 1 all ones); it does not average them",
         lambda a, M: _joint_weights(a, M, mean=True)),
        ("softmax(beta, tau) divides the scores by tau before the softmax (att.tau)",
         lambda a, M: _joint_weights(a, M, tau=1.0)),
        ("softmax(beta, tau) divides the scores by tau: beta / att.tau, not beta * att.tau "
         "(a small tau sharpens the weights)",
         lambda a, M: _joint_weights(a, M, tau=1.0 / a.tau)),
        ("the softmax runs over the key joints l, the last axis of beta [B, K, K]",
         lambda a, M: _joint_weights(a, M, dim=-2)),
        ("that is alpha transposed, alpha_lk: row k holds the query joint k's weights over "
         "the keys l, so return the softmax as it is, without .transpose or .T",
         lambda a, M: _joint_weights(a, M).transpose(-1, -2)),
    ]  # fmt: skip
    square = ("U_cb and U_cm [a_c, 3] map the sums M_k 1 [B, K, 3] as M1 @ U.T; with a_c = 3 "
              "they are square, so M1 @ U runs without a shape error but is U^T")  # fmt: skip
    mistakes += [(square, lambda a, M, u=u: _joint_weights(a, M, untransposed=u))
                 for u in (("query", "key"), ("query",), ("key",))]  # fmt: skip
    return _with_shape_hint("joint_attention", cases, lambda: run_check(
        "joint_attention", fn, cases, lambda a, M: a(M),
        properties=[zero_diagonal, rows_sum_to_one], mistakes=mistakes, rtol=1e-9, atol=1e-12,
    ))  # fmt: skip


def _softmax_off_diagonal(beta: torch.Tensor) -> torch.Tensor:
    eye = torch.eye(beta.shape[-1], dtype=torch.bool)
    return torch.softmax(beta.masked_fill(eye, float("-inf")), dim=-1)


def _co_context(alpha_e, alpha_kl, M, *, divisor=None, skeleton=True, transpose=False,
                last="none"):  # fmt: skip
    """Eq. 15-16 written out, with the switches that make the usual mistakes. ``last``
    puts alpha^e on the last column too: "shifted" (the T weights on columns 2..T+1),
    "repeat" (alpha^e_T once more), "mean" (1/T)."""
    G = M.clone()
    if skeleton and last == "shifted":
        G[..., 1:] = alpha_e[:, None, None, :] * M[..., 1:]
    elif skeleton:
        G[..., :-1] = alpha_e[:, None, None, :] * M[..., :-1]
        if last == "repeat":
            G[..., -1] = alpha_e[:, None, None, -1] * M[..., -1]
        elif last == "mean":
            G[..., -1] = M[..., -1] / alpha_e.shape[-1]
    a = alpha_kl.transpose(1, 2) if transpose else alpha_kl
    O = torch.einsum("bkl,blcj->bkcj", a, G)
    return O / (M.shape[1] - 1 if divisor is None else divisor)


def check_co_attention_context(fn: Callable) -> CheckResult:
    """Exercise (02): ``fn(alpha_e, alpha_kl, M)`` -> ``O`` [B, K, 3, T+1], Eq. 15-16, for
    skeleton weights ``alpha_e`` [B, T], joint weights ``alpha_kl`` [B, K, K] (zero
    diagonal) and joint maps ``M`` [B, K, 3, T+1], against
    :func:`scrnn_lite.attention.co_attention`. The inputs are given as copies: an answer
    that changes one in place fails, whatever it returns."""
    from ..attention import co_attention

    def inputs(B, K, T, seed):
        alpha_e = torch.softmax(_randn(B, T, seed=seed), -1)
        alpha_kl = _softmax_off_diagonal(_randn(B, K, K, seed=seed + 1))
        return alpha_e, alpha_kl, _randn(B, K, 3, T + 1, seed=seed + 2)

    cases = [
        Case(inputs(2, 4, 5, 30), "B = 2, K = 4 joints, T = 5 observed frames"),
        Case(inputs(1, 17, 50, 33), "B = 1, K = 17, T = 50"),
    ]
    mistakes = [
        ("Eq. 16 averages over the K - 1 other joints: divide the sum by K - 1",
         lambda e, a, M: _co_context(e, a, M, divisor=1)),
        ("the mean runs over the K - 1 joints l != k, not over all K",
         lambda e, a, M: _co_context(e, a, M, divisor=M.shape[1])),
        ("row k of alpha_kl weighs the joints l for the query joint k: "
         "O_k = sum_l alpha_kl G_l (alpha_kl[:, k, l]), not alpha_lk",
         lambda e, a, M: _co_context(e, a, M, transpose=True)),
        ("the observed columns come from F_a: multiply column j of M_l by alpha^e_j "
         "(the last column, the current pose, by alpha_kl only)",
         lambda e, a, M: _co_context(e, a, M, skeleton=False)),
    ]  # fmt: skip
    last_column = (
        "alpha^e weighs the T observed columns 1..T only; the last column T+1, the current "
        "pose p_n, is no observed frame and gets alpha_kl alone (Eq. 15)"
    )
    mistakes += [(last_column, lambda e, a, M, how=how: _co_context(e, a, M, last=how))
                 for how in ("shifted", "repeat", "mean")]  # fmt: skip
    changed = _changed_input_report("co_attention_context", fn, cases,
                                   ("alpha_e", "alpha_kl", "M"), _IN_PLACE_HINT)  # fmt: skip
    if changed is not None:
        return changed
    return run_check("co_attention_context", fn, cases, co_attention, mistakes=mistakes,
                     rtol=1e-9, atol=1e-12)  # fmt: skip


_IN_PLACE_HINT = (
    "weigh a copy and leave M as it was: G = M.clone(), then G[..., :-1] = alpha_e[:, None, "
    "None, :] * M[..., :-1] (G = M alone is the same tensor under a second name, and "
    "M[..., :-1] *= ... changes the caller's joint maps, which the rest of the step still reads)"
)


def _changed_input_report(
    exercise: str, fn: Callable, cases: Sequence[Case], names: Sequence[str], hint: str
) -> CheckResult | None:
    """The report of ``fn`` changing one of its tensor inputs (given as copies, compared
    with the originals after the call), whatever it returns; None when it changes none
    (or fails: the general check reports that)."""
    for case in cases:
        given = tuple(a.clone() if isinstance(a, torch.Tensor) else a for a in case.args)
        _, failure = _call(fn, Case(given, case.label, case.kwargs))
        if failure is not None:
            return None
        for name, g, a in zip(names, given, case.args):
            if isinstance(a, torch.Tensor) and not torch.equal(g, a):
                text = (f"changed its input {name} in place ({case.label}); the check compares "
                        "with the inputs as they were given")  # fmt: skip
                return _report(exercise, False, f"{text}. Hint: {hint}")
    return None
