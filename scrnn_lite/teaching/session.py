"""The first cell of every notebook: :func:`setup`, and the data switch.

- :func:`setup` seeds, runs torch on one thread, fixes print precision and matplotlib
  defaults, so that a fresh run prints what the stored notebook shows.
- :func:`lesson_data` is the data switch: tiny synthetic motion by default; with the
  environment variable ``SCRNN_DATA=/path/to/h3.6m/dataset`` the same notebook runs on
  Human3.6M at larger settings. :func:`lesson_checkpoints` names the shipped checkpoints
  that go with that data.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass

import numpy as np
import torch

from data_tools.dataset import synthetic_dataset
from data_tools.errors import DataError
from data_tools.h36m import H36MDataset, RecordingSet

from .. import threads

DATA_ENV = "SCRNN_DATA"


# --- setup -----------------------------------------------------------------------------


def _kernel_shell():
    """The IPython shell when running inside a notebook kernel, else None."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with jupyterlab
        return None
    shell = get_ipython()
    return shell if getattr(shell, "kernel", None) is not None else None


def _matplotlib_defaults() -> None:
    """Small, fixed-size figures; inline pictures in a kernel whatever MPLBACKEND says.

    CI exports MPLBACKEND=Agg, which a kernel inherits: without the inline backend
    ``plt.show()`` would show nothing there and the stored pictures would not match.
    Outside a kernel (scripts, tests) the backend is left alone.
    """
    import matplotlib

    shell = _kernel_shell()
    if shell is not None:
        shell.run_line_magic("matplotlib", "inline")
    matplotlib.rcParams.update(
        {"figure.dpi": 90, "savefig.dpi": 90, "font.size": 9, "figure.max_open_warning": 0}
    )


def setup(seed: int = 0, *, precision: int = 4) -> None:
    """Seeds, threads, print precision and figure defaults: the first call of a notebook.

    Seeds Python's, numpy's global and torch's random generators with ``seed``, runs
    torch on one thread (the same sums in the same order on every run), prints tensors
    and arrays with ``precision`` decimals (no scientific notation), and sets matplotlib
    to small inline figures. Prints one line saying so and which data the notebook uses.
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    # one thread: the same sums in the same order on every run, and no spinning against
    # a second kernel or a training beside the notebook
    threads.install(threads.ThreadPolicy(1, "the notebooks' setup()"))
    torch.set_printoptions(precision=precision, sci_mode=False)
    np.set_printoptions(precision=precision, suppress=True, linewidth=100)
    _matplotlib_defaults()
    print(f"setup: seed {seed}, 1 torch thread, {precision} decimals; data: {_data_line()}")


# --- the data switch -------------------------------------------------------------------


@dataclass(frozen=True)
class LessonData:
    """The dataset of a lesson and the sizes that go with it.

    ``real`` is False for the synthetic motion of :mod:`data_tools.synthetic`. The
    protocol's test subject is 5 as in the paper; a Human3.6M folder without S5 (the
    release's test subject is often withheld) uses the validation subject 11 instead.
    ``clip_frames`` is how many 25 Hz frames a lesson plays or draws at most.
    """

    dataset: RecordingSet
    real: bool
    train_subjects: tuple[int, ...]
    test_subject: int
    windows: str
    clip_frames: int

    def __str__(self) -> str:
        kind = f"Human3.6M at {self.dataset.root}" if self.real else "synthetic motion"
        return (
            f"{kind}: subjects {self.dataset.subjects}, actions {self.dataset.actions()}; "
            f"training subjects {list(self.train_subjects)}, test subject {self.test_subject}"
        )


def _data_source() -> str | None:
    """The folder named by SCRNN_DATA, or None for the synthetic motion."""
    value = os.environ.get(DATA_ENV, "").strip()
    return None if value in ("", "synthetic") else value


def _data_line() -> str:
    source = _data_source()
    if source is None:
        return f"synthetic motion (set {DATA_ENV}=/path/to/h3.6m/dataset for Human3.6M)"
    return f"Human3.6M from {DATA_ENV}={source}"


def lesson_data(seed: int = 0) -> LessonData:
    """The lesson's dataset: synthetic motion (``seed``), or Human3.6M from SCRNN_DATA.

    The synthetic set is small and fast (4 actions, 10 s per recording); Human3.6M
    brings 15 actions and longer clips (``clip_frames``). A SCRNN_DATA that is not a
    data folder raises a DataError naming the variable.
    """
    source = _data_source()
    train = (1, 6, 7, 8, 9)
    if source is None:
        data = synthetic_dataset(seed)
        return LessonData(data, False, train, 5, "srnn8", clip_frames=125)
    try:
        data = H36MDataset(source)
    except DataError as e:
        raise DataError(f"{DATA_ENV}={source}: {e}") from None
    test = 5 if 5 in data.subjects else 11
    return LessonData(data, True, train, test, "srnn8", clip_frames=250)


def _trained_on_synthetic(entry: dict) -> bool:
    return str(entry.get("data", "")).startswith("synthetic")


def lesson_checkpoints(data: LessonData) -> list[str]:
    """The shipped checkpoints (:func:`scrnn_lite.pretrained.list_pretrained`) that go with
    the lesson's data: those trained on synthetic motion for the synthetic set, those
    trained on Human3.6M under SCRNN_DATA. One per model (the first the index lists; the
    others load by name with ``load_pretrained``). Without a Human3.6M checkpoint the
    synthetic ones stand in, and a line says that their scores on real motion say
    little. Prints which it took."""
    from ..pretrained import list_pretrained

    entries = list_pretrained()
    chosen = [e for e in entries if _trained_on_synthetic(e) != data.real]
    kind = "Human3.6M" if data.real else "synthetic motion"
    if data.real and not chosen:
        print("no shipped checkpoint was trained on Human3.6M: the synthetic ones stand in, "
              "and their scores on real motion say little (train one: scrnn train)")  # fmt: skip
        chosen, kind = [e for e in entries if _trained_on_synthetic(e)], "synthetic motion"
    names, models = [], set()
    for e in chosen:
        if e["model"] not in models:
            models.add(e["model"])
            names.append(e["name"])
    listed = ", ".join(f"{e['name']} ({e['model']})" for e in chosen if e["name"] in names)
    print(f"shipped checkpoints trained on {kind}: {listed or 'none'}")
    return names
