"""``scrnn bench`` on tiny stand-ins for its two configs: the report has the figures the
JSON promises, measured (positive, consistent), never asserted against a time."""

import json
import statistics

import pytest

from scrnn_lite import bench


@pytest.fixture
def tiny_configs(monkeypatch):
    monkeypatch.setitem(bench.BENCH_CONFIGS, "paper", bench.BenchConfig("paper", 16, 4, 8, 3))
    monkeypatch.setitem(bench.BENCH_CONFIGS, "workshop", bench.BenchConfig("workshop", 8, 4, 8, 2))
    literal = bench.BenchConfig("workshop-left3x3", 8, 4, 8, 2, spatial_weights="left3x3")
    monkeypatch.setitem(bench.BENCH_CONFIGS, "workshop-left3x3", literal)
    monkeypatch.setattr(bench, "LATENCY_FRAMES", 3)


def test_bench_report_has_the_promised_figures(tiny_configs, tmp_path):
    lines = []
    path = tmp_path / "bench.json"
    report = bench.run_bench(json_path=path, repeats=2, log=lines.append)
    assert json.loads(path.read_text()) == json.loads(json.dumps(report))
    for key in ("speedup", "latency_ms", "vs_resgru", "latency_ms_workshop", "vs_resgru_workshop"):
        assert report[key] > 0, key
    paper = report["configs"]["paper"]
    pairs = zip(paper["scrnn"]["train_step_times_s"], paper["resgru"]["train_step_times_s"])
    assert report["vs_resgru"] == statistics.median(a / b for a, b in pairs)
    assert report["speedup"] == paper["reference"]["train_step_s"] / paper["scrnn"]["train_step_s"]
    assert "reference" not in report["configs"]["workshop"]  # the reference runs on "paper" only
    assert paper["scrnn"]["train_step_gflop"] > paper["resgru"]["train_step_gflop"] > 0
    assert paper["flop_ratio"] == (
        paper["scrnn"]["train_step_gflop"] / paper["resgru"]["train_step_gflop"]
    )
    assert paper["matmul_gflops"] > 0
    assert paper["scrnn"]["parameters"] > paper["resgru"]["parameters"] > 0
    # the literal reading computes only the spatial GRU's last column: less work per step
    literal, flat = report["configs"]["workshop-left3x3"], report["configs"]["workshop"]
    assert literal["scrnn"]["train_step_gflop"] < flat["scrnn"]["train_step_gflop"]
    assert literal["resgru"]["train_step_gflop"] == flat["resgru"]["train_step_gflop"]
    env = report["environment"]
    assert env["device"] == "cpu" and env["threads"] >= 1 and env["torch"]
    assert env["native_walk"].startswith(("on:", "off:"))
    assert env["native_training_walk"].startswith(("on:", "off:"))
    assert any("SC-RNN / Res-GRU" in line for line in lines)


def test_flop_count_of_a_known_matmul():
    import torch

    a, w = torch.randn(4, 5), torch.randn(5, 6, requires_grad=True)
    # forward 2*4*5*6; backward: only the weight needs a gradient, another 2*4*5*6
    assert bench.count_flops(lambda: (a @ w).sum().backward()) == 2 * (2 * 4 * 5 * 6)


def test_flops_of_an_scrnn_step_count_the_c_walks_products(monkeypatch):
    """The C training walk's products are no PyTorch operators: counted on the PyTorch walk,
    which does the same products, whether or not the C walk is switched on."""
    import os

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from scrnn_lite.config import model_config
    from scrnn_lite.fast import native_train
    from scrnn_lite.registry import build_model

    cfg = bench.BenchConfig("tiny", 8, 4, 8, 2)
    torch.manual_seed(0)
    model = build_model(model_config("scrnn", hidden_size=8, n_observed=8)).train()
    step = bench.training_step_fn(model, bench.make_batch(cfg, 4, "cpu"), cfg)
    monkeypatch.delenv("SCRNN_NATIVE", raising=False)
    counted = bench.count_flops(step)
    assert "SCRNN_NATIVE" not in os.environ  # put back as it was
    monkeypatch.setenv("SCRNN_NATIVE", "off")
    assert bench.count_flops(step) == counted
    assert os.environ["SCRNN_NATIVE"] == "off"
    monkeypatch.delenv("SCRNN_NATIVE")
    if native_train.status().startswith("on"):
        with FlopCounterMode(display=False) as plain:
            step()
        assert plain.get_total_flops() < counted  # what the count would miss


def test_unknown_config_is_named():
    from scrnn_lite.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown config 'laptop'.*paper, workshop"):
        bench.run_bench(configs=["paper", "laptop"], log=lambda _: None)


def test_gpu_throughput_doubles_the_batch_until_memory_runs_out(monkeypatch):
    """The GPU figures' logic, on the CPU: a batch above 16 is made to run out of memory."""
    import torch

    from scrnn_lite.config import model_config
    from scrnn_lite.registry import build_model

    real = bench.make_batch

    def make_batch(cfg, batch, device, seed=0):
        if batch > 16:
            raise torch.OutOfMemoryError("CUDA out of memory (simulated)")
        return real(cfg, batch, device, seed)

    monkeypatch.setattr(bench, "make_batch", make_batch)
    monkeypatch.setattr(torch.cuda, "empty_cache", lambda: None)
    cfg = bench.BenchConfig("tiny", 8, 4, 8, 2)
    model = build_model(model_config("scrnn", hidden_size=8, n_observed=8))
    res = bench.gpu_throughput(model, cfg, torch.device("cpu"))
    assert res["largest_batch"] == 16
    assert list(res["by_batch"]) == ["4", "8", "16"]
    assert res["steps_per_s_batch32"] == res["by_batch"]["4"]["steps_per_s"]  # cfg's batch
    for batch, row in res["by_batch"].items():
        assert row["sequences_per_s"] == pytest.approx(int(batch) * row["steps_per_s"])
