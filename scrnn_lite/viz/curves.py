"""Curves: the training loss and the validation error against the step, several runs on one
axes, and the error against prediction time, each with a printing ``show_*`` and a widget
(``*_explorer``) over it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from data_tools.errors import DataError
from data_tools.protocol import FRAME_MS, HORIZONS_MS

from .common import _figure, _interactive, _new_axes


def _points(rows: Sequence[Mapping], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(step, value) of the rows that carry ``key`` with a finite value."""
    pts = []
    for i, row in enumerate(rows):
        v = row.get(key)
        if v is None:
            continue
        if "step" not in row:
            raise DataError(f"log row {i}: has {key!r} but no 'step'")
        if np.isfinite(float(v)):
            pts.append((float(row["step"]), float(v)))
    a = np.array(pts, dtype=np.float64).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def plot_loss_curves(log_rows: Sequence[Mapping], ax=None, *,
                     baseline: tuple[str, float] | None = None):  # fmt: skip
    """Training loss vs step (log scale, left axis) and validation error (right axis).

    ``log_rows``: dicts with "step" and "loss" (training rows) and/or "val_error"
    (validation rows only); other keys are ignored. ``baseline``: ``(label, error)``, a
    validation error to beat (zero velocity's, say), drawn as a dashed level on the
    validation axis with its own legend entry. How to read it: the loss should fall
    roughly linearly on the log axis and flatten; a validation error that turns up while
    the loss keeps falling is overfitting. The two axes have separate scales: compare
    shapes, not heights. Returns the loss axes; the validation axes (a twin sharing x) is
    ``ax.figure.axes[-1]`` when any validation row is present.
    """
    steps, loss = _points(log_rows, "loss")
    v_steps, val = _points(log_rows, "val_error")
    if not len(steps) and not len(v_steps):
        raise DataError("log_rows: no row has a 'loss' or a 'val_error'")
    if baseline is not None and not len(v_steps):
        raise DataError("baseline: a validation level needs validation rows ('val_error')")
    ax = ax if ax is not None else _new_axes((6.0, 3.5))
    handles = []
    if len(steps):
        handles += ax.plot(steps, loss, color="C0", lw=1.2, label="training loss")
        if np.all(loss > 0):
            ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss", color="C0")
    if len(v_steps):
        ax_val = ax.twinx()
        handles += ax_val.plot(
            v_steps, val, color="C3", marker="o", ms=3, lw=1.2, label="validation error"
        )
        ax_val.set_ylabel("validation error", color="C3")
        if baseline is not None:
            label, level = baseline
            handles.append(ax_val.axhline(float(level), color="C3", ls="--", lw=1,
                                          label=f"{label} (validation)"))  # fmt: skip
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title("training")
    return ax


def plot_training_runs(runs: Mapping[str, Sequence[Mapping]], selected: str | None = None,
                       ax=None):  # fmt: skip
    """The training loss against the step of several runs on one axes (log scale).

    ``runs``: a label -> the run's log rows (as for :func:`plot_loss_curves`: rows with
    "step" and "loss"; others are ignored). The ``selected`` run (default: the first) is
    drawn bold in colour and named in the legend, the others thin and grey behind it, each
    named in grey at its last point, so that one run can be read against the rest.
    Returns the axes.
    """
    if not runs:
        raise DataError("runs: no run to plot")
    selected = next(iter(runs)) if selected is None else selected
    if selected not in runs:
        raise DataError(f"selected: {selected!r} is not one of the runs {list(runs)}")
    ax = ax if ax is not None else _new_axes((6.0, 3.5))
    positive, last_step = True, 0.0
    for label, rows in runs.items():
        steps, loss = _points(rows, "loss")
        if not len(steps):
            raise DataError(f"runs[{label!r}]: no row has a 'loss'")
        positive = positive and bool(np.all(loss > 0))
        if label == selected:
            ax.plot(steps, loss, color="C0", lw=2.0, zorder=3, label=str(label))
        else:
            ax.plot(steps, loss, color="0.7", lw=0.8, zorder=2)
            ax.annotate(str(label), (steps[-1], loss[-1]), xytext=(3, 0), fontsize=7,
                        textcoords="offset points", color="0.45", va="center")  # fmt: skip
        last_step = max(last_step, steps[-1])
    if positive:
        ax.set_yscale("log")
    ax.set_xlim(right=last_step * 1.4)  # room for the names at the right ends
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.legend(loc="upper left", fontsize=8)
    return ax


