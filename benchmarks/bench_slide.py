"""Do the feet of written outputs stand still? Real content files of other rigs, stylized by name into every style
of the model, as `dlord stylize` writes them; each output read back like any user file.

    python benchmarks/bench_slide.py [--model M] [--seeds 0,1] [--styles a,b,..] [--json OUT]

Two measures, in m/s. The slower ankle's horizontal speed, median over frames: in a walk one foot stands while
the other swings, so it is near 0 for planted feet (real Bandai-2 walks: 0.02-0.03) and is the sliding speed for
feet that slide (but a heel that rises over a standing toe, or a run's flight, counts too). The support's speed
(`contacts.support_speed`): how fast the foot joint bearing the weight slides, median over the frames some foot
joint is near the floor. Reported per content file: the content's own value, the outputs' median and largest,
and how many outputs slide faster than 0.1 m/s.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.contacts import support_speed
from dlord.formats.body.humanoid import map_joints
from dlord.formats.motion import metres_per_unit
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
# a turn in place, a near-in-place take, walks of three rigs, a Bandai-2 walk and a Xia test take of the built-in model
CONTENTS = {
    "mixamo_turn": "external_bvh/bvhpython_test_freebvh.bvh",
    "humanik_zup": "external_bvh/pybvh_test1.bvh",
    "cmu_walk": "external_bvh/pybvh_cmu_12_01_walk.bvh",
    "lafan1_walk": "external_bvh/lafan1_gmr_walk1_subject1_cut8.bvh",
    "bandai_walk": "bandai_namco/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_normal_003.bvh",
    "xia_walk": "xia_subset/sexy_01_000.bvh",
}
SLIDING = 0.1  # m/s


def foot_speeds(path: Path) -> tuple[float, float]:
    """(the slower ankle's horizontal speed, median over frames; the weight-bearing foot joint's, `support_speed`)
    in m/s of a motion file."""
    motion = formats.read(path)
    mapping = map_joints(motion)
    up = "xyz".index(motion.up_axis)
    horizontal = [a for a in range(3) if a != up]
    metres = motion.positions.astype(np.float64) * (metres_per_unit(motion.units) or 1.0)
    speeds = [np.linalg.norm(np.diff(metres[:, mapping.indices[j]][:, horizontal], axis=0), axis=1) * motion.fps
              for j in ("left_ankle", "right_ankle")]
    feet = [mapping.indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")
            if mapping.indices.get(j, -1) >= 0]
    support = support_speed(metres, feet, motion.fps, motion.up_axis)[0]
    return float(np.median(np.minimum(*speeds))), float(support)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--styles", default=None, help="comma-separated style names (default: every style)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    engine = Engine.load(args.model)
    stylizer = Stylizer(engine)
    styles = args.styles.split(",") if args.styles else list(engine.bundle.class_names)
    seeds = [int(s) for s in args.seeds.split(",")]
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        for name, relative in CONTENTS.items():
            path = DATA / relative
            if not path.exists():
                print(f"{name:12s} skipped: {path} not found")
                continue
            content = engine.prepare(formats.read(path))
            speeds = {}
            for style in styles:
                for seed in seeds:
                    result = stylizer.stylize([([style], None, content)], seed=seed)[0][0]
                    out = Path(scratch) / f"{name}_{style}_{seed}.bvh"
                    stylizer.write(result, str(out))
                    speeds[f"{style}/{seed}"] = foot_speeds(out)
            results[name] = {"content": foot_speeds(path), "each": speeds}
            line = []
            for m, measure in enumerate(("slower ankle", "support")):
                values = np.array([v[m] for v in speeds.values()])
                worst = max(speeds, key=lambda key: speeds[key][m])
                results[name][measure] = {"median": float(np.median(values)), "max": float(values.max()),
                                          "worst": worst, "sliding": int((values > SLIDING).sum())}
                r = results[name][measure]
                line.append(f"{measure}: content {results[name]['content'][m]:.3f}, outputs median {r['median']:.3f}, "
                            f"max {r['max']:.3f} ({worst}), {r['sliding']} of {len(values)} above {SLIDING}")
            print(f"{name:12s} " + " | ".join(line), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
