"""What every picture shares: matplotlib imported on first use (so that importing
:mod:`scrnn_lite.viz` stays cheap and leaves the backend alone), the checks of the arrays
passed in, new axes and figures, and the widgets that redraw a picture when a control moves.
"""

from __future__ import annotations

import numpy as np

from data_tools.errors import DataError
from data_tools.skeleton import FRAME_DIM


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


def _new_axes(figsize=(5.0, 4.0)):
    return _plt().subplots(figsize=figsize)[1]


def _figure(figsize):
    return _plt().figure(figsize=figsize)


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
