"""Throughput against torch's intra-op thread count, on an idle machine and beside one competing CPU-bound process.

    python benchmarks/bench_threads.py            # Xia subset from $DLORD_SHARED_DATA or ../shared/data; threads 1, 2, all
    python benchmarks/bench_threads.py --cache xia.h5 --threads 1 2 4 8 --seconds 6

Training: stage-1 epochs of the default preset on the cache's train split, through the trainer's own code
(samples/s); on 2 cores also as `dlord train --threads auto` runs it (one thread, then `ThreadGovernor` after each
epoch), with its ratio to the best fixed count. Inference: the bundle's encoders + generator on batches of the
cache's clips (clips/s). Each is timed for every thread count twice: alone, and while a busy Python loop started
here competes for a core. The table and the ratios (competed / alone, N threads / 1 thread) come from this one run;
the load average beside them says how idle "alone" was. dlord.models.device.auto_threads is the rule drawn from
these numbers.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from dlord.formats.datasets.cache import load_cache
from dlord.models.bundle import load_bundle
from dlord.models.config import preset, with_overrides
from dlord.formats.workers import usable_cores
from dlord.models.device import ThreadGovernor, auto_threads, set_threads, tune_cpu
from dlord.models.engine import resolve_model
from dlord.models.train import Reporter, RunState, Stage1, Trainer, _optimizer, _rng

ROOT = Path(__file__).resolve().parents[1]
XIA = Path(os.environ.get("DLORD_SHARED_DATA", ROOT.parent / "shared" / "data")) / "xia_subset"


@contextmanager
def competitor(on: bool):
    """One CPU-bound process beside the measurement (a busy Python loop), or nothing."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if on else None
    try:
        time.sleep(0.5 if on else 0)  # let it get going
        yield
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()


def rate(work, seconds: float) -> float:
    """Items per second of `work()` (which returns the items it did), after one warm-up call, over >= seconds."""
    work()
    done, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        done += work()
    return done / (time.perf_counter() - started)


def training_work(cache, cache_path: str, run_dir: Path):
    model_cfg, train_cfg = preset("default")
    frames = cache.positions.shape[1]
    model_cfg = with_overrides(model_cfg, frames=frames, base_frames=frames // 4)
    trainer = Trainer(cache, run_dir, RunState(model_cfg, train_cfg, "dlord", 0, "default"), torch.device("cpu"),
                      Reporter(), cache_path)
    net, opt = Stage1(trainer.model, lord=False), _optimizer("1", trainer.model, train_cfg)
    epochs = iter(range(1 << 30))

    def epoch() -> int:
        return trainer._epoch_1(net, opt, _rng(0, "1", next(epochs), 0))[1]
    return epoch


def inference_work(bundle, clips: np.ndarray, batch: int):
    x = torch.from_numpy(np.resize(clips, (batch, *clips.shape[1:])).astype(np.float32))

    @torch.no_grad()
    def step() -> int:
        bundle.decode(*bundle.encode(x))
        return batch
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", help="a dlord cache (default: the Xia subset of ../shared/data, preprocessed here)")
    parser.add_argument("--model", help="bundle for inference (default: the built-in model)")
    parser.add_argument("--threads", type=int, nargs="+", default=sorted({1, 2, usable_cores()}))
    parser.add_argument("--seconds", type=float, default=4.0, help="timed seconds per measurement")
    parser.add_argument("--batch", type=int, default=32, help="clips per inference batch")
    args = parser.parse_args()
    tune_cpu()  # first, so every intra-op thread started later flushes denormals as training does
    with tempfile.TemporaryDirectory() as tmp:
        cache_path = args.cache
        if cache_path is None:
            cache_path = f"{tmp}/xia.h5"
            subprocess.run([sys.executable, "-m", "dlord.cli.main", "preprocess", str(XIA), "-o", cache_path,
                            "--layout", "xia", "--seed", "0", "--quiet"], check=True)
        cache = load_cache(cache_path)
        bundle = load_bundle(resolve_model(args.model))
        shape = (bundle.config.frames, len(bundle.joint_names), 3)
        clips = cache.positions if cache.positions.shape[1:] == shape else \
            np.random.default_rng(0).standard_normal((args.batch, *shape)).astype(np.float32) * 0.3
        work = {"train": training_work(cache, cache_path, Path(tmp) / "run"),
                "infer": inference_work(bundle, clips, args.batch)}
        load_before = os.getloadavg()
        rows = {}
        for threads in args.threads:
            torch.set_num_threads(threads)
            for competed in (False, True):
                with competitor(competed):
                    rows[threads, competed] = {name: rate(fn, args.seconds) for name, fn in work.items()}
        governed = {}  # training with `dlord train --threads auto`'s choice: its start, then its governor
        if 1 < usable_cores() <= 2:
            for competed in (False, True):
                with competitor(competed):
                    set_threads("auto")
                    governor = ThreadGovernor(usable_cores())

                    def governed_epoch() -> int:
                        done = work["train"]()
                        governor.update()  # as `dlord train` does after each epoch
                        return done
                    governed[competed] = rate(governed_epoch, args.seconds)
        load_after = os.getloadavg()

    print(f"torch {torch.__version__}, {usable_cores()} usable cores, cache {cache_path} ({cache.n_clips} clips), "
          f"model {bundle.config.representation} {shape}")
    print(f"load average (1, 5, 15 min) before: {', '.join(f'{v:.2f}' for v in load_before)}; after: "
          f"{', '.join(f'{v:.2f}' for v in load_after)}")
    print(f"{'threads':>7} {'train alone':>12} {'train +1 busy':>14} {'ratio':>6} {'infer alone':>12} "
          f"{'infer +1 busy':>14} {'ratio':>6}   (samples/s; ratio = competed / alone)")
    for threads in args.threads:
        alone, busy = rows[threads, False], rows[threads, True]
        print(f"{threads:>7} {alone['train']:>12.1f} {busy['train']:>14.1f} {busy['train'] / alone['train']:>6.2f} "
              f"{alone['infer']:>12.1f} {busy['infer']:>14.1f} {busy['infer'] / alone['infer']:>6.2f}")
    one = rows[args.threads[0], False], rows[args.threads[0], True]
    for threads in args.threads[1:]:
        print(f"{threads} threads / {args.threads[0]}: train alone {rows[threads, False]['train'] / one[0]['train']:.2f}"
              f", competed {rows[threads, True]['train'] / one[1]['train']:.2f}; infer alone "
              f"{rows[threads, False]['infer'] / one[0]['infer']:.2f}, competed "
              f"{rows[threads, True]['infer'] / one[1]['infer']:.2f}")
    print(f"auto_threads here now: {auto_threads(usable_cores(), load_after[0])} "
          f"(rule: 1 on <= 2 cores, else the cores the 1-min load leaves free)")
    for competed, value in governed.items():
        best = max(rows[t, competed]["train"] for t in args.threads)
        print(f"train --threads auto (1 thread, then the governor each epoch), {'+1 busy' if competed else 'alone'}: "
              f"{value:.1f} samples/s, best fixed count / auto = {best / value:.2f}")


if __name__ == "__main__":
    main()
