"""``scrnn demo``: the kit's main job on a fresh machine, no data needed.

Generates seeded synthetic motion, trains SC-RNN and Res-GRU briefly on the CPU (the
"workshop" size: hidden 256, T = 50, T' = 10), scores both with the protocol beside
zero-velocity and damped velocity (the two bars a model must clear to have learned the
motion's dynamics) on the synthetic test subject 5, prints the table in the paper's layout,
and writes to the output folder:

- ``results.md`` / ``results.json``: the table and the numbers;
- ``errors.png``: error against prediction time, the three predictors;
- ``attention.png``: SC-RNN's skeleton and joint attention and its gate on a walking window;
- ``walking.gif``: observed, ground-truth and predicted skeletons side by side (Fig. 5);
- ``runs/scrnn``, ``runs/resgru``: the two run folders (checkpoints, logs, loss curves).

Three departures from the reading notes' defaults make a few hundred CPU steps enough to
learn something; all three are config switches:

- Adam (lr 1e-3) instead of the paper's SGD;
- residual prediction for SC-RNN (``residual = True``: each frame is the previous one
  plus the model's output, as in Res-GRU), so training starts from zero velocity instead
  of from poses near the mean;
- the MSE objective alone: on this synthetic motion the weighted gram term (Eq. 23) of a
  zero-velocity prediction is about 4 times the MSE at the default lambda = 0.01, and in
  400 steps it pulls the model away from the frames themselves (``scrnn train`` keeps
  the paper's objective, "mse+wgram", by default).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from data_tools import protocol
from data_tools.dataset import synthetic_dataset

from .checkpoint import LAST
from .config import RunConfig, TrainConfig, model_config
from .errors import ConfigError
from .evaluate import (
    damped_velocity_predictor,
    evaluate,
    load_run,
    results_json,
    zero_velocity_predictor,
)
from .outputs import atomic_output, check_output_folder, write_text

DEMO_HIDDEN = 256
DEMO_ITERATIONS = 400
TEST_SUBJECT = 5


def demo_runs(iterations: int, seed: int) -> dict[str, RunConfig]:
    train = TrainConfig(
        data="synthetic", synthetic_seed=seed, seed=seed, n_future=10, iterations=iterations,
        optimizer="adam", learning_rate=1e-3, lr_decay_every=max(1, iterations // 2),
        objective="mse",
        validate_every=max(1, iterations // 4), checkpoint_every=max(1, iterations // 4),
        log_every=10,
    )  # fmt: skip
    return {
        "SC-RNN": RunConfig(model_config("scrnn", hidden_size=DEMO_HIDDEN, residual=True), train),
        "Res-GRU": RunConfig(model_config("resgru", hidden_size=DEMO_HIDDEN), train),
    }


def save_figure(fig, path: Path, **kwargs) -> None:
    """``fig.savefig`` as PNG through an atomic write."""
    with atomic_output(path, "--out") as tmp:
        fig.savefig(tmp, format="png", dpi=100, **kwargs)


# how a verdict names each metric: (what, unit, decimals)
_VERDICT_METRICS = {"euler": ("Euler error", "rad", 3), "mpjpe_mm": ("MPJPE", "mm", 1)}


def verdict(results: dict) -> str:
    """Who wins at each horizon on the average over every action: SC-RNN against each
    baseline, in one line per baseline, with the margins.

    ``results``: row name -> :class:`~data_tools.protocol.ProtocolResult` of one metric,
    all on the same windows, one of them named "SC-RNN". The first line names the
    metric, the subject and the number of windows the results hold."""
    first = results["SC-RNN"]
    sc = first.average
    n_actions = len(first.actions)
    what, unit, digits = _VERDICT_METRICS[first.metric]
    n_windows = protocol.WINDOW_SETS[first.windows]
    lines = [
        f"SC-RNN against the baselines, mean {what} over the {n_actions} actions ({unit}, "
        f"lower is better; subject {first.subject}, {n_windows} windows each):"
    ]
    for name, result in results.items():
        if name == "SC-RNN":
            continue
        other = result.average
        wins = [ms for ms in sc if sc[ms] < other[ms]]
        cells = ", ".join(f"{ms} ms {sc[ms]:.{digits}f} vs {other[ms]:.{digits}f}" for ms in sc)
        summary = ("better at every horizon" if len(wins) == len(sc) else
                   "worse at every horizon" if not wins else
                   f"better at {', '.join(map(str, wins))} ms only")  # fmt: skip
        lines.append(f"- against {name}: {summary} ({cells})")
    return "\n".join(lines)


def train_demo_run(run: RunConfig, run_dir: Path, progress: bool, data, say) -> None:
    """The demo's runs are its own: run again, it continues an interrupted run from its
    last checkpoint (a finished one costs nothing), and starts afresh over a run of
    another config (``--iterations``, ``--seed``)."""
    from .train import train

    if (run_dir / LAST).is_file():
        try:
            train(run, run_dir, resume=True, progress=progress, dataset=data)
            return
        except ConfigError as e:
            say(f"{run_dir} holds a run of another config ({e}); it starts afresh")
    train(run, run_dir, progress=progress, dataset=data, overwrite=True)


def run_demo(out: Path, iterations: int | None = None, seed: int = 0, progress: bool = True):
    """Run the demo into ``out``; returns the Euler results by predictor name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .viz import (
        animate_prediction,
        plot_error_curves,
        plot_gamma,
        plot_joint_attention,
        plot_skeleton_attention,
    )

    out = check_output_folder(out, "--out")  # before minutes of training, not after
    out.mkdir(parents=True, exist_ok=True)
    iterations = iterations or DEMO_ITERATIONS
    t0 = time.perf_counter()
    say = print if progress else (lambda *a, **k: None)
    data = synthetic_dataset(seed)
    say(f"synthetic motion: subjects {data.subjects}, actions {data.actions()} (seed {seed})")
    windows = protocol.load_windows(data, TEST_SUBJECT)
    hz = protocol.SHORT_TERM_MS
    # the two bars a trained model has to clear: standing still, and moving on as it was
    results = {
        name: evaluate(predictor, data, horizons_ms=hz, name=name, protocol_windows=windows)
        for name, predictor in (("zero-velocity", zero_velocity_predictor()),
                                ("damped velocity", damped_velocity_predictor()))
    }  # fmt: skip
    predictors = {}
    for name, run in demo_runs(iterations, seed).items():
        say(
            f"\ntraining {name} for {iterations} steps (hidden {DEMO_HIDDEN}, batch "
            f"{run.train.batch_size}, T {run.model.n_observed}, T' {run.train.n_future})"
        )
        run_dir = out / "runs" / run.model.model
        train_demo_run(run, run_dir, progress, data, say)
        predictors[name] = load_run(run_dir).predictor()
        results[name] = evaluate(predictors[name], data, horizons_ms=hz, name=name,
                                 protocol_windows=windows)  # fmt: skip

    euler = {name: r["euler"] for name, r in results.items()}
    table = protocol.results_table(euler)
    mpjpe = protocol.results_table({name: r["mpjpe_mm"] for name, r in results.items()}, 1)
    say("\n" + table + "\n\n" + mpjpe)
    write_text(out / "results.md", table + "\n\n" + mpjpe + "\n", "--out")
    write_text(out / "results.json",
               json.dumps({name: results_json(r) for name, r in results.items()}, indent=1),
               "--out")  # fmt: skip

    ax = plot_error_curves(euler)
    save_figure(ax.figure, out / "errors.png", bbox_inches="tight")
    plt.close(ax.figure)

    walking = windows.actions["walking"]
    scrnn = predictors["SC-RNN"]
    _, records = scrnn.predict(walking.observed[:1], 10, return_attention=True)
    rec = records[0]
    fig, axes = plt.subplots(1, 3, figsize=(20, 5.5), layout="constrained")
    plot_skeleton_attention(rec.alpha_skel[0].numpy(), ax=axes[0])
    plot_joint_attention(rec.alpha_joint[0].mean(0).numpy(), ax=axes[1])
    plot_gamma(rec.gamma[0].numpy(), ax=axes[2])
    axes[1].set_title("joint attention (mean over the 10 steps)")
    save_figure(fig, out / "attention.png")
    plt.close(fig)

    obs, fut = walking.observed[0], walking.future[0, :25]
    preds = {name: p(obs[None], 25)[0] for name, p in
             [("zero-velocity", zero_velocity_predictor()), *predictors.items()]}  # fmt: skip
    with atomic_output(out / "walking.gif", "--out", suffix=".gif") as tmp:
        animate_prediction(obs, fut, preds, path=tmp, fmt="gif", every=2)

    say("\n" + verdict(euler))
    say(
        f"wrote {out}/: results.md, results.json, errors.png, attention.png, walking.gif, "
        f"runs/ ({time.perf_counter() - t0:.0f} s)"
    )
    return euler
