"""Footprints from above: each ankle's track on the floor (grey) and the frames it is near the floor (dots, the
darker the slower), with the pelvis path, for a content clip and outputs written from it, side by side. A planted
foot is one dot; a sliding one draws a dotted line. Below each, the lowest foot joint's height above its floor
over time: a walk touches 0 on every frame; a floating one does not.

    python benchmarks/fig_footprints.py CONTENT OUTPUT [OUTPUT ...] -o FIG.png [--labels 'A | B | ...']
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.contacts import GROUNDED_NONE, support_speed
from dlord.formats.body.humanoid import map_joints
from dlord.formats.motion import metres_per_unit


def tracks(path: Path) -> dict:
    """Pelvis and ankle tracks on the floor (metres, the file's horizontal axes), the ankles' heights above their
    floors and speeds, and the clip's support speed (m/s)."""
    motion = formats.read(path)
    indices = map_joints(motion).indices
    up = "xyz".index(motion.up_axis)
    horizontal = [a for a in range(3) if a != up]
    metres = motion.positions.astype(np.float64) * (metres_per_unit(motion.units) or 1.0)
    out = {"pelvis": metres[:, indices["pelvis"]][:, horizontal], "ankles": [], "fps": motion.fps}
    for side in ("left", "right"):
        ankle = metres[:, indices[f"{side}_ankle"]]
        height = ankle[:, up] - np.percentile(ankle[:, up], 2)
        speed = np.r_[np.linalg.norm(np.diff(ankle[:, horizontal], axis=0), axis=1) * motion.fps, 0.0]
        out["ankles"].append((ankle[:, horizontal], height, speed))
    feet = [indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe") if indices.get(j, -1) >= 0]
    out["support"] = float(support_speed(metres, feet, motion.fps, motion.up_axis)[0])
    heights = metres[:, feet, up]
    out["lowest"] = (heights - np.percentile(heights, 2, axis=0)).min(axis=1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("content", type=Path)
    ap.add_argument("outputs", type=Path, nargs="+")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--labels", default=None, help="'content | output 1 | ...'")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = [args.content, *args.outputs]
    labels = ([s.strip() for s in args.labels.split("|")] if args.labels else
              ["content"] + [p.stem for p in args.outputs])
    fig, axes = plt.subplots(2, len(files), figsize=(4.2 * len(files), 6.0), height_ratios=[3, 1], squeeze=False)
    for ax, below, path, label in zip(axes[0], axes[1], files, labels):
        t = tracks(path)
        below.plot(np.arange(len(t["lowest"])) / t["fps"], 100 * t["lowest"], color="k", lw=0.8)
        below.set_ylim(-1, 15)
        below.set_ylabel("lowest foot, cm", fontsize=7)
        below.set_xlabel("s", fontsize=7)
        below.tick_params(labelsize=7)
        ax.plot(*t["pelvis"].T, color="tab:blue", lw=1, label="pelvis")
        for (track, height, speed), colour in zip(t["ankles"], ("tab:red", "tab:green")):
            ax.plot(*track.T, color="0.8", lw=0.8)
            low = height < GROUNDED_NONE
            ax.scatter(*track[low].T, s=6, c=np.clip(speed[low], 0, 1.0), cmap="Greys_r", vmin=0, vmax=1.2,
                       edgecolors=colour, linewidths=0.3)
        ax.set_title(f"{label}\nweight-bearing foot slides {t['support']:.2f} m/s", fontsize=9)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("m", fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
