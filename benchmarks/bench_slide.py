"""Do the feet of written outputs stand still? Real content files of other rigs, stylized by name into every style
of the model, as `dlord stylize` writes them; each output read back like any user file.

    python benchmarks/bench_slide.py [--model M] [--seeds 0,1] [--styles a,b,..] [--json OUT]
    python benchmarks/bench_slide.py --strengths 1,1.5,2 [--styles elderly] [--seeds ..] [--wide] [--model M]
        [--json OUT] [--against EARLIER.json]

Two measures, in m/s. The slower ankle's horizontal speed, median over frames: in a walk one foot stands while
the other swings, so it is near 0 for planted feet (real Bandai-2 walks: 0.02-0.03) and is the sliding speed for
feet that slide (but a heel that rises over a standing toe, or a run's flight, counts too). The support's speed
(`contacts.support_speed`): how fast the foot joint bearing the weight slides, median over the frames some foot
joint is near the floor. Reported per content file: the content's own value, the outputs' median and largest,
and how many outputs slide faster than 0.1 m/s.

With --strengths, the runs and jumps that an exaggerated style (`--strength` above 1) slid on (docs/RESULTS.md (x))
are stylized into each style (elderly) at each strength (AU seeds per clip, `STRONG`; --wide: `WIDE` too), one
line per output: the written file's support speed, the slowest foot joint within 3 cm of its floor (median over
frames, the QA passes' measure), the figure stylize prints (`stance_slide`, read on the written file), the content's
two, and how far the body goes: the root's horizontal speed and step length (root path per step: a step is a swap
of which ankle leads along the path), for the written file and for the generated path (--no-fix-feet, not
written), so that a fix which only holds the body back shows. Then how many slide faster than their content
allows, and with --against an earlier run's --json (the same options, on other code), what changed (`compared`).
"""
from __future__ import annotations

import argparse
import itertools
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
# (clip, AU seeds): a Xia proud run and a sexy jump, the dme Blender take (a run), a Xia neutral run
STRONG = {
    "xia_proud_run": ("xia_subset/proud_13_000.bvh", (0,)),
    "xia_sexy_jump": ("xia_subset/sexy_16_000.bvh", (0,)),
    "dme_blender": ("external_bvh/dme_blender_example.bvh", (0, 1, 2)),
    "xia_neutral_run": ("xia_subset/neutral_13_000.bvh", (0,)),
}
# more runs and jumps (--wide): Xia angry run, childlike and neutral jumps, the examples' run and jump, a Bandai-2 run
WIDE = {
    "xia_angry_run": ("xia_subset/angry_13_000.bvh", (0, 1)),
    "xia_child_jump": ("xia_subset/childlike_16_000.bvh", (0, 1)),
    "xia_neutral_jump": ("xia_subset/neutral_16_000.bvh", (0, 1)),
    "example_run": (str(Path(__file__).resolve().parents[1] / "examples" / "data" / "childlike_run.bvh"), (0, 1)),
    "example_jump": (str(Path(__file__).resolve().parents[1] / "examples" / "data" / "neutral_jump.bvh"), (0, 1)),
    "bandai_run": ("bandai_namco/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_run_normal_003.bvh", (0, 1)),
}
NEAR = 0.03  # m: a foot joint this close to its floor may bear weight (the QA passes' measure)
LEADS = 0.05  # m: an ankle this far ahead of the other along the path leads (a step is a change of leader)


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


def _feet(motion) -> tuple[np.ndarray, list[int], int, list[int]]:
    """(positions in metres [T, J, 3], the ankles' and toes' indices, the pelvis's, the horizontal axes)."""
    mapping = map_joints(motion)
    up = "xyz".index(motion.up_axis)
    metres = motion.positions.astype(np.float64) * (metres_per_unit(motion.units) or 1.0)
    feet = [mapping.indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")
            if mapping.indices.get(j, -1) >= 0]
    return metres, feet, mapping.indices["pelvis"], [a for a in range(3) if a != up]


