"""The ``scrnn`` command. Each subcommand is a thin wrapper over the Python API.

    scrnn demo [--out DIR]                        the README's main job
    scrnn train --data ROOT|synthetic --model scrnn [--ablation A] [--order O] [--out DIR]
    scrnn evaluate --model zero-velocity|damped-velocity|RUN_DIR|CKPT --data ROOT --subject 5
    scrnn predict / animate --model ... --data ... --subject ... --action ...
    scrnn data check ROOT | scrnn data synth ROOT
    scrnn bench [--json OUT]
    scrnn doctor [--json]                         will the notebooks run here?
    scrnn notebooks student OUT | scrnn notebooks regenerate [NOTEBOOK ...] | scrnn notebooks lab
    scrnn reproduce --preset cpu|paper --out DIR [--only NAME,...] [--data ROOT] [--jobs N] [--list]

Errors a user can cause print one line (no traceback; ``SCRNN_DEBUG=1`` shows it) and
exit with status 2.
"""

from __future__ import annotations

import argparse
import codecs
import contextlib
import dataclasses
import io
import json
import os
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

from data_tools.errors import DataError

from .config import RESUMABLE_KEYS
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


class Setting(NamedTuple):
    """One value for one config key, and where the user gave it (for messages)."""

    source: str  # "--hidden-size 0", "--set model.rho=2"
    key: str  # "model.hidden_size"
    value: object


# Each dedicated flag of `scrnn train` is shorthand for `--set KEY=VALUE` (argparse dest ->
# config key): both go through apply_settings, fresh or resumed.
TRAIN_FLAGS = {
    "ablation": "model.ablation", "order": "model.joint_order",
    "hidden_size": "model.hidden_size", "data": "train.data",
    "iterations": "train.iterations", "batch_size": "train.batch_size",
    "horizon": "train.n_future", "subjects": "train.training_subjects",
    "actions": "train.actions", "device": "train.device", "seed": "train.seed",
    "learning_rate": "train.learning_rate", "optimizer": "train.optimizer",
    "objective": "train.objective", "validate_every": "train.validate_every",
    "validation_subject": "train.validation_subject",
}  # fmt: skip


def _config_keys() -> tuple[set[str], set[str]]:
    from .config import ModelConfig, TrainConfig

    return ({f.name for f in dataclasses.fields(ModelConfig)},
            {f.name for f in dataclasses.fields(TrainConfig)})  # fmt: skip


def parse_set(item: str) -> list[Setting]:
    """``--set key=value``: ``model.key`` / ``train.key``, or a bare key of either (a bare
    key of both sets both)."""
    model_keys, train_keys = _config_keys()
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected key=value")
    key, text = item.split("=", 1)
    value, source = _parse_value(text), f"--set {item}"
    section, _, name = key.rpartition(".")
    if section == "model" or (not section and name in model_keys):
        if name not in model_keys:
            raise ConfigError(f"--set {key}: unknown model key; known: {sorted(model_keys)}")
        sections = ["model"] + (["train"] if not section and name in train_keys else [])
    elif section == "train" or (not section and name in train_keys):
        if name not in train_keys:
            raise ConfigError(f"--set {key}: unknown train key; known: {sorted(train_keys)}")
        sections = ["train"]
    else:
        raise ConfigError(
            f"--set {key}: unknown key; use model.<key> or train.<key> "
            f"(model keys: {sorted(model_keys)}; train keys: {sorted(train_keys)})"
        )
    return [Setting(source, f"{sec}.{name}", value) for sec in sections]


def flag_settings(args) -> list[Setting]:
    """The dedicated flags given (a value of 0 is a value), then every ``--set``."""
    out = []
    for dest, key in TRAIN_FLAGS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if dest == "validation_subject" and value < 0:  # -1: no validation
            value = None
        out.append(Setting(f"--{dest.replace('_', '-')} {getattr(args, dest)}", key, value))
    for item in getattr(args, "set", None) or []:
        out += parse_set(item)
    return out


