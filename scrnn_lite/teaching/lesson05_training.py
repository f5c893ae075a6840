"""The self-checks of notebook 05 (training, Sec. 4.2), by exercise:
1 :func:`check_clip_grad_norm`, 2 :func:`check_update`, 3 :func:`check_step_decay`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from .answers import (
    Case,
    CheckResult,
    Mistake,
    _call,
    _index,
    _not_written,
    _num,
    _report,
    _seeded,
    tensor_problem,
)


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


_FLOOR = ("the number of drops so far is step // every, floor division: it rounds down, so "
          "steps 0 .. every - 1 have had none")  # fmt: skip

STEP_DECAY_MISTAKES: tuple[Mistake, ...] = (
    ("the rate drops once every `every` steps, not at every step: decay ** (step // every)",
     lambda step, lr, decay, every: lr * decay**step),
    ("step // every is a whole number (floor division); step / every would decay smoothly",
     lambda step, lr, decay, every: lr * decay ** (step / every)),
    (f"{_FLOOR}; round(step / every) rounds to the nearest and drops half an interval early",
     lambda step, lr, decay, every: lr * decay ** round(step / every)),
    (f"{_FLOOR}; math.ceil(step / every) drops at step 1 already",
     lambda step, lr, decay, every: lr * decay ** math.ceil(step / every)),
    ("at step 0 the rate is lr itself and the first drop comes at step `every`",
     lambda step, lr, decay, every: lr * decay ** ((step + 1) // every)),
    ("decay is the factor each drop multiplies the rate by (0.95 keeps 95% of it), not the "
     "share it takes away: decay ** (step // every), not (1 - decay) ** (step // every)",
     lambda step, lr, decay, every: lr * (1 - decay) ** (step // every)),
)  # fmt: skip


def _step_decay_hint(fn: Callable, lr: float, decay: float, every: int, steps) -> str | None:
    """The hint of the mistake that ``fn`` makes at every step of one schedule (a slip
    that agrees with another at the step that failed is told apart by the others)."""
    got = []
    for step in steps:
        value, failure = _call(fn, Case((step, lr, decay, every), ""))
        value = None if failure is not None else _number(value)
        if value is None:
            return None
        got.append(value)
    for hint, wrong in STEP_DECAY_MISTAKES:
        if all(math.isclose(v, wrong(s, lr, decay, every), rel_tol=1e-9, abs_tol=1e-15)
               for v, s in zip(got, steps)):  # fmt: skip
            return hint
    return None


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
                hint = _step_decay_hint(fn, lr, decay, every, steps)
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
    ("the global norm is the square root of the sum of the squares: without the root, the "
     "sum of squares is the norm squared, and the factor comes out too small",
     lambda grads, c: [g * min(1.0, c / (_global_norm(grads) ** 2).item()) for g in grads]),
    ("scale every gradient by one factor, min(1, max_norm / norm): cutting each entry to "
     "[-max_norm, max_norm] (clamp, or torch's clip_grad_value_) clips values, not the norm, "
     "and turns the direction of the step",
     lambda grads, c: [g.clamp(-c, c) for g in grads]),
)  # fmt: skip

_IN_PLACE_HINT = (
    "return new tensors and leave the ones given as they were (g * factor, not g.mul_(factor) "
    "or g *= factor): a caller may still need the gradients it passed in. torch's "
    "clip_grad_norm_ (the trailing _) is the one that works in place, on the .grad of "
    "parameters"
)


def _changed(given: Sequence[torch.Tensor], before: Sequence[torch.Tensor]) -> int | None:
    """The first tensor of ``given`` that no longer equals its copy in ``before``."""
    return next((k for k, (g, b) in enumerate(zip(given, before)) if not torch.equal(g, b)), None)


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
    (whose 1e-6 in the denominator may be left out: compared to a relative 1e-5). The
    tensors given must come back unchanged: a function that scales them in place fails,
    whatever it returns."""
    exercise = "clip_grad_norm"
    for grads, max_norm, label in _clip_cases():
        given = [g.clone() for g in grads]  # a function that works in place changes only these
        got, failure = _call(fn, Case((given, max_norm), label))
        if failure is not None:
            return _report(exercise, False, failure)
        want = clip_reference(grads, max_norm)
        changed = _changed(given, grads)
        if changed is not None:
            text = f"changed the gradients it was given (gradient {changed} first; {label})"
            return _report(exercise, False, f"{text}. Hint: {_IN_PLACE_HINT}")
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


# Before this step (1-based) the model is handed over with its .grad already filled, by the
# backward of a loss on another batch, as an earlier backward (a validation, a step not
# taken) leaves it: an update that clears the gradient only after optimizer.step() then
# steps on that leftover too. (Not before step 1, so that an update that never clears
# the gradient is seen at step 2, where it adds step 1's.)
_UPDATE_STALE_GRAD_AT = 2


def _stale_gradient(model, objective, seed: int) -> None:
    """Fill the ``.grad`` of ``model``'s weights with the gradient of a loss on a seeded
    batch that no step uses (added to what they hold)."""
    stray = torch.randn(3, 7, 99, generator=_seeded(seed + 200))
    loss, _ = objective(model(stray[:, :4], 3, stray[:, 4:]), stray[:, 4:])
    loss.backward()


def _weights_after_updates(update: Callable | None, kind: str, grad_clip, seed: int):
    """The weights after each of three steps, the update done by ``update(model, loss,
    optimizer, grad_clip)``, or by :func:`scrnn_lite.train.train_step` when None. Before
    step ``_UPDATE_STALE_GRAD_AT`` the weights' ``.grad`` is filled with the gradient
    of another loss (:func:`_stale_gradient`), which the update must clear."""
    from ..train import train_step

    model, batches = _tiny_training_problem(seed)
    objective = _mse_objective(model.mapping.loss_columns)
    optimizer = _make_update_optimizer(kind, model.parameters())
    after = []
    for n, batch in enumerate(batches, start=1):
        if n == _UPDATE_STALE_GRAD_AT:
            _stale_gradient(model, objective, seed)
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


def _update_zero_grad_last(model, loss, optimizer, grad_clip):
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    optimizer.zero_grad()


def _update_clip_values(model, loss, optimizer, grad_clip):
    optimizer.zero_grad()
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_value_(model.parameters(), grad_clip)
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
    ("clear the gradients before loss.backward(), not after optimizer.step(): the model may "
     "come with a gradient in .grad already (an earlier backward leaves one; here the check "
     "left one before step 2), and backward adds to it, so zero_grad() goes first",
     _update_zero_grad_last),
    ("clip the norm: clip_grad_norm_(model.parameters(), grad_clip) scales all the gradients "
     "by one factor and keeps the direction; clip_grad_value_ cuts each entry to "
     "[-grad_clip, grad_clip] and turns it", _update_clip_values),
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
    weights after each step must agree (to 1e-6). Before step 2 the weights' ``.grad`` is
    filled with the gradient of another loss, so that an update that does not clear the
    gradient before ``backward`` (``zero_grad`` after ``step``, or never) fails.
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
