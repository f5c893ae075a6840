"""Notebook 01 in a real browser: JupyterLab serves it, Chromium (driven by Playwright)
runs every cell through the Run menu, and the skeleton player's frame slider is moved.

What nbval cannot see is checked here: the notebook runs in JupyterLab as a student opens
it, the widget front end draws the player, and a move of its slider reaches the kernel
and comes back as a new picture. The browser is the system's Chromium (Debian's
``chromium`` package); Playwright downloads nothing. Without Playwright or Chromium the
test skips and says which is missing. A screenshot of the player is saved and its path
printed."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest

from scrnn_lite import notebooks

REPO = Path(__file__).resolve().parent.parent
NOTEBOOK = REPO / "notebooks" / "01_data.ipynb"
SERVER_START_S = 90
RUN_ALL_S = 300  # the notebook takes about 15 s under nbval; a loaded machine, far more
SLIDER_S = 60
# Chromium as root in a closed network: without these it waits on connections it cannot make
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str:
    """The system's Chromium, or skip naming what is missing."""
    path = shutil.which("chromium")
    if path is None:
        pytest.skip("no Chromium: `chromium` is not on PATH (Debian: apt-get install chromium)")
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fresh_copy(folder: Path) -> Path:
    """Notebook 01 without its stored outputs and widget state: whatever the page shows
    afterwards, this run made."""
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    nb.metadata.pop("widgets", None)
    path = folder / NOTEBOOK.name
    nbformat.write(nb, path)
    return path


def jupyter_home(root: Path) -> dict[str, str]:
    """Config, data, runtime and IPython folders of their own (none of the user's
    settings, kernels or startup files), a "python3" kernel that is this Python, and the
    repository's code first on the kernel's path."""
    import ipykernel.kernelspec

    dirs = {name: root / name for name in ("config", "data", "runtime", "ipython")}
    for folder in dirs.values():
        folder.mkdir(parents=True)
    ipykernel.kernelspec.write_kernel_spec(dirs["data"] / "kernels" / "python3")
    env = notebooks.kernel_environment()  # synthetic data: no SCRNN_DATA
    env.update(
        JUPYTER_CONFIG_DIR=str(dirs["config"]),
        JUPYTER_DATA_DIR=str(dirs["data"]),
        JUPYTER_RUNTIME_DIR=str(dirs["runtime"]),
        IPYTHONDIR=str(dirs["ipython"]),
        JUPYTER_PLATFORM_DIRS="0",
        PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")])),
    )
    return env


def server_log_tail(log: Path, lines: int = 30) -> str:
    text = log.read_text(errors="replace").splitlines() if log.exists() else []
    return "\n".join(text[-lines:])


def wait_for_server(proc: subprocess.Popen, port: int, token: str, log: Path) -> None:
    url = f"http://127.0.0.1:{port}/api/status?token={token}"
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"JupyterLab exited ({proc.returncode}):\n{server_log_tail(log)}")
        try:
            with urllib.request.urlopen(url, timeout=2) as reply:
                if reply.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    pytest.fail(f"JupyterLab did not answer within {SERVER_START_S} s:\n{server_log_tail(log)}")


