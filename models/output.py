"""Generated positions as files a user opens: the body an output carries (`--skeleton`), foot locking, BVH / FBX /
GLB by inverse kinematics onto a real skeleton (the content clip's own rig where it is a BVH or FBX), or positions
for C3D / CSV / NPZ / TRC (a lab marker content clip's own markers, moved with the body's segments:
`markers_motion`)."""
from __future__ import annotations

import itertools
from collections import OrderedDict
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from dlord.formats.body.contacts import CONTACT_SPEED, SUPPORT_SMOOTH, floor_axes, floor_height
from dlord.formats.body.geometry import (body_lengths, clip_slices, convert_space, leg_ratio, root_joint,
                                        scale_root_path, with_bone_lengths)
from dlord.formats.body.ik import WINDOW, IKClip, joint_major, solve_ik_clips
from dlord.formats.body.rotations import (local_euler, local_rotation_matrices, matrix_to_quaternion,
                                         quaternion_to_matrix, three_channel_joints)
from dlord.formats.body.joints import (FOOT_JOINTS, HINGE_JOINTS, KNEE_JOINTS, find_joint, foot_indices,
                                     hinge_indices, toe_indices)
from dlord.formats.body.markersets import MarkerAttachment, place_markers
from dlord.formats.body.normalize import BLEND_FRAMES, blend_rows, resample_blocks, resample_pairs
from dlord.formats.body.skeleton import skeleton_from_pose
from dlord.formats.errors import FormatError
from dlord.formats.files.bvh import channel_blocks, end_site_points
from dlord.formats.files.fbx_writer import frame_rate
from dlord.formats.motion import BvhSkeleton, Motion, metres_per_unit

from .engine import Clip, Engine, body_parents
SKELETONS = ("generated", "style", "content")  # which body an output carries: see `output_body`
WRITABLE = ("bvh", "c3d", "csv", "fbx", "glb", "npz", "trc")
WITH_ROTATIONS = ("bvh", "fbx", "glb")  # written as the rig's joint rotations (solved onto it), the others as positions


def positions_motion(engine: Engine, positions: np.ndarray, fps: float, units: str, up_axis: str,
                     source: str = "") -> Motion:
    """Model-joint positions [T, J, 3] as a Motion on the model's skeleton (for C3D / CSV / NPZ outputs)."""
    b = engine.bundle
    return Motion(positions, list(b.joint_names), np.asarray(b.parents), fps, units, up_axis, source)


def markers_motion(positions: np.ndarray, markers: MarkerAttachment, fps: float, units: str, up_axis: str,
                   source: str = "", content: Motion | None = None) -> Motion:
    """A lab marker content clip's markers on generated canonical joints [T, 19, 3] (`place_markers`): the file
    a lab opens in its own tools (its marker names, units, axes, and the layout of a `content` read from a Vicon
    Nexus CSV: its `variant`), not joint centres it never measured; for a rig stored as positions
    (`attach_points`) every point of the rig, with its tree."""
    parents = markers.parents if markers.parents is not None else np.zeros(0, np.int64)
    variant = content.meta.get("variant") if content is not None else None
    return Motion(place_markers(markers, positions), list(markers.names), parents, fps, units, up_axis, source,
                  meta={"variant": variant} if variant == "vicon" else {})


