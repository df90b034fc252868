"""Where and how wide the computation runs: the device (`--device`), intra-op CPU threads (`--threads`), the CPU
settings training needs, and the torchrun process group. Commands resolve these here.

The thread rule is measured (benchmarks/bench_threads.py): where other work holds the cores, torch's default of
one thread per core stalls, each step waiting at a barrier for a thread that is not running. On the 2-core machine
with a load average of 5-6, 2 threads gave 0.32x the training throughput of 1 thread (0.22x beside one more busy
process; issue #17 saw 4 vs 48-144 samples/s), and 0.30x at inference. On an idle 2-core machine 2 threads train
1.19-1.60x faster than one (by machine), which a training takes through `ThreadGovernor`. Still to measure: how
far threads keep paying on an idle many-core machine (the rule takes every free core).
"""
from __future__ import annotations

import ctypes
import os
import time

import torch
from torch import distributed as dist

from dlord.formats.errors import FormatError
from dlord.formats.workers import free_cores, load_average, usable_cores

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(choice: str) -> torch.device:
    """"auto" (CUDA when present, else CPU), "cpu" or "cuda" (this torchrun rank's GPU, LOCAL_RANK); a one-line
    error when CUDA is asked for and missing."""
    if choice == "auto":
        choice = "cuda" if torch.cuda.is_available() else "cpu"
    if choice == "cuda":
        if not torch.cuda.is_available():
            raise FormatError(None, "--device cuda: no CUDA device is available")
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    if choice != "cpu":
        raise FormatError(None, f"--device {choice!r}: choose auto, cpu or cuda")
    return torch.device("cpu")


def auto_threads(cores: int, load: float, processes: int = 1) -> int:
    """The intra-op thread count "auto" picks for one of `processes` local processes (torchrun ranks).

    One thread when the machine has 2 cores or fewer, or when the 1-minute load average says other work holds all
    but one core: there more threads cost up to 3-5x (module docstring). Otherwise the cores the load leaves free,
    shared among the local processes."""
    if cores <= 2:
        return 1
    return max(1, free_cores(cores, load) // max(1, processes))


OTHERS_BUSY = 0.5  # cores of CPU time other processes used since the governor's last look, above which it takes one
LOOK_EVERY = 1.0  # seconds at least between two looks (/proc/stat counts in 10 ms ticks; a tiny epoch is shorter)


class ThreadGovernor:
    """--threads auto for a training on a machine of 2 cores or fewer: every core while nothing else ran since its
    last look, one thread while something did, looked at once an epoch (`update`). Measured with
    benchmarks/bench_threads.py on an idle 2-core machine (2026-12-22): two threads trained 1.51-1.60x faster than
    one alone and 0.28-0.31x as fast beside one busy process; the load average trails by a minute, so the governor
    reads what the machine and this process spent on the CPU in between (/proc/stat, process_time). Where
    /proc/stat is missing it keeps one thread. A run's losses then depend on the thread counts it used (float
    sums in another order): `--threads 1` keeps a training reproducible."""

    def __init__(self, cores: int):
        self.cores = cores
        self.last = self._sample()

    @staticmethod
    def _sample() -> tuple[float, float, float] | None:
        """(wall, the machine's busy CPU seconds, this process's CPU seconds), or None without /proc/stat."""
        try:
            with open("/proc/stat") as f:
                fields = [int(v) for v in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return time.monotonic(), (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK"), time.process_time()

    def update(self) -> int:
        """Set and return the thread count for the next epoch, from the CPU time others used since the last call."""
        now = self._sample()
        if now is None or self.last is None or now[0] - self.last[0] < LOOK_EVERY:
            return torch.get_num_threads()
        wall, busy, own = (b - a for a, b in zip(self.last, now))
        self.last = now
        threads = self.cores if (busy - own) / wall < OTHERS_BUSY else 1
        if threads != torch.get_num_threads():
            torch.set_num_threads(threads)
        return threads


def thread_governor(choice: str | int) -> ThreadGovernor | None:
    """The governor a training takes: for --threads auto without OMP_NUM_THREADS on 2 cores (beyond 2 the load
    average rule of `auto_threads` stands); None otherwise."""
    cores = usable_cores()
    if (choice != "auto" or os.environ.get("OMP_NUM_THREADS") or not 1 < cores <= 2
            or int(os.environ.get("LOCAL_WORLD_SIZE", "1")) > 1):
        return None
    return ThreadGovernor(cores)


def set_threads(choice: str | int = "auto") -> int:
    """Set torch's intra-op threads for this process and return the count in force.

    "auto": OMP_NUM_THREADS when set (torch already follows it), else `auto_threads` of the usable cores, the load
    average and LOCAL_WORLD_SIZE. A number: exactly that many."""
    if choice == "auto":
        if os.environ.get("OMP_NUM_THREADS"):
            return torch.get_num_threads()
        threads = auto_threads(usable_cores(), load_average(), int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    else:
        try:
            threads = int(choice)
        except ValueError:
            threads = 0
        if threads < 1:
            raise FormatError(None, f"--threads {choice!r}: give auto or a positive number")
    torch.set_num_threads(threads)
    return torch.get_num_threads()


def tune_cpu() -> None:
    """Process-wide CPU settings that training needs to run at speed (both measured, benchmarks/bench_train.py).

    - Flush denormals: codes converging onto their targets drive gradients into the denormal range, where CPU
      arithmetic is ~10x slower (a tiny run's stage 2a: 9.3 s -> 1.3 s); flushing them to zero changes nothing else.
      The flag is per thread and inherited by threads started later: intra-op threads started before the call
      keep denormals (measured: half of a 2-thread product left unflushed), so a process that ran parallel torch
      work first (a test session) computes slightly differently from a fresh one.
    - glibc malloc: keep freed blocks up to 1 GiB in the heap instead of returning every large gradient buffer
      to the OS (mmap/munmap), which costs page faults on each of the paper decoder's 85 MB FC gradients per step
      (~20 % of a stage-1 step).
    """
    torch.set_flush_denormal(True)
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)   # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)   # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # not glibc: nothing to tune
        pass


def init_distributed(device: torch.device) -> tuple[int, int]:
    """(rank, world size); initialises the process group when started by torchrun with WORLD_SIZE > 1."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), dist.get_world_size()
