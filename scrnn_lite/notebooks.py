"""The lessons' notebooks: student copies and fresh outputs (``scrnn notebooks ...``).

**Student copies.** An exercise's solution is a code cell tagged ``solution`` that holds
functions (and, if need be, imports and comments). The student copy keeps every cell but
clears all outputs, and in each solution cell keeps each function's ``def`` line and
docstring and replaces the rest of its body with
``raise NotImplementedError("Exercise: write <name>")``; the cell's tag becomes
``exercise``. The self-check after it (:mod:`scrnn_lite.teaching`) then reports "not
written yet", and the cells after it go on with the library's function, so the whole
copy runs. A student's copy is never replaced: a file in the destination that is not
the fresh copy (a student's work) is refused, naming it, and so is a symbolic link.

**Regenerating.** :func:`regenerate` runs each notebook top to bottom on a fresh kernel
of this Python (nbclient) in the notebook's folder and stores the outputs, with no
timing metadata. The stored outputs are those of the synthetic data: ``SCRNN_DATA`` is
removed from the kernel's environment, and widgets get ids in the order they were made,
so that a notebook whose outputs did not change is written byte for byte as before.
A kernel that dies is reported with the cell it ran, how it ended (a signal, an exit
status) and what it last said (after a fatal signal, the Python stack of the thread that
took it), and the notebook is left as it was.
The tests (nbval) run every notebook the same
way and compare its outputs with the stored ones, so a notebook whose code changed
without regenerating fails them.
"""

from __future__ import annotations

import ast
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

from .errors import ConfigError
from .outputs import check_output_folder, check_output_path, write_text

SOLUTION_TAG = "solution"
EXERCISE_TAG = "exercise"
KERNEL_NAME = "scrnn-kit-this-python"
CELL_TIMEOUT_S = 600


def default_folder() -> Path:
    """The kit's ``notebooks/`` folder (beside the packages in a clone of the kit)."""
    return Path(__file__).resolve().parent.parent / "notebooks"


def find_notebooks(folder: str | os.PathLike | None = None) -> list[Path]:
    """The lessons ``NN_*.ipynb`` of ``folder`` (default: :func:`default_folder`), sorted."""
    folder = Path(folder) if folder is not None else default_folder()
    if not folder.is_dir():
        raise ConfigError(f"no notebooks folder at {folder} (pass --notebooks DIR)")
    found = sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb"))
    if not found:
        raise ConfigError(f"{folder}: no notebooks named NN_*.ipynb")
    return found


# --- student copies --------------------------------------------------------------------


def _stub_line(name: str, indent: str) -> str:
    return f'{indent}raise NotImplementedError("Exercise: write {name}")'


def stub_source(source: str, where: str = "cell") -> str:
    """The student version of a solution cell: function bodies after their docstrings
    become ``raise NotImplementedError(...)``; everything else is kept line for line.

    A solution cell holds only functions, imports and comments; anything else would
    run in the student copy with the solution in it, so it is refused (ConfigError
    naming ``where``).
    """
    try:
        tree = ast.parse(source)
    except SyntaxError as e:
        raise ConfigError(f"{where}: the solution does not parse ({e})") from None
    lines = source.splitlines()
    cuts = []  # (first line to drop, last line to drop, replacement), 1-based, inclusive
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            continue
        if not isinstance(node, ast.FunctionDef):
            raise ConfigError(
                f"{where}: a solution cell holds functions (and imports) only; "
                f"line {node.lineno} is something else ({type(node).__name__})"
            )
        body = node.body
        has_doc = (
            isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        )
        first = body[0].end_lineno + 1 if has_doc else body[0].lineno
        indent = " " * body[0].col_offset
        cuts.append((first, node.end_lineno, _stub_line(node.name, indent)))
    if not cuts:
        raise ConfigError(f"{where}: a solution cell defines no function")
    for first, last, replacement in reversed(cuts):
        lines[first - 1 : last] = [replacement]
    return "\n".join(lines)


def student_copy(nb, where: str = "notebook"):
    """A student copy of notebook ``nb`` (nbformat): stubs, no outputs, no widget state.

    Returns ``(copy, names)``, ``names`` being the functions the student writes.
    """
    import nbformat

    copy = nbformat.from_dict(nb)
    copy.metadata.pop("widgets", None)
    names = []
    for index, cell in enumerate(copy.cells):
        if cell.cell_type != "code":
            continue
        cell.outputs = []
        cell.execution_count = None
        cell.metadata.pop("execution", None)
        tags = cell.metadata.get("tags", [])
        if SOLUTION_TAG in tags:
            cell.source = stub_source(cell.source, f"{where}, cell {index}")
            names += [n.name for n in ast.parse(cell.source).body if isinstance(n, ast.FunctionDef)]
            cell.metadata["tags"] = [EXERCISE_TAG if t == SOLUTION_TAG else t for t in tags]
    return copy, names


