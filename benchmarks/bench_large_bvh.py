"""Time and peak memory of `dlord info / convert / stylize` on one large BVH (issue #14: streaming cost).

    python benchmarks/bench_large_bvh.py [--mb 200] [--file /tmp/dlord_large.bvh] [--skip-stylize]

The file is made (once, outside the repository) by repeating the frames of a bundled Xia clip until it is --mb
megabytes. Each command runs in its own process; its peak resident memory is the kernel's (wait4's ru_maxrss).
The goal is a peak of at most 3x the decoded world positions (frames x joints x 3 float32, as Motion holds them),
whatever the text's size; the ratio printed is peak / decoded positions, measured in this run. Each command also
runs on the 80-frame clip the file is made of: that peak is the process's fixed cost (Python, numpy, for stylize
the model), and "growth" = (peak - that) / positions is what the data costs. `convert` writes NPZ (positions);
`convert-bvh` writes BVH, streamed block by block from the reader to the writer; `stylize` restyles the take in
pieces (the 200 MB file: 212,880 frames, ~140 pieces) and writes BVH onto the content rig as long as the take at the
style's tempo (the content's channels read again from the file as the IK prior, the IK walked a window of frames at
a time); `stylize-whole` writes one clip at the model's duration (`--frames 445`), what a take past 30,000 frames
used to be restyled as. Results: docs/RESULTS.md, section (e).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO / "tests" / "fixtures" / "bvh" / "angry_18_000.bvh"
STYLE = REPO / "examples" / "data" / "neutral_jump.bvh"


def make_file(path: Path, megabytes: float) -> tuple[int, int]:
    """Write the big BVH; returns (frames, joints)."""
    text = SOURCE.read_text()
    head, motion = text.split("MOTION", 1)
    lines = [line for line in motion.splitlines()[3:] if line.strip()]
    joints = head.count("ROOT") + head.count("JOINT")
    block = "\n".join(lines) + "\n"
    repeats = max(1, int(megabytes * 1e6 / len(block)))
    frames = repeats * len(lines)
    if not path.exists() or path.stat().st_size < 0.9 * megabytes * 1e6:
        with open(path, "w") as out:
            out.write(f"{head}MOTION\nFrames: {frames}\nFrame Time: 0.008333\n")
            for _ in range(repeats):
                out.write(block)
    return frames, joints


def measure(args: list[str]) -> tuple[float, float, int]:
    """(wall seconds, peak RSS in MB, exit status) of `python -m dlord.cli.main ARGS`."""
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "dlord.cli.main", *args], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    err = child.stderr.read().decode(errors="replace").strip()
    if status:
        print(f"  ({' '.join(args[:1])} failed: {err[-300:]})")
    return seconds, usage.ru_maxrss / 1024, os.waitstatus_to_exitcode(status)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--mb", type=float, default=200.0)
    parser.add_argument("--file", type=Path, default=Path(tempfile.gettempdir()) / "dlord_large.bvh")
    parser.add_argument("--skip-stylize", action="store_true")
    opts = parser.parse_args()
    frames, joints = make_file(opts.file, opts.mb)
    decoded_mb = frames * joints * 3 * 4 / 2**20  # Motion.positions is float32
    size_mb = opts.file.stat().st_size / 2**20
    print(f"{opts.file}: {size_mb:.0f} MiB text, {frames} frames x {joints} joints; "
          f"decoded positions {decoded_mb:.0f} MiB")
    out = Path(tempfile.mkdtemp(prefix="dlord_bench_"))
    def runs(clip: Path) -> dict[str, list[str]]:
        commands = {"info": ["info", str(clip)],  # (the small clip's outputs are replaced by the large one's: --force)
                    "convert": ["convert", str(clip), "-o", str(out / "big.npz"), "--force"],
                    "convert-bvh": ["convert", str(clip), "-o", str(out / "big.bvh"), "--force"]}
        if not opts.skip_stylize:
            commands["stylize"] = ["stylize", "--style", str(STYLE), "--content", str(clip), "-o",
                                   str(out / "s.bvh"), "--quiet", "--force"]
            commands["stylize-whole"] = commands["stylize"] + ["--frames", "445"]
        return commands

    small = {name: measure(args)[1] for name, args in runs(SOURCE).items()}
    print(f"{'command':12s} {'seconds':>8s} {'peak MiB':>9s} {'peak / positions':>17s} {'small-clip MiB':>15s} "
          f"{'growth':>8s}")
    for name, args in runs(opts.file).items():
        seconds, peak, status = measure(args)
        print(f"{name:12s} {seconds:8.1f} {peak:9.0f} {peak / decoded_mb:16.2f}x {small[name]:15.0f} "
              f"{(peak - small[name]) / decoded_mb:7.2f}x" + ("" if status == 0 else f"  (exit {status})"))


if __name__ == "__main__":
    main()
