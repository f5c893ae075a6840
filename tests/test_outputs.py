"""Tests of scrnn_lite.outputs: every destination the kit writes is checked before the
work, written atomically, and each failure is one message naming the flag, the path and
the reason; the user's previous file is never lost.

Permissions do not bind root (CI runs the tests as root): there ``os.access`` is made
to answer as it would for another user; as another user the folder's mode is set."""

from __future__ import annotations

import errno
import os
import types
from pathlib import Path

import pytest

from scrnn_lite import outputs
from scrnn_lite.errors import ConfigError
from scrnn_lite.outputs import (
    append_line,
    atomic_output,
    check_output_folder,
    check_output_path,
    write_text,
)


def files_in(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def full_disk(monkeypatch) -> None:
    """The file system reports no free block (as ``statvfs`` does on a full disk)."""
    monkeypatch.setattr(
        os,
        "statvfs",
        lambda p: types.SimpleNamespace(
            f_blocks=100, f_bfree=0, f_bavail=0, f_frsize=4096, f_flag=0
        ),  # fmt: skip
    )


# --- the checks before the work ------------------------------------------------------


@pytest.mark.parametrize("case", ["folder", "trailing slash", "no parent", "parent is a file",
                                  "read-only folder", "read-only file", "full disk"])  # fmt: skip
def test_a_destination_that_cannot_be_written_is_named(tmp_path, monkeypatch, read_only, case):
    (tmp_path / "afile").write_text("mine")
    (tmp_path / "ro").mkdir()
    (tmp_path / "old.json").write_text("old")
    gone, afile, ro = tmp_path / "gone", tmp_path / "afile", tmp_path / "ro"
    target, reason = {
        "folder": (tmp_path, "is a folder; give a file name inside it"),
        "trailing slash": (f"{tmp_path}/new/", "is a folder; give a file name inside it"),
        "no parent": (gone / "x.json", f"the folder {gone} does not exist; create it first"),
        "parent is a file": (afile / "x.json", f"{afile} is not a folder"),
        "read-only folder": (ro / "x.json", f"permission denied: this user may not write in {ro}"),
        "read-only file": (tmp_path / "old.json",
                           "permission denied: the file exists and may not be replaced"),
        "full disk": (tmp_path / "x.json", "the disk is full (no space left on device)"),
    }[case]  # fmt: skip
    if case == "read-only folder":
        read_only(tmp_path / "ro")
    if case == "read-only file":
        if os.geteuid() == 0:
            real = os.access
            monkeypatch.setattr(os, "access", lambda p, m, **kw: Path(p) != target and real(p, m))
        else:
            target.chmod(0o444)
    if case == "full disk":
        full_disk(monkeypatch)
    before = files_in(tmp_path)
    with pytest.raises(ConfigError) as err:
        check_output_path(target, "--json")
    assert str(err.value) == f"--json {Path(target)}: {reason}"
    with pytest.raises(ConfigError) as err:  # the writer says the same, and writes nothing
        write_text(target, "new", "--json")
    assert str(err.value) == f"--json {Path(target)}: {reason}"
    assert files_in(tmp_path) == before


def test_a_writable_destination_passes_and_nothing_is_created(tmp_path):
    assert check_output_path(tmp_path / "x.json", "--json") == tmp_path / "x.json"
    (tmp_path / "x.json").write_text("old")
    assert check_output_path(str(tmp_path / "x.json"), "--json") == tmp_path / "x.json"
    assert files_in(tmp_path) == {"x.json": b"old"}


def test_output_folders_may_exist_or_be_creatable(tmp_path, read_only):
    assert check_output_folder(tmp_path) == tmp_path
    assert check_output_folder(tmp_path / "a" / "b", "--out") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # checked, not created
    (tmp_path / "afile").write_text("mine")
    (tmp_path / "ro").mkdir()
    read_only(tmp_path / "ro")
    afile, ro = tmp_path / "afile", tmp_path / "ro"
    cases = [
        (afile, "is a file, not a folder"),
        (afile / "run", f"cannot be created: {afile} is a file, not a folder"),
        (ro / "run", f"permission denied: this user may not write in {ro}"),
    ]
    for folder, reason in cases:
        with pytest.raises(ConfigError) as err:
            check_output_folder(folder, "--out")
        assert str(err.value) == f"--out {folder}: {reason}"
    assert (tmp_path / "afile").read_text() == "mine"


# --- atomic writes -------------------------------------------------------------------


def test_write_text_replaces_atomically_and_keeps_the_files_mode(tmp_path):
    path = tmp_path / "r.json"
    assert write_text(path, "one", "--json") == path
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    path.chmod(0o640)
    write_text(path, "two", "--json")
    assert path.read_text() == "two" and path.stat().st_mode & 0o777 == 0o640
    assert files_in(tmp_path) == {"r.json": b"two"}  # no temporary file left


def test_a_disk_that_fills_while_writing_keeps_the_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "metrics.json"
    path.write_text("the previous numbers")

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    with pytest.raises(ConfigError) as err:
        write_text(path, "x" * 10_000, "--json")
    assert str(err.value) == f"--json {path}: the disk is full (no space left on device)"
    assert files_in(tmp_path) == {"metrics.json": b"the previous numbers"}


def test_a_writer_that_fails_leaves_nothing_behind(tmp_path):
    path = tmp_path / "clip.gif"
    path.write_bytes(b"GIF89a old")
    with pytest.raises(ValueError, match="drawing failed"):
        with atomic_output(path, "--out", suffix=".gif") as tmp:
            assert tmp.parent == tmp_path and tmp.name.endswith(".gif")
            tmp.write_bytes(b"GIF89a half")
            raise ValueError("drawing failed")
    assert files_in(tmp_path) == {"clip.gif": b"GIF89a old"}


def test_appending_to_a_log_on_a_full_disk_is_a_clear_error(tmp_path, monkeypatch):
    log = tmp_path / "log.jsonl"
    append_line(log, '{"step": 1}')
    append_line(log, '{"step": 2}\n')
    assert log.read_text() == '{"step": 1}\n{"step": 2}\n'

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs, "open", full, raising=False)
    with pytest.raises(ConfigError) as err:
        append_line(log, '{"step": 3}', "run folder")
    assert str(err.value) == f"run folder {log}: the disk is full (no space left on device)"
    assert log.read_text() == '{"step": 1}\n{"step": 2}\n'


def test_a_pseudo_file_system_is_not_taken_for_a_full_disk(monkeypatch, tmp_path):
    monkeypatch.setattr(
        os,
        "statvfs",
        lambda p: types.SimpleNamespace(
            f_blocks=0, f_bfree=0, f_bavail=0, f_frsize=4096, f_flag=0
        ),  # fmt: skip
    )
    assert check_output_path(tmp_path / "x.json") == tmp_path / "x.json"
