"""The loss figure's baseline: a validation level to beat, on the validation axis, with a
legend entry of its own (notebook 05 draws zero velocity's)."""

from __future__ import annotations

import pytest

from data_tools.errors import DataError
from scrnn_lite import viz

ROWS = [
    {"step": 1, "loss": 1.0},
    {"step": 2, "loss": 0.5},
    {"step": 2, "val_error": 0.9},
    {"step": 4, "loss": 0.25},
    {"step": 4, "val_error": 0.7},
]


def test_the_baseline_is_a_dashed_level_on_the_validation_axis_named_in_the_legend():
    ax = viz.plot_loss_curves(ROWS, baseline=("zero velocity", 0.36))
    val_ax = ax.figure.axes[-1]
    level = val_ax.lines[-1]
    assert level.get_linestyle() == "--" and list(level.get_ydata()) == [0.36, 0.36]
    assert level not in ax.lines  # on the validation axis, not on the loss axis
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["training loss", "validation error", "zero velocity (validation)"]


def test_without_a_baseline_the_figure_is_as_before():
    ax = viz.plot_loss_curves(ROWS)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "training loss",
        "validation error",
    ]


def test_a_baseline_needs_validation_rows():
    with pytest.raises(DataError, match="baseline: a validation level needs validation rows"):
        viz.plot_loss_curves(ROWS[:2], baseline=("zero velocity", 0.36))