def stance_near(path: Path) -> float:
    """The slowest ankle or toe within `NEAR` of its floor (its 2nd percentile height), horizontal speed in m/s,
    median over the frames that have one."""
    motion = formats.read(path)
    metres, feet, _, horizontal = _feet(motion)
    up = "xyz".index(motion.up_axis)
    height = metres[:-1, feet, up] - np.percentile(metres[:, feet, up], 2, axis=0)
    speed = np.linalg.norm(np.diff(metres[:, feet][..., horizontal], axis=0), axis=-1) * motion.fps
    slowest = np.where(height < NEAR, speed, np.inf).min(axis=1)
    return float(np.median(slowest[np.isfinite(slowest)])) if np.isfinite(slowest).any() else float("nan")


def travel(metres: np.ndarray, fps: float, root: int, ankles: tuple[int, int], horizontal: list[int]) -> tuple:
    """(the root's horizontal speed, m/s, over 0.1 s hops; its path per step, m: NaN where it makes none)."""
    hop = max(1, int(round(0.1 * fps)))
    path = metres[::hop, root][:, horizontal]
    hops = np.diff(path, axis=0)
    distance = float(np.linalg.norm(hops, axis=1).sum())
    heading = np.repeat(hops, hop, axis=0)[:len(metres)]
    heading = np.concatenate([heading, np.repeat(heading[-1:], len(metres) - len(heading), 0)])
    lead = np.einsum("ti,ti->t", metres[:, ankles[0]][:, horizontal] - metres[:, ankles[1]][:, horizontal],
                     heading / np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-9))
    sides = np.sign(lead[np.abs(lead) > LEADS])
    steps = int((np.diff(sides) != 0).sum())
    return distance / ((len(path) - 1) * hop / fps), distance / steps if steps else float("nan")


def travel_of(motion) -> tuple:
    """`travel` of a motion read back (any rig)."""
    mapping = map_joints(motion)
    metres, _, root, horizontal = _feet(motion)
    return travel(metres, motion.fps, root, (mapping.indices["left_ankle"], mapping.indices["right_ankle"]),
                  horizontal)


def strong(engine: Engine, strengths: list[float], styles: list[str], seeds: list[int] | None,
           clips: dict) -> dict:
    """One line per output of `clips` (name: (path under DATA, its AU seeds; `seeds` instead where given)) in each
    style at each strength (see the module's docstring)."""
    from dlord.formats.body.joints import find_joint
    from dlord.models.output import STILL_SLIDING

    names = engine.bundle.joint_names
    root = find_joint(names, "pelvis") if find_joint(names, "pelvis") is not None else 0
    ankles = tuple(find_joint(names, n) for n in ("left_ankle", "right_ankle"))
    print(f"{'clip':16s} {'style':9s} {'strength':>8s} {'seed':>4s} | stance: written, 3 cm, printed | content: "
          "support, 3 cm | root m/s written (generated) | step m written (generated)")
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        for name, (relative, own_seeds) in clips.items():
            path = DATA / relative
            if not path.exists():
                print(f"{name:16s} skipped: {path} not found")
                continue
            content = engine.prepare(formats.read(path))
            own = foot_speeds(path)[1], stance_near(path)
            for style, strength in itertools.product(styles, strengths):
                fixed, loose = (Stylizer(engine, strength=strength, fix_feet=f) for f in (True, False))
                for seed in seeds or own_seeds:
                    result = fixed.stylize([([style], None, content)], seed=seed)[0][0]
                    out = Path(scratch) / f"{name}_{style}_{strength}_{seed}.bvh"
                    written = fixed.write(result, str(out))[1]
                    generated = loose.stylize([([style], None, content)], seed=seed)[0][0]
                    scale = metres_per_unit(generated.units, engine.bundle.norm) or 1.0
                    axes = [a for a in range(3) if a != "xyz".index(generated.up_axis)]
                    metres = _feet(written)[0]
                    row = {"support": foot_speeds(out)[1], "near": stance_near(out),
                           "printed": result.feet["stance_slide"], "content_support": own[0], "content_near": own[1],
                           "allowed": max(STILL_SLIDING, result.feet.get("content_stance_slide") or 0.0),
                           "travel": travel_of(written),
                           "generated": travel(generated.positions.astype(np.float64) * scale, generated.fps, root,
                                               ankles, axes),
                           "acceleration": float(np.linalg.norm(np.diff(metres, 2, axis=0), axis=-1).mean()
                                                 * written.fps ** 2)}
                    results[f"{name}/{style}/{strength:g}/{seed}"] = row
                    print(f"{name:16s} {style:9s} {strength:8g} {seed:4d} | {row['support']:.2f}, {row['near']:.2f}, "
                          f"{row['printed']:.2f} | {own[0]:.2f}, {own[1]:.2f} | {row['travel'][0]:.2f} "
                          f"({row['generated'][0]:.2f}) | {row['travel'][1]:.2f} ({row['generated'][1]:.2f})",
                          flush=True)
    return results


