"""Many stylize jobs written as files (`dlord stylize --pairs`): in batches whose outputs onto one rig share one
inverse kinematics pass (`Stylizer.write_many`), spread over worker processes where cores are free.

Measured (`python benchmarks/bench_inference.py`, 2 idle cores, NPZ outputs): two workers write 1.9x the pairs per
second of one. The workers are forked from the main process after the clips are read and the model loaded, so they
start at once and share both; they take the numpy runtime only (torch's thread pools do not survive a fork)."""
from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from dlord.formats.atomic import remove_stale_parts, remove_unfinished
from dlord.formats.errors import FormatError
from dlord.formats.workers import free_cores, load_average, stop, usable_cores, writer_start

from .stylizer import Job, Stylizer

WRITE_BATCH = 64  # jobs written at a time at most: their outputs onto one rig share one inverse kinematics pass
SMALLEST_BATCH = 8  # (outputs of ~460 frames: 3.6 ms of inverse kinematics each in passes of 8, 3.5 in passes of
# 18, `output.IK_BLOCK`)
STOP_GRACE = 0.5  # seconds a stopped worker has to finish or remove the file it is writing (~ms)
BATCHES = 8  # jobs split into this many batches where the sizes above allow: a few for each of several workers


@dataclass
class PairJobs:
    """What `write_pairs` writes: per job its outputs' paths (one per sample) and the source line they carry."""

    jobs: list[Job]
    paths: list[list[str]]
    sources: list[str]
    au: str = "sample"
    samples: int = 1
    seed: int = 0


def write_batch(stylizer: Stylizer, work: PairJobs, start: int, stop: int) -> list:
    """Jobs start..stop stylized and written: per output, (what was written, the Motion) or its FormatError."""
    results = stylizer.stylize(work.jobs[start:stop], au=work.au, samples=work.samples, seed=work.seed)
    return stylizer.write_many([out for outputs in results for out in outputs],
                               [path for paths in work.paths[start:stop] for path in paths],
                               [s for s in work.sources[start:stop] for _ in range(work.samples)])


def pair_workers(choice: str | int, stylizer: Stylizer, jobs: int) -> int:
    """The worker processes for `jobs` jobs: "auto" = the cores the load average leaves free (one on the torch
    runtime, or for one batch's worth of jobs), or the number asked for."""
    if choice != "auto":
        return max(1, int(choice))
    if stylizer.engine.backend.name != "numpy" or jobs <= SMALLEST_BATCH:
        return 1
    return free_cores(usable_cores(), load_average())


_INHERITED: tuple[Stylizer, PairJobs] | None = None  # what the forked workers work on (set while they fork)


def _write_in_worker(start: int, stop: int) -> list:
    stylizer, work = _INHERITED
    try:
        return [r if isinstance(r, FormatError) else (r[0], None) for r in write_batch(stylizer, work, start, stop)]
    except SystemExit as exc:  # stopped by the main process: the file being written is finished or removed
        remove_unfinished()  # (a writer thread's, where the stop came while the batch waited for its writers)
        os._exit(exc.code if isinstance(exc.code, int) else 1)


def write_pairs(stylizer: Stylizer, work: PairJobs, workers: int = 1) -> Iterator[tuple[int, list]]:
    """Every job written, in order: per batch, (its number of jobs, its outputs' results as `write_batch` gives
    them; from a worker the Motion is None). With workers > 1 (the numpy runtime) the workers are forked here, on
    the call, so call it before any thread starts (a progress bar's)."""
    n = len(work.jobs)
    size = max(SMALLEST_BATCH, min(WRITE_BATCH, math.ceil(n / BATCHES)))  # not of `workers`: the same files
    bounds = [(s, min(s + size, n)) for s in range(0, n, size)]
    if workers <= 1 or len(bounds) <= 1:
        return ((b - a, write_batch(stylizer, work, a, b)) for a, b in bounds)
    if stylizer.engine.backend.name != "numpy":
        raise FormatError(None, "--workers above 1 needs the numpy runtime (torch's threads do not survive a fork)")
    global _INHERITED
    _INHERITED = stylizer, work
    pool = ProcessPoolExecutor(min(workers, len(bounds)), mp_context=multiprocessing.get_context("fork"),
                               initializer=writer_start, initargs=(os.getpid(),))
    try:
        futures = [pool.submit(_write_in_worker, a, b) for a, b in bounds]  # the workers fork at the first
    finally:
        _INHERITED = None
    return _collect(pool, futures, bounds, [Path(p) for paths in work.paths for p in paths if p != "-"])


def _collect(pool: ProcessPoolExecutor, futures: list, bounds: list, outputs: list[Path]) -> Iterator[tuple[int, list]]:
    try:
        for (a, b), future in zip(bounds, futures):
            yield b - a, future.result()
    except BrokenProcessPool:
        _stop_writers(pool, 0.0, outputs)
        raise FormatError(None, "a worker process died (out of memory?); try --workers 1") from None
    except BaseException:
        _stop_writers(pool, STOP_GRACE, outputs)
        raise
    pool.shutdown()


def _stop_writers(pool: ProcessPoolExecutor, grace: float, outputs: list[Path]) -> None:
    """Stop the workers (`formats.workers.stop`); the temp file of one killed while writing (its grace over: a
    slow disk's fsync) is removed from the outputs' folders, as the next write there would (`remove_stale_parts`)."""
    stop(pool, grace=grace)
    for one_in_folder in {path.parent: path for path in outputs}.values():
        remove_stale_parts(one_in_folder, again=True)
