"""``scrnn doctor``: will the notebooks run in this environment?

One command for the first minutes of a workshop. Each check says what it found and, when
something is wrong, what to do about it in plain words:

- **python**: Python 3.11 or newer.
- **packages**: the kit's dependencies installed at the versions ``pyproject.toml`` asks
  for, and importable.
- **torch**: torch imports; its build (CPU or CUDA) and whether a GPU is usable.
- **model**: a tiny SC-RNN predicts and back-propagates (a fraction of a second).
- **compiler**: the C compiler for the fast walk (optional: the kit works without it).
- **widgets**: JupyterLab, ipywidgets and the widget front-end installed and matching.
- **kernel**: the notebooks' kernel is this environment's Python.
- **cache** and **data**: where the parse cache and the data are; whether Human3.6M is
  found (``SCRNN_DATA`` for the notebooks, ``H36M_ROOT`` for the tests), one recording
  parsed to show that the files are what their names say.

The exit status is 0 when every required check passes (optional ones only warn), 1 when
one fails. ``--json`` prints the same as one JSON object, for an instructor collecting a
room's results.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

MIN_PYTHON = (3, 11)
KIT_KERNEL = "scrnn-kit"
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
WIDGET_FRONTEND = "@jupyter-widgets/jupyterlab-manager"
SLOW_SECONDS = 5.0  # the tiny model's pass takes well under a second on a laptop
PROTOCOL_SUBJECT = 5  # the protocol's test subject (srnn8 windows)
BARE_KERNEL = "the Python of the JupyterLab that starts it"

Status = Literal["ok", "warn", "fail", "skip"]


@dataclass
class Check:
    """One check's result. ``fix`` says what to do; empty when there is nothing to do."""

    name: str
    status: Status
    summary: str
    fix: str = ""
    required: bool = True
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        return self.required and self.status == "fail"


# --- helpers -------------------------------------------------------------------------


def python_command() -> str:
    """How to call this environment's Python in a fix: ``python`` when that is what the
    shell finds, else the full path (the usual trouble is a second Python on the PATH)."""
    found = shutil.which("python")
    if found and Path(found).absolute() == Path(sys.executable).absolute():
        return "python"
    return shlex.quote(sys.executable)


def pip_install(*requirements: str, extra: str = "") -> str:
    """A pip command for this environment, e.g. ``python -m pip install 'numpy>=2'``."""
    words = " ".join(shlex.quote(r) for r in requirements)
    return f"{python_command()} -m pip install {extra}{words}"


def import_error(module: str) -> str | None:
    """None when ``module`` imports, else the error in one line."""
    try:
        importlib.import_module(module)
    except Exception as err:  # a broken install raises anything, not only ImportError
        return f"{type(err).__name__}: {err}".splitlines()[0]
    return None


def installed_version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def kit_requirements() -> list[str]:
    """The kit's runtime requirements: from the installed distribution, else from the
    ``pyproject.toml`` of a checkout this package was imported from."""
    try:
        reqs = importlib.metadata.requires("scrnn-kit") or []
    except importlib.metadata.PackageNotFoundError:
        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        if not pyproject.is_file():
            return []
        import tomllib

        reqs = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    return [r for r in reqs if "extra ==" not in r]


def torch_requirement() -> str:
    """The pinned torch requirement (``torch==2.13.0``), for the fix commands."""
    for req in kit_requirements():
        if req.replace(" ", "").startswith("torch=="):
            return req.replace(" ", "")
    return "torch"


# --- the checks ----------------------------------------------------------------------


def check_python() -> Check:
    v = sys.version_info
    found = f"Python {v[0]}.{v[1]}.{v[2]} at {sys.executable}"
    if tuple(v[:2]) >= MIN_PYTHON:
        return Check("python", "ok", found)
    need = ".".join(map(str, MIN_PYTHON))
    return Check(
        "python",
        "fail",
        f"{found}; the kit needs Python {need} or newer",
        f"Install Python {need} (python.org, your package manager, or "
        f"`conda create -n scrnn-kit python={need}`), make a fresh environment with it "
        f"(`python{need} -m venv .venv`) and install the kit there.",
    )


