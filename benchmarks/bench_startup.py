"""Whole-process start-up: `dlord stylize` of one pair (the README's demo pair, built-in model) on the numpy runtime
and on the torch runtime, `python -c "import torch"` and `dlord --help`, each a fresh process, in one run.

    python benchmarks/bench_startup.py [--repeats 5] [--threads 2] [--bytecode cache|off]

Prints the median wall and CPU (user + sys) seconds of each, their ratios, and the load average before and after:
on a loaded machine wall time waits for the CPU, so CPU seconds are the steadier figure there. Also checks that the
two runtimes wrote the same positions (the BVH re-read).
--bytecode cache (default): the children keep compiled bytecode (in a temporary PYTHONPYCACHEPREFIX, filled by one
untimed run of each command first), as an installed package has it; off: PYTHONDONTWRITEBYTECODE=1, every module
compiled from source at every start (what an environment that sets it, e.g. this project's sandbox, measures).
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data"


def timed(argv: list[str], env: dict) -> tuple[float, float]:
    """(wall, user + sys CPU) seconds of one process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--bytecode", choices=["cache", "off"], default="cache")
    args = parser.parse_args()
    threads = str(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads}  # what a user sets for "2 cores"; dlord picks BLAS threads
    for name in ("DLORD_RUNTIME", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "PYTHONDONTWRITEBYTECODE",
                 "PYTHONPYCACHEPREFIX"):
        env.pop(name, None)
    dlord = [sys.executable, "-m", "dlord.cli.main"]
    with tempfile.TemporaryDirectory() as tmp:
        if args.bytecode == "cache":
            env["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        else:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        outputs = {r: Path(tmp) / f"{r}.bvh" for r in ("numpy", "torch")}
        commands = {
            f"stylize, {r} runtime": [*dlord, "stylize", "--style", str(DATA / "neutral_jump.bvh"), "--content",
                                      str(DATA / "proud_walk.bvh"), "-o", str(outputs[r]), "-q", "--runtime", r,
                                      "--force"]  # (the same output every repeat)
            for r in ("numpy", "torch")}
        commands['python -c "import torch"'] = [sys.executable, "-c", "import torch"]
        commands["dlord --help"] = [*dlord, "--help"]
        commands['python -c "pass"'] = [sys.executable, "-c", "pass"]
        if args.bytecode == "cache":
            for argv in commands.values():  # compiles every module the commands import, untimed
                subprocess.run(argv, check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
        load_before = os.getloadavg()
        runs: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
        for _ in range(args.repeats):  # interleaved, so load changes hit every command alike
            for name, argv in commands.items():
                runs[name].append(timed(argv, env))
        load_after = os.getloadavg()
        from dlord import formats

        a, b = (formats.read(outputs[r]).positions for r in ("numpy", "torch"))
        height = float(np.ptp(b[0, :, 1]))
    print(f"{args.repeats} runs each, {threads} threads, bytecode {args.bytecode}, "
          f"load average before {load_before[0]:.2f} / "
          f"{load_before[1]:.2f}, after {load_after[0]:.2f} / {load_after[1]:.2f} (1 / 5 min), "
          f"{os.cpu_count()} CPUs")
    medians = {name: (statistics.median(w for w, _ in r), statistics.median(c for _, c in r))
               for name, r in runs.items()}
    for name, (wall, cpu) in medians.items():
        print(f"  {name:<28} wall {wall:6.3f} s   cpu {cpu:6.3f} s")
    fast, slow = medians["stylize, numpy runtime"], medians["stylize, torch runtime"]
    torch_import = medians['python -c "import torch"']
    print(f"torch runtime / numpy runtime: wall {slow[0] / fast[0]:.1f}x, cpu {slow[1] / fast[1]:.1f}x")
    print(f"numpy-runtime stylize / import torch alone: wall {fast[0] / torch_import[0]:.2f}, "
          f"cpu {fast[1] / torch_import[1]:.2f}")
    print(f"outputs: numpy vs torch runtime, max position difference {np.abs(a - b).max():.2e} "
          f"= {np.abs(a - b).max() / height:.1e} of the body height")


if __name__ == "__main__":
    main()
