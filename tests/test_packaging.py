"""Tests of the packaging: one dependency list in two files, the pinned torch, the
README's commands against the CI script, the version, and the lint configuration."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import scrnn_lite

REPO = Path(__file__).resolve().parent.parent
TORCH_PIN = "torch==2.13.0"


def pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def environment_pip() -> list[str]:
    """The entries of the ``- pip:`` list of environment.yml (plain text parsing)."""
    lines = (REPO / "environment.yml").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "- pip:")
    indent = len(lines[start]) - len(lines[start].lstrip())
    entries = []
    for line in lines[start + 1 :]:
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if len(line) - len(line.lstrip()) <= indent:
            break  # back at the level of "- pip:" or above
        entry = line.strip()
        assert entry.startswith("- "), line
        entries.append(entry[2:].split(" #")[0].strip())
    return entries


def normalized(requirement: str) -> str:
    """``Name >= 1.0, <2`` -> ``name>=1.0,<2``: compare requirements, not spacing."""
    return re.sub(r"\s+", "", requirement).lower()


CPU_TORCH_INDEX = "--extra-index-url https://download.pytorch.org/whl/cpu"


def pip_requirements() -> list[str]:
    """The pip section's requirements: its entries less the options (``-e .``, an index)."""
    return [e for e in environment_pip() if not e.startswith("-")]


def test_environment_yml_lists_the_runtime_and_dev_dependencies_of_pyproject():
    project = pyproject()["project"]
    want = project["dependencies"] + project["optional-dependencies"]["dev"]
    assert sorted(map(normalized, pip_requirements())) == sorted(map(normalized, want))
    assert "-e ." in environment_pip()  # the kit itself, editable


def test_environment_yml_gets_the_cpu_build_of_torch():
    """pip reads the section as a requirements file: the CPU index is added to PyPI (not
    put in its place, where nbval and the rest are not), before torch is read."""
    entries = environment_pip()
    assert [e for e in entries if e.startswith("-")] == [CPU_TORCH_INDEX, "-e ."]
    assert entries.index(CPU_TORCH_INDEX) < entries.index(TORCH_PIN)


def test_environment_yml_parser_reads_the_pip_section():
    entries = environment_pip()
    assert entries[:2] == [CPU_TORCH_INDEX, TORCH_PIN] and entries[-1] == "-e ."
    assert "python=3.11" not in entries  # a conda entry, not a pip one


def test_environment_yml_is_what_conda_and_repo2docker_read():
    """Read as YAML, as conda and repo2docker do: one environment from conda-forge with
    Python 3.11 and pip, and the pip section the text parser above reads."""
    yaml = pytest.importorskip("yaml")
    from packaging.requirements import Requirement

    env = yaml.safe_load((REPO / "environment.yml").read_text())
    assert set(env) == {"name", "channels", "dependencies"}
    assert env["name"] == "scrnn-kit" and env["channels"] == ["conda-forge"]
    conda = [d for d in env["dependencies"] if isinstance(d, str)]
    sections = [d for d in env["dependencies"] if not isinstance(d, str)]
    assert conda == ["python=3.11", "pip"]
    assert sections == [{"pip": environment_pip()}]
    for requirement in pip_requirements():
        Requirement(requirement)  # raises on anything pip would not read as one


def test_torch_is_pinned_exactly_in_both_files():
    project = pyproject()["project"]
    torch_reqs = [d for d in project["dependencies"] if re.match(r"torch\b", d)]
    assert torch_reqs == [TORCH_PIN]
    assert [e for e in environment_pip() if re.match(r"torch\b", e)] == [TORCH_PIN]


def test_python_version_agrees():
    assert pyproject()["project"]["requires-python"] == ">=3.11"
    assert "  - python=3.11" in (REPO / "environment.yml").read_text().splitlines()


# --- the README's commands -----------------------------------------------------------


def readme_section(title: str) -> str:
    text = (REPO / "README.md").read_text()
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, f"README.md has no section '## {title}'"
    return match.group(1)


def bash_blocks(text: str) -> list[str]:
    return [b.strip() for b in re.findall(r"^```bash\n(.*?)^```", text, re.S | re.M)]


def ci_test_command() -> str:
    """The last line of ``.ci/run`` (its test part): the command it runs."""
    lines = [line for line in (REPO / ".ci" / "run").read_text().splitlines() if line.strip()]
    assert "# --- the README's test command" in "\n".join(lines[-3:])
    return lines[-1].strip()


