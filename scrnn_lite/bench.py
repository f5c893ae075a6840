"""``scrnn bench``: how fast SC-RNN trains and predicts, beside the Res-GRU it extends.

For each named config it measures, in one run on the machine it runs on:

- the training step (forward, backward, SGD step; median over repeats after a warm-up)
  of SC-RNN and of Res-GRU at the same hidden size, batch and lengths, and their ratio;
- the latency of predicting one sequence 1 s (25 frames) ahead, median, for both;
- for ``paper``: the same training step of the readable reference model (same weights),
  and the fast model's speed-up over it;
- the FLOPs of one SC-RNN training step (``torch.utils.flop_counter``) and the achieved
  GFLOP/s, beside a plain matmul of the recurrent core's shape (the hardware's pace);
- on a GPU: steps per second at batch 32 and at the largest batch that fits.

Configs: ``paper`` (hidden 1024, batch 32, T = 50, T' = 25, 17 joints, traveling order,
the reading notes' defaults), ``workshop`` (hidden 256, batch 32, T = 50, T' = 10) and
``workshop-left3x3`` (the same under the literal ``spatial_weights = "left3x3"`` reading,
where only the spatial GRU's last column is computed: the difference from ``workshop`` is
what the default "flatten" spatial GRU costs).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from unittest import mock

import numpy as np
import torch

from . import __version__, threads
from .config import model_config
from .errors import ConfigError
from .fast import native, native_train
from .outputs import check_output_path, write_text
from .registry import build_model

LATENCY_FRAMES = 25  # 1 s at 25 Hz

# what each --busy process does, the same in every run: small torch operations with
# torch's own default threads (a second notebook kernel or training would), not the kit's
# policy, so that the load is the one users meet
BUSY_LOOP = """
import sys, torch
torch.manual_seed(0)
a, w = torch.randn(32, 256), torch.randn(256, 768)
(a @ w).tanh_()
print("ready", flush=True)
while True:
    for _ in range(100):
        (a @ w).tanh_().sum()
