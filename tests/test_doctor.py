"""Tests of ``scrnn doctor``: it passes in this environment, and each thing it checks,
when broken, gives a failure (or, for the optional ones, a warning) with a message that
says what to do, and the exit status that goes with it.

Breakage is made real where the environment allows it: a module that cannot be
imported (``sys.modules[name] = None``, what Python does for a missing package), a
distribution that does not exist, a stale package's metadata ahead on ``sys.path``, a
kernelspec ahead on ``JUPYTER_PATH``, a compiler that does not exist, a data folder that
is missing or empty."""

from __future__ import annotations

import collections
import json
import os
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest
import torch

from data_tools.synthetic import write_dataset
from scrnn_lite import doctor
from scrnn_lite.cli import main

REPO = Path(__file__).resolve().parent.parent
NAMES = ["python", "packages", "torch", "threads", "model", "compiler", "widgets", "kernel",
         "cache", "data"]  # fmt: skip


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch, tmp_path):
    """No data variables, no user-level Jupyter files, this environment's `jupyter`
    first on the PATH: what an attendee has after installing the kit and activating it."""
    for name in ("SCRNN_DATA", "H36M_ROOT", "SCRNN_NATIVE", "JUPYTER_PATH"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("JUPYTER_DATA_DIR", str(tmp_path / "jupyter-data"))
    scripts = sysconfig.get_path("scripts")
    monkeypatch.setenv("PATH", scripts + os.pathsep + os.environ.get("PATH", ""))


def run(argv=(), capsys=None) -> tuple[int, dict[str, dict]]:
    """``scrnn doctor --json``: (exit status, checks by name)."""
    status = main(["doctor", "--json", *argv])
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is (status == 0)
    return status, {c["name"]: c for c in report["checks"]}


def write_kernel(folder: Path, name: str, argv0: str) -> None:
    spec = folder / "kernels" / name
    spec.mkdir(parents=True)
    argv = [argv0, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    kernel = {"argv": argv, "display_name": name, "language": "python"}
    (spec / "kernel.json").write_text(json.dumps(kernel))


def fake_python(folder: Path, prefix: str) -> Path:
    """An executable that answers ``-c 'import sys; print(sys.prefix)'`` with ``prefix``:
    a Python of another environment, as far as the kernel check can tell."""
    exe = folder / "python"
    exe.write_text(f"#!/bin/sh\necho {prefix}\n")
    exe.chmod(0o755)
    return exe


# --- the whole command ---------------------------------------------------------------


def test_doctor_passes_here_and_prints_every_check(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    lines = [line.split() for line in out.splitlines() if line.startswith("  ") and line[2] != " "]
    assert [words[1] for words in lines] == NAMES
    assert all(words[0] in ("ok", "warn") for words in lines), out
    assert "FAIL" not in out
    assert out.rstrip().splitlines()[-1].startswith("The notebooks will run here.")


def test_json_report_names_every_check_and_the_machine(capsys):
    status, checks = run(capsys=capsys)
    assert status == 0
    assert list(checks) == NAMES
    for c in checks.values():
        assert set(c) == {"name", "status", "summary", "fix", "required", "details"}
        assert c["status"] in ("ok", "warn"), c
    assert checks["compiler"]["required"] is False
    assert checks["torch"]["details"]["version"] == torch.__version__
    assert checks["model"]["details"]["seconds"] > 0


def test_minimum_python_is_the_one_pyproject_requires():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["requires-python"] == ">=" + ".".join(map(str, doctor.MIN_PYTHON))


# --- python --------------------------------------------------------------------------


def test_old_python_fails_and_says_which_to_install(monkeypatch, capsys):
    version = collections.namedtuple("version_info", "major minor micro releaselevel serial")
    monkeypatch.setattr(sys, "version_info", version(3, 10, 12, "final", 0))
    status, checks = run(capsys=capsys)
    assert status == 1
    c = checks["python"]
    assert c["status"] == "fail"
    assert c["summary"] == f"Python 3.10.12 at {sys.executable}; the kit needs Python 3.11 or newer"
    assert "python3.11 -m venv .venv" in c["fix"]


# --- packages ------------------------------------------------------------------------


def test_missing_package_fails_with_the_pip_command(monkeypatch, capsys):
    real = doctor.kit_requirements()
    monkeypatch.setattr(doctor, "kit_requirements", lambda: [*real, "scrnn-no-such-pkg>=1.0"])
    status, checks = run(capsys=capsys)
    assert status == 1
    c = checks["packages"]
    assert c["status"] == "fail"
    assert c["summary"] == "scrnn-no-such-pkg is not installed"
    assert c["fix"].endswith("-m pip install 'scrnn-no-such-pkg>=1.0'`")


def test_too_old_package_fails_with_the_version_it_needs(monkeypatch, capsys):
    import numpy

    monkeypatch.setattr(doctor, "kit_requirements", lambda: ["numpy>=99"])
    status, checks = run(capsys=capsys)
    assert status == 1
    assert checks["packages"]["summary"] == (
        f"numpy {numpy.__version__} is installed, the kit needs numpy>=99"
    )


def test_package_that_does_not_import_fails_packages_and_widgets(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ipywidgets", None)  # what a missing package raises
    status, checks = run(capsys=capsys)
    assert status == 1
    assert checks["packages"]["status"] == "fail"
    assert "ipywidgets" in checks["packages"]["summary"]
    assert "does not import (ModuleNotFoundError" in checks["packages"]["summary"]
    assert "--force-reinstall 'ipywidgets>=8.1'" in checks["packages"]["fix"]
    w = checks["widgets"]
    assert w["status"] == "fail"
    assert w["summary"].startswith("ipywidgets does not import (ModuleNotFoundError")
    assert "pip install 'jupyterlab>=4.0' 'ipywidgets>=8.1'" in w["fix"]


def test_kit_requirements_are_the_pyproject_runtime_dependencies():
    from packaging.requirements import Requirement

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]

    def parsed(reqs):
        return sorted((r.name, r.specifier) for r in map(Requirement, reqs))

    assert parsed(doctor.kit_requirements()) == parsed(project["dependencies"])


# --- torch and the model -------------------------------------------------------------


def test_torch_that_does_not_import_fails_and_skips_what_needs_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)
    status, checks = run(capsys=capsys)
    assert status == 1
    t = checks["torch"]
    assert t["status"] == "fail" and t["summary"].startswith("torch does not import")
    assert "--index-url https://download.pytorch.org/whl/cpu torch==2.13.0`" in t["fix"]
    assert checks["model"]["status"] == checks["compiler"]["status"] == "skip"
    assert checks["model"]["summary"] == "needs torch (see above)"


def test_cuda_build_without_gpu_warns_and_suggests_the_cpu_build(monkeypatch, capsys):
    monkeypatch.setattr(torch.version, "cuda", "12.8")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    status, checks = run(capsys=capsys)
    assert status == 0
    t = checks["torch"]
    assert t["status"] == "warn"
    assert "CUDA 12.8 build, but no GPU is usable" in t["summary"]
    assert "--index-url https://download.pytorch.org/whl/cpu" in t["fix"]


def test_cuda_build_with_gpu_names_it(monkeypatch):
    monkeypatch.setattr(torch.version, "cuda", "12.8")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i: "Example GPU 80GB")
    c = doctor.check_torch()
    assert c.status == "ok"
    assert c.summary.endswith("CUDA 12.8 build; GPU usable: Example GPU 80GB")


def test_model_that_fails_is_reported_with_its_error(monkeypatch, capsys):
    from scrnn_lite import registry

    def broken(config, used_dims=None):
        raise RuntimeError("simulated failure in the model")

    monkeypatch.setattr(registry, "build_model", broken)
    status, checks = run(capsys=capsys)
    assert status == 1
    m = checks["model"]
    assert m["status"] == "fail"
    assert m["summary"] == "a tiny SC-RNN failed: RuntimeError: simulated failure in the model"
    assert "pip install -e ." in m["fix"]


def test_model_with_non_finite_gradients_fails(monkeypatch):
    from scrnn_lite import registry

    real = registry.build_model

    class Poisoned(torch.nn.Module):
        def __init__(self, model):
            super().__init__()
            self.model = model

        def forward(self, observed, horizon):
            return self.model(observed, horizon) * float("nan")

    monkeypatch.setattr(registry, "build_model", lambda cfg, dims=None: Poisoned(real(cfg)))
    c = doctor.check_model()
    assert c.status == "fail"
    assert "not finite" in c.summary


def test_model_check_leaves_the_random_state_alone():
    before = torch.random.get_rng_state()
    assert doctor.check_model().status == "ok"
    assert torch.equal(torch.random.get_rng_state(), before)


# --- the compiler (optional) ---------------------------------------------------------


def test_no_compiler_only_warns_and_says_the_kit_works_without_it(monkeypatch, capsys):
    monkeypatch.setenv("CC", "/nonexistent/scrnn-cc")
    status, checks = run(capsys=capsys)
    assert status == 0
    c = checks["compiler"]
    assert c["status"] == "warn" and c["required"] is False
    assert "no C compiler `/nonexistent/scrnn-cc`" in c["summary"]
    assert c["fix"].startswith("Optional: the kit works without it")


def test_native_walk_turned_off_says_how_to_turn_it_on(monkeypatch):
    monkeypatch.setenv("SCRNN_NATIVE", "off")
    c = doctor.check_compiler()
    assert c.status == "warn"
    assert c.summary == "fast walk off: SCRNN_NATIVE=off; everything runs in PyTorch instead"
    assert c.fix == "Unset SCRNN_NATIVE to use it (optional)."


# --- widgets -------------------------------------------------------------------------


def test_mismatched_widget_frontend_package_fails(monkeypatch, tmp_path, capsys):
    """A stale jupyterlab_widgets ahead on sys.path, as an old --user install would be."""
    info = tmp_path / "stale" / "jupyterlab_widgets-1.1.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: jupyterlab_widgets\n"
                                   "Version: 1.1.1\n")  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path / "stale"))
    status, checks = run(capsys=capsys)
    assert status == 1
    w = checks["widgets"]
    assert w["status"] == "fail"
    assert "but jupyterlab_widgets 1.1.1 is installed: widgets would not render" in w["summary"]
    assert "pip install 'jupyterlab_widgets~=" in w["fix"]


