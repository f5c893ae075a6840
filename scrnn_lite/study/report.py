"""The report of ``scrnn reproduce``: ``report.md``, ``results.json`` and the plots.

Written from the finished runs' ``DIR/<run>/results.json`` alone, so it can be
rebuilt at any time (``write_report``) and the small files can be committed without
the run folders. The paper's rows (``scrnn_lite/paper_tables.json``, as printed) sit
beside the measured ones in the paper's layout: Table 3 (average over actions), Table 2
(joint orders) and Table 4 (per action); then the readings each against the run it
changes, srnn8 against srnn256, MPJPE, and every run's budget, wall time, hardware and
command.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from pathlib import Path

from data_tools.h36m import ACTIONS

from ..evaluate import paper_tables
from ..outputs import write_text
from .plots import PLOTS, write_plots
from .runs import base_name, command
from .scores import ALL, SHORT, average, mean_of, merged, n_actions, per_action

TABLE2_MS = (80, 400, 720, 1000)


TABLE4_METHODS = ("ERD", "LSTM-3LR", "Res-GRU", "MHU", "SC-RNN")


def _cell(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(head: list[str], rows: list[list[str]], right_from: int = 1) -> list[str]:
    rule = ["---" if i < right_from else "---:" for i in range(len(head))]
    return [_row(head), _row(rule), *(_row(r) for r in rows)]


def subject_words(subject: int, role: str) -> str:
    if role == "test":
        return f"S{subject} (the test subject)"
    return (
        f"S{subject}, the validation subject, which also selected the checkpoints (S5, the "
        "paper's test subject, is not in this data): these scores are not held-out"
    )


def table3(results: list[dict], paper: dict, subject: int) -> list[str]:
    head = ["method", "source", *(f"{ms}ms" for ms in ALL)]
    rows = []
    for label, vals in merged(results, "group", "baseline").items():
        if label == "zero-velocity":
            rows.append([label, f"measured, S{subject}", *(_cell(vals.get(ms)) for ms in ALL)])
    for paper_row, pvals in paper["table3"].items():
        rows.append([f"**{paper_row}**", "paper, S5", *(_cell(pvals.get(str(ms))) for ms in ALL)])
        for label, vals in merged(results, "paper_row", paper_row).items():
            rows.append([label, f"measured, S{subject}", *(_cell(vals.get(ms)) for ms in ALL)])
    return _table(head, rows, right_from=2)


def table2(results: list[dict], paper: dict, subject: int) -> list[str]:
    head = ["strategy", "source", *(f"{ms}ms" for ms in TABLE2_MS)]
    rows = []
    for strategy, pvals in paper["table2"].items():
        rows.append(
            [f"**{strategy}**", "paper, S5", *(_cell(pvals.get(str(ms))) for ms in TABLE2_MS)]
        )
        runs = [r for r in results if r.get("table2_row") == strategy]
        vals: dict[int, float] = {}
        for r in runs:
            vals.update(average(r))
        if runs:
            rows.append(
                [
                    ", ".join(r["name"] for r in runs),
                    f"measured, S{subject}",
                    *(_cell(vals.get(ms)) for ms in TABLE2_MS),
                ]
            )
    return _table(head, rows, right_from=2)


def table4(results: list[dict], paper: dict, subject: int) -> list[str]:
    head = ["action", "method", "source", *(f"{ms}ms" for ms in ALL)]
    measured_actions = {
        a for r in results for a in r["scoring"]["scores"]["srnn8"]["euler"]["actions"]
    }
    actions = [
        a
        for a in ACTIONS
        if a in measured_actions or any(a in paper["table4"][m] for m in TABLE4_METHODS)
    ]
    zv_paper = paper["zero_velocity_martinez2017"]
    rows = []
    for a in actions:
        for r in results:
            if r["name"] == "zero-velocity":
                vals = per_action(r, a)
                rows.append(
                    [
                        a,
                        "zero-velocity",
                        f"measured, S{subject}",
                        *(_cell(vals.get(ms)) for ms in ALL),
                    ]
                )
        if a in zv_paper:
            rows.append(
                [
                    a,
                    "zero-velocity",
                    "Martinez 2017, S5",
                    *(_cell(zv_paper[a].get(str(ms))) for ms in ALL),
                ]
            )
        for m in TABLE4_METHODS:
            pv = paper["table4"][m].get(a)
            if pv:
                rows.append([a, f"**{m}**", "paper, S5", *(_cell(pv.get(str(ms))) for ms in ALL)])
            labels: dict[str, dict[int, float]] = {}
            for r in results:
                if r.get("table4_method") == m:
                    labels.setdefault(r["row"], {}).update(per_action(r, a))
            for label, vals in labels.items():
                if vals:
                    rows.append(
                        [a, label, f"measured, S{subject}", *(_cell(vals.get(ms)) for ms in ALL)]
                    )
    return _table(head, rows, right_from=3)


def readings(results: dict[str, dict]) -> list[str]:
    """Each run beside the run it changes by one switch: mean over its horizons."""
    head = [
        "run",
        "change",
        "compared with",
        *(f"{ms}ms" for ms in SHORT),
        "mean srnn8",
        "change srnn8",
        "mean srnn256",
        "change srnn256",
    ]
    rows = []
    for r in results.values():
        other = results.get(r.get("compares_with") or "")
        if other is None or r["term"] != "short":
            continue
        a8, b8 = average(r), average(other)
        a256, b256 = average(r, "srnn256"), average(other, "srnn256")
        m8, o8 = mean_of(a8, SHORT), mean_of(b8, SHORT)
        m256, o256 = mean_of(a256, SHORT), mean_of(b256, SHORT)
        rows.append(
            [
                r["name"],
                r["change"],
                other["name"],
                *(_cell(a8.get(ms), 3) for ms in SHORT),
                _cell(m8, 3),
                _signed(m8, o8),
                _cell(m256, 3),
                _signed(m256, o256),
            ]
        )
    return _table(head, rows, right_from=3)


# (claim, run, its long-term run, paper row, other run, its long-term run, paper row,
# paper table): each claim is "the first is better (lower error) than the second"
CLAIMS = (
    ("SC-RNN better than zero-velocity", "base", "scrnn-long", None,
     "zero-velocity", "zero-velocity", None, None),
    ("SC-RNN better than Res-GRU", "base", "scrnn-long", "SC-RNN",
     "resgru", "resgru-long", "Res-GRU [1]", "table3"),
    ("SC-RNN better than MHU", "base", "scrnn-long", "SC-RNN", "mhu", None, "MHU [20]", "table3"),
    ("SC-RNN better than ERD", "base", "scrnn-long", "SC-RNN", "erd", None, "ERD [18]", "table3"),
    ("SC-RNN better than LSTM-3LR", "base", "scrnn-long", "SC-RNN",
     "lstm3lr", None, "LSTM-3LR [18]", "table3"),
    ("SCA helps (SC-RNN better than w/o SCA)", "base", None, "SC-RNN",
     "scrnn-no-sca", None, "SC-RNN w/o SCA", "table3"),
    ("skeleton attention helps", "base", None, "SC-RNN",
     "scrnn-no-skeleton-attention", None, "SC-RNN w/o skeleton attention", "table3"),
    ("joint attention helps", "base", None, "SC-RNN",
     "scrnn-no-joint-attention", None, "SC-RNN w/o joint attention", "table3"),
    ("traveling order better than ID order", "base", None, "Traveling-based sequence",
     "scrnn-order-id", None, "ID-based sequence", "table2"),
    ("traveling order better than surrounding order", "base", None, "Traveling-based sequence",
     "scrnn-order-surrounding", None, "Surrounding-based sequence", "table2"),
)  # fmt: skip


def _measured(
    results: dict[str, dict], short: str, long: str | None, windows: str = "srnn8"
) -> dict[int, float]:
    """A model's measured averages: its short-term run's, then its long-term run's."""
    vals = dict(average(results[short], windows)) if short in results else {}
    if long and long != short and long in results:
        longer = average(results[long], windows)
        vals.update({ms: v for ms, v in longer.items() if ms > max(SHORT)})
    return vals


