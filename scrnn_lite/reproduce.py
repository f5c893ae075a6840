"""``scrnn reproduce``: the study behind the paper's Tables 2-4, as a list of named runs.

Every run is a :class:`~scrnn_lite.config.RunConfig` built from the reading notes'
defaults by one change (``.replace(...)``, the Python form of ``--set``), and every run
is trained the same way: the preset's budget, on S1, S6, S7, S8, S9, its checkpoint
selected on S11 (the validation subject), and scored on the test subject (S5 when the
data holds it, else S11, and the report says so) with the srnn8 and srnn256 windows,
Euler-angle error and MPJPE.

The runs (``study_runs``):

- baselines: ``zero-velocity``, ``damped-velocity``, ``erd``, ``lstm3lr``, ``resgru``, ``mhu``;
- ``scrnn``: SC-RNN with the reading notes' defaults;
- Table 3's ablations ``scrnn-no-sca``, ``scrnn-no-skeleton-attention``,
  ``scrnn-no-joint-attention``, Table 2's orders ``scrnn-order-id`` and
  ``scrnn-order-surrounding`` (traveling is the default);
- the readings that decide results (reading notes, "readings that matter"):
  ``scrnn-residual``, ``scrnn-left3x3``, ``scrnn-literal``, ``scrnn-mse`` and the other
  optimiser (``scrnn-adam`` under the paper's SGD, ``scrnn-sgd`` under Adam);
- long term (T' = 25): ``scrnn-long``, ``resgru-long``.

Ablations, orders and readings change one switch of the *comparison base*: SC-RNN with
the notes' defaults under ``paper``; under a preset whose budget the notes' defaults do
not train in, the base adds what the preset names (``Preset.base_changes``), and the
report says so.

A finished run (``DIR/<run>/results.json``) is skipped, an unfinished one resumes from
its last checkpoint; each run shows a progress bar and ends with one line. Under
``torchrun --nproc_per_node N`` every process trains and process 0 scores and writes.

>>> [r.name for r in study_runs(PRESETS["test"], "synthetic")][:3]
['zero-velocity', 'damped-velocity', 'erd']
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shlex
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import torch

from data_tools import protocol
from data_tools.errors import DataError

from .checkpoint import LAST, config_differences, load_checkpoint
from .config import RunConfig, TrainConfig
from .errors import ConfigError, TrainingStopped
from .outputs import write_text
from .presets import (  # noqa: F401 (the study's names, from here as before)
    CORE,
    PRESETS,
    UNTRAINED,
    VALIDATION_SUBJECT,
    Preset,
    preset,
)

RESULTS = "results.json"  # per run, small, meant to be committed
FAILED = "failed.json"
TEST_SUBJECT = 5
# keys that may differ between a finished run and the study asking for it again (the
# batch per process changes with the number of processes; the batch in all may not)
IGNORED_ON_SKIP = ("train.data", "train.device", "train.batch_size")


# --- the runs ------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyRun:
    """One named run of the study and where its numbers go in the paper's tables."""

    name: str
    row: str  # the measured row's label; a short and a long run may share one
    run: RunConfig
    group: str  # "baseline", "scrnn", "ablation", "order", "reading", "long-term"
    change: str  # what this run changes, in words
    compares_with: str | None = None  # the run it differs from by that one change
    paper_row: str | None = None  # Table 3 row
    table2_row: str | None = None
    table4_method: str | None = None

    @property
    def core(self) -> bool:
        return self.name in CORE

    @property
    def term(self) -> str:
        return "long" if self.run.train.n_future > 10 else "short"

    @property
    def horizons_ms(self) -> tuple[int, ...]:
        if self.run.model.model in UNTRAINED:
            return protocol.HORIZONS_MS
        from .evaluate import model_horizons

        return model_horizons(self.run.train.n_future)