def _requirement_problem(requirement: str) -> tuple[str, str] | None:
    """(problem, fix) for one requirement, or None when it is met."""
    from packaging.requirements import Requirement

    req = Requirement(requirement)
    if req.marker is not None and not req.marker.evaluate():
        return None
    version = installed_version(req.name)
    if version is None:
        return f"{req.name} is not installed", pip_install(str(req))
    if req.specifier and not req.specifier.contains(version, prereleases=True):
        return (
            f"{req.name} {version} is installed, the kit needs {req.name}{req.specifier}",
            pip_install(str(req)),
        )
    error = import_error(req.name.replace("-", "_").lower())
    if error is not None:
        return (
            f"{req.name} {version} is installed but does not import ({error})",
            pip_install(str(req), extra="--force-reinstall "),
        )
    return None


def check_packages() -> Check:
    reqs = kit_requirements()
    if not reqs:
        return Check(
            "packages",
            "warn",
            "scrnn-kit is not installed as a package, so its requirements are unknown",
            f"From the kit's folder: `{python_command()} -m pip install -e .`",
            required=False,
        )
    problems = [p for p in map(_requirement_problem, reqs) if p is not None]
    if not problems:
        from packaging.requirements import Requirement

        names = [Requirement(r).name for r in reqs]
        found = ", ".join(f"{n} {installed_version(n)}" for n in names)
        return Check("packages", "ok", f"as the kit needs: {found}")
    return Check(
        "packages",
        "fail",
        "; ".join(problem for problem, _ in problems),
        " ; ".join(f"`{fix}`" for _, fix in problems),
        details={"problems": [problem for problem, _ in problems]},
    )


def check_torch() -> Check:
    error = import_error("torch")
    if error is not None:
        return Check(
            "torch",
            "fail",
            f"torch does not import ({error})",
            "Install the CPU build (a few hundred MB, enough for every notebook): "
            f"`{pip_install(torch_requirement(), extra=f'--index-url {CPU_INDEX} ')}`",
        )
    import torch

    cuda = torch.version.cuda
    details = {"version": torch.__version__, "cuda": cuda, "gpu": None}
    if cuda is None:
        return Check(
            "torch",
            "ok",
            f"torch {torch.__version__}, CPU build: the notebooks run on the CPU",
            details=details,
        )
    if torch.cuda.is_available():
        details["gpu"] = torch.cuda.get_device_name(0)
        return Check(
            "torch",
            "ok",
            f"torch {torch.__version__}, CUDA {cuda} build; GPU usable: {details['gpu']}",
            details=details,
        )
    return Check(
        "torch",
        "warn",
        f"torch {torch.__version__}, CUDA {cuda} build, but no GPU is usable: it runs on "
        "the CPU, from an install several GB larger than needed",
        "Nothing to do for the notebooks. To free the space, install the CPU build: "
        f"`{pip_install(torch_requirement(), extra=f'--index-url {CPU_INDEX} ')}`",
        details=details,
    )


def _tiny_pass() -> tuple[float, tuple[int, ...]]:
    """Forward and backward of a tiny SC-RNN; (seconds, prediction shape). Raises on any
    problem, naming it."""
    import torch

    from scrnn_lite.config import model_config
    from scrnn_lite.registry import build_model

    start = time.perf_counter()
    with torch.random.fork_rng(devices=[]):  # leaves the caller's random state alone
        torch.manual_seed(0)
        model = build_model(model_config("scrnn", hidden_size=16, n_observed=10))
        observed = torch.randn(2, 10, 99)
        prediction = model(observed, 5)
        if tuple(prediction.shape) != (2, 5, 99):
            raise RuntimeError(f"prediction has shape {tuple(prediction.shape)}, not (2, 5, 99)")
        loss = prediction.square().mean()
        loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    if not torch.isfinite(loss) or any(g is None or not torch.isfinite(g).all() for g in grads):
        raise RuntimeError("the loss or a gradient is not finite (or missing)")
    if not any(g.abs().sum() > 0 for g in grads):
        raise RuntimeError("every gradient is zero")
    return time.perf_counter() - start, tuple(prediction.shape)


