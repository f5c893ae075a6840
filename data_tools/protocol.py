"""The evaluation protocol of the paper's tables (SRNN / Martinez et al. 2017).

For each action of the test subject: eight seeded windows ("srnn8"; "srnn256" draws
256), 50 observed and 100 future frames at 25 Hz; predictions and ground truth go to
Euler angles, values 0-5 are zeroed, the values that move in the window's ground truth
are kept, and the error of a future frame is the Euclidean norm over them. The score at
h ms is the mean over windows of the error at future frame ``h / 40 - 1`` (one frame,
not a running mean). MPJPE through forward kinematics is a second metric (mm).

A *predictor* is any callable ``predictor(observed, horizon) -> predicted`` on raw
99-d frames: ``observed`` [W, 50, 99], ``predicted`` [W, horizon, 99] (numpy). The
protocol never knows which model it holds; one whose ``takes_action`` is true (a model
trained with the action's one-hot) is called ``predictor(observed, horizon, action=name)``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from .errors import DataError
from .h36m import ACTIONS, H36MDataset
from .kinematics import forward_kinematics, mpjpe
from .rotations import expmap_to_euler

SEED = 1234567890
N_OBSERVED = 50  # 2 s at 25 Hz
N_FUTURE = 100  # 4 s of ground truth per window
FRAME_MS = 40  # one 25 Hz step
HORIZONS_MS = (80, 160, 320, 400, 560, 640, 720, 1000)
SHORT_TERM_MS = (80, 160, 320, 400)
LONG_TERM_MS = (560, 640, 720, 1000)
WINDOW_SETS = {"srnn8": 8, "srnn256": 256}
KEEP_STD = 1e-4

Predictor = Callable[[np.ndarray, int], np.ndarray]


def horizon_index(ms: int) -> int:
    """0-based future frame of a horizon: 80 ms -> 1, 400 ms -> 9, 1000 ms -> 24."""
    if ms % FRAME_MS or ms < FRAME_MS:
        raise DataError(f"horizon {ms} ms is not a multiple of {FRAME_MS} ms (25 Hz)")
    return ms // FRAME_MS - 1


def at_horizons(curve: np.ndarray, horizons_ms: Iterable[int]) -> dict[int, float]:
    """The values of a per-frame error curve [F] at the horizons: ``{ms: curve[ms / 40 - 1]}``.

    One frame per horizon, not a mean over the frames up to it (reading notes, "Error,
    averaging, horizons")."""
    return {ms: float(curve[horizon_index(ms)]) for ms in horizons_ms}


def frames_for(horizons_ms: Iterable[int]) -> int:
    """Number of future frames a predictor must produce to reach every horizon."""
    return max(horizon_index(ms) for ms in horizons_ms) + 1


def window_starts(lengths: tuple[int, int], n_windows: int = 8) -> list[tuple[int, int]]:
    """The seeded windows of one action: ``(sub, first observed frame)`` in draw order.

    A fresh legacy ``RandomState(1234567890)`` draws ``randint(16, T - 150)``
    alternating sub-sequence 1, 2, 1, 2, ... (``T`` its 25 Hz length; upper bound
    excluded). The numpy ``Generator`` API would draw other numbers: this generator is
    part of the protocol.
    """
    rng = np.random.RandomState(SEED)
    starts = []
    for k in range(n_windows):
        sub = k % 2 + 1
        high = lengths[sub - 1] - N_OBSERVED - N_FUTURE
        if high <= 16:
            raise DataError(
                f"sub-sequence {sub} has {lengths[sub - 1]} frames at 25 Hz; a protocol "
                f"window needs more than {16 + N_OBSERVED + N_FUTURE}"
            )
        starts.append((sub, int(rng.randint(16, high))))
    return starts


@dataclass
class ActionWindows:
    """The protocol windows of one action: observed [W, 50, 99], future [W, 100, 99]."""

    action: str
    starts: list[tuple[int, int]]
    observed: np.ndarray
    future: np.ndarray


@dataclass
class ProtocolWindows:
    """All windows of one subject: scored actions and the reason for each unscored one."""

    subject: int
    windows: str
    actions: dict[str, ActionWindows]
    unscored: dict[str, str]


def load_windows(
    dataset: H36MDataset,
    subject: int = 5,
    actions: Iterable[str] | None = None,
    windows: str = "srnn8",
) -> ProtocolWindows:
    """Cut the seeded windows of ``subject`` for every action.

    By default the actions are those of the 15 that the dataset holds for any subject, so
    an action recorded for other subjects but missing for ``subject`` is reported
    unscored (with the reason), while a synthetic set's absent actions are not listed.
    """
    if windows not in WINDOW_SETS:
        raise DataError(f"unknown windows {windows!r}; choose one of {tuple(WINDOW_SETS)}")
    if subject not in dataset.subjects:
        raise DataError(
            f"{dataset.root}: no folder S{subject} (subjects present: {dataset.subjects})"
        )
    if actions is None:
        present = set(dataset.actions())
        actions = [a for a in ACTIONS if a in present]
    actions = list(actions)
    known = set(ACTIONS) | set(dataset.actions())
    unknown = [a for a in actions if a not in known]
    if unknown:
        raise DataError(
            f"unknown action(s) {unknown}; the actions are {list(ACTIONS)} (this dataset "
            f"holds {dataset.actions()})"
        )
    scored, unscored = {}, {}
    for action in actions:
        missing = [
            f"S{subject}/{action}_{k}" for k in (1, 2) if not dataset.has(subject, action, k)
        ]
        if missing:
            unscored[action] = (
                f"missing {', '.join(missing)}; the seeded draws need both sub-sequences"
            )
            continue
        seqs = {k: dataset.load(subject, action, k) for k in (1, 2)}
        try:
            starts = window_starts((len(seqs[1]), len(seqs[2])), WINDOW_SETS[windows])
        except DataError as e:
            unscored[action] = str(e)
            continue
        cuts = np.stack([seqs[sub][s : s + N_OBSERVED + N_FUTURE] for sub, s in starts])
        scored[action] = ActionWindows(action, starts, cuts[:, :N_OBSERVED], cuts[:, N_OBSERVED:])
    return ProtocolWindows(subject, windows, scored, unscored)


# --- the two metrics -----------------------------------------------------------------


def to_euler(frames: np.ndarray) -> np.ndarray:
    """99-d expmap frames -> the protocol's Euler form: every triple (root included)
    to Euler angles, then values 0-5 set to zero. [..., 99] -> [..., 99]."""
    frames = np.asarray(frames, dtype=np.float64)
    triples = frames[..., 3:].reshape(*frames.shape[:-1], 32, 3)
    euler = expmap_to_euler(triples).reshape(*frames.shape[:-1], 96)
    out = np.concatenate([np.zeros((*frames.shape[:-1], 3)), euler], -1)
    out[..., 3:6] = 0.0
    return out


def euler_errors(predicted: np.ndarray, future: np.ndarray) -> np.ndarray:
    """Euler-angle error of each predicted frame of each window: [W, F].

    ``future`` is the whole ground truth [W, 100, 99]: the kept values (std > 1e-4 over
    all 100 frames, on the ground truth, never the prediction) depend on it.
    """
    n = predicted.shape[1]
    truth = to_euler(future)  # [W, 100, 99]
    keep = truth.std(1) > KEEP_STD  # [W, 99]
    diff = (to_euler(predicted) - truth[:, :n]) * keep[:, None, :]
    return np.sqrt((diff**2).sum(-1))


def mpjpe_errors(predicted: np.ndarray, future: np.ndarray) -> np.ndarray:
    """MPJPE (mm) of each predicted frame of each window, root at the origin: [W, F]."""
    n = predicted.shape[1]
    return mpjpe(forward_kinematics(predicted), forward_kinematics(future[:, :n]))


METRICS = {"euler": euler_errors, "mpjpe_mm": mpjpe_errors}


def zero_velocity(observed: np.ndarray, horizon: int) -> np.ndarray:
    """The zero-velocity predictor: every future frame equals the last observed frame."""
    return np.repeat(observed[:, -1:], horizon, axis=1)


zero_velocity.name = "zero-velocity"  # the row name tables give it

DAMPING = 0.5


def damped_velocity(observed: np.ndarray, horizon: int, damping: float = DAMPING) -> np.ndarray:
    """Damped velocity: ``x_n = x_{n-1} + damping^n (x_T - x_{T-1})``, ``x_0 = x_T``.

    A parameter-free bar one step above zero-velocity: the pose goes on in the direction
    it was moving, slowing down, and stops after ``damping / (1 - damping)`` last steps.
    """
    observed = np.asarray(observed, dtype=np.float64)
    v = observed[:, -1] - observed[:, -2]  # [W, 99]
    reach = np.cumsum(damping ** np.arange(1, horizon + 1))  # [horizon]
    return observed[:, -1:] + reach[None, :, None] * v[:, None]


damped_velocity.name = "damped velocity"


# --- results -------------------------------------------------------------------------


@dataclass
class ProtocolResult:
    """Scores of one predictor on one subject, per action and horizon, for one metric.

    ``curves`` holds the mean error of every predicted frame (for plots); ``actions``
    and ``average`` the values at ``horizons_ms``.
    """

    subject: int
    windows: str
    metric: str
    horizons_ms: tuple[int, ...]
    actions: dict[str, dict[int, float]]
    starts: dict[str, list[tuple[int, int]]]
    unscored: dict[str, str]
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = ""

    @property
    def average(self) -> dict[int, float]:
        """Plain mean over the scored actions at each horizon."""
        if not self.actions:
            return {}
        return {
            ms: float(np.mean([v[ms] for v in self.actions.values()])) for ms in self.horizons_ms
        }

    def to_json(self) -> dict:
        """The JSON layout of the kit (and of ``expected/``): string horizon keys."""
        out = {
            "subject": self.subject,
            "windows": self.windows,
            "metric": self.metric,
            "horizons_ms": list(self.horizons_ms),
            "actions": {a: {str(ms): v for ms, v in r.items()} for a, r in self.actions.items()},
            "average": {str(ms): v for ms, v in self.average.items()},
            "starts": {a: [list(p) for p in s] for a, s in self.starts.items()},
            "unscored": dict(self.unscored),
        }
        if self.name:
            out["model"] = self.name
        return out

    def to_markdown(self, digits: int | None = None) -> str:
        """The paper's layout: one row per action (Table 4) and the average (Table 3)."""
        digits = digits if digits is not None else (2 if self.metric == "euler" else 1)
        return results_table({self.name or "model": self}, digits=digits)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["model", "subject", "windows", "metric", "action", *self.horizons_ms])
        rows = list(self.actions.items()) + [("average", self.average)]
        for action, r in rows:
            w.writerow(
                [self.name, self.subject, self.windows, self.metric, action]
                + [f"{r[ms]:.6f}" for ms in self.horizons_ms]
            )
        return buf.getvalue()

    def save_json(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.to_json(), f, indent=1)