"""


@dataclass(frozen=True)
class BenchConfig:
    name: str
    hidden_size: int
    batch_size: int
    n_observed: int
    n_future: int
    joint_order: str = "traveling"
    spatial_weights: str = "flatten"  # the reading of the spatial GRU's products (item 8)


BENCH_CONFIGS = {
    "paper": BenchConfig("paper", 1024, 32, 50, 25),
    "workshop": BenchConfig("workshop", 256, 32, 50, 10),
    # the literal reading, where only the last column of the spatial GRU reaches the
    # output: what the spatial GRU costs is the difference from "workshop"
    "workshop-left3x3": BenchConfig("workshop-left3x3", 256, 32, 50, 10, spatial_weights="left3x3"),
}
DEFAULT_CONFIGS = ("workshop", "workshop-left3x3", "paper")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn: Callable[[], None], repeats: int, warmup: int, device) -> tuple[float, list]:
    """Median wall time of ``fn`` (seconds) after ``warmup`` calls, and all the times."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        threads.tick()
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def paired_times(fns: dict, repeats: int, warmup: int, device) -> dict[str, list[float]]:
    """Wall times of several closures run in turn, ``repeats`` rounds after ``warmup``."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            threads.tick()
            _sync(device)
            t0 = time.perf_counter()
            fn()
            _sync(device)
            times[name].append(time.perf_counter() - t0)
    return times


def median_ratio(a: list[float], b: list[float]) -> float:
    """Median of the pairwise ratios a_i / b_i."""
    return statistics.median(x / y for x, y in zip(a, b))


def make_batch(cfg: BenchConfig, batch: int, device, seed: int = 0) -> torch.Tensor:
    """Smooth random normalised frames [B, T + T', 99] (the step time does not depend on
    the values, but smooth inputs keep the attention softmaxes away from edge cases)."""
    g = torch.Generator().manual_seed(seed)
    steps = torch.randn(batch, cfg.n_observed + cfg.n_future, 99, generator=g) * 0.1
    return steps.cumsum(1).to(device)


def training_step_fn(model, batch, cfg: BenchConfig, forward=None):
    """A closure doing one SGD training step (MSE on the model's loss dims)."""
    opt = torch.optim.SGD(model.parameters(), lr=1e-5, momentum=0.9)
    observed, future = batch[:, : cfg.n_observed], batch[:, cfg.n_observed :]
    cols = model.mapping.loss_columns
    fwd = forward or (lambda x, n: model(x, n))

    def step():
        opt.zero_grad(set_to_none=True)
        pred = fwd(observed, cfg.n_future)
        loss = ((pred[..., cols] - future[..., cols]) ** 2).mean()
        loss.backward()
        opt.step()

    return step


def latency_fn(model, cfg: BenchConfig, device):
    x = make_batch(cfg, 1, device)[:, : cfg.n_observed]

    @torch.inference_mode()
    def predict():
        model(x, LATENCY_FRAMES)

    return predict


def count_flops(step: Callable[[], None]) -> int:
    """The FLOPs of one call of ``step``, counted by PyTorch's operators. The C walk's
    products (:mod:`scrnn_lite.fast.native_train`) are not PyTorch operators, so the count
    runs the PyTorch walk, which does the same products."""
    from torch.utils.flop_counter import FlopCounterMode

    with mock.patch.dict(os.environ, {"SCRNN_NATIVE": "off"}):
        with FlopCounterMode(display=False) as counter:
            step()
    return int(counter.get_total_flops())


def matmul_gflops(batch: int, hidden: int, device, repeats: int = 20) -> float:
    """Achieved GFLOP/s of ``[B, H] @ [H, 3H]``: the GRU core's matmul, alone."""
    a = torch.randn(batch, hidden, device=device)
    w = torch.randn(hidden, 3 * hidden, device=device)
    n_inner = 50

    def fn():
        for _ in range(n_inner):
            a @ w

    t, _ = median_time(fn, repeats, 3, device)
    return 2 * batch * hidden * 3 * hidden * n_inner / t / 1e9


def busy_summary(quiet: dict, loaded: dict) -> str:
    """The busy figures as multiples of the quiet ones."""
    parts = []
    for name, label in (("scrnn", "SC-RNN"), ("resgru", "Res-GRU")):
        step = loaded[name]["train_step_s"] / quiet[name]["train_step_s"]
        lat = loaded[name]["latency_ms"] / quiet[name]["latency_ms"]
        parts.append(f"{label} train step {step:.2f}x, latency {lat:.2f}x")
    return "busy / quiet: " + "; ".join(parts)


def bench_config(cfg: BenchConfig, device, repeats: int, with_reference: bool, log,
                 flops: bool = True) -> dict:  # fmt: skip
    torch.manual_seed(0)
    models = {
        "scrnn": build_model(model_config("scrnn", hidden_size=cfg.hidden_size,
                                          n_observed=cfg.n_observed,
                                          joint_order=cfg.joint_order,
                                          spatial_weights=cfg.spatial_weights)).to(device),
        "resgru": build_model(model_config("resgru", hidden_size=cfg.hidden_size,
                                           n_observed=cfg.n_observed)).to(device),
    }  # fmt: skip
    batch = make_batch(cfg, cfg.batch_size, device)
    out: dict = {"config": cfg.__dict__}
    # SC-RNN and Res-GRU in turn (A B A B ...): a drift of the machine's speed hits both,
    # and the ratio is the median of the per-pair ratios
    for m in models.values():
        m.train()
    steps = {name: training_step_fn(m, batch, cfg) for name, m in models.items()}
    train_times = paired_times(steps, repeats, 2, device)
    for m in models.values():
        m.eval()
    lats = {name: latency_fn(m, cfg, device) for name, m in models.items()}
    lat_times = paired_times(lats, max(repeats, 10), 3, device)
    for name, model in models.items():
        t, lat = statistics.median(train_times[name]), statistics.median(lat_times[name])
        out[name] = {
            "train_step_s": t,
            "train_step_times_s": train_times[name],
            "latency_ms": lat * 1e3,
            "parameters": sum(p.numel() for p in model.parameters()),
        }
        log(f"  {name:7s} train step {t * 1e3:8.1f} ms   latency (1 s ahead) {lat * 1e3:6.1f} ms")
    out["vs_resgru"] = median_ratio(train_times["scrnn"], train_times["resgru"])
    out["latency_vs_resgru"] = median_ratio(lat_times["scrnn"], lat_times["resgru"])
    out["threads"] = torch.get_num_threads()  # at the end of the timing (adaptive: may change)
    if not flops:
        log(f"  SC-RNN / Res-GRU: train step {out['vs_resgru']:.2f}x, {out['threads']} "
            "thread(s) at the end")  # fmt: skip
        return out
    for name, model in models.items():
        model.train()
        gflop = count_flops(training_step_fn(model, batch, cfg)) / 1e9
        out[name]["train_step_gflop"] = gflop
        out[name]["achieved_gflops"] = gflop / out[name]["train_step_s"]
    flops = out["scrnn"]["train_step_gflop"] * 1e9
    # the ratio of the work itself: the floor of vs_resgru at equal efficiency
    out["flop_ratio"] = out["scrnn"]["train_step_gflop"] / out["resgru"]["train_step_gflop"]
    out["matmul_gflops"] = matmul_gflops(cfg.batch_size, cfg.hidden_size, device)
    log(f"  SC-RNN / Res-GRU: train step {out['vs_resgru']:.2f}x, latency "
        f"{out['latency_vs_resgru']:.2f}x; FLOPs per step {flops / 1e9:.1f} vs "
        f"{out['resgru']['train_step_gflop']:.1f} GFLOP ({out['flop_ratio']:.2f}x), achieved "
        f"{out['scrnn']['achieved_gflops']:.1f} vs {out['resgru']['achieved_gflops']:.1f} "
        f"GFLOP/s (plain [B,H]x[H,3H] matmul: {out['matmul_gflops']:.1f} GFLOP/s)")  # fmt: skip
    if with_reference:
        reference = build_model(models["scrnn"].config, fast=False).to(device)
        reference.load_state_dict(models["scrnn"].state_dict())
        reference.train()
        t, _ = median_time(training_step_fn(reference, batch, cfg), 1, 0, device)
        out["reference"] = {"train_step_s": t}
        out["speedup"] = t / out["scrnn"]["train_step_s"]
        log(f"  reference train step {t * 1e3:8.1f} ms   speed-up of the fast model: "
            f"{out['speedup']:.1f}x")  # fmt: skip
    if device.type == "cuda":
        out["gpu"] = gpu_throughput(models["scrnn"], cfg, device)
    return out


def gpu_throughput(model, cfg: BenchConfig, device) -> dict:
    """Training steps per second at batch 32 and at the largest batch that fits."""
    res = {}
    batch = cfg.batch_size
    largest = None
    while batch <= 65536:
        try:
            step = training_step_fn(model, make_batch(cfg, batch, device), cfg)
            t, _ = median_time(step, 3, 1, device)
            res[str(batch)] = {"steps_per_s": 1 / t, "sequences_per_s": batch / t}
            largest = batch
            batch *= 2
        except torch.OutOfMemoryError:
            torch.cuda.empty_cache()
            break
    return {
        "by_batch": res,
        "largest_batch": largest,
        "steps_per_s_batch32": res.get(str(cfg.batch_size), {}).get("steps_per_s"),
    }


@contextlib.contextmanager
def busy_processes(n: int):
    """``n`` other processes doing small torch operations (:data:`BUSY_LOOP`) for the
    duration of the block; each has started computing before the block begins."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "SCRNN_THREADS")}  # fmt: skip
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
             for _ in range(n)]  # fmt: skip
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("a --busy process did not start (torch failed to import?)")
        time.sleep(threads.CHECK_EVERY_S * 1.5)  # the policy sees the load before timing
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def environment(device) -> dict:
    env = {
        "library_version": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "device": str(device),
        "threads": torch.get_num_threads(),
        "native_walk": native.status(),  # the C walk used when predicting (scrnn_lite.fast.native)
        # and when training (.native_train), the encoder too (.native_encoder)
        "native_training_walk": native_train.status(),
    }
    if device.type == "cuda":
        env["gpu"] = torch.cuda.get_device_name(device)
    return env


def run_bench(
    json_path: str | None = None,
    device: str = "cpu",
    configs=None,
    repeats: int = 5,
    log=print,
    busy: int = 0,
) -> dict:
    """Run the benchmark, print it, and (optionally) write the JSON. ``configs``: names
    of :data:`BENCH_CONFIGS` (default :data:`DEFAULT_CONFIGS`). ``busy``: time each
    config a second time beside that many busy torch processes (:func:`busy_processes`)
    and print both figures."""
    if busy < 0:
        raise ConfigError(f"--busy {busy}: give a number of busy processes >= 0")
    configs = DEFAULT_CONFIGS if configs is None else tuple(configs)
    unknown = [name for name in configs if name not in BENCH_CONFIGS]
    if unknown:
        raise ConfigError(
            f"--configs: unknown config {unknown[0]!r}; known: {', '.join(BENCH_CONFIGS)}"
        )
    from .train import resolve_device

    if json_path:  # before the minutes of timing, not after
        check_output_path(json_path, "--json")
    dev = resolve_device(device)
    env = environment(dev)
    log("scrnn bench: " + ", ".join(f"{k} {v}" for k, v in env.items()))
    report: dict = {"environment": env, "configs": {}}
    for name in configs:
        cfg = BENCH_CONFIGS[name]
        log(f"{name}: hidden {cfg.hidden_size}, batch {cfg.batch_size}, T {cfg.n_observed}, "
            f"T' {cfg.n_future}, {cfg.joint_order} order, "
            f"{cfg.spatial_weights!r} spatial GRU")  # fmt: skip
        report["configs"][name] = bench_config(cfg, dev, repeats, name == "paper", log)
        if busy:
            log(f"{name}, beside {busy} busy torch process(es):")
            with busy_processes(busy):
                loaded = bench_config(cfg, dev, repeats, False, log, flops=False)
            report["configs"][name]["busy"] = {"processes": busy, **loaded}
            log("  " + busy_summary(report["configs"][name], loaded))
    paper, workshop = report["configs"].get("paper"), report["configs"].get("workshop")
    if paper:
        report["speedup"] = paper.get("speedup")
        report["latency_ms"] = paper["scrnn"]["latency_ms"]
        report["vs_resgru"] = paper["vs_resgru"]
    if workshop:
        report["latency_ms_workshop"] = workshop["scrnn"]["latency_ms"]
        report["vs_resgru_workshop"] = workshop["vs_resgru"]
    if json_path:
        write_text(json_path, json.dumps(report, indent=1), "--json")
        log(f"wrote {json_path}")
    return report
