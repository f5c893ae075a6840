"""What every self-check shares: its result, and the comparison of an answer with the
library's.

The ``check_*`` of each notebook (``lessonNN_*``) run a student's function on seeded inputs,
compare it with the library (:func:`run_check`, :func:`run_numpy_check`) and print one
line: what is right, or the first thing that is wrong, in words (a shape, a dtype, a row
that does not sum to 1, the first entry that differs and by how much). A function that
still raises ``NotImplementedError`` (the stub of a student copy) is reported as "not
written yet"; nothing is raised, so the rest of the notebook runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

PASS_MARK = "\u2713"  # check mark
FAIL_MARK = "\u2717"  # ballot x


# --- check results ---------------------------------------------------------------------


@dataclass(frozen=True)
class CheckResult:
    """The verdict of a self-check: ``ok`` and the line that was printed.

    True in a boolean context when the function is right. In a notebook it shows
    nothing itself (the check has printed its line already).
    """

    exercise: str
    ok: bool
    message: str

    def __bool__(self) -> bool:
        return self.ok

    def __str__(self) -> str:
        return self.message

    def _ipython_display_(self) -> None:
        """Displays nothing: the line is printed once, by the check."""


def _report(exercise: str, ok: bool, text: str) -> CheckResult:
    mark = PASS_MARK if ok else FAIL_MARK
    result = CheckResult(exercise, ok, f"{mark} {exercise}: {text}")
    print(result.message)
    return result


def yours_or_library(yours: Callable, library: Callable, result: CheckResult) -> Callable:
    """``yours`` when its check passed, else ``library``; prints which one is used.

    The cells after an exercise go on with the library's function until the student's
    is right, so a stub never breaks the rest of a notebook.
    """
    name = getattr(yours, "__name__", "your function")
    lib = f"{library.__module__}.{library.__qualname__}"
    if result.ok:
        print(f"using your {name}")
        return yours
    print(f"using {lib} (your {name} is not right yet)")
    return library


# --- comparing answers -----------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One seeded input of a check: positional arguments and a description for messages."""

    args: tuple
    label: str
    kwargs: dict = field(default_factory=dict)
    nan_hint: str | None = None  # added when the answer has a NaN or an infinity


# A property takes the student's tensor and returns a problem in words, or None.
Property = Callable[[torch.Tensor], str | None]
# A known mistake: (hint, function computing the mistaken answer from the same args).
Mistake = tuple[str, Callable[..., Any]]


def _unravel(flat: int, shape: tuple[int, ...]) -> list[int]:
    return [int(i) for i in np.unravel_index(flat, shape)]


def _index(flat: int, shape: tuple[int, ...]) -> str:
    return str(_unravel(flat, shape)) if shape else "[]"


def _num(value: float) -> str:
    """Six significant digits; rounding noise below 1e-12 shows as 0."""
    return "0" if abs(value) < 1e-12 else f"{value:.6g}"


def _form_problem(got: Any, expected: torch.Tensor) -> str | None:
    """A tensor at all, of the right shape and dtype?"""
    if not isinstance(got, torch.Tensor):
        kind = type(got).__name__
        return f"returned a {kind}, expected a torch.Tensor of shape {tuple(expected.shape)}"
    if got.shape != expected.shape:
        return f"returned shape {tuple(got.shape)}, expected {tuple(expected.shape)}"
    if got.dtype != expected.dtype:
        return (
            f"returned dtype {got.dtype}, expected {expected.dtype} "
            "(keep the dtype of the input, or give dtype= when you create a tensor)"
        )
    return None


def _finite_problem(got: torch.Tensor) -> str | None:
    bad = ~torch.isfinite(got)
    if bad.any():
        flat = int(bad.flatten().nonzero()[0])
        return f"entry {_index(flat, tuple(got.shape))} is {got.flatten()[flat].item()}"
    return None


