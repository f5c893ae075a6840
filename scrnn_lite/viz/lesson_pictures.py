"""The lessons' diagrams: a joint order drawn on the paper's 17 joints, weights on the
joints and on the observed frames, a matrix with the paper's 1-based indices, the
protocol's windows.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from data_tools.errors import DataError
from data_tools.kinematics import forward_kinematics
from data_tools.skeleton import FRAME_DIM, joint_layout

from .common import _figure, _frames, _matrix, _new_axes
from .skeletons import OBSERVED_COLOR, PREDICTED_COLOR, plot_pose

# A pose for diagrams: upright, arms out sideways, legs a little apart. The clavicles turn
# down past the horizontal and the upper arms back up, so that the shoulders sit below
# the neck and the numbers do not crowd. Front view: the body's left (+x) is on the
# viewer's right, y is up.
_DIAGRAM_JOINT_ROTATIONS = {16: (0.0, 0.0, 2.2), 24: (0.0, 0.0, -2.2),
                            17: (0.0, 0.0, -0.6), 25: (0.0, 0.0, 0.6),
                            1: (0.0, 0.0, 0.12), 6: (0.0, 0.0, -0.12)}  # fmt: skip
STEP_CMAP = "viridis"  # walk steps, first to last
NON_BONE_COLOR = "#d62728"  # a step of a walk that is not a bone


def diagram_positions() -> np.ndarray:
    """Front-view positions (x, y) in mm of the paper's 17 joints, for diagrams: [17, 2].

    The joints of a spread pose through forward kinematics (arms out sideways and a
    little down, legs a little apart), seen from the front: x is the body's left (the
    viewer's right), y is up. One change for legibility: the Spine (paper joint 8) sits
    0.1 mm above the Hips in the skeleton, so a diagram draws it halfway between the
    Hips and the thorax.
    """
    frame = np.zeros(FRAME_DIM)
    for j, r in _DIAGRAM_JOINT_ROTATIONS.items():
        frame[3 + 3 * j : 6 + 3 * j] = r
    layout = joint_layout("paper17")
    xy = forward_kinematics(frame)[list(layout.joints_32), :2]  # [17, 2]
    xy[7] = (xy[0] + xy[8]) / 2  # Spine between Hips (1) and Spine1 (9)
    return xy


def plot_joint_order(order: Sequence[int], ax=None, *, title: str | None = None):
    """A joint order of Fig. 4 drawn on the paper's 17 joints (front view).

    ``order``: 0-based paper joints, as :func:`data_tools.skeleton.joint_order` returns.
    How to read it: grey lines are the bones of the 17-joint tree, numbers the paper's
    joints (1-based, as in Fig. 4). Each step of the walk is a curved arrow coloured from
    dark (first step) to yellow (last); an arrow out along a bone and the one back curve
    to opposite sides, so both show. A step that is not a bone is red and dashed; a step
    that stays on a joint is a red ring around it. Returns the axes; its patches are the
    arrows in walk order (rings excluded).
    """
    from matplotlib import colormaps
    from matplotlib.patches import FancyArrowPatch

    from data_tools.skeleton import non_bone_steps

    layout = joint_layout("paper17")
    order = [int(k) for k in order]
    if not order or min(order) < 0 or max(order) >= layout.n_joints:
        raise DataError(f"order: expected 0-based joints 0..16 of the paper's 17, got {order}")
    xy = diagram_positions()
    ax = ax if ax is not None else _new_axes((3.4, 4.0))
    for k, p in enumerate(layout.parents):
        if p >= 0:
            ax.plot(*xy[[p, k]].T, color="0.8", lw=5, solid_capstyle="round", zorder=1)
    bad = set(non_bone_steps(tuple(order), layout.parents))
    cmap = colormaps[STEP_CMAP]
    n_steps = max(len(order) - 1, 1)
    for s, (a, b) in enumerate(zip(order[:-1], order[1:])):
        if a == b:
            ax.plot(*xy[a], "o", ms=18, mfc="none", mec=NON_BONE_COLOR, mew=2, zorder=4)
            continue
        ax.add_patch(
            FancyArrowPatch(
                xy[a], xy[b], arrowstyle="-|>", mutation_scale=10, shrinkA=7, shrinkB=7,
                connectionstyle="arc3,rad=0.25", lw=1.6, zorder=3,
                color=NON_BONE_COLOR if s in bad else cmap(s / n_steps),
                linestyle="--" if s in bad else "-",
            )
        )  # fmt: skip
    ax.scatter(*xy.T, s=110, color="white", edgecolor="0.3", zorder=5)
    for k, (x, y) in enumerate(xy):
        ax.text(x, y, str(k + 1), ha="center", va="center", fontsize=7, zorder=6)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title(title if title is not None else f"{len(order)} joints visited", fontsize=10)
    return ax


def _paper17_check(k: int, what: str) -> None:
    if k != joint_layout("paper17").n_joints:
        raise DataError(f"{what}: the skeleton diagram has the paper's 17 joints, got K = {k}")


def plot_joint_weights(
    weights, query: int | None = None, ax=None, *, title: str | None = None,
    vmax: float | None = None, colorbar: bool = True,
):  # fmt: skip
    """One weight per joint drawn on the paper's 17 joints (front view), e.g. the joint
    attention ``alpha_kl`` of one query joint k (a row of Eq. 14).

    ``weights`` [17]; ``query`` (0-based) is the query joint k: drawn as a white disc with
    a thick black ring, its own weight not shown (``alpha_kk`` is not a weight). How to
    read it: every other joint is a disc whose colour (and size) is its weight, on one
    scale from 0 to ``vmax`` (default the largest weight shown); grey lines are the bones,
    numbers the paper's joints (1-based). Returns the axes; ``ax.collections[0]`` holds
    the weights as a masked array (the query masked).
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1:
        raise DataError(f"weights: expected one weight per joint [17], got shape {w.shape}")
    _paper17_check(len(w), "weights")
    if query is not None and not 0 <= query < len(w):
        raise DataError(f"query: expected a 0-based joint 0..{len(w) - 1}, got {query}")
    layout = joint_layout("paper17")
    xy = diagram_positions()
    ax = ax if ax is not None else _new_axes((3.4, 4.0))
    for k, p in enumerate(layout.parents):
        if p >= 0:
            ax.plot(*xy[[p, k]].T, color="0.85", lw=5, solid_capstyle="round", zorder=1)
    mask = np.zeros(len(w), dtype=bool)
    if query is not None:
        mask[query] = True
    shown = np.where(mask, np.nan, w)  # the query's own weight is no weight
    top = float(vmax) if vmax is not None else float(np.nanmax(shown))
    sizes = 60 + 340 * np.clip(np.where(mask, 0.0, w) / max(top, 1e-12), 0.0, 1.0)
    dots = ax.scatter(*xy.T, s=sizes, c=shown, cmap="viridis", vmin=0.0, vmax=top,
                      edgecolor="0.3", zorder=3)  # fmt: skip
    if query is not None:
        ax.scatter(*xy[query], s=260, color="white", edgecolor="black", linewidth=3, zorder=4)
    for k, (x, y) in enumerate(xy):
        ax.text(x, y, str(k + 1), ha="center", va="center", fontsize=7, zorder=5,
                color="white" if not mask[k] and w[k] < 0.45 * top else "black")  # fmt: skip
    if colorbar:
        ax.figure.colorbar(dots, ax=ax, shrink=0.7, label="weight")
    ax.margins(0.12)
    ax.set_aspect("equal")
    ax.set_axis_off()
    default = f"weights of the joints for query joint {query + 1}" if query is not None else ""
    ax.set_title(title if title is not None else default, fontsize=10)
    return ax


