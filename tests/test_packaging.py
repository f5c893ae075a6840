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


def test_environment_yml_lists_the_runtime_and_dev_dependencies_of_pyproject():
    project = pyproject()["project"]
    want = project["dependencies"] + project["optional-dependencies"]["dev"]
    got = [e for e in environment_pip() if e != "-e ."]
    assert sorted(map(normalized, got)) == sorted(map(normalized, want))
    assert "-e ." in environment_pip()  # the kit itself, editable


def test_environment_yml_parser_reads_the_pip_section():
    entries = environment_pip()
    assert entries[0] == TORCH_PIN and entries[-1] == "-e ."
    assert "python=3.11" not in entries  # a conda entry, not a pip one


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
    assert len(blocks) == 2
    demo, tests = blocks
    assert len(demo.splitlines()) == len(tests.splitlines()) == 1
    assert demo.endswith("scrnn demo")
    ci = ci_test_command()
    assert ci == 'pip install -e ".[dev]" && pytest'
    # the README's second command is the CI's, after the same fresh virtual environment
    assert tests.endswith(ci)
    venv = tests[: -len(ci)]
    assert venv == "python3 -m venv .venv && . .venv/bin/activate && "
    assert demo == venv + "pip install -e . && scrnn demo"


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