def apply_settings(run, settings: list[Setting | str]):
    """The run config with every setting applied, in order; a bad value names its flag."""
    changes: dict[str, dict] = {"model": {}, "train": {}}
    sources: dict[str, str] = {}
    for s in settings:
        for one in parse_set(s) if isinstance(s, str) else [s]:
            section, _, name = one.key.partition(".")
            changes[section][name] = one.value
            sources[name] = one.source
    try:
        return dataclasses.replace(run, model=run.model.replace(**changes["model"]),
                                   train=run.train.replace(**changes["train"]))  # fmt: skip
    except ConfigError as e:
        named = next((src for name, src in sources.items() if str(e).startswith(f"{name} =")), None)
        raise ConfigError(f"{named}: {e}" if named else str(e)) from None


def resumed_config(run, settings: list[Setting], where: str):
    """A resumed run's config: settings that may change mid-run are applied and said;
    any other that changes a value is an error naming its flag."""
    for s in settings:
        section, _, name = s.key.partition(".")
        old = getattr(getattr(run, section), name)
        if s.value == old or (isinstance(old, tuple) and list(old) == list(s.value or [])):
            continue
        if s.key not in RESUMABLE_KEYS:
            raise ConfigError(
                f"{s.source}: {s.key} cannot change when resuming {where} (it is {old!r}); "
                f"what may change: {', '.join(RESUMABLE_KEYS)}. To train with it, start a new "
                "run (--out) instead"
            )
        print(f"resuming with {s.key} = {s.value!r} (was {old!r})", file=sys.stderr)
    return apply_settings(run, settings)


# --- subcommands ---------------------------------------------------------------------


def cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), iterations=args.iterations, seed=args.seed, progress=not args.quiet)
    return 0


