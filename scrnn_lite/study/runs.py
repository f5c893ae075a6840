"""The study's runs: each a name, the row it fills and its config (``study_runs``), and
the record a finished run leaves (``results.json``).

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

>>> from scrnn_lite.study.presets import PRESETS
>>> [r.name for r in study_runs(PRESETS["test"], "synthetic")][:3]
['zero-velocity', 'damped-velocity', 'erd']
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from data_tools import protocol

from ..checkpoint import config_differences
from ..config import RunConfig, TrainConfig, with_defaults
from ..errors import ConfigError
from .presets import CORE, UNTRAINED, Preset

RESULTS = "results.json"  # per run, small, meant to be committed


FAILED = "failed.json"


TEST_SUBJECT = 5


# keys that may differ between a finished run and the study asking for it again (the
# batch per process changes with the number of processes; the batch in all may not)
IGNORED_ON_SKIP = ("train.data", "train.device", "train.batch_size")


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
        from ..evaluate import model_horizons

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
        for d in config_differences(with_defaults(result["config"]), sr.run.to_dict())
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
