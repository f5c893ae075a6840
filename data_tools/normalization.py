"""Normalisation statistics over the training subjects, as in the protocol.

One mean and one (population) standard deviation per value of the 99-d frame, over all
frames of the training recordings at the full 50 Hz rate, all actions pooled. Values
whose std is below 1e-4 are *ignored*: models neither see nor predict them, and their
std is replaced by 1 so that dividing is harmless. On the H3.6M release the ignored set
is exactly the 45 always-zero values.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .errors import DataError
from .h36m import H36MDataset

STD_FLOOR = 1e-4


@dataclass(frozen=True)
class NormStats:
    """Per-value mean [99] and std [99] (1 where ignored) and the ignored mask [99]."""

    mean: np.ndarray
    std: np.ndarray
    ignored: np.ndarray  # bool [99]

    @property
    def used_dims(self) -> np.ndarray:
        """Indices of the modelled (not ignored) values, increasing."""
        return np.flatnonzero(~self.ignored)

    def normalize(self, frames):
        """(x - mean) / std, any leading shape; numpy or torch."""
        return (frames - self._like(self.mean, frames)) / self._like(self.std, frames)

    def unnormalize(self, z):
        """z * std + mean, with ignored values set to their mean."""
        x = z * self._like(self.std, z) + self._like(self.mean, z)
        keep = self._like((~self.ignored).astype(np.float64), z)
        return x * keep + self._like(self.mean, z) * (1 - keep)

    @staticmethod
    def _like(a: np.ndarray, ref):
        if isinstance(ref, np.ndarray):
            return a
        import torch

        return torch.as_tensor(a, dtype=ref.dtype, device=ref.device)

    def to_dict(self) -> dict:
        return {
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "ignored": self.ignored.astype(int).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> NormStats:
        try:
            return cls(
                np.asarray(d["mean"], dtype=np.float64),
                np.asarray(d["std"], dtype=np.float64),
                np.asarray(d["ignored"], dtype=bool),
            )
        except KeyError as e:
            raise DataError(f"normalisation statistics lack the key {e}") from None

    def save(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.to_dict(), f)

    @classmethod
    def load(cls, path) -> NormStats:
        with open(path) as f:
            return cls.from_dict(json.load(f))


def stats_from_frames(frames: np.ndarray) -> NormStats:
    """Statistics of a pooled array of frames [N, 99]."""
    frames = np.asarray(frames, dtype=np.float64)
    mean = frames.mean(0)
    std = frames.std(0)  # population std, as numpy's default (ddof = 0)
    ignored = std < STD_FLOOR
    std = np.where(ignored, 1.0, std)
    return NormStats(mean, std, ignored)


def compute_stats(
    dataset: H36MDataset, subjects: Iterable[int], actions: Iterable[str] | None = None
) -> NormStats:
    """Statistics over every present recording of ``subjects`` x ``actions`` at 50 Hz."""
    subjects = list(subjects)
    chunks = [frames for _, frames in dataset.iter_recordings(subjects, actions, rate=50)]
    if not chunks:
        which = "" if actions is None else f" and actions {list(actions)}"
        raise DataError(
            f"{dataset.root}: no recordings of subjects {subjects}{which} to compute "
            f"statistics from (the dataset has subjects {dataset.subjects}, actions "
            f"{dataset.actions()})"
        )
    return stats_from_frames(np.concatenate(chunks))