def check_threads() -> Check:
    """Which thread policy the commands use here (``scrnn_lite.threads``), and whether the
    environment forces spinning threads that a busy machine makes 100x slower."""
    from scrnn_lite import threads
    from scrnn_lite.errors import ConfigError

    try:
        policy = threads.policy_from()
    except ConfigError as e:
        return Check("threads", "fail", str(e), f"Set {threads.ENV} to a number >= 1 or "
                     "'adaptive', or unset it.")  # fmt: skip
    cores = len(policy.cores)
    if policy.fixed is None:
        summary = (f"commands: adaptive, up to {cores} torch thread(s) (every free core, "
                   "fewer while other processes keep cores busy); notebooks: 1 thread")  # fmt: skip
    else:
        summary = (f"commands: {policy.fixed} torch thread(s), fixed by {policy.source}; "
                   "notebooks: 1 thread")  # fmt: skip
    details = {"policy": policy.name, "source": policy.source, "cores": cores}
    if os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "ACTIVE":
        return Check("threads", "warn", summary + "; OMP_WAIT_POLICY=ACTIVE makes threads "
                     "spin, and a second busy process then slows every step up to 100x",
                     "Unset OMP_WAIT_POLICY.", details=details)  # fmt: skip
    return Check("threads", "ok", summary, details=details)


def check_model() -> Check:
    try:
        seconds, _ = _tiny_pass()
    except Exception as err:
        return Check(
            "model",
            "fail",
            f"a tiny SC-RNN failed: {type(err).__name__}: {err}".splitlines()[0],
            "Reinstall the kit in this environment (from its folder: "
            f"`{python_command()} -m pip install -e .`); if it still fails, report the "
            "message above with the output of `scrnn doctor --json`.",
        )
    summary = (
        f"a tiny SC-RNN (hidden size 16, 10 observed frames) predicted 5 frames and "
        f"back-propagated in {seconds:.2f} s"
    )
    details = {"seconds": round(seconds, 3)}
    if seconds > SLOW_SECONDS:
        return Check(
            "model",
            "warn",
            summary + ": this computer is slow",
            "The notebooks will run, but training (05) takes longer than planned: close "
            "other programs, or pair up with a neighbour.",
            details=details,
        )
    return Check("model", "ok", summary, details=details)


def check_compiler() -> Check:
    from scrnn_lite.fast import native

    status = native.status()
    if status.startswith("on"):
        from scrnn_lite.fast import native_train

        training = native_train.status()
        summary = f"fast walk {status}; in training (the walk and the encoder) {training}"
        return Check("compiler", "ok", summary, required=False)
    if not native.enabled():
        fix = "Unset SCRNN_NATIVE to use it (optional)."
    else:
        fix = (
            "Optional: the kit works without it, only training and prediction on the CPU are "
            "slower. To use it, install a C compiler (Debian/Ubuntu: `sudo apt install gcc`; "
            "Fedora: `sudo dnf install gcc`; macOS: `xcode-select --install`) or set CC to one."
        )
    summary = f"fast walk {status}; everything runs in PyTorch instead"
    return Check("compiler", "warn", summary, fix, required=False)


def labextension_dirs() -> list[str]:
    """The folders JupyterLab reads prebuilt extensions from, first one winning."""
    from jupyter_core.paths import jupyter_path

    return jupyter_path("labextensions")