def _json_object(text: str, path: str) -> dict:
    """The JSON object of a ``--config`` file; a syntax error names its line and column."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(
            f"--config {path}, line {e.lineno}, column {e.colno}: not valid JSON ({e.msg})"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(
            f'--config {path}: expected a JSON object with "model" and "train", '
            f"got a {type(data).__name__}"
        )
    return data


def build_run_config(args):
    from .config import RunConfig, TrainConfig, model_config

    if args.config:
        if args.model:
            raise ConfigError("--config and --model: the config file names its model already")
        try:
            text = Path(args.config).read_text()
        except OSError as e:
            raise ConfigError(f"--config {args.config}: cannot read ({e})") from None
        run = RunConfig.from_dict(_json_object(text, args.config), where=args.config)
    else:
        run = RunConfig(model_config(args.model or "scrnn"), TrainConfig())
    if run.model.model != "scrnn" and (args.ablation or args.order):
        raise ConfigError(
            f"--ablation and --order are switches of SC-RNN, not of {run.model.model}"
        )
    return apply_settings(run, flag_settings(args))


def cmd_train(args) -> int:
    from .checkpoint import LAST, load_checkpoint
    from .config import RunConfig
    from .outputs import check_folder_not_input, check_output_folder
    from .per_action import is_per_action, read_per_action, train_per_action
    from .train import train

    if args.resume:
        run_dir = Path(args.resume)
        per_action = is_per_action(run_dir)
        ckpt = load_checkpoint(run_dir / LAST) if (run_dir / LAST).is_file() else None
        if ckpt is None and not per_action:
            raise ConfigError(f"--resume {run_dir}: no {LAST} to resume from")
        for flag, given in (("--model", args.model), ("--config", args.config),
                            ("--out", args.out), ("--overwrite", args.overwrite)):  # fmt: skip
            if given:
                raise ConfigError(f"{flag} with --resume: the run folder {run_dir} holds its own")
        run = (read_per_action(run_dir)[0] if per_action
               else RunConfig.from_dict(ckpt["config"], where=str(run_dir / LAST)))  # fmt: skip
        run = resumed_config(run, flag_settings(args), str(run_dir))
    else:
        run = build_run_config(args)
        run_dir = Path(args.out) if args.out else default_run_dir(run)
    check_output_folder(run_dir, "--resume" if args.resume else "--out")
    if not args.resume:
        from .inputs import data_inputs

        check_folder_not_input(run_dir, "--out", data_inputs(str(run.train.data)))
    how = train_per_action if run.train.training_actions == "per_action" else train
    result = how(run, run_dir, bool(args.resume), not args.quiet, overwrite=args.overwrite)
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
    """``zero-velocity``, ``damped-velocity`` or a run folder / checkpoint -> (predictor,
    name, loaded run or None)."""
    from .evaluate import UNTRAINED, load_run
    from .per_action import is_per_action, load_per_action
    from .train import resolve_device

    where = resolve_device(device)  # --device cuda without CUDA is an error for every model
    if spec in UNTRAINED:
        predictor = UNTRAINED[spec]()
        return predictor, predictor.name, None
    if spec.startswith("pretrained:"):
        from .pretrained import load_pretrained

        run = load_pretrained(spec, device=where)
        return run.predictor(where), run.name, run
    if is_per_action(spec):
        predictor = load_per_action(spec, device=where)
        return predictor, predictor.name, None
    run = load_run(spec, device=where)
    return run.predictor(where), run.name, run


def _output_files(args, flags: tuple[str, ...]) -> dict[str, Path]:
    """The file flags given (``--json`` ...), each checked before any work is done: two
    flags naming one file would overwrite each other's output, and an output naming a
    file the command reads (``--model``, ``--data``) would replace it."""
    from .outputs import check_not_input, check_output_path, real_path

    files = {}
    inputs = _inputs(args)
    for flag in flags:
        value = getattr(args, flag.lstrip("-").replace("-", "_"), None)
        if value:
            files[flag] = check_output_path(value, flag)
            check_not_input(value, flag, inputs)
    seen: dict[Path, str] = {}
    for flag, path in files.items():
        key = real_path(path)
        if key in seen:
            raise ConfigError(f"{seen[key]} and {flag} name the same file {path}")
        seen[key] = flag
    return files


def _inputs(args) -> list:
    """What the command reads: its models (``--model``, repeatable) and ``--data``."""
    from .inputs import data_inputs, model_inputs

    models = getattr(args, "model", None)
    models = models if isinstance(models, list) else [models]
    found = [i for spec in models if spec for i in model_inputs(spec)]
    data = getattr(args, "data", None)
    return found + (data_inputs(data) if data else [])


def cmd_evaluate(args) -> int:
    from data_tools.dataset import open_dataset

    from .evaluate import evaluate, horizons, paper_comparison, results_json
    from .outputs import write_text

    if args.list_pretrained:
        from .pretrained import describe

        print(describe())
        return 0
    for flag, value in (("--model", args.model), ("--data", args.data)):
        if not value:
            raise ConfigError(f"{flag} is required (or --list-pretrained)")
    files = _output_files(args, ("--json", "--csv", "--markdown"))
    hz = horizons(args.horizons)
    dataset = open_dataset(args.data)
    predictor, name, _ = _predictor(args.model, args.device)
    actions = args.actions or getattr(predictor, "actions", None)  # a per-action run: its own
    results = evaluate(predictor, dataset, args.subject, args.windows, hz, actions, name=name)
    euler, mpjpe = results["euler"], results["mpjpe_mm"]
    print(paper_comparison(euler) if args.compare == "paper" else euler.to_markdown())
    print()
    print(mpjpe.to_markdown())
    texts = {
        "--json": lambda: json.dumps(results_json(results), indent=1),
        "--csv": lambda: euler.to_csv() + mpjpe.to_csv().split("\n", 1)[1],
        "--markdown": lambda: euler.to_markdown() + "\n\n" + mpjpe.to_markdown() + "\n",
    }
    if files:
        print()
    for flag, path in files.items():
        write_text(path, texts[flag](), flag)
        print(f"wrote {path}")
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


def _check_horizon(horizon: int) -> None:
    """Predictions are stored and drawn beside their ground truth: at most the window's."""
    from data_tools.protocol import FRAME_MS, N_FUTURE

    if not 1 <= horizon <= N_FUTURE:
        raise ConfigError(
            f"--horizon {horizon}: choose from 1 to {N_FUTURE} frames (a window holds "
            f"{N_FUTURE * FRAME_MS} ms of ground truth at 25 Hz)"
        )


