"""Pictures of motion, attention and training: skeletons, Fig. 5-style clips, heatmaps, curves.

Every function takes numpy arrays (raw 99-d expmap frames in the Human3.6M format, or
the attention / gate arrays of one sample) and returns a matplotlib ``Axes`` or
``Figure`` for a notebook to show, or what it wrote. matplotlib is imported inside the
functions, so importing this module stays cheap and leaves the backend alone.

Coordinates. Skeletons are drawn through :func:`data_tools.kinematics.forward_kinematics`
with the root at the origin (identity orientation, no translation: the MPJPE choice of
the protocol), so the body always faces the same way and frames do not drift. The
H3.6M skeleton has y up, faces +z, and its left side is +x. Plotted as
``(x, -z, y)``: y becomes the vertical axis, and flipping the depth keeps the frame
right-handed, so the figure is not mirrored (left limbs stay on the body's left).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence

import numpy as np

from data_tools.errors import DataError
from data_tools.kinematics import forward_kinematics
from data_tools.protocol import FRAME_MS, HORIZONS_MS
from data_tools.skeleton import FRAME_DIM, JOINT_NAMES_32, PARENTS_32, joint_layout

RADIUS_MM = 1000.0  # fixed half-width of the 3D box: frames do not jump
OBSERVED_COLOR = "#1f4e9c"  # observed frames and ground truth (blue)
PREDICTED_COLOR = "#c0392b"  # predictions (red)
TRUTH_OVERLAY_ALPHA = 0.25  # faint ground truth behind a prediction
VIEW = {"elev": 12.0, "azim": -70.0}  # camera in front of the body, slightly to its left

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


# --- helpers -------------------------------------------------------------------------


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _frames(x, name: str, ndim: int) -> np.ndarray:
    """``x`` as float64 of ``ndim`` dims ending in 99, or a DataError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != ndim or a.shape[-1] != FRAME_DIM:
        want = "[99]" if ndim == 1 else "[T, 99]"
        raise DataError(f"{name}: expected raw expmap frames of shape {want}, got {a.shape}")
    return a


