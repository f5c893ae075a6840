"""Running a study's runs one at a time: train (resuming an unfinished run), score on
the test subject, record the result, and write the report (:class:`Study`)."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Iterable
from datetime import timedelta
from pathlib import Path

import torch

from data_tools import protocol
from data_tools.errors import DataError

from ..checkpoint import LAST, load_checkpoint
from ..errors import ConfigError, TrainingStopped
from ..outputs import write_text
from .presets import UNTRAINED, VALIDATION_SUBJECT, Preset
from .runs import (
    FAILED,
    RESULTS,
    TEST_SUBJECT,
    StudyRun,
    check_finished,
    command,
    read_result,
    select,
    study_runs,
)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware(device: torch.device, world_size: int) -> dict:
    out = {
        "cpu": cpu_name(),
        "cpu_cores": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "processes": world_size,
        "device": str(device),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    if device.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(device)
    if hasattr(os, "getloadavg"):
        out["load_average_at_end"] = round(os.getloadavg()[0], 2)
    return out


def _segments_seconds(rows: list[dict]) -> float:
    """Training seconds in a log whose ``elapsed_s`` restarts at every resume."""
    total, top, last = 0.0, 0.0, -1.0
    for r in rows:
        e = r.get("elapsed_s")
        if e is None:
            continue
        if e < last:
            total, top = total + top, 0.0
        top, last = max(top, e), e
    return total + top


def _earlier_seconds(run_dir: Path) -> tuple[int, float]:
    """(step, training seconds) that an unfinished run has behind it."""
    last = run_dir / LAST
    if not last.is_file():
        return 0, 0.0
    step = int(load_checkpoint(last)["step"])
    from ..train import read_log  # a line a kill cut short is dropped, with a warning

    log = run_dir / "log.jsonl"
    rows = read_log(log) if log.is_file() else []
    return step, _segments_seconds([r for r in rows if r["step"] <= step])


def _result_json(r: protocol.ProtocolResult) -> dict:
    """A protocol result without the window starts (the protocol fixes them), with curves."""
    out = {k: v for k, v in r.to_json().items() if k not in ("starts", "model")}
    out["curves"] = {a: [round(float(v), 6) for v in c] for a, c in r.curves.items()}
    return out


def _validation_curve(run_dir: Path) -> list[list[float]]:
    from ..train import read_log

    log = run_dir / "log.jsonl"
    if not log.is_file():
        return []
    return [[r["step"], r["val_error"]] for r in read_log(log) if "val_error" in r]


class Study:
    """A preset's runs in one output folder, on one dataset."""

    def __init__(
        self,
        p: Preset,
        out: str | os.PathLike,
        data: str,
        dataset=None,
        progress: bool = True,
        say=print,
    ):
        from data_tools.dataset import open_dataset

        self.preset, self.out = p, Path(out)
        self.data = data if data == "synthetic" else str(Path(data).resolve())
        self.dataset = dataset if dataset is not None else open_dataset(self.data)
        self.rank = int(os.environ.get("RANK", "0"))
        self.world_size = int(os.environ.get("WORLD_SIZE", "1"))
        self.runs = study_runs(p, self.data, self.world_size)
        self.progress, self.say = progress, say
        self.unreadable: dict[str, str] = {}  # run -> why its record cannot be read
        self._windows: dict[tuple[int, str], protocol.ProtocolWindows] = {}

    @property
    def test_subject(self) -> int:
        subjects = self.dataset.subjects
        if TEST_SUBJECT in subjects:
            return TEST_SUBJECT
        if VALIDATION_SUBJECT in subjects:
            return VALIDATION_SUBJECT
        raise DataError(
            f"{self.dataset.root}: neither S{TEST_SUBJECT} nor S{VALIDATION_SUBJECT} to score "
            f"on (subjects present: {subjects})"
        )

    def windows(self, name: str) -> protocol.ProtocolWindows:
        key = (self.test_subject, name)
        if key not in self._windows:
            self._windows[key] = protocol.load_windows(self.dataset, self.test_subject, None, name)
        return self._windows[key]

    # --- one run ---

    def status_or_error(self, sr: StudyRun) -> str:
        try:
            return self.status(sr)
        except ConfigError as e:
            return f"error: {e}"

    def status(self, sr: StudyRun) -> str:
        """The run's state: "finished", "unfinished" (a checkpoint to resume) or "new"."""
        run_dir = self.out / sr.name
        result = read_result(run_dir)
        if result is not None:
            check_finished(sr, result, run_dir / RESULTS, self.world_size)
            return "finished"
        return "unfinished" if (run_dir / LAST).is_file() else "new"

    def train_one(self, sr: StudyRun, resume: bool) -> tuple[float, int]:
        """Train (or continue) one run; returns (training seconds in all, resumed step)."""
        from ..train import train

        run_dir = self.out / sr.name
        resumed_at, before = _earlier_seconds(run_dir)
        t0 = time.perf_counter()
        # a run stopped before its first checkpoint left nothing to continue from: it
        # starts again (the kit's files are replaced; anything else there is refused)
        train(
            sr.run,
            run_dir,
            resume=resume,
            progress=self.progress and self.rank == 0,
            dataset=self.dataset,
            overwrite=not resume,
        )
        return before + time.perf_counter() - t0, resumed_at

    def score_one(self, sr: StudyRun) -> dict:
        """The test subject's scores of the run's selected checkpoint, every window set."""
        from ..evaluate import evaluate, load_run
        from ..train import resolve_device

        device = resolve_device(sr.run.train.device)
        loaded = load_run(self.out / sr.name, device=device)
        predictor = loaded.predictor(device)
        scores = {}
        for name in self.preset.windows:
            res = evaluate(
                predictor,
                None,
                horizons_ms=sr.horizons_ms,
                name=sr.row,
                protocol_windows=self.windows(name),
            )
            scores[name] = {m: _result_json(r) for m, r in res.items()}
        ckpt = loaded.checkpoint
        return {
            "checkpoint": Path(ckpt["path"]).name,
            "step": int(ckpt["step"]),
            "scores": scores,
        }

    def result_of(
        self, sr: StudyRun, train_s: float, resumed_at: int, scored: dict, score_s: float
    ) -> dict:
        t = sr.run.train
        trained = sr.run.model.model not in UNTRAINED
        steps = t.iterations if trained else 0
        curve = _validation_curve(self.out / sr.name)
        best = min(curve, key=lambda x: x[1]) if curve else None
        from ..train import resolve_device

        device = resolve_device(t.device)
        subject = self.test_subject
        return {
            "name": sr.name,
            "row": sr.row,
            "group": sr.group,
            "core": sr.core,
            "change": sr.change,
            "compares_with": sr.compares_with,
            "paper_row": sr.paper_row,
            "table2_row": sr.table2_row,
            "table4_method": sr.table4_method,
            "term": sr.term,
            "preset": self.preset.name,
            "config": sr.run.to_dict(),
            "budget": {
                "steps": steps,
                "batch_size_per_process": t.batch_size,
                "processes": self.world_size,
                "sequences": steps * t.batch_size * self.world_size,
                "optimizer": t.optimizer,
                "learning_rate": t.learning_rate,
                "lr_decay": t.lr_decay,
                "lr_decay_every": t.lr_decay_every,
                "grad_clip": t.grad_clip,
                "hidden_size": sr.run.model.hidden_size,
            },
            "training": {
                "wall_s": round(train_s, 1),
                "resumed_at_step": resumed_at or None,
                "validation_subject": t.validation_subject,
                "best_step": best[0] if best else None,
                "best_val_error": best[1] if best else None,
                "validation": curve,
            },
            "scoring": {
                "wall_s": round(score_s, 1),
                "subject": subject,
                "subject_role": "test" if subject == TEST_SUBJECT else "validation",
                **scored,
            },
            "hardware": hardware(device, self.world_size),
            "command": command(self.preset, self.out, sr.name, self.data, self.world_size),
        }

    # --- all runs ---

    def _agree(self, value):
        """Process 0's value on every process (its view of the folder decides)."""
        if self.world_size == 1:
            return value
        import torch.distributed as dist

        box = [value]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def run(self, only: Iterable[str] | None = None) -> dict:
        """Run the selected runs (skipping finished ones), then write the report."""
        todo = select(self.runs, only)
        failed = {}
        for i, sr in enumerate(todo, 1):
            error = self.run_one(sr, f"[{i}/{len(todo)}] {sr.name}")
            if error is not None:
                failed[sr.name] = error
        self.write_report()
        return failed

    def run_one(self, sr: StudyRun, head: str) -> str | None:
        """Train and score one run unless it has finished; returns why it stopped, if it
        did."""
        state = self._agree(self.status_or_error(sr) if self.rank == 0 else None)
        if state.startswith("error: "):  # this run's record; the study goes on with the others
            self._say(f"{head}: stopped: {state[7:]}")
            return state[7:]
        if state == "finished":
            self._say(f"{head}: finished already ({self.out / sr.name / RESULTS}); skipped")
            return None
        self._say(
            f"{head}: {sr.row}; {sr.change}; "
            + (
                "continuing from its last checkpoint"
                if state == "unfinished"
                else f"{sr.run.train.iterations} steps of batch "
                f"{sr.run.train.batch_size * self.world_size}"
            )
        )
        try:
            train_s, resumed_at = self.train_one(sr, resume=state == "unfinished")
        except (TrainingStopped, ConfigError, DataError) as e:
            why = str(e)
            if state == "unfinished" and not isinstance(e, TrainingStopped | DataError):
                why += (f"; to train {sr.name} again from the start, delete its folder "
                        f"{self.out / sr.name}")  # fmt: skip
            if self.rank == 0:
                write_text(self.out / sr.name / FAILED, json.dumps({"error": why}), "--out")
            self._say(f"{head}: stopped: {why}")
            return why
        if self.rank == 0:
            (self.out / sr.name / FAILED).unlink(missing_ok=True)
            t0 = time.perf_counter()
            scored = self.score_one(sr)
            result = self.result_of(sr, train_s, resumed_at, scored, time.perf_counter() - t0)
            write_text(self.out / sr.name / RESULTS, json.dumps(result, indent=1), "--out")
            self._say(f"{head}: {finished_line(result)}")
        return None

    def write_report(self) -> None:
        if self.rank == 0:
            from .report import write_report

            paths = write_report(self)
            self._say(f"wrote {paths[0]} (with {paths[1].name} and {len(paths) - 2} plots)")

    def _say(self, msg: str) -> None:
        if self.rank == 0:
            self.say(msg)

    def results(self) -> dict[str, dict]:
        """The finished runs' results, by name, in study order. A record that cannot be
        read is left out (the report lists it among the runs not run, saying why)."""
        out = {}
        self.unreadable = {}
        for sr in self.runs:
            try:
                r = read_result(self.out / sr.name)
            except ConfigError as e:
                self.unreadable[sr.name] = str(e)
                continue
            if r is not None:
                out[sr.name] = r
        return out

    def why_stopped(self, name: str) -> str | None:
        """Why a run that has no result stopped, as its ``failed.json`` says (None: it did
        not stop, or it was not started)."""
        if name in self.unreadable:
            return self.unreadable[name]
        try:
            return str(json.loads((self.out / name / FAILED).read_text())["error"])
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError):
            return f"{self.out / name / FAILED} says why, but cannot be read"


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def finished_line(result: dict) -> str:
    """One line for a finished run: wall time, selected step, the scores."""
    tr, sc = result["training"], result["scoring"]
    eu = sc["scores"]["srnn8"]["euler"]["average"]
    scores = " ".join(f"{ms}ms {v:.3f}" for ms, v in eu.items())
    if result["budget"]["steps"] == 0:
        trained = "nothing to train"
    else:
        trained = f"trained in {_fmt_s(tr['wall_s'])}"
        if tr["best_val_error"] is not None:
            trained += (
                f", best S{tr['validation_subject']} {tr['best_val_error']:.3f} rad at step "
                f"{tr['best_step']}"
            )
    where = f"S{sc['subject']} ({sc['subject_role']})"
    return f"done: {trained}; {where} srnn8 {scores}"


def init_distributed() -> bool:
    """Under torchrun: one process group for the whole study (each run joins it)."""
    import torch.distributed as dist

    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or dist.is_initialized():
        return False
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    # process 0 scores each run while the others wait: a generous timeout
    dist.init_process_group(backend=backend, timeout=timedelta(hours=6))
    return True
