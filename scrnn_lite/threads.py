"""How many torch threads the kit computes with: one policy, chosen where the kit starts
torch (the ``scrnn`` command, a notebook's ``setup()``, a study's worker process).

Why a policy at all: torch's OpenMP threads wait for each other by spinning. When another
process holds one of the cores, a thread spins for a core that is not coming, and every
small operation waits for it: on 2 cores, a training step of SC-RNN beside one other
torch process took over 100x its quiet time with 2 threads, and under 2x with 1.

- ``adaptive`` (the default): as many threads as there are cores free. Free is the
  cores this process may run on less what the other processes used over the last
  second, read from ``/proc/stat`` and re-read about once a second from the kit's loops
  (each training step, each evaluated window batch, each timed call of ``scrnn bench``)
  through :func:`tick`. Quiet, that is every core; beside a busy process, one fewer.
- a number ``N``: exactly N threads, never changed. Given by ``--threads N``, by
  ``SCRNN_THREADS=N``, or by the usual ``OMP_NUM_THREADS=N`` (in that order).

torch's thread count is one setting of the whole process, so the policy is too:
:func:`install` sets it once (:func:`using` for a block), :func:`tick` lets the adaptive
policy follow the machine.

Bit for bit: SC-RNN's sums change in the last bits (about 1e-11 in a gradient) with the
thread count, so a run is reproducible to the bit, and a resumed run equal to an
uninterrupted one, under a fixed count (``--threads N``); the adaptive count follows the
load and gives that up for speed. Every log row of a training records its count.

>>> threads_for(cores=2, others=0.1, current=2)
2
>>> threads_for(cores=2, others=1.0, current=2)
1
>>> threads_for(cores=2, others=0.45, current=1)   # in the band between: stays
1
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field

ENV = "SCRNN_THREADS"
CHECK_EVERY_S = 1.0
# hysteresis: give a core up when others use more than (free - 1) + UP of it, take it
# back when they use less than (free - 1) + DOWN, so that noise does not flip the count
UP, DOWN = 0.6, 0.3


def usable_cores() -> list[int]:
    """The CPUs this process may run on (its affinity), e.g. [0, 1]."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def threads_for(cores: int, others: float, current: int) -> int:
    """Threads for ``cores`` usable cores while other processes keep ``others`` cores
    busy (a float), given ``current`` threads now: every core the others leave free,
    at least one, with a band of hysteresis around each step."""
    up = max(1, min(cores, cores - int(others + 1 - UP)))  # the count if others rise
    down = max(1, min(cores, cores - int(others + 1 - DOWN)))  # ... if they fall
    if current > up:
        return up
    if current < down:
        return down
    return max(1, min(cores, current))


@dataclass
class CpuSample:
    """Busy CPU seconds of some cores (all processes) and of this process, at a time."""

    busy_s: float
    own_s: float
    wall_s: float


def read_sample(cpus: list[int], stat: str = "/proc/stat") -> CpuSample | None:
    """Busy seconds of ``cpus`` from ``/proc/stat`` (user, nice, system, irq, softirq,
    steal), this process's CPU seconds, and the time; None where ``/proc`` is absent."""
    try:
        with open(stat) as f:
            text = f.read()
    except OSError:
        return None
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    wanted = {f"cpu{c}" for c in cpus}
    busy = 0
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] in wanted:
            v = [int(x) for x in parts[1:9]]
            busy += v[0] + v[1] + v[2] + v[5] + v[6] + v[7]  # not idle (3) nor iowait (4)
    return CpuSample(busy / hz, time.process_time(), time.monotonic())


def others_busy(before: CpuSample, after: CpuSample) -> float:
    """Cores the other processes kept busy between two samples (>= 0)."""
    wall = after.wall_s - before.wall_s
    if wall <= 0:
        return 0.0
    others = (after.busy_s - before.busy_s) - (after.own_s - before.own_s)
    return max(0.0, others / wall)


@dataclass
class ThreadPolicy:
    """``fixed`` threads, or None for adaptive; ``source`` says who chose it."""

    fixed: int | None = None
    source: str = "default"
    cores: list[int] = field(default_factory=usable_cores)
    last_others: float | None = None
    _sample: CpuSample | None = None
    _next_check: float = 0.0

    @property
    def name(self) -> str:
        return "adaptive" if self.fixed is None else f"fixed {self.fixed}"

    def describe(self) -> str:
        import torch

        n = torch.get_num_threads()
        if self.fixed is not None:
            return f"{n} torch thread(s), fixed ({self.source})"
        seen = ""
        if self.last_others is not None:
            seen = f"; other processes used {self.last_others:.1f} core(s) at the last check"
        return (f"adaptive: {n} torch thread(s) now, of {len(self.cores)} core(s), fewer "
                f"while other processes keep cores busy{seen}")  # fmt: skip

    def apply(self) -> None:
        import torch

        if self.fixed is not None:
            torch.set_num_threads(self.fixed)
            return
        torch.set_num_threads(len(self.cores))
        self._sample = read_sample(self.cores)
        self._next_check = time.monotonic() + CHECK_EVERY_S

    def tick(self) -> None:
        """Re-read the machine at most once a second and follow it (adaptive only)."""
        if self.fixed is not None or self._sample is None:
            return
        now = time.monotonic()
        if now < self._next_check:
            return
        import torch

        sample = read_sample(self.cores)
        if sample is None:
            return
        self.last_others = others_busy(self._sample, sample)
        self._sample, self._next_check = sample, now + CHECK_EVERY_S
        current = torch.get_num_threads()
        wanted = threads_for(len(self.cores), self.last_others, current)
        if wanted != current:
            torch.set_num_threads(wanted)


def _positive_int(text: str, where: str) -> int:
    from .errors import ConfigError

    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ConfigError(f"{where} = {text!r}: give a number of threads >= 1")
    return n


def policy_from(threads: int | str | None = None, environ=os.environ) -> ThreadPolicy:
    """The policy asked for: ``threads`` (a flag: a number, or "adaptive"), else
    ``SCRNN_THREADS``, else ``OMP_NUM_THREADS``, else adaptive."""
    if threads is not None and str(threads) != "adaptive":
        return ThreadPolicy(_positive_int(str(threads), "--threads"), "--threads")
    if threads is None:
        for var in (ENV, "OMP_NUM_THREADS"):
            value = environ.get(var, "").strip()
            if value and not (var == ENV and value == "adaptive"):
                return ThreadPolicy(_positive_int(value, var), var)
            if value == "adaptive":
                return ThreadPolicy(None, var)
    return ThreadPolicy(None, "--threads" if threads is not None else "default")


_policy: ThreadPolicy | None = None


def install(policy: ThreadPolicy | None = None) -> ThreadPolicy:
    """Make ``policy`` (default: :func:`policy_from` the environment) the process's."""
    global _policy
    _policy = policy if policy is not None else policy_from()
    _policy.apply()
    return _policy


@contextlib.contextmanager
def using(policy: ThreadPolicy):
    """``policy`` for the block, then the policy and torch thread count from before (a
    command run in-process, as the tests and notebooks do, leaves no setting behind)."""
    import torch

    global _policy
    before, count = _policy, torch.get_num_threads()
    try:
        yield install(policy)
    finally:
        _policy = before
        torch.set_num_threads(count)


def installed() -> ThreadPolicy | None:
    return _policy


def tick() -> None:
    """Called from the kit's loops; cheap (a clock read) between the checks."""
    if _policy is not None:
        _policy.tick()
