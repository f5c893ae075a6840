"""Players: a plain call that draws and prints (``show_*``), and the same picture behind
widgets (``*_player``, ``*_explorer``) for a frame of a clip, the RBF weights and gram
matrices of the loss, both attentions of a decoding step, and the readings' sensitivity.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from data_tools.errors import DataError
from data_tools.kinematics import forward_kinematics
from data_tools.protocol import FRAME_MS
from data_tools.skeleton import JOINT_NAMES_32, joint_layout

from .common import _figure, _frames, _interactive
from .heatmaps import _paper17_labels, plot_joint_attention
from .lesson_pictures import _bar_weights, _paper17_check, plot_joint_weights, plot_matrix
from .skeletons import OBSERVED_COLOR, PREDICTED_COLOR, plot_pose


def show_frame(frames99, frame: int = 0, *, fps: float = 1000.0 / FRAME_MS):
    """Draw frame ``frame`` of ``frames99`` [T, 99] as a skeleton and print where the
    hands and feet are.

    The printed line gives the frame, its time (``fps``, 25 Hz for the data) and the
    positions in mm (H3.6M axes: x left, y up, z forward; hips at the origin) of the
    wrists and ankles, rounded to whole mm. It is what :func:`skeleton_player` shows
    for each position of its slider. Returns the Figure.
    """
    frames = _frames(frames99, "frames99", 2)
    if not 0 <= frame < len(frames):
        raise DataError(f"frame: expected 0..{len(frames) - 1}, got {frame}")
    pos = forward_kinematics(frames[frame])  # [32, 3]
    fig = _figure((3.4, 3.4))
    ax = fig.add_subplot(projection="3d")
    plot_pose(ax, frames[frame], axis_labels=False)
    ax.set_title(f"frame {frame}, {frame / fps:.2f} s", fontsize=10)
    parts = []
    for name in ("LeftHand", "RightHand", "LeftFoot", "RightFoot"):
        x, y, z = np.round(pos[JOINT_NAMES_32.index(name)]).astype(int)
        parts.append(f"{name} ({x}, {y}, {z})")
    print(f"frame {frame} of 0..{len(frames) - 1} ({frame / fps:.2f} s), mm: " + ", ".join(parts))
    return fig


def skeleton_player(frames99, *, fps: float = 1000.0 / FRAME_MS):
    """A frame slider (with a play button) over ``frames99`` [T, 99]: each position draws
    :func:`show_frame`. Needs a running notebook kernel to move; returns the widget."""
    import ipywidgets as widgets

    frames = _frames(frames99, "frames99", 2)
    slider = widgets.IntSlider(value=0, min=0, max=len(frames) - 1, description="frame")
    play = widgets.Play(value=0, min=0, max=len(frames) - 1, interval=int(1000 / fps))
    widgets.jslink((play, "value"), (slider, "value"))

    def render(frame: int) -> None:
        show_frame(frames, frame, fps=fps)

    return _interactive(render, {"frame": slider}, header=[play, slider])


def _one_sequence(frames) -> np.ndarray:
    a = np.asarray(frames, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] < 1:
        raise DataError(f"frames: expected one sequence of frames [T', D], got shape {a.shape}")
    return a


def show_rbf(frames, tau: float = 2.0, step: int | None = None):
    """The RBF weights of Eq. 26 and the weighted gram matrix of Eq. 24 for ``frames``.

    ``frames`` [T', D] is one ground-truth future; ``step`` is t' (1-based, default the
    last). Left: ``I_ij = exp(-||x_i - x_j||^2 / tau^2)``, T' x T'. Right:
    ``G(x_{t'})_ij = I_{i,t'} I_{j,t'} <x_i, x_j>``, t' x t'. Prints the weights
    ``I_{i,t'}`` of the frames i = 1..t' (two decimals): a small ``tau`` keeps only the
    frames next to t', a large one weighs them all alike. Returns the Figure.
    """
    import torch

    from ..losses import rbf_weights, weighted_gram_matrices

    x = torch.as_tensor(_one_sequence(frames))[None]  # [1, T', D]
    horizon = x.shape[1]
    step = horizon if step is None else int(step)
    if not 1 <= step <= horizon:
        raise DataError(f"step: expected t' in 1..{horizon}, got {step}")
    I = rbf_weights(x, tau)  # [1, T', T']
    G = weighted_gram_matrices(x, I)[0, step - 1, :step, :step]  # [t', t']
    fig = _figure((7.2, 3.0))
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    plot_matrix(I[0].numpy(), left, title=f"RBF weights I (Eq. 26), tau = {tau:g}",
                xlabel="frame j", ylabel="frame i", vmin=0.0, vmax=1.0)  # fmt: skip
    plot_matrix(G.numpy(), right, title=f"G(x_{step}) (Eq. 24)", xlabel="frame j",
                ylabel="frame i", cmap="magma")  # fmt: skip
    fig.tight_layout()
    weights = " ".join(f"{w:.2f}" for w in I[0, :step, step - 1].tolist())
    print(f"tau = {tau:g}, t' = {step}: I[i, {step}] for i = 1..{step}: {weights}")
    return fig


def rbf_explorer(frames):
    """Sliders for ``tau`` and ``t'`` over :func:`show_rbf` of ``frames`` [T', D].
    Needs a running notebook kernel to move; returns the widget."""
    import ipywidgets as widgets

    x = _one_sequence(frames)
    tau = widgets.FloatLogSlider(value=2.0, base=2, min=-2, max=3, step=0.25, description="tau")
    step = widgets.IntSlider(value=len(x), min=1, max=len(x), description="t'")

    def render(tau: float, step: int) -> None:
        show_rbf(x, tau, step)

    return _interactive(render, {"tau": tau, "step": step})


def _steps_and_joints(alpha_skel, alpha_joint) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(alpha_skel, dtype=np.float64)
    j = np.asarray(alpha_joint, dtype=np.float64)
    if a.ndim != 2 or j.ndim != 3 or j.shape[1] != j.shape[2] or len(a) != len(j):
        raise DataError(
            "alpha_skel [T', T] and alpha_joint [T', K, K] of one sample, the same T' "
            f"steps, expected; got {a.shape} and {j.shape}"
        )
    _paper17_check(j.shape[1], "alpha_joint")
    return a, j


def show_attention_step(alpha_skel, alpha_joint, step: int = 1, query: int = 0):
    """Both attentions of one decoding step of one sample, and a line about each.

    ``alpha_skel`` [T', T] and ``alpha_joint`` [T', 17, 17] as an
    :class:`~scrnn_lite.predictor.AttentionRecord` holds them for one sample; ``step`` is
    n (1-based), ``query`` the query joint k (0-based). Left: ``alpha^e_j`` over the
    observed frames; middle: the K x K joint attention of the step; right: row k of it on
    the skeleton. Prints the step's range of ``alpha^e`` (three significant digits) and
    the joints that joint k weighs most and least. Returns the Figure.
    """
    a, j = _steps_and_joints(alpha_skel, alpha_joint)
    if not 1 <= step <= len(a):
        raise DataError(f"step: expected n in 1..{len(a)}, got {step}")
    K = j.shape[1]
    if not 0 <= query < K:
        raise DataError(f"query: expected a 0-based joint 0..{K - 1}, got {query}")
    alpha, row = a[step - 1], j[step - 1, query]
    names = joint_layout("paper17").names
    others = [k for k in range(K) if k != query]
    most, least = max(others, key=lambda k: row[k]), min(others, key=lambda k: row[k])
    lo, hi = int(np.argmin(alpha)), int(np.argmax(alpha))
    print(
        f"step {step} of {len(a)}: alpha^e from {alpha[lo]:.3g} (frame {lo + 1}) to "
        f"{alpha[hi]:.3g} (frame {hi + 1}), uniform {1 / len(alpha):.3g}; joint {query + 1} "
        f"{names[query]} weighs {most + 1} {names[most]} most ({row[most]:.3g}) and "
        f"{least + 1} {names[least]} least ({row[least]:.3g}), uniform {1 / (K - 1):.3g}"
    )
    fig = _figure((13.5, 4.2))
    grid = fig.add_gridspec(1, 3, width_ratios=(1.2, 1.2, 1.0))
    _bar_weights(fig.add_subplot(grid[0]), alpha, (hi,), f"step {step}: skeleton attention")
    plot_joint_attention(j[step - 1], ax=fig.add_subplot(grid[1]))
    plot_joint_weights(row, query, fig.add_subplot(grid[2]), vmax=float(j[step - 1].max()),
                       title=f"row {query + 1} on the skeleton")  # fmt: skip
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.3, top=0.92, wspace=0.45)
    return fig


def attention_player(alpha_skel, alpha_joint):
    """A decoding-step slider and a query-joint menu over :func:`show_attention_step`.
    Needs a running notebook kernel to move; returns the widget."""
    import ipywidgets as widgets

    a, j = _steps_and_joints(alpha_skel, alpha_joint)
    step = widgets.IntSlider(value=1, min=1, max=len(a), description="step n")
    options = [(label, k) for k, label in enumerate(_paper17_labels(j.shape[1]))]
    query = widgets.Dropdown(options=options, value=0, description="query k")

    def render(step: int, query: int) -> None:
        show_attention_step(a, j, step, query)

    return _interactive(render, {"step": step, "query": query})


def _reading_arrays(results: Mapping, reading: str) -> tuple[np.ndarray, np.ndarray]:
    if reading not in results:
        raise DataError(f"reading: expected one of {list(results)}, got {reading!r}")
    r = results[reading]
    grad = np.asarray(r["column_grad"], dtype=np.float64)
    change = np.asarray(r["output_change"], dtype=np.float64)
    if grad.ndim != 1 or change.ndim != 2:
        raise DataError(
            f"results[{reading!r}]: expected column_grad [T+1] and output_change [T', d], "
            f"got {grad.shape} and {change.shape}"
        )
    return grad, change


def show_reading_sensitivity(results: Mapping, reading: str = "flatten"):
    """How far the observed columns of the co-attention map reach the prediction under
    one reading of the spatial GRU (reading notes, item 8).

    ``results[reading]`` holds ``column_grad`` [T+1], the size of the gradient of one
    prediction with respect to each column j of the co-attention contexts O (columns
    1..T observed, T+1 the current pose), and ``output_change`` [T', d], how much every
    predicted value moved when the skeleton attention was changed (so that only the
    observed columns of O could carry the change). Left: the gradient per column, the
    last one red; right: the change per step and value, on one colour scale for all
    readings. Prints the observed columns' share of the gradient and the largest change
    ("exactly 0" when nothing moved, bit for bit). Returns the Figure.
    """
    grad, change = _reading_arrays(results, reading)
    share = grad[:-1].sum() / grad.sum() if grad.sum() > 0 else 0.0
    biggest = float(np.abs(change).max())
    moved = "exactly 0 (bit for bit the same)" if biggest == 0.0 else f"{biggest:.3g}"
    print(f"{reading}: the observed columns carry {share:.1%} of the gradient; the "
          f"prediction moves by {moved}")  # fmt: skip
    top = max(float(np.abs(np.asarray(r["output_change"])).max()) for r in results.values())
    fig = _figure((11.0, 3.2))
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    n = len(grad)
    left.bar(np.arange(1, n + 1), grad, width=0.85,
             color=[OBSERVED_COLOR] * (n - 1) + [PREDICTED_COLOR])  # fmt: skip
    left.set_xlim(0.5, n + 0.5)
    left.set_xlabel("column j of O (1..T observed, T+1 the current pose)")
    left.set_ylabel("|gradient|")
    left.set_title(f"{reading}: what reaches the prediction", fontsize=10)
    plot_matrix(np.abs(change), right, title="|change of the prediction|", xlabel="value",
                ylabel="decoding step n", cmap="magma", vmin=0.0, vmax=max(top, 1e-12))  # fmt: skip
    fig.tight_layout()
    return fig


def reading_explorer(results: Mapping):
    """A menu over the readings of :func:`show_reading_sensitivity`. Needs a running
    notebook kernel to move; returns the widget."""
    import ipywidgets as widgets

    menu = widgets.Dropdown(options=list(results), value=next(iter(results)),
                            description="reading")  # fmt: skip

    def render(reading: str) -> None:
        show_reading_sensitivity(results, reading)

    return _interactive(render, {"reading": menu})
