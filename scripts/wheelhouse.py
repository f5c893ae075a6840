#!/usr/bin/env python3
"""A wheel folder for a workshop room: built once where there is network, installed on
every laptop without it.

On one machine with network, from the kit's folder:

    python scripts/wheelhouse.py build WHEELS                  # for machines like this one
    python scripts/wheelhouse.py build WHEELS --platform win_amd64 --platform macosx_11_0_arm64

WHEELS then holds the kit's own wheel, the CPU build of torch (from the PyTorch index,
never a CUDA build), every other dependency of ``scrnn-kit[dev]`` as a wheel (from
PyPI), and a copy of this script. Copy it to a USB stick or a shared folder; on each
laptop, with Python 3.11 and no network:

    python WHEELS/wheelhouse.py install WHEELS --venv scrnn-env

which makes the virtual environment, runs
``pip install --no-index --find-links WHEELS "scrnn-kit[dev]"`` in it and then
``scrnn doctor``. The same pip command works by hand in any environment.

Wheels are per platform and per Python version: build for each kind of laptop in the
room (``--platform``, repeatable; ``--python-version``, default 3.11). Only wheels are
fetched (``--only-binary=:all:``): a source package in the folder would need a compiler
and build tools on the laptop. Standard library only, so it runs before anything is
installed.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TORCH_INDEX = "https://download.pytorch.org/whl/cpu"
PYPI = "https://pypi.org/simple"
PYTHON_VERSIONS = ("3.11",)
# A CUDA build of torch on Linux pulls these in, several GB of them.
CUDA_ONLY = re.compile(r"^(nvidia[_-]|triton-|cuda[_-])", re.I)


class WheelhouseError(Exception):
    """Something the person running the script can fix; printed as one line."""


def pip(python: str | os.PathLike, *args: str) -> None:
    """Run ``python -m pip ARGS``, echoing the command; a failure names it."""
    cmd = [str(python), "-m", "pip", *args]
    print("+ " + " ".join(cmd), flush=True)
    if subprocess.run(cmd).returncode != 0:
        raise WheelhouseError(f"`{' '.join(cmd)}` failed (see pip's message above)")


def kit_project(repo: Path = REPO) -> dict:
    """The ``[project]`` table of the kit's pyproject.toml."""
    import tomllib  # here, not at the top: `install` must run on any Python to say which

    path = repo / "pyproject.toml"
    if not path.is_file():
        raise WheelhouseError(f"{path} not found: run this from a copy of the kit's source")
    return tomllib.loads(path.read_text())["project"]


def torch_pin(project: dict) -> str:
    pins = [d.replace(" ", "") for d in project["dependencies"] if re.match(r"torch\b", d)]
    if len(pins) != 1 or "==" not in pins[0]:
        raise WheelhouseError(f"pyproject.toml should pin torch exactly, found {pins}")
    return pins[0]


def kit_version(repo: Path = REPO) -> str:
    text = (repo / "scrnn_lite" / "__init__.py").read_text()
    match = re.search(r'^__version__ = "([^"]+)"', text, re.M)
    if not match:
        raise WheelhouseError("no __version__ in scrnn_lite/__init__.py")
    return match.group(1)


def build_kit_wheel(dest: Path, repo: Path = REPO, isolation: bool = True) -> Path:
    """The kit's own wheel into ``dest``. Without ``isolation`` the build uses the
    setuptools already installed and needs no network."""
    before = set(dest.glob("scrnn_kit-*.whl"))
    flags = [] if isolation else ["--no-build-isolation", "--no-index"]
    pip(sys.executable, "wheel", "--no-deps", *flags, "--wheel-dir", str(dest), str(repo))
    built = sorted(set(dest.glob("scrnn_kit-*.whl")) - before) or sorted(
        dest.glob(f"scrnn_kit-{kit_version(repo)}-*.whl")
    )
    if not built:
        raise WheelhouseError(f"no scrnn_kit wheel appeared in {dest}")
    return built[-1]


