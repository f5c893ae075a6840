"""The spatial GRU's walk for training, in C: :class:`~scrnn_lite.fast.walk.FlatWalk`'s
forward pass and the state chain of its backward pass, one call each per walk.

At the workshop size a training step runs 330 walk steps forward and 330 back; in
PyTorch each costs six and eight operator calls around its two matmuls. ``csrc/
train_impl.h`` runs the same formulas with the calls fused into loops, and the matmuls
go to the BLAS that PyTorch itself uses: the Fortran ``sgemm_`` and ``dgemm_`` that its
CPU library exports (MKL in the x86 wheels). The weight gradients, one large product over
all steps, stay in PyTorch. The tests hold it to the PyTorch walk at 1e-12 in float64.

Used for CPU tensors of float32 or float64 when the C walk is built (:mod:`.native`) and
PyTorch's library exports that ``?gemm_``; a product of known matrices is checked through
it once per process before it is trusted. Otherwise :class:`FlatWalk` runs in PyTorch, as
with ``SCRNN_NATIVE=off``: :func:`status` says which.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import torch

from . import native

# per dtype: the C forward and backward, and the BLAS routine they call
_ROUTINES = {
    torch.float32: ("scrnn_train_forward_f32", "scrnn_train_backward_f32", "sgemm_"),
    torch.float64: ("scrnn_train_forward_f64", "scrnn_train_backward_f64", "dgemm_"),
}
_TORCH_LIBRARIES = ("libtorch_cpu.so", "libtorch_cpu.dylib")


@functools.cache
def _gemm_pointers() -> tuple[dict, str]:
    """The addresses of PyTorch's own ``sgemm_``/``dgemm_`` by dtype, and where they were
    found (or why not)."""
    folder = Path(torch.__file__).parent / "lib"
    for name in _TORCH_LIBRARIES:
        if not (folder / name).exists():
            continue
        try:
            handle = ctypes.CDLL(str(folder / name))  # already loaded: the same copy
        except OSError as err:
            return {}, f"off: {err}"
        found = {}
        for dtype, (_, _, symbol) in _ROUTINES.items():
            if hasattr(handle, symbol):
                found[dtype] = ctypes.cast(getattr(handle, symbol), ctypes.c_void_p).value
        if found:
            return found, name
        return {}, f"off: {name} exports no sgemm_ or dgemm_"
    return {}, "off: PyTorch's CPU library was not found"


@functools.cache
def _functions(lib: ctypes.CDLL) -> dict:
    """This library's forward and backward by dtype, with their argument types."""
    p, i64 = ctypes.c_void_p, ctypes.c_int64
    out = {}
    for dtype, (forward_name, backward_name, _) in _ROUTINES.items():
        fwd, bwd = getattr(lib, forward_name), getattr(lib, backward_name)
        fwd.argtypes, fwd.restype = [i64, i64, i64, i64] + [p] * 11, ctypes.c_int
        bwd.argtypes, bwd.restype = [i64, i64, i64] + [p] * 14, None
        out[dtype] = (fwd, bwd)
    return out


def gemm(dtype: torch.dtype) -> ctypes.c_void_p:
    """PyTorch's ``?gemm_`` for ``dtype``, as the C functions take it; only where
    :func:`usable`."""
    return ctypes.c_void_p(_gemm_pointers()[0][dtype])


def _routines(dtype: torch.dtype):
    """(forward, backward, gemm address) for ``dtype``; call only where :func:`usable`."""
    fwd, bwd = _functions(native.library())[dtype]
    return fwd, bwd, gemm(dtype)