def test_readme_fresh_machine_commands_match_the_ci_script():
    blocks = bash_blocks(readme_section("On a fresh machine"))
    assert len(blocks) == 3
    cpu, demo, tests = blocks
    # Linux without a GPU first: the same environment, the pinned torch's CPU build
    assert cpu.splitlines() == [
        "python3 -m venv .venv && . .venv/bin/activate",
        f"pip install {TORCH_PIN} --index-url https://download.pytorch.org/whl/cpu",
    ]
    assert len(demo.splitlines()) == len(tests.splitlines()) == 1
    assert demo.endswith("scrnn demo")
    ci = ci_test_command()
    assert ci == 'pip install -e ".[dev]" && pytest'
    # the README's second command is the CI's, after the same fresh virtual environment
    assert tests.endswith(ci)
    venv = tests[: -len(ci)]
    assert venv == "python3 -m venv .venv && . .venv/bin/activate && "
    assert demo == venv + "pip install -e . && scrnn demo"


def ci_chromium_step() -> str:
    """The lines of ``.ci/run`` that install Chromium for the browser test."""
    text = (REPO / ".ci" / "run").read_text()
    start = text.index("# tests/test_browser.py drives the system's Chromium")
    end = text.index("# --- the README's test command")
    return text[start:end]


def fake_tools(folder: Path, **scripts: str) -> Path:
    """A folder of executables named like the tools, each running its shell script."""
    folder.mkdir()
    for name, body in scripts.items():
        tool = folder / name.replace("_", "-")
        tool.write_text(f"#!/bin/sh\n{body}\n")
        tool.chmod(0o755)
    return folder


def run_ci_step(step: str, path: Path) -> subprocess.CompletedProcess:
    bash = shutil.which("bash") or pytest.skip("no bash")
    return subprocess.run([bash, "-c", f"set -euo pipefail\n{step}\necho went on"],
                          env={"PATH": str(path)}, capture_output=True, text=True,
                          timeout=60)  # fmt: skip


def test_ci_installs_chromium_when_missing_and_goes_on_when_it_cannot(tmp_path):
    step = ci_chromium_step()
    log = tmp_path / "apt.log"
    failing = fake_tools(tmp_path / "offline", apt_get=f'echo "$@" >> {log}; exit 100')
    done = run_ci_step(step, failing)
    assert done.returncode == 0 and done.stdout.splitlines() == [
        "Chromium could not be installed: the browser test will be skipped", "went on"]  # fmt: skip
    assert log.read_text().splitlines() == ["update -qq"]
    working = fake_tools(tmp_path / "online", apt_get=f'echo "$@" >> {log}')
    log.unlink()
    assert run_ci_step(step, working).stdout == "went on\n"
    assert log.read_text().splitlines() == [
        "update -qq", "install -y -qq --no-install-recommends chromium"]  # fmt: skip
    present = fake_tools(tmp_path / "present", chromium="", apt_get=f"echo $@ >> {log}")
    log.unlink()
    assert run_ci_step(step, present).stdout == "went on\n" and not log.exists()


def test_readme_names_the_pinned_torch():
    assert f"`{TORCH_PIN}` in `pyproject.toml`" in readme_section("On a fresh machine")


# --- the version ---------------------------------------------------------------------


def test_package_version_is_the_installed_distribution_version():
    try:
        installed = importlib.metadata.version("scrnn-kit")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("scrnn-kit is not installed (pip install -e .)")
    assert scrnn_lite.__version__ == installed
    assert pyproject()["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "scrnn_lite.__version__"
    }


def test_console_script_entry_point():
    assert pyproject()["project"]["scripts"] == {"scrnn": "scrnn_lite.cli:main"}
    try:
        eps = importlib.metadata.entry_points(group="console_scripts", name="scrnn")
    except Exception:  # pragma: no cover - metadata of an odd install
        pytest.skip("entry points are not readable")
    if not eps:
        pytest.skip("scrnn-kit is not installed (pip install -e .)")
    assert [ep.value for ep in eps] == ["scrnn_lite.cli:main"]


# --- lint ----------------------------------------------------------------------------


def ruff() -> list[str]:
    exe = Path(sys.executable).parent / "ruff"
    if exe.exists():
        return [str(exe)]
    if shutil.which("ruff"):
        return [shutil.which("ruff")]
    pytest.skip("ruff is not installed")


@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]])
def test_ruff(args):
    done = subprocess.run([*ruff(), *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