def target_flags(platform: str | None, python_version: str) -> list[str]:
    """pip's flags for wheels of another platform / Python than this one."""
    if platform is None and python_version == f"{sys.version_info[0]}.{sys.version_info[1]}":
        return []
    flags = ["--python-version", python_version, "--implementation", "cp"]
    return flags + (["--platform", platform] if platform else [])


def source_flags(source: str) -> list[str]:
    """An index URL, or a local folder of wheels (used as the only source)."""
    if Path(source).is_dir():
        return ["--no-index", "--find-links", str(Path(source).resolve())]
    return ["--index-url", source]


def download_commands(
    dest: Path, version: str, torch: str, target: list[str], torch_source: str, index: str
) -> list[list[str]]:
    """The two pip downloads for one target. torch comes first and alone from its CPU
    source, so that an unreachable PyTorch index stops the build instead of letting pip
    take PyPI's CUDA build; the kit and the rest then resolve against it (``--find-links
    DEST``: pip prefers the ``+cpu`` wheel already there)."""
    common = ["download", "--dest", str(dest), "--only-binary=:all:", *target]
    return [
        [*common, "--no-deps", *source_flags(torch_source), torch],
        [*common, "--find-links", str(dest), *source_flags(index), f"scrnn-kit[dev]=={version}"],
    ]


def is_cuda_torch(name: str) -> bool:
    """A CUDA build by its file name: ``+cu128``, or PyPI's Linux x86-64 wheel (which is
    the CUDA build there; the CPU one carries ``+cpu``)."""
    if not name.startswith("torch-"):
        return False
    version = name.split("-")[1]
    return "+cu" in version or ("+" not in version and "linux" in name and "x86_64" in name)


def check_folder(dest: Path) -> list[Path]:
    """The folder's wheels, after checking that it holds no CUDA build and only wheels."""
    files = sorted(p for p in dest.iterdir() if p.is_file() and p.name != Path(__file__).name)
    wheels = [p for p in files if p.suffix == ".whl"]
    others = [p.name for p in files if p.suffix != ".whl" and p.name != "README.txt"]
    if others:
        raise WheelhouseError(f"{dest} holds files that are not wheels: {others}")
    cuda = [p.name for p in wheels if CUDA_ONLY.match(p.name) or is_cuda_torch(p.name)]
    if cuda:
        raise WheelhouseError(
            f"{dest} holds a CUDA build of torch ({', '.join(cuda[:3])}"
            f"{', ...' if len(cuda) > 3 else ''}): remove those wheels and "
            f"build again with the PyTorch CPU index reachable ({TORCH_INDEX})"
        )
    if not any(p.name.startswith("torch-") for p in wheels):
        raise WheelhouseError(f"{dest} holds no torch wheel")
    if not any(p.name.startswith("scrnn_kit-") for p in wheels):
        raise WheelhouseError(f"{dest} holds no scrnn_kit wheel")
    return wheels


INSTALL_NOTE = """\
scrnn-kit, offline. With Python 3.11 and this folder ({name}), no network needed:

  python {name}/wheelhouse.py install {name} --venv scrnn-env

or by hand:

  python -m venv scrnn-env
  . scrnn-env/bin/activate            (Windows: scrnn-env\\Scripts\\activate)
  pip install --no-index --find-links {name} "scrnn-kit[dev]"
  scrnn doctor

Built for: {targets}.
"""


