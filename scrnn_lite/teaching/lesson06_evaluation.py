"""The self-checks of notebook 06 (the evaluation protocol), by exercise:
1 :func:`check_euler_error`, 2 :func:`check_mpjpe_error`, 3 :func:`check_horizon_scores`;
their references (:func:`euler_error`, ...) are what the notebook uses until the student's
are right.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .answers import Case, CheckResult, _report, run_numpy_check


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
    """The Euler error computed with one usual mistake (the arguments say which). ``root``
    False keeps the root's Euler triple (values 3-5); "all33" converts all 33 triples
    (values 0-2 too) and zeroes nothing; "raw" puts the raw values 0-5 back."""
    from data_tools.protocol import KEEP_STD, to_euler

    n = len(predicted)
    convert = to_euler if euler else np.array
    pred, truth = convert(predicted), convert(future)
    if not euler:
        pred[..., :6], truth[..., :6] = 0.0, 0.0
    if root is False:  # the root's Euler triple (values 3-5) kept
        pred[..., 3:6] = _root_euler(predicted)
        truth[..., 3:6] = _root_euler(future)
    elif root == "all33":  # expmap_to_euler on all 33 triples, nothing zeroed
        pred, truth = _all_triples_euler(predicted), _all_triples_euler(future)
    elif root == "raw":  # values 0-5 put back as they came
        pred[..., :6] = np.asarray(predicted)[..., :6]
        truth[..., :6] = np.asarray(future)[..., :6]
    source = pred if keep_from == "prediction" else truth[:span]
    keep = source.std(0) > KEEP_STD if keep_from != "none" else np.ones(99, dtype=bool)  # [99]
    diff = (pred - truth[:n]) * keep
    if norm == "mean_abs":
        return np.abs(diff).sum(-1) / keep.sum()
    if norm == "mean_abs_99":
        return np.abs(diff).mean(-1)
    if norm == "rms":
        return np.sqrt((diff**2).sum(-1) / keep.sum())
    if norm == "squared":
        return (diff**2).sum(-1)
    return np.sqrt((diff**2).sum(-1))


def _all_triples_euler(frames: np.ndarray) -> np.ndarray:
    """Every frame's 33 triples (the root's displacement, values 0-2, as if a rotation)
    to Euler angles, nothing zeroed: [F, 99]."""
    from data_tools.rotations import expmap_to_euler

    f = np.asarray(frames, dtype=np.float64)
    return expmap_to_euler(f.reshape(*f.shape[:-1], 33, 3)).reshape(f.shape)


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
        ("apply the mask m: keep only the values whose std over the 100 ground-truth frames "
         "exceeds 1e-4 (a value that never moves in the truth must not count, however the "
         "prediction moves it; a mask taken from a noisy prediction keeps them all too)",
         lambda p, f: _euler_mistake(p, f, keep_from="none")),
        ("keep the values that move in the ground truth, never in the prediction (a constant "
         "prediction would keep nothing and score 0)",
         lambda p, f: _euler_mistake(p, f, keep_from="prediction")),
        ("the kept values are those whose std over all 100 ground-truth frames exceeds 1e-4, "
         "not only over the predicted ones",
         lambda p, f: _euler_mistake(p, f, span=len(p))),
        *((_ROOT_HINT, lambda p, f, r=r: _euler_mistake(p, f, root=r))
          for r in (False, "all33", "raw")),
        *((f"{norm_hint}, not a mean of absolute values",
           lambda p, f, n=n: _euler_mistake(p, f, norm=n)) for n in ("mean_abs", "mean_abs_99")),
        (f"{norm_hint}, not the root of their mean", lambda p, f: _euler_mistake(p, f, norm="rms")),
        ("the error of a frame is the Euclidean norm over the kept values: take the square "
         "root of their sum of squares (without it, this is the norm squared)",
         lambda p, f: _euler_mistake(p, f, norm="squared")),
        ("compare Euler angles, not the exponential maps: convert both frames first "
         "(data_tools.protocol.to_euler or rotations.expmap_to_euler)",
         lambda p, f: _euler_mistake(p, f, euler=False)),
    ]  # fmt: skip
    wrong_axis = _euler_axis_problem(fn, cases)
    if wrong_axis is not None:
        return _report("euler_error", False, wrong_axis)
    return run_numpy_check("euler_error", fn, cases, euler_error, mistakes=mistakes,
                           rtol=1e-9, atol=1e-12)  # fmt: skip


_ROOT_HINT = (
    "values 0-5 (the root's displacement and rotation) are set to zero in both after the "
    "conversion: they never count. protocol.to_euler does it; expmap_to_euler on all 33 "
    "triples, or values 0-5 put back, counts the root"
)


def _euler_axis_problem(fn: Callable, cases: Sequence[Case]) -> str | None:
    """The failure of an answer reduced over the wrong axis (one number per value, [99],
    or one for the window), with the hint it needs; None for any other answer."""
    from .answers import _call, numpy_problem

    for case in cases:
        got, failure = _call(fn, case)
        if failure is not None or not isinstance(got, np.ndarray | np.floating):
            return None
        shape = np.shape(got)
        if shape == (len(case.args[0]),):
            continue
        problem = numpy_problem(got, euler_error(*case.args))
        if shape == (99,):
            hint = ("one error per predicted frame: sum the squares over the 99 values of "
                    "each frame (axis=-1, the last), not over the frames (axis=0)")  # fmt: skip
        elif shape == ():
            hint = ("one error per predicted frame: the norm over the values of each frame "
                    "(axis=-1), not one number for the whole window")  # fmt: skip
        else:
            return None
        return f"{problem} ({case.label}). Hint: {hint}"
    return None


def _mpjpe_mistake(predicted, truth, *, reduce="mean", root_at_origin=True):
    from data_tools.kinematics import forward_kinematics
    from data_tools.skeleton import joint_layout

    d = forward_kinematics(predicted, root_at_origin=root_at_origin) - forward_kinematics(
        truth, root_at_origin=root_at_origin
    )  # [F, 32, 3]
    if reduce == "joints_axis":  # the norm over the 32 joints, then the mean over x, y, z
        return np.linalg.norm(d, axis=-2).mean(-1)
    sq = (d**2).sum(-1)  # [F, 32]
    return {
        "mean": np.sqrt(sq).mean(-1),
        "mean_sq": sq.mean(-1),
        "rms": np.sqrt(sq.mean(-1)),
        "sum": np.sqrt(sq).sum(-1),
        "mean_abs": np.abs(d).mean((-2, -1)),
        "cm": np.sqrt(sq).mean(-1) / 10,
        "m": np.sqrt(sq).mean(-1) / 1000,
        "joints17": np.sqrt(sq[:, list(joint_layout("paper17").joints_32)]).mean(-1),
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
        ("a joint's distance is the norm over its x, y, z (the last axis of [F, 32, 3], "
         "axis=-1), then the mean over the 32 joints; this took the norm over the joints "
         "(axis 1) and the mean over x, y, z",
         lambda p, t: _mpjpe_mistake(p, t, reduce="joints_axis")),
        ("average the distances (mm) of the 32 joints, not their squares",
         lambda p, t: _mpjpe_mistake(p, t, reduce="mean_sq")),
        ("take each joint's distance first, then the mean: this is the root of the mean "
         "squared distance", lambda p, t: _mpjpe_mistake(p, t, reduce="rms")),
        ("the mean over the 32 joints, not the sum",
         lambda p, t: _mpjpe_mistake(p, t, reduce="sum")),
        ("a joint's error is its Euclidean distance, not the mean of |dx|, |dy|, |dz|",
         lambda p, t: _mpjpe_mistake(p, t, reduce="mean_abs")),
        *((f"MPJPE is in mm, the unit forward_kinematics gives: no conversion (this is the "
           f"value in {unit})", lambda p, t, u=unit: _mpjpe_mistake(p, t, reduce=u))
          for unit in ("cm", "m")),
        ("the mean over all 32 joints that forward_kinematics places, not over the 17 the "
         "model predicts: the protocol's MPJPE averages the 32",
         lambda p, t: _mpjpe_mistake(p, t, reduce="joints17")),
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
        ("future frame 0 is already 40 ms ahead: h ms is frame h / 40 - 1 (80 ms is frame 1, "
         "400 ms frame 9); h // 40 - 2 reads the frame 40 ms before",
         lambda e, h: _scores_mistake(e, h, offset=2)),
        ("the average row is the plain mean over the actions, each action counting once; "
         "pooling the windows weighs an action by its number of windows",
         lambda e, h: _scores_mistake(e, h, pooled=True)),
        ("an action's score is the mean over all its windows at that frame",
         lambda e, h: _scores_mistake(e, h, first_window=True)),
    ]  # fmt: skip
    past_the_end = _index_error(fn, cases)
    if past_the_end is not None:
        return _report("horizon_scores", False, past_the_end)
    return run_numpy_check("horizon_scores", fn, cases, horizon_scores, mistakes=mistakes,
                           rtol=1e-12, atol=1e-12)  # fmt: skip


def _index_error(fn: Callable, cases: Sequence[Case]) -> str | None:
    """The IndexError of a frame index past the last frame, with the hint it needs: an
    index off by one is the usual cause, and it shows only at the last horizon."""
    name = getattr(fn, "__name__", "your function")
    for case in cases:
        try:
            fn(*case.args, **case.kwargs)
        except IndexError as e:
            errors, horizons = case.args
            frames = len(next(iter(errors.values()))[0])
            last = max(horizons)
            return (
                f"{name} raised IndexError: {e} ({case.label}). Hint: frames are counted "
                f"from 0, so h ms is frame h / 40 - 1: {last} ms is frame {last // 40 - 1}, "
                f"and {frames} frames end at index {frames - 1}"
            )
        except Exception:  # any other failure is the general check's to report
            return None
    return None


# --- sentences computed from the data in use ----------------------------------------------
# The lesson's prose cites numbers that differ between the synthetic motion and Human3.6M;
# these build the sentences from the results, so that the text holds for either. Private:
# the notebook's own helpers, not exercises or references a student calls.


def _horizons_in_words(hits: Sequence[int], horizons: Sequence[int]) -> str:
    """Where a comparison holds, of ``horizons`` (ms, ascending): "at every horizon", "at no
    horizon", "up to 560 ms", "from 400 ms on", "from 320 to 720 ms" or "at 80, 160 and
    1000 ms"."""
    hz = [int(ms) for ms in horizons]
    hits = [int(ms) for ms in hz if ms in {int(h) for h in hits}]
    if not hits:
        return "at no horizon"
    if hits == hz:
        return "at every horizon"
    first, last = hz.index(hits[0]), hz.index(hits[-1])
    if hits == hz[first : last + 1] and len(hits) > 1:
        if first == 0:
            return f"up to {hits[-1]} ms"
        if last == len(hz) - 1:
            return f"from {hits[0]} ms on"
        return f"from {hits[0]} to {hits[-1]} ms"
    if len(hits) == 1:
        return f"at {hits[0]} ms only"
    return "at " + ", ".join(map(str, hits[:-1])) + f" and {hits[-1]} ms"


