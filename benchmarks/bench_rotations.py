"""The rotations a written BVH carries, against its content clip's: what an animator's curve editor and a skinned
character show, which the joint positions (and every judge) do not.

    python benchmarks/bench_rotations.py [--model M] [--styles proud,angry,...] [--keep DIR]

Content takes: every BVH of ../shared/data/external_bvh (Mixamo, LAFAN1, CMU, MotionBuilder, HumanIK, ... rigs),
two Xia takes (CMU rig, forearms near their Euler lock) and two Bandai-Namco dataset-1 takes (a punch, a dance:
arms that move fast), each restyled by every style of the model, by name, through `dlord stylize --pairs` (the
plain command: --skeleton auto, the content's own rig). Per output and joint, a "flip" is a frame where the
joint's local rotation turns more than FLIP degrees in one frame at 30 fps (a whole turn in a third of a second)
and more than the content clip's own largest turn of that joint; it is a twist where the bone's own direction turns
less than half of that (the joint spins about its bone). A "pop" is a frame where an Euler channel of such a joint
steps more than POP degrees and more than twice as far as the joint turns (a jump in the curve editor), "avoidable"
where the other Euler triple or a channel a whole turn away stepped less (the writer's fault; the others are the
channel order's: near its gimbal lock a rotation swings its first and third angles as it barely turns). Printed per
content take and per joint: outputs with a flip, flip frames (of all frames), how many are twists, pop frames (of
them avoidable), and the outputs with an Euler channel past 360 degrees (a curve that winds), with the largest
|angle|. And the elbows and knees (the rig's joints the canonical ones map
onto): the frames each bends more than OFF_PLANE degrees out of the plane its content bends in (the content's mean
axis in the parent's frame: sideways, on a skinned character), and bent backwards more than BACKWARDS degrees past
the content's least bend; and the knees bent more than 15 degrees that lie behind their hip-ankle line, in the
outputs and in the content takes (`knees_behind`: a rule every real take keeps).
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.humanoid import map_joints
from dlord.formats.errors import FormatError
from dlord.formats.body.rotations import local_rotation_matrices

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BANDAI_1 = DATA / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-1" / "data"
TAKES = [*sorted((DATA / "external_bvh").glob("*.bvh")), DATA / "xia_subset" / "angry_13_000.bvh",
         DATA / "xia_subset" / "childlike_01_000.bvh", BANDAI_1 / "dataset-1_punch_normal_001.bvh",
         BANDAI_1 / "dataset-1_dance-short_normal_001.bvh"]
FLIP = 90.0  # degrees in one frame at 30 fps
POP = 30.0  # degrees an Euler channel steps in one frame
OFF_PLANE, BACKWARDS = 20.0, 10.0  # degrees: a hinge bent out of the content's mean plane, and backwards past it


def turns(motion) -> dict[str, tuple[np.ndarray, np.ndarray | None]]:
    """Per rotating joint but the root: (degrees its local rotation turns each frame, and its bone's direction),
    both per frame at 30 fps."""
    skeleton, out = motion.skeleton, {}
    per_30 = motion.fps / 30.0
    for j, channels in enumerate(skeleton.channels):
        if skeleton.parents[j] < 0 or not any(c.endswith("rotation") for c in channels):
            continue
        local = local_rotation_matrices(skeleton, motion.rotations[:, [j]].astype(np.float64), [j])[:, 0]
        step = np.degrees(np.arccos(np.clip((np.einsum("tij,tij->t", local[1:], local[:-1]) - 1) / 2, -1, 1)))
        children = [k for k in range(len(skeleton.parents))
                    if skeleton.parents[k] == j and np.linalg.norm(skeleton.offsets[k]) > 1e-6]
        bone = None
        if children:
            rest = skeleton.offsets[children[0]] / np.linalg.norm(skeleton.offsets[children[0]])
            way = local @ rest
            bone = np.degrees(np.arccos(np.clip((way[1:] * way[:-1]).sum(-1), -1, 1))) * per_30
        out[motion.joint_names[j]] = (step * per_30, bone)
    return out


def pops(motion) -> tuple[int, int]:
    """(pop frames, of them avoidable: see the module docstring), over the joints but the root with three rotation
    channels."""
    skeleton = motion.skeleton
    joints = [j for j, channels in enumerate(skeleton.channels)
              if skeleton.parents[j] >= 0 and sum(c.endswith("rotation") for c in channels) == 3]
    angles = motion.rotations[:, joints].astype(np.float64)
    local = local_rotation_matrices(skeleton, angles, joints)
    turn = np.degrees(np.arccos(np.clip((np.einsum("tjab,tjab->tj", local[1:], local[:-1]) - 1) / 2, -1, 1)))
    step = np.abs(np.diff(angles, axis=0))
    popped = (step.max(-1) > POP) & (step.max(-1) > 2 * turn)
    other = angles + np.array([180.0, 0.0, 180.0])
    other[..., 1] = 180.0 - angles[..., 1]
    nearest = np.minimum(*(np.abs(np.mod(a[1:] - angles[:-1] + 180.0, 360.0) - 180.0).sum(-1) for a in (angles, other)))
    avoidable = popped & (step.sum(-1) > nearest + 1e-6)
    return int(popped.any(1).sum()), int(avoidable.any(1).sum())


def hinges_of(motion) -> dict[str, int]:
    """{canonical elbow or knee: the rig's joint it maps onto (`map_joints`)}; none for a rig that is no humanoid."""
    try:
        mapping = map_joints(motion).indices
    except FormatError:
        return {}
    return {c: mapping[c] for c in ("left_elbow", "right_elbow", "left_knee", "right_knee") if c in mapping}


def hinge_bends(motion, joint: int, axis: np.ndarray | None = None):
    """(the axis a hinge bends about in its parent's frame, the clip's mean; per frame its bend in the plane across
    that axis and how far out of it, degrees): the bone from the hinge to its child, as the QA reads it."""
    skeleton = motion.skeleton
    children = [k for k in range(len(skeleton.parents)) if skeleton.parents[k] == joint]
    rest = skeleton.offsets[children[0]] / np.linalg.norm(skeleton.offsets[children[0]])
    local = local_rotation_matrices(skeleton, motion.rotations[:, [joint]].astype(np.float64), [joint])[:, 0]
    way = local @ rest
    if axis is None:
        axis = np.cross(rest, way).sum(0)
        axis /= max(np.linalg.norm(axis), 1e-12)
    across = np.cross(axis, rest)
    bend = np.degrees(np.arctan2(way @ across, way @ rest))
    return axis, bend, np.degrees(np.arcsin(np.clip(way @ axis, -1, 1)))


def knees_behind(motion) -> tuple[int, int]:
    """(frames x knees bent more than 15 degrees whose knee lies behind its hip-ankle line: its bend axis, thigh x
    shin, against the pelvis's left-right axis, as no real take's is; all such bent frames x knees)."""
    try:
        mapping = map_joints(motion).indices
    except FormatError:
        return 0, 0
    if not {"left_hip", "right_hip"} <= set(mapping):
        return 0, 0
    p = motion.positions
    across = p[:, mapping["left_hip"]] - p[:, mapping["right_hip"]]
    behind = bent = 0
    for side in ("left", "right"):
        if not {f"{side}_knee", f"{side}_ankle"} <= set(mapping):
            continue
        hip, knee, ankle = (p[:, mapping[f"{side}_{part}"]] for part in ("hip", "knee", "ankle"))
        axis = np.cross(knee - hip, ankle - knee)
        sine = np.linalg.norm(axis, axis=1) / np.linalg.norm(knee - hip, axis=1) / np.linalg.norm(ankle - knee, axis=1)
        folded = sine > np.sin(np.radians(15.0))
        behind += int((folded & (np.sum(axis * across, 1) < 0)).sum())
        bent += int(folded.sum())
    return behind, bent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--styles", default=None, help="comma-separated style names (default: all of the model's)")
    parser.add_argument("--keep", type=Path, default=None, help="write the outputs here (default: a temp folder)")
    args = parser.parse_args()
    takes = [t for t in TAKES if t.exists()]
    if not takes:
        sys.exit(f"no content takes under {DATA}")
    model = ["--model", args.model] if args.model else []
    if args.styles:
        styles = args.styles.split(",")
    else:
        listing = subprocess.run([sys.executable, "-m", "dlord.cli.main", "sample", "--list-labels", *model],
                                 capture_output=True, text=True, check=True).stdout
        styles = [s.strip() for s in listing.splitlines()[0].split(":", 1)[1].split(",")]
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        manifest = Path(scratch) / "pairs.csv"
        manifest.write_text("".join(f"{s},{t},{folder / f'{t.stem}__{s}.bvh'}\n" for t in takes for s in styles))
        subprocess.run([sys.executable, "-m", "dlord.cli.main", "stylize", "--quiet", "--force", "--pairs",
                        str(manifest), *model], capture_output=True, text=True)
        by_take, by_joint = collections.defaultdict(list), collections.Counter()
        bends = collections.defaultdict(lambda: np.zeros(4, np.int64))  # kind: outputs, off-plane, backwards, frames
        behind = np.zeros(4, np.int64)  # knees behind their hip-ankle line: outputs', of their bent; contents
        for take in takes:
            content = formats.read(take)
            own = turns(content)
            own_range = float(np.abs(content.rotations[:, 1:]).max())
            hinges = {name: (joint, *hinge_bends(content, joint)) for name, joint in hinges_of(content).items()}
            behind[2:] += knees_behind(content)
            for style in styles:
                path = folder / f"{take.stem}__{style}.bvh"
                if not path.exists():
                    continue
                output = formats.read(path)
                flipped = np.zeros(max(output.n_frames - 1, 0), bool)
                twists = 0
                for name, (step, bone) in turns(output).items():
                    flip = (step > FLIP) & (step > own[name][0].max())
                    flipped |= flip
                    by_joint[name] += int(flip.sum())
                    if bone is not None:
                        twists += int((flip & (bone < 0.5 * step)).sum())
                for name, (joint, axis, own_bend, _) in hinges.items():
                    _, bend, off = hinge_bends(output, joint, axis)
                    bends[name.split("_")[1]] += [1, (np.abs(off) > OFF_PLANE).sum(),
                                                  (bend < min(own_bend.min(), 0.0) - BACKWARDS).sum(), len(bend)]
                behind[:2] += knees_behind(output)
                widest = float(np.abs(output.rotations[:, 1:]).max())
                by_take[take.stem].append((int(flipped.sum()), twists, len(flipped), widest, own_range,
                                           *pops(output)))
    print(f"{'content take':38s} {'outputs':>7s} {'w/ flip':>7s} {'flip frames':>15s} {'twists':>6s} "
          f"{'pops (avoid.)':>13s} {'past 360':>8s} {'max |angle| (content)':>22s}")
    total = np.zeros(7, np.int64)
    for stem, rows in by_take.items():
        flips, twists, frames = (sum(r[k] for r in rows) for k in range(3))
        popped, avoidable = (sum(r[k] for r in rows) for k in (5, 6))
        flipped = sum(r[0] > 0 for r in rows)
        winding = sum(r[3] > 360 for r in rows)
        total += [len(rows), flipped, flips, twists, winding, popped, avoidable]
        print(f"{stem[:38]:38s} {len(rows):7d} {flipped:7d} {flips:6d} / {frames:6d} {twists:6d} "
              f"{popped:6d} ({avoidable:4d}) {winding:8d} {max(r[3] for r in rows):12.0f} ({rows[0][4]:4.0f})")
    print(f"all: {total[0]} outputs, {total[1]} with a flip, {total[2]} flip frames ({total[3]} twists), "
          f"{total[5]} pop frames ({total[6]} avoidable), {total[4]} with a channel past 360")
    print("flip frames by joint:", ", ".join(f"{n} {c}" for n, c in by_joint.most_common(12) if c))
    for kind, (outputs, off, back, frames) in bends.items():
        print(f"{kind}s ({outputs} in all outputs): out of the content's plane by more than {OFF_PLANE:.0f} degrees "
              f"{off} frames ({100 * off / max(frames, 1):.2f} %), bent backwards {BACKWARDS:.0f} degrees past the "
              f"content's least bend {back} ({100 * back / max(frames, 1):.2f} %)")
    print(f"knees bent over 15 degrees behind their hip-ankle line (against the pelvis's left-right axis): "
          f"{behind[0]} of {behind[1]} in the outputs, {behind[2]} of {behind[3]} in the content takes")


if __name__ == "__main__":
    main()
