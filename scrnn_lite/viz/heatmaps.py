"""Heatmaps of one sample: the skeleton attention ``alpha^e`` (Eq. 6), the joint attention
``alpha_kl`` (Eq. 14) and the spatial confidence gate ``gamma`` (Eq. 22).
"""

from __future__ import annotations

import numpy as np

from data_tools.errors import DataError
from data_tools.skeleton import joint_layout

from .common import _matrix, _new_axes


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

    Row n is decoding step n (1-based, top to bottom; n = 1..T'), column j is observed frame j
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
    # extent puts integer ticks on the 1-based indices j = 1..T, n = 1..T'
    im = ax.imshow(
        a, aspect="auto", interpolation="nearest", cmap="viridis", vmin=0.0,
        extent=(0.5, n_obs + 0.5, n_dec + 0.5, 0.5),
    )  # fmt: skip
    return _label_heatmap(ax, im, "observed frame j (1 = oldest, T = latest)",
                          "decoding step n", r"skeleton attention $\alpha^e_j$ (Eq. 6)",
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

    Row n is the decoding step, column the output dimension (d = 3K: three expmap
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
        "decoding step n",
        r"spatial confidence gate $\gamma_n$ (Eq. 22)",
        colorbar,
        "gamma",
    )
