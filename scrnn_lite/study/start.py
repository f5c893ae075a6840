"""``scrnn reproduce``: one study into one folder, its runs one after another, in
``--jobs`` side by side, or under ``torchrun`` data-parallel."""

from __future__ import annotations

import os
import shlex
import socket
from pathlib import Path

from ..errors import ConfigError
from ..run_folder import RunLock
from .jobs import run_parallel
from .presets import preset
from .running import Study, init_distributed


def reproduce(
    preset_name: str,
    out: str | os.PathLike,
    data: str,
    only=None,
    dataset=None,
    progress: bool = True,
    say=print,
    iterations: int | None = None,
    jobs: int = 1,
    seed: int | None = None,
) -> dict:
    """Run the study (``only``: some of its runs, a list or "a,b") into ``out``; returns the
    failed runs.
    ``iterations`` scales the preset's budget (and its schedule) to that many steps;
    ``jobs`` runs that many side by side, each in a process of its own."""
    only = [n for n in only.split(",") if n] if isinstance(only, str) else only
    jobs = _count(jobs, "jobs")
    iterations = None if iterations is None else _count(iterations, "iterations")
    seed = None if seed is None else _count(seed, "seed")
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give a number of runs at a time >= 1")
    if jobs > 1 and int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ConfigError("--jobs: not under torchrun (there each run is already data-parallel)")
    if jobs > 1 and dataset is not None:
        raise ConfigError("--jobs: each job opens the data itself; give it by path")
    started = init_distributed()
    try:
        p = preset(preset_name)
        p = p.scaled(iterations) if iterations is not None else p
        p = p.with_seed(seed) if seed is not None else p
        study = Study(p, out, data, dataset=dataset, progress=progress, say=say)
        lock = StudyLock(study.out) if study.rank == 0 else None
        if lock is not None:
            lock.acquire()
        try:
            if jobs > 1:
                return run_parallel(study, only, jobs)
            return study.run(only)
        finally:
            if lock is not None:
                lock.release()
    finally:
        if started:
            import torch.distributed as dist

            dist.destroy_process_group()


def _count(value, name: str) -> int:
    """A whole number given as such or as its digits (``"2"``), else a clear error (the
    range is checked where the number is used)."""
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}={value!r}: give a whole number")
    return value


class StudyLock(RunLock):
    """``DIR/.scrnn-study-lock`` while ``scrnn reproduce`` runs a study in DIR: a second
    one into the same folder is told a study is running there (not that one of its runs
    is held), and a lock whose process is gone is taken over."""

    NAME = ".scrnn-study-lock"

    def __init__(self, out: Path):
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--out {out}: cannot make the study folder ({e.strerror})") from None
        super().__init__(out, self.NAME)

    def _held_by(self, owner) -> str:
        where = "" if owner.host in (None, socket.gethostname()) else f" on {owner.host}"
        return (
            f"{self.path.parent}: a study is running in this folder (scrnn reproduce, process "
            f"{owner.pid}{where}); wait for it to end, or stop it (Ctrl-C there, or kill "
            f"{owner.pid}), then run this again; each run continues from its last "
            f"checkpoint. If no study runs there, remove its lock: rm "
            f"{shlex.quote(str(self.path))}"
        )
