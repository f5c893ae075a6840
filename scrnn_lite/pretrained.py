"""Shipped weights: trained models that load by name, so that scoring, plotting and the
notebooks need no training first.

``scrnn_lite/checkpoints/index.json`` lists each checkpoint: its file, what it was trained
on and with which budget and command, and its recorded scores (mean Euler error in
radians per horizon on the subject it was scored on). The checkpoints are the kit's own
format (:mod:`scrnn_lite.checkpoint`) without the optimiser state, a few MB each.

>>> [p["name"] for p in list_pretrained()][:2]                  # doctest: +SKIP
['scrnn-synthetic', 'resgru-synthetic']
>>> run = load_pretrained("scrnn-synthetic")                    # doctest: +SKIP
>>> run.predictor()(observed, 10)                                # doctest: +SKIP

``python -m scrnn_lite.pretrained export RUN_DIR NAME --data DATA --subject S`` writes a
run's best checkpoint into the folder, scores it and records it in the index.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path

from .checkpoint import atomic_save, load_checkpoint
from .errors import ConfigError

CHECKPOINT_DIR = Path(__file__).with_name("checkpoints")
INDEX = CHECKPOINT_DIR / "index.json"
PREFIX = "pretrained:"


ENTRY_KEYS = ("name", "file", "model", "data", "budget", "scores")


def list_pretrained() -> list[dict]:
    """Every shipped checkpoint's entry of the index (name, file, data, budget, scores)."""
    if not INDEX.is_file():
        return []
    try:
        entries = json.loads(INDEX.read_text())["checkpoints"]
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{INDEX}: not a readable index of checkpoints ({e})") from None
    if not isinstance(entries, list):
        raise ConfigError(f"{INDEX}: 'checkpoints' is not a list of entries")
    for i, e in enumerate(entries):
        missing = [k for k in ENTRY_KEYS if not isinstance(e, dict) or k not in e]
        if missing:
            raise ConfigError(f"{INDEX}: entry {i} has no {', '.join(missing)}")
    return entries


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entry(name: str) -> dict:
    """The index entry of ``name`` (a clear error naming the known ones)."""
    name = name.removeprefix(PREFIX)
    known = {e["name"]: e for e in list_pretrained()}
    if name not in known:
        raise ConfigError(
            f"no shipped checkpoint {name!r}; shipped: {', '.join(known) or 'none'} "
            "(scrnn evaluate --list-pretrained)"
        )
    return known[name]


def pretrained_path(name: str) -> Path:
    """The file of ``name``, checked against the index: a file replaced by another (a
    valid checkpoint too) would be scored under the name and scores of the first."""
    e = entry(name)
    path = CHECKPOINT_DIR / e["file"]
    if not path.is_file():
        raise ConfigError(f"{path}: the shipped checkpoint {e['name']!r} is missing")
    if "sha256" in e and sha256_of(path) != e["sha256"]:
        raise ConfigError(
            f"{path}: not the checkpoint {INDEX} records for {e['name']!r} (its SHA-256 "
            "differs); reinstall the kit, or export it again with python -m "
            "scrnn_lite.pretrained export"
        )
    return path


def load_pretrained(name: str, device="cpu", fast: bool = True):
    """The shipped model ``name`` as a :class:`~scrnn_lite.evaluate.LoadedRun`."""
    from .evaluate import load_run

    return load_run(pretrained_path(name), device=device, fast=fast)


DESCRIBED_MS = ("80", "160", "320", "400", "560", "1000")


def describe() -> str:
    """The shipped checkpoints as a table: name, data, budget, the future frames T' it
    was trained to predict, recorded scores ("-" where not scored)."""
    rows = ["| name | trained on | budget | T' | scored on | "
            + " | ".join(DESCRIBED_MS) + " ms |",
            "| --- | --- | --- | ---: | --- |" + " ---: |" * len(DESCRIBED_MS)]  # fmt: skip
    for e in list_pretrained():
        s = e["scores"]
        cells = " | ".join(
            f"{s['euler'][ms]:.3f}" if ms in s["euler"] else "-" for ms in DESCRIBED_MS
        )
        rows.append(
            f"| {e['name']} | {e['data']} | {e['budget']} | {e.get('future_frames', '-')} | "
            f"{s['subject']} | {cells} |"
        )
    return "\n".join(rows)


def export(run_dir: str | os.PathLike, name: str, data: str, subject: int, note: str = "") -> dict:
    """Write ``run_dir``'s best checkpoint as the shipped ``name`` (no optimiser state, no
    random streams), score it with the protocol on ``subject`` of ``data`` and record it."""
    from data_tools.dataset import open_dataset

    from .evaluate import evaluate, load_run

    ckpt = load_checkpoint(run_dir)
    slim = {k: v for k, v in ckpt.items() if k != "path"}
    slim["optimizer"] = None  # for evaluation only: two thirds of an Adam checkpoint
    CHECKPOINT_DIR.mkdir(exist_ok=True)
    target = CHECKPOINT_DIR / f"{name}.pt"
    atomic_save(slim, target)
    run = load_run(target)
    cfg = run.run_config
    hz = (80, 160, 320, 400) if cfg.train.n_future <= 10 else (80, 160, 320, 400, 560, 1000)
    dataset = open_dataset(data)
    result = evaluate(run.predictor(), dataset, subject=subject, horizons_ms=hz)
    # the 256 windows too: 8 per action are what the paper reports, 256 what is stable
    many = evaluate(run.predictor(), dataset, subject=subject, horizons_ms=hz,
                    windows="srnn256", metrics=("euler",))  # fmt: skip
    record = {
        "name": name,
        "file": target.name,
        "model": run.name,
        "data": "synthetic motion" if data == "synthetic" else "Human3.6M S1, S6, S7, S8, S9",
        "budget": f"{cfg.train.iterations} steps, batch {cfg.train.batch_size}, "
        f"{cfg.train.optimizer} lr {cfg.train.learning_rate}, hidden {cfg.model.hidden_size}",
        "step": int(ckpt["step"]),
        "future_frames": cfg.train.n_future,
        "sha256": sha256_of(target),
        "note": note,
        "scores": {
            "subject": f"S{subject}" + (" (synthetic)" if data == "synthetic" else ""),
            "data": "synthetic" if data == "synthetic" else "Human3.6M",
            "windows": "srnn8",
            "euler": {str(ms): v for ms, v in result["euler"].average.items()},
            "euler_srnn256": {str(ms): v for ms, v in many["euler"].average.items()},
        },
    }
    entries = [e for e in list_pretrained() if e["name"] != name] + [record]
    INDEX.write_text(json.dumps({"checkpoints": entries}, indent=1) + "\n")
    return record


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m scrnn_lite.pretrained")
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="ship a run's best checkpoint under a name")
    e.add_argument("run_dir")
    e.add_argument("name")
    e.add_argument("--data", required=True, help="dataset root, or 'synthetic'")
    e.add_argument("--subject", type=int, required=True, help="the subject to score it on")
    e.add_argument("--note", default="")
    args = p.parse_args(argv)
    print(json.dumps(export(args.run_dir, args.name, args.data, args.subject, args.note), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
