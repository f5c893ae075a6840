"""The thread policy: the decision from the load, where the policy comes from, the reading
of /proc/stat, and that the adaptive policy follows a busy machine."""

import subprocess
import sys
import time

import pytest
import torch

from scrnn_lite import threads
from scrnn_lite.bench import busy_processes
from scrnn_lite.errors import ConfigError


@pytest.fixture(autouse=True)
def _keep_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)
    threads._policy = None


@pytest.mark.parametrize(
    "cores, others, current, expected",
    [
        (2, 0.0, 2, 2),  # quiet: every core
        (2, 0.1, 1, 2),  # quiet again: the core is taken back
        (2, 1.0, 2, 1),  # one core busy elsewhere: one thread
        (2, 3.0, 2, 1),  # more load than cores: never below one
        (2, 0.45, 1, 1),  # inside the band: no flip either way
        (2, 0.45, 2, 2),
        (2, 0.65, 2, 1),  # just above the band's top
        (2, 0.25, 1, 2),  # just below its bottom
        (8, 2.0, 8, 6),
        (8, 2.0, 5, 6),
        (1, 0.0, 1, 1),
    ],
)
def test_threads_for(cores, others, current, expected):
    assert threads.threads_for(cores, others, current) == expected


def test_others_busy_subtracts_own_time():
    before = threads.CpuSample(busy_s=10.0, own_s=1.0, wall_s=100.0)
    after = threads.CpuSample(busy_s=13.0, own_s=2.0, wall_s=102.0)
    # 3 busy seconds over 2 s, 1 of them ours: the others used 1 core
    assert threads.others_busy(before, after) == pytest.approx(1.0)
    assert threads.others_busy(after, after) == 0.0
    # our own time may run ahead of the kernel's ticks: never negative
    assert threads.others_busy(before, threads.CpuSample(10.0, 1.5, 101.0)) == 0.0


def test_read_sample_sums_only_our_cpus(tmp_path):
    stat = tmp_path / "stat"
    #               user nice system idle iowait irq softirq steal
    stat.write_text(
        "cpu  900 0 0 900 0 0 0 0 0 0\n"
        "cpu0 100 10 20 500 7 1 2 3 0 0\n"
        "cpu1 50 0 0 400 0 0 0 0 0 0\n"
        "cpu2 999 0 0 0 0 0 0 0 0 0\n"
    )
    hz = __import__("os").sysconf("SC_CLK_TCK")
    s = threads.read_sample([0, 1], str(stat))
    assert s.busy_s == pytest.approx((100 + 10 + 20 + 1 + 2 + 3 + 50) / hz)
    assert threads.read_sample([0], str(tmp_path / "absent")) is None


def test_policy_precedence():
    env = {"SCRNN_THREADS": "3", "OMP_NUM_THREADS": "2"}
    assert threads.policy_from(1, env).fixed == 1
    assert threads.policy_from("adaptive", env).fixed is None
    assert (threads.policy_from(None, env).fixed, threads.policy_from(None, env).source) == (
        3,
        "SCRNN_THREADS",
    )
    assert threads.policy_from(None, {"OMP_NUM_THREADS": "2"}).fixed == 2
    assert (
        threads.policy_from(None, {"SCRNN_THREADS": "adaptive", "OMP_NUM_THREADS": "2"}).fixed
        is None
    )
    assert threads.policy_from(None, {}).fixed is None


@pytest.mark.parametrize("bad, where", [("0", "--threads"), ("two", "--threads")])
def test_bad_thread_counts_name_their_source(bad, where):
    with pytest.raises(ConfigError, match=where):
        threads.policy_from(bad, {})
    with pytest.raises(ConfigError, match="SCRNN_THREADS"):
        threads.policy_from(None, {"SCRNN_THREADS": bad})


def test_fixed_policy_sets_and_keeps_the_count():
    p = threads.install(threads.ThreadPolicy(1, "test"))
    assert torch.get_num_threads() == 1
    p.tick()
    assert torch.get_num_threads() == 1
    assert "fixed" in p.describe()


def test_adaptive_policy_follows_the_load(monkeypatch):
    """A sample a second old against a /proc/stat in which the other processes used one
    core of two: the policy gives one up; a quiet second later it takes it back."""
    monkeypatch.setattr(threads, "read_sample", lambda cpus: threads.CpuSample(*state))
    p = threads.ThreadPolicy(None, "test", cores=[0, 1])
    state = (0.0, time.process_time(), time.monotonic())
    p.apply()
    assert torch.get_num_threads() == 2
    now = time.monotonic()
    p._sample = threads.CpuSample(0.0, time.process_time(), now - 1.0)
    p._next_check = 0.0
    state = (1.0, time.process_time(), now)  # 1 busy second, none of it ours
    p.tick()
    assert torch.get_num_threads() == 1 and p.last_others == pytest.approx(1.0, abs=0.05)
    p._sample, p._next_check = threads.CpuSample(1.0, time.process_time(), now - 1.0), 0.0
    state = (1.0, time.process_time(), now)  # nothing busy since
    p.tick()
    assert torch.get_num_threads() == 2


def test_busy_processes_run_during_the_block_only():
    with busy_processes(1):
        out = subprocess.run(["pgrep", "-f", 'print\\("ready"'], capture_output=True, text=True)
        pids = out.stdout.split()
        assert pids, "the busy process is not running"
    time.sleep(0.2)
    out = subprocess.run(["pgrep", "-f", 'print\\("ready"'], capture_output=True, text=True)
    assert not set(out.stdout.split()) & set(pids)


def test_cli_threads_flag_holds_for_the_command_only():
    """``--threads 1`` is the policy while the command runs; afterwards the process has
    its own setting back (a command run in-process leaves nothing behind)."""
    code = (
        "import torch; from scrnn_lite import cli, threads; torch.set_num_threads(2);"
        "cli.cmd_bench = lambda a: print(torch.get_num_threads(), threads.installed().name) or 0;"
        "cli.main(['bench', '--threads', '1']);"
        "print(torch.get_num_threads(), threads.installed())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**__import__("os").environ, "SCRNN_THREADS": ""})  # fmt: skip
    assert out.stdout.split() == ["1", "fixed", "1", "2", "None"], out.stdout + out.stderr
