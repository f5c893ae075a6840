"""Tests of the lessons' notebooks beyond nbval: the stored notebooks are one fresh run
and follow the lesson layout; student copies stub every solution and still run; and
``scrnn notebooks regenerate`` stores what a fresh kernel prints.

nbval (``pytest --nbval``, in the same run) re-executes every stored notebook and
compares its outputs: that is the staleness check. The tests here make sure nbval has
something to compare (every cell run, in order) and test the two commands."""

from __future__ import annotations

import ast
import json
import os

import nbformat
import pytest

from scrnn_lite import notebooks
from scrnn_lite.cli import main
from scrnn_lite.errors import ConfigError
from scrnn_lite.teaching import DATA_ENV, FAIL_MARK, PASS_MARK

LESSONS = notebooks.find_notebooks()
IDS = [p.name for p in LESSONS]


def code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


def tags(cell) -> list[str]:
    return cell.metadata.get("tags", [])


def text_of(cell) -> str:
    """Everything a code cell printed or returned as text."""
    parts = []
    for out in cell.outputs:
        if out.output_type == "stream":
            parts.append(out.text)
        elif "data" in out:
            parts.append(out.data.get("text/plain", ""))
    return "".join(parts)


@pytest.fixture(scope="module", params=LESSONS, ids=IDS)
def lesson(request):
    return nbformat.read(request.param, as_version=4)


# --- the stored notebooks --------------------------------------------------------------


def test_the_two_lessons_without_the_model_are_there():
    assert {"01_data.ipynb", "04_gram_loss.ipynb"} <= set(IDS)


def test_stored_outputs_are_one_fresh_run_without_errors_or_timings(lesson):
    cells = code_cells(lesson)
    # nbval skips a cell that was never run, so every cell must have been, in order
    assert [c.execution_count for c in cells] == list(range(1, len(cells) + 1))
    for cell in cells:
        assert all(out.output_type != "error" for out in cell.outputs), cell.source
        assert "execution" not in cell.metadata  # no timestamps


def test_outputs_hold_no_addresses_or_paths(lesson):
    from pathlib import Path

    repo = str(Path(notebooks.__file__).resolve().parent.parent)
    for cell in code_cells(lesson):
        text = text_of(cell)
        assert " at 0x" not in text and repo not in text and "/tmp/" not in text, text


def test_every_cell_with_a_picture_ends_with_plt_show(lesson):
    for cell in code_cells(lesson):
        pictures = any("image/png" in out.get("data", {}) for out in cell.outputs)
        if pictures and "nbval-ignore-output" not in tags(cell):
            assert cell.source.rstrip().endswith("plt.show()"), cell.source


def test_a_lesson_opens_with_goals_assumptions_and_time_and_ends_with_the_next_step(lesson):
    first, last = lesson.cells[0], lesson.cells[-1]
    assert first.cell_type == last.cell_type == "markdown"
    for heading in ("**Learning goals.**", "**Assumes:**", "**Time:**"):
        assert heading in first.source
    assert "## Summary" in last.source and "**Next:**" in last.source
    setup = code_cells(lesson)[0].source
    assert "teaching.setup(seed=0)" in setup


def test_each_solution_is_followed_by_its_self_check_which_passes(lesson):
    cells = lesson.cells
    solutions = [i for i, c in enumerate(cells) if "solution" in tags(c)]
    assert len(solutions) >= 2
    for i in solutions:
        names = [n.name for n in ast.parse(cells[i].source).body if isinstance(n, ast.FunctionDef)]
        check = cells[i + 1]
        assert check.cell_type == "code" and "teaching.check_" in check.source
        assert all(name in check.source for name in names)
        assert text_of(check).startswith(f"{PASS_MARK} ")


def test_nothing_is_defined_outside_the_exercises(lesson):
    for cell in code_cells(lesson):
        if "solution" in tags(cell):
            continue
        defined = [
            n for n in ast.walk(ast.parse(cell.source))
            if isinstance(n, ast.FunctionDef | ast.ClassDef | ast.Lambda)
        ]  # fmt: skip
        assert not defined, cell.source