@functools.cache
def _checked(lib: ctypes.CDLL, dtype: torch.dtype) -> bool:
    """True when the C walk, through this dtype's ``?gemm_``, computes one small walk as
    PyTorch does: a BLAS with another calling convention fails here, not in training."""
    g = torch.Generator().manual_seed(0)
    B, K, n = 3, 2, 4
    pre_zr, pre_c = torch.randn(B, K, 2 * n, generator=g), torch.randn(B, K, n, generator=g)
    Q0, W_q = torch.randn(B, n, generator=g), torch.randn(n, 2 * n, generator=g) * 0.5
    W_c, order = torch.randn(n, n, generator=g) * 0.5, torch.tensor([1, 0, 1])
    args = [t.to(dtype) for t in (pre_zr, pre_c, Q0, W_q, W_c)]
    states = forward(*args, order)[0]
    expected, Q = [], args[2]
    for k in order.tolist():
        zr = torch.sigmoid(args[0][:, k] + Q @ args[3])
        Q = torch.lerp(Q, torch.tanh(args[1][:, k] + (zr[:, n:] * Q) @ args[4]), zr[:, :n])
        expected.append(Q)
    return torch.allclose(states, torch.stack(expected), rtol=1e-4, atol=1e-5)


def _trusted(lib: ctypes.CDLL | None) -> list[torch.dtype]:
    pointers = _gemm_pointers()[0]
    return [d for d in _ROUTINES if lib is not None and d in pointers and _checked(lib, d)]


def status() -> str:
    """``"on: ..."`` or ``"off: <why>"``, for the user and for ``scrnn bench``."""
    lib = native.library()
    if lib is None:
        return f"off: no C walk ({native.status()})"
    pointers, where = _gemm_pointers()
    if not pointers:
        return where
    trusted = [str(d).removeprefix("torch.") for d in _trusted(lib)]
    if not trusted:
        return f"off: PyTorch's ?gemm_ in {where} did not compute a product correctly"
    return f"on: {', '.join(trusted)}, through PyTorch's ?gemm_ in {where}"


def usable(*tensors: torch.Tensor) -> bool:
    """True when :func:`forward` and :func:`backward` apply to these tensors."""
    first = tensors[0]
    if any(t.device.type != "cpu" or t.dtype != first.dtype for t in tensors):
        return False
    return first.dtype in _trusted(native.library())


def forward(pre_zr, pre_c, Q0, W_q, W_c, order: torch.Tensor):
    """The walk's forward pass: ``states`` [S, B, n], and ``ZR`` [S, B, 2n] and ``C``
    [S, B, n] for :func:`backward`. Shapes as in :class:`~scrnn_lite.fast.walk.FlatWalk`."""
    B, K, n2 = pre_zr.shape
    n, S = n2 // 2, order.shape[0]
    pre_zr, pre_c, Q0, W_q, W_c = (t.contiguous() for t in (pre_zr, pre_c, Q0, W_q, W_c))
    steps = order.to(device="cpu", dtype=torch.int64).contiguous()
    states, ZR, C = Q0.new_empty(S, B, n), Q0.new_empty(S, B, n2), Q0.new_empty(S, B, n)
    rq = Q0.new_empty(B, n)
    fn, _, blas = _routines(Q0.dtype)
    tensors = (steps, pre_zr, pre_c, Q0, W_q, W_c)
    ptr = native.pointer
    if fn(B, K, n, S, *map(ptr, tensors), blas, *map(ptr, (rq, states, ZR, C))) != 0:
        raise IndexError(f"joint order visits joints outside 0..{K - 1}")
    return states, ZR, C


def backward(Q0, W_q, W_c, states, ZR, C, g_states):
    """The state chain of the backward pass: ``d_a`` [S, B, 2n] and ``d_c`` [S, B, n] (the
    gradients of every step's gate pre-activations) and ``g_Q0`` [B, n]."""
    S, B, n = states.shape
    W_q, W_c, g_states = W_q.contiguous(), W_c.contiguous(), g_states.contiguous()
    d_a, d_c = ZR.new_empty(S, B, 2 * n), C.new_empty(S, B, n)
    g, g_next, drq, g_Q0 = (Q0.new_empty(B, n) for _ in range(4))
    _, fn, blas = _routines(Q0.dtype)
    tensors = (Q0.contiguous(), W_q, W_c, states, ZR, C, g_states)
    ptr = native.pointer
    fn(B, n, S, *map(ptr, tensors), blas, *map(ptr, (g, g_next, drq, d_a, d_c, g_Q0)))
    return d_a, d_c, g_Q0