def _window_indices(args, aw, most: int | None = None) -> list[int]:
    """``--window`` as indices into the action's windows (all when not given)."""
    n = len(aw.observed)
    idx = list(args.window) if args.window else list(range(n if most is None else 1))
    if most is not None and len(idx) > most:
        raise ConfigError(f"--window {','.join(map(str, idx))}: {args.command} draws one "
                          f"window; give one index from 0 to {n - 1}")  # fmt: skip
    for i in idx:
        if not 0 <= i < n:
            raise ConfigError(
                f"--window {i}: {aw.action} of S{args.subject} has {n} windows "
                f"({args.windows}); choose from 0 to {n - 1}"
            )
    return idx


def cmd_predict(args) -> int:
    import numpy as np

    from data_tools import protocol

    from .outputs import atomic_output

    out = _output_files(args, ("--out",))["--out"]
    _check_horizon(args.horizon)
    aw = _windows_for(args)
    idx = _window_indices(args, aw)
    predictor, name, _ = _predictor(args.model, args.device)
    pred = protocol.predict(predictor, aw.observed[idx], args.horizon, args.action)
    with atomic_output(out, "--out") as tmp, open(tmp, "wb") as f:
        # a file object: numpy would add ".npz" to a name that lacks it
        np.savez_compressed(
            f,
            observed=aw.observed[idx],
            ground_truth=aw.future[idx, : args.horizon],
            prediction=pred,
            starts=np.array([aw.starts[i] for i in idx]),
            model=name,
            subject=args.subject,
            action=args.action,
        )
    print(f"wrote {out}: {len(idx)} window(s) of {args.action}, {args.horizon} frames "
          f"ahead (exponential maps, 25 Hz), with the ground truth")  # fmt: skip
    return 0