def test_the_widget_comes_after_a_plain_call_whose_output_is_compared(lesson):
    cells = code_cells(lesson)
    widgets = [i for i, c in enumerate(cells) if "nbval-ignore-output" in tags(c)]
    assert widgets
    for i in widgets:
        plain = cells[i - 1]
        assert "nbval-ignore-output" not in tags(plain) and text_of(plain).strip()
        assert any("image/png" in out.get("data", {}) for out in plain.outputs)


def test_nbval_compares_stdout_but_not_stderr():
    from pathlib import Path

    conftest = (Path(LESSONS[0]).parent / "conftest.py").read_text()
    assert 'skip_compare += ("stderr",)' in conftest


# --- student copies ---------------------------------------------------------------------

SOLUTION = '''import math

# a comment stays
def area(r):
    """The area of a disc."""
    return math.pi * r**2


@staticmethod
def twice(x):
    y = 2 * x
    return y
'''


def test_stub_source_keeps_signatures_docstrings_and_comments():
    stub = notebooks.stub_source(SOLUTION)
    assert stub.splitlines() == [
        "import math",
        "",
        "# a comment stays",
        "def area(r):",
        '    """The area of a disc."""',
        '    raise NotImplementedError("Exercise: write area")',
        "",
        "",
        "@staticmethod",
        "def twice(x):",
        '    raise NotImplementedError("Exercise: write twice")',
    ]
    namespace = {}
    exec(stub, namespace)
    with pytest.raises(NotImplementedError, match="write area"):
        namespace["area"](1.0)


def test_stub_source_refuses_a_solution_cell_that_does_more_than_define():
    with pytest.raises(ConfigError, match=r"^cell 7: .* line 2 is something else \(Assign\)"):
        notebooks.stub_source("import os\nx = 1\n", "cell 7")
    with pytest.raises(ConfigError, match="defines no function"):
        notebooks.stub_source("import os\n")
    with pytest.raises(ConfigError, match="does not parse"):
        notebooks.stub_source("def f(:\n")


def test_student_copy_stubs_only_solution_cells_and_clears_outputs(lesson):
    copy, names = notebooks.student_copy(lesson)
    assert len(names) >= 2
    assert "widgets" not in copy.metadata
    for original, cell in zip(lesson.cells, copy.cells):
        assert cell.cell_type == original.cell_type
        if cell.cell_type != "code":
            assert cell.source == original.source
            continue
        assert cell.outputs == [] and cell.execution_count is None
        if "solution" in tags(original):
            assert tags(cell) == ["exercise"]
            assert "NotImplementedError" in cell.source
        else:
            assert cell.source == original.source
    assert lesson.cells[1].outputs  # the original is left as it was