def _below(a: dict, b: dict, horizons: Sequence[int]) -> list[int]:
    """The horizons at which score row ``a`` (ms -> error) is lower than ``b``."""
    return [int(ms) for ms in horizons if a[ms] < b[ms]]


_STARTS = {"default": "torch's default start", "zero": "a zero-velocity start",
           "damped": "a damped-velocity start"}  # fmt: skip
_OBJECTIVES = {"mse": "the MSE", "norm": "the metric's un-squared norm",
               "geodesic": "the geodesic angle of each joint's rotation",
               "mse+wgram": "the MSE + weighted gram loss"}  # fmt: skip


def _model_summary(name: str, run) -> str:
    """One shipped model in words, from its config and its index entry: size, optimiser,
    steps, data, objective and start (notebook 06)."""
    from ..config import objective_of
    from ..pretrained import entry

    cfg, e = run.run_config, entry(name)
    objective = objective_of(cfg)
    steps = cfg.train.iterations
    kept = "" if e["step"] == steps else f" (kept: the checkpoint of step {e['step']:,})"
    return (
        f"{run.name} (`{name}`): hidden size {cfg.model.hidden_size}, {steps:,} "
        f"{cfg.train.optimizer.capitalize() if cfg.train.optimizer != 'sgd' else 'SGD'} "
        f"steps{kept} on {e['data']}, trained on {_OBJECTIVES.get(objective, objective)} "
        f"from {_STARTS.get(cfg.model.residual_start, cfg.model.residual_start)}"
    )