def _frontend_problem(widgets_version: str) -> tuple[str, str] | None:
    """(problem, fix) when JupyterLab would not load the widget front-end that
    ``jupyterlab_widgets`` installed, else None."""
    from jupyterlab_server.config import get_federated_extensions

    loaded = get_federated_extensions(labextension_dirs()).get(WIDGET_FRONTEND)
    reinstall = pip_install(f"jupyterlab_widgets=={widgets_version}", extra="--force-reinstall ")
    if loaded is None:
        return (
            f"JupyterLab finds no widget front-end ({WIDGET_FRONTEND}): sliders would show as text",
            f"`{reinstall}`",
        )
    shipped = _shipped_frontend_version()
    if shipped is not None and loaded["version"] != shipped:
        return (
            f"JupyterLab loads widget front-end {loaded['version']} from {loaded['ext_path']}, "
            f"not {shipped} of jupyterlab_widgets {widgets_version}: widgets may not render",
            f"Remove the old copy (`{shlex.quote(loaded['ext_path'])}`), or `{reinstall}`",
        )
    return None


def _shipped_frontend_version() -> str | None:
    """The front-end version the installed jupyterlab_widgets carries."""
    try:
        dist = importlib.metadata.distribution("jupyterlab_widgets")
    except importlib.metadata.PackageNotFoundError:
        return None
    tail = f"{WIDGET_FRONTEND}/package.json"
    for f in dist.files or []:
        if str(f).replace("\\", "/").endswith(tail):
            path = Path(dist.locate_file(f))
            if path.is_file():
                return json.loads(path.read_text())["version"]
    return None


def _widget_requirement_problem() -> tuple[str, str] | None:
    """ipywidgets names the jupyterlab_widgets it works with; is that one installed?"""
    from packaging.requirements import Requirement

    have = installed_version("jupyterlab_widgets")
    for text in importlib.metadata.requires("ipywidgets") or []:
        req = Requirement(text)
        if req.name.replace("-", "_").lower() == "jupyterlab_widgets" and req.marker is None:
            if not req.specifier.contains(have, prereleases=True):
                return (
                    f"ipywidgets {installed_version('ipywidgets')} needs {req}, but "
                    f"jupyterlab_widgets {have} is installed: widgets would not render",
                    f"`{pip_install(str(req))}`",
                )
    return None


def check_widgets() -> Check:
    modules = ("jupyterlab", "ipywidgets", "jupyterlab_widgets")
    missing = [(m, import_error(m)) for m in modules]
    missing = [(m, e) for m, e in missing if e is not None]
    if missing:
        return Check(
            "widgets",
            "fail",
            "; ".join(f"{m} does not import ({e})" for m, e in missing),
            f"`{pip_install('jupyterlab>=4.0', 'ipywidgets>=8.1')}` (it brings the front-end)",
        )
    versions = {m: installed_version(m) for m in modules}
    problem = _widget_requirement_problem() or _frontend_problem(versions["jupyterlab_widgets"])
    if problem is not None:
        return Check("widgets", "fail", problem[0], problem[1], details=versions)
    found = ", ".join(f"{m} {v}" for m, v in versions.items())
    return Check("widgets", "ok", f"{found}; the front-end is found", details=versions)


