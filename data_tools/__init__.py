"""data_tools: Human3.6M and synthetic motion, the skeleton, rotations, forward kinematics,
and the evaluation protocol. Model-agnostic: nothing here imports scrnn_lite."""

from .errors import DataError

__all__ = ["DataError"]
