"""The paper's Fig. 5 as a clip: the observed frames, then the ground truth and each
model's prediction side by side, written as a GIF or an HTML page
(:func:`animate_prediction`; ``scrnn demo`` and ``scrnn animate`` write them).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tempfile
from collections.abc import Mapping

import numpy as np

from data_tools.errors import DataError
from data_tools.kinematics import forward_kinematics
from data_tools.protocol import FRAME_MS

from .common import _frames, _plt
from .skeletons import (
    BONE_SIDES_32,
    BONES_32,
    OBSERVED_COLOR,
    PREDICTED_COLOR,
    RADIUS_MM,
    TRUTH_OVERLAY_ALPHA,
    _plot_xyz,
    _setup_3d,
    _shades,
)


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