def kernel_prefix(executable: str) -> str | None:
    """``sys.prefix`` of the Python at ``executable``, or None when it does not run."""
    try:
        done = subprocess.run(
            [executable, "-c", "import sys; print(sys.prefix)"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0 or not done.stdout.strip():
        return None
    return done.stdout.strip()


def _same_prefix(prefix: str | None) -> bool:
    return prefix is not None and Path(prefix).resolve() == Path(sys.prefix).resolve()


def _kernel_python(spec) -> tuple[str, bool]:
    """(what the kernel runs, whether that is this environment). A bare ``python`` is
    replaced by Jupyter with the Python that runs JupyterLab."""
    exe = spec.argv[0]
    bare = {"python", "python3", f"python3.{sys.version_info[1]}"}
    if exe in bare:
        return BARE_KERNEL, True
    return exe, _same_prefix(kernel_prefix(exe))


def _jupyter_on_path_problem() -> str | None:
    """Typing `jupyter lab` should start this environment's JupyterLab."""
    found = shutil.which("jupyter")
    ours = Path(sysconfig.get_path("scripts")).resolve()
    if found is None:
        return "`jupyter` is not on the PATH (is this environment activated?)"
    if Path(found).resolve().parent != ours:
        return f"`jupyter` on the PATH is {found}, from another environment"
    return None


def check_kernel() -> Check:
    error = import_error("jupyter_client.kernelspec") or import_error("ipykernel")
    if error is not None:
        return Check(
            "kernel",
            "fail",
            f"no Jupyter kernel support ({error})",
            f"`{pip_install('jupyterlab>=4.0')}`",
        )
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    manager = KernelSpecManager()
    found: dict[str, tuple[str, bool]] = {}
    for name in ("python3", KIT_KERNEL):
        try:
            found[name] = _kernel_python(manager.get_kernel_spec(name))
        except NoSuchKernel:
            pass
        except Exception as err:  # a kernel.json that is no JSON, or lacks its keys
            return _broken_kernel(manager, name, err)
    details = {name: {"runs": runs, "this_environment": ok} for name, (runs, ok) in found.items()}
    start = f"{python_command()} -m jupyter lab"
    path_problem = _jupyter_on_path_problem()
    if found.get("python3", ("", False))[1]:
        runs = found["python3"][0]
        if runs != BARE_KERNEL:
            summary = f"the notebooks' kernel 'python3' runs {runs}, this environment"
            return Check("kernel", "ok", summary, details=details)
        summary = f"the notebooks' kernel 'python3' runs {runs}"
        if path_problem:
            return Check(
                "kernel",
                "warn",
                f"{summary}; {path_problem}",
                f"Start JupyterLab as `{start}`.",
                details=details,
            )
        summary += "; `jupyter` on the PATH is this environment's"
        return Check("kernel", "ok", summary, details=details)
    install = f"{python_command()} -m ipykernel install --user --name {KIT_KERNEL}"
    where = found["python3"][0] if "python3" in found else "nothing (no such kernel)"
    if found.get(KIT_KERNEL, ("", False))[1]:
        return Check(
            "kernel",
            "warn",
            f"the kernel 'python3' runs {where}, not this "
            f"environment; the kernel '{KIT_KERNEL}' does",
            f"In each notebook choose the kernel '{KIT_KERNEL}' (Kernel > Change Kernel).",
            details=details,
        )
    return Check(
        "kernel",
        "fail",
        f"the notebooks' kernel 'python3' runs {where}, not this environment: the notebooks "
        "would not find the kit",
        f"Register this environment as a kernel: `{install}`, then choose '{KIT_KERNEL}' in "
        "each notebook (Kernel > Change Kernel).",
        details=details,
    )


def _broken_kernel(manager, name: str, err: Exception) -> Check:
    """The kernel check when the kernelspec ``name`` cannot be read: the file named."""
    folder = manager.find_kernel_specs().get(name)
    spec = Path(folder) / "kernel.json" if folder else Path(f"kernels/{name}/kernel.json")
    why = f"{type(err).__name__}: {err}".splitlines()[0]
    install = f"{python_command()} -m ipykernel install --user --name {KIT_KERNEL}"
    return Check(
        "kernel",
        "fail",
        f"the kernelspec of '{name}' cannot be read: {spec} ({why})",
        f"Repair or remove {shlex.quote(str(spec))} (Jupyter reads it to start the kernel "
        f"'{name}'); to register this environment instead: `{install}`.",
        details={"kernel": name, "file": str(spec)},
    )


def _writable(folder: Path) -> bool:
    """Whether ``folder`` exists writable or could be made (its nearest existing parent)."""
    for p in (folder, *folder.parents):
        if p.exists():
            return p.is_dir() and os.access(p, os.W_OK)
    return False


def check_cache() -> Check:
    from data_tools.cache import cache_dir

    folder = cache_dir()
    if folder is None:
        return Check(
            "cache", "ok", "off (SCRNN_CACHE=off): data files are parsed each time", required=False
        )
    if _writable(folder):
        return Check("cache", "ok", f"{folder}", required=False, details={"path": str(folder)})
    return Check(
        "cache",
        "warn",
        f"{folder} cannot be written: data files are parsed again each time, and the fast "
        "walk is built in a temporary folder",
        "Set SCRNN_CACHE to a folder you can write (e.g. `export SCRNN_CACHE=$HOME/scrnn-cache`).",
        required=False,
        details={"path": str(folder)},
    )


def describe_data(variable: str) -> tuple[Status, str, str]:
    """(status, summary, fix) of the data folder named by an environment variable."""
    from data_tools.errors import DataError
    from data_tools.h36m import SUBJECTS, SUBS, H36MDataset

    value = os.environ.get(variable)
    if not value:
        return "ok", f"{variable} is not set", ""
    if value == "synthetic":
        return "ok", f"{variable}=synthetic: synthetic motion", ""
    unset = f"or unset {variable} to use synthetic motion"
    if not Path(value).expanduser().is_dir():
        return (
            "fail",
            f"{variable}={value}: no such folder",
            (
                f"Point {variable} at the folder that holds S1/, S5/, ... (docs/workshop.md, "
                f"'Real Human3.6M'), {unset}."
            ),
        )
    try:
        data = H36MDataset(value)
        counts = {
            s: sum(data.has(s, a, k) for a in data.actions(s) for k in SUBS) for s in data.subjects
        }
    except DataError as err:
        if "permission denied" not in str(err):  # the reader found no recordings
            counts = {}
        else:
            fix = f"Make the folder readable, point {variable} at a copy you can read, {unset}."
            return "fail", f"{variable}={value}: cannot be read ({err})", fix
    except OSError as err:  # e.g. a folder of another user's
        return (
            "fail",
            f"{variable}={value}: cannot be read ({err})",
            (f"Make the folder readable, point {variable} at a copy you can read, {unset}."),
        )
    counts = {s: n for s, n in counts.items() if n}
    if not counts:
        return (
            "fail",
            f"{variable}={value}: no recordings found",
            (
                f"The folder should hold ROOT/S1/walking_1.txt[.gz] ... (README, 'Getting "
                f"Human3.6M'); point {variable} at that ROOT, {unset}."
            ),
        )
    unreadable = _unreadable_recording(data, counts)
    if unreadable is not None:
        return (
            "fail",
            f"{variable}={value}: files named as recordings, but {unreadable}",
            f"`scrnn data check {shlex.quote(value)}` lists every file that cannot be read; "
            f"point {variable} at a Human3.6M folder of the exponential-map release, {unset}.",
        )
    subjects = ", ".join(f"S{s} ({n})" for s, n in counts.items())
    summary = f"{variable}={value}: Human3.6M found, recordings of {subjects}"
    missing = [s for s in SUBJECTS if s not in counts]
    if PROTOCOL_SUBJECT in missing:
        return (
            "warn",
            summary + f"; S{PROTOCOL_SUBJECT}, the protocol's test subject, is missing",
            f"Evaluation scores S{PROTOCOL_SUBJECT} by default: add it, or "
            "pass `--subject` with one you have.",
        )
    return "ok", summary, ""


def _unreadable_recording(data, counts: dict[int, int]) -> str | None:
    """One recording parsed (of the test subject when there): None when it reads, else
    the reader's message naming the file and line. Names alone say nothing of contents."""
    from data_tools.errors import DataError
    from data_tools.h36m import SUBS

    subject = PROTOCOL_SUBJECT if PROTOCOL_SUBJECT in counts else next(iter(counts))
    action, sub = next((a, k) for a in data.actions(subject) for k in SUBS
                       if data.has(subject, a, k))  # fmt: skip
    try:
        data.read(subject, action, sub)
    except DataError as err:
        return str(err)
    return None


def check_data() -> Check:
    env = os.environ.get
    notebooks = describe_data("SCRNN_DATA")
    if env("H36M_ROOT") and env("H36M_ROOT") == env("SCRNN_DATA"):
        tests = ("ok", "H36M_ROOT names the same folder", "")
    else:
        tests = describe_data("H36M_ROOT")
    # H36M_ROOT only serves the tests: a problem there is never fatal for the notebooks
    if notebooks[0] == "fail":
        status: Status = "fail"
    elif notebooks[0] == "warn" or tests[0] != "ok":
        status = "warn"
    else:
        status = "ok"
    summary = f"notebooks: {notebooks[1]}; tests: {tests[1]}"
    if not env("SCRNN_DATA"):
        summary += " (the notebooks run on synthetic motion; SCRNN_DATA=ROOT for Human3.6M)"
    fix = " ".join(part for part in (notebooks[2], tests[2]) if part)
    return Check(
        "data",
        status,
        summary,
        fix,
        details={"SCRNN_DATA": env("SCRNN_DATA"), "H36M_ROOT": env("H36M_ROOT")},
    )


# --- running them --------------------------------------------------------------------

# (check, the checks it needs to have passed)
CHECKS: list[tuple[Callable[[], Check], tuple[str, ...]]] = [
    (check_python, ()),
    (check_packages, ()),
    (check_torch, ()),
    (check_threads, ("torch",)),
    (check_model, ("torch",)),
    (check_compiler, ("torch",)),
    (check_widgets, ()),
    (check_kernel, ()),
    (check_cache, ()),
    (check_data, ()),
]


def run_checks(on_result: Callable[[Check], None] | None = None) -> list[Check]:
    """Every check in turn; one that needs a failed check is skipped, saying why. A check
    that raises is reported as failed, never fatal for the others."""
    results: dict[str, Check] = {}
    for check, needs in CHECKS:
        name = check.__name__.removeprefix("check_")
        blocked = [n for n in needs if results[n].status == "fail"]
        if blocked:
            result = Check(name, "skip", f"needs {', '.join(blocked)} (see above)")
        else:
            try:
                result = check()
            except Exception as err:
                result = Check(
                    name,
                    "fail",
                    f"the check itself failed: {type(err).__name__}: {err}".splitlines()[0],
                    "Report this with `scrnn doctor --json`.",
                )
        results[name] = result
        if on_result is not None:
            on_result(result)
    return list(results.values())


def report_dict(checks: list[Check]) -> dict[str, Any]:
    from scrnn_lite import __version__

    return {
        "ok": not any(c.failed for c in checks),
        "kit": __version__,
        "python": sys.executable,
        "machine": platform.node(),
        "platform": platform.platform(),
        "checks": [asdict(c) for c in checks],
    }


def format_check(check: Check) -> str:
    mark = {"ok": "ok", "warn": "warn", "fail": "FAIL", "skip": "skip"}[check.status]
    lines = textwrap.wrap(
        f"  {mark:<5} {check.name:<9} {check.summary}",
        width=100,
        subsequent_indent=" " * 18,
        break_on_hyphens=False,
        break_long_words=False,
    )
    if check.fix and check.status != "ok":
        lines += textwrap.wrap(
            f"fix: {check.fix}",
            width=100,
            initial_indent=" " * 18,
            subsequent_indent=" " * 23,
            break_on_hyphens=False,
            break_long_words=False,
        )
    return "\n".join(lines)


def verdict(checks: list[Check]) -> str:
    failed = [c.name for c in checks if c.failed]
    warned = [c.name for c in checks if c.status == "warn"]
    note = f" ({len(warned)} warning(s), which do not stop them: {', '.join(warned)})"
    if failed:
        return (
            f"{len(failed)} problem(s) to fix before the notebooks will run: "
            f"{', '.join(failed)}. Fix them as said above, then run `scrnn doctor` again."
        )
    return "The notebooks will run here." + (note if warned else "")


def run_doctor(as_json: bool = False) -> int:
    """Run every check, print them (as they finish, or as one JSON object) and return
    the exit status: 0 when the notebooks will run, 1 otherwise."""
    from scrnn_lite import __version__

    if not as_json:
        print(f"scrnn doctor: scrnn-kit {__version__}, Python at {sys.executable}\n")
    checks = run_checks(None if as_json else lambda c: print(format_check(c), flush=True))
    if as_json:
        print(json.dumps(report_dict(checks), indent=1))
    else:
        print("\n" + verdict(checks))
    return 1 if any(c.failed for c in checks) else 0
