"""What the notebooks need besides the library itself: one setup call, the data switch, and
the exercises' self-checks.

- :func:`setup` goes at the top of every notebook: seeds, one torch thread, print
  precision and matplotlib defaults, so that a fresh run prints what the stored notebook
  shows.
- :func:`lesson_data` is the data switch: tiny synthetic motion by default; with the
  environment variable ``SCRNN_DATA=/path/to/h3.6m/dataset`` the same notebook runs on
  Human3.6M at larger settings.
- ``check_*`` run a student's function on seeded inputs, compare it with the library and
  print one line: what is right, or the first thing that is wrong, in words (a shape, a
  dtype, a row that does not sum to 1, the first entry that differs and by how much).
  A function that still raises ``NotImplementedError`` (the stub of a student copy) is
  reported as "not written yet"; nothing is raised, so the rest of the notebook runs.

Exercises by notebook: 01 :func:`check_rodrigues`, :func:`check_non_bone_steps`,
:func:`check_window_starts`; 02 :func:`check_skeleton_attention`,
:func:`check_joint_attention`, :func:`check_co_attention_context`; 03 :func:`check_sa_gru_step`,
:func:`check_spatial_gru_step`, :func:`check_h_joint_of_walk`; 04 :func:`check_rbf_weights`,
:func:`check_weighted_gram`, :func:`check_plane_rotation`; 05 :func:`check_clip_grad_norm`,
:func:`check_update`, :func:`check_step_decay`; 06 :func:`check_euler_error`,
:func:`check_mpjpe_error`, :func:`check_horizon_scores`.
"""

from __future__ import annotations

import math
import os
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from data_tools.dataset import synthetic_dataset
from data_tools.errors import DataError
from data_tools.h36m import H36MDataset, RecordingSet

from .. import threads

DATA_ENV = "SCRNN_DATA"
PASS_MARK = "\u2713"  # check mark
FAIL_MARK = "\u2717"  # ballot x

# --- setup -----------------------------------------------------------------------------


def _kernel_shell():
    """The IPython shell when running inside a notebook kernel, else None."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with jupyterlab
        return None
    shell = get_ipython()
    return shell if getattr(shell, "kernel", None) is not None else None


def _matplotlib_defaults() -> None:
    """Small, fixed-size figures; inline pictures in a kernel whatever MPLBACKEND says.

    CI exports MPLBACKEND=Agg, which a kernel inherits: without the inline backend
    ``plt.show()`` would show nothing there and the stored pictures would not match.
    Outside a kernel (scripts, tests) the backend is left alone.
    """
    import matplotlib

    shell = _kernel_shell()
    if shell is not None:
        shell.run_line_magic("matplotlib", "inline")
    matplotlib.rcParams.update(
        {"figure.dpi": 90, "savefig.dpi": 90, "font.size": 9, "figure.max_open_warning": 0}
    )


def setup(seed: int = 0, *, precision: int = 4) -> None:
    """Seeds, threads, print precision and figure defaults: the first call of a notebook.

    Seeds Python's, numpy's global and torch's random generators with ``seed``, runs
    torch on one thread (the same sums in the same order on every run), prints tensors
    and arrays with ``precision`` decimals (no scientific notation), and sets matplotlib
    to small inline figures. Prints one line saying so and which data the notebook uses.
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    # one thread: the same sums in the same order on every run, and no spinning against
    # a second kernel or a training beside the notebook
    threads.install(threads.ThreadPolicy(1, "the notebooks' setup()"))
    torch.set_printoptions(precision=precision, sci_mode=False)
    np.set_printoptions(precision=precision, suppress=True, linewidth=100)
    _matplotlib_defaults()
    print(f"setup: seed {seed}, 1 torch thread, {precision} decimals; data: {_data_line()}")


# --- the data switch -------------------------------------------------------------------


@dataclass(frozen=True)
class LessonData:
    """The dataset of a lesson and the sizes that go with it.

    ``real`` is False for the synthetic motion of :mod:`data_tools.synthetic`. The
    protocol's test subject is 5 as in the paper; a Human3.6M folder without S5 (the
    release's test subject is often withheld) uses the validation subject 11 instead.
    ``clip_frames`` is how many 25 Hz frames a lesson plays or draws at most.
    """

    dataset: RecordingSet
    real: bool
    train_subjects: tuple[int, ...]
    test_subject: int
    windows: str
    clip_frames: int

    def __str__(self) -> str:
        kind = f"Human3.6M at {self.dataset.root}" if self.real else "synthetic motion"
        return (
            f"{kind}: subjects {self.dataset.subjects}, actions {self.dataset.actions()}; "
            f"training subjects {list(self.train_subjects)}, test subject {self.test_subject}"
        )


def _data_source() -> str | None:
    """The folder named by SCRNN_DATA, or None for the synthetic motion."""
    value = os.environ.get(DATA_ENV, "").strip()
    return None if value in ("", "synthetic") else value


def _data_line() -> str:
    source = _data_source()
    if source is None:
        return f"synthetic motion (set {DATA_ENV}=/path/to/h3.6m/dataset for Human3.6M)"
    return f"Human3.6M from {DATA_ENV}={source}"


def lesson_data(seed: int = 0) -> LessonData:
    """The lesson's dataset: synthetic motion (``seed``), or Human3.6M from SCRNN_DATA.

    The synthetic set is small and fast (4 actions, 10 s per recording); Human3.6M
    brings 15 actions and longer clips (``clip_frames``). A SCRNN_DATA that is not a
    data folder raises a DataError naming the variable.
    """
    source = _data_source()
    train = (1, 6, 7, 8, 9)
    if source is None:
        data = synthetic_dataset(seed)
        return LessonData(data, False, train, 5, "srnn8", clip_frames=125)
    try:
        data = H36MDataset(source)
    except DataError as e:
        raise DataError(f"{DATA_ENV}={source}: {e}") from None
    test = 5 if 5 in data.subjects else 11
    return LessonData(data, True, train, test, "srnn8", clip_frames=250)


def _trained_on_synthetic(entry: dict) -> bool:
    return str(entry.get("data", "")).startswith("synthetic")


