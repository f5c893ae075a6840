"""``scrnn reproduce --jobs N``: a study's runs side by side, each in a process of its
own with its share of the cores, under one progress bar."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .presets import UNTRAINED, Preset
from .running import Study
from .runs import StudyRun, select


def threads_per_job(jobs: int) -> int:
    """Each of ``jobs`` runs side by side gets an equal share of the cores (at least one):
    the small configs are bound by operator calls, so processes of fewer threads each
    get more training done than one process with all the threads."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, (cores or 1) // jobs)


def _job(p: Preset, out: str, data: str, name: str, head: str,
         threads: int) -> tuple[str, str | None, list[str]]:  # fmt: skip
    """One run of the study in a process of its own; returns (name, why it stopped or None,
    the lines it would have printed)."""
    import signal

    from .. import threads as thread_policy

    thread_policy.install(thread_policy.ThreadPolicy(threads, "reproduce --jobs: its share"))
    lines: list[str] = []
    study = Study(p, out, data, progress=False, say=lines.append)
    try:
        return name, study.run_one(next(r for r in study.runs if r.name == name), head), lines
    except KeyboardInterrupt:  # the study was stopped: the run's last checkpoint stays
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        lines.append(f"{head}: interrupted; its last checkpoint is kept")
        return name, INTERRUPTED, lines


INTERRUPTED = "interrupted"


def _worker(conn, parent: int, *job) -> None:
    """A job's process. Ctrl-C reaches the study's process alone, which stops the jobs
    with SIGTERM; a job also stops when the study's process goes, however it went
    (kill -9 too), so no run trains on unseen or keeps its folder locked."""
    _stop_with_parent(parent)
    conn.send(_job(*job))
    conn.close()


def _stop_with_parent(parent: int) -> None:
    import signal
    import threading
    import time

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # stops as Ctrl-C would
    try:  # Linux: the kernel sends SIGTERM when the parent ends
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:  # elsewhere, and if the parent went before prctl: look each second
        while os.getppid() == parent:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True).start()


def _exit_words(code: int | None) -> str:
    import signal

    if code is not None and code < 0:
        try:
            return f"its process was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"its process was killed by signal {-code}"
    return f"its process ended with exit code {code} before reporting"


