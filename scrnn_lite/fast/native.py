"""The spatial GRU's walk in C, for predicting on the CPU (and the build that
:mod:`.native_train` also uses, for training).

Predicting one sequence 1 s ahead takes 25 walks of 33 steps: 825 dependent steps whose
matrices are small ([3(T+1)] x [3(T+1), 6(T+1)]). In eager PyTorch each step costs
half a dozen operator calls, and the calls, not the arithmetic, are most of the time.
``csrc/walk.c`` runs a whole walk in one call: the same Eq. 17-20 as
:func:`scrnn_lite.fast.walk.flat_walk` (the tests hold the two to 1e-12 in float64), for
the "flatten" walk and for the last column of a column-wise reading.

It is built on first use with the system's C compiler (``$CC``, else ``cc``) into the
user's cache folder (``$SCRNN_CACHE/native``, see :func:`data_tools.cache.cache_dir`; a
temporary folder of the user's when the cache is off or cannot be written) and reused
after that; building takes well under a second. Without a compiler, or with
``SCRNN_NATIVE=off``, everything runs in PyTorch and only training and prediction are
slower: :func:`status` says which, and ``scrnn bench`` prints it.

Used only where it is the faster path: no autograd, CPU tensors of float32 or float64,
and batches small enough that ``B n^2 <= MAX_WORK`` (n = the walk's state size; beyond
that PyTorch's batched matmuls win). Training goes through :mod:`.native_train`, whose
products run on PyTorch's BLAS instead.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shlex
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

import torch

from data_tools.cache import cache_dir

SOURCE_DIR = Path(__file__).with_name("csrc")
SOURCES = ("walk.c", "walk_impl.h", "train_impl.h", "encoder_impl.h")
# tuned for this CPU, else portable (a compiler without -march=native)
FLAG_SETS = (("-O3", "-march=native", "-shared", "-fPIC"), ("-O3", "-shared", "-fPIC"))
# The C walk runs one sequence at a time on one thread, its time about B n^2; PyTorch's
# loop costs a fixed overhead per step plus batched matmuls. Measured crossover on 2 cores:
# B n^2 between 5e4 and 9e4 (n = 153: 2-3 sequences; n = 27: 32-64; n = 3: thousands).
MAX_WORK = 50_000
_FUNCTIONS = {torch.float32: "scrnn_walk_f32", torch.float64: "scrnn_walk_f64"}


def enabled() -> bool:
    """False when ``SCRNN_NATIVE`` is ``off`` (or ``0``, ``false``, ``no``)."""
    return os.environ.get("SCRNN_NATIVE", "on").strip().lower() not in ("off", "0", "false", "no")


def _cpu_signature() -> str:
    """What a ``-march=native`` build depends on: the machine and its CPU flags."""
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                flags = line
                break
    except OSError:
        pass
    return f"{platform.machine()}|{platform.processor()}|{flags}"


def _build(compiler: list[str], flags: tuple[str, ...], folder: Path) -> Path:
    """Compile ``csrc/walk.c`` into ``folder`` (atomically: concurrent processes may race)."""
    text = b"".join((SOURCE_DIR / name).read_bytes() for name in SOURCES)
    key = hashlib.sha256(
        text + "|".join((*compiler, *flags, _cpu_signature())).encode()
    ).hexdigest()[:16]
    target = folder / f"walk-{key}.so"
    if target.exists():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
    os.close(fd)
    cmd = [*compiler, *flags, "-o", tmp, str(SOURCE_DIR / "walk.c"), "-lm"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise OSError(f"`{' '.join(cmd)}` failed: {done.stderr.strip()[:500]}")
        os.chmod(tmp, 0o755)  # mkstemp's file is the owner's only; a shared cache is not
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _private_temp_folder() -> Path:
    """A temporary folder of this user's, reused by later processes: loading a library
    from a folder that others can write would run their code, so a folder that is not
    ours alone is never used (a fresh one is made instead)."""
    if not hasattr(os, "getuid"):
        return Path(tempfile.mkdtemp(prefix="scrnn-native-"))
    uid = os.getuid()
    path = Path(tempfile.gettempdir()) / f"scrnn-native-{uid}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
        if stat.S_ISDIR(st.st_mode) and st.st_uid == uid and not st.st_mode & 0o022:
            return path
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="scrnn-native-"))


def _folders() -> list[Path]:
    """Where to build, in turn: the cache folder (unless the cache is off), then a
    temporary folder of the user's."""
    folder = cache_dir()
    return ([folder / "native"] if folder is not None else []) + [_private_temp_folder()]


def _load_somewhere(compiler: list[str]) -> ctypes.CDLL:
    """The library built and loaded from the first folder where that works; with the
    portable flags when the tuned ones fail."""
    first_error: Exception | None = None
    for folder in _folders():
        for flags in FLAG_SETS:
            try:
                return ctypes.CDLL(str(_build(compiler, flags, folder)))
            except (OSError, subprocess.SubprocessError) as err:  # read-only, not a folder...
                first_error = first_error or err
    raise OSError(str(first_error))