class PriorCache:
    """What every output solved onto one content rig shares: the clip's angles unwrapped over time and its
    translations (`unwrapped_channels`, for a clip short enough to keep them), and per output length the prior
    (`prior_channels`, and the angles' rotation matrices). Keyed by the content Motion itself (held while cached, so
    no other clip can take its id); the least recently used go first once the arrays pass `max_bytes` (a prior
    bigger than that is computed and not kept). The arrays are read-only (solve_ik copies what it changes)."""

    def __init__(self, max_bytes: int = 64 << 20):
        self.max_bytes = max_bytes
        self._entries: OrderedDict[tuple, tuple] = OrderedDict()  # key -> (content, arrays...)

    def _get(self, key: tuple, content: Motion, make):
        entry = self._entries.get(key)
        if entry is not None and entry[0] is content:
            self._entries.move_to_end(key)
            return entry[1:]
        arrays = make()
        if _bytes(arrays) <= self.max_bytes:
            for a in arrays:
                if a is not None:
                    a.setflags(write=False)
            self._entries[key] = (content, *arrays)
            while sum(_bytes(e[1:]) for e in self._entries.values()) > self.max_bytes:
                self._entries.popitem(last=False)
        return arrays

    def prior(self, content: Motion, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(angles [T, J, 3], translations [T, J, 3], joint-major rotation matrices [J, 3, 3, T]: None past the
        inverse kinematics' `WINDOW`) of `content` resampled to `frames`, on its own skeleton."""
        def make():
            if 2 * content.positions.size * 8 > self.max_bytes:  # too long to keep unwrapped: read in blocks
                blocks = unwrapped_channels(content)
            else:
                blocks = [self._get((id(content), "unwrapped"), content,
                                    lambda: tuple(map(np.concatenate, zip(*unwrapped_channels(content)))))]
            angles, translations, turned = resampled_prior(content, blocks, frames)
            # (an output longer than the inverse kinematics' window has them made a window at a time)
            matrices = _joint_major_prior(content.skeleton, angles, turned) if frames <= WINDOW else None
            return angles, translations, matrices

        return self._get((id(content), frames), content, make)

    def depths(self, rig: Motion, names: list[str], points: list[str], axis: int) -> np.ndarray:
        """`content_depths` of a rig's clip, read once for all the outputs onto it."""
        return self._get((id(rig), "depths", tuple(names), tuple(points), axis), rig,
                         lambda: (content_depths(rig, names, points, axis),))[0]


def _bytes(arrays) -> int:
    return sum(a.nbytes for a in arrays if a is not None)


@dataclass
class IKTask:
    """One output's inverse kinematics (`ik_task`): its clip, and the rig and settings it is solved onto, which
    outputs onto one rig share (`solve_tasks` solves them together)."""

    clip: IKClip
    names: list[str]
    target: BvhSkeleton
    bone_lengths: str
    units: str
    up_axis: str
    angles: bool = True  # False: positions only (`solve_ik_clips`), for a position file of the rig's joints
    feet: tuple[str, ...] = ()  # the rig's names of the model's foot joints, where the written stance is read
    hinges: tuple[str, ...] = ()  # the rig's names of the model's elbows (`solve_ik_clips`)
    knees: tuple[str, ...] = ()  # and of its knees

    def rig(self) -> tuple:
        """What tasks solved in one `solve_ik_clips` call must share."""
        return (id(self.target), tuple(self.names), self.bone_lengths, self.units, self.up_axis, self.angles,
                self.hinges, self.knees, self.clip.prior_rotations is not None,
                self.clip.prior_translations is not None)


IK_BLOCK = 8192  # frames solved in one `solve_ik_clips` call: enough clips to share its numpy calls (measured on
# the built-in model's outputs, ~460 frames each: 2.2x faster per NPZ output than one at a time; no faster beyond),
# few enough to bound its working arrays (float64 ~20 MB each for a 31-joint rig, half that for positions)


def solve_tasks(tasks: list[IKTask]) -> Iterator[tuple[int, Motion]]:
    """Each task's solved Motion with its index, a block of them as soon as it is solved (their files can be
    written meanwhile); tasks onto one rig are solved together, up to `IK_BLOCK` frames at a time (each gives the
    motion it gives alone)."""
    groups: dict[tuple, list[int]] = {}
    for k, task in enumerate(tasks):
        groups.setdefault(task.rig(), []).append(k)
    for members in groups.values():
        blocks, frames = [[]], 0
        for k in members:
            n = len(tasks[k].clip.target_positions)
            if blocks[-1] and frames + n > IK_BLOCK:
                blocks, frames = blocks + [[]], 0
            blocks[-1].append(k)
            frames += n
        for block in blocks:
            first = tasks[block[0]]
            yield from zip(block, solve_ik_clips([tasks[m].clip for m in block], first.names, first.target,
                                                 first.bone_lengths, units=first.units, up_axis=first.up_axis,
                                                 angles=first.angles, report_mismatch=False,
                                                 hinges=first.hinges, knees=first.knees))


def ik_task(engine: Engine, positions: np.ndarray, fps: float, content: Motion | None,
            skeleton: str = "generated", style: Motion | None = None, content_joints: list | None = None,
            style_joints: list | None = None, cache: PriorCache | None = None, angles: bool = True,
            space: tuple[str, str] | None = None) -> IKTask:
    """The inverse kinematics that puts model-joint positions (in `content`'s units and axes) on a BVH skeleton
    (`solve_tasks` solves it; angles=False: for the rig's positions only).

    Topology: the style clip's file skeleton for skeleton="style" (a style clip of markers: the content clip's
    rig with its offsets at the positions' bone lengths, the style body `shape_body` gave them); otherwise the
    content clip's own when it is a BVH (its rotations as prior, so joints outside the model keep them), else the
    model's template. Bone lengths: "generated" rescales that skeleton's offsets to the generated motion's time-median
    bone lengths (a retargeted clip carries the generated body); "style" / "content" keep the file's offsets.
    content_joints / style_joints: that rig's joint name of each model joint (`Clip.joints`; None = by the model's
    names); model joints the rig lacks (None) are not targets. `space`: the positions' units and up axis (default:
    the content clip's, else the model's; a label sample's are its frame's, metres, where the model's are leg
    lengths: onto a style rig it was solved 0.8x too small, 4.8 cm mean fit error)."""
    if skeleton not in SKELETONS:
        raise ValueError(f"unknown skeleton choice '{skeleton}' (choose from {', '.join(SKELETONS)})")
    units, up = space or ((content.units, content.up_axis) if content is not None else (engine.bundle.units,
                                                                                       engine.bundle.up_axis))
    if skeleton == "style" and (style is None or style.skeleton is None) and content is not None \
            and content.skeleton is not None:  # a style person of markers: the content rig on their bones
        skeleton = "generated"  # = the content rig's offsets rescaled to the positions, on the style's body
    prior = prior_t = prior_m = rig = None
    if engine.bundle.bvh_template is None and (content is None or content.skeleton is None) and \
            (np.asarray(engine.bundle.parents) >= 0).any() and (skeleton != "style" or style is None
                                                                 or style.skeleton is None):
        return _bvh_from_pose(engine, positions, fps, content, skeleton, style, units, up, angles)
    if skeleton == "style":
        if style is None or style.skeleton is None:
            raise FormatError(style.source if style is not None else None,
                              "--skeleton style needs a BVH or FBX style clip (its file skeleton is written)")
        target, to_units, to_up, rig = style.skeleton, style.units, style.up_axis, style
        joints = style_joints
        if content is not None and content.skeleton is not None and content.skeleton.names == target.names:
            prior, _ = prior_channels(content, len(positions))  # same topology: B's rotations as prior
    elif content is not None and content.skeleton is not None:
        target, to_units, to_up, joints, rig = (content.skeleton, content.units, content.up_axis, content_joints,
                                                content)
        if cache is not None:
            prior, prior_t, prior_m = cache.prior(content, len(positions))
        else:
            prior, prior_t = prior_channels(content, len(positions))
    elif engine.bundle.bvh_template:
        target, to_units, to_up = skeleton_from_dict(engine.bundle.bvh_template), engine.bundle.units, "y"
        joints = None
    else:
        raise FormatError(None, "cannot write a rig (BVH, FBX, GLB): the model's joints are unconnected markers "
                                "(no bones); write .csv, .c3d or .npz instead")
    positions = convert_space(positions, units, up, to_units, to_up, engine.bundle.norm)
    if joints is None:
        joints = [target.names[find_joint(target.names, n)] for n in engine.bundle.joint_names]
    kept = [k for k, name in enumerate(joints) if name is not None]
    names, positions = [joints[k] for k in kept], positions[:, kept]
    twice = next((name for name in names if target.names.count(name) > 1), None)
    if twice is not None:  # (the solver targets the rig's joints by name: it failed in a traceback)
        raise FormatError(rig.source if rig is not None else None,
                          f"two joints of the rig are named '{twice}': rename one to write an output onto this rig")
    floors = None
    if rig is not None:
        toes = [joints[k] for k in toe_indices(engine.bundle.joint_names) if joints[k] is not None]
        floors = toe_floors(rig, target, names, toes, positions, to_up, cache)
        hips = joints[root_joint(engine.bundle.parents)]
        if prior_t is not None and rig is content and hips in names:
            prior_t = root_with_the_hips(prior_t, target, content, hips, positions[:, names.index(hips)], to_up)
    feet = tuple(joints[f] for f in foot_indices(engine.bundle.joint_names) if joints[f] is not None)
    hinges, knees = rig_hinges(engine.bundle.joint_names, joints)
    return IKTask(IKClip(positions, prior, prior_t, prior_m, fps, floors), names, target,
                  "targets" if skeleton == "generated" else "skeleton", to_units, to_up, angles, feet, hinges, knees)


# A rig root outside the model (Bandai-Namco's joint_Root, an Unreal mannequin's root) that goes at least this share of
# its hips' way, first frame to last, along the floor carries the root motion: the output's goes with its hips.
ROOT_MOTION = 0.5


def root_with_the_hips(prior_t: np.ndarray, target: BvhSkeleton, content: Motion, hips: str, goal: np.ndarray,
                       up: str) -> np.ndarray:
    """The inverse kinematics prior's translations [T, J, 3] with a travelling rig root (`ROOT_MOTION`; a root the
    model has no joint for, with position channels) moved along the floor as the output's hips (`goal` [T, 3]) move
    away from the content's: it kept the content clip's path (4 of the 174 Bandai-Namco dataset-1 takes: the
    output's hips ended 1.2 m from a root a game engine takes the root motion from). Otherwise as they are."""
    names = content.joint_names
    root = root_joint(target.parents)
    if target.names[root] == hips or not target.channels[root] or not any(
            c.lower().endswith("position") for c in target.channels[root]) or hips not in names:
        return prior_t
    _, floor = floor_axes(up)
    ends = content.positions[[0, -1]][:, [names.index(target.names[root]), names.index(hips)]][..., floor]
    root_way, hips_way = (float(np.linalg.norm(ends[1, k] - ends[0, k])) for k in (0, 1))
    if not hips_way or root_way < ROOT_MOTION * hips_way:
        return prior_t
    own = [content.positions[:, [names.index(target.names[root]), names.index(hips)]]]
    (path,) = resample_blocks([own], content.n_frames, len(goal))
    out = np.array(prior_t, copy=True)
    out[:, root, floor] = (path[:, 0] + goal - path[:, 1])[:, floor]
    return out


def toe_floors(rig: Motion, target: BvhSkeleton, names: list[str], toes: list[str], positions: np.ndarray,
               up: str, cache: PriorCache | None = None) -> dict[str, float]:
    """The heights (along `up`) that the points past a rig's toes keep at or above (`IKClip.floors`): such a point
    (a toe's end: a JOINT outside the model with no target between it and a toe, or the End Site of a toe or of
    such a joint) keeps the content's toe rotation, and a foot pitched otherwise put it through the floor (LAFAN1
    Geno's RightToeBaseEnd 2.5 cm, a Mixamo toe's End Site 7.5 cm). Each stays on the output's floor
    (`floor_height` of its targets `positions`, the rig's joints `names`), or as far under it as the rig's own clip
    puts it (Geno's bind pose: that joint 0.9 cm under the floor its toe stands on: `content_depths`, read once per
    rig clip through `cache`)."""
    index = {name: j for j, name in enumerate(target.names)}
    mapped, toe = {index[n] for n in names}, {index[n] for n in toes if n in index}
    past = []
    for j in range(len(target.names)):
        above = int(target.parents[j])
        while above >= 0 and above not in mapped:
            above = int(target.parents[above])
        if j not in mapped and above in toe:
            past.append(j)
    ends = [target.end_site_name(j) for j in sorted(toe.union(past)) if target.end_sites[j] is not None
            and np.any(target.end_sites[j])]  # (an End Site on its joint, offset 0, is that joint)
    points = [target.names[j] for j in past] + ends
    own = set(rig.joint_names)
    if not points or any(name not in own for name in [target.names[j] for j in past] + names):
        return {}
    axis = "xyz".index(up.lower())
    depths = cache.depths(rig, names, points, axis) if cache is not None else content_depths(rig, names, points, axis)
    floor = floor_height(positions, list(range(len(names))), axis)
    return {name: floor + float(depth) for name, depth in zip(points, depths)}


def content_depths(rig: Motion, names: list[str], points: list[str], axis: int) -> np.ndarray:
    """How far under its floor (`floor_height` of its joints `names`) a rig's own clip holds each of `points` [P],
    its joints or End Sites ("<joint>_End", where its channels put them: `end_site_points`), 0 where on or above it:
    the lower levels `toe_floors` allows."""
    own = {name: j for j, name in enumerate(rig.joint_names)}
    rig_floor = floor_height(rig.positions, [own[n] for n in names], axis)
    ends = {rig.skeleton.end_site_name(j): j for j, site in enumerate(rig.skeleton.end_sites) if site is not None}
    tip = {p: k for k, p in enumerate(p for p in points if p not in own)}
    sites = end_site_points(rig, [ends[p] for p in tip]) if tip else None
    levels = np.array([floor_height(rig.positions, [own[p]], axis) if p in own else
                       floor_height(sites, [tip[p]], axis) for p in points])
    return np.fmin(0.0, levels - rig_floor)


def _bvh_from_pose(engine: Engine, positions, fps, content, skeleton, style, units, up, angles) -> IKTask:
    """BVH output for models trained on joint positions with a hierarchy but no BVH (e.g. MHAD skeletal CSV):
    the rest pose is frame 0 of the body the choice names (generated output, content clip or style clip). A clip
    without the model's joints (a lab marker clip under a canonical-body model) gives the output's own frame 0,
    which is on that clip's body already (`shape_body`)."""
    names = list(engine.bundle.joint_names)
    source = {"content": content, "style": style}.get(skeleton)
    index = [find_joint(source.joint_names, n) for n in names] if source is not None else [None]
    if None not in index:
        pose = source.positions[0, index]
        pose = convert_space(pose, source.units, source.up_axis, units, up, engine.bundle.norm)
    else:
        pose = positions[0]
    target = skeleton_from_pose(names, engine.bundle.parents, pose)
    return IKTask(IKClip(positions, fps=fps), names, target, "targets" if skeleton == "generated" else "skeleton",
                  units, up, angles, tuple(names[f] for f in foot_indices(names)),
                  *rig_hinges(names, names))


def rig_hinges(model_names: list[str], rig_names: list) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the rig's names of the model's elbows, of its knees: `IKTask.hinges`, `knees`), by the rig's name of each
    model joint (`rig_names`, None where the rig has none)."""
    return tuple(tuple(rig_names[h] for h in hinge_indices(model_names, kind) if rig_names[h] is not None)
                 for kind in (HINGE_JOINTS, KNEE_JOINTS))


def shape_body(engine: Engine, clips: list[np.ndarray], bodies: list, up_axes: list[str]) -> list[np.ndarray]:
    """Each clip [T, J, 3] on its body [J] (`output_body`), or without one (None) rigid at its generated bones'
    time-median lengths (the generator's bones wobble by a few percent; a body's do not); the clips' bones put at
    their lengths together (end to end), each as alone. A body with longer or shorter legs than the generated one
    also moves its root that much farther (steps follow leg length, the retargeting rule), so the feet do not
    slide."""
    if not clips:
        return []
    parents = body_parents(engine)
    lengths = [len(clip) for clip in clips]
    positions = np.concatenate(clips)
    measured = body_lengths(positions, parents, lengths=lengths)
    targets = np.stack([measured[k] if body is None else np.asarray(body, np.float64) for k, body in enumerate(bodies)])
    shaped = with_bone_lengths(positions, parents, np.repeat(targets, lengths, axis=0))
    out = []
    for k, (frames, clip, body, up) in enumerate(zip(clip_slices(len(shaped), lengths), clips, bodies, up_axes,
                                                     strict=True)):
        rows = shaped[frames]
        if body is not None:
            ratio = leg_ratio(measured[k], body, parents, foot_indices(engine.bundle.joint_names))
            rows = scale_root_path(rows, ratio, parents, float(clip[..., "xyz".index(up.lower())].min()), up)
        out.append(rows)
    return out


def output_body(engine: Engine, skeleton: str, class_code: np.ndarray, units: str, styles: list = (),
                content_clip: Clip | None = None, weights: list[float] | None = None,
                frame=None) -> np.ndarray | None:
    """The bone lengths [J] (in `units`) an output is written with. skeleton "generated": the body the class code
    stands for (the bundle's body read-out, `Bundle.predict_body`; None for bundles without one, which keep the
    generated bones' time-median lengths); "content": the content clip's; "style": the style clips' (weighted
    like their class codes; a style given by its label has no body, so it is refused), but the first one's alone
    where it has a rig, which the output is written on at its offsets (`ik_task`: on a mix of a Xia and a
    Bandai-Namco clip's bodies the Xia rig was solved 5 cm off on average, 15 cm at most). `frame`: the canonical
    frame of a label-only sample (a canonical-body read-out is in leg lengths)."""
    if skeleton == "content":
        return body_of(engine, content_clip, units)
    if skeleton == "style":
        if any(not isinstance(c, Clip) for c in styles):
            option, who = (("--skeleton style (a person model's auto)", "that person") if engine.class_is_identity
                           else ("--skeleton style", "that style"))
            raise FormatError(None, f"{option} takes the style clip's body, and a style name has none: give a clip of "
                                    f"{who}, or --skeleton generated (the body the name's class code stands for) or "
                                    "--skeleton content")
        if styles[0].motion.skeleton is not None:
            return body_of(engine, styles[0], units)
        w = np.asarray(weights if weights else [1.0] * len(styles), float)
        bodies = np.stack([body_of(engine, c, units) for c in styles])
        return (w[:, None] * bodies).sum(0) / w.sum()
    lengths = engine.bundle.predict_body(np.asarray(class_code)[None])
    if lengths is None:
        return None
    if engine.canonical:  # leg lengths: on the content clip's leg (or a sample's nominal one)
        frame = content_clip.frame if content_clip is not None else frame
        return lengths[0] * (frame.leg_length if frame is not None else 1.0)
    norm = engine.bundle.norm
    src, dst = metres_per_unit(engine.bundle.body["units"], norm), metres_per_unit(units, norm)
    return lengths[0] * (src / dst) if src and dst and units != engine.bundle.body["units"] else lengths[0]


def body_of(engine: Engine, clip: Clip, units: str) -> np.ndarray:
    """A prepared clip's model-joint bone lengths in `units` (the output's)."""
    lengths = clip.body
    src, dst = metres_per_unit(clip.motion.units, engine.bundle.norm), metres_per_unit(units, engine.bundle.norm)
    return lengths * (src / dst) if src and dst and clip.motion.units != units else lengths


# A generated output whose weight-bearing foot still slides once locked, faster than this (m/s, `support_speed`)
# and than its content clip's own foot does, travels as far as its steps carry it instead: the walks the generator
# steps too short for their path (0.2-1.8 m/s on other rigs' content clips, against 0.00-0.01 where the locking
# holds the feet; a real run's landing foot moves 0.3 m/s by this measure; docs/RESULTS.md (s)).
STILL_SLIDING = 0.1
# ... and one with a foot on the floor on this share of frames fewer than its content clip is first put on its feet
# (`on_the_ground`): the styles learnt from a few short takes float over most of a walk (no foot within 2 cm on
# 60-90 % of the frames, real walks 0 %). (At 0.25 the Bandai styles' walks were lowered too, some floating on a
# quarter of their frames, and the nearest-real judge's style fell 0.04-0.08 on five rigs.) One that still slides
# once carried by its steps, with a foot on the floor less often than its content clip's, is put on its feet too:
# with no foot down its support had nothing to stand on (--strength 2 and --transfer residual on CMU rigs slid
# 0.4-0.9 m/s, a foot down on 18-42 % of frames against the content's 53-100 %).
HOVERING = 0.5
# ... and one that slides yet is carried and locked again, by each of STILL_STEPS in turn while it still slides (the
# seconds its steps are smoothed over, `contacts.SUPPORT_SMOOTH` 0.1 the first time; the speed in m/s below which a
# foot joint near its floor is on it, `CONTACT_SPEED` 0.5 the first time). Under --strength 1.5-2 a run's or a
# jump's stance foot slides 1-4 m/s and the support passes to the other foot within a few frames: smoothed over
# 0.1 s, each such change was spread over a run's whole stance, and the carried stance foot still slid 0.5-2 m/s,
# too fast to be found as a contact and locked (Xia proud run at 2: 0.69 m/s carried, 0.72 written).
# `benchmarks/bench_slide.py --strengths 1.5,2 --styles elderly,proud,sexy,childish --seeds 0,1 --wide`: 146 of 160
# outputs slid faster than their content allows; with these two passes 2 (both under the limit before the floor
# step; `Stylizer.locked_on_the_floor` now takes them: 0), the changed outputs' joint acceleration x1.06 (median),
# root speed x1.07. At strength 1 (--strengths 1 --styles <all 19> --seeds 0 --wide): 89 of 190 -> 1, x1.08. The first
# pass alone: 36, x1.05; one pass of 0.05 s and 2 m/s: 2, x1.14 (and the five walks at strength 1 that slid, on the
# HumanIK, CMU and Mixamo rigs, x1.10-1.55 against x1.03-1.22); 0.03 s and 0.5 m/s: 27, x1.14.
STILL_STEPS = ((SUPPORT_SMOOTH, 1.0), (0.05, 2.0))


# A content clip's gait is read from at most GAIT_WINDOWS windows of GAIT_WINDOW seconds spread over it: a
# 212,880-frame take read whole held 47 MiB more at the peak of its stylize.
GAIT_WINDOWS, GAIT_WINDOW = 16, 2.0


class Gait(NamedTuple):
    """What a content clip's feet do, which its output's may do too: how fast the weight-bearing foot slides (m/s,
    the median over frames; None where no clip says) and the share of frames some foot is on the floor (0 where no
    clip says: a label sample's is its label's takes', `Stylizer.label_gait`, 0 for a jump, which keeps its
    flight)."""

    slide: float | None = None
    grounded: float = 0.0

    @property
    def allowed(self) -> float:
        """How fast an output's weight-bearing foot may slide (m/s): its content's, at least `STILL_SLIDING`."""
        return max(STILL_SLIDING, self.slide or 0.0)


def fix_feet(engine: Engine, clips: list[np.ndarray], fps: list[float], units: list[str],
             up_axes: list[str], gaits: list[Gait] | None = None) -> list[tuple[np.ndarray, dict]]:
    """Feet locked during detected contacts (dlord.formats.body.contacts) on each clip [T, J, 3] (with its fps,
    units and up axis; the clips of one up axis at once, end to end): per clip its positions and skate before /
    after (position units per contact frame), how fast its weight-bearing foot slides (`stance_slide`, m/s; its
    content clip's: `content_stance_slide`). `gaits` (per clip, its content clip's, `content_gaits`; None: locking
    only): where the foot bearing the weight still slides faster once locked, the clip goes as far as its steps
    carry the body instead (`on_its_support`), where its feet float (or it still slides with fewer feet down than
    its content's) it is first put on them (`on_the_ground`), and it is locked again; one that slides yet is
    carried and locked again by `STILL_STEPS`."""
    from dlord.formats.body.contacts import (detect_contacts, fix_foot_skate, grounded_share,
                                             skate_per_contact_frame, support_speed)

    feet = foot_indices(engine.bundle.joint_names)
    if not feet:
        raise FormatError(None, "--fix-feet: the model's skeleton has no known foot joints "
                                f"(looked for {', '.join(n for pair in FOOT_JOINTS for n in pair)})")
    results: list = [None] * len(clips)
    parents = body_parents(engine)  # (markers: the derived bone tree)
    for up in dict.fromkeys(up_axes):
        members = [k for k, axis in enumerate(up_axes) if axis == up]
        lengths = [len(clips[k]) for k in members]
        positions = np.concatenate([clips[k] for k in members])
        scales = [metres_per_unit(units[k], engine.bundle.norm) or 1.0 for k in members]
        rates = [fps[k] for k in members]
        contacts = detect_contacts(positions, feet, rates, up, metres_per_unit=scales, lengths=lengths)
        fixed = fix_foot_skate(positions, contacts, feet, parents, lengths=lengths, fps=rates)
        stance = support_speed(fixed, feet, rates, up, metres_per_unit=scales, lengths=lengths)
        if gaits is not None:
            slide = np.array([gaits[k].allowed for k in members])
            grounded = np.array([gaits[k].grounded for k in members])
            sliding = stance > slide
            hovering = (grounded_share(fixed, feet, up, metres_per_unit=scales, lengths=lengths)
                        < grounded - HOVERING)
            again = sliding | hovering
            if again.any():  # (those clips alone, again)
                rows, picked = np.repeat(again, lengths), np.flatnonzero(again)
                part = _clips_of(lengths, rates, scales, picked)
                held, held_contacts, locked, stance[picked], down = _carried_and_locked(
                    positions[rows], hovering[picked], feet, parents, up, part)
                # those that still slide, alone: with fewer feet down than their content's, put on their feet and
                # carried again (no foot down for the support to stand on); then any that slide yet, carried and
                # locked again by `STILL_STEPS`
                for lower, steps in ((True, (SUPPORT_SMOOTH, CONTACT_SPEED)), *((False, step) for step in STILL_STEPS)):
                    still = (stance[picked] > slide[picked]) & ((down < grounded[picked]) if lower else True)
                    if still.any():
                        again_rows = np.repeat(still, part["lengths"])
                        sub = _clips_of(part["lengths"], part["rates"], part["scales"], np.flatnonzero(still))
                        held[again_rows], held_contacts[again_rows], locked[again_rows], stance[picked[still]], \
                            down[still] = _carried_and_locked(held[again_rows], np.full(len(sub["lengths"]), lower),
                                                              feet, parents, up, sub, *steps)
                contacts[rows], fixed[rows] = held_contacts, locked  # (both this call's own arrays)
        before, after = (skate_per_contact_frame(p, contacts, feet, up, lengths) for p in (positions, fixed))
        for n, (k, rows) in enumerate(zip(members, clip_slices(len(fixed), lengths))):
            results[k] = fixed[rows], {"skate_before": float(before[n]), "skate_after": float(after[n]),
                                       "contact_frames": int(contacts[rows].sum()), "stance_slide": float(stance[n])}
            if gaits is not None and gaits[k].slide is not None:
                results[k][1]["content_stance_slide"] = gaits[k].slide
    return results


def _clips_of(lengths: list, rates: list, scales: list, picked) -> dict:
    """Some of clips laid end to end (`picked`): their lengths, rates and metres per unit."""
    return {key: [values[n] for n in picked] for key, values in
            (("lengths", lengths), ("rates", rates), ("scales", scales))}


def _carried_and_locked(clips: np.ndarray, lower: np.ndarray, feet: list[int], parents, up: str, part: dict,
                        smooth: float = SUPPORT_SMOOTH, contact_speed: float = CONTACT_SPEED) -> tuple:
    """Clips end to end (`part`, `_clips_of`) put on their feet where `lower` says (per clip, `on_the_ground`),
    moved as far as their steps carry them (`on_its_support`, the steps smoothed over `smooth` seconds), and their
    feet locked where a foot joint near its floor moves slower than `contact_speed` m/s: (the carried positions,
    their contacts, the locked positions, how fast each one's stance foot slides and its share of grounded
    frames)."""
    from dlord.formats.body.contacts import (detect_contacts, fix_foot_skate, grounded_share, on_its_support,
                                             on_the_ground, support_speed)

    measure = {"metres_per_unit": part["scales"], "lengths": part["lengths"]}
    if lower.any():  # (those clips alone)
        rows = np.repeat(lower, part["lengths"])
        low = _clips_of(part["lengths"], part["rates"], part["scales"], np.flatnonzero(lower))
        clips = np.array(clips, np.float64)
        clips[rows] = on_the_ground(clips[rows], feet, low["rates"], up, metres_per_unit=low["scales"],
                                    lengths=low["lengths"])
    carried = on_its_support(clips, feet, part["rates"], up, smooth=smooth, **measure)
    contacts = detect_contacts(carried, feet, part["rates"], up, velocity_thresh=contact_speed, **measure)
    locked = fix_foot_skate(carried, contacts, feet, parents, lengths=part["lengths"], fps=part["rates"])
    return (carried, contacts, locked, support_speed(locked, feet, part["rates"], up, **measure),
            grounded_share(locked, feet, up, **measure))


def content_gaits(engine: Engine, contents: list[Motion | None], joints: list) -> list[Gait]:
    """What each output's feet may do (`Gait`): what its content clip's own do (a run lands on a rolling foot and
    leaves the floor), `joints[k]` the content rig's name of each model joint; without a clip, `Gait()`. A batch's
    at once (`gaits_of`)."""
    feet = foot_indices(engine.bundle.joint_names)
    known = [k for k, (content, names) in enumerate(zip(contents, joints)) if content is not None and names is not None]
    read = gaits_of(engine, [contents[k] for k in known], [[joints[k][f] for f in feet] for k in known])
    out = [Gait()] * len(contents)
    for k, gait in zip(known, read):
        out[k] = gait
    return out


def gaits_of(engine: Engine, clips: list[Motion], feet: list[list[str | None]], grounded: bool = True) -> list[Gait]:
    """What each clip's feet do (`Gait`), read on its joints named `feet[k]` (those it has): a content clip's, and a
    written output's on the rig it is written on, by one measure (`grounded=False`: its slide alone). The clips of
    one up axis and number of feet are read end to end at once: a batch costs a few numpy calls, not a few per clip."""
    from dlord.formats.body.contacts import grounded_share, support_speed

    out = [Gait()] * len(clips)
    groups: dict = {}  # (up axis, feet) -> per clip: (its index, its points [n, F, 3], windows' lengths, rate, scale)
    for k, (clip, names) in enumerate(zip(clips, feet)):
        index = {name: j for j, name in enumerate(clip.joint_names)}
        rig = [index[name] for name in names if name in index]
        if not rig or clip.n_frames < 2:
            continue
        window = max(2, int(round(GAIT_WINDOW * clip.fps)))
        if clip.n_frames > GAIT_WINDOWS * window:  # (a long take: windows spread over it, its feet read a window
            # at a time, those frames alone taken)
            starts = np.linspace(0, clip.n_frames - window, GAIT_WINDOWS).astype(np.int64)
            points = clip.positions[np.ix_((starts[:, None] + np.arange(window)).ravel(), rig)]
            lengths = [window] * len(starts)
        else:
            points, lengths = clip.positions[:, rig], [clip.n_frames]
        scale = metres_per_unit(clip.units, engine.bundle.norm) or 1.0
        groups.setdefault((clip.up_axis, len(rig)), []).append((k, points, lengths, clip.fps, scale))
    for (up, n_feet), group in groups.items():
        lengths = [n for _, _, windows, _, _ in group for n in windows]
        per_window = [(fps, scale) for _, _, windows, fps, scale in group for _ in windows]
        points = np.concatenate([np.asarray(p, np.float64) for _, p, _, _, _ in group])
        rates, scales = (np.array(v, np.float64) for v in zip(*per_window))
        slides = support_speed(points, range(n_feet), rates, up, metres_per_unit=scales, lengths=lengths)
        shares = (grounded_share(points, range(n_feet), up, metres_per_unit=scales, lengths=lengths) if grounded
                  else np.zeros(len(lengths)))
        bounds = np.cumsum([0] + [len(windows) for _, _, windows, _, _ in group])
        for (k, *_), a, b in zip(group, bounds[:-1], bounds[1:]):
            slide, share = np.median(slides[a:b]), np.mean(shares[a:b])
            out[k] = Gait(float(slide) if np.isfinite(slide) else None, float(share) if np.isfinite(share) else 0.0)
    return out


def skeleton_from_dict(d: dict) -> BvhSkeleton:
    return BvhSkeleton(names=list(d["names"]), parents=np.asarray(d["parents"], np.int64),
                       offsets=np.asarray(d["offsets"], np.float64), channels=[list(c) for c in d["channels"]],
                       end_sites=[None if e is None else np.asarray(e, np.float64) for e in d["end_sites"]])


def prior_channels(content: Motion, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The inverse kinematics prior of a content rig for an output of `frames` frames, its angles and translations
    [frames, J, 3] resampled a block of frames at a time (`unwrapped_channels`; a long clip's channels are never
    whole in memory, only the rows the resampling reads): `resampled_prior`."""
    return resampled_prior(content, unwrapped_channels(content), frames)[:2]


def resampled_prior(content: Motion, blocks, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`unwrapped_channels` blocks of a content rig resampled to `frames`: a joint of three rotation channels
    between two of the content's frames turns from one of its rotations to the next (their quaternions blended,
    each frame's Euler angles read off the rotation), the other channels are blended as numbers (unwrapped: no
    blend crosses a 360 jump). Blending a three-channel joint's angles spun it where a file's angles jump from
    one Euler triple of a pose to the other (a Xia forearm passing its middle angle's 90 degrees: Z and X each
    turn 180 in a frame, the pose hardly moves), a whole turn about the bone in the frames in between.
    Returns (angles, translations, the three-channel joints' rotation matrices [frames, joints, 3, 3] where they
    were blended and the output is walked whole, `WINDOW`, else None). Frame 0 is the content's own."""
    n = content.n_frames
    if frames in (1, n) or n == 1:
        angles, translations = resample_blocks(blocks, n, frames)
        return angles, translations, None
    weight, (angles, after, moved, moved_after) = resample_pairs(blocks, n, frames)
    translations = blend_rows(moved, moved_after, weight)
    del moved, moved_after  # (let go of before the angles' blocks)
    joints = three_channel_joints(content.skeleton)
    turned = np.empty((frames, len(joints), 3, 3)) if frames <= WINDOW else None
    first = angles[0, joints]  # (frame 0: the content's own angles, kept)
    for start in range(0, frames, BLEND_FRAMES):  # (a block of output frames at a time)
        rows = slice(start, start + BLEND_FRAMES)
        ends = [matrix_to_quaternion(local_rotation_matrices(content.skeleton, a[rows][:, joints], joints))
                for a in (angles, after)]
        ends[1] *= np.where(np.sum(ends[0] * ends[1], axis=-1, keepdims=True) < 0, -1.0, 1.0)  # (the short way)
        w = weight[rows, None, None]
        matrices = quaternion_to_matrix((1.0 - w) * ends[0] + w * ends[1])
        angles[rows] = blend_rows(angles[rows], after[rows], weight[rows])
        angles[rows, joints] = local_euler(content.skeleton, matrices, joints)
        if turned is not None:
            turned[rows] = matrices
    angles[0, joints] = first
    return angles, translations, turned


def _joint_major_prior(skeleton: BvhSkeleton, angles: np.ndarray, turned: np.ndarray | None) -> np.ndarray:
    """The prior's rotation matrices, joint-major [J, 3, 3, T] (`joint_major`): the three-channel joints' blended
    rotations where `resampled_prior` gave them, the other joints' from their angles."""
    if turned is None:
        return joint_major(local_rotation_matrices(skeleton, angles))
    joints = three_channel_joints(skeleton)
    others = sorted(set(range(len(skeleton.names))) - set(joints))
    out = np.empty((len(skeleton.names), 3, 3, len(angles)))
    out[joints] = turned.transpose(1, 2, 3, 0)
    out[joints, ..., 0] = local_rotation_matrices(skeleton, angles[:1, joints], joints)[0]  # frame 0: its angles
    if others:
        out[others] = local_rotation_matrices(skeleton, angles[:, others], others).transpose(1, 2, 3, 0)
    return out


def unwrapped_channels(content: Motion):
    """A content rig's Euler angles unwrapped over time (float64 degrees) and its translations (float32), [n, J, 3]
    each, a block of frames at a time. The channels are taken in float32, what `dlord stylize` used to keep them in
    (a prior needs no more). A clip read without them (`read_bvh(channels=False)`: `dlord stylize` holds a content
    clip's positions only) has them read again from its file."""
    state = None
    for translations, rotations in channel_blocks(content):
        radians, state = _unwrap(np.deg2rad(np.asarray(rotations, np.float32).astype(np.float64)), state)
        yield np.rad2deg(radians), np.asarray(translations, np.float32)


def _unwrap(radians: np.ndarray, state: tuple | None) -> tuple[np.ndarray, tuple]:
    """np.unwrap(axis=0) of a block of frames [m, ...] that continues the blocks before it: the numbers of the whole
    clip at once. `state`: what the call on the block before returned (None for the first block); numpy's steps,
    its running sum of corrections carried from block to block (so the additions are the same, in the same order)."""
    if state is None:  # the clip's first frame stays as it is
        rest, state = _unwrap(radians[1:], (radians[:1], np.zeros_like(radians[:1])))
        return np.concatenate([radians[:1], rest]), state
    last, total = state
    steps = np.diff(np.concatenate([last, radians]), axis=0)
    wrapped = np.mod(steps + np.pi, 2 * np.pi) - np.pi
    np.copyto(wrapped, np.pi, where=(wrapped == -np.pi) & (steps > 0))
    fix = wrapped - steps
    np.copyto(fix, 0, where=abs(steps) < np.pi)
    totals = np.concatenate([total, fix]).cumsum(axis=0)
    return radians + totals[1:], (radians[-1:] if len(radians) else last, totals[-1:])


@dataclass
class OutputFile:
    """One output for `write_outputs`: generated positions [T, J, 3] (in `units` / `up_axis`), the file to write
    them to, and what decides how (see `write_outputs`)."""

    positions: np.ndarray
    path: str
    fps: float
    units: str
    up_axis: str
    content: Motion | None = None
    source: str = ""
    style: Motion | None = None
    body: np.ndarray | None = None
    content_joints: list | None = None
    style_joints: list | None = None
    shaped: bool = False
    markers: MarkerAttachment | None = None


def write_outputs(engine: Engine, outputs: list[OutputFile], skeleton: str = "generated",
                  cache: PriorCache | None = None) -> list[tuple[dict, Motion] | FormatError]:
    """Write generated positions (in each output's `units` / `up_axis`) to its `path` by extension; '-' streams CSV
    to stdout. Outputs solved onto one rig share their inverse kinematics (`solve_tasks`).

    skeleton: which bone lengths the files carry: "generated" (the body the class code stands for, `body`
    from `output_body`, or without one each generated bone at its time-median length), "style" (the style
    clip's body) or "content" (the content clip's); for BVH see `ik_task`, for position formats `body` gives
    the chosen body's bone lengths [J]; `shaped`: the positions are on that body already (`Stylizer.place`
    shapes the body before locking the feet, which keeps every bone length), so they are not shaped again;
    `cache`: the content rig's prior shared between outputs (`PriorCache`, `Stylizer.write_many`).
    A canonical-body model's output on a BVH content rig is solved onto that rig for every format, so a position
    file carries the content file's joints too; on a lab marker content clip (`markers`) a position file carries
    that clip's markers. Each output's result is (what was written: path, frames, fps, and
    on a rig the IK fit error; the written Motion), or the FormatError that kept it from being written (an
    unknown extension, a rig it cannot go on, a file that cannot be written): one bad output stops no other."""
    results: list = [None] * len(outputs)
    tasks: dict[int, IKTask] = {}  # output -> its inverse kinematics
    for k, out in enumerate(outputs):
        try:
            ext = _extension(out.path)  # (checked before anything is solved)
            positions = np.asarray(out.positions, np.float32) if out.shaped else out.positions  # what shaping returns
            if ext in WITH_ROTATIONS or (engine.canonical and out.content is not None and out.content.skeleton is not None):
                if out.body is not None and not out.shaped:  # IK onto targets on the chosen body (the skeleton of
                    # "generated" is their bones)
                    positions = shape_body(engine, [positions], [out.body], [out.up_axis])[0]
                tasks[k] = ik_task(engine, positions, out.fps, out.content, skeleton, out.style, out.content_joints,
                                   out.style_joints, cache, angles=ext in WITH_ROTATIONS, space=(out.units, out.up_axis))
            else:
                shaped = positions if out.shaped else shape_body(engine, [positions], [out.body], [out.up_axis])[0]
                results[k] = (markers_motion(shaped, out.markers, out.fps, out.units, out.up_axis, out.source,
                                             out.content)
                              if out.markers is not None else
                              positions_motion(engine, shaped, out.fps, out.units, out.up_axis, out.source))
        except FormatError as exc:
            results[k] = exc
    threaded = len(outputs) > 1 and all(out.path != "-" for out in outputs)
    pool = ThreadPoolExecutor(min(WRITERS, len(outputs))) if threaded else None
    writing = {}  # output -> its file's FormatError or None (threaded: a future of it)
    try:
        keys = list(tasks)
        ready = [(k, results[k]) for k in range(len(outputs)) if k not in tasks]
        solved = ((keys[m], motion) for m, motion in solve_tasks(list(tasks.values())))
        for k, motion in itertools.chain(ready, solved):  # each output's file started once its Motion is final
            if isinstance(motion, FormatError):
                continue
            results[k] = _written(engine, outputs[k], motion, tasks.get(k), skeleton)
            if pool is not None:
                writing[k] = pool.submit(_write_file, results[k][1], outputs[k].path)
        if pool is None:  # one file, or CSV on stdout among them: one after another, in order
            writing = {k: _write_file(results[k][1], outputs[k].path) for k in range(len(outputs))
                       if not isinstance(results[k], FormatError)}
        _with_stance_slides(engine, results, [tasks[k].feet if k in tasks else None for k in range(len(outputs))])
        for k, error in writing.items():
            error = error.result() if pool is not None else error
            if error is not None:
                results[k] = error
    finally:  # (an interrupt: the files being written are finished, the rest not started)
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    return results


WRITERS = 4  # files written at once: each waits ~1 ms for its fsync (atomic_path), the others meanwhile write
# (numpy and the disk calls let go of the GIL) and the next outputs are solved


def _written(engine: Engine, out: OutputFile, motion: Motion, task: IKTask | None, skeleton: str) -> tuple:
    """(what is written: path, frames, fps, on a rig the IK fit error; the Motion to write) of an output whose
    Motion is final (`task`: its inverse kinematics, None for positions as generated)."""
    fps = frame_rate(out.fps) if _extension(out.path) == "fbx" else out.fps  # (an FBX's: a BVH's rounded Frame
    # Time as the whole rate it stands for, 120 for 120.0048)
    info = {"path": out.path, "frames": int(len(out.positions)), "fps": float(fps), "skeleton": skeleton}
    if task is not None:
        motion.source = out.source
        info.update(_ik_error(engine, motion))
        if not task.angles:  # a position file: the rig's joints as positions
            motion = Motion(motion.positions, list(motion.joint_names), np.asarray(motion.parents), out.fps,
                            motion.units, motion.up_axis, out.source)
    info["joints"] = motion.n_joints
    return info, motion


def _with_stance_slides(engine: Engine, results: list, feet: list[list[str] | None]) -> None:
    """Each written output's `stance_slide` in its info, read on the file (the inverse kinematics and the floor
    move feet after they are locked; a marker file's markers are no feet, and its model joints' figure stands),
    all at once (`gaits_of`); `feet`: per output its rig's foot joints, None for the model's own."""
    model_feet = [engine.bundle.joint_names[f] for f in foot_indices(engine.bundle.joint_names)]
    written = [k for k, r in enumerate(results) if not isinstance(r, FormatError)]
    gaits = gaits_of(engine, [results[k][1] for k in written],
                     [model_feet if feet[k] is None else feet[k] for k in written], grounded=False)
    for k, gait in zip(written, gaits):
        if gait.slide is not None:
            results[k][0]["stance_slide"] = gait.slide


def _write_file(motion: Motion, path: str) -> FormatError | None:
    """Write a motion by the path's extension ('-': CSV on stdout): None, or the FormatError that kept it."""
    from dlord import formats

    try:
        formats.write(motion, path, format="csv" if path == "-" else None)
    except FormatError as exc:
        return exc
    return None


def _extension(path: str) -> str:
    """The format `path` is written in by its extension (CSV for '-'); FormatError for one dlord cannot write."""
    ext = "csv" if path == "-" else Path(path).suffix.lower().lstrip(".")
    choose = ", ".join("." + e for e in WRITABLE)
    if not ext:  # (a folder given as -o, or a name without an extension)
        raise FormatError(path, f"give an output file name with its format's extension ({choose})")
    if ext not in WRITABLE:
        raise FormatError(path, f"cannot write '.{ext}' (choose from {choose})")
    return ext


def _ik_error(engine: Engine, motion: Motion) -> dict:
    """A solved motion's fit error for the written info: in its units and, where they are known, in cm."""
    error = {"ik_error_mean": float(motion.meta["ik_error"]["mean"]),
             "ik_error_max": float(motion.meta["ik_error"]["max"])}
    # clips of unknown units were taken as the model's (Engine.prepare), so the model's unit applies
    mpu = metres_per_unit(motion.units, engine.bundle.norm) or (
        metres_per_unit(engine.bundle.units, engine.bundle.norm) if motion.units == "unknown" else None)
    if mpu:
        error["ik_error_mean_cm"] = error["ik_error_mean"] * mpu * 100
        error["ik_error_max_cm"] = error["ik_error_max"] * mpu * 100
    return error
