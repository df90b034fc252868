"""How much of the Xia row's acceleration is tempo: the built-in model's outputs of the Xia test walks and runs
(bench_accel_joints's 21) timed so that their steps come at the style's real rate, against the duration error
that timing would cost on the Bandai-2 test pairs, where the duration model is measured.

    python benchmarks/bench_cadence.py CACHE [--model M] [--pairs 600] [--margins 0,0.1,0.2]

Steps are crossings of the feet: the ankles' distance along the facing (the hips' normal) changing sign past a
tenth of a leg. A style's real rate for an action is the median of its Bandai-2 train clips' seconds per
crossing. An output's length is the duration model's, bounded to within `margin` of (its own crossings x that
rate): margin 0 is the rate itself, a large margin the duration model alone. Reported per margin: the Xia
outputs' mean acceleration against their content clips' (bench_rigs's Xia row), and on Bandai-2 test pairs
differing in both labels (seeded sample) the mean relative error against the target cell's mean real length,
with how many outputs the bound moved.
"""
from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from bench_rigs import canonical_metres
from dlord import formats
from dlord.formats.body.humanoid import CANONICAL_NAMES
from dlord.formats.datasets.cache import load_cache
from dlord.formats.motion import metres_per_unit
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer, mean_acceleration

STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
J = CANONICAL_NAMES.index
MIN_CROSSINGS = 4  # fewer: not a gait, timed by the duration model alone


def crossings(clips: np.ndarray, up: int = 2) -> np.ndarray:
    """[N] foot crossings of clips [N, T, 19, 3] of the canonical joints (any units, `up` the up axis)."""
    side = clips[:, :, J("left_hip")] - clips[:, :, J("right_hip")]
    upward = np.zeros(3)
    upward[up] = 1.0
    facing = np.cross(side, upward)
    facing /= np.linalg.norm(facing, axis=-1, keepdims=True) + 1e-12
    apart = np.sum((clips[:, :, J("left_ankle")] - clips[:, :, J("right_ankle")]) * facing, axis=-1)
    apart -= np.median(apart, axis=1, keepdims=True)
    leg = np.median(np.linalg.norm(clips[:, :, J("left_hip")] - clips[:, :, J("left_knee")], axis=-1)
                    + np.linalg.norm(clips[:, :, J("left_knee")] - clips[:, :, J("left_ankle")], axis=-1), axis=1)
    counts = []
    for row, threshold in zip(apart, 0.1 * leg):
        sides = np.sign(row) * (np.abs(row) > threshold)
        sides = sides[sides != 0]
        counts.append(int(np.sum(sides[1:] != sides[:-1])))
    return np.array(counts)