def _holds(a: Mapping[int, float], b: Mapping[int, float]) -> tuple[int, int]:
    """(horizons at which a is lower than b, horizons both have)."""
    common = [ms for ms in ALL if ms in a and ms in b]
    return sum(a[ms] < b[ms] for ms in common), len(common)


def claims(results: dict[str, dict], paper: dict, base: str) -> tuple[list[str], list[str]]:
    """The paper's claims, horizon by horizon, in its tables and as measured: a table
    and a verdict that counts every claim at every horizon."""
    head = ["claim", "paper, S5", "measured", "on 256 windows", *(f"{ms}ms" for ms in ALL)]
    rows, tally = [], {"every": 0, "some": 0, "none": 0, "not run": 0}
    for words, a, a_long, pa, b, b_long, pb, table in CLAIMS:
        a = base if a == "base" else a
        ma, mb = _measured(results, a, a_long), _measured(results, b, b_long)
        if table is None:
            in_paper = "not reported"
        else:
            ta, tb = paper[table][pa], paper[table][pb]
            k, n = _holds({int(m): v for m, v in ta.items()}, {int(m): v for m, v in tb.items()})
            in_paper = f"{k} of {n}"
        k, n = _holds(ma, mb)
        k256, n256 = _holds(
            _measured(results, a, a_long, "srnn256"), _measured(results, b, b_long, "srnn256")
        )
        if n == 0:
            tally["not run"] += 1
            measured = on256 = "not run"
        else:
            tally["every" if k == n else "none" if k == 0 else "some"] += 1
            measured, on256 = f"{k} of {n}", f"{k256} of {n256}"
        margins = [f"{ma[ms] - mb[ms]:+.3f}" if ms in ma and ms in mb else "" for ms in ALL]
        rows.append([words, in_paper, measured, on256, *margins])
    verdict = (
        f"Of these {len(CLAIMS)} claims, {tally['every']} "
        + ("holds" if tally["every"] == 1 else "hold")
        + " here at every measured "
        f"horizon, {tally['some']} at some, {tally['none']} at none"
        + (f"; {tally['not run']} not measured (runs not run)" if tally["not run"] else "")
        + "."
    )
    return _table(head, rows, right_from=1), [verdict]