def compared(results: dict, before: dict | None) -> None:
    """How many outputs slide faster than their content allows (`Gait.allowed`, on the written file's support
    speed; and by the 3 cm measure); against `before` (an earlier --json of the same run), the same for it and, over
    the outputs that changed, the written support speed, root speed and joint acceleration (the mean over frames
    and joints of the written file's, m/s^2), after over before."""
    def above(rows: dict, measure: str) -> int:
        return sum(r[measure] > r["allowed"] for r in rows.values())

    print(f"above allowed: {above(results, 'support')} of {len(results)} (3 cm: {above(results, 'near')})")
    if before is None:
        return
    shared = {k: before[k] for k in results if k in before}
    changed = [k for k in shared if shared[k]["acceleration"] != results[k]["acceleration"]]
    print(f"before: {above(shared, 'support')} of {len(shared)} (3 cm: {above(shared, 'near')}); "
          f"{len(changed)} changed")
    if changed:
        speed = np.array([results[k]["travel"][0] / shared[k]["travel"][0] for k in changed])
        acceleration = np.array([results[k]["acceleration"] / shared[k]["acceleration"] for k in changed])
        print(f"changed: support median {np.median([shared[k]['support'] for k in changed]):.3f} -> "
              f"{np.median([results[k]['support'] for k in changed]):.3f} m/s, root speed x{np.median(speed):.3f} "
              f"(x{speed.min():.2f}-{speed.max():.2f}), joint acceleration x{np.median(acceleration):.3f} "
              f"(x{acceleration.min():.2f}-{acceleration.max():.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--seeds", default=None, help="comma-separated AU seeds (default: 0,1; with --strengths each "
                                                  "clip's own, `STRONG`)")
    ap.add_argument("--styles", default=None, help="comma-separated style names (default: every style; with "
                                                   "--strengths: elderly)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--strengths", default=None, help="comma-separated --strength values: the runs and jumps instead")
    ap.add_argument("--wide", action="store_true", help="with --strengths: the runs and jumps of `WIDE` too")
    ap.add_argument("--against", type=Path, default=None, help="with --strengths: an earlier --json to compare with")
    args = ap.parse_args()
    engine = Engine.load(args.model)
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
    if args.strengths:
        results = strong(engine, [float(s) for s in args.strengths.split(",")],
                         args.styles.split(",") if args.styles else ["elderly"], seeds,
                         {**STRONG, **(WIDE if args.wide else {})})
        compared(results, json.loads(args.against.read_text()) if args.against else None)
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))
        return
    stylizer = Stylizer(engine)
    styles = args.styles.split(",") if args.styles else list(engine.bundle.class_names)
    seeds = seeds or [0, 1]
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