def lesson_checkpoints(data: LessonData) -> list[str]:
    """The shipped checkpoints (:func:`scrnn_lite.pretrained.list_pretrained`) that go with
    the lesson's data: those trained on synthetic motion for the synthetic set, those
    trained on Human3.6M under SCRNN_DATA. One per model (the first the index lists; the
    others load by name with ``load_pretrained``). Without a Human3.6M checkpoint the
    synthetic ones stand in, and a line says that their scores on real motion say
    little. Prints which it took."""
    from ..pretrained import list_pretrained

    entries = list_pretrained()
    chosen = [e for e in entries if _trained_on_synthetic(e) != data.real]
    kind = "Human3.6M" if data.real else "synthetic motion"
    if data.real and not chosen:
        print("no shipped checkpoint was trained on Human3.6M: the synthetic ones stand in, "
              "and their scores on real motion say little (train one: scrnn train)")  # fmt: skip
        chosen, kind = [e for e in entries if _trained_on_synthetic(e)], "synthetic motion"
    names, models = [], set()
    for e in chosen:
        if e["model"] not in models:
            models.add(e["model"])
            names.append(e["name"])
    listed = ", ".join(f"{e['name']} ({e['model']})" for e in chosen if e["name"] in names)
    print(f"shipped checkpoints trained on {kind}: {listed or 'none'}")
    return names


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


# --- notebook 01: rotations, the skeleton, the protocol ----------------------------------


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
    ]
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


def _window_starts_generator(lengths, n_windows=8):
    """The protocol's draws made with numpy's Generator API instead: a known mistake."""
    rng = np.random.default_rng(1234567890)
    return [(k % 2 + 1, int(rng.integers(16, lengths[k % 2] - 150))) for k in range(n_windows)]


def check_window_starts(fn: Callable) -> CheckResult:
    """Exercise (01): ``fn(lengths, n_windows)`` -> the protocol's ``(sub, start)`` pairs,
    against :func:`data_tools.protocol.window_starts`."""
    from data_tools.protocol import window_starts

    cases = [
        Case(((250, 250), 8), "lengths (250, 250), 8 windows"),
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
            "the start is the first observed frame; do not add the 50 observed frames",
            lambda lengths, n: [(s, t + 50) for s, t in window_starts(lengths, n)],
        ),
        (
            "window k uses sub-sequence k % 2 + 1 (1, 2, 1, 2, ...)",
            lambda lengths, n: [(3 - s, t) for s, t in window_starts(lengths, n)],
        ),
    ]
    return run_check("window_starts", fn, cases, window_starts, mistakes=mistakes, item="window")


# --- notebooks 02 and 03: the attentions and the cells of the model ---------------------


def _seeded_module(build: Callable[[], torch.nn.Module], seed: int) -> torch.nn.Module:
    """``build()`` with its parameters drawn from ``seed`` (float64), leaving the global
    generator as it was."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        module = build().double()
    return module.requires_grad_(False)


def _randn(*shape: int, seed: int, scale: float = 1.0) -> torch.Tensor:
    return scale * torch.randn(*shape, generator=_seeded(seed), dtype=torch.float64)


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
        ("Eq. 7 takes the mean over the T frames: h_a = (1/T) sum_j alpha^e_j F(:, j)",
         lambda a, h, F: _skeleton_parts(a, h, F, mean=False)),
        ("h_a averages the weighted frames F_a(:, j) = alpha^e_j F(:, j), not the frames",
         lambda a, h, F: _skeleton_parts(a, h, F, weighted=False)),
        ("the softmax runs over the T frames, the last axis of beta [B, T]",
         lambda a, h, F: _skeleton_parts(a, h, F, dim=0)),
    ]  # fmt: skip
    return run_check(
        "skeleton_attention", fn, cases, lambda a, h, F: a(h, F), properties=[rows_sum_to_one],
        mistakes=mistakes, rtol=1e-9, atol=1e-12, parts=("alpha_e", "h_a"),
    )  # fmt: skip


def _joint_weights(att, M, *, swap=False, mean=False, tau=None, mask="before", dim=-1):
    """Eq. 13-14 written out, with the switches that make the usual mistakes."""
    M1 = M.mean(-1) if mean else M.sum(-1)  # [B, K, 3]
    U_query, U_key = (att.U_cm, att.U_cb) if swap else (att.U_cb, att.U_cm)
    u, v = M1 @ U_query.T, M1 @ U_key.T + att.b_c  # [B, K, a_c]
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
        ("the softmax runs over the key joints l, the last axis of beta [B, K, K]",
         lambda a, M: _joint_weights(a, M, dim=-2)),
    ]  # fmt: skip
    return run_check(
        "joint_attention", fn, cases, lambda a, M: a(M),
        properties=[zero_diagonal, rows_sum_to_one], mistakes=mistakes, rtol=1e-9, atol=1e-12,
    )  # fmt: skip


def _softmax_off_diagonal(beta: torch.Tensor) -> torch.Tensor:
    eye = torch.eye(beta.shape[-1], dtype=torch.bool)
    return torch.softmax(beta.masked_fill(eye, float("-inf")), dim=-1)


def _co_context(alpha_e, alpha_kl, M, *, divisor=None, skeleton=True, transpose=False):
    """Eq. 15-16 written out, with the switches that make the usual mistakes."""
    G = M.clone()
    if skeleton:
        G[..., :-1] = alpha_e[:, None, None, :] * M[..., :-1]
    a = alpha_kl.transpose(1, 2) if transpose else alpha_kl
    O = torch.einsum("bkl,blcj->bkcj", a, G)
    return O / (M.shape[1] - 1 if divisor is None else divisor)


def check_co_attention_context(fn: Callable) -> CheckResult:
    """Exercise (02): ``fn(alpha_e, alpha_kl, M)`` -> ``O`` [B, K, 3, T+1], Eq. 15-16, for
    skeleton weights ``alpha_e`` [B, T], joint weights ``alpha_kl`` [B, K, K] (zero
    diagonal) and joint maps ``M`` [B, K, 3, T+1], against
    :func:`scrnn_lite.attention.co_attention`."""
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
    return run_check("co_attention_context", fn, cases, co_attention, mistakes=mistakes,
                     rtol=1e-9, atol=1e-12)  # fmt: skip


def _sa_gru(cell, x, h, h_a, *, torch_reset=False, swap_z=False, context=True, in_cand=False):
    """Eq. 8-11 written out, with the switches that make the usual mistakes."""
    a = h_a if context else torch.zeros_like(h_a)
    z = torch.sigmoid(x @ cell.W_zx.T + h @ cell.W_zh.T + a @ cell.W_za.T + cell.b_z)
    r = torch.sigmoid(x @ cell.W_rx.T + h @ cell.W_rh.T + a @ cell.W_ra.T + cell.b_r)
    reset = r * (h @ cell.W_ch.T) if torch_reset else (r * h) @ cell.W_ch.T
    c_in = x @ cell.W_cx.T + reset + cell.b_c
    c = torch.tanh(c_in + h_a @ cell.W_za.T if in_cand else c_in)
    return z * h + (1 - z) * c if swap_z else (1 - z) * h + z * c


def check_sa_gru_step(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(cell, x, h, h_a)`` -> ``h'`` [B, H], Eq. 8-11, for a
    :class:`~scrnn_lite.cells.SAGRUCell` ``cell`` (``W_zx, W_zh, W_za, b_z, ...``), the
    input ``x`` [B, d], the state ``h`` [B, H] and the context ``h_a`` [B, d], against
    ``cell(x, h, h_a)``."""
    from ..cells import SAGRUCell

    def cell(d, H, seed):
        return _seeded_module(lambda: SAGRUCell(d, H), seed)

    def inputs(B, d, H, seed):
        return (
            _randn(B, d, seed=seed),
            _randn(B, H, seed=seed + 1, scale=0.5),
            _randn(B, d, seed=seed + 2),
        )

    cases = [
        Case((cell(6, 5, 40), *inputs(2, 6, 5, 41)), "d = 6, H = 5, a batch of 2"),
        Case((cell(9, 16, 44), *inputs(3, 9, 16, 45)), "d = 9, H = 16, a batch of 3"),
    ]
    mistakes = [
        ("Eq. 10 resets the state before W_ch: W_ch (r * h), not r * (W_ch h) as "
         "torch.nn.GRUCell does", lambda c, x, h, a: _sa_gru(c, x, h, a, torch_reset=True)),
        ("Eq. 11 is h' = (1 - z) * h + z * c: z weighs the candidate (torch.nn.GRUCell has "
         "it the other way round)", lambda c, x, h, a: _sa_gru(c, x, h, a, swap_z=True)),
        ("h_a enters both gates: W_za h_a in z (Eq. 8) and W_ra h_a in r (Eq. 9)",
         lambda c, x, h, a: _sa_gru(c, x, h, a, context=False)),
        ("h_a enters the gates only, not the candidate c (Eq. 10)",
         lambda c, x, h, a: _sa_gru(c, x, h, a, in_cand=True)),
    ]  # fmt: skip
    return run_check("sa_gru_step", fn, cases, lambda c, x, h, a: c(x, h, a),
                     mistakes=mistakes, rtol=1e-9, atol=1e-12)  # fmt: skip


