"""Where written outputs stand: the lowest body point and the hips above the floor, against the real target take.

    python benchmarks/bench_floor.py [--data DIR] [--pairs 24] [--transfer auto|decode|residual] [--model M]

Pairs of Bandai-Namco dataset-2 test takes (003-004) that differ in style and action; each output is written to BVH
by the library's Stylizer (as `dlord stylize` writes it) and read back. Printed, in cm: the mean lowest point of the
mapped body joints (the static `joint_Root` marker on the floor left out) and the median hip height, for outputs,
content clips and the real take of the target cell (the content's action in the style's style), and the mean
per-pair distance of the output's to the real take's.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.humanoid import map_joints
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer

ROOT = Path(__file__).resolve().parents[1]


def labels(path: Path) -> tuple[str, str]:
    _, action, style, _ = path.stem.split("_")
    return action, style


def heights(motion) -> tuple[float, float]:
    """(lowest point of the mapped joints, median pelvis height) along the up axis, in the motion's units."""
    at = map_joints(motion).indices
    up = motion.positions[..., "xyz".index(motion.up_axis)]
    return float(up[:, list(at.values())].min()), float(np.median(up[:, at["pelvis"]]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "bandai_namco"))
    parser.add_argument("--pairs", type=int, default=24)
    parser.add_argument("--transfer", default="auto")
    parser.add_argument("--model", default=None)
    args = parser.parse_args()
    files = sorted(p for p in Path(args.data).rglob("dataset-2_*.bvh") if p.stem.endswith(("_003", "_004")))
    if not files:
        raise SystemExit(f"no Bandai-Namco dataset-2 takes 003-004 under {args.data}")
    engine = Engine.load(args.model)
    stylizer = Stylizer(engine, transfer=args.transfer)
    rng = np.random.default_rng(0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.pairs):
            a, b = files[rng.integers(len(files))], files[rng.integers(len(files))]
            target = [f for f in files if labels(f) == (labels(b)[0], labels(a)[1])]
            if labels(a)[1] == labels(b)[1] or labels(a)[0] == labels(b)[0] or not target:
                continue
            style, content = engine.prepare(formats.read(a)), engine.prepare(formats.read(b))
            out = stylizer.stylize([([style], None, content)], seed=k)[0][0]
            stylizer.write(out, f"{tmp}/{k}.bvh")
            rows.append([*heights(formats.read(f"{tmp}/{k}.bvh")), *heights(content.motion),
                         *heights(formats.read(target[0]))])
    r = np.array(rows)
    print(f"{len(r)} pairs, transfer {stylizer.transfer}, in the files' units (cm):")
    print("| | output | content clip | real target take | mean abs(output - real target) |")
    print("|---|---|---|---|---|")
    for name, col in (("lowest body point", 0), ("hips (median)", 1)):
        print(f"| {name} | {r[:, col].mean():.1f} | {r[:, col + 2].mean():.1f} | {r[:, col + 4].mean():.1f} | "
              f"{np.abs(r[:, col] - r[:, col + 4]).mean():.1f} |")


if __name__ == "__main__":
    main()
