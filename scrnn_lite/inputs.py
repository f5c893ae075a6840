"""What a command reads, whose files no output of it may replace: a checkpoint or a run
folder given as ``--model`` (every file a run writes there), and a data folder given as
``--data`` (every file under it, and every path shaped like a recording). The check itself
is :func:`~scrnn_lite.outputs.check_not_input`."""

from __future__ import annotations

import re
from pathlib import Path

from .checkpoint import BEST, LAST
from .outputs import Input, file_input, folder_input, real_path
from .run_folder import CONFIG, LOCK, RUN_FILES

# a recording of a data folder, present or not: S{n}/NAME.txt[.gz]
RECORDING_PATH = re.compile(r"S\d+/[^/]+\.txt(\.gz)?")


def model_inputs(spec: str) -> list[Input]:
    """A checkpoint, or a run folder: every file a run writes there is the model's."""
    from .evaluate import UNTRAINED

    if spec in UNTRAINED:
        return []
    if spec.startswith("pretrained:"):
        from .pretrained import pretrained_path

        return [file_input(f"the shipped checkpoint --model {spec}", pretrained_path(spec))]
    path = Path(spec).expanduser()
    run_names = (*RUN_FILES, LOCK)
    if path.is_dir():
        return [folder_input(f"a file of the run folder --model {spec}", path, run_names)]
    found = [file_input(f"the checkpoint --model {spec}", path)]
    if path.name in (LAST, BEST) or (path.parent / CONFIG).is_file():
        what = f"a file of the run folder of --model {spec}"
        found.append(folder_input(what, path.parent, run_names))
    return found


def data_inputs(spec: str) -> list[Input]:
    """A data folder: every file under it, and every path shaped like a recording."""
    if spec == "synthetic":
        return []
    root = real_path(spec)

    def below(relative: Path) -> bool:
        return (root / relative).is_file() or bool(RECORDING_PATH.fullmatch(relative.as_posix()))

    return [folder_input(f"a file of the data folder --data {spec}", root, below=below)]
