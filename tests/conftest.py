"""Shared fixtures: an isolated parse cache, the real data (when H36M_ROOT names it),
small recording files written on the fly, and folders that may not be read or written."""

from __future__ import annotations

import errno
import gzip
import os
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(autouse=True, scope="session")
def one_thread():
    """One torch thread: the tests' tensors are tiny, where a second thread only adds
    contention, and a fixed thread count keeps float results identical run to run."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCRNN_THREADS", "1")  # the commands run in-process keep it too
        yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="session")
def isolated_cache(tmp_path_factory) -> Path:
    """Point ``SCRNN_CACHE`` at a fresh folder for the whole run: the tests never write to
    (or read stale entries from) the user's cache. One folder per run, so the real data
    is parsed once and then served from it."""
    folder = tmp_path_factory.mktemp("scrnn-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCRNN_CACHE", str(folder))
        yield folder


@pytest.fixture(scope="session")
def h36m_root() -> Path:
    """The real Human3.6M folder ``.../h3.6m/dataset``, or skip when H36M_ROOT is unset
    or does not name a folder."""
    value = os.environ.get("H36M_ROOT")
    if not value:
        pytest.skip("H36M_ROOT is not set")
    root = Path(value)
    if not root.is_dir():
        pytest.skip(f"H36M_ROOT={value} is not a folder")
    return root


def printed_text(cell) -> str:
    """Everything a code cell printed or rendered as text (Markdown as its source)."""
    parts = []
    for out in cell.get("outputs", []):
        if out.output_type == "stream":
            parts.append(out.text)
        elif "data" in out:
            parts.append(out.data.get("text/markdown", out.data.get("text/plain", "")))
    return "".join(parts)


@pytest.fixture(scope="session")
def run_on_h36m(h36m_root: Path):
    """``run(path) -> (text, notebook)``: a lesson run on a fresh kernel with
    ``SCRNN_DATA=H36M_ROOT``; the text is all its code cells printed or rendered."""
    import nbformat

    from scrnn_lite import notebooks
    from scrnn_lite.teaching import DATA_ENV

    def run(path: Path):
        env = notebooks.kernel_environment
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(notebooks, "kernel_environment",
                       lambda: {**env(), DATA_ENV: str(h36m_root)})  # fmt: skip
            nb = notebooks.execute(nbformat.read(path, as_version=4), path.parent)
        return "\n".join(printed_text(c) for c in nb.cells if c.cell_type == "code"), nb

    return run


@pytest.fixture(scope="session")
def expected_dir(h36m_root: Path) -> Path:
    """The reference scores beside the data: ``H36M_ROOT/../../expected``."""
    folder = h36m_root.parent.parent / "expected"
    if not folder.is_dir():
        pytest.skip(f"no reference scores at {folder}")
    return folder


@pytest.fixture(scope="session")
def h36m_dataset(h36m_root: Path):
    """The real data, read without the cache: a cached copy of the training subjects
    would put some 300 MB of .npy files in the temporary folder of every run."""
    from data_tools.h36m import H36MDataset

    return H36MDataset(h36m_root, use_cache=False)


def format_frames(frames: np.ndarray) -> bytes:
    """Frames [N, C] as the release writes them: 7 decimals, commas, one line each."""
    return b"".join((",".join(f"{v:.7f}" for v in row) + "\n").encode() for row in frames)


def write_recording(path: Path, frames: np.ndarray | bytes) -> Path:
    """Write frames (or raw text) to ``path``; gzip-compressed when it ends in ``.gz``."""
    text = frames if isinstance(frames, bytes) else format_frames(np.asarray(frames))
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(text, mtime=0))
    else:
        path.write_bytes(text)
    return path


@pytest.fixture(scope="session")
def write_file():
    """``write_file(path, frames_or_bytes)``: one recording file (``.txt`` or ``.txt.gz``)."""
    return write_recording


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


@pytest.fixture
def deny_access(monkeypatch):
    """``deny_access(folder)``: a folder this user may neither list nor enter (mode 000).

    Root may read anything (CI runs the tests as root), so there the refusal is
    simulated as the system gives it to any other user: ``os.listdir`` of the folder and
    ``os.stat`` of anything inside it raise ``PermissionError``. As another user the
    folder's mode is really set to 000 (and restored afterwards)."""
    restore: list[tuple[Path, int]] = []
    denied: list[Path] = []

    def inside(p, including_self: bool) -> bool:
        if not isinstance(p, str | bytes | os.PathLike):
            return False  # a file descriptor
        path = Path(os.fsdecode(p)).absolute()
        return any(d in path.parents or (including_self and path == d) for d in denied)

    def guard(real, including_self: bool):
        def call(p, *args, **kwargs):
            if inside(p, including_self):
                raise PermissionError(errno.EACCES, "Permission denied", os.fsdecode(p))
            return real(p, *args, **kwargs)

        return call

    def deny(folder) -> None:
        folder = Path(folder).absolute()
        if os.geteuid() != 0:
            restore.append((folder, folder.stat().st_mode))
            folder.chmod(0)
            return
        if not denied:
            monkeypatch.setattr(os, "listdir", guard(os.listdir, including_self=True))
            monkeypatch.setattr(os, "scandir", guard(os.scandir, including_self=True))
            monkeypatch.setattr(os, "stat", guard(os.stat, including_self=False))
        denied.append(folder)

    yield deny
    for folder, mode in restore:
        folder.chmod(mode)


@pytest.fixture
def read_only(monkeypatch):
    """``read_only(folder)``: a folder this user may read but not write in."""
    restore = []

    def deny(folder: Path) -> None:
        if os.geteuid() != 0:
            restore.append((folder, folder.stat().st_mode))
            folder.chmod(0o555)
            return
        real = os.access
        monkeypatch.setattr(
            os,
            "access",
            lambda p, mode, **kw: False if Path(p) == folder and mode & os.W_OK else real(p, mode),
        )

    yield deny
    for folder, mode in restore:
        folder.chmod(mode)
