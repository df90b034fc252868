"""Where and how wide the computation runs: the device (`--device`), intra-op CPU threads (`--threads`), the CPU
settings training needs, and the torchrun process group. Commands resolve these here.

The thread rule is measured (benchmarks/bench_threads.py): where other work holds the cores, torch's default of
one thread per core stalls, each step waiting at a barrier for a thread that is not running. On the 2-core machine
with a load average of 5-6, 2 threads gave 0.32x the training throughput of 1 thread (0.22x beside one more busy
process; issue #17 saw 4 vs 48-144 samples/s), and 0.30x at inference. Still to measure: an idle 2-core
machine, and how far threads keep paying on an idle many-core one (the rule takes every free core).
"""
from __future__ import annotations

import ctypes
import os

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
