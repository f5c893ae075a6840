"""The self-checks of notebooks 01-04 name every usual slip: each wrong answer below is
written the way a student writes it, fed to its check, and the check must fail it with
the hint that names the slip (never a bare "entry [0, 0] is x, expected y")."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scrnn_lite import attention, cells, teaching


def hint_of(result) -> str:
    assert not result, result.message
    assert ". Hint: " in result.message, result.message
    return result.message.split(". Hint: ", 1)[1]


# --- notebook 01: the windows --------------------------------------------------------------


def window_starts_with_bound(high):
    def window_starts(lengths, n_windows=8):
        rng = np.random.RandomState(1234567890)
        return [(k % 2 + 1, int(rng.randint(16, lengths[k % 2] - high))) for k in range(n_windows)]

    return window_starts


def test_an_upper_bound_off_by_one_fails_with_its_hint(capsys):
    assert teaching.check_window_starts(window_starts_with_bound(150))
    late = teaching.check_window_starts(window_starts_with_bound(149))
    assert "(lengths (230, 230), 8 windows)" in late.message
    assert "randint(16, T - 150) exactly" in hint_of(late) and "T - 149" in hint_of(late)
    early = teaching.check_window_starts(window_starts_with_bound(151))
    assert "T - 151" in hint_of(early)


# --- notebook 02: joint attention and co-attention ---------------------------------------


def joint_attention_transposed(att, M):
    M1 = M.sum(-1)
    beta = torch.tanh((M1 @ att.U_cb.T)[:, :, None] + (M1 @ att.U_cm.T + att.b_c)[:, None])
    beta = (beta @ att.w_c).masked_fill(torch.eye(M.shape[1], dtype=torch.bool), -torch.inf)
    return torch.softmax(beta / att.tau, -1).transpose(1, 2)


def test_a_transposed_joint_attention_gets_more_than_a_row_sum(capsys):
    result = teaching.check_joint_attention(joint_attention_transposed)
    assert "sums to" in result.message  # the property still says what it sees
    assert "alpha transposed, alpha_lk" in hint_of(result)


def _co_attention(alpha_e, alpha_kl, M, weigh):
    G = weigh(alpha_e, M.clone())
    return torch.einsum("bkl,blcj->bkcj", alpha_kl, G) / (M.shape[1] - 1)


def shifted(alpha_e, G):  # the T weights on columns 2 .. T+1
    G[..., 1:] = alpha_e[:, None, None, :] * G[..., 1:]
    return G


def last_weight_again(alpha_e, G):  # alpha^e padded with its last weight
    padded = torch.cat([alpha_e, alpha_e[:, -1:]], -1)
    return padded[:, None, None, :] * G


@pytest.mark.parametrize("weigh", [shifted, last_weight_again], ids=["shifted", "padded"])
def test_alpha_e_on_the_last_column_is_named(capsys, weigh):
    result = teaching.check_co_attention_context(lambda e, a, M: _co_attention(e, a, M, weigh))
    assert "the current pose p_n, is no observed frame" in hint_of(result)


# --- notebook 03: the SA-GRU ----------------------------------------------------------------


def sa_gru(cell, x, h, h_a, *, swap=False, square=lambda W: W.T, a_in_candidate=None):
    z = torch.sigmoid(x @ cell.W_zx.T + h @ square(cell.W_zh) + h_a @ cell.W_za.T + cell.b_z)
    r = torch.sigmoid(x @ cell.W_rx.T + h @ square(cell.W_rh) + h_a @ cell.W_ra.T + cell.b_r)
    if swap:
        z, r = r, z
    c_in = x @ cell.W_cx.T + (r * h) @ square(cell.W_ch) + cell.b_c
    if a_in_candidate is not None:
        c_in = c_in + h_a @ getattr(cell, a_in_candidate).T
    return (1 - z) * h + z * torch.tanh(c_in)


def test_sa_gru_slips_are_named(capsys):
    assert teaching.check_sa_gru_step(sa_gru)
    swapped = teaching.check_sa_gru_step(lambda *a: sa_gru(*a, swap=True))
    assert "yours has the two swapped" in hint_of(swapped)
    untransposed = teaching.check_sa_gru_step(lambda *a: sa_gru(*a, square=lambda W: W))
    assert "h @ W runs without a shape error" in hint_of(untransposed)
    for weight in ("W_za", "W_ra"):
        candidate = teaching.check_sa_gru_step(lambda *a, w=weight: sa_gru(*a, a_in_candidate=w))
        assert "not the candidate c (Eq. 10)" in hint_of(candidate)


# --- notebook 03: the spatial GRU step --------------------------------------------------


def spatial_step(cell, M, O, Q, *, swap=False, transposed=True, o_in_candidate=None):
    def P(W, X):
        return (X.flatten(1) @ (W.T if transposed else W)).view_as(X)

    Z = torch.sigmoid(P(cell.W_zm, M) + P(cell.W_zq, Q) + P(cell.W_zo, O) + cell.B_z)
    R = torch.sigmoid(P(cell.W_rm, M) + P(cell.W_rq, Q) + P(cell.W_ro, O) + cell.B_r)
    if swap:
        Z, R = R, Z
    C_in = P(cell.W_cm, M) + P(cell.W_cq, R * Q) + cell.B_c
    if o_in_candidate == "O":
        C_in = C_in + O
    elif o_in_candidate is not None:
        C_in = C_in + P(getattr(cell, o_in_candidate), O)
    return (1 - Z) * Q + Z * torch.tanh(C_in)


def test_spatial_gru_slips_are_named(capsys):
    assert teaching.check_spatial_gru_step(spatial_step)
    assert teaching.check_spatial_gru_step(cells.SpatialGRUCell.forward)
    swapped = teaching.check_spatial_gru_step(lambda *a: spatial_step(*a, swap=True))
    assert "yours has the two swapped" in hint_of(swapped)
    untransposed = teaching.check_spatial_gru_step(lambda *a: spatial_step(*a, transposed=False))
    assert "square [3(T+1), 3(T+1)]" in hint_of(untransposed)
    for how in ("W_zo", "W_ro", "O"):
        candidate = teaching.check_spatial_gru_step(
            lambda *a, how=how: spatial_step(*a, o_in_candidate=how)
        )
        assert "O_k enters the gates only, not the candidate C" in hint_of(candidate)


# --- notebook 03: h_joint from the walk ---------------------------------------------------


def h_joint(states, order, K, *, column=-1, offset=0, stack="joints"):
    last_visit = {}
    for s, k in enumerate(order):
        last_visit[k] = s
    if stack == "joints":
        steps = [last_visit[k] for k in range(K)]
    elif stack == "walk":  # the dict's order: the order of first visits
        steps = list(last_visit.values())
    else:  # by the step of the last visit
        steps = sorted(last_visit.values())
    return torch.cat([states[s + offset][:, :, column] for s in steps], dim=-1)


def test_h_joint_slips_are_named(capsys):
    assert teaching.check_h_joint_of_walk(h_joint)
    first = teaching.check_h_joint_of_walk(lambda *a: h_joint(*a, column=0))
    assert "Q[:, :, 0] is the first" in hint_of(first)
    before = teaching.check_h_joint_of_walk(lambda *a: h_joint(*a, offset=-1))
    assert "from before the visit" in hint_of(before)
    for stack in ("walk", "last visit"):
        walk = teaching.check_h_joint_of_walk(lambda *a, stack=stack: h_joint(*a, stack=stack))
        assert "(the traveling order" in walk.message
        assert "in joint order, k = 0, 1, ..., K-1" in hint_of(walk)


def test_the_right_answers_still_pass(capsys):
    assert teaching.check_joint_attention(attention.JointAttention.forward)
    assert teaching.check_co_attention_context(attention.co_attention)
    assert teaching.check_sa_gru_step(cells.SAGRUCell.forward)
    assert teaching.check_h_joint_of_walk(teaching.h_joint_from_walk)


# --- notebook 01: Rodrigues and the windows' generator --------------------------------------


def rodrigues(r, *, swap=False):
    theta = torch.linalg.norm(r, dim=-1, keepdim=True)
    u = r / torch.where(theta > 0, theta, torch.ones_like(theta))
    zero = torch.zeros_like(u[..., 0])
    rows = [[zero, -u[..., 2], u[..., 1]], [u[..., 2], zero, -u[..., 0]],
            [-u[..., 1], u[..., 0], zero]]  # fmt: skip
    K = torch.stack([torch.stack(row, -1) for row in rows], -2)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    if swap:
        s, c = c, s
    return torch.eye(3, dtype=r.dtype) + s * K + (1 - c) * K @ K


def test_rodrigues_with_sin_and_cos_swapped_is_named(capsys):
    assert teaching.check_rodrigues(rodrigues)
    swapped = teaching.check_rodrigues(lambda r: rodrigues(r, swap=True))
    assert "(r = (0, 0, pi/2))" in swapped.message
    assert "sin and cos are swapped" in hint_of(swapped)


@pytest.mark.parametrize("make", [np.random.default_rng,
                                  lambda seed: np.random.Generator(np.random.MT19937(seed))],
                         ids=["default_rng", "Generator(MT19937)"])  # fmt: skip
def test_window_starts_with_the_generator_api_is_named(capsys, make):
    def window_starts(lengths, n_windows=8):
        rng = make(1234567890)
        return [(k % 2 + 1, int(rng.integers(16, lengths[k % 2] - 150))) for k in range(n_windows)]

    result = teaching.check_window_starts(window_starts)
    assert "legacy numpy.random.RandomState(1234567890)" in hint_of(result)


# --- notebook 02: the temperature, weights not transposed, M changed in place ----------------


def skeleton_attention(att, h_prev, F, *, scale_by_tau=False, transpose_U_eh=True):
    U_eh = att.U_eh.T if transpose_U_eh else att.U_eh
    e = torch.tanh((h_prev @ U_eh)[:, None] + F @ att.U_ef.T + att.b_e)
    beta = e @ att.w_e
    alpha = torch.softmax(beta * att.tau if scale_by_tau else beta / att.tau, -1)
    return alpha, (alpha[:, :, None] * F).sum(1) / F.shape[1]


def test_skeleton_attention_slips_are_named(capsys):
    assert teaching.check_skeleton_attention(skeleton_attention)
    times = teaching.check_skeleton_attention(lambda *a: skeleton_attention(*a, scale_by_tau=True))
    assert "(the same with tau = 0.5)" in times.message
    assert "beta / att.tau, not beta * att.tau" in hint_of(times)
    raw = teaching.check_skeleton_attention(lambda *a: skeleton_attention(*a, transpose_U_eh=False))
    assert "raised RuntimeError" in raw.message
    assert hint_of(raw).startswith("U_eh ([4, 5]) maps a batch of row vectors x [..., 5]")


def joint_attention(att, M, *, scale_by_tau=False, transpose=True):
    M1 = M.sum(-1)
    U_cb, U_cm = (att.U_cb.T, att.U_cm.T) if transpose else (att.U_cb, att.U_cm)
    beta = torch.tanh((M1 @ U_cb)[:, :, None] + (M1 @ U_cm + att.b_c)[:, None]) @ att.w_c
    beta = beta.masked_fill(torch.eye(M.shape[1], dtype=torch.bool), -torch.inf)
    return torch.softmax(beta * att.tau if scale_by_tau else beta / att.tau, -1)


def test_joint_attention_slips_are_named(capsys):
    assert teaching.check_joint_attention(joint_attention)
    times = teaching.check_joint_attention(lambda *a: joint_attention(*a, scale_by_tau=True))
    assert "beta / att.tau, not beta * att.tau" in hint_of(times)
    square = teaching.check_joint_attention(lambda *a: joint_attention(*a, transpose=False))
    assert "M1 @ U runs without a shape error" in hint_of(square)


def co_attention_in_place(alpha_e, alpha_kl, M):
    G = M  # the same tensor: the next line changes the caller's M
    G[..., :-1] *= alpha_e[:, None, None, :]
    return torch.einsum("bkl,blcj->bkcj", alpha_kl, G) / (M.shape[1] - 1)


def test_a_co_attention_that_changes_M_in_place_is_told_so(capsys):
    result = teaching.check_co_attention_context(co_attention_in_place)
    assert result.message.startswith(f"{teaching.FAIL_MARK} co_attention_context: changed its "
                                     "input M in place (B = 2, K = 4 joints")  # fmt: skip
    assert "M.clone()" in hint_of(result)
    assert teaching.check_co_attention_context(attention.co_attention)  # the inputs are intact


def test_an_sa_gru_with_a_rectangular_weight_not_transposed_names_it(capsys):
    def untransposed(cell, x, h, h_a):
        return sa_gru(cell, x @ cell.W_zx, h, h_a)

    result = teaching.check_sa_gru_step(untransposed)
    assert "raised RuntimeError" in result.message
    assert "W_zx, W_rx, W_cx, W_za, W_ra ([5, 6])" in hint_of(result)


# --- notebook 04: the weights and the weighted gram matrix ---------------------------------


def rbf_weights(frames, tau, *, reduce="sum"):
    sq = getattr((frames[:, :, None] - frames[:, None]) ** 2, reduce)(-1)
    return torch.exp(-sq / tau**2)


def test_rbf_weights_with_a_mean_over_the_values_is_named(capsys):
    assert teaching.check_rbf_weights(rbf_weights)
    result = teaching.check_rbf_weights(lambda x, tau: rbf_weights(x, tau, reduce="mean"))
    assert ".mean(-1) divides it by D" in hint_of(result)


def weighted_gram(frames, I, t, *, column=lambda t: t - 1, power=1):
    A = I[:, :t, column(t), None] ** power * frames[:, :t]
    return A @ A.transpose(1, 2)


def test_weighted_gram_slips_are_named(capsys):
    assert teaching.check_weighted_gram(weighted_gram)
    late = teaching.check_weighted_gram(lambda x, I, t: weighted_gram(x, I, t, column=lambda t: t))
    assert "(the worked example, tau = 1, t' = 2)" in late.message
    assert "I[:, :t, t] is the next frame's column" in hint_of(late)

    def squared(x, I, t):
        return I[:, :t, t - 1, None] ** 2 * (x[:, :t] @ x[:, :t].transpose(1, 2))

    assert "I[i, t']^2 on row i" in hint_of(teaching.check_weighted_gram(squared))
