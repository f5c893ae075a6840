"""The notebooks' helpers: session (setup, the data switch), answers (how an answer is compared),
lessonNN_* (notebook NN's self-checks). They may import the library; the lessons also answers."""

from .answers import (
    FAIL_MARK,
    PASS_MARK,
    Case,
    CheckResult,
    Mistake,
    Property,
    numpy_problem,
    orthogonal,
    proper_rotation,
    rows_sum_to_one,
    run_check,
    run_numpy_check,
    sequence_problem,
    symmetric,
    tensor_problem,
    unit_diagonal,
    yours_or_library,
    zero_diagonal,
)
from .lesson01_data import check_non_bone_steps, check_rodrigues, check_window_starts
from .lesson02_sca_attention import (
    check_co_attention_context,
    check_joint_attention,
    check_skeleton_attention,
)
from .lesson03_sc_gru import (
    check_h_joint_of_walk,
    check_sa_gru_step,
    check_spatial_gru_step,
    h_joint_from_walk,
)
from .lesson04_gram_loss import (
    WORKED_PREDICTION,
    WORKED_TRUTH,
    check_plane_rotation,
    check_rbf_weights,
    check_weighted_gram,
    plane_rotation,
    worked_example,
)
from .lesson05_training import (
    CLIP_MISTAKES,
    STEP_DECAY_CASES,
    STEP_DECAY_MISTAKES,
    UPDATE_CASES,
    UPDATE_MISTAKES,
    UPDATE_STEPS,
    check_clip_grad_norm,
    check_step_decay,
    check_update,
    clip_reference,
    step_decay,
)
from .lesson06_evaluation import (
    check_euler_error,
    check_horizon_scores,
    check_mpjpe_error,
    euler_error,
    horizon_scores,
    mpjpe_error,
)
from .session import DATA_ENV, LessonData, lesson_checkpoints, lesson_data, setup

# the public names of the modules above, each as teaching.NAME
__all__ = [
    "CLIP_MISTAKES", "Case", "CheckResult", "DATA_ENV", "FAIL_MARK", "LessonData", "Mistake",
    "PASS_MARK", "Property", "STEP_DECAY_CASES", "STEP_DECAY_MISTAKES", "UPDATE_CASES",
    "UPDATE_MISTAKES", "UPDATE_STEPS", "WORKED_PREDICTION", "WORKED_TRUTH",
    "check_clip_grad_norm", "check_co_attention_context", "check_euler_error",
    "check_h_joint_of_walk", "check_horizon_scores", "check_joint_attention",
    "check_mpjpe_error", "check_non_bone_steps", "check_plane_rotation", "check_rbf_weights",
    "check_rodrigues", "check_sa_gru_step", "check_skeleton_attention",
    "check_spatial_gru_step", "check_step_decay", "check_update", "check_weighted_gram",
    "check_window_starts", "clip_reference", "euler_error", "h_joint_from_walk",
    "horizon_scores", "lesson_checkpoints", "lesson_data", "mpjpe_error", "numpy_problem",
    "orthogonal", "plane_rotation", "proper_rotation", "rows_sum_to_one", "run_check",
    "run_numpy_check", "sequence_problem", "setup", "step_decay", "symmetric",
    "tensor_problem", "unit_diagonal", "worked_example", "yours_or_library", "zero_diagonal",
]  # fmt: skip