def _vec_product(W, X, column_major=False):
    """``W vec(X)`` reshaped back; row-major (the kit's vec) or column-major."""
    if not column_major:
        return (X.flatten(1) @ W.T).view_as(X)
    Xt = X.transpose(1, 2)  # [B, T+1, 3]
    return (Xt.flatten(1) @ W.T).view_as(Xt).transpose(1, 2)


def _spatial_flat(cell, M, O, Q, *, column_major=False, torch_reset=False, swap_z=False,
                  context=True):  # fmt: skip
    """Eq. 17-20 under "flatten" written out, with the switches of the usual mistakes."""

    def P(W, X):
        return _vec_product(W, X, column_major)

    Oc = O if context else torch.zeros_like(O)
    Z = torch.sigmoid(P(cell.W_zm, M) + P(cell.W_zq, Q) + P(cell.W_zo, Oc) + cell.B_z)
    R = torch.sigmoid(P(cell.W_rm, M) + P(cell.W_rq, Q) + P(cell.W_ro, Oc) + cell.B_r)
    reset = R * P(cell.W_cq, Q) if torch_reset else P(cell.W_cq, R * Q)
    C = torch.tanh(P(cell.W_cm, M) + reset + cell.B_c)
    return Z * Q + (1 - Z) * C if swap_z else (1 - Z) * Q + Z * C


def check_spatial_gru_step(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(cell, M_k, O_k, Q)`` -> ``Q_s`` [B, 3, T+1], Eq. 17-20 under
    the "flatten" reading (``vec`` row-major), for a
    :class:`~scrnn_lite.cells.SpatialGRUCell` ``cell`` (``W_zm, W_zq, W_zo, B_z, ...``:
    weights [3(T+1), 3(T+1)], biases [3, T+1]) and ``M_k``, ``O_k``, ``Q`` [B, 3, T+1],
    against ``cell(M_k, O_k, Q)``."""
    from ..cells import SpatialGRUCell

    def cell(T1, seed):
        return _seeded_module(lambda: SpatialGRUCell(T1, "flatten", "matrix", True, False), seed)

    def inputs(B, T1, seed):
        return tuple(_randn(B, 3, T1, seed=seed + i) for i in range(3))

    cases = [
        Case((cell(4, 50), *inputs(2, 4, 51)), "T + 1 = 4 columns, a batch of 2"),
        Case((cell(2, 54), *inputs(1, 2, 55)), "T + 1 = 2 columns, a batch of 1"),
        Case((cell(51, 58), *inputs(2, 51, 59)), "T + 1 = 51 columns, a batch of 2"),
    ]
    mistakes = [
        ("vec is row-major here: entry (c, j) of a 3 x (T+1) matrix is element c (T+1) + j "
         "of the vector, as X.flatten(1) gives; X.transpose(1, 2).flatten(1) is column-major",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, column_major=True)),
        ("Eq. 19 resets the state before W_cq: W_cq vec(R * Q), not R * (W_cq vec(Q))",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, torch_reset=True)),
        ("Eq. 20 is Q_s = (1 - Z) * Q_{s-1} + Z * C: Z weighs the candidate",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, swap_z=True)),
        ("O_k enters both gates: W_zo in Z (Eq. 17) and W_ro in R (Eq. 18)",
         lambda c, M, O, Q: _spatial_flat(c, M, O, Q, context=False)),
    ]  # fmt: skip
    return run_check("spatial_gru_step", fn, cases, lambda c, M, O, Q: c(M, O, Q),
                     mistakes=mistakes, rtol=1e-9, atol=1e-12)  # fmt: skip


def h_joint_from_walk(states, order, K: int, how: str = "last") -> torch.Tensor:
    """``h^joint`` [B, 3K] (Eq. 21) from the walk's states ``[Q_1, ..., Q_S]`` (each
    [B, 3, T+1]) along ``order`` (0-based joints) of ``K`` joints: joint by joint, the
    last column of the state of its last visit (``how``: a ``revisit_readout``, item 8).
    The reference of notebook 03's exercise, and what the lesson uses until the
    student's version is right."""
    from ..cells import h_joint_of, visit_readout_index

    return h_joint_of(list(states), visit_readout_index(tuple(order), K, how))