def cmd_animate(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from data_tools import protocol

    from .outputs import atomic_output
    from .viz import animate_prediction, animation_format

    out = _output_files(args, ("--out",))["--out"]
    fmt = animation_format(out)
    _check_horizon(args.horizon)
    aw = _windows_for(args)
    (k,) = _window_indices(args, aw, most=1)
    predictions = {}
    for spec in args.model:
        predictor, name, _ = _predictor(spec, args.device)
        predictions[name] = protocol.predict(predictor, aw.observed[k : k + 1], args.horizon,
                                             args.action)[0]  # fmt: skip
    with atomic_output(out, "--out", suffix=out.suffix) as tmp:  # the writer reads it
        animate_prediction(
            aw.observed[k], aw.future[k, : args.horizon], predictions, path=tmp, fmt=fmt
        )
    print(f"wrote {out}")
    return 0


def cmd_data(args) -> int:
    if args.data_command == "check":
        from data_tools.h36m import check_dataset

        report = check_dataset(args.root, progress=not args.quiet)
        print(report.to_markdown())
        return 0 if report.ok else 1
    from data_tools.synthetic import write_dataset

    from .outputs import check_output_folder

    check_output_folder(args.root)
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

    _output_files(args, ("--json",))
    run_bench(json_path=args.json, device=args.device, configs=args.configs, repeats=args.repeats,
              busy=args.busy)  # fmt: skip
    return 0


def cmd_doctor(args) -> int:
    from .doctor import run_doctor

    return run_doctor(as_json=args.json)


def cmd_notebooks(args) -> int:
    from . import notebooks

    if args.notebooks_command == "student":
        for path, names in notebooks.write_student_copies(args.out, args.notebooks):
            print(f"wrote {path} (exercises: {', '.join(names) or 'none'})")
        return 0
    if args.notebooks_command == "lab":
        command = notebooks.lab_command(args.folder, args.jupyter_args)
        os.execv(command[0], command)  # JupyterLab itself takes Ctrl-C from here on
    paths = args.paths or notebooks.find_notebooks(args.notebooks)
    notebooks.regenerate(paths)
    return 0


def cmd_reproduce(args) -> int:
    import os

    from .study import preset, reproduce, select, study_runs

    if args.list:
        p = preset(args.preset)
        p = p if args.seed is None else p.with_seed(args.seed)
        listed = select(study_runs(p, args.data or "ROOT"), args.only)
        width = max((len(sr.name) for sr in listed), default=0)
        for sr in listed:
            print(f"{sr.name:{width}s}  {'core ' if sr.core else '     '}{sr.row}; {sr.change}")
        return 0
    if not args.out:
        raise ConfigError("--out: give the study folder (it holds a run folder per run)")
    data = args.data or os.environ.get("H36M_ROOT")
    if not data:
        raise ConfigError("--data: give a Human3.6M folder (or 'synthetic'), or set H36M_ROOT")
    from .inputs import data_inputs
    from .outputs import check_folder_not_input

    check_folder_not_input(args.out, "--out", data_inputs(data))
    failed = reproduce(args.preset, args.out, data, only=args.only, progress=not args.quiet,
                       iterations=args.iterations, jobs=args.jobs, seed=args.seed)  # fmt: skip
    if failed:
        names = ", ".join(failed)
        print(f"scrnn reproduce: stopped: {names} (see {args.out}/report.md)", file=sys.stderr)
        return 3
    return 0


# --- the parser ----------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from .config import ABLATIONS, DEVICES, MODELS, OBJECTIVES, OPTIMIZERS, ORDERS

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
    t.add_argument("--optimizer", choices=OPTIMIZERS)
    t.add_argument("--objective", choices=OBJECTIVES)
    t.add_argument("--subjects", type=_csv_ints, help="training subjects, e.g. 1,6,7,8,9")
    t.add_argument("--validation-subject", type=int, help="-1 for none")
    t.add_argument("--validate-every", type=int)
    t.add_argument("--actions", type=_csv_strs, help="e.g. walking,eating (default: all)")
    t.add_argument("--seed", type=int)
    t.add_argument("--device", choices=DEVICES)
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

    def add_model_data(q, multiple=False, optional=False):
        if multiple:
            q.add_argument(
                "--model",
                action="append",
                required=True,
                help="zero-velocity, damped-velocity, a run folder, a checkpoint or "
                "pretrained:NAME (repeatable)",
            )
        else:
            q.add_argument(
                "--model",
                required=not optional,
                help="zero-velocity, damped-velocity, a run folder, a checkpoint, or "
                "pretrained:NAME",
            )
        q.add_argument("--data", required=not optional, help="dataset root, or 'synthetic'")
        q.add_argument("--subject", type=int, default=5, help="test subject (default 5)")
        q.add_argument(
            "--windows",
            default="srnn8",
            type=_windows_name,
            help="srnn8 (the paper's 8 seeded windows) or srnn256 (alias 256)",
        )
        q.add_argument("--device", default="auto", choices=DEVICES)

    e = sub.add_parser("evaluate", help="score a predictor with the protocol")
    add_model_data(e, optional=True)
    e.add_argument("--list-pretrained", action="store_true", help="list the shipped models")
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

    b = sub.add_parser("bench", help="time SC-RNN against Res-GRU and the reference model")
    b.add_argument("--json")
    b.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    b.add_argument(
        "--configs",
        type=_csv_strs,
        help="comma-separated: paper, workshop, workshop-left3x3 (default: all three)",
    )
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument(
        "--busy",
        type=int,
        default=0,
        metavar="N",
        help="also time each config beside N other processes doing small torch operations",
    )
    b.set_defaults(func=cmd_bench)

    dr = sub.add_parser("doctor", help="check that the notebooks will run here; say what to fix")
    dr.add_argument("--json", action="store_true", help="print the results as one JSON object")
    dr.set_defaults(func=cmd_doctor)

    nb = sub.add_parser("notebooks", help="write student copies, or regenerate stored outputs")
    nsub = nb.add_subparsers(dest="notebooks_command", required=True)
    st = nsub.add_parser("student", help="copies with each solution replaced by a stub")
    st.add_argument("out", help="folder for the copies")
    rg = nsub.add_parser("regenerate", help="re-run notebooks on a fresh kernel, store outputs")
    rg.add_argument("paths", nargs="*", help="notebooks (default: all lessons)")
    for q in (st, rg):
        q.add_argument("--notebooks", help="the lessons' folder (default: the kit's notebooks/)")
    lb = nsub.add_parser("lab", help="JupyterLab on the lessons, without its news question")
    lb.add_argument("folder", nargs="?", help="folder to open (default: the kit's notebooks/)")
    lb.add_argument("jupyter_args", nargs=argparse.REMAINDER, help="options for JupyterLab")
    nb.set_defaults(func=cmd_notebooks)

    r = sub.add_parser("reproduce", help="the study of the paper's tables, and its report")
    r.add_argument(
        "--preset",
        required=True,
        choices=("cpu", "cpu-metric", "paper", "test"),
        help="cpu: about two hours for the core set on 2 cores; cpu-metric: the same budget "
        "with the readings that beat zero-velocity (the shipped weights); paper: Sec. 4.2",
    )
    r.add_argument("--seed", type=int, help="every run's seed (default: the preset's, 0)")
    r.add_argument("--out", help="study folder: a run folder per run, report.md (required)")
    r.add_argument("--only", type=_csv_strs, help="runs by name (or 'core'); see --list")
    r.add_argument("--data", help="Human3.6M folder or 'synthetic' (default: $H36M_ROOT)")
    r.add_argument("--list", action="store_true", help="print the study's runs and stop")
    r.add_argument(
        "--iterations",
        type=int,
        help="scale the preset to this many steps (its schedule in proportion)",
    )
    r.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="runs side by side, each a process with its share of the cores (default 1)",
    )
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_reproduce)
    for q in (d, t, e, b, r, *(sub.choices[n] for n in ("predict", "animate"))):
        q.add_argument(
            "--threads",
            help="torch threads: a number, or 'adaptive' (default: every free core, fewer "
            "while other processes keep cores busy; also SCRNN_THREADS, OMP_NUM_THREADS)",
        )
    return p


