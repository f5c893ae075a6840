"""Opening a dataset by name: a Human3.6M folder, or synthetic motion held in memory.

Both kinds answer the same questions (``subjects``, ``actions()``, ``has``, ``load``,
``iter_recordings``), so the protocol and the training code never know which they hold.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import DataError
from .h36m import ACTIONS, H36MDataset, RecordingId, RecordingSet, subsample


class MemoryDataset(RecordingSet):
    """Recordings held in memory: ``{(subject, action, sub): frames [N, 99] at 50 Hz}``."""

    def __init__(self, recordings: dict[tuple[int, str, int], np.ndarray], name: str = "memory"):
        self.recordings = {k: np.asarray(v, dtype=np.float64) for k, v in recordings.items()}
        self.root = name

    def __repr__(self) -> str:
        return f"MemoryDataset({self.root!r}, subjects={self.subjects})"

    @property
    def subjects(self) -> list[int]:
        return sorted({s for s, _, _ in self.recordings})

    def actions(self, subject: int | None = None) -> list[str]:
        names = {a for s, a, _ in self.recordings if subject is None or s == subject}
        return [a for a in ACTIONS if a in names] + sorted(names - set(ACTIONS))

    def has(self, subject: int, action: str, sub: int) -> bool:
        return (subject, action, sub) in self.recordings

    def load(self, subject: int, action: str, sub: int, rate: int = 25) -> np.ndarray:
        try:
            frames = self.recordings[(subject, action, sub)]
        except KeyError:
            raise DataError(
                f"{self.root}: recording {RecordingId(subject, action, sub)} not found"
            ) from None
        return subsample(frames, rate)


def synthetic_dataset(seed: int = 0, **kwargs) -> MemoryDataset:
    """Seeded synthetic motion (:mod:`data_tools.synthetic`) as an in-memory dataset."""
    from .synthetic import generate

    return MemoryDataset(generate(seed=seed, **kwargs), name=f"synthetic(seed={seed})")


def open_dataset(spec: str | os.PathLike, seed: int = 0) -> H36MDataset | MemoryDataset:
    """``"synthetic"`` -> :func:`synthetic_dataset`; anything else is a data folder."""
    if str(spec) == "synthetic":
        return synthetic_dataset(seed)
    return H36MDataset(spec)


# what the protocol and the training read of a dataset
DATASET_METHODS = ("subjects", "actions", "has", "load", "iter_recordings")


def as_dataset(spec, seed: int = 0) -> RecordingSet:
    """A dataset as given, or the one a name opens (:func:`open_dataset`: a data folder or
    ``"synthetic"``); anything else is a DataError saying what was expected."""
    if isinstance(spec, str | os.PathLike):
        return open_dataset(spec, seed)
    missing = [m for m in DATASET_METHODS if not hasattr(spec, m)]
    if missing:
        raise DataError(
            "dataset must be a dataset (data_tools.dataset.open_dataset), a data folder or "
            f"'synthetic'; got {type(spec).__name__}, which has no {', '.join(missing)}"
        )
    return spec
