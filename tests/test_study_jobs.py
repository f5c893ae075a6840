"""`scrnn reproduce` under faults, with real processes: a job killed, the study's process
interrupted or killed, a second study into a running one. Each run of the study keeps
its last checkpoint, no process is left behind, and running the command again goes on."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scrnn_lite import run_folder
from scrnn_lite.study import RESULTS
from scrnn_lite.study.start import StudyLock

REPO = Path(__file__).resolve().parents[1]
RUNS = ("lstm3lr", "resgru")


def kit_env() -> dict[str, str]:
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg", "SCRNN_THREADS": "1"}


def study_command(out: Path, iterations: int, jobs: int = 2) -> list[str]:
    return [sys.executable, "-m", "scrnn_lite.cli", "reproduce", "--preset", "test",
            "--iterations", str(iterations), "--out", str(out), "--data", "synthetic",
            "--only", ",".join(RUNS), "--jobs", str(jobs), "--quiet"]  # fmt: skip


def start(out: Path, iterations: int, jobs: int = 2) -> subprocess.Popen:
    return subprocess.Popen(study_command(out, iterations, jobs), env=kit_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip


def wait_until(condition, proc: subprocess.Popen, seconds: float = 300.0) -> None:
    end = time.monotonic() + seconds
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the study ended early:\n{proc.communicate()[0]}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"waited {seconds:.0f} s:\n{proc.communicate()[0]}")
        time.sleep(0.1)


def trainer_pid(run_dir: Path) -> int | None:
    """The process training in ``run_dir``, from its lock."""
    owner = run_folder.LockOwner.read(run_dir / run_folder.LOCK)
    return None if owner is None else owner.pid


def training(out: Path, name: str) -> bool:
    return (out / name / "log.jsonl").is_file() and trainer_pid(out / name) is not None


def gone(pid: int, seconds: float = 60.0) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if run_folder.process_start(pid) is None and not _exists(pid):
            return True
        time.sleep(0.1)
    return False


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def finish(proc: subprocess.Popen, seconds: float = 300.0) -> str:
    try:
        return proc.communicate(timeout=seconds)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="signals and /proc")


def test_a_killed_job_is_its_runs_failure_alone(tmp_path):
    out = tmp_path / "study"
    proc = start(out, iterations=400)
    wait_until(lambda: training(out, "lstm3lr") and training(out, "resgru"), proc)
    os.kill(trainer_pid(out / "lstm3lr"), signal.SIGKILL)
    said = finish(proc)
    assert proc.returncode == 3, said
    assert "lstm3lr: stopped: its process was killed by SIGKILL; run the command again" in said
    assert (out / "resgru" / RESULTS).is_file(), said  # the healthy run went to its end
    assert "[2/2] resgru: done:" in said
    assert not (out / "lstm3lr" / RESULTS).exists()
    assert "scrnn reproduce: stopped: lstm3lr" in said
    assert not (out / StudyLock.NAME).exists()


def test_ctrl_c_stops_every_job_and_a_second_study_is_told_one_is_running(tmp_path):
    out = tmp_path / "study"
    proc = start(out, iterations=100_000)
    wait_until(lambda: training(out, "lstm3lr") and training(out, "resgru"), proc)
    pids = [trainer_pid(out / n) for n in RUNS]
    second = subprocess.run(study_command(out, 100_000), env=kit_env(), text=True,
                            capture_output=True, timeout=300)  # fmt: skip
    assert second.returncode == 2
    assert f"{out}: a study is running in this folder (scrnn reproduce, process {proc.pid})" in (
        second.stderr
    )
    assert f"rm {out / StudyLock.NAME}" in second.stderr
    os.kill(proc.pid, signal.SIGINT)  # the parent alone, as `kill -INT` does
    said = finish(proc, seconds=120)
    assert proc.returncode == 130, said
    assert "stopping 2 run(s) at their next step" in said
    assert said.count("interrupted; its last checkpoint is kept") == 2, said
    assert all(gone(pid) for pid in pids)
    assert not any((out / n / run_folder.LOCK).exists() for n in RUNS)
    assert not (out / StudyLock.NAME).exists()


def test_the_jobs_stop_when_the_studys_process_is_killed_and_the_study_goes_on(tmp_path):
    out = tmp_path / "study"
    proc = start(out, iterations=300)
    # the first checkpoint of each run (at step 150 of 300) is behind it
    wait_until(lambda: all((out / n / "last.pt").is_file() for n in RUNS), proc)
    pids = [trainer_pid(out / n) for n in RUNS]
    proc.kill()  # kill -9: no handler runs in it
    proc.wait()
    assert all(gone(pid) for pid in pids), "a job trained on after its study was killed"
    again = start(out, iterations=300)
    said = finish(again)
    assert again.returncode == 0, said
    assert said.count("continuing from its last checkpoint") + said.count("finished already") == 2
    assert all((out / n / RESULTS).is_file() for n in RUNS)


def test_a_stale_study_lock_is_taken_over(tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    sleeper = subprocess.Popen([sys.executable, "-c", "pass"])
    sleeper.wait()  # a process id that no process holds now
    (out / StudyLock.NAME).write_text(f"{sleeper.pid}\n")
    lock = StudyLock(out)
    lock.acquire()
    assert lock.held and run_folder.LockOwner.read(lock.path).pid == os.getpid()
    lock.release()
    assert not lock.path.exists()
