"""The self-checks of notebooks 01-03 name every usual slip: each wrong answer below is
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
