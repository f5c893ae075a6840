"""Tests of ``scripts/wheelhouse.py``, the offline install for a workshop room.

What each test proves:

- the pip commands it runs: torch alone from its CPU source (so that an unreachable
  PyTorch index stops the build instead of letting pip take PyPI's CUDA build), then the
  kit and everything else, wheels only, for the platforms asked for;
- its check of the folder: a CUDA build of torch, a source package or a missing torch
  or kit wheel is refused with a message;
- (slow) the kit's wheel as the script builds it installs into a fresh virtual
  environment with ``pip install --no-index --find-links WHEELS "scrnn-kit[dev]"``, pip's
  configuration switched off, and works there (``scrnn doctor`` passes, the package data
  is in place). The folder holds only the kit's wheel, so this test lends the fresh
  environment this one's installed dependencies (a ``.pth`` file to a view of this
  environment's site-packages without the kit): it proves that the kit's wheel (with
  every file of its source packages, package data included) and its metadata install and
  resolve without network, not that the downloaded dependencies do.
  Where ``unshare -n`` works (root on Linux) the install runs with no network at all;
- (slow, opt-in) the whole folder: with ``SCRNN_WHEELHOUSE=WHEELS`` (a folder made by
  ``wheelhouse.py build``) the kit and all its dependencies install into a bare fresh
  environment from it alone, and ``scrnn doctor`` passes there.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import scrnn_lite

REPO = Path(__file__).resolve().parent.parent


def load_script():
    spec = importlib.util.spec_from_file_location("wheelhouse", REPO / "scripts" / "wheelhouse.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


wh = load_script()


# --- the commands --------------------------------------------------------------------


def test_torch_is_fetched_alone_from_the_cpu_index_then_the_rest_from_pypi(tmp_path):
    torch_cmd, rest_cmd = wh.download_commands(
        tmp_path, "0.1.0", "torch==2.13.0", [], wh.TORCH_INDEX, wh.PYPI
    )
    start = ["download", "--dest", str(tmp_path), "--only-binary=:all:"]
    cpu = ["--index-url", "https://download.pytorch.org/whl/cpu"]
    assert torch_cmd == [*start, "--no-deps", *cpu, "torch==2.13.0"]
    pypi = ["--index-url", "https://pypi.org/simple"]
    assert rest_cmd == [*start, "--find-links", str(tmp_path), *pypi, "scrnn-kit[dev]==0.1.0"]


def test_a_local_folder_is_used_as_the_only_source(tmp_path):
    assert wh.source_flags(str(tmp_path)) == ["--no-index", "--find-links", str(tmp_path)]
    assert wh.source_flags("https://example.org/simple") == [
        "--index-url",
        "https://example.org/simple",
    ]


def test_other_platforms_get_pips_target_flags():
    here = f"{sys.version_info[0]}.{sys.version_info[1]}"
    assert wh.target_flags(None, here) == []
    assert wh.target_flags("win_amd64", "3.11") == [
        "--python-version", "3.11", "--implementation", "cp", "--platform", "win_amd64",
    ]  # fmt: skip
    assert wh.target_flags(None, "3.12") == ["--python-version", "3.12", "--implementation", "cp"]


def test_pin_and_version_come_from_the_kit():
    assert wh.torch_pin(wh.kit_project()) == "torch==2.13.0"
    assert wh.kit_version() == scrnn_lite.__version__


# --- the folder check ----------------------------------------------------------------

KIT = "scrnn_kit-0.1.0-py3-none-any.whl"
CPU_TORCH = "torch-2.13.0+cpu-cp311-cp311-manylinux_2_28_x86_64.whl"


def folder_with(tmp_path: Path, *names: str) -> Path:
    folder = tmp_path / "wheels"
    folder.mkdir()
    for name in names:
        (folder / name).write_bytes(b"")
    return folder


def test_a_cpu_folder_passes(tmp_path):
    names = (
        KIT,
        CPU_TORCH,
        "numpy-2.4.6-cp311-cp311-manylinux_2_28_x86_64.whl",
        "torch-2.13.0-cp311-none-macosx_11_0_arm64.whl",  # PyPI's macOS build is the CPU one
        "torch-2.13.0+cpu-cp311-cp311-win_amd64.whl",
    )
    folder = folder_with(tmp_path, *names, "README.txt", "wheelhouse.py")
    assert sorted(p.name for p in wh.check_folder(folder)) == sorted(names)


@pytest.mark.parametrize(
    "bad",
    [
        "torch-2.13.0-cp311-cp311-manylinux_2_28_x86_64.whl",  # PyPI's Linux build is CUDA
        "torch-2.13.0+cu128-cp311-cp311-manylinux_2_28_x86_64.whl",
        "nvidia_cublas_cu12-12.8.4.1-py3-none-manylinux_2_27_x86_64.whl",
        "triton-3.5.0-cp311-cp311-manylinux_2_27_x86_64.whl",
    ],
)
def test_a_cuda_build_is_refused(tmp_path, bad):
    folder = folder_with(tmp_path, KIT, CPU_TORCH, bad)
    with pytest.raises(
        wh.WheelhouseError, match=f"holds a CUDA build of torch \\({re.escape(bad)}\\)"
    ):
        wh.check_folder(folder)


def test_a_source_package_is_refused(tmp_path):
    folder = folder_with(tmp_path, KIT, CPU_TORCH, "pandocfilters-1.5.1.tar.gz")
    with pytest.raises(wh.WheelhouseError, match=r"files that are not wheels: \['pandocfilters"):
        wh.check_folder(folder)


@pytest.mark.parametrize("missing", ["torch", "scrnn_kit"])
def test_a_folder_without_torch_or_the_kit_is_refused(tmp_path, missing):
    names = [n for n in (KIT, CPU_TORCH) if not n.startswith(missing)]
    with pytest.raises(wh.WheelhouseError, match=f"holds no {missing} wheel"):
        wh.check_folder(folder_with(tmp_path, *names))


def test_install_from_a_folder_without_the_kit_says_so(tmp_path, capsys):
    assert wh.main(["install", str(tmp_path), "--venv", str(tmp_path / "env")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"wheelhouse.py install: error: {tmp_path} holds no scrnn_kit wheel: is it the "
        "wheel folder?\n"
    )
    assert not (tmp_path / "env").exists()


# --- installing without network ------------------------------------------------------


def offline_env(**extra: str) -> dict[str, str]:
    """The environment for pip without its configuration (no extra indexes or wheel
    folders of this machine) and without this checkout on the path."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_") and k != "PYTHONPATH"}
    env["PIP_CONFIG_FILE"] = os.devnull  # pip then reads no configuration file at all
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return {**env, **extra}