def _signed(a, b) -> str:
    return "-" if a is None or b is None else f"{a - b:+.3f}"


def windows_table(results: dict[str, dict], metric: str = "euler") -> list[str]:
    digits = 2 if metric == "euler" else 1
    head = ["run", "windows", *(f"{ms}ms" for ms in ALL)]
    rows = []
    for r in results.values():
        for w in ("srnn8", "srnn256"):
            vals = average(r, w, metric)
            if vals:
                rows.append([r["name"], w, *(_cell(vals.get(ms), digits) for ms in ALL)])
    return _table(head, rows, right_from=2)


BARS = ("zero-velocity", "damped-velocity")  # the bars a trained model has to clear


def bars_table(results: dict[str, dict]) -> tuple[list[str], list[str]]:
    """Every trained short-term run against zero-velocity and damped velocity, horizon by
    horizon, on both window sets: its errors, and at how many horizons it is below each
    bar; and a verdict that counts the runs below both bars at every horizon."""
    bars = {name: results[name] for name in BARS if name in results}
    head = ["run", "windows", *(f"{ms}ms" for ms in SHORT),
            *(f"below {name}" for name in bars)]  # fmt: skip
    rows, clear = [], {w: [] for w in ("srnn8", "srnn256")}
    trained = [r for r in results.values()
               if r["name"] not in BARS and r["term"] == "short"]  # fmt: skip
    for r in trained:
        for w in ("srnn8", "srnn256"):
            vals = average(r, w)
            counts = [_holds(vals, {ms: v for ms, v in average(bar, w).items()
                                    if ms in SHORT}) for bar in bars.values()]  # fmt: skip
            rows.append([r["name"], w, *(_cell(vals.get(ms), 3) for ms in SHORT),
                         *(f"{k} of {n}" for k, n in counts)])  # fmt: skip
            if bars and all(n and k == n for k, n in counts):
                clear[w].append(r["name"])
    if not bars or not trained:
        return _table(head, rows, right_from=2), ["(the bars or the trained runs are not run)"]
    verdict = [
        f"On {w}: {len(names)} of {len(trained)} trained runs are below "
        + " and ".join(bars) + " at every horizon from 80 to 400 ms"
        + (f" ({', '.join(names)})" if names else "") + "."
        for w, names in clear.items()
    ]  # fmt: skip
    return _table(head, rows, right_from=2), verdict


