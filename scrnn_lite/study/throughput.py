"""Training throughput (sequences per second) of a run config on this machine.

The numbers that size a study: the same training steps as ``scrnn train`` (window
sampling, forward, backward, clipping, optimiser step), timed after a warm-up, with no
validation and nothing written. Under ``torchrun --nproc_per_node N`` every process
trains its own batches data-parallel (gloo on the CPU), so the figure is the whole
job's: ``N x batch x steps / seconds``.

    python -m scrnn_lite.study.throughput --data ROOT --model scrnn --batch-size 32
    OMP_NUM_THREADS=1 torchrun --nproc_per_node 2 -m scrnn_lite.study.throughput --data ROOT ...

Each call prints one JSON line (rank 0) with the median over ``--repeats`` timed blocks
of ``--steps`` steps; on a machine shared with other work, repeat the calls and take
medians of those too.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import torch

from ..config import RunConfig, TrainConfig, model_config


def throughput_run(
    model: str, hidden_size: int, batch_size: int, n_future: int, data: str, **model_changes
) -> RunConfig:
    """The run config whose training steps are timed (no validation, no checkpoints)."""
    return RunConfig(
        model_config(model, hidden_size=hidden_size, **model_changes),
        TrainConfig(data=data, batch_size=batch_size, n_future=n_future, device="cpu",
                    validation_subject=None, optimizer="adam", learning_rate=1e-4),
    )  # fmt: skip


def measure(run: RunConfig, steps: int, repeats: int, warmup: int, dataset=None) -> dict:
    """Median sequences per second over ``repeats`` blocks of ``steps`` training steps."""
    from ..train import Trainer

    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(run, folder, progress=False, dataset=dataset)
        try:
            trainer.net.train()
            for _ in range(warmup):
                trainer.train_step()
            seconds = []
            for _ in range(repeats):
                trainer.dist.barrier()
                t0 = time.perf_counter()
                for _ in range(steps):
                    trainer.train_step()
                trainer.dist.barrier()
                seconds.append(time.perf_counter() - t0)
            world = trainer.dist.world_size
            rank = trainer.dist.rank
        finally:
            trainer.close()
    per_block = [world * run.train.batch_size * steps / s for s in seconds]
    return {
        "rank": rank,
        "model": run.model.model,
        "hidden_size": run.model.hidden_size,
        "spatial_weights": run.model.spatial_weights,
        "ablation": run.model.ablation,
        "batch_per_process": run.train.batch_size,
        "processes": world,
        "threads_per_process": torch.get_num_threads(),
        "n_future": run.train.n_future,
        "step_s": statistics.median(seconds) / steps,
        "sequences_per_s": statistics.median(per_block),
        "blocks_sequences_per_s": [round(v, 2) for v in per_block],
        # the machine's 1-minute load average after the timing: other work inflates times
        "load_average": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m scrnn_lite.study.throughput", description=__doc__)
    p.add_argument("--data", required=True, help="dataset root, or 'synthetic'")
    p.add_argument("--model", default="scrnn")
    p.add_argument("--hidden-size", type=int, default=256)
    p.add_argument("--batch-size", type=int, default=32, help="per process")
    p.add_argument("--horizon", type=int, default=10, help="T'")
    p.add_argument("--steps", type=int, default=10, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=3, help="timed blocks")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="model keys, e.g. --set spatial_weights=left3x3")  # fmt: skip
    args = p.parse_args(argv)
    from ..cli import _parse_value

    changes = dict(item.split("=", 1) for item in args.set)
    changes = {k: _parse_value(v) for k, v in changes.items()}
    run = throughput_run(args.model, args.hidden_size, args.batch_size, args.horizon, args.data,
                         **changes)  # fmt: skip
    result = measure(run, args.steps, args.repeats, args.warmup)
    if result["rank"] == 0:
        print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