def predict(predictor: Predictor, observed: np.ndarray, horizon: int, action: str):
    """``predictor(observed, horizon)``, with ``action=`` the windows' action for a
    predictor that reads it (``takes_action``: a model trained with the action's one-hot,
    or one model per action)."""
    if getattr(predictor, "takes_action", False):
        return predictor(observed, horizon, action=action)
    return predictor(observed, horizon)


def score(
    predictor: Predictor,
    windows: ProtocolWindows,
    horizons_ms: Iterable[int] = HORIZONS_MS,
    metrics: Iterable[str] = ("euler", "mpjpe_mm"),
    name: str = "",
) -> dict[str, ProtocolResult]:
    """Run ``predictor`` on every scored action's windows and score each metric."""
    horizons_ms = tuple(horizons_ms)
    n = frames_for(horizons_ms)
    metrics = list(metrics)
    for m in metrics:
        if m not in METRICS:
            raise DataError(f"unknown metric {m!r}; choose from {tuple(METRICS)}")
    results = {
        m: ProtocolResult(
            windows.subject,
            windows.windows,
            m,
            horizons_ms,
            {},
            {},
            dict(windows.unscored),
            name=name,
        )
        for m in metrics
    }
    for action, aw in windows.actions.items():
        predicted = np.asarray(predict(predictor, aw.observed, n, action), dtype=np.float64)
        if predicted.shape != (len(aw.observed), n, aw.observed.shape[-1]):
            raise DataError(
                f"predictor returned shape {predicted.shape} for {action}; expected "
                f"{(len(aw.observed), n, aw.observed.shape[-1])}"
            )
        for m in metrics:
            curve = METRICS[m](predicted, aw.future).mean(0)  # [n]
            r = results[m]
            r.curves[action] = curve
            r.actions[action] = at_horizons(curve, horizons_ms)
            r.starts[action] = list(aw.starts)
    return results