def _minutes(seconds) -> str:
    return "-" if seconds is None else f"{seconds / 60:.1f}"


def runs_table(results: dict[str, dict]) -> list[str]:
    head = [
        "run",
        "core",
        "steps",
        "batch x processes",
        "sequences",
        "optimiser, lr",
        "hidden",
        "best step",
        "best val (rad)",
        "training (min)",
        "scoring (min)",
        "hardware",
    ]
    rows = []
    for r in results.values():
        b, t, h = r["budget"], r["training"], r["hardware"]
        threads = f"{h['torch_threads']} thread" + ("s" if h["torch_threads"] != 1 else "")
        hw = f"{h['cpu']}, {h['cpu_cores']} cores, {threads}, {h['device']}"
        if "gpu" in h:
            hw += f" ({h['gpu']})"
        if "load_average_at_end" in h:
            hw += f", load {h['load_average_at_end']}"
        rows.append(
            [
                r["name"],
                "yes" if r["core"] else "",
                str(b["steps"]),
                f"{b['batch_size_per_process']} x {b['processes']}",
                str(b["sequences"]),
                # a model with nothing to train has neither
                f"{b['optimizer']}, {b['learning_rate']:g}" if b["steps"] else "-",
                str(b["hidden_size"]) if b["steps"] else "-",
                str(t["best_step"] if t["best_step"] is not None else "-"),
                _cell(t["best_val_error"], 3),
                _minutes(t["wall_s"]),
                _minutes(r["scoring"]["wall_s"]),
                hw,
            ]
        )
    return _table(head, rows, right_from=1)


def not_run(study, results: dict[str, dict]) -> list[str]:
    lines = []
    for sr in study.runs:
        if sr.name in results:
            continue
        stopped = study.why_stopped(sr.name)
        why = "" if stopped is None else f" (stopped: {stopped})"
        cmd = command(study.preset, study.out, sr.name, study.data, study.world_size)
        lines.append(f"- `{sr.name}`: {sr.row}; {sr.change}{why}  \n  `{cmd}`")
    return lines or ["Every run of the study has finished."]


def base_words(p) -> str:
    if not p.base_changes:
        return " (the reading notes' defaults)"
    changes = ", ".join(f"{k} = {v}" for k, v in p.base_changes.items())
    return (
        f": the notes' defaults with {changes}, the base this preset names for its budget "
        "(compare `scrnn`, the notes' defaults, with it)"
    )