def test_scrnn_notebooks_student_writes_one_copy_per_lesson(tmp_path, capsys):
    assert main(["notebooks", "student", str(tmp_path / "copies")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(" (")[0] for line in out] == [
        f"wrote {tmp_path / 'copies' / name}" for name in IDS
    ]
    assert "(exercises: rodrigues, non_bone_steps, window_starts)" in out[0]
    assert sorted(p.name for p in (tmp_path / "copies").iterdir()) == IDS


def test_scrnn_notebooks_student_refuses_the_lessons_own_folder(capsys):
    assert main(["notebooks", "student", str(LESSONS[0].parent)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("scrnn notebooks: error: ") and "own folder" in err


@pytest.mark.slow
@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_a_student_copy_runs_and_reports_every_exercise_as_not_written(path, tmp_path):
    copy, names = notebooks.student_copy(nbformat.read(path, as_version=4))
    notebooks.execute(copy, tmp_path)  # raises CellExecutionError if any cell fails
    lines = [line for c in code_cells(copy) for line in text_of(c).splitlines()]
    for name in names:
        assert f"{FAIL_MARK} {name}: not written yet: {name} still raises NotImplementedError; " \
               "replace that line with your code" in lines  # fmt: skip
    assert not [line for line in lines if line.startswith(PASS_MARK)]
    fallbacks = [line for line in lines if line.startswith("using ")]
    assert fallbacks and all("is not right yet" in line for line in fallbacks)


# --- regenerating ------------------------------------------------------------------------


def tiny_notebook(*sources):
    nb = nbformat.v4.new_notebook()
    nb.metadata.kernelspec = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    return nb


@pytest.mark.slow
def test_regenerate_stores_a_fresh_run_of_the_synthetic_data(tmp_path, monkeypatch, capsys):
    path = tmp_path / "01_tiny.ipynb"
    nb = tiny_notebook(
        "import os\nprint(os.environ.get('SCRNN_DATA', 'synthetic'))",
        "from pathlib import Path\nprint(Path.cwd().name)",
        "21 * 2",
    )
    nb.cells[2].outputs = [nbformat.v4.new_output("stream", text="stale\n")]
    nbformat.write(nb, path)
    monkeypatch.setenv(DATA_ENV, "/somewhere/else")
    assert main(["notebooks", "regenerate", str(path)]) == 0
    assert "SCRNN_DATA is ignored here" in capsys.readouterr().out
    stored = nbformat.read(path, as_version=4)
    assert [c.execution_count for c in stored.cells] == [1, 2, 3]
    assert [text_of(c) for c in stored.cells] == ["synthetic\n", f"{tmp_path.name}\n", "42"]
    assert all("execution" not in c.metadata for c in stored.cells)


@pytest.mark.slow
def test_regenerating_twice_writes_the_same_bytes_widgets_included(tmp_path):
    path = tmp_path / "01_widget.ipynb"
    nbformat.write(tiny_notebook("import ipywidgets\nipywidgets.IntSlider(3)"), path)
    notebooks.regenerate([path], progress=False)
    first = path.read_bytes()
    notebooks.regenerate([path], progress=False)
    assert path.read_bytes() == first
    stored = nbformat.read(path, as_version=4)
    view = stored.cells[0].outputs[0].data["application/vnd.jupyter.widget-view+json"]
    assert view["model_id"] in stored.metadata.widgets[notebooks.WIDGET_STATE]["state"]


def test_stable_widget_ids_rename_the_state_and_the_views_alike():
    nb = tiny_notebook("w")
    ids = ["9f3c" * 8, "01ab" * 8]
    nb.metadata.widgets = {notebooks.WIDGET_STATE: {"state": {i: {"state": {}} for i in ids}}}
    view = {"model_id": ids[1], "version_major": 2, "version_minor": 0}
    nb.cells[0].outputs = [nbformat.v4.new_output(
        "display_data", data={"application/vnd.jupyter.widget-view+json": view})]  # fmt: skip
    notebooks.stable_widget_ids(nb)
    state = nb.metadata.widgets[notebooks.WIDGET_STATE]["state"]
    assert sorted(state) == [f"{0:032x}", f"{1:032x}"]
    assert nb.cells[0].outputs[0].data["application/vnd.jupyter.widget-view+json"]["model_id"] == (
        f"{1:032x}"
    )


def test_consecutive_prints_to_one_stream_are_stored_as_one_output():
    nb = tiny_notebook("x")
    out = nbformat.v4.new_output
    nb.cells[0].outputs = [
        out("stream", name="stdout", text="a "), out("stream", name="stdout", text="b\n"),
        out("stream", name="stderr", text="warn\n"), out("stream", name="stdout", text="c\n"),
        out("display_data", data={"text/plain": "1"}), out("stream", name="stdout", text="d\n"),
    ]  # fmt: skip
    notebooks.merged_streams(nb)
    got = [(o.output_type, o.get("name"), o.get("text")) for o in nb.cells[0].outputs]
    assert got == [("stream", "stdout", "a b\n"), ("stream", "stderr", "warn\n"),
                   ("stream", "stdout", "c\n"), ("display_data", None, None),
                   ("stream", "stdout", "d\n")]  # fmt: skip


@pytest.mark.slow
def test_regenerate_leaves_a_failing_notebook_as_it_was(tmp_path, capsys):
    path = tmp_path / "01_broken.ipynb"
    nbformat.write(tiny_notebook("print('fine')", "1 / 0"), path)
    before = path.read_text()
    assert main(["notebooks", "regenerate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"scrnn notebooks: error: {path}, cell 1: a cell failed (ZeroDivisionError: division "
        "by zero), the notebook is left as it was\n"
    )
    assert "\x1b" not in err  # the kernel's colours are stripped
    assert path.read_text() == before


def test_regenerate_names_a_missing_notebook(tmp_path, capsys):
    assert main(["notebooks", "regenerate", str(tmp_path / "nope.ipynb")]) == 2
    assert "nope.ipynb: no such notebook" in capsys.readouterr().err


def test_find_notebooks_lists_the_lessons_in_order(tmp_path):
    assert LESSONS == sorted(LESSONS) and all(p.suffix == ".ipynb" for p in LESSONS)
    with pytest.raises(ConfigError, match="no notebooks named"):
        notebooks.find_notebooks(tmp_path)
    with pytest.raises(ConfigError, match="no notebooks folder"):
        notebooks.find_notebooks(tmp_path / "none")
    (tmp_path / "01_a.ipynb").write_text(json.dumps(tiny_notebook("1")))
    (tmp_path / "scratch.ipynb").write_text(json.dumps(tiny_notebook("1")))
    assert [p.name for p in notebooks.find_notebooks(tmp_path)] == ["01_a.ipynb"]


def test_the_lessons_on_the_model_are_there():
    assert {"02_sca_attention.ipynb", "03_sc_gru.ipynb"} <= set(IDS)


# --- nothing of a student's lost ---------------------------------------------------------

TWICE = 'def twice(x):\n    """Two x."""\n    return 2 * x'


def lesson_folder(folder, *bad: str):
    """A folder of two tiny lessons, each with one solution cell; ``bad`` adds lessons
    by name: a solution cell that does more than define ("NN_*.ipynb") or a file that is
    no JSON ("NN_*.json.ipynb")."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("01_a.ipynb", "02_b.ipynb"):
        nb = tiny_notebook(TWICE, "twice(2)")
        nb.cells[0].metadata["tags"] = ["solution"]
        nbformat.write(nb, folder / name)
    for name in bad:
        if name.endswith(".json.ipynb"):
            (folder / name).write_text("not JSON\n")
            continue
        nb = tiny_notebook("print('solved')")
        nb.cells[0].metadata["tags"] = ["solution"]
        nbformat.write(nb, folder / name)
    return folder


def files_of(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def student(capsys, out, lessons) -> tuple[int, str]:
    code = main(["notebooks", "student", str(out), "--notebooks", str(lessons)])
    return code, capsys.readouterr().err


def test_student_copies_a_student_has_changed_are_never_replaced(tmp_path, capsys):
    lessons, out = lesson_folder(tmp_path / "lessons"), tmp_path / "mine"
    assert student(capsys, out, lessons) == (0, "")
    fresh = files_of(out)
    assert student(capsys, out, lessons) == (0, "")  # unchanged copies: written again
    assert files_of(out) == fresh
    work = nbformat.read(out / "02_b.ipynb", as_version=4)
    work.cells[0].source = work.cells[0].source.replace("raise NotImplementedError", "return 2")
    nbformat.write(work, out / "02_b.ipynb")
    (out / "01_a.ipynb").write_text("{}")  # a copy of other lessons, or scribbled on
    mine = files_of(out)
    code, err = student(capsys, out, lessons)
    assert code == 2
    assert err == (
        f"scrnn notebooks: error: {out}: 01_a.ipynb, 02_b.ipynb differ from fresh student "
        "copies (a student's work, or copies of other lessons); nothing was written. Move "
        "them away, or choose another OUT\n"
    )
    assert files_of(out) == mine


def test_one_bad_lesson_writes_no_copy_at_all(tmp_path, capsys):
    out = tmp_path / "copies"
    code, err = student(capsys, out, lesson_folder(tmp_path / "one", "03_c.ipynb"))
    assert code == 2
    assert err == (
        "scrnn notebooks: error: 03_c.ipynb, cell 0: a solution cell holds functions (and "
        "imports) only; line 1 is something else (Expr)\n"
    )
    assert not out.exists()
    code, err = student(capsys, out, lesson_folder(tmp_path / "two", "03_c.json.ipynb"))
    assert code == 2
    assert err == (
        f"scrnn notebooks: error: {tmp_path / 'two' / '03_c.json.ipynb'}, line 1, column 1: "
        "not a notebook (not valid JSON: Expecting value)\n"
    )
    assert not out.exists()


def test_student_copies_are_never_written_through_a_link(tmp_path, capsys):
    """A folder of links to the lessons themselves: writing through them would turn the
    solutions into stubs."""
    lessons, out = lesson_folder(tmp_path / "lessons"), tmp_path / "links"
    out.mkdir()
    for p in lessons.iterdir():
        (out / p.name).symlink_to(p)
    solutions = files_of(lessons)
    code, err = student(capsys, out, lessons)
    assert code == 2
    assert err == (
        f"scrnn notebooks: error: {out / '01_a.ipynb'}: a symbolic link (to "
        f"{lessons / '01_a.ipynb'}); student copies are never written through a link: "
        "remove it, or choose another OUT\n"
    )
    assert files_of(lessons) == solutions
    assert all(p.is_symlink() for p in out.iterdir())


@pytest.mark.parametrize("case", ["a file", "a read-only folder"])
def test_an_out_that_cannot_be_written_is_one_line(tmp_path, capsys, read_only, case):
    lessons = lesson_folder(tmp_path / "lessons")
    out = tmp_path / "out"
    if case == "a file":
        out.write_text("mine")
        said = f"OUT {out}: is a file, not a folder"
    else:
        out.mkdir()
        read_only(out)
        said = f"OUT {out}: permission denied: this user may not write in {out}"
    code, err = student(capsys, out, lessons)
    assert (code, err) == (2, f"scrnn notebooks: error: {said}\n")
    assert out.read_text() == "mine" if case == "a file" else list(out.iterdir()) == []


def test_a_full_disk_leaves_no_cut_notebook(tmp_path, capsys, monkeypatch):
    import errno
    import os

    lessons, out = lesson_folder(tmp_path / "lessons"), tmp_path / "copies"

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    code, err = student(capsys, out, lessons)
    assert code == 2
    assert err == (
        f"scrnn notebooks: error: OUT {out / '01_a.ipynb'}: the disk is full (no space left "
        "on device)\n"
    )
    assert list(out.iterdir()) == []  # no notebook cut short, no temporary file


def test_regenerate_refuses_what_it_cannot_read_or_write_back(tmp_path, capsys):
    junk = tmp_path / "01_junk.ipynb"
    junk.write_text("{ not json")
    link = tmp_path / "02_link.ipynb"
    good = lesson_folder(tmp_path / "lessons") / "01_a.ipynb"
    link.symlink_to(good)
    before = good.read_bytes()
    for path, said in [
        (junk, f"{junk}, line 1, column 3: not a notebook (not valid JSON: Expecting property "
               "name enclosed in double quotes)"),
        (link, f"{link}: a symbolic link; regenerate the notebook it points to ({good}), a "
               "link is never written through"),
    ]:  # fmt: skip
        assert main(["notebooks", "regenerate", str(good), str(path)]) == 2
        assert capsys.readouterr().err == f"scrnn notebooks: error: {said}\n"
    assert junk.read_text() == "{ not json" and good.read_bytes() == before


@pytest.mark.slow
def test_regenerate_names_the_failing_one_of_several_notebooks_without_colours(
    tmp_path, capsys, monkeypatch
):
    """Several notebooks run each in a process of its own; the failure still names the
    notebook and its cell, in plain text."""
    first, second = tmp_path / "01_fine.ipynb", tmp_path / "02_broken.ipynb"
    nbformat.write(tiny_notebook("print('fine')"), first)
    nbformat.write(tiny_notebook("x = 1", "undefined_name"), second)
    before = second.read_bytes()
    assert main(["notebooks", "regenerate", str(first), str(second)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{first}: 1 cells, run in ")  # the first one's progress
    error = err[err.index("scrnn notebooks: error: ") :]
    assert error.startswith(
        f"scrnn notebooks: error: {second}, cell 1: a cell failed (NameError: name "
        "'undefined_name' is not defined), the notebook is left as it was\n"
    )
    assert "\x1b" not in err and "NameError" in err.splitlines()[-1]
    assert second.read_bytes() == before


@pytest.mark.slow
def test_regenerate_on_a_full_disk_keeps_the_notebook(tmp_path, capsys, monkeypatch):
    import errno
    import os

    path = tmp_path / "01_tiny.ipynb"
    nbformat.write(tiny_notebook("21 * 2"), path)
    before = path.read_bytes()

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    assert main(["notebooks", "regenerate", str(path)]) == 2
    assert capsys.readouterr().err == (
        f"scrnn notebooks: error: {path}: the disk is full (no space left on device)\n"
    )
    assert files_of(tmp_path) == {"01_tiny.ipynb": before}


def _own_kernels() -> set[int]:
    """The kernel processes this process started and that still run."""
    out = set()
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = open(f"/proc/{entry.name}/stat").read()
            cmd = open(f"/proc/{entry.name}/cmdline", "rb").read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == os.getpid() and b"ipykernel_launcher" in cmd:
            out.add(int(entry.name))
    return out


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_executing_a_notebook_leaves_no_kernel_running(tmp_path):
    before = _own_kernels()
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print(6 * 7)")])
    notebooks.execute(nb, tmp_path)
    assert nb.cells[0].outputs[0]["text"] == "42\n"
    assert _own_kernels() <= before


def test_a_kernel_that_dies_is_reported_with_its_cell_its_signal_and_its_last_words(tmp_path):
    nb = tiny_notebook("x = 1", "import faulthandler\nfaulthandler._sigsegv()", "print(x)")
    with pytest.raises(notebooks.KernelDied) as caught:
        notebooks.execute(nb, tmp_path)
    died = caught.value
    assert (died.cell_index, died.status) == (1, "killed by SIGSEGV")
    # the kernel runs faulthandler: the Python stack of the thread that took the signal
    first, current, *stack = died.last_words.splitlines()
    assert first == "Fatal Python error: Segmentation fault"
    assert current.startswith("Current thread") and stack
    assert stack[0].endswith(", line 2 in <module>")  # the cell's line, innermost first
    assert "Kernel is running over TCP" not in died.last_words  # the start-up notice
    assert str(died).startswith("the kernel died in cell 1 (killed by SIGSEGV); its last words:")


def test_a_kernel_that_exits_is_reported_with_its_exit_status(tmp_path):
    nb = tiny_notebook("import os\nos._exit(3)")
    with pytest.raises(notebooks.KernelDied) as caught:
        notebooks.execute(nb, tmp_path)
    assert (caught.value.cell_index, caught.value.status) == (0, "exit status 3")
    assert str(caught.value) == "the kernel died in cell 0 (exit status 3); it wrote nothing"


def test_regenerate_names_the_notebook_and_cell_whose_kernel_died(tmp_path, capsys):
    path = tmp_path / "01_dies.ipynb"
    nbformat.write(tiny_notebook("print(1)", "import os\nos._exit(5)"), path)
    before = path.read_bytes()
    assert main(["notebooks", "regenerate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == (f"scrnn notebooks: error: {path}: the kernel died in cell 1 (exit status 5); "
                   "it wrote nothing; the notebook is left as it was\n")  # fmt: skip
    assert path.read_bytes() == before