def _value_problem(got: torch.Tensor, expected: torch.Tensor, rtol: float, atol: float):
    off = ~torch.isclose(got, expected, rtol=rtol, atol=atol)
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        g, e = got.flatten()[flat].item(), expected.flatten()[flat].item()
        n, total = int(off.sum()), off.numel()
        return (
            f"entry {_index(flat, tuple(got.shape))} is {_num(g)}, expected {_num(e)} "
            f"(off by {_num(g - e)}); {n} of {total} entries differ"
        )
    return None


def tensor_problem(
    got: Any,
    expected: torch.Tensor,
    *,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    properties: Sequence[Property] = (),
) -> str | None:
    """What is wrong with ``got`` against ``expected``, in words, or None when they agree.

    Checked in this order: a tensor at all, the shape, the dtype, entries that are not
    finite, each of ``properties`` (they name the idea that is missing, e.g. "row 3 sums
    to 0.97, not 1"), then the first entry (row-major) that differs beyond
    ``atol + rtol * |expected|`` and how many differ.
    """
    problem = _form_problem(got, expected)
    if problem is None:
        got = got.detach()
        problem = _finite_problem(got)
    if problem is None:
        problem = next((p for p in (check(got) for check in properties) if p), None)
    if problem is None:
        problem = _value_problem(got, expected, rtol, atol)
    return problem


def sequence_problem(got: Any, expected: Sequence, item: str = "item") -> str | None:
    """What is wrong with a list ``got`` against ``expected``, or None when equal."""
    if isinstance(got, str | bytes) or not hasattr(got, "__len__"):
        return f"returned a {type(got).__name__}, expected a list of {len(expected)} {item}s"
    got = [_plain(v) for v in got]
    for k, (g, e) in enumerate(zip(got, expected)):
        if g != e:
            return f"{item} {k} is {g}, expected {e}"
    if len(got) != len(expected):
        return f"returned {len(got)} {item}s, expected {len(expected)}: {list(expected)}"
    return None