@contextlib.contextmanager
def served(root: Path, home: Path):
    """JupyterLab as ``scrnn notebooks lab ROOT`` starts it, on a free localhost port;
    yields (its base URL, its token, its log file)."""
    env = jupyter_home(home)
    port, log = free_port(), home / "jupyterlab.log"
    token = secrets.token_hex(16)  # other users of this machine stay out
    args = notebooks.lab_command(root, [
        "--no-browser", "--allow-root", "--expose-app-in-browser", f"--ServerApp.port={port}",
        "--ServerApp.ip=127.0.0.1", "--ServerApp.port_retries=0",
        f"--IdentityProvider.token={token}", "--LabApp.news_url=None"])  # fmt: skip
    with log.open("wb") as out:
        # a session of its own: the server and its kernel are stopped together
        proc = subprocess.Popen(args, cwd=root, env=env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    try:
        wait_for_server(proc, port, token, log)
        yield f"http://127.0.0.1:{port}", token, log
    finally:
        stop(proc)


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server over a fresh copy of notebook 01; yields (the notebook's URL,
    the server's log file)."""
    root = tmp_path / "notebooks"
    root.mkdir()
    notebook = fresh_copy(root)
    with served(root, tmp_path / "jupyter") as (base, token, log):
        yield f"{base}/lab/tree/{notebook.name}?token={token}", log


def test_the_kits_lab_asks_no_news_question_and_checks_no_update(tmp_path):
    """JupyterLab asks every new user about news over the first notebook while its
    setting ``fetchNews`` is "none"; the kit's settings answer it beforehand."""
    root = tmp_path / "notebooks"
    root.mkdir()
    with served(root, tmp_path / "jupyter") as (base, token, _):
        url = f"{base}/lab/api/settings/@jupyterlab/apputils-extension:notification"
        with urllib.request.urlopen(f"{url}?token={token}", timeout=30) as reply:
            props = json.load(reply)["schema"]["properties"]
    assert props["fetchNews"]["default"] == "false"
    assert props["checkForUpdates"]["default"] is False


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # a kernel the server left behind
    except ProcessLookupError:
        pass
    proc.wait()


@pytest.fixture
def page(tmp_path):
    """A Chromium page (1280 x 1000) in a fresh profile."""
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="no Playwright: pip install -e '.[dev]' installs it"
    )
    executable = chromium()
    with sync_api.sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            tmp_path / "chromium-profile", executable_path=executable, headless=True,
            args=CHROMIUM_FLAGS, viewport={"width": 1280, "height": 1000},
        )  # fmt: skip
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


@pytest.fixture
def screenshot(page, tmp_path, capsys):
    """The page as the test left it, passed or failed, saved beside the player's
    screenshots; the path is printed."""
    path = tmp_path / "01_data-page.png"
    yield path
    page.screenshot(path=path)
    with capsys.disabled():
        print(f"\nnotebook 01 in Chromium: {path} (the player: {tmp_path}/01_data-player-*.png)")


# --- what the page is asked (JupyterLab exposes its app as window.jupyterapp) ---------

KERNEL_IDLE = """() => {
  const panel = window.jupyterapp && window.jupyterapp.shell.currentWidget;
  const kernel = panel && panel.sessionContext && panel.sessionContext.session
    && panel.sessionContext.session.kernel;
  return !!kernel && kernel.status === 'idle' && panel.content.widgets.length > 0;
}"""

# every code cell: its execution count and the types of its outputs
CELLS = """() => window.jupyterapp.shell.currentWidget.content.widgets
  .filter(cell => cell.model.type === 'code')
  .map(cell => ({count: cell.model.executionCount,
                 prompt: cell.promptNode ? cell.promptNode.textContent : '',
                 outputs: cell.model.outputs.toJSON().map(o => o.output_type),
                 errors: cell.model.outputs.toJSON().filter(o => o.output_type === 'error')
                   .map(o => o.ename + ': ' + o.evalue),
                 source: cell.model.sharedModel.getSource().slice(0, 80)}))"""

# the run is over: the last cell has its count, or a cell failed (the rest is not run)
RUN_OVER = """() => {
  const cells = window.jupyterapp.shell.currentWidget.content.widgets
    .filter(cell => cell.model.type === 'code');
  const failed = cells.some(c => c.model.outputs.toJSON().some(o => o.output_type === 'error'));
  const kernel = window.jupyterapp.shell.currentWidget.sessionContext.session.kernel;
  const last = cells[cells.length - 1];
  return kernel.status === 'idle' && (failed || last.model.executionCount !== null);
}"""


def run_all_cells(page) -> None:
    """Run > Run All Cells, as a student would, then wait for the kernel to go idle."""
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.locator('.lm-Menu-item[data-command="runmenu:run-all"]', has_text="Run All Cells").click()
    page.wait_for_function(RUN_OVER, timeout=RUN_ALL_S * 1000, polling=250)