def check_h_joint_of_walk(fn: Callable) -> CheckResult:
    """Exercise (03): ``fn(states, order, K)`` -> ``h^joint`` [B, 3K] (Eq. 21): for each
    joint k = 0..K-1, the last column of the walk state right after the joint's last
    visit, stacked joint by joint. ``states`` is the walk's list ``[Q_1, ..., Q_S]``
    (each [B, 3, T+1]), ``order`` its 0-based joints. Against
    :func:`scrnn_lite.cells.h_joint_of` with ``revisit_readout = "last"``."""
    from data_tools.skeleton import joint_order

    def walk(order, B, T1, seed):
        return [_randn(B, 3, T1, seed=seed + s) for s in range(len(order))]

    traveling, ids, small = joint_order("traveling"), joint_order("id"), (0, 1, 0, 2, 1)
    cases = [
        Case(
            (walk(traveling, 2, 4, 60), traveling, 17),
            "the traveling order (33 steps, 17 joints), T + 1 = 4",
        ),
        Case((walk(ids, 1, 3, 100), ids, 17), "the id order (17 steps), T + 1 = 3"),
        Case((walk(small, 2, 2, 130), small, 3), "the order (0, 1, 0, 2, 1) of 3 joints"),
    ]

    def last_row(states, order, K):
        visits = [max(s for s, k in enumerate(order) if k == j) for j in range(K)]
        return torch.cat([states[s][:, -1, :] for s in visits], -1)

    mistakes = [
        ("Eq. 21 reads each joint's state right after its last visit (a joint is visited "
         "up to five times)", lambda st, o, K: h_joint_from_walk(st, o, K, "first")),
        ("take the state right after the joint's last visit, not the mean over its visits",
         lambda st, o, K: h_joint_from_walk(st, o, K, "mean")),
        ("each joint has its own state, the one right after the walk last visited it, not "
         "the walk's final state", lambda st, o, K: torch.cat([st[-1][:, :, -1]] * K, -1)),
        ("Q_k(:, end) is the last column of the 3 x (T+1) state, Q[:, :, -1] (three values)",
         last_row),
    ]  # fmt: skip
    return run_check("h_joint_of_walk", fn, cases, h_joint_from_walk, mistakes=mistakes,
                     rtol=1e-12, atol=1e-12)  # fmt: skip


# --- notebook 04: the weighted gram loss ------------------------------------------------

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

    mistakes = [
        ("each frame i is weighted by I[i, t'], its similarity to frame t'", unweighted),
        ("A = D X and G = A A^T, so entry (i, j) carries both I[i, t'] and I[j, t']",
         weighted_once),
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
    ]  # fmt: skip
    return run_check(
        "plane_rotation", fn, cases, plane_rotation, properties=[orthogonal, proper_rotation],
        mistakes=mistakes, rtol=1e-12, atol=1e-12,
    )  # fmt: skip


# --- notebook 05: training ----------------------------------------------------------------


def _number(value: Any) -> float | None:
    """``value`` as a float (a Python or numpy number), or None."""
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return float(value)
    return None


# (lr, decay, every) and the steps of each case: the steps just before and at a decay
STEP_DECAY_CASES = (
    ((0.5, 0.1, 10), (0, 1, 9, 10, 11, 19, 20, 35)),
    ((5e-4, 0.95, 10000), (0, 9999, 10000, 25000, 99999, 100000)),
    ((0.01, 0.5, 3), (0, 2, 3, 5, 6, 7, 30)),
)


def step_decay(step: int, lr: float, decay: float, every: int) -> float:
    """The learning rate at ``step`` of Sec. 4.2's schedule, ``lr * decay ** (step //
    every)``: :func:`scrnn_lite.train.learning_rate` with the three numbers given apart.
    The reference of notebook 05's exercise, and what the lesson uses until the
    student's version is right."""
    from ..config import TrainConfig
    from ..train import learning_rate

    return learning_rate(step, TrainConfig(learning_rate=lr, lr_decay=decay, lr_decay_every=every))