def test_missing_widget_frontend_fails(monkeypatch, tmp_path, capsys):
    (tmp_path / "labextensions").mkdir()
    monkeypatch.setattr(doctor, "labextension_dirs", lambda: [str(tmp_path / "labextensions")])
    status, checks = run(capsys=capsys)
    assert status == 1
    w = checks["widgets"]
    assert w["summary"] == (
        "JupyterLab finds no widget front-end (@jupyter-widgets/jupyterlab-manager): "
        "sliders would show as text"
    )
    assert "--force-reinstall jupyterlab_widgets==" in w["fix"]


def test_old_widget_frontend_shadowing_the_installed_one_fails(monkeypatch, tmp_path, capsys):
    stale = tmp_path / "jp" / "labextensions" / "@jupyter-widgets" / "jupyterlab-manager"
    stale.mkdir(parents=True)
    package = {"name": "@jupyter-widgets/jupyterlab-manager", "version": "3.0.1"}
    (stale / "package.json").write_text(json.dumps(package))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    status, checks = run(capsys=capsys)
    assert status == 1
    w = checks["widgets"]
    assert w["summary"].startswith(f"JupyterLab loads widget front-end 3.0.1 from {stale}, not ")
    assert str(stale) in w["fix"]


def test_a_check_that_raises_is_a_failure_not_a_crash(monkeypatch, capsys):
    def broken():
        raise OSError("simulated unreadable folder")

    monkeypatch.setattr(doctor, "labextension_dirs", broken)
    status, checks = run(capsys=capsys)
    assert status == 1
    assert checks["widgets"]["summary"] == (
        "the check itself failed: OSError: simulated unreadable folder"
    )
    assert checks["data"]["status"] == "ok"  # the checks after it still ran