def _bar_weights(ax, alpha: np.ndarray, highlight=(), title: str = "") -> None:
    """Skeleton-attention weights of one step as bars over frames 1..T, 1/T dashed."""
    n = len(alpha)
    colors = np.full(n, "#9db4d6", dtype=object)
    colors[list(highlight)] = OBSERVED_COLOR
    ax.bar(np.arange(1, n + 1), alpha, width=0.85, color=list(colors))
    ax.axhline(1.0 / n, color="0.3", ls="--", lw=1, label=f"uniform 1/T = {1 / n:.3f}")
    ax.set_xlim(0.5, n + 0.5)
    ax.set_xlabel("observed frame j (1 = oldest, T = latest)")
    ax.set_ylabel(r"$\alpha^e_j$")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title, fontsize=10)


def _spread_extremes(a: np.ndarray, n: int, largest: bool, gap: int) -> list[int]:
    """Up to ``n`` indices of the largest (or smallest) entries, at least ``gap`` apart."""
    picked: list[int] = []
    for j in np.argsort(-a if largest else a, kind="stable"):
        if all(abs(int(j) - p) >= gap for p in picked):
            picked.append(int(j))
        if len(picked) == n:
            break
    return picked


def plot_frame_attention(frames99, alpha_skel, *, n_poses: int = 4, title: str | None = None):
    """The skeleton attention of one decoding step drawn on the observed frames.

    ``frames99`` [T, 99] raw frames, ``alpha_skel`` [T] the weights ``alpha^e_j``
    (Eq. 6). Top: one bar per observed frame j = 1..T, the dashed line at 1/T (every
    frame alike, the "w/o skeleton attention" limit). Bottom: ``n_poses`` of the frames,
    in time order, half of them with the largest weights (dark bars above, blue
    skeletons) and half with the smallest (grey), picked at least T/8 frames apart; each
    titled with its frame and weight. Returns the Figure; its first axes holds the bars.
    """
    frames = _frames(frames99, "frames99", 2)
    a = np.asarray(alpha_skel, dtype=np.float64)
    if a.shape != (len(frames),):
        raise DataError(f"alpha_skel: expected one weight per frame [{len(frames)}], got {a.shape}")
    gap = max(1, len(a) // 8)
    high = _spread_extremes(a, (n_poses + 1) // 2, True, gap)
    low = _spread_extremes(a, n_poses // 2, False, gap)
    fig = _figure((max(6.5, 2.1 * n_poses), 4.8))
    grid = fig.add_gridspec(2, n_poses, height_ratios=(1.6, 2.4))
    bars = fig.add_subplot(grid[0, :])
    default = r"skeleton attention $\alpha^e$ over the observed frames (Eq. 6)"
    _bar_weights(bars, a, high, title if title is not None else default)
    for j in low:
        bars.patches[j].set_color("0.45")
    for n, j in enumerate(sorted(high + low)):
        ax = fig.add_subplot(grid[1, n], projection="3d")
        color = OBSERVED_COLOR if j in high else "0.45"
        plot_pose(ax, frames[j], color=color, axis_labels=False, lw=1.8, radius=900.0)
        ax.set_title(f"frame {j + 1}: {a[j]:.4f}", fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.93, bottom=-0.02, hspace=0.3, wspace=0.0)
    return fig


def plot_matrix(
    matrix,
    ax=None,
    *,
    title: str = "",
    xlabel: str = "",
    ylabel: str = "",
    cmap: str = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    colorbar: bool = True,
):
    """A matrix as a heatmap with 1-based indices (the paper's), e.g. a gram matrix.

    Row i is drawn at height i from the top, column j at j from the left, both counted
    from 1 as in the equations. ``vmin`` / ``vmax`` fix the colour scale, so that two
    matrices drawn with the same values are comparable at a glance. Returns the axes;
    ``ax.images[0]`` holds the matrix as given.
    """
    m = _matrix(matrix, "matrix")
    ax = ax if ax is not None else _new_axes((3.6, 3.0))
    rows, cols = m.shape
    im = ax.imshow(
        m, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest", aspect="auto",
        extent=(0.5, cols + 0.5, rows + 0.5, 0.5),
    )  # fmt: skip
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # indices, never 2.5
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    if colorbar:
        ax.figure.colorbar(im, ax=ax)
    return ax


def plot_protocol_windows(starts: Sequence[tuple[int, int]], lengths: tuple[int, int], ax=None):
    """The protocol's seeded windows on the two sub-sequences of one action.

    ``starts``: ``(sub, first observed frame)`` in draw order, as
    :func:`data_tools.protocol.window_starts` returns; ``lengths``: the 25 Hz lengths of
    sub-sequences 1 and 2. How to read it: one row per sub-sequence (grey: the whole
    recording); each window is a blue bar (its 50 observed frames) followed by a red one
    (its 100 future frames), labelled with the window's number k = 0, 1, ... Windows of
    one sub-sequence may overlap; they are stacked in lanes so that all show. Returns the
    axes; ``ax.patches`` are the grey bars, then one blue and one red bar per window.
    """
    from matplotlib.patches import Rectangle

    from data_tools.protocol import N_FUTURE, N_OBSERVED

    ax = ax if ax is not None else _new_axes((7.0, 2.4))
    lane_h = 0.8 / max(1, max(sum(1 for s, _ in starts if s == sub) for sub in (1, 2)))
    for sub in (1, 2):
        ax.add_patch(Rectangle((0, sub - 0.45), lengths[sub - 1], 0.9, color="0.92"))
    lanes = {1: 0, 2: 0}
    for k, (sub, s) in enumerate(starts):
        y = sub - 0.4 + lanes[sub] * lane_h
        lanes[sub] += 1
        ax.add_patch(Rectangle((s, y), N_OBSERVED, lane_h * 0.85, color=OBSERVED_COLOR))
        ax.add_patch(Rectangle((s + N_OBSERVED, y), N_FUTURE, lane_h * 0.85,
                               color=PREDICTED_COLOR, alpha=0.6))  # fmt: skip
        ax.text(s - 2, y + lane_h * 0.42, str(k), ha="right", va="center", fontsize=7)
    ax.set_xlim(0, max(lengths))
    ax.set_ylim(0.4, 2.6)
    ax.set_yticks([1, 2], ["sub 1", "sub 2"])
    ax.invert_yaxis()
    ax.set_xlabel("frame (25 Hz)")
    ax.set_title("protocol windows: 50 observed (blue) + 100 future (red) frames", fontsize=10)
    return ax
