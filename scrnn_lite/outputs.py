"""Every file the kit writes: checked before the work that fills it, written atomically.

``check_output_path(path, flag)`` is called before a long computation (an evaluation, a
benchmark), so that a typo in ``--json`` costs seconds, not the computation.
``write_text`` / ``write_bytes`` / ``atomic_output`` then write through a temporary file
in the same folder and a rename: a full disk or a kill leaves the previous file (or no
file) in place, never a half-written one. Every failure is one
:class:`~scrnn_lite.errors.ConfigError` naming the flag and the path, in plain words:
the path is a folder, its folder is missing, it may not be written, the disk is full.
``check_not_input`` refuses an output that would replace a file the command reads (a
checkpoint, a file of a run folder, a recording), symbolic links and relative paths
resolved.

>>> write_text("results.json", "{}", flag="--json")          # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError

TMP_PREFIX = ".scrnn-tmp-"  # temporary files of atomic writes; a kill may leave one


def os_error_reason(e: OSError, path: Path) -> str:
    """What an ``OSError`` on writing ``path`` means, in words a user can act on."""
    parent = path.parent
    reasons = {
        errno.EISDIR: "is a folder; give a file name inside it",
        errno.ENOENT: f"the folder {parent} does not exist; create it first",
        errno.ENOTDIR: f"{parent} is not a folder",
        errno.EACCES: f"permission denied: this user may not write in {parent}",
        errno.EPERM: f"permission denied: this user may not write in {parent}",
        errno.EROFS: f"{parent} is on a read-only file system",
        errno.ENOSPC: "the disk is full (no space left on device)",
        errno.EDQUOT: "the disk quota is exceeded",
    }
    return reasons.get(e.errno, f"cannot be written ({e.strerror or e})")


def _error(flag: str, path: Path, reason: str) -> ConfigError:
    where = f"{flag} {path}" if flag else str(path)
    return ConfigError(f"{where}: {reason}")


def _nearest_existing(path: Path) -> Path:
    """``path`` itself or the closest of its parents that exists."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _stat_kind(path: Path, flag: str) -> str:
    """The kind of ``path``: "dir", "file", "other" or "absent". A folder that may not be
    looked into is an error (``Path.is_dir`` raises there, for a user without the
    permission)."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return "absent"
    except NotADirectoryError:
        return "absent"
    except PermissionError:
        reason = f"permission denied: this user may not look into {path.parent}"
        raise _error(flag, path, reason) from None
    except OSError as e:
        raise _error(flag, path, os_error_reason(e, path)) from None
    if stat.S_ISDIR(st.st_mode):
        return "dir"
    return "file" if stat.S_ISREG(st.st_mode) else "other"


def check_output_path(path: str | os.PathLike, flag: str = "") -> Path:
    """Refuse a file destination that cannot be written; returns it as a ``Path``.

    Checked: not a folder, its folder exists and is a folder, the user may write there
    (and may replace the file, when it exists), the disk has room left."""
    raw = os.fspath(path)
    path = Path(raw).expanduser()
    if raw.endswith(("/", os.sep)) or _stat_kind(path, flag) == "dir":
        raise _error(flag, path, os_error_reason(OSError(errno.EISDIR, ""), path))
    parent_kind = _stat_kind(path.parent, flag)
    if parent_kind == "absent":
        raise _error(flag, path, os_error_reason(OSError(errno.ENOENT, ""), path))
    if parent_kind != "dir":
        raise _error(flag, path, os_error_reason(OSError(errno.ENOTDIR, ""), path))
    _check_writable(path.parent, path, flag)
    return path


@dataclass(frozen=True)
class Input:
    """Something a command reads, whose files no output of it may replace: ``what`` names
    it for the message ("the checkpoint --model runs/x/best.pt"); ``covers`` says whether
    a resolved path is one of its files."""

    what: str
    covers: Callable[[Path], bool]
    folder: Path | None = None  # a folder input: no output folder may lie in it


def real_path(path: str | os.PathLike) -> Path:
    """``path`` absolute, with every symbolic link resolved (the file a write would hit)."""
    return Path(path).expanduser().resolve()


def file_input(what: str, path: str | os.PathLike) -> Input:
    target = real_path(path)
    return Input(what, lambda p: p == target)


def folder_input(what: str, folder: str | os.PathLike, names: Iterable[str] = (),
                 below: Callable[[Path], bool] | None = None) -> Input:  # fmt: skip
    """Files of ``folder``: those named ``names`` directly in it (present or not yet), and
    the paths under it that ``below`` (given the path relative to the folder) accepts."""
    root, names = real_path(folder), frozenset(names)

    def covers(p: Path) -> bool:
        if p.parent == root and p.name in names:
            return True
        return below is not None and p.is_relative_to(root) and below(p.relative_to(root))

    return Input(what, covers, root)


def check_not_input(path: str | os.PathLike, flag: str, inputs: Iterable[Input]) -> None:
    """Refuse an output that would replace a file the command reads."""
    target = real_path(path)
    for source in inputs:
        if source.covers(target):
            raise _error(
                flag,
                Path(path),
                f"that is {source.what}, which this command reads; an output never replaces "
                "an input: choose another file",
            )


def check_folder_not_input(folder: str | os.PathLike, flag: str, inputs: Iterable[Input]) -> None:
    """Refuse an output folder that is, or lies in, a folder the command reads (the data
    folder, a run folder given as --model): what it writes would mix with its input."""
    target = real_path(folder)
    for source in inputs:
        if source.folder is not None and target.is_relative_to(source.folder):
            where = "is" if target == source.folder else f"lies in {source.folder}, which is"
            what = source.what.removeprefix("a file of ")
            raise _error(
                flag,
                Path(folder),
                f"that {where} {what}, which this command reads; an output never goes into "
                "an input: choose a folder outside it",
            )


def check_output_folder(folder: str | os.PathLike, flag: str = "") -> Path:
    """Refuse an output folder that cannot be created or written; creates nothing.

    The folder may exist (then it must be a folder the user may write in) or not (then
    its nearest existing parent must be such a folder, so that it can be created)."""
    folder = Path(folder).expanduser()
    for base in (folder, *folder.parents):
        kind = _stat_kind(base, flag)
        if kind == "absent":
            continue
        if kind != "dir":
            what = "is a file" if base == folder else f"cannot be created: {base} is a file"
            raise _error(flag, folder, f"{what}, not a folder")
        _check_writable(base, folder, flag)
        return folder
    return folder


def _check_writable(folder: Path, path: Path, flag: str) -> None:
    """``os.access`` knows permissions and read-only mounts (a user who may write every
    file, root, passes the first); ``statvfs`` says whether any space is left."""
    if not os.access(folder, os.W_OK | os.X_OK):
        code = errno.EROFS if _read_only_mount(folder) else errno.EACCES
        raise _error(flag, path, os_error_reason(OSError(code, ""), folder / path.name))
    if _stat_kind(path, flag) == "file" and not os.access(path, os.W_OK):
        raise _error(flag, path, "permission denied: the file exists and may not be replaced")
    if _free_bytes(folder) == 0:
        raise _error(flag, path, os_error_reason(OSError(errno.ENOSPC, ""), path))


def _read_only_mount(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _free_bytes(folder: Path) -> int | None:
    """Bytes this user may still write on the folder's file system (root may use the
    reserved blocks too); None when the system cannot say."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    if st.f_blocks == 0:  # a pseudo file system (/proc, /sys) has no blocks to count
        return None
    blocks = st.f_bfree if os.geteuid() == 0 else st.f_bavail
    return blocks * st.f_frsize


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, flag: str = "", suffix: str = "") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed over ``path`` on success.

    On any failure the temporary file is removed and ``path`` keeps its old content; an
    ``OSError`` becomes a ``ConfigError`` naming ``flag``. ``suffix`` ends the temporary
    name, for writers that choose the format by the file's extension."""
    path = check_output_path(path, flag)
    try:
        fd, name = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{path.name}.", suffix=suffix,
                                    dir=path.parent)  # fmt: skip
        os.close(fd)
    except OSError as e:
        raise _error(flag, path, os_error_reason(e, path)) from None
    tmp = Path(name)
    try:
        yield tmp
        _fsync(tmp)
        mode = path.stat().st_mode & 0o7777 if path.exists() else _default_mode()
        os.chmod(tmp, mode)  # mkstemp makes the file private; a result is not
        os.replace(tmp, path)
    except OSError as e:
        raise _error(flag, path, os_error_reason(e, path)) from None
    finally:
        tmp.unlink(missing_ok=True)


def _fsync(path: Path) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_bytes(path: str | os.PathLike, data: bytes, flag: str = "") -> Path:
    """Write ``data`` to ``path`` atomically; returns the path written."""
    with atomic_output(path, flag) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return Path(path).expanduser()


def write_text(path: str | os.PathLike, text: str, flag: str = "") -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path written."""
    return write_bytes(path, text.encode("utf-8"), flag)


def append_line(path: str | os.PathLike, line: str, flag: str = "") -> None:
    """Append one line to a log. Not atomic (a kill can cut the line short: readers of
    logs repair a cut last line), but a full disk is a clear error."""
    path = Path(path)
    try:
        with open(path, "a", encoding="utf-8") as f:
            f.write(line.rstrip("\n") + "\n")
    except OSError as e:
        raise _error(flag, path, os_error_reason(e, path)) from None
