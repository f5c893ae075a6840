"""Pictures by subject: skeletons (and Fig. 5 as stills), animation, heatmaps, curves,
lesson_pictures, players, and common (what they share). May import data_tools, scrnn_lite.losses."""

from .animation import ANIMATION_FORMATS, animate_prediction, animation_format
from .curves import (
    MEAN_OVER_ACTIONS,
    error_curve_explorer,
    plot_error_curves,
    plot_loss_curves,
    plot_training_runs,
    show_error_curves,
    show_training_runs,
    training_runs_explorer,
)
from .heatmaps import plot_gamma, plot_joint_attention, plot_skeleton_attention
from .lesson_pictures import (
    NON_BONE_COLOR,
    STEP_CMAP,
    diagram_positions,
    plot_frame_attention,
    plot_joint_order,
    plot_joint_weights,
    plot_matrix,
    plot_protocol_windows,
)
from .players import (
    attention_player,
    rbf_explorer,
    reading_explorer,
    show_attention_step,
    show_frame,
    show_rbf,
    show_reading_sensitivity,
    skeleton_player,
)
from .skeletons import (
    BONE_SIDES_32,
    BONES_32,
    OBSERVED_COLOR,
    PREDICTED_COLOR,
    RADIUS_MM,
    STRIP_HORIZONS_MS,
    TRUTH_OVERLAY_ALPHA,
    VIEW,
    plot_pose,
    plot_sequence_strip,
    show_prediction_strip,
)

# the public names of the modules above, each as viz.NAME
__all__ = [
    "ANIMATION_FORMATS", "BONES_32", "BONE_SIDES_32", "MEAN_OVER_ACTIONS", "NON_BONE_COLOR",
    "OBSERVED_COLOR", "PREDICTED_COLOR", "RADIUS_MM", "STEP_CMAP", "STRIP_HORIZONS_MS",
    "TRUTH_OVERLAY_ALPHA", "VIEW", "animate_prediction", "animation_format",
    "attention_player", "diagram_positions", "error_curve_explorer", "plot_error_curves",
    "plot_frame_attention", "plot_gamma", "plot_joint_attention", "plot_joint_order",
    "plot_joint_weights", "plot_loss_curves", "plot_matrix", "plot_pose",
    "plot_protocol_windows", "plot_sequence_strip", "plot_skeleton_attention",
    "plot_training_runs", "rbf_explorer", "reading_explorer", "show_attention_step",
    "show_error_curves", "show_frame", "show_prediction_strip", "show_rbf",
    "show_reading_sensitivity", "show_training_runs", "skeleton_player",
    "training_runs_explorer",
]  # fmt: skip