def write_student_copies(out: str | os.PathLike, folder=None) -> list[tuple[Path, list[str]]]:
    """Write a student copy of every lesson of ``folder`` into ``out`` (created as needed).

    Returns each written path with its exercises' function names. Every lesson is read
    and stubbed, and every destination checked, before the first copy is written: a bad
    lesson writes nothing. A copy a student may have changed is never replaced: a file
    in ``out`` that differs from its fresh copy is refused, naming it, as is a symbolic
    link (writing through it could replace the solutions it points to) and the folder of
    the notebooks themselves.
    """
    sources = find_notebooks(folder)
    out = check_output_folder(out, "OUT")
    if out.resolve() == sources[0].parent.resolve():
        raise ConfigError(f"{out}: that is the notebooks' own folder; choose another OUT")
    copies = []
    for path in sources:
        copy, names = student_copy(read_notebook(path), path.name)
        copies.append((out / path.name, notebook_text(copy), names))
    _check_student_targets(out, [(target, text) for target, text, _ in copies])
    out.mkdir(parents=True, exist_ok=True)
    for target, text, _ in copies:
        write_text(target, text, "OUT")
    return [(target, names) for target, _, names in copies]


def _check_student_targets(out: Path, copies: list[tuple[Path, str]]) -> None:
    """Refuse links, and files that are not the copy about to be written (a student's
    work, or a copy of an earlier version of the lessons): nothing is replaced."""
    for target, _ in copies:
        if target.is_symlink():
            raise ConfigError(
                f"{target}: a symbolic link (to {os.readlink(target)}); student copies are "
                "never written through a link: remove it, or choose another OUT"
            )
    differ = [t.name for t, text in copies if t.exists() and not _holds(t, text)]
    if differ:
        raise ConfigError(
            f"{out}: {', '.join(differ)} differ from fresh student copies (a student's work, "
            "or copies of other lessons); nothing was written. Move them away, or choose "
            "another OUT"
        )


def _holds(path: Path, text: str) -> bool:
    try:
        return path.is_file() and path.read_bytes() == text.encode("utf-8")
    except OSError:
        return False


def read_notebook(path: Path):
    """A notebook file as nbformat version 4; anything else is a ConfigError naming it."""
    import nbformat

    try:
        text = Path(path).read_text(encoding="utf-8")
        data = json.loads(text)
    except OSError as e:
        raise ConfigError(f"{path}: cannot be read ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a notebook (not UTF-8 text)") from None
    except json.JSONDecodeError as e:
        raise ConfigError(
            f"{path}, line {e.lineno}, column {e.colno}: not a notebook (not valid JSON: {e.msg})"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        raise ConfigError(f'{path}: not a notebook (a JSON object with a list of "cells")')
    try:
        return nbformat.reads(text, as_version=4)
    except Exception as e:  # nbformat's conversions raise anything on a malformed notebook
        raise ConfigError(f"{path}: not a notebook ({type(e).__name__}: {e})") from None


def notebook_text(nb) -> str:
    """The bytes ``nbformat.write`` would store, to be written atomically."""
    import nbformat

    text = nbformat.writes(nb)
    return text if text.endswith("\n") else text + "\n"


# --- running notebooks -----------------------------------------------------------------


def _kernel_manager():
    """A kernel manager whose kernel is this Python (not whatever "python3" names)."""
    import ipykernel.kernelspec
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager

    class ThisPython(KernelSpecManager):
        def get_kernel_spec(self, kernel_name):
            if kernel_name == KERNEL_NAME:
                spec = ipykernel.kernelspec.get_kernel_dict()
                return self.kernel_spec_class(resource_dir=ipykernel.kernelspec.RESOURCES, **spec)
            return super().get_kernel_spec(kernel_name)

    return AsyncKernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=ThisPython())


def kernel_environment() -> dict[str, str]:
    """This process's environment without SCRNN_DATA: stored outputs are synthetic."""
    from .teaching import DATA_ENV

    env = dict(os.environ)
    env.pop(DATA_ENV, None)
    return env