def results_table(
    results: dict[str, ProtocolResult],
    digits: int = 2,
    actions: Iterable[str] | None = None,
    average: bool = True,
) -> str:
    """Markdown table in the paper's layout for several predictors side by side.

    Rows: for each action, one row per predictor (Table 4), then the average rows
    (Table 3); columns: the horizons, split into short and long term when both occur.
    """
    first = next(iter(results.values()))
    horizons = first.horizons_ms
    all_actions = [a for a in ACTIONS if any(a in r.actions for r in results.values())]
    all_actions += sorted({a for r in results.values() for a in r.actions} - set(all_actions))
    actions = all_actions if actions is None else list(actions)
    unit = " (rad)" if first.metric == "euler" else " (mm)"
    head = "| action | method | " + " | ".join(f"{ms}ms" for ms in horizons) + " |"
    rule = "|---|---|" + "---:|" * len(horizons)
    lines = [
        f"Subject {first.subject}, windows {first.windows}, metric {first.metric}{unit}",
        "",
        head,
        rule,
    ]

    def fmt(v):
        return "-" if v is None else f"{v:.{digits}f}"

    for a in actions:
        for name, r in results.items():
            vals = r.actions.get(a)
            cells = [fmt(vals[ms]) if vals else "-" for ms in horizons]
            lines.append(f"| {a} | {name} | " + " | ".join(cells) + " |")
    if average:
        for name, r in results.items():
            avg = r.average
            n_act = len(r.actions)
            cells = [fmt(avg.get(ms)) for ms in horizons]
            lines.append(f"| **average ({n_act})** | {name} | " + " | ".join(cells) + " |")
    unscored = {a: why for r in results.values() for a, why in r.unscored.items()}
    if unscored:
        lines.append("")
        lines += [f"unscored: {a}: {why}" for a, why in unscored.items()]
    return "\n".join(lines)