# --- the kernel ----------------------------------------------------------------------


def test_kernel_of_another_environment_fails_with_the_install_command(
    monkeypatch, tmp_path, capsys
):
    other = fake_python(tmp_path, "/opt/another-env")
    write_kernel(tmp_path / "jp", "python3", str(other))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    status, checks = run(capsys=capsys)
    assert status == 1
    k = checks["kernel"]
    assert k["status"] == "fail"
    assert k["summary"].startswith(f"the notebooks' kernel 'python3' runs {other}, not this")
    assert "-m ipykernel install --user --name scrnn-kit" in k["fix"]
    assert k["details"]["python3"] == {"runs": str(other), "this_environment": False}


def test_a_kernelspec_that_is_no_json_fails_naming_its_file(monkeypatch, tmp_path, capsys):
    spec = tmp_path / "jp" / "kernels" / "python3" / "kernel.json"
    spec.parent.mkdir(parents=True)
    spec.write_text('{"argv": ["python",')
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    status, checks = run(capsys=capsys)
    assert status == 1
    k = checks["kernel"]
    assert k["status"] == "fail"
    assert k["summary"] == (
        f"the kernelspec of 'python3' cannot be read: {spec} (JSONDecodeError: Expecting "
        "value: line 1 column 20 (char 19))"
    )
    assert k["fix"].startswith(f"Repair or remove {spec} (Jupyter reads it to start the kernel")
    assert checks["cache"]["status"] == "ok"  # the checks after it still ran