def _loss_summary(label: str, rows: Sequence[Mapping]) -> str:
    steps, loss = _points(rows, "loss")
    low = int(np.argmin(loss))
    return (
        f"{label}: training loss {loss[0]:.3f} at step {steps[0]:.0f}, {loss[-1]:.3f} at step "
        f"{steps[-1]:.0f} (lowest {loss[low]:.3f}, step {steps[low]:.0f})"
    )


def show_training_runs(runs: Mapping[str, Sequence[Mapping]], selected: str | None = None,
                       *, title: str = "training runs"):  # fmt: skip
    """:func:`plot_training_runs` in a figure of its own, and one printed line for the
    ``selected`` run: its first and last training loss and its lowest (three decimals).
    What :func:`training_runs_explorer` shows for each position of its slider. Returns
    the Figure."""
    fig = _figure((6.0, 3.3))
    ax = fig.add_subplot()
    plot_training_runs(runs, selected, ax)
    ax.set_title(title)
    fig.tight_layout()
    selected = next(iter(runs)) if selected is None else selected
    print(_loss_summary(str(selected), runs[selected]))
    return fig


def training_runs_explorer(runs: Mapping[str, Sequence[Mapping]], *, description: str = "run",
                           title: str = "training runs"):  # fmt: skip
    """A slider over the labels of ``runs`` (in their order) that redraws
    :func:`show_training_runs` with that run selected. Needs a running notebook kernel to
    move; returns the widget."""
    import ipywidgets as widgets

    if not runs:
        raise DataError("runs: no run to plot")
    slider = widgets.SelectionSlider(options=list(runs), value=next(iter(runs)),
                                     description=description)  # fmt: skip

    def render(selected: str) -> None:
        show_training_runs(runs, selected, title=title)

    return _interactive(render, {"selected": slider})


_METRIC_LABELS = {"euler": "Euler-angle error (rad)", "mpjpe_mm": "MPJPE (mm)"}