def _kit_warnings(command: str):
    """A warning of the kit's own (a repaired log, a duplicated recording) as one line
    ``scrnn CMD: warning: ...``; other libraries' warnings as Python shows them."""
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if category.__module__.split(".")[0] in ("scrnn_lite", "data_tools"):
            print(f"scrnn {command}: warning: {message}", file=file or sys.stderr)
        else:
            shown(message, category, filename, lineno, file, line)

    return show


PRINT_ERRORS = "scrnn-print"


def _encode_safely(err: UnicodeEncodeError) -> tuple[str | bytes, int]:
    """A character the stream cannot encode: the bytes of a file name (which the system
    decoded as surrogates) go out as they were; anything else as a backslash escape."""
    chunk = err.object[err.start : err.end]
    if all(0xDC80 <= ord(c) <= 0xDCFF for c in chunk):
        return bytes(ord(c) - 0xDC00 for c in chunk), err.end
    return codecs.backslashreplace_errors(err)


codecs.register_error(PRINT_ERRORS, _encode_safely)


@contextlib.contextmanager
def printing_safely():
    """stdout and stderr that never fail on a character their encoding lacks (a run folder
    named in any script under an ASCII locale): the work is done by then, and a
    UnicodeEncodeError would hide that it was."""
    changed = []
    for stream in (sys.stdout, sys.stderr):
        if isinstance(stream, io.TextIOWrapper) and stream.errors != PRINT_ERRORS:
            changed.append((stream, stream.errors))
            stream.reconfigure(errors=PRINT_ERRORS)
    try:
        yield
    finally:
        for stream, errors in changed:
            if not stream.closed:
                stream.reconfigure(errors=errors)


def main(argv: list[str] | None = None) -> int:
    with printing_safely():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    previous = warnings.showwarning
    warnings.showwarning = _kit_warnings(args.command)
    try:
        from . import threads

        if not hasattr(args, "threads"):  # the commands that do not compute with torch
            return args.func(args)
        with threads.using(threads.policy_from(args.threads)):
            return args.func(args)
    except (DataError, ConfigError) as e:
        if os.environ.get("SCRNN_DEBUG"):  # the traceback, for a bug report
            raise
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
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":
    sys.exit(main())