class KernelDied(RuntimeError):
    """The kernel process ended while it ran a cell: ``cell_index`` is that cell,
    ``status`` how it ended (``"killed by SIGSEGV"``, ``"exit status 1"``) and
    ``last_words`` what it last said: after a fatal signal, the Python stack of the thread
    that took it (the kernel runs :mod:`faulthandler`), else the end of its stderr."""

    def __init__(self, cell_index: int | None, status: str, last_words: str):
        self.cell_index, self.status, self.last_words = cell_index, status, last_words
        where = f"cell {cell_index}" if cell_index is not None else "starting"
        said = f"; its last words:\n{last_words}" if last_words else "; it wrote nothing"
        super().__init__(f"the kernel died in {where} ({status}){said}")


# what every kernel of this Python writes when it starts: no clue to why one died
_KERNEL_NOTICES = ("Kernel is running over TCP without encryption",)


def _how_it_ended(km) -> str:
    process = getattr(km.provisioner, "process", None)  # the kernel's Popen
    code = process.poll() if process is not None else None
    if code is None:
        return "exit status unknown"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def _last_words(dump: Path, log, lines: int = 30) -> str:
    """What a dead kernel last said: of a fatal signal's dump (every thread's stack), its
    first line and the stack of the thread that took the signal; else the end of its
    stderr."""
    said = dump.read_text(errors="replace").splitlines() if dump.exists() else []
    current = next((i for i, line in enumerate(said) if line.startswith("Current thread")), None)
    if said and current is not None:
        stack = [said[current]]
        for line in said[current + 1 :]:
            if not line.startswith("  "):
                break
            stack.append(line)
        return "\n".join([said[0], *stack][:lines])
    log.seek(0)
    said = [line for line in [*said, *log.read().splitlines()]
            if line.strip() and not any(n in line for n in _KERNEL_NOTICES)]  # fmt: skip
    return "\n".join(said[-lines:])


def execute(nb, folder: str | os.PathLike, *, timeout: int = CELL_TIMEOUT_S):
    """Run notebook ``nb`` (nbformat, changed in place) top to bottom on a fresh kernel
    whose working folder is ``folder``. A cell that raises stops it with
    ``nbclient.exceptions.CellExecutionError``, its ``cell_index`` the failing cell's; a
    kernel that dies stops it with :class:`KernelDied`, which says how and what the
    kernel last wrote. Returns ``nb``."""
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, DeadKernelError

    km = _kernel_manager()
    client = NotebookClient(
        nb,
        km=km,
        timeout=timeout,
        record_timing=False,
        resources={"metadata": {"path": str(folder)}},
    )
    started: list[int] = []
    client.on_cell_execute = lambda cell, cell_index: started.append(cell_index)
    # The kernel's stderr is no output of the notebook, but it is kept: when a kernel
    # dies, its last lines are the one clue to why. A fatal signal's Python stack goes to
    # a file of its own, named to the kernel before any cell runs: the kernel forwards
    # what is written to its stderr descriptor through a thread that dies with it.
    with tempfile.TemporaryDirectory(prefix="scrnn-kernel-") as logs:
        dump = Path(logs) / "fatal.txt"
        client.extra_arguments = [
            f"--IPKernelApp.exec_lines=__import__('faulthandler').enable(open({str(dump)!r}, 'w'))"
        ]
        with open(Path(logs) / "stderr.txt", "w+", encoding="utf-8", errors="replace") as log:
            try:
                client.execute(env=kernel_environment(), stderr=log)
            except CellExecutionError as e:
                e.cell_index = started[-1] if started else None  # the cell that failed
                raise
            except DeadKernelError:
                cell = started[-1] if started else None
                raise KernelDied(cell, _how_it_ended(km), _last_words(dump, log)) from None
            finally:
                _shut_down(km)
    return nb


def _shut_down(km) -> None:
    """Stop the kernel ``execute`` started: a client given its kernel manager leaves the
    kernel running, and every lesson run would leave one more process behind."""
    from jupyter_core.utils import run_sync

    if run_sync(km.is_alive)():
        run_sync(km.shutdown_kernel)(now=True)


WIDGET_STATE = "application/vnd.jupyter.widget-state+json"


def merged_streams(nb):
    """Each cell's consecutive prints to one stream stored as one output (nb changed in
    place, returned): how a kernel splits them depends on when it flushes, so on the
    machine's load, and a notebook whose text did not change is stored as before."""
    for cell in nb.cells:
        merged = []
        for out in cell.get("outputs", []):
            prev = merged[-1] if merged else {}
            same = prev.get("output_type") == "stream" and prev.get("name") == out.get("name")
            if out.get("output_type") == "stream" and same:
                prev["text"] = "".join(prev["text"]) + "".join(out["text"])
            else:
                merged.append(out)
        if "outputs" in cell:
            cell["outputs"] = merged
    return nb