def no_network_prefix() -> list[str]:
    """``unshare -n`` where it works: the command then has no network at all."""
    unshare = shutil.which("unshare")
    if unshare and subprocess.run([unshare, "-n", "true"], capture_output=True).returncode == 0:
        return [unshare, "-n"]
    return []


def site_view(folder: Path) -> Path:
    """This environment's site-packages without the kit: links to everything else."""
    skip = ("scrnn_kit", "scrnn-kit", "__editable__", "scrnn_lite", "data_tools")
    folder.mkdir()
    for site in dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib")):
        for entry in Path(site).iterdir():
            if entry.name.lower().startswith(skip) or entry.suffix == ".pth":
                continue
            if not (folder / entry.name).exists():
                (folder / entry.name).symlink_to(entry)
    return folder


def copy_source(dest: Path) -> Path:
    """The kit's source, so that building its wheel writes nothing into the checkout."""
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in ("pyproject.toml", "README.md"):
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, dest / name)
    for name in ("scrnn_lite", "data_tools"):
        shutil.copytree(REPO / name, dest / name, ignore=ignore)
    return dest


def package_files(folder: Path) -> list[str]:
    return sorted(
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


def run_checked(cmd: list[str], env: dict[str, str], cwd: Path) -> str:
    done = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{cmd} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def doctor_report(python: Path, env: dict[str, str], cwd: Path) -> dict:
    scrnn = python.with_name("scrnn")
    done = subprocess.run([str(scrnn), "doctor", "--json"], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    report = json.loads(done.stdout)
    assert done.returncode == 0, json.dumps(report, indent=1)
    return report


@pytest.mark.slow
def test_the_kits_wheel_installs_without_network_into_a_fresh_venv(tmp_path):
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    built = wh.build_kit_wheel(wheels, repo=copy_source(tmp_path / "src"), isolation=False)
    assert built.name == f"scrnn_kit-{scrnn_lite.__version__}-py3-none-any.whl"

    venv = tmp_path / "fresh"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = wh.venv_python(venv)
    site = run_checked(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        offline_env(),
        tmp_path,
    ).strip()
    (Path(site) / "dependencies-of-this-env.pth").write_text(f"{site_view(tmp_path / 'view')}\n")

    env = offline_env(PATH=str(python.parent) + os.pathsep + os.environ["PATH"])
    install = [*no_network_prefix(), str(python), "-m", "pip", "install", "--no-index",
               "--find-links", str(wheels), "scrnn-kit[dev]"]  # fmt: skip
    out = run_checked(install, env, tmp_path)
    # every dependency was already there: the kit is all that came from the folder
    assert f"Successfully installed scrnn-kit-{scrnn_lite.__version__}" in out.splitlines()

    where = run_checked(
        [str(python), "-c", "import scrnn_lite, data_tools; print(scrnn_lite.__file__)"],
        env,
        tmp_path,
    ).strip()
    package = Path(where).parent
    assert package.parent == Path(site)  # the installed copy, not the checkout
    for name in ("scrnn_lite", "data_tools"):  # every source file, package data included
        assert package_files(Path(site) / name) == package_files(tmp_path / "src" / name), name
    # the dependencies' Jupyter files (kernelspec, widget front-end) live in this env's share/
    jupyter = Path(sys.prefix) / "share" / "jupyter"
    report = doctor_report(python, {**env, "JUPYTER_PATH": str(jupyter)}, tmp_path)
    assert report["ok"] and report["python"] == str(python)
    assert {c["name"]: c["status"] for c in report["checks"]}["widgets"] == "ok"


@pytest.mark.slow
def test_the_whole_wheel_folder_installs_into_a_bare_venv(tmp_path):
    folder = os.environ.get("SCRNN_WHEELHOUSE")
    if not folder:
        pytest.skip("SCRNN_WHEELHOUSE is not set (a folder made by scripts/wheelhouse.py build)")
    wheels = Path(folder)
    wh.check_folder(wheels)
    venv = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = wh.venv_python(venv)
    env = offline_env(PATH=str(python.parent) + os.pathsep + os.environ["PATH"])
    run_checked([*no_network_prefix(), str(python), "-m", "pip", "install", "--no-index",
                 "--find-links", str(wheels), "scrnn-kit[dev]"], env, tmp_path)  # fmt: skip
    report = doctor_report(python, env, tmp_path)
    statuses = {c["name"]: c["status"] for c in report["checks"]}
    assert report["ok"] and statuses["widgets"] == statuses["kernel"] == "ok", statuses