_BASELINES = (  # name, row, Table 3 row, Table 4 method
    ("zero-velocity", "zero-velocity", None, None),
    ("damped-velocity", "damped velocity", None, None),
    ("erd", "ERD", "ERD [18]", "ERD"),
    ("lstm3lr", "LSTM-3LR", "LSTM-3LR [18]", "LSTM-3LR"),
    ("resgru", "Res-GRU", "Res-GRU [1]", "Res-GRU"),
    ("mhu", "MHU", "MHU [20]", "MHU"),
)
_ABLATIONS = (
    ("no-sca", "SC-RNN w/o SCA"),
    ("no-skeleton-attention", "SC-RNN w/o skeleton attention"),
    ("no-joint-attention", "SC-RNN w/o joint attention"),
)
_ORDERS = (("id", "ID-based sequence"), ("surrounding", "Surrounding-based sequence"))
_READINGS = (  # name, model change, words
    ("scrnn-left3x3", {"spatial_weights": "left3x3"}, "spatial_weights = left3x3"),
    ("scrnn-literal", {"hidden_reading": "literal"}, "hidden_reading = literal (H = d)"),
)


def _changes_text(changes: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in changes.items())


def base_name(p: Preset) -> str:
    """The run the ablations, orders and readings are compared with."""
    if not p.base_changes:
        return "scrnn"
    if dict(p.base_changes) == {"residual": True}:
        return "scrnn-residual"
    return "scrnn-base"


def study_runs(p: Preset, data: str, world_size: int = 1) -> list[StudyRun]:
    """Every run of the study under preset ``p``, in the order they run; under torchrun
    with ``world_size`` processes each draws its share of the preset's batch."""
    short = p.train_config(data, p.short_future, world_size)
    long_ = p.train_config(data, p.long_future, world_size)
    runs = baseline_runs(p, short) + scrnn_runs(p, short) + comparison_runs(p, short)
    runs += long_runs(p, long_)
    b = base_name(p)
    # the comparison base is Table 2's traveling row and one of SC-RNN's rows
    return [
        dataclasses.replace(r, table2_row=TRAVELING, paper_row="SC-RNN", table4_method="SC-RNN")
        if r.name == b
        else r
        for r in runs
    ]


TRAVELING = "Traveling-based sequence"


def base_row(p: Preset) -> str:
    return "SC-RNN" if not p.base_changes else f"SC-RNN ({_changes_text(p.base_changes)})"


def baseline_runs(p: Preset, short: TrainConfig) -> list[StudyRun]:
    return [
        StudyRun(name, row, RunConfig(p.model(name), short), "baseline", "baseline",
                 paper_row=t3, table4_method=t4)
        for name, row, t3, t4 in _BASELINES
    ]  # fmt: skip


def scrnn_runs(p: Preset, short: TrainConfig) -> list[StudyRun]:
    """SC-RNN with the notes' defaults, with residual, and the preset's base if neither."""
    notes = p.model("scrnn")
    b = base_name(p)
    runs = [
        StudyRun("scrnn", "SC-RNN (notes' defaults)" if p.base_changes else "SC-RNN",
                 RunConfig(notes, short), "scrnn", "the reading notes' defaults",
                 paper_row="SC-RNN", table4_method="SC-RNN"),
        StudyRun("scrnn-residual",
                 base_row(p) if b == "scrnn-residual" else "SC-RNN (residual = True)",
                 RunConfig(notes.replace(residual=True), short), "reading", "residual = True",
                 compares_with="scrnn"),
    ]  # fmt: skip
    if b == "scrnn-base":
        runs.append(StudyRun("scrnn-base", base_row(p),
                             RunConfig(p.model("scrnn", **p.base_changes), short), "reading",
                             _changes_text(p.base_changes), compares_with="scrnn"))  # fmt: skip
    return runs