def stable_widget_ids(nb):
    """Name the stored widgets 0, 1, 2, ... in the order they were made (nb changed in
    place, returned). A kernel gives widgets random ids; renamed, a notebook whose
    outputs did not change is stored byte for byte as before."""
    import nbformat

    state = nb.metadata.get("widgets", {}).get(WIDGET_STATE, {}).get("state", {})
    if not state:
        return nb
    text = nbformat.writes(nb)
    for n, model_id in enumerate(list(state)):
        text = text.replace(model_id, f"{n:032x}")  # same length and form as the random ids
    renamed = nbformat.reads(text, as_version=4)
    nb.clear()
    nb.update(renamed)
    return nb


def _regenerate_apart(path: Path, progress: bool) -> float:
    """:func:`regenerate` of one notebook in a process of its own; the seconds it took."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "scrnn_lite.cli", "notebooks", "regenerate", str(path)],
        capture_output=True, text=True,
    )  # fmt: skip
    said = strip_ansi(done.stderr.strip())
    if done.returncode != 0:
        prefix = "scrnn notebooks: error: "
        if prefix in said:  # the child's error names the notebook already
            raise ConfigError(said[said.index(prefix) + len(prefix) :])
        last = said.splitlines()[-1] if said else "no message"
        raise ConfigError(f"{path}: regenerating failed (exit status {done.returncode}): {last}")
    if progress:
        print(said, file=sys.stderr)
    return time.perf_counter() - start


ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]")


def strip_ansi(text: str) -> str:
    """``text`` without terminal colour codes (a kernel colours its tracebacks)."""
    return ANSI_ESCAPE.sub("", text)


def _cell_failed(path: Path, error) -> ConfigError:
    index = getattr(error, "cell_index", None)
    where = f"{path}, cell {index}" if index is not None else str(path)
    return ConfigError(
        f"{where}: a cell failed ({error.ename}: {strip_ansi(error.evalue)}), the notebook is "
        f"left as it was\n{strip_ansi(str(error))}"
    )


def _check_notebook_path(path: Path) -> None:
    if path.is_symlink():
        raise ConfigError(
            f"{path}: a symbolic link; regenerate the notebook it points to "
            f"({path.resolve()}), a link is never written through"
        )
    if not path.is_file():
        raise ConfigError(f"{path}: no such notebook")


def regenerate(paths: Iterable[str | os.PathLike], *, progress: bool = True) -> list[float]:
    """Re-run each notebook on a fresh kernel and store its outputs (atomically: a full
    disk or a kill leaves the notebook as it was); the seconds each took."""
    from .teaching import DATA_ENV

    if progress and os.environ.get(DATA_ENV):
        print(f"note: {DATA_ENV} is ignored here; stored outputs are those of the synthetic data")
    from nbclient.exceptions import CellExecutionError

    paths = [Path(p) for p in paths]
    for path in paths:
        _check_notebook_path(path)
        check_output_path(path)
    notebooks = [read_notebook(path) for path in paths]
    if len(paths) > 1:  # one process per notebook: a second kernel in one process can die
        return [_regenerate_apart(path, progress) for path in paths]
    seconds = []
    for path, nb in zip(paths, notebooks):
        start = time.perf_counter()
        try:
            execute(nb, path.parent)
        except CellExecutionError as e:
            raise _cell_failed(path, e) from None
        except KernelDied as e:
            raise ConfigError(f"{path}: {e}; the notebook is left as it was") from None
        seconds.append(time.perf_counter() - start)
        write_text(path, notebook_text(stable_widget_ids(merged_streams(nb))))
        if progress:
            print(f"{path}: {len(nb.cells)} cells, run in {seconds[-1]:.1f} s", file=sys.stderr)
    return seconds


# JupyterLab's settings for the lessons: its question about news over the first notebook,
# and its update check (a workshop room is often offline), answered "no" beforehand
LAB_SETTINGS = Path(__file__).resolve().parent / "jupyter"


def lab_command(folder: str | os.PathLike | None = None, extra: Iterable[str] = ()) -> list[str]:
    """The command that opens JupyterLab on ``folder`` (default: the kit's lessons) with
    the kit's settings (``scrnn_lite/jupyter/overrides.json``); ``extra``: JupyterLab's own
    options, passed on."""
    root = Path(folder) if folder is not None else default_folder()
    if not root.is_dir():
        raise ConfigError(f"{root}: no such folder to open in JupyterLab")
    return [sys.executable, "-m", "jupyterlab", str(root),
            f"--LabApp.app_settings_dir={LAB_SETTINGS}",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate", *extra]  # fmt: skip