def test_kernel_whose_python_is_gone_fails(monkeypatch, tmp_path):
    write_kernel(tmp_path / "jp", "python3", str(tmp_path / "deleted-env" / "python"))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    c = doctor.check_kernel()
    assert c.status == "fail"
    assert str(tmp_path / "deleted-env" / "python") in c.summary


def test_kit_kernel_rescues_a_wrong_python3_kernel_with_a_warning(monkeypatch, tmp_path, capsys):
    write_kernel(tmp_path / "jp", "python3", str(fake_python(tmp_path, "/opt/another-env")))
    write_kernel(tmp_path / "jp", "scrnn-kit", sys.executable)
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    status, checks = run(capsys=capsys)
    assert status == 0
    k = checks["kernel"]
    assert k["status"] == "warn"
    assert k["summary"].endswith("not this environment; the kernel 'scrnn-kit' does")
    assert "choose the kernel 'scrnn-kit'" in k["fix"]


def test_kernel_with_this_python_by_path_passes(monkeypatch, tmp_path):
    write_kernel(tmp_path / "jp", "python3", sys.executable)
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp"))
    c = doctor.check_kernel()
    assert c.status == "ok"
    assert c.summary == f"the notebooks' kernel 'python3' runs {sys.executable}, this environment"


def test_jupyter_of_another_environment_on_the_path_warns(monkeypatch, tmp_path):
    """The env's own kernelspec says plain `python`: it runs whatever JupyterLab runs."""
    (tmp_path / "bin").mkdir()
    fake_python(tmp_path / "bin", "/x").rename(tmp_path / "bin" / "jupyter")
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    c = doctor.check_kernel()
    assert c.status == "warn"
    assert c.summary.endswith(f"`jupyter` on the PATH is {tmp_path / 'bin' / 'jupyter'}, "
                              "from another environment")  # fmt: skip
    assert c.fix.endswith("-m jupyter lab`.")


# --- cache and data ------------------------------------------------------------------


def test_cache_that_cannot_be_written_warns(monkeypatch, tmp_path):
    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv("SCRNN_CACHE", str(tmp_path / "a-file" / "cache"))
    c = doctor.check_cache()
    assert c.status == "warn" and not c.required
    assert c.summary.startswith(f"{tmp_path / 'a-file' / 'cache'} cannot be written")
    assert "SCRNN_CACHE" in c.fix


def test_cache_folder_is_reported(monkeypatch, tmp_path):
    monkeypatch.setenv("SCRNN_CACHE", str(tmp_path / "cache"))
    c = doctor.check_cache()
    assert (c.status, c.summary) == ("ok", str(tmp_path / "cache"))


def test_no_data_configured_means_synthetic_motion(capsys):
    status, checks = run(capsys=capsys)
    assert status == 0
    assert checks["data"]["summary"] == (
        "notebooks: SCRNN_DATA is not set; tests: H36M_ROOT is not set (the notebooks run "
        "on synthetic motion; SCRNN_DATA=ROOT for Human3.6M)"
    )


