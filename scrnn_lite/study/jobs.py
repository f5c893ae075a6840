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
    from .. import threads as thread_policy

    thread_policy.install(thread_policy.ThreadPolicy(threads, "reproduce --jobs: its share"))
    lines: list[str] = []
    study = Study(p, out, data, progress=False, say=lines.append)
    return name, study.run_one(next(r for r in study.runs if r.name == name), head), lines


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
    :func:`threads_per_job` threads; one progress bar over all their steps."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from tqdm.auto import tqdm

    todo = select(study.runs, only)
    states = {sr.name: study.status(sr) for sr in todo}
    for i, sr in enumerate(todo, 1):
        if states[sr.name] == "finished":
            study.say(f"[{i}/{len(todo)}] {sr.name}: finished already; skipped")
    left = [(i, sr) for i, sr in enumerate(todo, 1) if states[sr.name] != "finished"]
    failed: dict[str, str] = {}
    if left:
        threads = threads_per_job(jobs)
        study.say(
            f"{len(left)} run(s), {min(jobs, len(left))} at a time, {threads} thread(s) each: "
            + ", ".join(sr.name for _, sr in left)
        )

        def steps_done(sr: StudyRun, running: bool) -> int:
            if not running:
                return _steps_to_train(sr)
            return min(_steps_done(study.out / sr.name), _steps_to_train(sr))

        total = sum(_steps_to_train(sr) for _, sr in left)
        # an unfinished run's steps are behind it: they are not part of the rate
        bar = tqdm(total=total, initial=sum(steps_done(sr, True) for _, sr in left),
                   unit="step", desc="study", disable=not study.progress,
                   dynamic_ncols=True)  # fmt: skip
        ctx = mp.get_context("spawn")  # a fresh interpreter: no torch threads inherited
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {
                pool.submit(_job, study.preset, str(study.out), study.data, sr.name,
                            f"[{i}/{len(todo)}] {sr.name}", threads): sr
                for i, sr in left
            }  # fmt: skip
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=2.0, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        name, error, lines = f.result()
                    except Exception as e:  # the job's process died: the others go on
                        name, lines = futures[f].name, []
                        error = f"its process failed: {type(e).__name__}: {e}"
                        lines.append(f"{futures[f].name}: stopped: {error}")
                    for line in lines:
                        if study.progress:
                            bar.write(line)  # above the bar, not through it
                        else:
                            study.say(line)
                    if error is not None:
                        failed[name] = error
                bar.update(sum(steps_done(sr, f in pending) for f, sr in futures.items()) - bar.n)
        bar.close()
    study.write_report()
    return failed
