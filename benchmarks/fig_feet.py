"""A side view of planted feet: the shin and foot (knee -> ankle -> toe) of every planted frame of a content clip
and of outputs written on its rig, in the foot's own vertical plane, above the content clip's floor (cm).

    python benchmarks/fig_feet.py CONTENT OUTPUT [OUTPUT ...] -o FIG.png [--labels 'A | B | ...']

Planted: the frames whose ankle is within the clip's lowest fifth of ankle heights (as benchmarks/bench_feet.py).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.humanoid import CANONICAL_NAMES, canonical_body
from dlord.formats.motion import metres_per_unit

LEG = [CANONICAL_NAMES.index(f"left_{j}") for j in ("knee", "ankle", "toe")]


def planted_legs(path: Path, floor_z: float | None) -> tuple[np.ndarray, float]:
    """(the left knee, ankle, toe of planted frames [n, 3, 2] in cm: along the foot's heading from the ankle,
    height above the floor; the floor the file stands on, Z-up in its units)."""
    body, frame = canonical_body(formats.read(path))
    floor_z = frame.offset[2] if floor_z is None else floor_z
    cm = 100 * frame.leg_length * (metres_per_unit(frame.units) or 1.0)
    leg = body.positions[:, LEG].astype(np.float64)
    leg[..., 2] += (frame.offset[2] - floor_z) / frame.leg_length
    planted = leg[:, 1, 2] <= np.percentile(leg[:, 1, 2], 20)
    leg = leg[planted] - leg[planted, 1:2] * [1, 1, 0]
    heading = leg[:, 2, :2] / np.linalg.norm(leg[:, 2, :2], axis=-1, keepdims=True)
    return cm * np.stack([np.einsum("njk,nk->nj", leg[..., :2], heading), leg[..., 2]], axis=-1), floor_z


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("content", type=Path)
    parser.add_argument("outputs", type=Path, nargs="+")
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--labels", help="one caption per file, separated by '|'")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = [args.content, *args.outputs]
    labels = [s.strip() for s in args.labels.split("|")] if args.labels else [f.name for f in files]
    legs, floor_z = [planted_legs(args.content, None)[0]], planted_legs(args.content, None)[1]
    legs += [planted_legs(f, floor_z)[0] for f in args.outputs]
    figure, axes = plt.subplots(1, len(files), figsize=(3.4 * len(files), 3.8), sharex=True, sharey=True)
    for ax, leg, label in zip(axes, legs, labels):
        for pose in leg:
            ax.plot(pose[:, 0], pose[:, 1], color="tab:blue", alpha=0.08, lw=1)
        median = np.median(leg, axis=0)
        ax.plot(median[:, 0], median[:, 1], "o-", color="black", lw=2)
        pitch = np.degrees(np.arctan2(median[1, 1] - median[2, 1], median[2, 0] - median[1, 0]))
        ax.axhline(0, color="tab:brown", lw=1)
        ax.set_title(f"{label}\nfoot {pitch:.0f} deg, ankle {median[1, 1]:.1f} cm", fontsize=9)
        ax.set_xlabel("along the foot (cm)")
        ax.set_aspect("equal")
    axes[0].set_ylabel("above the content's floor (cm)")
    axes[0].set_xlim(-6, 20)
    axes[0].set_ylim(-2, 22)
    figure.tight_layout()
    figure.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