def bounded(seconds: np.ndarray, steps: np.ndarray, per_step: np.ndarray, margin: float) -> np.ndarray:
    """`seconds` moved to within `margin` of steps x per_step, where there are steps enough and a rate."""
    gait = (steps >= MIN_CROSSINGS) & np.isfinite(per_step)
    rate = np.where(gait, steps * per_step, seconds)
    return np.where(gait, np.clip(seconds, rate / (1 + margin), rate * (1 + margin)), seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cache")
    ap.add_argument("--model", default=None)
    ap.add_argument("--pairs", type=int, default=600)
    ap.add_argument("--margins", default="0,0.1,0.2,1000")
    args = ap.parse_args()
    margins = [float(m) for m in args.margins.split(",")]
    cache = load_cache(args.cache)
    engine = Engine.load(args.model)
    seconds = (cache.n_frames - 1) / cache.fps
    steps = crossings(cache.positions)
    bandai2 = np.array([Path(s).name.startswith("dataset-2_") for s in cache.sources])
    per_step, cell_seconds, cell_steps = defaultdict(list), defaultdict(list), defaultdict(list)
    for i in np.flatnonzero(bandai2):
        cell = (cache.class_labels[i], cache.content_labels[i])
        cell_seconds[cell].append(seconds[i])
        cell_steps[cell].append(steps[i])
        if cache.split[i] == "train" and steps[i] >= MIN_CROSSINGS:
            per_step[cell].append(seconds[i] / steps[i])
    rate = {cell: float(np.median(v)) for cell, v in per_step.items()}

    # the Xia row: bench_accel_joints's content clips and styles, read as bench_rigs reads them
    stylizer = Stylizer(engine)
    paths = [Path(cache.sources[i]) for i in cache.indices("test") if "xia" in cache.sources[i]
             and cache.content_names[cache.content_labels[i]] in ("walk", "run")]
    xia = []  # (content clip, its positions, style, the output's seconds and fps, its crossings, the style's rate)
    for path in paths:
        content = engine.prepare(formats.read(path))
        own = canonical_metres(engine, path)[1]
        own_steps = crossings(own[None], "xyz".index(content.motion.up_axis))[0]
        action = cache.content_names[cache.content_labels[cache.sources.index(str(path))]]
        for style in STYLES:
            out = stylizer.stylize([([style], None, content)])[0][0]
            count = crossings(out.positions[None], "xyz".index(out.up_axis))[0]
            length = (len(out.positions) - 1) / out.fps
            per = rate.get((cache.class_names.index(style), cache.content_names.index(action)), np.nan)
            xia.append((content, own, style, length, out.fps, count, per))
            print(f"  {path.stem} ({own_steps} crossings in {(len(own) - 1) / content.motion.fps:.2f} s) as {style}: "
                  f"{count} in {length:.2f} s, {count / length:.2f}/s; its style's real rate {1 / per:.2f}/s")

    # Bandai-2 test pairs differing in both labels
    test = np.flatnonzero(bandai2 & (np.array(cache.split) == "test"))
    pairs = [(a, b) for a in test for b in test if cache.class_labels[a] != cache.class_labels[b]
             and cache.content_labels[a] != cache.content_labels[b]]
    rng = np.random.default_rng(0)
    pairs = [pairs[k] for k in rng.choice(len(pairs), min(args.pairs, len(pairs)), replace=False)]
    a, b = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    cls, con, au = engine.backend.encode(cache.positions[np.concatenate([a, b])].astype(np.float32))
    n = len(pairs)
    generated = engine.decode(cls[:n], con[n:], au[n:])
    predicted = engine.output_seconds(cls[:n], con[n:], cls[n:], seconds[b])
    cells = [(cache.class_labels[i], cache.content_labels[j]) for i, j in zip(a, b)]
    real = np.array([np.mean(cell_seconds[c]) for c in cells])
    pair_steps, pair_rate = crossings(generated), np.array([rate.get(c, np.nan) for c in cells])

    print(f"{len(xia)} Xia outputs of {len(paths)} content clips; {n} Bandai-2 test pairs")
    real_steps = np.array([np.mean(cell_steps[c]) for c in cells])
    action = cache.content_labels[b]
    gait = (pair_steps >= MIN_CROSSINGS) & np.isfinite(pair_rate)
    for c in np.unique(action[gait]):
        rows = gait & (action == c)
        print(f"  {cache.content_names[c]}: crossings generated {pair_steps[rows].mean():.1f}, real "
              f"{real_steps[rows].mean():.1f} ({rows.sum()} pairs)")
    print(f"  gait pairs ({gait.sum()}): duration error, the duration model "
          f"{np.mean(np.abs(predicted[gait] / real[gait] - 1)):.3f}, crossings x the style's rate "
          f"{np.mean(np.abs(pair_steps[gait] * pair_rate[gait] / real[gait] - 1)):.3f}")
    for margin in margins:
        accel = []
        for content, own, style, seconds_now, fps, count, per in xia:
            length = bounded(np.array([seconds_now]), np.array([count]), np.array([per]), margin)[0]
            timed = Stylizer(engine, frames=int(round(length * fps)) + 1)
            out = timed.stylize([([style], None, content)])[0][0]
            metres = out.positions * (metres_per_unit(out.units) or 1.0)  # (read back: the same)
            accel.append((mean_acceleration(metres[None]), mean_acceleration(own[None])))
        accel = np.array(accel)
        lengths = bounded(predicted, pair_steps, pair_rate, margin)
        print(f"margin {margin:g}: Xia acceleration {accel[:, 0].mean() / accel[:, 1].mean():.2f}x the content's | "
              f"Bandai-2 duration error {np.mean(np.abs(lengths / real - 1)):.3f} "
              f"({int(np.sum(np.abs(lengths - predicted) > 1e-9))} of {n} moved)")


if __name__ == "__main__":
    main()
