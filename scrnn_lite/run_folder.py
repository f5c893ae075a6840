"""A run's folder: the files a run writes there, the check that a new run starts in a folder
that holds none of them (nor the user's files), and the lock held while a run writes."""

from __future__ import annotations

import os
from pathlib import Path

from .checkpoint import BEST, LAST
from .errors import ConfigError
from .outputs import TMP_PREFIX

# what a run writes into its folder; anything else there is the user's
RUN_FILES = (LAST, BEST, "config.json", "meta.json", "stats.json", "log.jsonl",
             "metrics.json", "loss.png")  # fmt: skip
LOCK = ".scrnn-lock"


def check_fresh_folder(run_dir: Path, overwrite: bool = False) -> None:
    """A new run goes into a folder that holds nothing: neither a run's files (continue
    it with --resume, or replace them with --overwrite) nor files the kit did not write
    (refused even with --overwrite: they are the user's)."""
    if not run_dir.is_dir():
        return
    names = sorted(p.name for p in run_dir.iterdir()
                   if not p.name.startswith((TMP_PREFIX, LOCK)))  # fmt: skip
    ours = [n for n in names if n in RUN_FILES]
    theirs = [n for n in names if n not in RUN_FILES]
    if theirs:
        raise ConfigError(
            f"{run_dir} holds files the kit did not write ({', '.join(theirs[:5])}"
            f"{', ...' if len(theirs) > 5 else ''}); choose an empty or new --out folder"
        )
    if ours and not overwrite:
        raise ConfigError(
            f"{run_dir} holds a run already ({', '.join(ours)}); continue it with --resume "
            f"{run_dir}, start afresh with --overwrite, or choose another --out"
        )


class RunLock:
    """``run_dir/.scrnn-lock`` while a run writes into its folder: a second training into
    the same folder is refused; a lock whose process is gone (a kill) is taken over, and
    the temporary files that process left are removed."""

    def __init__(self, run_dir: Path):
        self.path = run_dir / LOCK
        self.held = False

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is not None and _alive(owner):
                    raise ConfigError(
                        f"{self.path.parent}: another training (process {owner}) is writing "
                        "to this folder; wait for it to end or choose another --out"
                    ) from None
                self.path.unlink(missing_ok=True)  # its process is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            self.held = True
            for tmp in self.path.parent.glob(f"{TMP_PREFIX}*"):  # left by a killed run
                tmp.unlink(missing_ok=True)
            return
        raise ConfigError(f"{self.path}: cannot take the folder's lock")

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True
