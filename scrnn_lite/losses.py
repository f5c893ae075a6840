"""Training losses: MSE, the weighted gram-matrix loss of SC-RNN (Eq. 23-26), MHU's
consecutive-pair gram loss, and the objectives that combine them (reading notes, item 10).

All functions are batch-first torch: ``pred`` (x~) and ``target`` (x^) are future frames
``[B, T', D]`` in the space the loss works in (``loss_space``: normalised by default), with
the constant dims already removed by the caller, so ``D`` is whatever is passed. Frames
are row vectors: ``frames[b, t'-1]`` is x_{t'} of sequence b (the paper counts from 1).

The weighted gram loss (Eq. 23-25) compares, for every t' = 1..T', the t' x t' matrix of
inner products of the first t' frames, each frame weighted by its RBF similarity (Eq. 26,
in the ground truth by default) to frame t':

    G(x_{t'})_{ij} = I_{i,t'} I_{j,t'} <x_i, x_j>,   i, j <= t'.

**The blind spot.** For any orthogonal Q, ``G(X Q) = D X Q Q^T X^T D = G(X)``: a shared
rotation or reflection of all predicted frames (``-x^`` for instance) has zero gram loss,
and the RBF weights do not help because they only scale rows. Indeed the loss is zero iff
``X~ X~^T = X^ X^T``, iff ``X~ = X^ Q`` for an orthogonal Q, an orbit of dimension 455
(T' = 10) or 950 (T' = 25) for d = 51. A pure gram loss cannot be the whole objective, so
the default objective "mse+wgram" adds the MSE, which pins the frames themselves; the
gram term then only shapes the motion's temporal structure. MHU's pair loss has the same
blind spot.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

OBJECTIVES = ("mse+wgram", "wgram", "mse", "mse+gram_pair", "norm", "norm+wgram")
GRAM_NORMS = ("T_obs", "T_future", "none")
GRAM_WEIGHTS_FROM = ("ground_truth", "prediction")


def _check_choice(option: str, value, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{option} = {value!r}: expected one of {', '.join(allowed)}")


def _check_frames(pred: Tensor, target: Tensor) -> None:
    if pred.dim() != 3 or pred.shape != target.shape:
        raise ValueError(
            f"pred and target must both be [B, T', D]; got {tuple(pred.shape)} "
            f"and {tuple(target.shape)}"
        )


def mse(pred: Tensor, target: Tensor) -> Tensor:
    """Mean squared error over batch, frames and dims (Martinez et al.'s reduction).

    pred, target: [B, T', D] -> scalar.
    """
    _check_frames(pred, target)
    return ((pred - target) ** 2).mean()


def rbf_weights(frames: Tensor, tau: float) -> Tensor:
    """RBF coefficients of Eq. 26: ``I_ij = exp(-||x_i - x_j||^2 / tau^2)``, i, j = 1..T'.

    frames: [B, T', D] -> I: [B, T', T'], symmetric with unit diagonal. ``tau = math.inf``
    gives all ones (the unweighted gram loss). Gradients flow through ``frames``; the
    caller detaches where I must be a constant (weights from the ground truth).
    """
    if not tau > 0:  # also rejects nan
        raise ValueError(f"gram_rbf_tau = {tau!r}: expected a float > 0 (inf = unweighted)")
    batch, horizon = frames.shape[0], frames.shape[1]
    if math.isinf(tau):
        return frames.new_ones(batch, horizon, horizon)
    # Explicit differences, not |a|^2 + |b|^2 - 2<a,b>: exact zeros on the diagonal and no
    # negative squared distances from cancellation.
    diff = frames[:, :, None, :] - frames[:, None, :, :]  # [B, T', T', D]
    sq_dist = (diff**2).sum(-1)  # [B, T', T']
    return torch.exp(-sq_dist / tau**2)


def weighted_gram_matrices(frames: Tensor, I: Tensor) -> Tensor:
    """The weighted gram matrices G(x_{t'}) of Eq. 24 for t' = 1..T', stacked and padded.

    ``G(x_{t'}) = A A^T`` with ``A = [I_{1,t'} x_1; ...; I_{t',t'} x_{t'}]`` (t' x D; the
    paper writes the last row as x_{t'}, equal since I_{t',t'} = 1), i.e.
    ``G(x_{t'})_{ij} = I_{i,t'} I_{j,t'} <x_i, x_j>`` for i, j <= t'.

    frames: [B, T', D]; I: [B, T', T'] (column t' weights the rows of A for step t').
    Returns G: [B, T', T', T'] with ``G[:, t'-1, :t', :t']`` = G(x_{t'}) and zeros
    elsewhere (rows and columns of frames after t').
    """
    horizon = frames.shape[1]
    inner = frames @ frames.transpose(1, 2)  # [B, T', T'], <x_i, x_j>
    # w[b, t, i] = I_{i,t} for i <= t, else 0: the diagonal of D_{t'} for each step t'.
    upto_t = torch.ones(horizon, horizon, dtype=torch.bool, device=frames.device).tril()
    w = I.transpose(1, 2) * upto_t  # [B, T', T'] (step t', frame i)
    return w[:, :, :, None] * w[:, :, None, :] * inner[:, None, :, :]  # [B, T', T', T']


def weighted_gram_loss(
    pred: Tensor,
    target: Tensor,
    *,
    tau: float = 2.0,
    norm: str = "T_obs",
    n_observed: int = 50,
    weights_from: str = "ground_truth",
) -> Tensor:
    """Weighted gram-matrix loss, Eq. 23.

    ``L = (1/T) sum_{t'=1..T'} ||G(x~_{t'}) - G(x^_{t'})||_F^2``

    pred (x~), target (x^): [B, T', D] -> scalar, the mean over the batch of the
    per-sequence loss. Both gram matrices (Eq. 24, 25) use the same coefficients I
    (Eq. 26, bandwidth ``tau``), computed from

    - ``weights_from="ground_truth"`` (the paper, default): I is a constant, detached, so
      no gradient flows through it, neither into ``pred`` nor into ``target``;
    - ``weights_from="prediction"``: I is a function of ``pred`` and is differentiated.

    ``norm``: "T_obs" divides by ``n_observed`` (the literal 1/T, T = 50 observed frames),
    "T_future" by T', "none" by 1; a constant factor either way.

    Blind spot: ``pred = target @ Q`` for any orthogonal Q gives zero loss (module
    docstring), which is why the default objective adds the MSE.
    """
    _check_frames(pred, target)
    _check_choice("gram_norm", norm, GRAM_NORMS)
    _check_choice("gram_weights_from", weights_from, GRAM_WEIGHTS_FROM)
    if weights_from == "ground_truth":
        I = rbf_weights(target.detach(), tau)  # [B, T', T']
    else:
        I = rbf_weights(pred, tau)  # [B, T', T']
    G_pred = weighted_gram_matrices(pred, I)  # [B, T', T', T']
    G_true = weighted_gram_matrices(target, I)  # [B, T', T', T']
    per_sequence = ((G_pred - G_true) ** 2).sum(dim=(1, 2, 3))  # [B], sum over t' of ||.||_F^2
    return per_sequence.mean() / _gram_divisor(norm, n_observed, pred.shape[1])


def _gram_divisor(norm: str, n_observed: int, horizon: int) -> float:
    if norm == "T_obs":
        if not n_observed > 0:
            raise ValueError(f"n_observed = {n_observed!r}: expected an int > 0")
        return float(n_observed)
    if norm == "T_future":
        return float(horizon)
    return 1.0


def gram_pair_loss(pred: Tensor, target: Tensor) -> Tensor:
    """MHU-style gram loss over consecutive frame pairs (reading notes, item 10; assumed form).

    ``L_pair = sum_{t'=2..T'} ||P~_{t'} P~_{t'}^T - P^_{t'} P^_{t'}^T||_F^2`` with
    ``P_{t'} = [x_{t'-1}; x_{t'}]`` (2 x D): the unweighted gram restricted to consecutive
    pairs, not normalised. pred, target: [B, T', D] -> scalar, the mean over the batch.
    Same blind spot as the weighted gram loss: ``pred = target @ Q`` gives zero.
    """
    _check_frames(pred, target)

    def pair_grams(frames: Tensor) -> Tensor:
        P = torch.stack([frames[:, :-1], frames[:, 1:]], dim=2)  # [B, T'-1, 2, D]
        return P @ P.transpose(2, 3)  # [B, T'-1, 2, 2]

    per_sequence = ((pair_grams(pred) - pair_grams(target)) ** 2).sum(dim=(1, 2, 3))  # [B]
    return per_sequence.mean()


def training_loss(
    pred: Tensor,
    target: Tensor,
    *,
    objective: str = "mse+wgram",
    gram_weight: float = 0.01,
    gram_rbf_tau: float = 2.0,
    gram_norm: str = "T_obs",
    n_observed: int = 50,
    gram_weights_from: str = "ground_truth",
) -> tuple[Tensor, dict[str, float]]:
    """The training objective (reading notes, item 10, config key ``objective``).

    - "mse+wgram" (default): ``MSE + gram_weight * L_wgram``. The MSE is needed because
      the gram term alone is blind to any orthogonal transform of the frames.
    - "wgram": ``L_wgram`` alone, the paper taken literally. Degenerate: every
      ``target @ Q`` (Q orthogonal, e.g. ``-target``) is a global minimum, an orbit of
      dimension 455 (T' = 10) or 950 (T' = 25) for d = 51.
    - "mse": the MSE alone (as Res-GRU).
    - "mse+gram_pair": ``MSE + gram_weight * L_pair`` (MHU; the caller passes
      ``mhu_gram_weight`` as ``gram_weight``).
    - "norm": the mean un-squared per-frame norm (:func:`frame_norm`), the metric's own
      reduction; "norm+wgram": that plus ``gram_weight * L_wgram``.

    ``gram_weight`` is ignored by "wgram" and "mse". The ``gram_*`` options and
    ``n_observed`` are those of ``weighted_gram_loss``. pred, target: [B, T', D].
    Returns the total (a scalar tensor to back-propagate) and the terms as floats for
    logging: "mse", "wgram" or "gram_pair" where computed, and "total".
    """
    _check_choice("objective", objective, OBJECTIVES)
    terms: dict[str, Tensor] = {}
    if objective in ("mse+wgram", "mse", "mse+gram_pair"):
        terms["mse"] = mse(pred, target)
    if objective in ("norm", "norm+wgram"):
        terms["norm"] = frame_norm(pred, target)
    if objective in ("mse+wgram", "wgram", "norm+wgram"):
        terms["wgram"] = weighted_gram_loss(
            pred,
            target,
            tau=gram_rbf_tau,
            norm=gram_norm,
            n_observed=n_observed,
            weights_from=gram_weights_from,
        )
    if objective == "mse+gram_pair":
        terms["gram_pair"] = gram_pair_loss(pred, target)

    if objective == "mse+wgram":
        total = terms["mse"] + gram_weight * terms["wgram"]
    elif objective == "wgram":
        total = terms["wgram"]
    elif objective == "mse":
        total = terms["mse"]
    elif objective == "norm":
        total = terms["norm"]
    elif objective == "norm+wgram":
        total = terms["norm"] + gram_weight * terms["wgram"]
    else:  # "mse+gram_pair"
        total = terms["mse"] + gram_weight * terms["gram_pair"]
    log = {name: float(value.detach()) for name, value in terms.items()}
    log["total"] = float(total.detach())
    return total, log


def frame_norm(pred: Tensor, target: Tensor) -> Tensor:
    """Mean over batch and frames of the un-squared Euclidean norm of each frame's error.

    pred, target: [B, T', D] -> scalar. The protocol scores the same reduction of Euler
    angles (the norm per frame, then the mean); in raw radians over the scored dims this
    is the closest smooth objective to the metric. Unlike the MSE, a frame's pull does not
    grow with its error, so a few near-static windows are not traded for large ones.
    """
    _check_frames(pred, target)
    # sqrt'(0) is infinite: a tiny floor keeps an exact prediction's gradient finite
    return ((pred - target).square().sum(-1) + 1e-12).sqrt().mean()


def geodesic_loss(pred_rot: Tensor, target_rot: Tensor) -> Tensor:
    """Mean geodesic angle between predicted and true joint rotations (radians).

    pred_rot, target_rot: exponential maps [B, T', J, 3] -> scalar, the mean over batch,
    frames and joints of ``angle(R~^T R^)``, computed as ``atan2(|sin|, cos)`` from the
    relative rotation's skew part and trace (smooth where ``acos`` is not: near 0 and pi).
    A rotation-aware objective: equal angles cost equally whatever the exponential map's
    coordinates (which stretch near a 2-pi turn, where Euler angles also jump).
    """
    if pred_rot.shape != target_rot.shape or pred_rot.shape[-1] != 3:
        raise ValueError(
            f"pred_rot and target_rot must both be [..., 3]; got {tuple(pred_rot.shape)} "
            f"and {tuple(target_rot.shape)}"
        )
    from data_tools.rotations import expmap_to_rotmat

    R = expmap_to_rotmat(pred_rot).transpose(-1, -2) @ expmap_to_rotmat(target_rot)
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2  # [B, T', J]
    skew = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                        R[..., 1, 0] - R[..., 0, 1]], -1) / 2  # fmt: skip
    sin = (skew.square().sum(-1) + 1e-12).sqrt()
    return torch.atan2(sin, cos).mean()
