"""The user's cache folder of the kit: parsed recordings (:mod:`data_tools.h36m`) and the
compiled C walk of the fast model live there, never beside the data.

``$SCRNN_CACHE`` when set (``off``, ``0``, ``none`` or empty: no cache), else
``$XDG_CACHE_HOME/scrnn-kit``, else ``~/.cache/scrnn-kit``.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path | None:
    """The cache folder, or None when caching is off."""
    env = os.environ.get("SCRNN_CACHE")
    if env is not None:
        return None if env.lower() in ("", "0", "off", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "scrnn-kit"
