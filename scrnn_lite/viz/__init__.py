"""Pictures of motion, attention and training, moved whole into ``skeletons``; split by
subject in the next commit."""

from .skeletons import *  # noqa: F403
from .skeletons import _bone_colors  # noqa: F401
