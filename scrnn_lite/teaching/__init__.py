"""The notebooks' setup, data switch and self-checks, moved whole into ``answers``; split by
notebook in the next commit."""

from .answers import *  # noqa: F403
from .answers import (  # noqa: F401
    _euler_mistake,
    _gram_reference,
    _mpjpe_mistake,
    _protocol_window,
    _scores_mistake,
    _update_clip_each,
    _update_no_clip,
    _update_no_zero_grad,
    _window_starts_generator,
)
