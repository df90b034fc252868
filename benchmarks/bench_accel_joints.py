"""Which joints make an output's frame-to-frame acceleration: the Xia test walks and runs of a canonical cache
restyled into the Bandai-2 styles by name, written as BVH on their own rig, read back; per canonical joint the
mean |x[t+1] - 2 x[t] + x[t-1]| (m / frame^2) of the outputs against that of their content clips (bench_rigs's
Xia row, joint by joint), and how fast each foot turns about its ankle (degrees per frame of the ankle -> toe
direction: where a foot pointing near straight down was turned by one angle, its toes flicked round a cone).

    python benchmarks/bench_accel_joints.py CACHE [--model M] [--no-fix-feet]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bench_rigs import canonical_metres
from dlord import formats
from dlord.formats.body.humanoid import CANONICAL_NAMES
from dlord.formats.datasets.cache import load_cache
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer

STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")


def per_joint(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1).mean(axis=0)


def foot_turns(p: np.ndarray) -> np.ndarray:
    """Degrees per frame each foot's ankle -> toe direction turns, both feet's frames [2 (T - 1)]."""
    out = []
    for side in ("left", "right"):
        d = p[:, CANONICAL_NAMES.index(f"{side}_toe")] - p[:, CANONICAL_NAMES.index(f"{side}_ankle")]
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        out.append(np.degrees(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=-1), -1.0, 1.0))))
    return np.concatenate(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cache")
    ap.add_argument("--model", default=None)
    ap.add_argument("--no-fix-feet", action="store_true")
    args = ap.parse_args()
    cache = load_cache(args.cache)
    engine = Engine.load(args.model)
    stylizer = Stylizer(engine, fix_feet=False if args.no_fix_feet else None)
    paths = [Path(cache.sources[i]) for i in cache.indices("test") if "xia" in cache.sources[i]
             and cache.content_names[cache.content_labels[i]] in ("walk", "run")]
    outputs, contents, turns = [], [], {"output": [], "content": []}
    with tempfile.TemporaryDirectory() as scratch:
        for path in paths:
            content = engine.prepare(formats.read(path))
            own_positions = canonical_metres(engine, path)[1]
            own = per_joint(own_positions)
            turns["content"].append(foot_turns(own_positions))
            for style in STYLES:
                out = Path(scratch) / f"{path.stem}_{style}.bvh"
                stylizer.write(stylizer.stylize([([style], None, content)])[0][0], str(out))
                positions = canonical_metres(engine, out)[1]
                outputs.append(per_joint(positions))
                turns["output"].append(foot_turns(positions))
                contents.append(own)
    out, own = np.mean(outputs, axis=0), np.mean(contents, axis=0)
    toes = [CANONICAL_NAMES.index("left_toe"), CANONICAL_NAMES.index("right_toe")]
    print(f"{len(outputs)} outputs of {len(paths)} content clips: ratio {out.mean() / own.mean():.2f}x, without the "
          f"toes {np.delete(out, toes).mean() / np.delete(own, toes).mean():.2f}x")
    for name, a, b in zip(CANONICAL_NAMES, out, own):
        print(f"  {name:15s} output {a * 1e4:6.1f}  content {b * 1e4:6.1f}  (x1e-4)  ratio {a / b:.2f}")
    for who, values in turns.items():
        v = np.concatenate(values)
        print(f"feet turning about the ankle, {who}: median {np.median(v):.2f}, p99 {np.percentile(v, 99):.2f}, max "
              f"{v.max():.1f} degrees per frame; {np.mean(v > 8) * 100:.2f} % of frames over 8")


if __name__ == "__main__":
    main()
