"""A run's folder: the files a run writes there, the check that a new run starts in a folder
that holds none of them (nor the user's files), the check that a resumed run's config.json
was not edited, and the lock held while a run writes (its holder's process id, start time
and host)."""

from __future__ import annotations

import json
import os
import shlex
import socket
import weakref
from dataclasses import dataclass
from pathlib import Path

from .checkpoint import BEST, LAST
from .config import RESUMABLE_KEYS, RunConfig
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


CONFIG = "config.json"


def check_config_file(path: Path, ckpt: dict, run: RunConfig) -> None:
    """A resumed run takes its config from last.pt and rewrites ``config.json``: an edit of
    the file would be lost without a word, so it is refused, naming the keys and how to
    make the change. The file may also hold the config the run resumes with (written by
    a resumed run stopped before its next checkpoint)."""
    if not path.is_file():
        return
    try:
        text = path.read_text(encoding="utf-8")
        data = json.loads(text)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: cannot be read as a run config ({e}); undo the edit") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a run config (a JSON {type(data).__name__}); undo the edit")
    in_file = _flat(RunConfig.from_dict(data, where=str(path)).to_dict())
    resumed = _flat(run.to_dict())
    saved = _flat(RunConfig.from_dict(ckpt["config"], where=ckpt.get("path", LAST)).to_dict())
    if in_file in (saved, resumed):
        return
    changed = [k for k in sorted(in_file) if not _same(in_file[k], resumed.get(k))]
    shown = "; ".join(f"{k} is {_value(in_file[k])} in the file, {_value(resumed.get(k))} in "
                      "the run" for k in changed)  # fmt: skip
    flags = " ".join(f"--set {k}={_value(in_file[k])}" for k in changed if k in RESUMABLE_KEYS)
    others = [k for k in changed if k not in RESUMABLE_KEYS]
    how = [f"resume with {flags}"] if flags else []
    if others:
        how.append(f"train a new run for {', '.join(others)} (--config {path} --out NEW)")
    raise ConfigError(
        f"{path}: edited since the run wrote it ({shown}); a resumed run takes its config "
        f"from {LAST} and rewrites this file, so the edit would be lost. To make the change, "
        f"{' or '.join(how)}; else undo the edit"
    )


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
    return out


def _value(v) -> str:
    """A value as ``--set`` reads it."""
    return v if isinstance(v, str) else json.dumps(v)


def _same(a, b) -> bool:
    return a == b or (isinstance(a, list | tuple) and list(a) == list(b or []))


class RunLock:
    """``run_dir/.scrnn-lock`` while a run writes into its folder: a second training into
    the same folder is refused; a lock whose process is gone (a kill) is taken over, and
    the temporary files that process left are removed.

    The lock holds the process id, its start time and the host (:class:`LockOwner`): a
    process id that the system has given to another process since is no holder."""

    def __init__(self, run_dir: Path, name: str = LOCK):
        self.path = run_dir / name
        self.held = False
        self._release_at_exit = None

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = LockOwner.read(self.path)
                if owner is not None and owner.holds() is not False:
                    raise ConfigError(self._held_by(owner)) from None
                self.path.unlink(missing_ok=True)  # its process is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(LockOwner.this_process().to_text())
            self.held = True
            # a Trainer dropped without run() or close() (a notebook) still lets go
            self._release_at_exit = weakref.finalize(self, self.path.unlink, missing_ok=True)
            for tmp in self.path.parent.glob(f"{TMP_PREFIX}*"):  # left by a killed run
                tmp.unlink(missing_ok=True)
            return
        raise ConfigError(f"{self.path}: cannot take the folder's lock")

    def _held_by(self, owner: LockOwner) -> str:
        where = "" if owner.host in (None, socket.gethostname()) else f" on {owner.host}"
        return (
            f"{self.path.parent}: another training (process {owner.pid}{where}) is writing to "
            "this folder; wait for it to end or choose another --out. If no training runs "
            f"there, remove its lock: rm {shlex.quote(str(self.path))}"
        )

    def release(self) -> None:
        if self.held:
            self._release_at_exit.detach()
            self.path.unlink(missing_ok=True)
            self.held = False


@dataclass(frozen=True)
class LockOwner:
    """Who holds a lock: process id, start time (clock ticks after boot, from
    ``/proc/<pid>/stat``; None where the system does not say) and host name."""

    pid: int
    start: int | None = None
    host: str | None = None

    @classmethod
    def this_process(cls) -> LockOwner:
        return cls(os.getpid(), process_start(os.getpid()), socket.gethostname())

    def to_text(self) -> str:
        return f"{self.pid} {'-' if self.start is None else self.start} {self.host}\n"

    @classmethod
    def read(cls, path: Path) -> LockOwner | None:
        """The owner written in ``path``; a lock of the process id alone (written by hand,
        or by an earlier version) reads as such. None when it says nothing usable (a
        kill between creating and writing it)."""
        try:
            words = path.read_text().split()
            pid = int(words[0])
        except (OSError, ValueError, IndexError):
            return None
        start = int(words[1]) if len(words) > 1 and words[1].isdigit() else None
        return cls(pid, start, words[2] if len(words) > 2 else None)

    def holds(self) -> bool | None:
        """True while the process that took the lock runs, False once it is gone (its
        process id free, or another process's now), None when that cannot be seen here
        (a process of another host)."""
        if self.host is not None and self.host != socket.gethostname():
            return None
        if self.start is not None and process_start(os.getpid()) is not None:
            return process_start(self.pid) == self.start
        return _alive(self.pid)


def process_start(pid: int) -> int | None:
    """When process ``pid`` started, in clock ticks after boot; None when there is no such
    process or the system has no ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        # the command name (2nd field) may hold spaces and parentheses: count from after it
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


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