def build(args) -> int:
    dest = Path(args.dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    project = kit_project()
    torch = torch_pin(project)
    version = kit_version()
    build_kit_wheel(dest, isolation=not args.no_build_isolation)
    platforms = args.platform or [None]
    targets = [(p, v) for p in platforms for v in args.python_version or PYTHON_VERSIONS]
    for platform, python_version in targets:
        target = target_flags(platform, python_version)
        for cmd in download_commands(dest, version, torch, target, args.torch_index, args.index):
            pip(sys.executable, *cmd)
    wheels = check_folder(dest)
    shutil.copy2(__file__, dest / Path(__file__).name)
    names = [f"{p or 'this machine'} / Python {v}" for p, v in targets]
    (dest / "README.txt").write_text(INSTALL_NOTE.format(name=dest.name, targets="; ".join(names)))
    size = sum(p.stat().st_size for p in wheels) / 1e6
    print(f"\n{dest}: {len(wheels)} wheels, {size:.0f} MB, for {'; '.join(names)}.")
    print(f"On each laptop: python {dest.name}/wheelhouse.py install {dest.name} --venv scrnn-env")
    return 0


def venv_python(venv: Path) -> Path:
    if os.name == "nt":
        return venv / "Scripts" / "python.exe"
    return venv / "bin" / "python"


def make_venv(venv: Path) -> Path:
    """A fresh virtual environment; its Python."""
    if sys.version_info < (3, 11):  # noqa: UP036 - the copy in a wheel folder meets any Python
        raise WheelhouseError(
            f"this is Python {sys.version_info[0]}.{sys.version_info[1]}; the kit needs 3.11: "
            "run this script with python3.11"
        )
    if venv.exists():
        raise WheelhouseError(f"{venv} exists already: choose another --venv, or remove it")
    print(f"+ {sys.executable} -m venv {venv}", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    return venv_python(venv)


def install_offline(python: Path, wheels: Path) -> None:
    """``pip install --no-index --find-links WHEELS scrnn-kit[dev]``: no network used."""
    pip(python, "install", "--no-index", "--find-links", str(wheels), "scrnn-kit[dev]")


def install(args) -> int:
    wheels = Path(args.wheels).resolve()
    if not any(wheels.glob("scrnn_kit-*.whl")):
        raise WheelhouseError(f"{wheels} holds no scrnn_kit wheel: is it the wheel folder?")
    python = make_venv(Path(args.venv).resolve())
    install_offline(python, wheels)
    scrnn = python.with_name("scrnn" + (".exe" if os.name == "nt" else ""))
    print(f"+ {scrnn} doctor", flush=True)
    status = subprocess.run([str(scrnn), "doctor"]).returncode
    activate = python.with_name("activate")
    activate_cmd = str(activate) if os.name == "nt" else f". {activate}"
    print(f"\nInstalled. Start with: {activate_cmd}  then  jupyter lab")
    return status


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wheelhouse.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="download every wheel the kit needs into a folder")
    b.add_argument("dest", help="the wheel folder (made if missing; may hold earlier builds)")
    b.add_argument(
        "--platform",
        action="append",
        help="a pip platform tag, repeatable: manylinux_2_28_x86_64, "
        "manylinux_2_28_aarch64, macosx_11_0_arm64, win_amd64 (default: this machine)",
    )
    b.add_argument(
        "--python-version",
        action="append",
        help="repeatable (default: 3.11); the laptops' Python must match",
    )
    b.add_argument(
        "--torch-index",
        default=TORCH_INDEX,
        help=f"where torch comes from: an index URL (default {TORCH_INDEX}) or "
        "a folder holding the torch wheels",
    )
    b.add_argument(
        "--index",
        default=PYPI,
        help=f"where the rest comes from: an index URL (default {PYPI}) or a folder",
    )
    b.add_argument(
        "--no-build-isolation",
        action="store_true",
        help="build the kit's wheel with the setuptools installed here",
    )
    b.set_defaults(func=build)
    i = sub.add_parser("install", help="make a virtual environment and install from the folder")
    i.add_argument("wheels", help="the wheel folder")
    i.add_argument(
        "--venv", default="scrnn-env", help="the environment to make (default: scrnn-env)"
    )
    i.set_defaults(func=install)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except WheelhouseError as err:
        print(f"wheelhouse.py {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