def _plain(value: Any) -> Any:
    """numpy ints and lists as plain ints and tuples, so that answers compare by value."""
    if isinstance(value, list | tuple | np.ndarray):
        return tuple(_plain(v) for v in value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def rows_sum_to_one(got: torch.Tensor, tol: float = 1e-6) -> str | None:
    """Property: every row (the last dim) sums to 1, as weights of a softmax do."""
    sums = got.sum(-1)
    off = (sums - 1).abs() > tol
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        row = _index(flat, tuple(sums.shape))
        return f"row {row} sums to {_num(sums.flatten()[flat].item())}, not 1"
    return None


def symmetric(got: torch.Tensor, tol: float = 1e-9) -> str | None:
    """Property: every matrix (the last two dims) equals its transpose."""
    off = (got - got.transpose(-1, -2)).abs() > tol
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        idx = tuple(_unravel(flat, tuple(got.shape)))
        swapped = (*idx[:-2], idx[-1], idx[-2])
        return (
            f"is not symmetric: entry {list(idx)} is {_num(got[idx].item())} but entry "
            f"{list(swapped)} is {_num(got[swapped].item())}"
        )
    return None


def _diagonal_is(got: torch.Tensor, value: float, tol: float) -> str | None:
    """The first diagonal entry (of the last two dims) that is not ``value``, in words."""
    diag = got.diagonal(dim1=-2, dim2=-1)
    off = (diag - value).abs() > tol
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        idx = _unravel(flat, tuple(diag.shape))
        where = [*idx[:-1], idx[-1], idx[-1]]
        return f"diagonal entry {where} is {_num(diag.flatten()[flat].item())}, not {value:g}"
    return None


def unit_diagonal(got: torch.Tensor, tol: float = 1e-9) -> str | None:
    """Property: every diagonal entry (of the last two dims) is 1."""
    return _diagonal_is(got, 1.0, tol)


def zero_diagonal(got: torch.Tensor, tol: float = 1e-12) -> str | None:
    """Property: every diagonal entry (of the last two dims) is 0, as the joint attention's
    ``alpha_kk`` are (a joint does not attend to itself)."""
    return _diagonal_is(got, 0.0, tol)


def orthogonal(got: torch.Tensor, tol: float = 1e-9) -> str | None:
    """Property: ``Q Q^T = I`` for every matrix Q (the last two dims): orthonormal rows."""
    eye = torch.eye(got.shape[-1], dtype=got.dtype)
    gram = got @ got.transpose(-1, -2)
    off = (gram - eye).abs() > tol
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        idx = _unravel(flat, tuple(gram.shape))
        value = gram.flatten()[flat].item()
        want = 1.0 if idx[-1] == idx[-2] else 0.0
        return (
            f"is not orthogonal: entry {idx} of Q Q^T is {_num(value)}, not {want:g} "
            "(the rows of a rotation have length 1 and are perpendicular)"
        )
    return None


def proper_rotation(got: torch.Tensor, tol: float = 1e-9) -> str | None:
    """Property: determinant +1 (a rotation, not a reflection)."""
    det = torch.linalg.det(got)
    off = (det - 1).abs() > tol
    if off.any():
        flat = int(off.flatten().nonzero()[0])
        return f"has determinant {_num(det.flatten()[flat].item())}, not 1"
    return None


def _not_written(fn: Callable) -> str:
    name = getattr(fn, "__name__", "your function")
    return (
        f"not written yet: {name} still raises NotImplementedError; "
        "replace that line with your code"
    )


def _call(fn: Callable, case: Case) -> tuple[Any, str | None]:
    """``fn(*case.args)`` and None, or None and the failure in words."""
    name = getattr(fn, "__name__", "your function")
    try:
        return fn(*case.args, **case.kwargs), None
    except NotImplementedError:
        return None, _not_written(fn)
    except Exception as e:  # a student's bug of any kind is reported, never raised
        return None, f"{name} raised {type(e).__name__}: {e} ({case.label})"


def run_check(
    exercise: str,
    fn: Callable,
    cases: Sequence[Case],
    reference: Callable,
    *,
    properties: Sequence[Property] = (),
    mistakes: Sequence[Mistake] = (),
    rtol: float = 1e-7,
    atol: float = 1e-9,
    item: str | None = None,
    parts: Sequence[str] | None = None,
) -> CheckResult:
    """Run ``fn`` on every case, compare with ``reference``, print one line.

    Tensor answers are compared with :func:`tensor_problem` (with ``properties``); with
    ``item`` set, answers are sequences compared with :func:`sequence_problem`; with
    ``parts`` set, answers are tuples of tensors, one per named part (e.g. ``("alpha_e",
    "h_a")``), each compared as a tensor and named in the message (``properties`` then
    concern the first part). When an answer is
    wrong and equals one of the ``mistakes`` (or is not finite where the case has a
    ``nan_hint``), the hint is added. The first case that fails is reported; when none
    does, the line says so.
    """
    compare = _Comparison(rtol, atol, tuple(properties), item, parts)
    for case in cases:
        got, failure = _call(fn, case)
        if failure is not None:
            return _report(exercise, False, failure)
        problem = compare.problem(got, reference(*case.args, **case.kwargs))
        if problem is not None:
            hint = _hint(got, case, mistakes, compare)
            text = f"{problem} ({case.label})" + (f". Hint: {hint}" if hint else "")
            return _report(exercise, False, text)
    return _report(exercise, True, f"right on all {len(cases)} seeded inputs")


@dataclass(frozen=True)
class _Comparison:
    """How a check compares an answer with the expected one (see :func:`run_check`)."""

    rtol: float
    atol: float
    properties: tuple[Property, ...] = ()
    item: str | None = None
    parts: Sequence[str] | None = None

    def problem(self, got: Any, expected: Any, *, with_properties: bool = True) -> str | None:
        props = self.properties if with_properties else ()
        if self.item is not None:
            return sequence_problem(got, expected, self.item)
        if self.parts is None:
            return tensor_problem(got, expected, rtol=self.rtol, atol=self.atol, properties=props)
        return self._parts_problem(got, expected, props)

    def _parts_problem(self, got: Any, expected: tuple, props) -> str | None:
        names = ", ".join(self.parts)
        if not isinstance(got, tuple | list):
            return f"returned a {type(got).__name__}, expected a tuple ({names})"
        if len(got) != len(self.parts):
            return f"returned {len(got)} values, expected a tuple ({names})"
        for name, g, e in zip(self.parts, got, expected):
            problem = tensor_problem(g, e, rtol=self.rtol, atol=self.atol, properties=props)
            if problem is not None:
                return f"{name}: {problem}"
            props = ()  # only the first part has properties
        return None


def _hint(got: Any, case: Case, mistakes: Sequence[Mistake], compare: _Comparison) -> str | None:
    """The hint of the known mistake that ``got`` equals, if any."""
    if case.nan_hint and _not_finite(got):
        return case.nan_hint
    for hint, wrong in mistakes:
        expected = wrong(*case.args, **case.kwargs)
        if compare.problem(got, expected, with_properties=False) is None:
            return hint
    return None


def _not_finite(got: Any) -> bool:
    values = got if isinstance(got, tuple | list) else (got,)
    return any(isinstance(v, torch.Tensor) and not torch.isfinite(v).all() for v in values)


def _seeded(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _seeded_module(build: Callable[[], torch.nn.Module], seed: int) -> torch.nn.Module:
    """``build()`` with its parameters drawn from ``seed`` (float64), leaving the global
    generator as it was."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        module = build().double()
    return module.requires_grad_(False)


def _randn(*shape: int, seed: int, scale: float = 1.0) -> torch.Tensor:
    return scale * torch.randn(*shape, generator=_seeded(seed), dtype=torch.float64)


# --- numpy answers --------------------------------------------------------------------


def numpy_problem(got: Any, expected: np.ndarray) -> str | None:
    """What is wrong with ``got`` as a numpy answer of ``expected``'s shape, float64, or
    None. A list of numbers counts as an array; a torch tensor does not."""
    shape = tuple(expected.shape)
    if isinstance(got, torch.Tensor):
        return (f"returned a torch.Tensor, expected a numpy array of shape {shape} "
                "(the protocol works in numpy)")  # fmt: skip
    if not isinstance(got, np.ndarray | list | tuple):
        return f"returned a {type(got).__name__}, expected a numpy array of shape {shape}"
    try:
        arr = np.asarray(got)
    except ValueError:
        return f"returned a {type(got).__name__} that is not a rectangular array of numbers"
    if arr.dtype.kind not in "fiu":
        return f"returned an array of {arr.dtype}, expected numbers of shape {shape}"
    if arr.shape != shape:
        return f"returned shape {arr.shape}, expected {shape}"
    if arr.dtype != np.float64:
        return f"returned dtype {arr.dtype}, expected float64 (compute in float64)"
    return None


def _tensor_valued(fn: Callable) -> Callable:
    """``fn`` with its result as a torch tensor (numpy arrays and lists of numbers)."""

    def as_tensor(*args, **kwargs):
        out = fn(*args, **kwargs)
        return out if isinstance(out, torch.Tensor) else torch.from_numpy(np.asarray(out))

    as_tensor.__name__ = getattr(fn, "__name__", "your function")  # for the messages
    return as_tensor


def run_numpy_check(
    exercise: str,
    fn: Callable,
    cases: Sequence[Case],
    reference: Callable,
    *,
    mistakes: Sequence[Mistake] = (),
    rtol: float = 1e-7,
    atol: float = 1e-9,
) -> CheckResult:
    """:func:`run_check` for answers that are numpy arrays (float64), as the protocol's.

    First every case's answer is checked as an array (:func:`numpy_problem`, so that a
    message speaks numpy); then the values, the reference's and the mistakes' results
    as tensors, through :func:`run_check`.
    """
    for case in cases:
        got, failure = _call(fn, case)
        if failure is None:
            failure = numpy_problem(got, np.asarray(reference(*case.args, **case.kwargs)))
            failure = failure and f"{failure} ({case.label})"
        if failure is not None:
            return _report(exercise, False, failure)
    mistakes = [(hint, _tensor_valued(wrong)) for hint, wrong in mistakes]
    return run_check(exercise, _tensor_valued(fn), cases, _tensor_valued(reference),
                     mistakes=mistakes, rtol=rtol, atol=atol)  # fmt: skip
