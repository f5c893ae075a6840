"""SC-RNN's encoder in C: the tied SA-GRU with its skeleton attention (Eq. 5-11) over the
observed frames, one call for the forward pass of all steps and one for the sequential
part of the backward pass (``csrc/encoder_impl.h``).

In PyTorch each of the 49 encoder steps of the workshop size costs about 39 operator
calls forward and more backward; Res-GRU's encoder is one ``nn.GRU`` call. Here the
products go to PyTorch's own BLAS, as in :mod:`.native_train` (whose checks decide when
it is used), the rest are loops; the weight gradients are one PyTorch product each over
all steps. The same function as :meth:`scrnn_lite.fast.model.FastSCRNN._encode` (the
tests hold the two to 1e-12 in float64, outputs and gradients).
"""

from __future__ import annotations

import ctypes
import functools

import torch

from . import native, native_train

_NAMES = {
    torch.float32: ("scrnn_encoder_forward_f32", "scrnn_encoder_backward_f32"),
    torch.float64: ("scrnn_encoder_forward_f64", "scrnn_encoder_backward_f64"),
}


@functools.cache
def _functions(lib: ctypes.CDLL) -> dict:
    p, i64, f64 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    out = {}
    for dtype, (fwd_name, bwd_name) in _NAMES.items():
        real = ctypes.c_float if dtype == torch.float32 else f64
        fwd, bwd = getattr(lib, fwd_name), getattr(lib, bwd_name)
        fwd.argtypes = [i64] * 7 + [real, real, i64] + [p] * 17
        fwd.restype = None
        bwd.argtypes = [i64] * 7 + [real, real] + [p] * 25
        bwd.restype = None
        out[dtype] = (fwd, bwd)
    return out


def usable(*tensors: torch.Tensor) -> bool:
    """True when :class:`Encoder` runs in C for these tensors (the walk's conditions)."""
    return native_train.usable(*tensors)


class Encoder(torch.autograd.Function):
    """``h_S = Encoder.apply(gx, keys2, F, W_state, W_a, W_ch, w_e2, inv_tau, scale)``.

    gx [B, S, 3H] the frames' input terms (bias and label included); keys2 [B, T, A]
    ``2 (U_ef F + b_e)``; F [B, T, d]; W_state [2H + A, H] ``[W_zh; W_rh; 2 U_eh]``;
    W_a [G, d] (G = 2H, or 3H with the context in the candidate); W_ch [H, H]; w_e2 [A]
    ``2 w_e``; ``inv_tau`` 1 / tau_skel; ``scale`` 1/T under "mean_T", else 1.
    """

    @staticmethod
    def forward(ctx, gx, keys2, F, W_state, W_a, W_ch, w_e2, inv_tau: float, scale: float):
        B, S, H3 = gx.shape
        H, T, A, d, G = H3 // 3, F.shape[1], keys2.shape[2], F.shape[2], W_a.shape[0]
        gx, keys2, F, W_state, W_a, W_ch, w_e2 = (
            t.contiguous() for t in (gx, keys2, F, W_state, W_a, W_ch, w_e2)
        )
        keep_all = any(ctx.needs_input_grad)  # else one step's sigmoids at a time
        new = gx.new_empty
        hs, Sg = new(S + 1, B, H), new(S if keep_all else 1, B, T, A)
        alpha, h_a, ZR = new(S, B, T), new(S, B, d), new(S, B, 2 * H)
        Cc, RH, gq, ga = new(S, B, H), new(S, B, H), new(B, 2 * H + A), new(B, G)
        fwd, _ = _functions(native.library())[gx.dtype]
        gemm, ptr = native_train.gemm(gx.dtype), native.pointer
        tensors = (gx, keys2, F, W_state, W_a, W_ch, w_e2)
        fwd(B, S, T, H, A, d, G, inv_tau, scale, int(keep_all), *map(ptr, tensors), gemm,
            *map(ptr, (gq, ga, hs, Sg, alpha, h_a, ZR, Cc, RH)))  # fmt: skip
        ctx.save_for_backward(keys2, F, W_state, W_a, W_ch, w_e2, hs, Sg, alpha, h_a, ZR,
                              Cc, RH)  # fmt: skip
        ctx.dims = (B, S, T, H, A, d, G, inv_tau, scale)
        return hs[-1].clone()

    @staticmethod
    def backward(ctx, g_h):
        keys2, F, W_state, W_a, W_ch, w_e2, hs, Sg, alpha, h_a, ZR, Cc, RH = ctx.saved_tensors
        B, S, T, H, A, d, G, inv_tau, scale = ctx.dims
        new = hs.new_empty
        g, g_next, drh, dha, dal = new(B, H), new(B, H), new(B, H), new(B, d), new(T)
        d_gx, d_keys2, d_F, d_w_e2 = new(B, S, 3 * H), new(B, T, A), new(B, T, d), new(A)
        D_gq, D_ga, D_c = new(S, B, 2 * H + A), new(S, B, G), new(S, B, H)
        _, bwd = _functions(native.library())[hs.dtype]
        gemm, ptr = native_train.gemm(hs.dtype), native.pointer
        tensors = (keys2, F, W_state, W_a, W_ch, w_e2, hs, Sg, alpha, ZR, Cc, g_h.contiguous())
        bwd(B, S, T, H, A, d, G, inv_tau, scale, *map(ptr, tensors), gemm,
            *map(ptr, (g, g_next, drh, dha, dal, d_gx, d_keys2, d_F, d_w_e2, D_gq, D_ga,
                        D_c)))  # fmt: skip
        # the weight gradients: one product over all steps each
        d_W_state = D_gq.reshape(S * B, -1).T @ hs[:-1].reshape(S * B, H)
        d_W_a = D_ga.reshape(S * B, G).T @ h_a.reshape(S * B, d)
        d_W_ch = D_c.reshape(S * B, H).T @ RH.reshape(S * B, H)
        return d_gx, d_keys2, d_F, d_W_state, d_W_a, d_W_ch, d_w_e2, None, None