def _steps_done(run_dir: Path) -> int:
    """The last logged step of a run folder (0 before its first log line)."""
    log = run_dir / "log.jsonl"
    try:
        tail = log.read_bytes()[-4096:].decode(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(tail):
        try:
            return int(json.loads(line)["step"])
        except (ValueError, KeyError, TypeError):
            continue
    return 0


def _steps_to_train(sr: StudyRun) -> int:
    return 0 if sr.run.model.model in UNTRAINED else sr.run.train.iterations


def run_parallel(study: Study, only, jobs: int) -> dict:
    """The selected runs, ``jobs`` at a time, each in a process of its own with
    :func:`threads_per_job` threads; one progress bar over all their steps.

    A job whose process dies is that run's failure alone: the others go on. Ctrl-C (or
    SIGTERM) stops every job at its next step, each keeping its last checkpoint, and
    raises KeyboardInterrupt once they have gone; a second Ctrl-C kills them."""
    from tqdm.auto import tqdm

    todo = select(study.runs, only)
    states = {sr.name: study.status_or_error(sr) for sr in todo}
    failed: dict[str, str] = {}
    for i, sr in enumerate(todo, 1):
        if states[sr.name] == "finished":
            study.say(f"[{i}/{len(todo)}] {sr.name}: finished already; skipped")
        elif states[sr.name].startswith("error: "):  # its record; the others go on
            failed[sr.name] = states[sr.name][7:]
            study.say(f"[{i}/{len(todo)}] {sr.name}: stopped: {failed[sr.name]}")
    left = [(i, sr) for i, sr in enumerate(todo, 1) if states[sr.name] == "new"
            or states[sr.name] == "unfinished"]  # fmt: skip
    if left:
        threads = threads_per_job(jobs)
        study.say(
            f"{len(left)} run(s), {min(jobs, len(left))} at a time, {threads} thread(s) each: "
            + ", ".join(sr.name for _, sr in left)
        )
        total = sum(_steps_to_train(sr) for _, sr in left)
        # an unfinished run's steps are behind it: they are not part of the rate
        bar = tqdm(total=total, initial=sum(_steps_logged(study, sr) for _, sr in left),
                   unit="step", desc="study", disable=not study.progress,
                   dynamic_ncols=True)  # fmt: skip

        def say(line: str) -> None:
            bar.write(line) if study.progress else study.say(line)  # above the bar

        try:
            failed |= _Pool(study, jobs, threads, len(todo)).run(left, bar, say)
        finally:
            bar.close()
    study.write_report()
    return failed


def _steps_logged(study: Study, sr: StudyRun) -> int:
    return min(_steps_done(study.out / sr.name), _steps_to_train(sr))


class _Pool:
    """The job processes: started ``jobs`` at a time, each watched on its own."""

    def __init__(self, study: Study, jobs: int, threads: int, n_runs: int):
        import multiprocessing as mp

        self.study, self.jobs, self.threads, self.n_runs = study, jobs, threads, n_runs
        self.ctx = mp.get_context("spawn")  # a fresh interpreter: no torch threads inherited
        # a pipe per job: a job killed while it writes harms no other job's report
        self.running: dict[str, tuple[object, object]] = {}  # run name -> (process, pipe)

    def run(self, left: list[tuple[int, StudyRun]], bar, say) -> dict[str, str]:
        import signal
        import threading

        waiting, ended, failed = list(left), {}, {}
        by_name = {sr.name: sr for _, sr in left}
        main = threading.current_thread() is threading.main_thread()  # else no handlers
        previous = signal.signal(signal.SIGTERM, signal.default_int_handler) if main else None
        try:
            while waiting or self.running:
                while waiting and len(self.running) < self.jobs:
                    self._start(*waiting.pop(0))
                for name, error, lines in self._reports(timeout=2.0):
                    ended[name] = error
                    for line in lines:
                        say(line)
                for name, (proc, reader) in list(self.running.items()):
                    if proc.is_alive() and name not in ended:
                        continue
                    proc.join()
                    if name not in ended and not reader.closed and reader.poll():
                        try:  # it said why just before it ended
                            _, ended[name], lines = reader.recv()
                            for line in lines:
                                say(line)
                        except (EOFError, OSError):
                            pass
                    reader.close()
                    del self.running[name]
                    if name not in ended:  # it died before it could say why
                        ended[name] = _exit_words(proc.exitcode)
                        say(f"{name}: stopped: {ended[name]}; run the command again to "
                            "continue it from its last checkpoint")  # fmt: skip
                    if ended[name] is not None:
                        failed[name] = ended[name]
                # a finished run counts all its steps; any other, the steps in its log
                bar.update(sum(_steps_to_train(sr) if n in ended and ended[n] is None
                               else _steps_logged(self.study, sr)
                               for n, sr in by_name.items()) - bar.n)  # fmt: skip
        except KeyboardInterrupt:
            self._stop(say)
            raise
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)
        return failed

    def _start(self, i: int, sr: StudyRun) -> None:
        st = self.study
        job = (st.preset, str(st.out), st.data, sr.name, f"[{i}/{self.n_runs}] {sr.name}",
               self.threads)  # fmt: skip
        reader, writer = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_worker, args=(writer, os.getpid(), *job),
                                name=f"scrnn-{sr.name}")  # fmt: skip
        proc.start()
        writer.close()  # the job's end: a job that dies closes it, and the reader sees EOF
        self.running[sr.name] = (proc, reader)

    def _reports(self, timeout: float) -> list[tuple[str, str | None, list[str]]]:
        """What the jobs that have ended said, waiting up to ``timeout`` for one."""
        from multiprocessing.connection import wait

        readers = [r for _, r in self.running.values() if not r.closed]
        out = []
        for r in wait(readers, timeout=timeout):
            try:
                out.append(r.recv())
            except (EOFError, OSError):  # it died without a word: its exit code says why
                pass
            r.close()
        return out

    def _stop(self, say) -> None:
        """Every job stops at its next step (its last checkpoint stays); a second Ctrl-C
        kills them."""
        import signal

        if not self.running:
            return
        say(f"stopping {len(self.running)} run(s) at their next step (Ctrl-C again kills "
            "them; each keeps its last checkpoint)")  # fmt: skip
        for proc, _ in self.running.values():
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGTERM)
        try:
            for _name, _error, lines in self._reports_of_all():
                for line in lines:
                    say(line)
        except KeyboardInterrupt:
            for proc, _ in self.running.values():
                proc.kill()
        for proc, _ in self.running.values():
            proc.join()
        self.running.clear()

    def _reports_of_all(self):
        while any(not r.closed for _, r in self.running.values()):
            yield from self._reports(timeout=1.0)