def _spatial_gru_in_words(runs: dict) -> str:
    """The reading of the spatial GRU (config ``spatial_weights``) of each SC-RNN among
    ``runs`` (name -> loaded run), and what notebook 03 (section 8) found it does to the
    history in the co-attention map, in words (a clause per reading, without a final
    full stop: a bullet of notebook 06); "" without an SC-RNN with co-attention."""
    by_reading: dict[str, list[str]] = {}
    for name, run in runs.items():
        model = run.run_config.model
        if model.model == "scrnn" and model.ablation == "none":
            by_reading.setdefault(model.spatial_weights, []).append(f"`{name}`")
    parts = []
    for reading, names in by_reading.items():
        who = " and ".join(names)
        if reading == "flatten":
            parts.append(
                f"{who} runs the spatial GRU under the kit's default `flatten` reading (config "
                "`spatial_weights`), under which the history in the co-attention map reaches "
                "the prediction (notebook 03, section 8); under the literal `left3x3` it could "
                "not, since only the last column of the spatial GRU's state is read"
            )
        else:
            literal = " literal" if reading == "left3x3" else ""
            parts.append(
                f"{who} runs the spatial GRU under the{literal} `{reading}` reading (config "
                "`spatial_weights`), under which, as notebook 03 (section 8) showed, the "
                "history in the co-attention map cannot reach the prediction: the columns "
                "never mix and only the last column of the spatial GRU's state is read, so "
                "the skeleton attention that section 8 below draws acts on its prediction only "
                "through the SA-GRU ($h_a$), not through the co-attention map"
            )
    return "; ".join(parts)