def plot_error_curves(results: Mapping, ax=None, horizons_ms=None):
    """Error vs prediction time, averaged over actions, one line per model.

    ``results``: name -> :class:`data_tools.protocol.ProtocolResult` (one metric for
    all). The curve of a model is the plain mean over its scored actions of
    ``curves[action]`` (mean error per future frame); future frame i sits at
    ``40 (i + 1)`` ms. Markers sit at ``horizons_ms`` (the result's horizons, the
    paper's 80 ... 1000 ms, by default): the values of Table 3. A result without
    curves (read back from JSON) is drawn through its ``average`` at the horizons
    only. How to read it: lower is better; lines that cross mean one model wins short
    term and the other long term. Returns the axes.
    """
    if not results:
        raise DataError("results: no model to plot")
    metrics = {r.metric for r in results.values()}
    if len(metrics) > 1:
        raise DataError(f"results: mixed metrics {sorted(metrics)}; plot one metric at a time")
    ax = ax if ax is not None else _new_axes((6.0, 4.0))
    all_h = set()
    for name, r in results.items():
        horizons = tuple(horizons_ms if horizons_ms is not None else r.horizons_ms or HORIZONS_MS)
        curves = [np.asarray(r.curves[a], dtype=np.float64) for a in r.actions if a in r.curves]
        if curves:
            n = min(len(c) for c in curves)
            mean = np.mean([c[:n] for c in curves], axis=0)  # [n] over actions
            ms = FRAME_MS * np.arange(1, n + 1)  # [n]: 40, 80, ...
            marks = [int(h // FRAME_MS - 1) for h in horizons if FRAME_MS <= h <= FRAME_MS * n]
            ax.plot(ms, mean, marker="o", ms=4, markevery=marks, lw=1.5, label=name)
            all_h.update(int(ms[i]) for i in marks)
        else:
            avg = r.average
            hs = [h for h in horizons if h in avg]
            ax.plot(hs, [avg[h] for h in hs], marker="o", ms=4, lw=1.5, label=name)
            all_h.update(hs)
    if all_h:
        ax.set_xticks(sorted(all_h))
        ax.tick_params(axis="x", labelrotation=45)
    ax.set_xlabel("prediction time (ms)")
    ax.set_ylabel(_METRIC_LABELS.get(next(iter(metrics)), next(iter(metrics))))
    ax.set_title("error vs time, mean over actions")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


MEAN_OVER_ACTIONS = "mean over actions"
_METRIC_UNITS = {"euler": ("Euler-angle error (rad)", 3), "mpjpe_mm": ("MPJPE (mm)", 1)}


def _one_action(result, action: str):
    """``result`` (a ProtocolResult) restricted to ``action``, or a DataError naming them."""
    from dataclasses import replace

    if action not in result.actions:
        raise DataError(f"action {action!r}: not scored; scored: {list(result.actions)}")
    curves = {action: result.curves[action]} if action in result.curves else {}
    return replace(result, actions={action: result.actions[action]}, curves=curves)


def show_error_curves(
    results: Mapping,
    action: str | None = None,
    metric: str = "euler",
    *,
    trained_ms: int | None = None,
):
    """Error against prediction time for one action (or the mean over actions), one line
    per model, and the values at the horizons printed.

    ``results``: row name -> what :func:`scrnn_lite.evaluate.evaluate` returns (metric ->
    :class:`data_tools.protocol.ProtocolResult`), all on the same windows. ``action``
    None (or "mean over actions") draws the plain mean over the scored actions, the
    average row of the tables. ``trained_ms`` draws a dashed line at the horizon the
    models were trained to reach: to its right they roll out further than in training.
    Printed: one line per model, its values at the result's horizons (3 decimals in rad,
    1 in mm); the y axis names the metric with its unit. It is what
    :func:`error_curve_explorer` shows for each choice. Returns the Figure.
    """
    if not results:
        raise DataError("results: no model to show")
    for name, by_metric in results.items():
        if metric not in by_metric:
            raise DataError(f"results[{name!r}]: no metric {metric!r}; has {list(by_metric)}")
    chosen = {name: by_metric[metric] for name, by_metric in results.items()}
    mean = action in (None, MEAN_OVER_ACTIONS)
    if not mean:
        chosen = {name: _one_action(r, action) for name, r in chosen.items()}
    fig = _figure((6.0, 3.6))
    ax = plot_error_curves(chosen, ax=fig.add_subplot())
    first = next(iter(chosen.values()))
    where = f"mean over {len(first.actions)} actions" if mean else action
    ax.set_title(f"{where}: error vs time")
    if trained_ms is not None:
        ax.axvline(trained_ms, color="0.5", ls="--", lw=1.0)
        ax.text(trained_ms, 0.02, " trained up to here", transform=ax.get_xaxis_transform(),
                fontsize=7, color="0.4")  # fmt: skip
    label, digits = _METRIC_UNITS.get(metric, (metric, 3))
    ax.set_ylabel(label)  # with its unit
    print(f"{where}, {label} at " + ", ".join(map(str, first.horizons_ms)) + " ms:")
    width = max(len(n) for n in chosen)
    for name, r in chosen.items():
        avg = r.average
        print(f"  {name:<{width}} " + " ".join(f"{avg[ms]:.{digits}f}" for ms in r.horizons_ms))
    return fig


def error_curve_explorer(results: Mapping, *, trained_ms: int | None = None):
    """Two dropdowns, the action (or the mean over actions) and the metric, over
    :func:`show_error_curves` of ``results`` (row name -> metric -> ProtocolResult).
    Needs a running notebook kernel to move; returns the widget."""
    import ipywidgets as widgets

    if not results:
        raise DataError("results: no model to show")
    first = next(iter(results.values()))
    metric_names = {"euler": "Euler angles", "mpjpe_mm": "MPJPE"}
    metrics = [(metric_names.get(m, m), m) for m in first]
    actions = [MEAN_OVER_ACTIONS, *next(iter(first.values())).actions]
    action = widgets.Dropdown(options=actions, value=MEAN_OVER_ACTIONS, description="action")
    metric = widgets.Dropdown(options=metrics, value=metrics[0][1], description="metric")

    def render(action: str, metric: str) -> None:
        show_error_curves(results, action, metric, trained_ms=trained_ms)

    return _interactive(render, {"action": action, "metric": metric})