@functools.cache
def _load(compiler: str, *settings: str | None) -> tuple[ctypes.CDLL | None, str]:
    """The loaded library and a one-line status; built once per process and ``settings``
    (the environment that decides the cache folder)."""
    command = shlex.split(compiler)  # CC may carry arguments ("ccache gcc")
    found = shutil.which(command[0]) if command else None
    if found is None:
        return None, f"off: no C compiler `{compiler}` (set CC to use another)"
    try:
        lib = _load_somewhere([found, *command[1:]])
    except OSError as err:
        return None, f"off: {err}"
    p, i64 = ctypes.c_void_p, ctypes.c_int64
    for name in _FUNCTIONS.values():
        getattr(lib, name).argtypes = [i64, i64, i64, i64, p, p, p, p, p, p, p, p]
        getattr(lib, name).restype = ctypes.c_int
    return lib, f"on: C walk built by `{compiler}`"


def pointer(t: torch.Tensor) -> ctypes.c_void_p:
    """The address of ``t``'s data, as the C functions take it."""
    return ctypes.c_void_p(t.data_ptr())


def library() -> ctypes.CDLL | None:
    """The compiled walk, or None where it is disabled or cannot be built."""
    return _library_and_status()[0]


def status() -> str:
    """``"on: ..."`` or ``"off: <why>"``, for the user and for ``scrnn bench``."""
    return _library_and_status()[1]


def _library_and_status() -> tuple[ctypes.CDLL | None, str]:
    if not enabled():
        return None, "off: SCRNN_NATIVE=off"
    # keyed on the raw settings: this runs once per walk, and resolving paths costs more
    env = os.environ.get
    return _load(env("CC", "cc"), env("SCRNN_CACHE"), env("XDG_CACHE_HOME"), env("HOME"))


def usable(*tensors: torch.Tensor) -> bool:
    """True when :func:`walk` applies to these inputs (see the module docstring)."""
    first = tensors[0]
    return (
        not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))
        and first.dim() == 3
        and first.shape[0] * (first.shape[2] // 2) ** 2 <= MAX_WORK  # B n^2, pre_zr [B, K, 2n]
        and all(t.device.type == "cpu" and t.dtype == first.dtype for t in tensors)
        and first.dtype in _FUNCTIONS
        and library() is not None
    )


def walk(pre_zr, pre_c, Q0, W_q, W_c, order: torch.Tensor) -> torch.Tensor:
    """The walk of :func:`~scrnn_lite.fast.walk.flat_walk` in C: every state [S, B, n].

    Call only where :func:`usable` holds. ``pre_zr`` [B, K, 2n], ``pre_c`` [B, K, n],
    ``Q0`` [B, n], ``W_q`` [n, 2n], ``W_c`` [n, n], ``order`` [S] (joint indices).
    """
    # C reads raw memory: shapes, dtypes and devices must be exactly what it assumes
    if pre_zr.dim() != 3 or pre_zr.shape[2] % 2:
        raise ValueError(f"pre_zr has shape {tuple(pre_zr.shape)}, expected [B, K, 2n]")
    B, K, n2 = pre_zr.shape
    n = n2 // 2
    expected = {"pre_c": (B, K, n), "Q0": (B, n), "W_q": (n, 2 * n), "W_c": (n, n)}
    for name, t in zip(expected, (pre_c, Q0, W_q, W_c)):
        if tuple(t.shape) != expected[name]:
            raise ValueError(f"{name} has shape {tuple(t.shape)}, expected {expected[name]}")
    named = {"pre_zr": pre_zr, **dict(zip(expected, (pre_c, Q0, W_q, W_c)))}
    for name, t in named.items():
        if t.device.type != "cpu" or t.dtype != pre_zr.dtype or t.dtype not in _FUNCTIONS:
            raise ValueError(
                f"{name} is {t.dtype} on {t.device}; the C walk takes CPU tensors of one "
                "dtype, float32 or float64"
            )
    if order.dim() != 1 or order.dtype.is_floating_point or order.dtype == torch.bool:
        raise ValueError(f"order must be a 1-D tensor of joint indices, got {order.dtype} "
                         f"of shape {tuple(order.shape)}")  # fmt: skip
    S = order.shape[0]
    args = [t.contiguous() for t in (pre_zr, pre_c, Q0, W_q, W_c)]
    steps = order.to(torch.int64).contiguous()
    work = Q0.new_empty(3 * n)
    states = Q0.new_empty(S, B, n)
    fn = getattr(library(), _FUNCTIONS[Q0.dtype])
    if fn(B, K, n, S, *map(pointer, (steps, *args, work, states))) != 0:
        raise IndexError(f"joint order visits joints outside 0..{K - 1}")
    return states