def test_data_folder_that_does_not_exist_fails(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("SCRNN_DATA", str(tmp_path / "h3.6m"))
    status, checks = run(capsys=capsys)
    assert status == 1
    d = checks["data"]
    assert d["status"] == "fail"
    assert f"SCRNN_DATA={tmp_path / 'h3.6m'}: no such folder" in d["summary"]
    assert "unset SCRNN_DATA to use synthetic motion" in d["fix"]


def test_data_folder_without_recordings_fails(monkeypatch, tmp_path, capsys):
    (tmp_path / "h3.6m" / "S1").mkdir(parents=True)
    (tmp_path / "h3.6m" / "S1" / "notes.txt").write_text("not a recording")
    monkeypatch.setenv("SCRNN_DATA", str(tmp_path / "h3.6m"))
    status, checks = run(capsys=capsys)
    assert status == 1
    assert f"SCRNN_DATA={tmp_path / 'h3.6m'}: no recordings found" in checks["data"]["summary"]


def test_data_folder_of_files_named_as_recordings_but_holding_none_fails(
    monkeypatch, tmp_path, capsys
):
    """The names are right, the contents are not: one file is parsed, and named."""
    root = tmp_path / "h3.6m"
    for subject in (1, 5):
        (root / f"S{subject}").mkdir(parents=True)
        for name in ("walking_1.txt", "eating_2.txt"):
            (root / f"S{subject}" / name).write_text("<html>not found</html>\n")
    monkeypatch.setenv("SCRNN_DATA", str(root))
    status, checks = run(capsys=capsys)
    assert status == 1
    d = checks["data"]
    assert d["status"] == "fail"
    assert d["summary"].startswith(
        f"notebooks: SCRNN_DATA={root}: files named as recordings, but "
        f"{root / 'S5' / 'walking_1.txt'}, line 1: line has 1 values, expected 99; tests: "
    )
    assert d["fix"].startswith(f"`scrnn data check {root}` lists every file that cannot be read")


def test_data_folder_is_found_with_its_subjects(monkeypatch, tmp_path, capsys):
    root = write_dataset(tmp_path / "h3.6m", subjects=(1, 5), actions=("walking",), n_frames=40)
    monkeypatch.setenv("SCRNN_DATA", str(root))
    status, checks = run(capsys=capsys)
    assert status == 0
    assert checks["data"]["status"] == "ok"
    assert (
        f"SCRNN_DATA={root}: Human3.6M found, recordings of S1 (2), S5 (2)"
        in (checks["data"]["summary"])
    )


def test_data_without_the_test_subject_warns(monkeypatch, tmp_path):
    root = write_dataset(tmp_path / "h3.6m", subjects=(1,), actions=("walking",), n_frames=40)
    monkeypatch.setenv("SCRNN_DATA", str(root))
    c = doctor.check_data()
    assert c.status == "warn"
    assert "S5, the protocol's test subject, is missing" in c.summary


def test_broken_test_data_variable_only_warns(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("H36M_ROOT", str(tmp_path / "nowhere"))
    status, checks = run(capsys=capsys)
    assert status == 0
    assert checks["data"]["status"] == "warn"
    assert f"tests: H36M_ROOT={tmp_path / 'nowhere'}: no such folder" in checks["data"]["summary"]


@pytest.mark.real_data
def test_real_data_is_found(monkeypatch, h36m_root):
    monkeypatch.setenv("SCRNN_DATA", str(h36m_root))
    c = doctor.check_data()
    assert c.status in ("ok", "warn")  # warn where the folder lacks S5
    assert f"SCRNN_DATA={h36m_root}: Human3.6M found, recordings of S1 (" in c.summary


def test_one_folder_for_notebooks_and_tests_is_described_once(monkeypatch, tmp_path):
    root = write_dataset(tmp_path / "h3.6m", subjects=(1,), actions=("walking",), n_frames=40)
    monkeypatch.setenv("SCRNN_DATA", str(root))
    monkeypatch.setenv("H36M_ROOT", str(root))
    c = doctor.check_data()
    assert c.summary.endswith("; tests: H36M_ROOT names the same folder")
    assert c.fix.count("Evaluation scores S5") == 1


def test_data_folder_that_cannot_be_read_fails(monkeypatch, tmp_path):
    """A folder of another user's (simulated: the tests may run as root, who reads all)."""
    from data_tools.h36m import H36MDataset

    root = write_dataset(tmp_path / "h3.6m", subjects=(1,), actions=("walking",), n_frames=40)

    def denied(self, subject=None):
        raise PermissionError(13, "Permission denied", str(root / "S1"))

    monkeypatch.setattr(H36MDataset, "actions", denied)
    monkeypatch.setenv("SCRNN_DATA", str(root))
    c = doctor.check_data()
    assert c.status == "fail"
    assert c.summary.startswith(
        f"notebooks: SCRNN_DATA={root}: cannot be read ([Errno 13] Permission denied: "
    )
    assert c.fix.startswith("Make the folder readable")


def test_long_lines_are_wrapped_for_a_terminal():
    check = doctor.Check("data", "fail", "word " * 40, "fix " * 40)
    lines = doctor.format_check(check).splitlines()
    assert len(lines) > 2 and all(len(line) <= 100 for line in lines)
    assert lines[0].startswith("  FAIL  data      word")
    assert all(line.startswith(" " * 18) for line in lines[1:])


def test_threads_check_names_the_policy(monkeypatch):
    monkeypatch.delenv("SCRNN_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    c = doctor.check_threads()
    assert c.status == "ok" and "adaptive" in c.summary and c.details["policy"] == "adaptive"
    monkeypatch.setenv("SCRNN_THREADS", "1")
    c = doctor.check_threads()
    assert "fixed by SCRNN_THREADS" in c.summary and c.details["policy"] == "fixed 1"
    monkeypatch.setenv("SCRNN_THREADS", "lots")
    c = doctor.check_threads()
    assert c.status == "fail" and "SCRNN_THREADS" in c.summary
    monkeypatch.delenv("SCRNN_THREADS")
    monkeypatch.setenv("OMP_WAIT_POLICY", "active")
    c = doctor.check_threads()
    assert c.status == "warn" and c.fix == "Unset OMP_WAIT_POLICY."