def comparison_runs(p: Preset, short: TrainConfig) -> list[StudyRun]:
    """Ablations (Table 3), orders (Table 2) and readings: one change of the base each."""
    base, b = p.model("scrnn", **p.base_changes), base_name(p)

    def one(name, row, group, change, model=base, train=short, **kw):
        return StudyRun(name, row, RunConfig(model, train), group, change, compares_with=b, **kw)

    runs = [
        one(f"scrnn-{a}", row, "ablation", f"ablation = {a}", base.replace(ablation=a),
            paper_row=row)
        for a, row in _ABLATIONS
    ]  # fmt: skip
    runs += [
        one(f"scrnn-order-{o}", f"SC-RNN, {o} order", "order", f"joint_order = {o}",
            base.replace(joint_order=o), table2_row=row)
        for o, row in _ORDERS
    ]  # fmt: skip
    runs += [
        one(name, f"SC-RNN ({words})", "reading", words, base.replace(**changes))
        for name, changes, words in _READINGS
    ]
    runs.append(one("scrnn-mse", "SC-RNN (objective = mse)", "reading",
                    "objective = mse (no weighted gram term)",
                    train=short.replace(objective="mse")))  # fmt: skip
    runs += _reading_runs(p, base, b, short)
    other = dict(p.other_optimizer)
    opt = other["optimizer"]
    words = _changes_text(other)
    runs.append(
        one(f"scrnn-{opt}", f"SC-RNN ({opt})", "reading", words, train=short.replace(**other))
    )
    return runs


def _reading_runs(p: Preset, base: Any, b: str, short: TrainConfig) -> list[StudyRun]:
    """The preset's own readings. Each changes SC-RNN's base, Res-GRU, or an earlier
    reading run named as its model (then it is that run plus its changes, against it)."""
    out: dict[str, StudyRun] = {}
    for name, model, mc, tc, words in p.reading_runs:
        if model in out:
            parent = out[model]
            cfg = RunConfig(parent.run.model.replace(**mc), parent.run.train.replace(**tc))
            row, against = f"{parent.row[:-1]}, {words})", model
        elif model == "scrnn":
            cfg, row, against = RunConfig(base.replace(**mc), short.replace(**tc)), "", b
        else:
            cfg, row, against = RunConfig(p.model(model, **mc), short.replace(**tc)), "", model
        row = row or f"{'SC-RNN' if model == 'scrnn' else 'Res-GRU'} ({words})"
        out[name] = StudyRun(name, row, cfg, "reading", words, compares_with=against)
    return list(out.values())


def long_runs(p: Preset, long_: TrainConfig) -> list[StudyRun]:
    """Long term (T' = 25): the base SC-RNN and Res-GRU."""
    words = f"T' = {p.long_future}"
    return [
        StudyRun("scrnn-long", base_row(p), RunConfig(p.model("scrnn", **p.base_changes), long_),
                 "long-term", words, paper_row="SC-RNN", table2_row=TRAVELING,
                 table4_method="SC-RNN"),
        StudyRun("resgru-long", "Res-GRU", RunConfig(p.model("resgru"), long_), "long-term",
                 words, paper_row="Res-GRU [1]", table4_method="Res-GRU"),
    ]  # fmt: skip


def select(runs: list[StudyRun], only: Iterable[str] | None) -> list[StudyRun]:
    """The runs named by ``--only`` (``core`` names the core set), in study order."""
    if not only:
        return runs
    names = set()
    known = {r.name for r in runs}
    for n in only:  # a preset's core: the core runs it has (its base is one of them)
        names |= set(CORE) & known if n == "core" else {n}
    unknown = sorted(names - known)
    if unknown:
        raise ConfigError(
            f"--only: unknown run(s) {unknown}; the study's runs are {[r.name for r in runs]} "
            "(or 'core')"
        )
    return [r for r in runs if r.name in names]


# --- where the study stands -----------------------------------------------------------


def read_result(run_dir: Path) -> dict | None:
    path = run_dir / RESULTS
    if not path.is_file():
        return None
    try:
        result = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(
            f"{path}: not readable JSON ({e}); delete it to score the run again"
        ) from None
    missing = [k for k in RESULT_KEYS if not isinstance(result, dict) or k not in result]
    if missing:
        raise ConfigError(
            f"{path}: not a run's result (no {', '.join(repr(k) for k in missing)}); delete "
            "it to score the run again"
        )
    return result


# what every run's result holds (what the report and the skip check read)
RESULT_KEYS = ("name", "config", "budget", "training", "scoring")