def _matrix(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2:
        raise DataError(f"{name}: expected a 2-d array, got shape {a.shape}")
    return a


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


def _setup_3d(ax, radius: float, axis_labels: bool = True) -> None:
    """Fixed cube around the root, equal aspect, camera in front."""
    ax.set_xlim(-radius, radius)
    ax.set_ylim(-radius, radius)
    ax.set_zlim(-radius, radius)
    ax.view_init(**VIEW)
    if axis_labels:
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("-z (mm)")
        ax.set_zlabel("y, up (mm)")
    else:
        # without panes and ticks the cube can fill more of the panel
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.4)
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
):
    """One skeleton in 3D from a raw 99-d frame: the 31 bones of the 32-joint H3.6M tree.

    How to read it: the hips sit at the origin and the body faces the camera; the
    vertical axis is the skeleton's y (up). Bones of the trunk have ``color``, the left
    limbs a lighter shade of it, the right limbs a darker one. The box is a fixed
    +-``radius`` mm cube with equal aspect, so two frames drawn with the same settings
    are directly comparable (nothing rescales).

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
    _setup_3d(ax, radius, axis_labels)
    return ax


def plot_sequence_strip(
    frames99,
    every: int = 5,
    title: str | None = None,
    *,
    color=OBSERVED_COLOR,
    fps: float = 1000.0 / FRAME_MS,
    radius: float = RADIUS_MM,
    panel_size: float = 1.6,
):
    """A row of skeletons over time: frames 0, every, 2*every, ... of ``frames99`` [T, 99].

    How to read it: time runs left to right; each panel is titled with its frame index
    and time (``fps``, 25 Hz for the data). All panels share the fixed cube and camera
    of :func:`plot_pose`, so what moves between panels is the body, not the view. The
    root is pinned at the origin: walking shows as limbs swinging in place.

    Returns the Figure (one 3D axes per drawn frame).
    """
    frames = _frames(frames99, "frames99", 2)
    if every < 1:
        raise DataError(f"every: expected a step of at least 1 frame, got {every}")
    picked = range(0, len(frames), every)
    plt = _plt()
    fig = plt.figure(figsize=(panel_size * len(picked), panel_size * 1.25 + 0.3))
    for n, t in enumerate(picked):
        ax = fig.add_subplot(1, len(picked), n + 1, projection="3d")
        plot_pose(ax, frames[t], color=color, radius=radius, axis_labels=False, lw=1.5)
        ax.set_title(f"{t}\n{t / fps:.2f} s", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.85, wspace=0.0)
    return fig


# --- Fig. 5: observed, then ground truth and predictions -----------------------------


def _timeline(n_total: int, every: int, max_frames: int | None) -> np.ndarray:
    """Indices into the observed + future timeline: every ``every``-th frame, the step
    widened (never narrowed) until at most ``max_frames`` remain."""
    if every < 1:
        raise DataError(f"every: expected a step of at least 1 frame, got {every}")
    step = every
    if max_frames is not None:
        if max_frames < 1:
            raise DataError(f"max_frames: expected at least 1, got {max_frames}")
        step = max(step, math.ceil(n_total / max_frames))
    return np.arange(0, n_total, step)


# the files an animation can be written to: extension -> format
ANIMATION_FORMATS = {".gif": "gif", ".html": "html", ".htm": "html"}


def animation_format(path, fmt: str | None = None) -> str:
    """The format of a clip: ``fmt`` if given, else from the extension of ``path``
    (:data:`ANIMATION_FORMATS`), "html" without a path. Another extension is an error
    listing the supported ones."""
    if fmt is None:
        if path is None:
            return "html"
        suffix = os.path.splitext(os.fspath(path))[1].lower()
        if suffix not in ANIMATION_FORMATS:
            given = f"{suffix} is not an animation format" if suffix else "no extension"
            raise DataError(
                f"{os.fspath(path)}: {given}; supported: {', '.join(ANIMATION_FORMATS)}"
            )
        return ANIMATION_FORMATS[suffix]
    if fmt not in ("gif", "html"):
        raise DataError(f"fmt: expected 'gif' or 'html', got {fmt!r}")
    return fmt


# For a clip, a skeleton is three polylines (trunk, left, right) rather than 31 lines:
# the bones of one side, each followed by a NaN point that breaks the line. Drawing cost
# grows with the number of artists, so this is ~10x cheaper per frame. Rows of
# (parent, child, 32), 32 being the NaN row appended to the positions.
_SIDE_PATHS_32 = {
    side: np.array([(p, j, 32) for (p, j), s in zip(BONES_32, BONE_SIDES_32) if s == side])
    for side in ("centre", "left", "right")
}


class _ClipSkeleton:
    """One skeleton of a clip: three Line3D (trunk, left, right), moved and recoloured."""

    def __init__(self, ax, color, alpha: float = 1.0, lw: float = 2.0):
        self.lines = {
            side: ax.plot([], [], [], alpha=alpha, lw=lw, solid_capstyle="round")[0]
            for side in _SIDE_PATHS_32
        }
        self.recolor(color)

    def recolor(self, color) -> None:
        shade = _shades(color)
        for side, line in self.lines.items():
            line.set_color(shade[side])

    def set_pose(self, xyz: np.ndarray) -> None:
        padded = np.concatenate([xyz, np.full((1, 3), np.nan)])  # [33, 3]
        for side, line in self.lines.items():
            path = padded[_SIDE_PATHS_32[side].ravel()]  # [3 * bones, 3]
            line.set_data_3d(path[:, 0], path[:, 1], path[:, 2])

    def set_visible(self, visible: bool) -> None:
        for line in self.lines.values():
            line.set_visible(visible)


def animate_prediction(
    observed,
    ground_truth,
    predicted,
    path=None,
    fmt: str | None = None,
    fps: float = 1000.0 / FRAME_MS,
    titles: tuple[str, str] = ("observed / ground truth", "prediction"),
    *,
    every: int = 1,
    max_frames: int | None = None,
    overlay_truth: bool = True,
    radius: float = RADIUS_MM,
    panel_size: float = 3.0,
    dpi: int = 72,
    html_id: str | None = None,
):
    """The paper's Fig. 5 as a clip: observed motion, then ground truth beside predictions.

    ``observed`` [T, 99], ``ground_truth`` [T', 99] and ``predicted`` [T', 99] (or a
    dict name -> [T', 99] for several models side by side, e.g. zero-velocity, Res-GRU,
    SC-RNN) are raw expmap frames.

    How to read it: the left panel plays the observed frames and then the ground truth,
    all in blue. Each other panel plays the same observed frames in blue, then switches to
    its model's prediction in red at the first future frame; with ``overlay_truth`` the
    ground truth stays behind it, faint, so the gap between the two is the error. The
    caption counts time from the last observed frame (negative or zero: observed,
    positive: future). Left limbs are the lighter shade, as in :func:`plot_pose`;
    the root is pinned at the origin.

    ``fps`` is the motion's frame rate (25 Hz for the data) and the clip plays in real
    time: with a step of k frames (``every``, widened as needed so that at most
    ``max_frames`` frames are drawn) each drawn frame lasts k / fps seconds.

    Output: ``fmt`` "gif" (``matplotlib.animation.PillowWriter``) or "html" (the
    ``HTMLWriter`` that ``Animation.to_jshtml`` uses: a self-contained page with play
    controls); by default taken from the suffix of ``path``, "html" without one. With
    ``path`` the file is written and its path returned; without, the HTML string (for
    ``IPython.display.HTML``) or the GIF bytes (for ``IPython.display.Image``).

    The page's elements are named after ``html_id`` (letters, digits, ``_``); by default
    after a hash of the clip, so the same clip gives the same bytes every time (a
    notebook's stored output does not change when it is run again). Two clips shown on
    one page need different ids: the same clip twice would share its controls.
    """
    from matplotlib.animation import HTMLWriter, PillowWriter

    obs = _frames(observed, "observed", 2)
    truth = _frames(ground_truth, "ground_truth", 2)
    if isinstance(predicted, Mapping):
        models = {str(k): _frames(v, f"predicted[{k!r}]", 2) for k, v in predicted.items()}
        if not models:
            raise DataError("predicted: the dict of models is empty")
    else:
        models = {titles[1]: _frames(predicted, "predicted", 2)}
    for name, pred in models.items():
        if len(pred) != len(truth):
            raise DataError(
                f"predicted {name!r}: {len(pred)} frames, ground_truth has {len(truth)}; "
                "they are drawn side by side frame by frame"
            )
    fmt = animation_format(path, fmt)
    if html_id is not None and not re.fullmatch(r"\w+", html_id, re.ASCII):
        raise DataError(f"html_id: expected letters, digits and _, got {html_id!r}")
    n_obs = len(obs)
    picked = _timeline(n_obs + len(truth), every, max_frames)
    step = int(picked[1] - picked[0]) if len(picked) > 1 else every
    # Drawn frames per second, real time. PillowWriter truncates 1000 / fps to whole ms
    # (25 / 3 fps would give 119 ms); a hair below the rate lands on the rounded duration.
    frame_ms = round(1000.0 * step / fps)
    clip_fps = float(np.nextafter(1000.0 / frame_ms, 0.0))

    # Every pose of the clip in plot coordinates, computed once: [T, 32, 3] each.
    obs_xyz = _plot_xyz(forward_kinematics(obs))
    truth_xyz = _plot_xyz(forward_kinematics(truth))
    model_xyz = [_plot_xyz(forward_kinematics(p)) for p in models.values()]

    plt = _plt()
    n_panels = 1 + len(models)
    fig = plt.figure(figsize=(panel_size * n_panels, panel_size + 0.4), dpi=dpi)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.08, top=0.92, wspace=0.0)
    axes = [fig.add_subplot(1, n_panels, i + 1, projection="3d") for i in range(n_panels)]
    for i, (ax, name) in enumerate(zip(axes, [titles[0], *models])):
        _setup_3d(ax, radius, axis_labels=False)
        # fig.text, not ax.set_title: placing a 3D title costs a tight bbox every frame
        fig.text((i + 0.5) / n_panels, 0.95, name, ha="center", va="top", fontsize=10)
    truth_skel = _ClipSkeleton(axes[0], OBSERVED_COLOR)
    ghosts = [
        _ClipSkeleton(ax, OBSERVED_COLOR, alpha=TRUTH_OVERLAY_ALPHA, lw=1.5)
        for ax in (axes[1:] if overlay_truth else [])
    ]
    model_skels = [_ClipSkeleton(ax, OBSERVED_COLOR) for ax in axes[1:]]
    caption = fig.text(0.5, 0.02, "", ha="center", fontsize=10)

    def show(t: int) -> None:
        if t < n_obs:
            truth_skel.set_pose(obs_xyz[t])
            for skel in model_skels:
                skel.set_pose(obs_xyz[t])
                skel.recolor(OBSERVED_COLOR)
            for ghost in ghosts:
                ghost.set_visible(False)
            caption.set_text(f"observed   t = {(t - n_obs + 1) / fps:+.2f} s")
        else:
            f = t - n_obs  # future frame
            truth_skel.set_pose(truth_xyz[f])
            for skel, xyz in zip(model_skels, model_xyz):
                skel.set_pose(xyz[f])
                skel.recolor(PREDICTED_COLOR)
            for ghost in ghosts:
                ghost.set_pose(truth_xyz[f])
                ghost.set_visible(True)
            caption.set_text(f"future   t = {(f + 1) / fps:+.2f} s")

    if fmt == "gif":
        writer = PillowWriter(fps=clip_fps)
        suffix = ".gif"
    else:
        writer = HTMLWriter(fps=clip_fps, embed_frames=True, default_mode="loop")
        suffix = ".html"
    # The writers' own loop (Animation.save) draws every frame twice; one grab suffices.
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = os.fspath(path) if path is not None else os.path.join(tmp, "clip" + suffix)
            with writer.saving(fig, out, dpi):
                for t in picked:
                    show(int(t))
                    writer.grab_frame()
            if fmt == "html":
                _stable_html_ids(out, html_id)
            if path is not None:
                return out
            if fmt == "gif":
                with open(out, "rb") as f:
                    return f.read()
            with open(out, encoding="utf-8") as f:
                return f.read()
    finally:
        # The clip is the output; a still of its last frame in the notebook is noise.
        plt.close(fig)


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
    panel_size: float = 1.5,
    radius: float = RADIUS_MM,
):
    """The paper's Fig. 5 as still frames: the true future and each model's prediction at
    a few horizons, with the MPJPE of each printed.

    ``ground_truth`` [T', 99] and ``predicted`` [T', 99] (or a dict name -> [T', 99])
    are raw expmap frames of one window's future; frame i is ``40 (i + 1)`` ms after
    the last observed frame. How to read it: one column per horizon, the first row the
    ground truth (blue), then one row per model (red) with the ground truth faint
    behind it, so the gap between the two is the error. Printed: the MPJPE (mm,
    :func:`data_tools.kinematics.mpjpe`, hips at the origin) of each model at each
    horizon, whole mm. Returns the Figure; ``fig.axes`` are row by row.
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
    truth_xyz = _plot_xyz(forward_kinematics(truth[frames]))  # [H, 32, 3]
    rows = [("ground truth", None)] + [(n, _plot_xyz(forward_kinematics(p[frames])))
                                       for n, p in models.items()]  # fmt: skip
    plt = _plt()
    fig = plt.figure(figsize=(panel_size * len(frames) + 0.9, panel_size * len(rows) + 0.3))
    fig.subplots_adjust(left=0.9 / fig.get_figwidth(), right=1.0, bottom=0.0,
                        top=1.0 - 0.3 / fig.get_figheight(), wspace=0.0, hspace=0.0)  # fmt: skip
    for r, (name, xyz) in enumerate(rows):
        for c, ms in enumerate(horizons):
            ax = fig.add_subplot(len(rows), len(frames), r * len(frames) + c + 1, projection="3d")
            _setup_3d(ax, radius, axis_labels=False)
            if xyz is None:
                _draw_bones(ax, truth_xyz[c], OBSERVED_COLOR, lw=1.5)
            else:
                # a still can carry a stronger ghost than a moving clip
                _draw_bones(ax, truth_xyz[c], OBSERVED_COLOR, alpha=0.45, lw=1.2)
                _draw_bones(ax, xyz[c], PREDICTED_COLOR, lw=1.5)
            if r == 0:
                ax.set_title(f"{ms} ms", fontsize=8)
        y = 1.0 - (0.3 + panel_size * (r + 0.5)) / fig.get_figheight()
        fig.text(0.02, y, name, ha="left", va="center", fontsize=8)
    width = max(len(n) for n in models)
    print("MPJPE (mm) of this window at " + ", ".join(f"{ms}" for ms in horizons) + " ms:")
    for name, pred in models.items():
        errors = mpjpe(forward_kinematics(pred[frames]), forward_kinematics(truth[frames]))
        print(f"  {name:<{width}} " + " ".join(f"{e:5.0f}" for e in errors))
    return fig


# matplotlib's HTMLWriter names the page's elements _anim_img<id>, anim<id>, ... after a
# random uuid4 hex
_HTML_ID = re.compile(r"_anim_img([0-9a-f]{32})")


def _stable_html_ids(path: str, html_id: str | None) -> None:
    """Rename the random element id of the HTML clip at ``path``: ``html_id``, else the
    first 32 hex digits of the SHA-1 of the page without it."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    found = _HTML_ID.search(text)
    if found is None:  # pragma: no cover - another matplotlib's page layout
        return
    random_id = found.group(1)
    without = text.replace(random_id, "")
    new_id = html_id or hashlib.sha1(without.encode()).hexdigest()[:32]
    with open(path, "w", encoding="utf-8") as f:
        f.write(text.replace(random_id, new_id))


# --- attention and gate heatmaps -----------------------------------------------------


def _new_axes(figsize=(5.0, 4.0)):
    return _plt().subplots(figsize=figsize)[1]


def _paper17_labels(k: int) -> list[str]:
    """Tick labels "1 Hips", ... for the paper's 17 joints (1-based, as in Fig. 4)."""
    names = joint_layout("paper17").names
    if k == len(names):
        return [f"{i + 1} {n}" for i, n in enumerate(names)]
    return [str(i + 1) for i in range(k)]


def _label_heatmap(ax, im, xlabel: str, ylabel: str, title: str, colorbar: bool, unit: str):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if colorbar:
        ax.figure.colorbar(im, ax=ax, label=unit)
    return ax


def _joint_names(joint_names, k: int, what: str) -> list[str]:
    names = list(joint_names) if joint_names is not None else _paper17_labels(k)
    if len(names) != k:
        raise DataError(f"joint_names: {len(names)} names for {what}")
    return names


def plot_skeleton_attention(alpha_skel, ax=None, *, colorbar: bool = True):
    """Skeleton-attention weights ``alpha^e`` (Eq. 6) of one sample: [T', T] heatmap.

    Row t' is decoding step t' (1-based, top to bottom), column j is observed frame j
    (1 = oldest, T = the last one before the prediction). Each row sums to 1: it is
    how the decoder spreads its attention over the history at that step. A bright
    right-hand edge means "look at the latest frames"; vertical stripes mean the same
    frames are used at every step; a flat row (all 1/T) is the "w/o skeleton attention"
    limit. A single step [T] is drawn as one row. Returns the axes; the image is
    ``ax.images[0]`` with the array as given.
    """
    a = np.asarray(alpha_skel, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    a = _matrix(a, "alpha_skel")  # [T', T]
    ax = ax if ax is not None else _new_axes()
    n_dec, n_obs = a.shape
    # extent puts integer ticks on the paper's 1-based indices j = 1..T, t' = 1..T'
    im = ax.imshow(
        a, aspect="auto", interpolation="nearest", cmap="viridis", vmin=0.0,
        extent=(0.5, n_obs + 0.5, n_dec + 0.5, 0.5),
    )  # fmt: skip
    return _label_heatmap(ax, im, "observed frame j (1 = oldest, T = latest)",
                          "decoding step t'", r"skeleton attention $\alpha^e_j$ (Eq. 6)",
                          colorbar, "weight")  # fmt: skip


def plot_joint_attention(alpha_joint, joint_names=None, ax=None, *, colorbar: bool = True):
    """Joint-attention weights ``alpha_kl`` (Eq. 14) of one sample: K x K heatmap.

    Row k is the query joint, column l the joint it attends to; each row sums to 1 over
    l != k. The diagonal is not a weight (a joint never attends to itself, Eq. 14
    ranges over l != k) and is masked, drawn grey. A bright column is a joint that
    every other joint consults; a flat row (all 1/(K-1)) is the "w/o joint attention"
    limit. Tick labels: ``joint_names``, else the paper's 17 joints "1 Hips" ... when
    K = 17, else 1..K. Returns the axes; ``ax.images[0].get_array()`` is the input as a
    masked array with the diagonal masked.
    """
    a = _matrix(alpha_joint, "alpha_joint")  # [K, K]
    k = a.shape[0]
    if a.shape != (k, k):
        raise DataError(f"alpha_joint: expected a square [K, K] array, got {a.shape}")
    names = _joint_names(joint_names, k, f"K = {k} joints")
    ax = ax if ax is not None else _new_axes((6.0, 5.0))
    from matplotlib import colormaps

    cmap = colormaps["viridis"].with_extremes(bad="0.85")
    masked = np.ma.masked_array(a, mask=np.eye(k, dtype=bool))
    im = ax.imshow(masked, cmap=cmap, interpolation="nearest", vmin=0.0)
    ax.set_xticks(range(k), names, rotation=90, fontsize=7)
    ax.set_yticks(range(k), names, fontsize=7)
    return _label_heatmap(
        ax,
        im,
        "key joint l",
        "query joint k",
        r"joint attention $\alpha_{kl}$ (Eq. 14)",
        colorbar,
        "weight",
    )


def plot_gamma(gamma, ax=None, joint_names=None, *, colorbar: bool = True):
    """Spatial confidence gate ``gamma`` (Eq. 22) of one sample: [T', d] heatmap.

    Row t' is the decoding step, column the output dimension (d = 3K: three expmap
    values per joint, joint by joint; thin white lines separate the joints). gamma is
    in (0, 1]: 1 (bright) lets the joint branch through in full in Eq. 21, dark values
    damp it, leaving the prediction to the temporal branch. Columns are labelled at
    each joint's middle value with ``joint_names`` (the paper's 17 by default when
    d = 51). Returns the axes; ``ax.images[0]`` holds the array as given.
    """
    g = _matrix(gamma, "gamma")  # [T', d]
    ax = ax if ax is not None else _new_axes((7.0, 3.5))
    n_dec, d = g.shape
    im = ax.imshow(
        g, aspect="auto", interpolation="nearest", cmap="magma", vmin=0.0, vmax=1.0,
        extent=(-0.5, d - 0.5, n_dec + 0.5, 0.5),
    )  # fmt: skip
    if d % 3 == 0:
        k = d // 3
        names = _joint_names(joint_names, k, f"d = {d} = 3 x {k}")
        for b in range(1, k):
            ax.axvline(3 * b - 0.5, color="white", lw=0.5)
        ax.set_xticks([3 * i + 1 for i in range(k)], names, rotation=90, fontsize=7)
    xlabel = "output dimension (joint)" if d % 3 == 0 else "output dimension"
    return _label_heatmap(
        ax,
        im,
        xlabel,
        "decoding step t'",
        r"spatial confidence gate $\gamma_{t'}$ (Eq. 22)",
        colorbar,
        "gamma",
    )


# --- curves --------------------------------------------------------------------------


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


def plot_loss_curves(log_rows: Sequence[Mapping], ax=None):
    """Training loss vs step (log scale, left axis) and validation error (right axis).

    ``log_rows``: dicts with "step" and "loss" (training rows) and/or "val_error"
    (validation rows only); other keys are ignored. How to read it: the loss should fall
    roughly linearly on the log axis and flatten; a validation error that turns up while
    the loss keeps falling is overfitting. The two axes have separate scales: compare
    shapes, not heights. Returns the loss axes; the validation axes (a twin sharing x) is
    ``ax.figure.axes[-1]`` when any validation row is present.
    """
    steps, loss = _points(log_rows, "loss")
    v_steps, val = _points(log_rows, "val_error")
    if not len(steps) and not len(v_steps):
        raise DataError("log_rows: no row has a 'loss' or a 'val_error'")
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


_METRIC_LABELS = {"euler": "Euler-angle error", "mpjpe_mm": "MPJPE (mm)"}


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
    1 in mm). It is what :func:`error_curve_explorer` shows for each choice. Returns the
    Figure.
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


# --- lesson pictures: joint orders, matrices, protocol windows -----------------------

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


# --- players: a plain call that prints, and the same picture behind widgets ----------


def _figure(figsize):
    return _plt().figure(figsize=figsize)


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


# matplotlib's inline backend in a notebook, under its names old and new
_INLINE_BACKENDS = ("inline", "module://matplotlib_inline.backend_inline")


def _show_inline_figures() -> None:
    """Show (and close) the open figures now, where a notebook draws them inline.

    ipywidgets shows inline figures inside the widget itself, but only under the backend's
    old name; matplotlib >= 3.9 calls it "inline". Without this the first picture lands
    below the widget and a moved slider redraws the text but not the picture."""
    import matplotlib

    if matplotlib.get_backend() in _INLINE_BACKENDS:
        _plt().show()


def _interactive(render, controls: dict, header: list | None = None):
    """``render(**values)`` redrawn below ``controls`` whenever one of them moves."""
    import ipywidgets as widgets

    def draw(**values) -> None:
        render(**values)
        _show_inline_figures()

    out = widgets.interactive_output(draw, controls)
    return widgets.VBox([widgets.HBox(header or list(controls.values())), out])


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