def _against_paper(result, horizons: Sequence[int]) -> str:
    """How a measured SC-RNN result stands against the paper's SC-RNN rows (Table 3 for
    the average, Table 4 per action), in one sentence of counts."""
    from ..evaluate import paper_tables

    tables = paper_tables()
    per_action = tables["table4"]["SC-RNN"]
    lower = total = 0
    for action, row in result.actions.items():
        paper = per_action.get(action)
        if paper:
            total += len(horizons)
            lower += sum(row[ms] < paper[str(ms)] for ms in horizons)
    avg = _below(result.average, {ms: tables["table3"]["SC-RNN"][str(ms)] for ms in horizons},
                horizons)  # fmt: skip
    return (
        f"the measured average row is lower than the paper's {_horizons_in_words(avg, horizons)}; "
        f"of the {total} entries per action (the {total // len(horizons)} actions in both "
        f"tables), {lower} are lower and {total - lower} higher"
    )


def _attention_in_words(alpha_skel, alpha_joint) -> str:
    """What the attention of one prediction shows: the observed frame each decoding step
    looks at most, and the share of the three joints consulted most (notebook 06)."""
    top = (alpha_skel.argmax(-1) + 1).tolist()  # [T'] the most-attended frame, 1-based
    common = max(set(top), key=top.count)
    n_frames = alpha_skel.shape[-1]
    columns = alpha_joint.sum(0)  # [K] the attention each joint receives
    share = float(columns.sort(descending=True).values[:3].sum() / columns.sum())
    uniform = 3 / (alpha_joint.shape[-1] - 1)
    return (
        f"the observed frame looked at most is frame {common} of 1..{n_frames} "
        f"({(n_frames - common) * 40} ms before the last) at {top.count(common)} of the "
        f"{len(top)} steps; the three joints consulted most take {share:.0%} of the joint "
        f"attention (if all were alike, three would take {uniform:.0%})"
    )


def _split_by_action(euler: dict, models: Sequence[str], bars: Sequence[str], ms: int) -> str:
    """Per action at horizon ``ms``: where both models are below both bars, where both
    bars are below both models, and where it is mixed (notebook 06's verdict)."""
    groups: dict[str, list[str]] = {"models": [], "bars": [], "mixed": []}
    for action in euler[models[0]].actions:
        m = [euler[name].actions[action][ms] for name in models]
        b = [euler[name].actions[action][ms] for name in bars]
        key = "models" if max(m) < min(b) else "bars" if max(b) < min(m) else "mixed"
        groups[key].append(action)
    said = {"models": "both models below both bars", "bars": "both bars below both models",
            "mixed": "neither"}  # fmt: skip
    parts = [f"{said[k]} on {', '.join(v)}" for k, v in groups.items() if v]
    return f"at {ms} ms, " + "; ".join(parts)
