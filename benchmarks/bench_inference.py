"""Inference wall time on CPU: one pair end to end (after imports), pairs/s in batch mode, foot skate.

    python benchmarks/bench_inference.py [--model M] [--pairs 400] [--threads N] [--runtime numpy|torch]

Prints, in one run: seconds for one `stylize` pair (model load + read A and B + generate + IK + write BVH, and the
same without the model load), batch pairs/s for NPZ and for BVH output through the code `stylize --pairs` runs
(`models.batch.write_pairs`: in one process, and in one worker process per core, as `--workers auto` takes on idle
cores; on the chosen runtime, and the NPZ batch on the other runtime too, with their ratio), the IK error of the
BVH outputs, and foot skate (cm per contact frame) before / after --fix-feet on the example walk. torch is imported
only for its runtime's rows, after the numpy runtime's, as `stylize` on the numpy runtime never imports it.
"""
from __future__ import annotations

import argparse
import functools
import itertools
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.motion import metres_per_unit
from dlord.formats.workers import usable_cores
from dlord.models.batch import PairJobs, write_pairs
from dlord.models.engine import Engine
from dlord.models.output import fix_feet
from dlord.models.stylizer import Stylizer

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "data"


def one_pair(stylizer: Stylizer, out: Path, style: Path, content: Path):
    """`dlord stylize` for one pair with the model loaded: read, generate, place, write."""
    engine = stylizer.engine
    s, c = engine.prepare(formats.read(style)), engine.prepare(formats.read(content))
    result = stylizer.stylize([([s], None, c)])[0][0]
    info, _ = stylizer.write(result, str(out))
    return info, result, c


def batch(stylizer: Stylizer, clips: list, pairs: int, out_dir: Path, ext: str,
          workers: int = 1) -> tuple[float, list[dict]]:
    """`pairs` pairs written as `dlord stylize --pairs` writes them (`write_pairs`, in `workers` processes)."""
    jobs = list(itertools.islice(itertools.cycle(itertools.permutations(clips, 2)), pairs))
    start = time.perf_counter()
    work = PairJobs([([a], None, b) for a, b in jobs], [[str(out_dir / f"p{k}.{ext}")] for k in range(len(jobs))],
                    [""] * len(jobs))
    written = [file for _, files in write_pairs(stylizer, work, workers) for file in files]
    return time.perf_counter() - start, [info for info, _ in written]


def torch_threads(threads: int | None) -> None:
    """Import torch (for its runtime) on `threads` threads."""
    import torch

    if threads:
        torch.set_num_threads(threads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--pairs", type=int, default=400)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--runtime", choices=["numpy", "torch"], default="numpy")
    args = parser.parse_args()
    if args.threads:
        from threadpoolctl import threadpool_limits

        threadpool_limits(args.threads)
    if args.runtime == "torch":
        torch_threads(args.threads)
    load = functools.partial(Engine.load, args.model, runtime=args.runtime)
    style, content = EXAMPLES / "neutral_jump.bvh", EXAMPLES / "proud_walk.bvh"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        one_pair(Stylizer(load()), tmp / "warm.bvh", style, content)  # warm caches, lazy imports
        t0 = time.perf_counter()
        info, _, _ = one_pair(Stylizer(load()), tmp / "one.bvh", style, content)
        single = time.perf_counter() - t0
        engine = load()
        stylizer = Stylizer(engine)
        t0 = time.perf_counter()
        _, result, c = one_pair(stylizer, tmp / "two.bvh", style, content)
        loaded = time.perf_counter() - t0
        positions = result.positions
        clips = [engine.prepare(formats.read(p)) for p in sorted(EXAMPLES.glob("*.bvh"))]
        npz_s, _ = batch(stylizer, clips, args.pairs, tmp, "npz")
        bvh_pairs = max(20, args.pairs // 4)
        bvh_s, bvh_infos = batch(stylizer, clips, bvh_pairs, tmp, "bvh")
        workers = usable_cores() if args.runtime == "numpy" else 1
        npz_w, _ = batch(stylizer, clips, args.pairs, tmp, "npz", workers)
        bvh_w, _ = batch(stylizer, clips, bvh_pairs, tmp, "bvh", workers)
        other = "torch" if args.runtime == "numpy" else "numpy"
        if other == "torch":  # imported last, as `stylize` on the numpy runtime never imports it (its ~170k
            torch_threads(args.threads)  # objects would make every full garbage collection ~60 ms)
        other_s, _ = batch(Stylizer(Engine.load(args.model, runtime=other)), clips, args.pairs, tmp, "npz")

        mpu = metres_per_unit(c.motion.units, engine.bundle.norm) or metres_per_unit(engine.bundle.units,
                                                                                      engine.bundle.norm)
        ((fixed, report),) = fix_feet(engine, [positions], [c.transform.fps], [c.motion.units], [c.motion.up_axis])
    ik = np.array([i["ik_error_mean"] for i in bvh_infos])
    import torch

    print(f"device: cpu, runtime {args.runtime}, torch threads {torch.get_num_threads()}, model {engine.bundle_path}, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"one pair end to end (load model + read 2 BVH + generate + IK + write BVH): {single:.3f} s")
    print(f"one pair with the model already loaded:                                  {loaded:.3f} s")
    print(f"batch, NPZ output, one process: {args.pairs} pairs in {npz_s:.2f} s = {args.pairs / npz_s:.0f} pairs/s")
    print(f"batch, NPZ output on the {other} runtime: {args.pairs / other_s:.0f} pairs/s "
          f"({args.runtime} / {other} = {other_s / npz_s:.2f}x)")
    print(f"batch, BVH output (IK), one process: {bvh_pairs} pairs in {bvh_s:.2f} s = {bvh_pairs / bvh_s:.0f} pairs/s")
    print(f"batch in {workers} worker processes (`stylize --pairs` on idle cores): NPZ {args.pairs / npz_w:.0f} "
          f"pairs/s ({npz_s / npz_w:.2f}x one), BVH {bvh_pairs / bvh_w:.0f} pairs/s ({bvh_s / bvh_w:.2f}x one)")
    print(f"IK error of BVH outputs (model units): mean {ik.mean():.3f}, worst clip mean {ik.max():.3f}; "
          f"single pair mean {info['ik_error_mean']:.3f} max {info['ik_error_max']:.3f}")
    cm = 100 * (mpu or 0.01)
    print(f"foot skate on '{content.name}' output: {report['skate_before'] * cm:.2f} -> "
          f"{report['skate_after'] * cm:.2f} cm per contact frame ({report['contact_frames']} contact frames), "
          f"ratio {report['skate_before'] / max(report['skate_after'], 1e-12):.1f}x")


if __name__ == "__main__":
    main()