def render(study, results: dict[str, dict]) -> str:
    p = study.preset
    paper = paper_tables()
    listed = list(results.values())
    subject = study.test_subject
    role = "test" if subject == 5 else "validation"
    n = max((n_actions(r) for r in listed), default=0)
    base = base_name(p)
    claim_table, claim_verdict = claims(results, paper, base)
    bar_table, bar_verdict = bars_table(results)
    lines = [
        f"# Reproduction of SC-RNN's tables: preset `{p.name}`",
        "",
        f"Preset: {p.description}. Every run trains on S1, S6, S7, S8, S9 and keeps the "
        "checkpoint with the lowest validation error on S11 (mean Euler-angle error over "
        f"its horizons, {p.validation_windows}). Data: "
        f"`{study.data}`.",
        "",
        f"Scored on {subject_words(subject, role)}; {n} actions scored (those the data "
        "holds both sub-sequences of). The paper reports S5, 8 windows, 15 actions "
        "(Table 4 lists 14). Short-term columns (80-400 ms) come from T' = "
        f"{p.short_future} models, long-term columns (560-1000 ms) from T' = "
        f'{p.long_future} models (reading notes item 11, "separate").',
        "",
        f"Ablations, orders and readings each change one switch of `{base}`" + base_words(p) + ".",
        "",
        f"Finished runs: {len(results)} of {len(study.runs)}.",
        "",
        "## The paper's claims, horizon by horizon (srnn8)",
        "",
        *claim_verdict,
        "",
        "In how many of the horizons each claim holds, in the paper's tables and as "
        "measured (on the 8 windows, and on the 256); the columns are the measured margin "
        "on the 8 windows (the first model's error minus the second's, rad: negative where "
        "the claim holds). SC-RNN is `" + base + "` (and its "
        "long-term run beyond 400 ms).",
        "",
        *claim_table,
        "",
        "## Against standing still (rad)",
        "",
        "A model that is not below zero-velocity (the last observed pose, held) and damped "
        "velocity (the last observed velocity, halved every frame; no parameters) has not "
        "learned the basic dynamics of the motion.",
        "",
        *bar_verdict,
        "",
        *bar_table,
        "",
        "## Table 3: average over actions (Euler-angle error, rad, srnn8)",
        "",
        *table3(listed, paper, subject),
        "",
        "## Table 2: joint orders (rad, srnn8)",
        "",
        "The paper's \"720ms\" column equals its Table 3's 560 ms value (reading notes, "
        "item 12, inconsistency 3); it is shown as printed, the measured value is at 720 ms.",
        "",
        *table2(listed, paper, subject),
        "",
        "## Readings that matter (rad, srnn8 unless marked)",
        "",
        'Each run beside the run it differs from by one switch; "change" is its mean over '
        "80-400 ms minus the other's (negative: better).",
        "",
        *readings(results),
        "",
        "## 8 against 256 windows (rad)",
        "",
        *windows_table(results),
        "",
        "## MPJPE (mm)",
        "",
        *windows_table(results, "mpjpe_mm"),
        "",
        "## Table 4: per action (rad, srnn8)",
        "",
        *table4(listed, paper, subject),
        "",
        "## Plots",
        "",
        *(f"![{name}]({name})" for name in PLOTS if (study.out / name).is_file()),
        "",
        "## Runs: budget, wall time, hardware",
        "",
        *runs_table(results),
        "",
        "Commands (each runs or continues one run; the whole study: leave out `--only`):",
        "",
        "```",
        *(r["command"] for r in results.values()),
        "```",
        "",
        "## Not run",
        "",
        *not_run(study, results),
        "",
    ]
    return "\n".join(lines)


def summary(study, results: dict[str, dict]) -> dict:
    subject = study.test_subject
    return {
        "preset": dataclasses.asdict(study.preset),
        "data": study.data,
        "subject": subject,
        "subject_role": "test" if subject == 5 else "validation",
        "runs": results,
        "not_run": [sr.name for sr in study.runs if sr.name not in results],
    }


def write_report(study) -> list[Path]:
    """Write ``report.md``, ``results.json`` and the plots into the study's folder."""
    study.out.mkdir(parents=True, exist_ok=True)
    results = study.results()
    paths = write_plots(study, results)
    report = study.out / "report.md"
    write_text(report, render(study, results), "--out")
    js = study.out / "results.json"
    write_text(js, json.dumps(summary(study, results), indent=1), "--out")
    return [report, js, *paths]