STEP_DECAY_MISTAKES: tuple[Mistake, ...] = (
    ("the rate drops once every `every` steps, not at every step: decay ** (step // every)",
     lambda step, lr, decay, every: lr * decay**step),
    ("step // every is a whole number (floor division); step / every would decay smoothly",
     lambda step, lr, decay, every: lr * decay ** (step / every)),
    ("at step 0 the rate is lr itself and the first drop comes at step `every`",
     lambda step, lr, decay, every: lr * decay ** ((step + 1) // every)),
)  # fmt: skip


def check_step_decay(fn: Callable) -> CheckResult:
    """Exercise (05): ``fn(step, lr, decay, every)`` -> the learning rate at ``step`` (a
    float), Sec. 4.2's step decay ``lr * decay ** (step // every)``, against
    :func:`scrnn_lite.train.learning_rate` on three schedules (the paper's among them)."""
    exercise = "step_decay"
    for (lr, decay, every), steps in STEP_DECAY_CASES:
        label = f"lr {lr:g}, decay {decay:g}, every {every}"
        for step in steps:
            got, failure = _call(fn, Case((step, lr, decay, every), f"{label}, step {step}"))
            if failure is not None:
                return _report(exercise, False, failure)
            value = _number(got)
            if value is None:
                return _report(exercise, False, f"returned a {type(got).__name__}, expected a "
                                                f"float; compute it with Python numbers, no "
                                                f"tensors (step {step}, {label})")  # fmt: skip
            want = step_decay(step, lr, decay, every)
            if not math.isclose(value, want, rel_tol=1e-9, abs_tol=1e-15):
                hint = next((h for h, wrong in STEP_DECAY_MISTAKES
                             if math.isclose(value, wrong(step, lr, decay, every), rel_tol=1e-9)),
                            None)  # fmt: skip
                text = f"at step {step} ({label}) the rate is {_num(value)}, expected {_num(want)}"
                return _report(exercise, False, text + (f". Hint: {hint}" if hint else ""))
    n = sum(len(steps) for _, steps in STEP_DECAY_CASES)
    return _report(exercise, True, f"right at all {n} steps of 3 schedules")


def clip_reference(grads: Sequence[torch.Tensor], max_norm: float) -> list[torch.Tensor]:
    """The gradients ``grads`` as :func:`torch.nn.utils.clip_grad_norm_` leaves them for
    ``max_norm`` (new tensors; the inputs are left alone): scaled by
    ``min(1, max_norm / (norm + 1e-6))``, ``norm`` the norm of all of them together."""
    params = [torch.nn.Parameter(torch.zeros_like(g)) for g in grads]
    for p, g in zip(params, grads):
        p.grad = g.detach().clone()
    torch.nn.utils.clip_grad_norm_(params, max_norm)
    return [p.grad for p in params]


def _global_norm(grads: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.sqrt(sum((g**2).sum() for g in grads))


CLIP_MISTAKES: tuple[tuple[str, Callable], ...] = (
    ("clip all gradients together: one norm over every entry of every tensor (the global "
     "norm), one factor for all",
     lambda grads, c: [g * min(1.0, c / g.norm().item()) for g in grads]),
    ("leave the gradients alone when their norm is at most max_norm: the factor is "
     "min(1, max_norm / norm)", lambda grads, c: [g * (c / _global_norm(grads)) for g in grads]),
    ("the global norm is the square root of the sum of the squares of all entries, not the "
     "sum of the tensors' norms",
     lambda grads, c: [g * min(1.0, c / sum(x.norm().item() for x in grads)) for g in grads]),
)  # fmt: skip


def _clip_cases() -> list[tuple[list[torch.Tensor], float, str]]:
    g = _seeded(5)
    shapes = ((2, 3), (4,), (3, 3))
    three = [torch.randn(*shape, generator=g, dtype=torch.float64) for shape in shapes]
    norm = _global_norm(three).item()
    return [
        (three, 1.0, f"three gradients of norm {norm:.3f}, max_norm 1"),
        (three, 100.0, f"the same three gradients (norm {norm:.3f}), max_norm 100"),
        ([torch.tensor([3.0, 4.0], dtype=torch.float64)], 2.5, "one gradient (3, 4), max_norm 2.5"),
    ]


def check_clip_grad_norm(fn: Callable) -> CheckResult:
    """Exercise (05): ``fn(grads, max_norm)`` -> the list of gradients scaled so that their
    global norm is at most ``max_norm``, against :func:`torch.nn.utils.clip_grad_norm_`
    (whose 1e-6 in the denominator may be left out: compared to a relative 1e-5)."""
    exercise = "clip_grad_norm"
    for grads, max_norm, label in _clip_cases():
        given = [g.clone() for g in grads]  # a function that works in place changes only these
        got, failure = _call(fn, Case((given, max_norm), label))
        if failure is not None:
            return _report(exercise, False, failure)
        want = clip_reference(grads, max_norm)
        if isinstance(got, torch.Tensor) or not isinstance(got, list | tuple):
            return _report(exercise, False, f"returned a {type(got).__name__}, expected a list of "
                                            f"{len(want)} tensors ({label})")  # fmt: skip
        if len(got) != len(want):
            return _report(exercise, False, f"returned {len(got)} tensors, expected {len(want)}, "
                                            f"one per gradient ({label})")  # fmt: skip
        for k, (g, w) in enumerate(zip(got, want)):
            problem = tensor_problem(g, w, rtol=1e-5, atol=1e-12)
            if problem is not None:
                hint = next((h for h, wrong in CLIP_MISTAKES if all(
                    tensor_problem(a, b, rtol=1e-5, atol=1e-12) is None
                    for a, b in zip(got, wrong(grads, max_norm)))), None)  # fmt: skip
                text = f"gradient {k}: {problem} ({label})"
                return _report(exercise, False, text + (f". Hint: {hint}" if hint else ""))
    return _report(exercise, True, "right on all 3 seeded inputs")


# The update of a training step: the exercise's function, the library's, known mistakes.
UPDATE_STEPS = 3


def _tiny_training_problem(seed: int):
    """A tiny SC-RNN (hidden 8, T = 4, T' = 3) and three seeded batches of 3 windows."""
    from ..config import model_config
    from ..registry import build_model

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = build_model(model_config("scrnn", hidden_size=8, n_observed=4))
    g = _seeded(seed + 100)
    batches = [torch.randn(3, 7, 99, generator=g) for _ in range(UPDATE_STEPS)]
    return model, batches


def _mse_objective(columns: torch.Tensor) -> Callable:
    from ..losses import training_loss

    def objective(pred: torch.Tensor, future: torch.Tensor):
        return training_loss(pred[..., columns], future[..., columns], objective="mse")

    return objective


def _make_update_optimizer(kind: str, params) -> torch.optim.Optimizer:
    """Large steps (the gradients here have a global norm of about 0.17), so that every
    mistake shows."""
    if kind == "sgd":
        return torch.optim.SGD(params, lr=1.0, momentum=0.9)
    return torch.optim.Adam(params, lr=0.01)


def _weights_after_updates(update: Callable | None, kind: str, grad_clip, seed: int):
    """The weights after each of three steps, the update done by ``update(model, loss,
    optimizer, grad_clip)``, or by :func:`scrnn_lite.train.train_step` when None."""
    from ..train import train_step

    model, batches = _tiny_training_problem(seed)
    objective = _mse_objective(model.mapping.loss_columns)
    optimizer = _make_update_optimizer(kind, model.parameters())
    after = []
    for batch in batches:
        observed, future = batch[:, :4], batch[:, 4:]
        if update is None:
            train_step(model, observed, future, objective, optimizer, grad_clip)
        else:
            loss, _ = objective(model(observed, future.shape[1], future), future)
            update(model, loss, optimizer, grad_clip)
        after.append({k: v.detach().clone() for k, v in model.named_parameters()})
    return after


def _update_no_zero_grad(model, loss, optimizer, grad_clip):
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()


def _update_no_clip(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def _update_clip_each(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    if grad_clip is not None:
        for p in model.parameters():
            torch.nn.utils.clip_grad_norm_([p], grad_clip)
    optimizer.step()


UPDATE_MISTAKES: tuple[tuple[str, Callable], ...] = (
    ("gradients add up over backward() calls: call optimizer.zero_grad() before "
     "loss.backward() at every step", _update_no_zero_grad),
    ("clip the gradients between loss.backward() and optimizer.step(): "
     "torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)", _update_no_clip),
    ("clip all parameters together, in one clip_grad_norm_(model.parameters(), grad_clip): "
     "one global norm, not one per tensor", _update_clip_each),
)  # fmt: skip

# (optimizer, grad_clip, the case in a failure's message, in the message of success)
UPDATE_CASES = (
    ("sgd", 0.03, "SGD with momentum 0.9, grad_clip 0.03", "SGD with clipping"),
    ("adam", None, "Adam, grad_clip None (no clipping)", "Adam without clipping"),
)


def _weights_problem(got: list[dict], want: list[dict]) -> str | None:
    """At the first step where the weights differ (beyond 1e-6 relative): the parameter
    and entry that differ most, in words; None when they agree at every step."""
    for step, (g, w) in enumerate(zip(got, want), start=1):
        off = {}
        for name, value in w.items():
            problem = tensor_problem(g[name], value, rtol=1e-6, atol=1e-8)
            if problem is not None:
                off[name] = problem
        if not off:
            continue
        if any(g[name].shape != w[name].shape or not torch.isfinite(g[name]).all() for name in off):
            name = next(iter(off))
            return f"after step {step}, parameter {name}: {off[name]}"
        gaps = {name: (g[name] - w[name]).abs() for name in off}
        name = max(gaps, key=lambda n: gaps[n].max().item())
        flat = int(gaps[name].flatten().argmax())
        at = _index(flat, tuple(gaps[name].shape))
        yours, expected = g[name].flatten()[flat].item(), w[name].flatten()[flat].item()
        return (
            f"after step {step} the weights differ from train_step's in {len(off)} of "
            f"{len(w)} parameters; most in {name}{at}: {_num(yours)}, expected {_num(expected)}"
        )
    return None


def _update_hint(got: list[dict], kind: str, grad_clip, seed: int) -> str | None:
    """The hint for weights ``got`` that are wrong: they never moved, or they are those of
    one of the known mistakes."""
    start = _tiny_training_problem(seed)[0]
    if all(torch.equal(got[0][k], v) for k, v in start.named_parameters()):
        return (
            "the weights did not move: call optimizer.step() last, and do not zero the "
            "gradients between loss.backward() and optimizer.step()"
        )
    for hint, wrong in UPDATE_MISTAKES:
        if _weights_problem(got, _weights_after_updates(wrong, kind, grad_clip, seed)) is None:
            return hint
    return None


def check_update(fn: Callable) -> CheckResult:
    """Exercise (05): ``fn(model, loss, optimizer, grad_clip)`` makes the update of one
    training step (zero the gradients, back-propagate ``loss``, clip them to a global
    norm of ``grad_clip`` unless it is None, step the optimizer).

    Three steps of a tiny SC-RNN are taken with ``fn`` and with
    :func:`scrnn_lite.train.train_step` from the same weights on the same batches; the
    weights after each step must agree (to 1e-6).
    """
    exercise = "update"
    for seed, (kind, grad_clip, label, _) in enumerate(UPDATE_CASES):
        try:
            got = _weights_after_updates(fn, kind, grad_clip, seed)
        except NotImplementedError:
            return _report(exercise, False, _not_written(fn))
        except Exception as e:  # a student's bug of any kind is reported, never raised
            name = getattr(fn, "__name__", "your function")
            return _report(exercise, False, f"{name} raised {type(e).__name__}: {e} ({label})")
        want = _weights_after_updates(None, kind, grad_clip, seed)
        problem = _weights_problem(got, want)
        if problem is None:
            continue
        hint = _update_hint(got, kind, grad_clip, seed)
        text = f"{problem} ({label})"
        return _report(exercise, False, text + (f". Hint: {hint}" if hint else ""))
    cases = " and of ".join(short for *_, short in UPDATE_CASES)
    return _report(exercise, True, f"the same weights as train_step after {UPDATE_STEPS} steps "
                                   f"of {cases}")  # fmt: skip


# --- notebook 06: the evaluation protocol -----------------------------------------------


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


def euler_error(predicted: np.ndarray, future: np.ndarray) -> np.ndarray:
    """The protocol's Euler-angle error of one window: ``predicted`` [F, 99] and the
    whole ground truth ``future`` [100, 99] (raw expmaps) -> [F] (rad).
    :func:`data_tools.protocol.euler_errors` for a single window: the reference of
    notebook 06's exercise, and what the lesson uses until the student's is right."""
    from data_tools.protocol import euler_errors

    return euler_errors(np.asarray(predicted)[None], np.asarray(future)[None])[0]


def mpjpe_error(predicted: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """MPJPE (mm) of one window, frame by frame: ``predicted`` and ``truth`` [F, 99] ->
    [F]. :func:`data_tools.protocol.mpjpe_errors` for a single window (notebook 06)."""
    from data_tools.protocol import mpjpe_errors

    return mpjpe_errors(np.asarray(predicted)[None], np.asarray(truth)[None])[0]


def horizon_scores(errors: dict, horizons_ms: Sequence[int]) -> np.ndarray:
    """A results table from per-window errors: ``errors`` action -> [W, F] (the error of
    each predicted frame of each window) -> [A + 1, H] float64: one row per action (in
    the dict's order), the mean over its windows at each horizon's frame ``h / 40 - 1``,
    then the average row, the plain mean over the actions. Built from
    :func:`data_tools.protocol.at_horizons` and ``ProtocolResult.average`` (notebook 06)."""
    from data_tools.protocol import ProtocolResult, at_horizons

    hz = tuple(int(ms) for ms in horizons_ms)
    curves = {a: np.asarray(e, dtype=np.float64).mean(0) for a, e in errors.items()}  # [F] each
    actions = {a: at_horizons(curve, hz) for a, curve in curves.items()}
    average = ProtocolResult(0, "srnn8", "euler", hz, actions, {}, {}).average
    return np.array([[row[ms] for ms in hz] for row in [*actions.values(), average]])


def _smooth_motion(seed: int, n_frames: int) -> np.ndarray:
    """Seeded smooth motion in the data's layout, [n_frames, 99] at 25 Hz: the values that
    are zero in every Human3.6M file stay zero, every other value swings slowly around
    an offset of its own."""
    from data_tools.skeleton import ALWAYS_ZERO_DIMS

    rng = np.random.default_rng(seed)
    offset, amp = rng.normal(0.0, 0.4, 99), rng.uniform(0.05, 0.4, 99)
    freq, phase = rng.uniform(0.3, 1.5, 99), rng.uniform(0.0, 2 * math.pi, 99)
    t = np.arange(n_frames)[:, None] / 25.0  # [n, 1] seconds
    x = offset + amp * np.sin(2 * math.pi * freq * t + phase)  # [n, 99]
    x[:, list(ALWAYS_ZERO_DIMS)] = 0.0
    return x


def _protocol_window(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(observed [50, 99], future [100, 99]) cut from one seeded smooth motion."""
    motion = _smooth_motion(seed, 150)
    return motion[:50], motion[50:]


def _euler_mistake(predicted, future, *, keep_from="truth", span=100, root=True, norm="l2",
                   euler=True):  # fmt: skip
    """The Euler error computed with one usual mistake (the arguments say which)."""
    from data_tools.protocol import KEEP_STD, to_euler

    n = len(predicted)
    convert = to_euler if euler else np.array
    pred, truth = convert(predicted), convert(future)
    if not euler:
        pred[..., :6], truth[..., :6] = 0.0, 0.0
    if not root:  # the root's Euler triple (values 3-5) kept
        pred[..., 3:6] = _root_euler(predicted)
        truth[..., 3:6] = _root_euler(future)
    source = pred if keep_from == "prediction" else truth[:span]
    keep = source.std(0) > KEEP_STD  # [99]
    diff = (pred - truth[:n]) * keep
    if norm == "mean_abs":
        return np.abs(diff).sum(-1) / keep.sum()
    if norm == "mean_abs_99":
        return np.abs(diff).mean(-1)
    if norm == "rms":
        return np.sqrt((diff**2).sum(-1) / keep.sum())
    return np.sqrt((diff**2).sum(-1))


def _root_euler(frames: np.ndarray) -> np.ndarray:
    """The Euler angles of the root's triple (values 3-5) of each frame: [F, 3]."""
    from data_tools.rotations import expmap_to_euler

    return expmap_to_euler(np.asarray(frames)[..., 3:6])


def check_euler_error(fn: Callable) -> CheckResult:
    """Exercise (06): ``fn(predicted, future)`` -> the Euler-angle error of each predicted
    frame of one window, [F] float64 numpy, against :func:`euler_error`.

    Inputs: zero-velocity on a smooth seeded motion; a noisy prediction (noise on every
    value, the always-zero ones too); a prediction wrong only in values 0-5 (the root);
    a joint that holds still for 60 future frames and moves after.
    """
    observed, future = _protocol_window(30)
    noise = np.random.default_rng(31).normal(0.0, 0.05, (25, 99))
    root_only = future[:10].copy()
    root_only[:, :6] += 0.3
    _, late = _protocol_window(32)
    late[:60, 6:9] = late[60, 6:9]  # joint 1 (RightUpLeg) still, then moving
    late_pred = late[:10].copy()
    late_pred[:, 6:9] += 0.2 + 0.02 * np.arange(10)[:, None]  # off, and moving
    cases = [
        Case((np.repeat(observed[-1:], 10, 0), future),
             "zero-velocity: 10 copies of the last observed frame"),
        Case((future[:25] + noise, future), "the truth plus noise on all 99 values, 25 frames"),
        Case((root_only, future), "the truth with values 0-5 (the root) changed, 10 frames"),
        Case((late_pred, late), "a joint still for 60 future frames, then moving; 10 frames"),
    ]  # fmt: skip
    norm_hint = ("the error of a frame is the Euclidean norm over the kept values: the "
                 "square root of their sum of squares")  # fmt: skip
    mistakes = [
        ("keep the values that move in the ground truth, never in the prediction (a constant "
         "prediction would keep nothing and score 0)",
         lambda p, f: _euler_mistake(p, f, keep_from="prediction")),
        ("the kept values are those whose std over all 100 ground-truth frames exceeds 1e-4, "
         "not only over the predicted ones",
         lambda p, f: _euler_mistake(p, f, span=len(p))),
        ("values 0-5 (the root's displacement and rotation) are set to zero in both: they "
         "never count", lambda p, f: _euler_mistake(p, f, root=False)),
        (f"{norm_hint}, not a mean of absolute values",
         lambda p, f: _euler_mistake(p, f, norm="mean_abs")),
        (f"{norm_hint}, not a mean of absolute values",
         lambda p, f: _euler_mistake(p, f, norm="mean_abs_99")),
        (f"{norm_hint}, not the root of their mean", lambda p, f: _euler_mistake(p, f, norm="rms")),
        ("compare Euler angles, not the exponential maps: convert both frames first "
         "(data_tools.protocol.to_euler or rotations.expmap_to_euler)",
         lambda p, f: _euler_mistake(p, f, euler=False)),
    ]  # fmt: skip
    return run_numpy_check("euler_error", fn, cases, euler_error, mistakes=mistakes,
                           rtol=1e-9, atol=1e-12)  # fmt: skip


def _mpjpe_mistake(predicted, truth, *, reduce="mean", root_at_origin=True):
    from data_tools.kinematics import forward_kinematics

    d = forward_kinematics(predicted, root_at_origin=root_at_origin) - forward_kinematics(
        truth, root_at_origin=root_at_origin
    )  # [F, 32, 3]
    sq = (d**2).sum(-1)  # [F, 32]
    return {
        "mean": np.sqrt(sq).mean(-1),
        "mean_sq": sq.mean(-1),
        "rms": np.sqrt(sq.mean(-1)),
        "sum": np.sqrt(sq).sum(-1),
        "mean_abs": np.abs(d).mean((-2, -1)),
    }[reduce]


def check_mpjpe_error(fn: Callable) -> CheckResult:
    """Exercise (06): ``fn(predicted, truth)`` -> the MPJPE (mm) of each frame of one
    window, [F] float64 numpy, against :func:`mpjpe_error`.

    Inputs: zero-velocity on a smooth seeded motion; two unrelated motions; a
    prediction wrong only in values 0-5 (the root), which scores 0.
    """
    observed, future = _protocol_window(40)
    _, other = _protocol_window(41)
    root_only = future[:8].copy()
    root_only[:, :6] += 0.3
    cases = [
        Case((np.repeat(observed[-1:], 10, 0), future[:10]),
             "zero-velocity: 10 copies of the last observed frame"),
        Case((other[:5], future[:5]), "two unrelated motions, 5 frames"),
        Case((root_only, future[:8]), "the truth with values 0-5 (the root) changed, 8 frames"),
    ]  # fmt: skip
    mistakes = [
        ("average the distances (mm) of the 32 joints, not their squares",
         lambda p, t: _mpjpe_mistake(p, t, reduce="mean_sq")),
        ("take each joint's distance first, then the mean: this is the root of the mean "
         "squared distance", lambda p, t: _mpjpe_mistake(p, t, reduce="rms")),
        ("the mean over the 32 joints, not the sum",
         lambda p, t: _mpjpe_mistake(p, t, reduce="sum")),
        ("a joint's error is its Euclidean distance, not the mean of |dx|, |dy|, |dz|",
         lambda p, t: _mpjpe_mistake(p, t, reduce="mean_abs")),
        ("the protocol pins the root: hips at the origin, no root rotation (values 0-5 "
         "ignored; forward_kinematics does that by default, root_at_origin=True)",
         lambda p, t: _mpjpe_mistake(p, t, root_at_origin=False)),
    ]  # fmt: skip
    return run_numpy_check("mpjpe_error", fn, cases, mpjpe_error, mistakes=mistakes,
                           rtol=1e-9, atol=1e-9)  # fmt: skip


def _scores_mistake(errors, horizons_ms, *, frame="single", offset=1, pooled=False,
                    first_window=False):  # fmt: skip
    """The results table computed with one usual mistake (the arguments say which)."""
    rows = []
    for e in errors.values():
        e = np.asarray(e, dtype=np.float64)
        curve = e[0] if first_window else e.mean(0)  # [F]
        if frame == "running":
            curve = np.cumsum(curve) / np.arange(1, len(curve) + 1)
        # an index past the last frame would raise: NaN there, which matches no answer
        rows.append([curve[i] if i < len(curve) else np.nan
                     for i in (ms // 40 - offset for ms in horizons_ms)])  # fmt: skip
    if pooled:
        pooled_curve = np.concatenate([np.asarray(e) for e in errors.values()]).mean(0)
        rows.append([pooled_curve[ms // 40 - 1] for ms in horizons_ms])
    else:
        rows.append(np.mean(rows, axis=0))
    return np.array(rows)


def check_horizon_scores(fn: Callable) -> CheckResult:
    """Exercise (06): ``fn(errors, horizons_ms)`` -> the table [A + 1, H] (one row per
    action, then the average) from per-window errors, action -> [W, F], against
    :func:`horizon_scores`."""
    rng = np.random.default_rng(60)

    def errors(windows, frames):
        # errors that grow with the frame, different in every window
        growth = np.arange(1, frames + 1) / frames  # [F]
        return {a: rng.uniform(0.5, 1.5, (w, frames)) * growth for a, w in windows.items()}

    cases = [
        Case((errors({"walking": 8, "eating": 8}, 25), (80, 160, 320, 400)),
             "2 actions of 8 windows, 25 frames; horizons 80, 160, 320, 400 ms"),
        Case((errors({"walking": 8, "eating": 4, "sitting": 2}, 25), (80, 160, 400, 1000)),
             "3 actions of 8, 4 and 2 windows, 25 frames; horizons 80, 160, 400, 1000 ms"),
        Case((errors({"walking": 3}, 30), (40, 1000)),
             "1 action of 3 windows, 30 frames; horizons 40, 1000 ms"),
    ]  # fmt: skip
    mistakes = [
        ("a horizon is one frame, h / 40 - 1, not the mean of the frames up to it",
         lambda e, h: _scores_mistake(e, h, frame="running")),
        ("frames are counted from 0: h ms is frame h / 40 - 1 (80 ms is frame 1, 400 ms "
         "frame 9)", lambda e, h: _scores_mistake(e, h, offset=0)),
        ("the average row is the plain mean over the actions, each action counting once; "
         "pooling the windows weighs an action by its number of windows",
         lambda e, h: _scores_mistake(e, h, pooled=True)),
        ("an action's score is the mean over all its windows at that frame",
         lambda e, h: _scores_mistake(e, h, first_window=True)),
    ]  # fmt: skip
    return run_numpy_check("horizon_scores", fn, cases, horizon_scores, mistakes=mistakes,
                           rtol=1e-12, atol=1e-12)  # fmt: skip