def player_state(player) -> tuple[str, str, str]:
    """(the slider's readout, the line the player printed, the picture's data URL)."""
    readout = player.locator(".widget-readout").inner_text().strip()
    text = player.locator(".widget-output .jp-OutputArea-output pre").first.inner_text()
    src = player.locator(".widget-output img").first.get_attribute("src") or ""
    return readout, text.strip(), src


def move_slider(page, player, fraction: float) -> None:
    """Drag the slider's handle to ``fraction`` of its track, with the mouse."""
    track = player.locator(".widget-slider .noUi-target").bounding_box()
    handle = player.locator(".widget-slider .noUi-handle").bounding_box()
    page.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
    page.mouse.down()
    page.mouse.move(track["x"] + fraction * track["width"], handle["y"] + handle["height"] / 2,
                    steps=8)  # fmt: skip
    page.mouse.up()


def wait_for_redraw(player, before: tuple[str, str, str]) -> tuple[str, str, str]:
    """Wait until the slider shows another frame and the player has redrawn it: the line
    it prints names that frame, and the picture is a new one."""
    deadline = time.monotonic() + SLIDER_S
    state = player_state(player)
    while time.monotonic() < deadline:
        readout, text, src = state = player_state(player)
        if readout != before[0] and text.startswith(f"frame {readout} of ") and src != before[2]:
            return state
        time.sleep(0.25)
    pytest.fail(f"the player did not redraw within {SLIDER_S} s: {state[:2]} after {before[:2]}")


@pytest.mark.slow
def test_notebook_01_runs_in_jupyterlab_and_its_frame_slider_redraws_the_skeleton(
    page, lab, screenshot, tmp_path
):
    url, log = lab
    page.set_default_timeout(SERVER_START_S * 1000)
    page.goto(url)
    page.wait_for_function(KERNEL_IDLE, timeout=SERVER_START_S * 1000, polling=250)
    cells = page.evaluate(CELLS)
    assert cells and all(c["outputs"] == [] and c["count"] is None for c in cells)

    run_all_cells(page)
    cells = page.evaluate(CELLS)
    failed = [f"{c['source']!r}: {c['errors']}" for c in cells if c["errors"]]
    assert not failed, "cells failed in the browser:\n" + "\n".join(failed)
    for shown_error in ("Traceback (most recent call last)", "Error displaying widget"):
        assert page.locator(".jp-OutputArea-output", has_text=shown_error).count() == 0
    # every cell ran, in order, once, on this kernel
    assert [c["count"] for c in cells] == list(range(1, len(cells) + 1)), server_log_tail(log)
    assert cells[-1]["prompt"].strip() == f"[{len(cells)}]:"
    assert page.locator(".jp-Notebook .jp-Cell .jp-OutputArea-output img").count() >= 5

    # the player: the last cell's output, a Play button, the "frame" slider, the picture
    player = page.locator(".jp-Notebook .jp-CodeCell").last.locator(".jp-Cell-outputArea")
    player.scroll_into_view_if_needed()
    slider = player.locator(".widget-slider")
    assert slider.is_visible() and slider.locator(".widget-label").inner_text() == "frame"
    assert player.locator(".widget-play button").first.is_visible()
    assert player.locator(".widget-output img").first.is_visible()
    assert player.locator("img").count() == 1  # the picture is inside the player, alone
    readout, text, first_src = player_state(player)
    assert readout == "0" and text.startswith("frame 0 of 0..")
    assert first_src.startswith("data:image/png;base64,")
    last = int(text.split(" of 0..")[1].split(" ")[0])
    shot_before = tmp_path / "01_data-player-frame0.png"
    player.screenshot(path=shot_before)

    move_slider(page, player, 0.5)
    readout, text_after, src_after = wait_for_redraw(player, (readout, text, first_src))
    assert 0 < int(readout) < last, readout  # the middle of the track, not an end
    assert player.locator("img").count() == 1  # redrawn in place, not added below

    shot_after = tmp_path / "01_data-player-moved.png"
    player.screenshot(path=shot_after)
    assert shot_before.read_bytes() != shot_after.read_bytes()
