"""Skeletons: one pose, a row of frames over time, and the paper's Fig. 5 as still frames
(the true future and each model's prediction at a few horizons).

Every function takes raw 99-d expmap frames in the Human3.6M format (numpy arrays) and
returns a matplotlib ``Axes`` or ``Figure`` for a notebook to show.

Coordinates. Skeletons are drawn through :func:`data_tools.kinematics.forward_kinematics`
with the root at the origin (identity orientation, no translation: the MPJPE choice of
the protocol), so the body always faces the same way and frames do not drift. The
H3.6M skeleton has y up, faces +z, and its left side is +x. Plotted as
``(x, -z, y)``: y becomes the vertical axis, and flipping the depth keeps the frame
right-handed, so the figure is not mirrored (left limbs stay on the body's left).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from data_tools.errors import DataError
from data_tools.kinematics import forward_kinematics
from data_tools.protocol import FRAME_MS
from data_tools.skeleton import JOINT_NAMES_32, PARENTS_32

from .common import _frames, _plt

RADIUS_MM = 1000.0  # fixed half-width of the 3D box: frames do not jump
OBSERVED_COLOR = "#1f4e9c"  # observed frames and ground truth (blue)
PREDICTED_COLOR = "#c0392b"  # predictions (red)
TRUTH_OVERLAY_ALPHA = 0.25  # faint ground truth behind a prediction
VIEW = {"elev": 12.0, "azim": -70.0}  # camera in front of the body, slightly to its left
# The strips look from three-quarters front-left: a walk swings the limbs forward and
# back, which a frontal camera sees end-on.
_STRIP_VIEW = {"elev": 15.0, "azim": -45.0}
_STRIP_ZOOM = 1.75  # a standing body fills most of the panel's height; empty cube corners are cut
_STRIP_ASPECT = 0.7  # a panel's width over its height: a body is taller than wide

# Bones of the 32-joint tree: (parent, child) for every non-root joint, 31 in all.
BONES_32 = tuple((p, j) for j, p in enumerate(PARENTS_32) if p >= 0)


def _side(j: int) -> str:
    """'left', 'right' or 'centre' of joint ``j``: its own name, else its nearest named ancestor's.

    End sites are named "Site" and take their parent's side.
    """
    while j >= 0:
        name = JOINT_NAMES_32[j]
        if name.startswith(("Left", "L_")):
            return "left"
        if name.startswith(("Right", "R_")):
            return "right"
        if name != "Site":
            return "centre"
        j = PARENTS_32[j]
    return "centre"


# A bone takes the side of its child: the clavicle 12 -> 16 (LeftShoulder) is left.
BONE_SIDES_32 = tuple(_side(child) for _, child in BONES_32)


# --- drawing a skeleton -------------------------------------------------------------


def _plot_xyz(positions: np.ndarray) -> np.ndarray:
    """H3.6M positions [..., 32, 3] (y up) -> plot coordinates (x, -z, y) [..., 32, 3]."""
    return np.stack([positions[..., 0], -positions[..., 2], positions[..., 1]], -1)


def _shades(color) -> dict[str, tuple[float, float, float]]:
    """Three shades of ``color``: the colour itself for the trunk, lighter for the left
    limbs, darker for the right limbs."""
    from matplotlib.colors import to_rgb

    c = np.array(to_rgb(color))
    return {
        "centre": tuple(c),
        "left": tuple(c + 0.5 * (1.0 - c)),  # halfway to white
        "right": tuple(0.6 * c),  # 40% towards black
    }


def _bone_colors(color) -> list[tuple[float, float, float]]:
    shade = _shades(color)
    return [shade[s] for s in BONE_SIDES_32]


def _setup_3d(ax, radius: float, axis_labels: bool = True, view=None, zoom: float = 1.4) -> None:
    """Fixed cube around the root, equal aspect, the camera of ``view`` (default
    :data:`VIEW`, in front); without axis labels the cube is drawn ``zoom`` times larger."""
    ax.set_xlim(-radius, radius)
    ax.set_ylim(-radius, radius)
    ax.set_zlim(-radius, radius)
    ax.view_init(**(VIEW if view is None else view))
    if axis_labels:
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("-z (mm)")
        ax.set_zlabel("y, up (mm)")
    else:
        # without panes and ticks the cube can fill more of the panel
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=zoom)
        ax.set_axis_off()


def _new_3d_axes(figsize=(4.0, 4.0)):
    plt = _plt()
    fig = plt.figure(figsize=figsize)
    return fig.add_subplot(projection="3d")


def _draw_bones(ax, xyz: np.ndarray, color, alpha: float = 1.0, lw: float = 2.0, label=None):
    """Draw the 31 bones of plot coordinates ``xyz`` [32, 3]; returns the Line3D list."""
    lines = []
    for b, ((p, j), c) in enumerate(zip(BONES_32, _bone_colors(color))):
        seg = xyz[[p, j]]  # [2, 3] parent -> child
        (line,) = ax.plot(
            seg[:, 0], seg[:, 1], seg[:, 2], color=c, alpha=alpha, lw=lw,
            solid_capstyle="round", label=label if b == 0 else None,
        )  # fmt: skip
        lines.append(line)
    return lines


# --- skeletons -----------------------------------------------------------------------


def plot_pose(
    ax,
    frame99,
    color=OBSERVED_COLOR,
    label: str | None = None,
    *,
    alpha: float = 1.0,
    lw: float = 2.0,
    radius: float = RADIUS_MM,
    axis_labels: bool = True,
    view=None,
):
    """One skeleton in 3D from a raw 99-d frame: the 31 bones of the 32-joint H3.6M tree.

    How to read it: the hips sit at the origin and the body faces the camera; the
    vertical axis is the skeleton's y (up). Bones of the trunk have ``color``, the left
    limbs a lighter shade of it, the right limbs a darker one. The box is a fixed
    +-``radius`` mm cube with equal aspect, so two frames drawn with the same settings
    are directly comparable (nothing rescales). ``view`` is the camera, a dict of
    ``elev`` and ``azim`` (degrees) as ``Axes3D.view_init`` takes them: :data:`VIEW`
    (in front, slightly to the body's left) by default; the strips below use a
    three-quarter view, ``{"elev": 15.0, "azim": -45.0}``.

    ``ax`` is an mplot3d axes (``fig.add_subplot(projection="3d")``); ``None`` makes a
    new figure. ``label`` goes on the first bone only, so a legend has one entry per
    skeleton. Returns the axes; the bones are its ``lines``, one Line3D per joint
    ``j >= 1`` (parent ``PARENTS_32[j]`` -> ``j``).
    """
    frame = _frames(frame99, "frame99", 1)
    if ax is None:
        ax = _new_3d_axes()
    xyz = _plot_xyz(forward_kinematics(frame))  # [32, 3]
    _draw_bones(ax, xyz, color, alpha=alpha, lw=lw, label=label)
    _setup_3d(ax, radius, axis_labels, view)
    return ax


def _panel_error(ax, mm: float) -> None:
    """The MPJPE of one panel, written above the head, where a panel is empty."""
    ax.text2D(0.5, 0.97, f"{mm:.0f} mm", transform=ax.transAxes, ha="center", va="top",
              fontsize=9, color=PREDICTED_COLOR, fontweight="bold")  # fmt: skip


def plot_sequence_strip(
    frames99,
    every: int = 5,
    title: str | None = None,
    *,
    color=OBSERVED_COLOR,
    fps: float = 1000.0 / FRAME_MS,
    radius: float = RADIUS_MM,
    panel_size: float = 2.4,
    view=_STRIP_VIEW,
    errors=None,
):
    """A row of skeletons over time: frames 0, every, 2*every, ... of ``frames99`` [T, 99].

    How to read it: time runs left to right; each panel is titled with its frame index
    and time (``fps``, 25 Hz for the data). All panels share the fixed cube and one
    camera, three-quarters from the front-left by default (``view``, see
    :func:`plot_pose`), so what moves between panels is the body, not the view, and a
    forward swing shows as well as a sideways one. The root is pinned at the origin:
    walking shows as limbs swinging in place. ``errors`` [T] (mm, e.g. the MPJPE of each
    frame against the truth), when given, is written at the top of each panel.

    Returns the Figure (one 3D axes per drawn frame).
    """
    frames = _frames(frames99, "frames99", 2)
    if every < 1:
        raise DataError(f"every: expected a step of at least 1 frame, got {every}")
    if errors is not None:
        errors = np.asarray(errors, dtype=np.float64)
        if errors.shape != (len(frames),):
            raise DataError(f"errors: expected one per frame [{len(frames)}], got {errors.shape}")
    picked = range(0, len(frames), every)
    plt = _plt()
    fig = plt.figure(figsize=(panel_size * _STRIP_ASPECT * len(picked), panel_size + 0.5))
    for n, t in enumerate(picked):
        ax = fig.add_subplot(1, len(picked), n + 1, projection="3d")
        plot_pose(ax, frames[t], color=color, radius=radius, axis_labels=False, lw=2.4,
                  view=view)  # fmt: skip
        _setup_3d(ax, radius, axis_labels=False, view=view, zoom=_STRIP_ZOOM)
        ax.set_title(f"{t}\n{t / fps:.2f} s", fontsize=9)
        if errors is not None:
            _panel_error(ax, errors[t])
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=1.0 - 0.5 / fig.get_figheight(),
                        wspace=0.0)  # fmt: skip
    return fig


# --- Fig. 5 as still frames: ground truth and predictions at the horizons ------------


STRIP_HORIZONS_MS = (80, 160, 320, 400, 560, 1000)


def _named_predictions(predicted, n_frames: int) -> dict[str, np.ndarray]:
    """``predicted`` as name -> [T', 99], each of ``n_frames`` frames."""
    if not isinstance(predicted, Mapping):
        predicted = {"prediction": predicted}
    if not predicted:
        raise DataError("predicted: the dict of models is empty")
    models = {str(k): _frames(v, f"predicted[{k!r}]", 2) for k, v in predicted.items()}
    for name, pred in models.items():
        if len(pred) != n_frames:
            raise DataError(
                f"predicted {name!r}: {len(pred)} frames, ground_truth has {n_frames}; "
                "they are compared frame by frame"
            )
    return models


def show_prediction_strip(
    ground_truth,
    predicted,
    horizons_ms: Sequence[int] = STRIP_HORIZONS_MS,
    *,
    panel_size: float = 2.3,
    radius: float = RADIUS_MM,
    view=_STRIP_VIEW,
):
    """The paper's Fig. 5 as still frames: the true future and each model's prediction at
    a few horizons, with the MPJPE of each written in its panel and printed.

    ``ground_truth`` [T', 99] and ``predicted`` [T', 99] (or a dict name -> [T', 99])
    are raw expmap frames of one window's future; frame i is ``40 (i + 1)`` ms after
    the last observed frame. How to read it: one column per horizon, the first row the
    ground truth (blue), then one row per model (red) with the ground truth faint
    behind it, so the gap between the two is the error, seen three-quarters from the
    front-left (``view``, see :func:`plot_pose`). The MPJPE (mm,
    :func:`data_tools.kinematics.mpjpe`, hips at the origin) of each model at each
    horizon, whole mm, is written at the top of its panel and printed as a table.
    Returns the Figure; ``fig.axes`` are row by row.
    """
    from data_tools.kinematics import mpjpe
    from data_tools.protocol import horizon_index

    truth = _frames(ground_truth, "ground_truth", 2)
    models = _named_predictions(predicted, len(truth))
    horizons = [int(ms) for ms in horizons_ms]
    frames = [horizon_index(ms) for ms in horizons]
    if not frames or max(frames) >= len(truth):
        raise DataError(
            f"horizons_ms: expected horizons from 40 to {FRAME_MS * len(truth)} ms "
            f"(the {len(truth)} future frames given), got {horizons}"
        )
    truth_pos = forward_kinematics(truth[frames])  # [H, 32, 3]
    truth_xyz = _plot_xyz(truth_pos)
    errors = {n: mpjpe(forward_kinematics(p[frames]), truth_pos) for n, p in models.items()}
    rows = [("ground truth", None)] + [(n, _plot_xyz(forward_kinematics(p[frames])))
                                       for n, p in models.items()]  # fmt: skip
    plt = _plt()
    panel_w = panel_size * _STRIP_ASPECT
    fig = plt.figure(figsize=(panel_w * len(frames) + 1.1, panel_size * len(rows) + 0.3))
    fig.subplots_adjust(left=1.1 / fig.get_figwidth(), right=1.0, bottom=0.0,
                        top=1.0 - 0.3 / fig.get_figheight(), wspace=0.0, hspace=0.0)  # fmt: skip
    for r, (name, xyz) in enumerate(rows):
        for c, ms in enumerate(horizons):
            ax = fig.add_subplot(len(rows), len(frames), r * len(frames) + c + 1, projection="3d")
            _setup_3d(ax, radius, axis_labels=False, view=view, zoom=_STRIP_ZOOM)
            if xyz is None:
                _draw_bones(ax, truth_xyz[c], OBSERVED_COLOR, lw=2.2)
            else:
                # a still can carry a stronger ghost than a moving clip
                _draw_bones(ax, truth_xyz[c], OBSERVED_COLOR, alpha=0.45, lw=1.8)
                _draw_bones(ax, xyz[c], PREDICTED_COLOR, lw=2.2)
                _panel_error(ax, errors[name][c])
            if r == 0:
                ax.set_title(f"{ms} ms", fontsize=9)
        y = 1.0 - (0.3 + panel_size * (r + 0.5)) / fig.get_figheight()
        fig.text(0.02, y, name, ha="left", va="center", fontsize=9)
    width = max(len(n) for n in models)
    print("MPJPE (mm) of this window at " + ", ".join(f"{ms}" for ms in horizons) + " ms:")
    for name in models:
        print(f"  {name:<{width}} " + " ".join(f"{e:5.0f}" for e in errors[name]))
    return fig
