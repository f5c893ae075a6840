"""The ``scrnn`` command. Each subcommand is a thin wrapper over the Python API.

    scrnn demo [--out DIR]                        the README's main job
    scrnn train --data ROOT|synthetic --model scrnn [--ablation A] [--order O] [--out DIR]
    scrnn evaluate --model zero-velocity|RUN_DIR|CKPT --data ROOT --subject 5 [--json OUT]
    scrnn predict / animate --model ... --data ... --subject ... --action ...
    scrnn data check ROOT | scrnn data synth ROOT
    scrnn bench [--json OUT]
    scrnn reproduce --preset cpu|paper --out DIR [--only NAME,...] [--data ROOT] [--list]

Errors a user can cause print one line (no traceback) and exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from data_tools.errors import DataError

from .errors import ConfigError, TrainingStopped


def _csv_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _csv_strs(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _windows_name(text: str) -> str:
    name = {"8": "srnn8", "256": "srnn256"}.get(text, text)
    if name not in ("srnn8", "srnn256"):
        raise argparse.ArgumentTypeError(f"expected srnn8 or srnn256 (or 256), got {text!r}")
    return name


def _parse_value(text: str):
    """A ``--set`` value: JSON (``32``, ``1e-3``, ``true``, ``[1, 6]``, ``null``), Python's
    ``True`` / ``False`` / ``None``, or else the text itself."""
    words = {"true": True, "false": False, "none": None, "null": None}
    if text.strip().lower() in words:
        return words[text.strip().lower()]
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_settings(run, settings: list[str]):
    """``--set key=value``: ``model.key`` / ``train.key``, or a bare key of either (a bare
    key of both, ``n_observed``, sets both: they must agree)."""
    from .config import ModelConfig, TrainConfig

    model_keys = {f.name for f in dataclasses.fields(ModelConfig)}
    train_keys = {f.name for f in dataclasses.fields(TrainConfig)}
    model_changes, train_changes = {}, {}
    for item in settings:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, value = item.split("=", 1)
        value = _parse_value(value)
        section, _, name = key.rpartition(".")
        if not section and name in model_keys and name in train_keys:
            model_changes[name] = train_changes[name] = value
        elif section == "model" or (not section and name in model_keys):
            if name not in model_keys:
                raise ConfigError(f"--set {key}: unknown model key; known: {sorted(model_keys)}")
            model_changes[name] = value
        elif section == "train" or (not section and name in train_keys):
            if name not in train_keys:
                raise ConfigError(f"--set {key}: unknown train key; known: {sorted(train_keys)}")
            train_changes[name] = value
        else:
            raise ConfigError(
                f"--set {key}: unknown key; use model.<key> or train.<key> "
                f"(model keys: {sorted(model_keys)}; train keys: {sorted(train_keys)})"
            )
    return dataclasses.replace(
        run, model=run.model.replace(**model_changes), train=run.train.replace(**train_changes)
    )


# --- subcommands ---------------------------------------------------------------------


def cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), iterations=args.iterations, seed=args.seed, progress=not args.quiet)
    return 0


def build_run_config(args):
    from .config import RunConfig, TrainConfig, model_config

    if args.config:
        if args.model:
            raise ConfigError("--config and --model: the config file names its model already")
        try:
            text = Path(args.config).read_text()
        except OSError as e:
            raise ConfigError(f"--config {args.config}: cannot read ({e})") from None
        run = RunConfig.from_dict(json.loads(text), where=args.config)
    else:
        run = RunConfig(model_config(args.model or "scrnn"), TrainConfig())
    if run.model.model != "scrnn" and (args.ablation or args.order):
        raise ConfigError(
            f"--ablation and --order are switches of SC-RNN, not of {run.model.model}"
        )
    model_changes, train_changes = {}, {}
    if args.ablation:
        model_changes["ablation"] = args.ablation
    if args.order:
        model_changes["joint_order"] = args.order
    if args.hidden_size:
        model_changes["hidden_size"] = args.hidden_size
    flags = [("data", "data"), ("iterations", "iterations"), ("batch_size", "batch_size"),
             ("horizon", "n_future"), ("subjects", "training_subjects"),
             ("actions", "actions"), ("device", "device"), ("seed", "seed"),
             ("learning_rate", "learning_rate"), ("optimizer", "optimizer"),
             ("objective", "objective"), ("validate_every", "validate_every")]  # fmt: skip
    for flag, key in flags:
        v = getattr(args, flag, None)
        if v is not None:
            train_changes[key] = v
    if args.validation_subject is not None:
        train_changes["validation_subject"] = (
            None if args.validation_subject < 0 else args.validation_subject
        )
    run = dataclasses.replace(
        run, model=run.model.replace(**model_changes), train=run.train.replace(**train_changes)
    )
    return apply_settings(run, args.set or [])


def cmd_train(args) -> int:
    from .checkpoint import LAST, load_checkpoint
    from .config import RunConfig
    from .train import train

    if args.resume:
        run_dir = Path(args.resume)
        ckpt = load_checkpoint(run_dir / LAST) if (run_dir / LAST).is_file() else None
        if ckpt is None:
            raise ConfigError(f"--resume {run_dir}: no {LAST} to resume from")
        run = RunConfig.from_dict(ckpt["config"], where=str(run_dir / LAST))
        changes = {}
        if args.iterations is not None:
            changes["iterations"] = args.iterations
        if args.device is not None:
            changes["device"] = args.device
        run = dataclasses.replace(run, train=run.train.replace(**changes))
        if args.set:
            run = apply_settings(run, args.set)  # checked against the checkpoint's config
    else:
        run = build_run_config(args)
        run_dir = Path(args.out) if args.out else default_run_dir(run)
    result = train(
        run, run_dir, resume=bool(args.resume), progress=not args.quiet, overwrite=args.overwrite
    )
    if result.rank == 0:  # under torchrun, one line for the run
        best = "-" if result.best_val_error is None else f"{result.best_val_error:.4f}"
        print(f"run folder: {result.run_dir} (step {result.step}, best validation {best})")
    return 0


def default_run_dir(run) -> Path:
    m = run.model
    parts = [m.model]
    if m.model == "scrnn":
        parts += [m.ablation, m.joint_order]
    parts.append(f"T{run.train.n_future}")
    return Path("runs") / "-".join(parts)


def _predictor(spec: str, device: str):
    """``zero-velocity`` or a run folder / checkpoint -> (predictor, name, loaded run or None)."""
    from .evaluate import load_run, zero_velocity_predictor

    if spec == "zero-velocity":
        return zero_velocity_predictor(), "zero-velocity", None
    from .train import resolve_device

    run = load_run(spec, device=resolve_device(device))
    return run.predictor(resolve_device(device)), run.name, run


def cmd_evaluate(args) -> int:
    from data_tools.dataset import open_dataset

    from .evaluate import evaluate, horizons, paper_comparison, results_json

    dataset = open_dataset(args.data)
    predictor, name, _ = _predictor(args.model, args.device)
    hz = horizons(args.horizons)
    results = evaluate(predictor, dataset, args.subject, args.windows, hz, args.actions, name=name)
    euler = results["euler"]
    if args.compare == "paper":
        print(paper_comparison(euler))
    else:
        print(euler.to_markdown())
    print()
    print(results["mpjpe_mm"].to_markdown())
    if args.json:
        Path(args.json).write_text(json.dumps(results_json(results), indent=1))
        print(f"\nwrote {args.json}")
    if args.csv:
        Path(args.csv).write_text(euler.to_csv() + results["mpjpe_mm"].to_csv().split("\n", 1)[1])
        print(f"wrote {args.csv}")
    if args.markdown:
        Path(args.markdown).write_text(
            euler.to_markdown() + "\n\n" + results["mpjpe_mm"].to_markdown() + "\n"
        )
        print(f"wrote {args.markdown}")
    return 0


def _windows_for(args):
    from data_tools.dataset import open_dataset
    from data_tools.protocol import load_windows

    dataset = open_dataset(args.data)
    w = load_windows(dataset, args.subject, [args.action], args.windows)
    if args.action not in w.actions:
        raise DataError(f"action {args.action} of S{args.subject} cannot be scored: "
                        f"{w.unscored.get(args.action, 'not found')}")  # fmt: skip
    return w.actions[args.action]


def cmd_predict(args) -> int:
    import numpy as np

    aw = _windows_for(args)
    idx = list(args.window) if args.window else list(range(len(aw.observed)))
    predictor, name, _ = _predictor(args.model, args.device)
    pred = predictor(aw.observed[idx], args.horizon)
    np.savez_compressed(
        args.out,
        observed=aw.observed[idx],
        ground_truth=aw.future[idx, : args.horizon],
        prediction=pred,
        starts=np.array([aw.starts[i] for i in idx]),
        model=name,
        subject=args.subject,
        action=args.action,
    )
    print(f"wrote {args.out}: {len(idx)} window(s) of {args.action}, {args.horizon} frames "
          f"ahead (exponential maps, 25 Hz), with the ground truth")  # fmt: skip
    return 0


def cmd_animate(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from .viz import animate_prediction

    aw = _windows_for(args)
    k = args.window[0] if args.window else 0
    predictions = {}
    for spec in args.model:
        predictor, name, _ = _predictor(spec, args.device)
        predictions[name] = predictor(aw.observed[k : k + 1], args.horizon)[0]
    path = animate_prediction(
        aw.observed[k], aw.future[k, : args.horizon], predictions, path=args.out
    )
    print(f"wrote {path}")
    return 0


def cmd_data(args) -> int:
    if args.data_command == "check":
        from data_tools.h36m import check_dataset

        report = check_dataset(args.root, progress=not args.quiet)
        print(report.to_markdown())
        return 0 if report.ok else 1
    from data_tools.synthetic import write_dataset

    kwargs = {}
    if args.subjects:
        kwargs["subjects"] = args.subjects
    if args.frames:
        kwargs["n_frames"] = args.frames
    root = write_dataset(args.root, seed=args.seed, compress=args.gzip, **kwargs)
    print(f"wrote synthetic motion to {root}")
    return 0


def cmd_bench(args) -> int:
    from .bench import run_bench

    run_bench(json_path=args.json, device=args.device, configs=args.configs, repeats=args.repeats)
    return 0


def cmd_reproduce(args) -> int:
    import os

    from .reproduce import preset, reproduce, select, study_runs

    if args.list:
        for sr in select(study_runs(preset(args.preset), args.data or "ROOT"), args.only):
            print(f"{sr.name:30s} {'core ' if sr.core else '     '}{sr.row}; {sr.change}")
        return 0
    if not args.out:
        raise ConfigError("--out: give the study folder (it holds a run folder per run)")
    data = args.data or os.environ.get("H36M_ROOT")
    if not data:
        raise ConfigError("--data: give a Human3.6M folder (or 'synthetic'), or set H36M_ROOT")
    failed = reproduce(args.preset, args.out, data, only=args.only, progress=not args.quiet)
    if failed:
        names = ", ".join(failed)
        print(f"scrnn reproduce: stopped: {names} (see {args.out}/report.md)", file=sys.stderr)
        return 3
    return 0


# --- the parser ----------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from .config import ABLATIONS, CHOICES, MODELS, ORDERS

    p = argparse.ArgumentParser(prog="scrnn", description=__doc__.split("\n\n")[0])
    from . import __version__

    p.add_argument("--version", action="version", version=f"scrnn-kit {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="train SC-RNN and Res-GRU on synthetic motion, compare")
    d.add_argument("--out", default="scrnn-demo", help="output folder (default: scrnn-demo)")
    d.add_argument("--iterations", type=int, default=None, help="training steps per model")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser("train", help="train a model (a run folder with checkpoints and logs)")
    t.add_argument("--data", help="dataset root, or 'synthetic' (default)")
    t.add_argument("--model", choices=MODELS, help="default: scrnn")
    t.add_argument("--ablation", choices=ABLATIONS)
    t.add_argument("--order", choices=ORDERS, help="joint order of the spatial GRU")
    t.add_argument("--hidden-size", type=int)
    t.add_argument("--horizon", type=int, help="T': future frames (10 short, 25 long term)")
    t.add_argument("--iterations", type=int)
    t.add_argument("--batch-size", type=int)
    t.add_argument("--learning-rate", type=float)
    t.add_argument("--optimizer", choices=CHOICES["optimizer"])
    t.add_argument("--objective", choices=CHOICES["objective"])
    t.add_argument("--subjects", type=_csv_ints, help="training subjects, e.g. 1,6,7,8,9")
    t.add_argument("--validation-subject", type=int, help="-1 for none")
    t.add_argument("--validate-every", type=int)
    t.add_argument("--actions", type=_csv_strs, help="e.g. walking,eating (default: all)")
    t.add_argument("--seed", type=int)
    t.add_argument("--device", choices=CHOICES["device"])
    t.add_argument("--config", help="a run config JSON (e.g. a run folder's config.json)")
    t.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any config key, e.g. --set model.spatial_weights=left3x3",
    )
    t.add_argument("--out", help="run folder (default: runs/<model>-...)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    t.add_argument(
        "--overwrite", action="store_true", help="start afresh in an --out folder that holds a run"
    )
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train)

    def add_model_data(q, multiple=False):
        if multiple:
            q.add_argument(
                "--model",
                action="append",
                required=True,
                help="zero-velocity, a run folder or a checkpoint (repeatable)",
            )
        else:
            q.add_argument(
                "--model", required=True, help="zero-velocity, a run folder or a checkpoint"
            )
        q.add_argument("--data", required=True, help="dataset root, or 'synthetic'")
        q.add_argument("--subject", type=int, default=5, help="test subject (default 5)")
        q.add_argument(
            "--windows",
            default="srnn8",
            type=_windows_name,
            help="srnn8 (the paper's 8 seeded windows) or srnn256 (alias 256)",
        )
        q.add_argument("--device", default="auto", choices=CHOICES["device"])

    e = sub.add_parser("evaluate", help="score a predictor with the protocol")
    add_model_data(e)
    e.add_argument("--horizons", default="all", help="short, long, all, or e.g. 80,400")
    e.add_argument("--actions", type=_csv_strs)
    e.add_argument("--json"), e.add_argument("--csv"), e.add_argument("--markdown")
    e.add_argument("--compare", choices=["paper"], help="print the paper's rows beside")
    e.set_defaults(func=cmd_evaluate)

    for name, func, helptext in [
        ("predict", cmd_predict, "write predictions to an npz file"),
        ("animate", cmd_animate, "render a Fig. 5 style animation"),
    ]:
        q = sub.add_parser(name, help=helptext)
        add_model_data(q, multiple=name == "animate")
        q.add_argument("--action", default="walking")
        q.add_argument("--window", type=_csv_ints, help="window index/indices (default: all / 0)")
        q.add_argument("--horizon", type=int, default=25, help="future frames (default 25)")
        q.add_argument("--out", required=True, help=".npz" if name == "predict" else ".gif|.html")
        q.set_defaults(func=func)

    da = sub.add_parser("data", help="check a dataset, or write synthetic motion")
    dsub = da.add_subparsers(dest="data_command", required=True)
    c = dsub.add_parser("check", help="table of present, missing, unreadable, duplicated files")
    c.add_argument("root")
    c.add_argument("--quiet", action="store_true")
    s = dsub.add_parser("synth", help="write seeded synthetic motion in the H3.6M layout")
    s.add_argument("root")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--subjects", type=_csv_ints)
    s.add_argument("--frames", type=int, help="50 Hz frames per recording")
    s.add_argument("--gzip", action="store_true", help="write .txt.gz")
    da.set_defaults(func=cmd_data)

    b = sub.add_parser("bench", help="time SC-RNN against Res-GRU and the oracle")
    b.add_argument("--json")
    b.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    b.add_argument(
        "--configs",
        type=_csv_strs,
        help="comma-separated: paper, workshop, workshop-left3x3 (default: all three)",
    )
    b.add_argument("--repeats", type=int, default=5)
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("reproduce", help="the study of the paper's tables, and its report")
    r.add_argument(
        "--preset",
        required=True,
        choices=("cpu", "paper", "test"),
        help="cpu: about two hours for the core set on 2 cores; paper: Sec. 4.2",
    )
    r.add_argument("--out", help="study folder: a run folder per run, report.md (required)")
    r.add_argument("--only", type=_csv_strs, help="runs by name (or 'core'); see --list")
    r.add_argument("--data", help="Human3.6M folder or 'synthetic' (default: $H36M_ROOT)")
    r.add_argument("--list", action="store_true", help="print the study's runs and stop")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DataError, ConfigError) as e:
        print(f"scrnn {args.command}: error: {e}", file=sys.stderr)
        return 2
    except TrainingStopped as e:
        print(f"scrnn {args.command}: stopped: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"scrnn {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `scrnn evaluate ... | head`: the reader left early
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