def check_finished(sr: StudyRun, result: dict, path: Path, world_size: int = 1) -> None:
    """A finished run is skipped only if it was trained with this run's config."""
    diffs = [
        d
        for d in config_differences(result["config"], sr.run.to_dict())
        if not d.startswith(IGNORED_ON_SKIP)
    ]
    b = result["budget"]
    in_all = b["batch_size_per_process"] * b["processes"]
    if in_all != sr.run.train.batch_size * world_size:
        diffs.append(f"batch in all: {in_all} -> {sr.run.train.batch_size * world_size}")
    if diffs:
        raise ConfigError(
            f"{path}: run {sr.name} finished under another config ("
            + "; ".join(diffs)
            + "); use another --out, or delete that folder to run it again"
        )


# --- hardware and commands -----------------------------------------------------------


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


def command(p: Preset, out: Path, name: str, data: str, world_size: int) -> str:
    """The command that runs (or continues) this one run of the study."""
    launch = (
        ["scrnn"]
        if world_size == 1
        else ["torchrun", f"--nproc_per_node={world_size}", "-m", "scrnn_lite.cli"]
    )
    args = ["reproduce", "--preset", p.name, "--out", str(out), "--only", name, "--data", data]
    if p.scaled_from is not None:
        args += ["--iterations", str(p.iterations)]
    if p.seed:
        args += ["--seed", str(p.seed)]
    return shlex.join(launch + args)


# --- running -------------------------------------------------------------------------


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
    from .train import read_log  # a line a kill cut short is dropped, with a warning

    log = run_dir / "log.jsonl"
    rows = read_log(log) if log.is_file() else []
    return step, _segments_seconds([r for r in rows if r["step"] <= step])


def _result_json(r: protocol.ProtocolResult) -> dict:
    """A protocol result without the window starts (the protocol fixes them), with curves."""
    out = {k: v for k, v in r.to_json().items() if k not in ("starts", "model")}
    out["curves"] = {a: [round(float(v), 6) for v in c] for a, c in r.curves.items()}
    return out


def _validation_curve(run_dir: Path) -> list[list[float]]:
    from .train import read_log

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
        from .train import train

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
        from .evaluate import evaluate, load_run
        from .train import resolve_device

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
        from .train import resolve_device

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
        state = self._agree(self.status(sr) if self.rank == 0 else None)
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
        except TrainingStopped as e:
            if self.rank == 0:
                write_text(self.out / sr.name / FAILED, json.dumps({"error": str(e)}), "--out")
            self._say(f"{head}: stopped: {e}")
            return str(e)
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
            from .reproduce_report import write_report

            paths = write_report(self)
            self._say(f"wrote {paths[0]} (with {paths[1].name} and {len(paths) - 2} plots)")

    def _say(self, msg: str) -> None:
        if self.rank == 0:
            self.say(msg)

    def results(self) -> dict[str, dict]:
        """The finished runs' results, by name, in study order."""
        out = {}
        for sr in self.runs:
            r = read_result(self.out / sr.name)
            if r is not None:
                out[sr.name] = r
        return out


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


# --- several runs at once ----------------------------------------------------------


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
    from . import threads as thread_policy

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


def reproduce(
    preset_name: str,
    out: str | os.PathLike,
    data: str,
    only=None,
    dataset=None,
    progress: bool = True,
    say=print,
    iterations: int | None = None,
    jobs: int = 1,
    seed: int | None = None,
) -> dict:
    """Run the study (``only``: some of its runs) into ``out``; returns the failed runs.
    ``iterations`` scales the preset's budget (and its schedule) to that many steps;
    ``jobs`` runs that many side by side, each in a process of its own."""
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give a number of runs at a time >= 1")
    if jobs > 1 and int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ConfigError("--jobs: not under torchrun (there each run is already data-parallel)")
    if jobs > 1 and dataset is not None:
        raise ConfigError("--jobs: each job opens the data itself; give it by path")
    started = init_distributed()
    try:
        p = preset(preset_name)
        p = p.scaled(iterations) if iterations is not None else p
        p = p.with_seed(seed) if seed is not None else p
        study = Study(p, out, data, dataset=dataset, progress=progress, say=say)
        if jobs > 1:
            return run_parallel(study, only, jobs)
        return study.run(only)
    finally:
        if started:
            import torch.distributed as dist

            dist.destroy_process_group()
