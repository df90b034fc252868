"""The canonical humanoid body that "any humanoid" models read and write, and the mapping of a user's rig onto it.

The body: `CANONICAL_JOINTS`, 19 joints named where they sit (left_hip is the hip joint, the top of the thigh).
Its frame (`to_canonical`): Z-up; at frame 0 the left hip minus the right hip points along +y, so the body faces +x
(left = +y); the pelvis is over the origin at frame 0; z = 0 is the floor (the lowest ankle or toe of the clip);
lengths are in LEG LENGTHS (hip -> knee -> ankle, the mean of both legs' time-median lengths), so actors of any size
and any file unit share one representation (the head joint stands 1.6-1.9 leg lengths above the floor). Units "leg".

Mapping (`map_joints`): a user's joint map first, then the name rules of formats/body/conventions.py, then the tree
(chest = where both arms meet, spine = the joint half way from the pelvis to the chest, neck = the first joint above
the chest), then the topology: the pelvis is the first joint with three big branches, the two longest are legs, the
largest holds two arm chains and the head, and must stand upright above the legs (no quadruped); a leg's two
longest consecutive bones are thigh + shin, an arm ends where the fingers branch off (else as a leg). Sides come
from the names, else from the rest pose: left = up x forward, forward from the feet (ankle -> toe) or the travel.
A spine or neck found on a placeholder joint of no length (CMU's LowerBack, Neck) is the next joint above it that
is a bone. Spine, neck and toes are optional (NaN when the rig has none).

A joint map FILE (`read_joint_map`) is JSON, {"left_knee": "Knee.L", ...}, or CSV lines `canonical,source`
('#' comments and a `canonical,source` header allowed); the joints it names win over every rule.
"""
from __future__ import annotations

from collections import deque

import csv
import io
import json
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dlord.formats.body.conventions import match_convention
from dlord.formats.body.gaps import fill_gaps
from dlord.formats.body.geometry import (FRAME_BLOCK, body_hierarchy, bone_lengths, clip_bounds, dot_products,
                                         frame_blocks, median, nanmedian, vector_lengths)
from dlord.formats.body.joints import bare_name, body_side, find_joint
from dlord.formats.body.markersets import MarkerRules, match_markers
from dlord.formats.body.normalize import facing_yaw, rotated, up_rotation, yaw_matrix
from dlord.formats.body.rotations import axis_angle
from dlord.formats.body.units import guess_units
from dlord.formats.errors import FormatError, refuse_unless_regular, unreadable
from dlord.formats.motion import Motion

_LIMBS = (("hip", "pelvis"), ("knee", "hip"), ("ankle", "knee"), ("toe", "ankle"),
          ("shoulder", "chest"), ("elbow", "shoulder"), ("wrist", "elbow"))
CANONICAL_JOINTS: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None), ("spine", "pelvis"), ("chest", "spine"), ("neck", "chest"), ("head", "neck"),
    *((f"{side}_{joint}", parent if parent in ("pelvis", "chest") else f"{side}_{parent}")
      for side in ("left", "right") for joint, parent in _LIMBS))
CANONICAL_NAMES = tuple(name for name, _ in CANONICAL_JOINTS)
CANONICAL_PARENTS = np.array([CANONICAL_NAMES.index(p) if p else -1 for _, p in CANONICAL_JOINTS], np.int64)
OPTIONAL = ("spine", "neck", "left_toe", "right_toe")
REQUIRED = tuple(n for n in CANONICAL_NAMES if n not in OPTIONAL)
# The pelvis and legs: a clinical gait lab's lower-body marker set (Plug-in Gait's) finds these and none above them.
LOWER_BODY = ("pelvis", *(f"{side}_{joint}" for side in ("left", "right") for joint in ("hip", "knee", "ankle", "toe")))
JOINT_MAP_HINT = "pass --joint-map FILE (CSV lines 'canonical,source', e.g. 'left_knee,MyKnee_L')"


@dataclass
class JointMapping:
    """canonical joint -> source joint index, and how each was found ('rule:<convention>', 'tree', 'topology',
    'user map'); `convention` is the name table that matched (None when none did). A lab marker file's joints are
    rules over its markers instead (`markers`, formats/body/markersets.py; `indices` then empty)."""

    indices: dict[str, int]
    how: dict[str, str]
    source_names: list[str]
    convention: str | None = None
    markers: MarkerRules | None = None

    def source_name(self, canonical: str) -> str | None:
        if self.markers is not None:
            rule = self.markers.rules.get(canonical)
            return "+".join(self.source_names[i] for i in rule.markers) or None if rule is not None else None
        i = self.indices.get(canonical)
        return None if i is None else self.source_names[i]


@dataclass
class CanonicalFrame:
    """What undoes `to_canonical`: source = R_up^T (R_yaw^T (p * leg_length) + offset), in the source's units."""

    units: str
    up_axis: str
    leg_length: float
    yaw: float
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    body_shape: np.ndarray | None = None  # the rig's own body (`body_shape`), what its outputs are placed onto


# ------------------------------------------------------------------------------------------------ body shape

# A body's shape (`body_shape`, [SHAPE_SIZE]): what differs between two rigs performing one motion, as time medians.
# The torso is read as a chain of points every rig has -- the hips' midpoint, the spine joint, the shoulders'
# midpoint, the head -- whose directions are the motion and whose lengths (with the half widths of the hips and
# shoulders, and the limbs' bones) are the body's. The rig joints that stand for the pelvis, the chest and the neck
# sit where that rig puts them (Mixamo's Hips a hand above its hip joints, Bandai-Namco's level with them; the chest
# whichever spine joint the arms hang from): offsets in the hips' frame (across, forward, up towards the shoulders)
# and the shoulders' frame (up towards the head) that are the rig's convention, not motion. So is where a rig puts
# its ankle and toe joints: the feet's pitch, the ankle -> toe bone's angle below the horizontal (in the vertical
# plane the hips face) on a foot standing on the floor (radians; Bandai-Namco's 40 degrees, LAFAN1's 24, CMU's 11),
# read from the motion (the rest pose does not tell it: Bandai-Namco's and LAFAN1's toe offsets are level), but not
# as a time median: a foot's median over all frames is half its swing, which is motion (a Bandai-Namco dataset-1
# clip's 39.6-52 degrees, 47 at the median, on the rig whose feet stand at 39.6-41.6), so each foot's is the densest
# fifth of its frames' pitch (`_standing`), the mean of both feet's the shape's. NaN for a rig without toes, and in
# an older dlord's shape of 24 values (`_full_shapes`), neither of which turns a foot.
_AT = {n: k for k, n in enumerate(CANONICAL_NAMES)}
_LIMB_JOINTS = np.array([_AT[f"{side}_{j}"] for side in ("left", "right")
                         for j in ("knee", "ankle", "toe", "elbow", "wrist")])  # each one's bone from its parent
_TOE_BONES = [k for k, joint in enumerate(_LIMB_JOINTS) if CANONICAL_NAMES[joint].endswith("_toe")]  # of the limbs
SHAPE_SIZE = 25  # half widths (hips, shoulders); chain (hips -> spine -> shoulders -> head); limbs; 3 offsets; pitch
_SIZES = 15  # the lengths: scaled by a body's; then offsets, put where a body has them; then the feet's pitch
_PLACED = ("pelvis", "chest", "neck")
_PLACED_AT = [_AT[n] for n in _PLACED]
OFFSETS = slice(_SIZES, _SIZES + 3 * len(_PLACED))
PITCH = SHAPE_SIZE - 1
_READ_SIZE = SHAPE_SIZE + 1  # read per frame: the pitch of each foot
STANDING = 0.2  # the share of a clip's frames a foot is taken to stand flat on the floor in (`_standing`)


def _frame(middle, left, right, up):
    """(rotation [n, 3, 3]: columns across, forward, up; half width [n]) of a left / right pair and a point above."""
    across = left - right
    half = 0.5 * vector_lengths(across)
    across = across / np.maximum(2 * half, 1e-9)[:, None]
    upward = up - middle
    upward = upward - across * dot_products(upward, across)[:, None]
    upward = upward / np.maximum(vector_lengths(upward), 1e-9)[:, None]
    return np.stack([across, np.cross(upward, across), upward], axis=-1), half


def _unit(v):
    length = vector_lengths(v)
    return v / np.maximum(length, 1e-12)[..., None], length


def _forward(hip_across: np.ndarray) -> np.ndarray:
    """[n, 3] the horizontal direction the hips face (Z-up) of their across axes [n, 3]; zero where the hips stand
    on end (no facing)."""
    level = np.stack([hip_across[:, 1], -hip_across[:, 0], np.zeros(len(hip_across))], axis=-1)  # across x up
    return level / np.maximum(vector_lengths(level), 1e-9)[:, None]


def _pitch(directions: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Radians below the horizontal of unit directions [..., n, 3] (Z-up), in the vertical plane the hips face
    (`forward` [n, 3], `_forward`): the angle the feet are turned by (`_pitched`)."""
    return np.arctan2(-directions[..., 2], dot_products(directions, forward))


def _pitched(directions: np.ndarray, turn: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Unit directions [..., n, 3] of the feet turned `turn` [n] radians further down about their ankles, about
    the horizontal axis across the hips (`forward` [n, 3], `_forward`): their `_pitch` changes by `turn`, and
    turns add. (About the axis across each foot's own heading instead, a foot pointing near straight down --
    toe-off, a kick -- has no steady heading, and its every wobble swung the toe round a cone of the turn: the
    built-in model's toes written on the CMU rig turned up to 127 degrees in a frame.) Where the hips face
    nowhere the feet stay."""
    axis = np.cross([0.0, 0.0, 1.0], forward)  # (to the hips' left: a positive turn lowers a forward-pointing toe)
    out = (axis_angle(axis, turn) @ directions[..., None])[..., 0]
    return np.where((vector_lengths(forward) > 0.5)[..., None], out, directions)


def _full_shapes(shape) -> np.ndarray:
    """Shapes [k, SHAPE_SIZE] float64 of one shape or a stack; one of an older dlord (24 values: a bundle's or a
    cache's `norm["body_shape"]`) has no foot pitch (NaN: its feet are not turned)."""
    rows = np.atleast_2d(np.asarray(shape, np.float64))
    if rows.shape[1] == SHAPE_SIZE - 1:
        rows = np.concatenate([rows, np.full((len(rows), 1), np.nan)], axis=1)
    if rows.shape[1] != SHAPE_SIZE:
        raise ValueError(f"a body shape has {SHAPE_SIZE} values (or an older dlord's {SHAPE_SIZE - 1}), "
                         f"not {rows.shape[1]}")
    return rows


def without_pitch(shape) -> np.ndarray:
    """`shape` [SHAPE_SIZE] (or an older dlord's 24 values) with no pitch, onto which no foot turns: for a clip
    whose toes are guessed (`fill_missing` puts them as the Bandai-Namco training takes have theirs)."""
    return np.r_[_full_shapes(shape)[0, :PITCH], np.nan]


def median_shape(shapes) -> np.ndarray:
    """[SHAPE_SIZE]: the body of clips of these shapes [clips, SHAPE_SIZE] (a cache's training body): each value's
    median, the feet's pitch over the clips whose rigs have toes (NaN when none has)."""
    shapes = _full_shapes(np.asarray(shapes))
    out = np.median(shapes, axis=0)
    toes = shapes[np.isfinite(shapes[:, PITCH]), PITCH]
    out[PITCH] = np.median(toes) if len(toes) else np.nan
    return out


def _standing(pitch: np.ndarray) -> float:
    """A foot's standing pitch of its frames' pitch [n] (NaN skipped): the median of the densest fifth of them (the
    shortest range holding `STANDING` of the frames), where a foot stands still on the floor; NaN with none. An
    order statistic: a foot turned by d in every frame stands d further (`onto_body`'s invariant holds)."""
    p = np.sort(pitch[np.isfinite(pitch)])
    if not len(p):
        return np.nan
    k = max(1, int(np.ceil(STANDING * len(p))))
    start = int(np.argmin(p[k - 1:] - p[:len(p) - k + 1]))
    return float(median(p[start:start + k]))


def _read_shape(q: np.ndarray) -> dict:
    """Per frame of canonical positions, joint-major [19, n, 3] (float64, nothing collapsed; each joint's frames one
    contiguous run, ~2x faster than a frame-major clip's strided joints): the shape's values, each foot's pitch in
    place of the feet's ([n, SHAPE_SIZE + 1]; `_clip_shapes`), and the motion: hips' midpoint, the frames' across
    axes, the chain's and the limbs' directions ([10, n, 3])."""
    hips = 0.5 * (q[_AT["left_hip"]] + q[_AT["right_hip"]])
    shoulders = 0.5 * (q[_AT["left_shoulder"]] + q[_AT["right_shoulder"]])
    hip_axes, hip_half = _frame(hips, q[_AT["left_hip"]], q[_AT["right_hip"]], shoulders)
    shoulder_axes, shoulder_half = _frame(shoulders, q[_AT["left_shoulder"]], q[_AT["right_shoulder"]],
                                          q[_AT["head"]])
    chain = [_unit(b - a) for a, b in ((hips, q[_AT["spine"]]), (q[_AT["spine"]], shoulders),
                                       (shoulders, q[_AT["head"]]))]
    limbs, limb_lengths = _unit(q[_LIMB_JOINTS] - q[CANONICAL_PARENTS[_LIMB_JOINTS]])
    local = [np.einsum("tji,tj->ti", axes, q[_AT[joint]] - origin)
             for joint, axes, origin in (("pelvis", hip_axes, hips), ("chest", shoulder_axes, shoulders),
                                         ("neck", shoulder_axes, shoulders))]
    values = np.concatenate([np.stack([hip_half, shoulder_half] + [length for _, length in chain], axis=-1),
                             limb_lengths.T, *local, _pitch(limbs[_TOE_BONES], _forward(hip_axes[:, :, 0])).T],
                            axis=-1)
    return {"values": values, "hips": hips, "hip_across": hip_axes[:, :, 0], "shoulder_across": shoulder_axes[:, :, 0],
            "chain": [d for d, _ in chain], "limbs": limbs}


def _joint_major(positions: np.ndarray) -> np.ndarray:
    """[n, 19, 3] -> [19, n, 3] float64, a placeholder spine or neck of no length spread first (`_read_shape`)."""
    return np.array(spread_collapsed(positions).transpose(1, 0, 2), np.float64, order="C")


def body_shape(positions: np.ndarray, lengths=None) -> np.ndarray:
    """[SHAPE_SIZE] float64: the shape of the body canonical positions [T, 19, 3] perform on: time medians over the
    frames that have them, and the pitch the feet stand at (`_standing`; of the toes as they are: `canonical_body`
    tells a rig's guessed ones). A placeholder spine or neck of no length is spread first (`spread_collapsed`); NaN
    for a clip of no frames; of clips laid end to end (`lengths`, `geometry.clip_bounds`): [clips, SHAPE_SIZE]."""
    return _clip_shapes(_readings(positions, keep=False)[0], len(positions), lengths)


def _readings(positions: np.ndarray, keep: bool) -> tuple[np.ndarray, list | None]:
    """(the shape's values per frame [T, SHAPE_SIZE + 1] float32, each block's `_read_shape` when `keep`)."""
    values, kept = np.empty((len(positions), _READ_SIZE), np.float32), []
    for frames in frame_blocks(len(positions)):  # float64 a block of frames at a time
        read = _read_shape(_joint_major(positions[frames]))
        values[frames] = read["values"]
        if keep:
            kept.append(read)
    return values, kept if keep else None


def _clip_shapes(values: np.ndarray, n_frames: int, lengths) -> np.ndarray:
    """Each clip's shape of `_readings`' values: their medians, the mean of both feet's standing pitch (a marker's
    gap is NaN in its frames only)."""
    first, end = clip_bounds(n_frames, lengths)
    out = np.full((len(first), SHAPE_SIZE), np.nan)
    for k, (a, b) in enumerate(zip(first, end)):
        if b > a:
            out[k, :PITCH] = nanmedian(values[a:b, :PITCH], axis=0)
            out[k, PITCH] = np.mean([_standing(values[a:b, foot]) for foot in (PITCH, PITCH + 1)])
    return out[0] if lengths is None else out


def onto_body(positions: np.ndarray, shape: np.ndarray, in_place: bool = False, lengths=None,
              keep_sizes: bool = False) -> np.ndarray:
    """Canonical positions [T, 19, 3] performed on a body of `shape` (`body_shape`): the hips' midpoint where it is,
    the torso chain's and the limbs' directions kept, every length and half width scaled by the shape's over the
    clip's own (a link of no length left as it is), the pelvis, chest and neck put where the shape's rig has them,
    and each toe turned about its ankle (`_pitched`: about the axis across the hips, its length kept) by the shape's
    feet's pitch less the clip's own: where a rig puts its ankle and toe joints is its convention, and Bandai-Namco's
    40 degrees written on the CMU rig (11) stood its outputs on tiptoe, the ankle ~7 cm above a grounded toe
    (no turn where either pitch is NaN: a rig without toes, an older dlord's shape). One step both ways: reading a
    rig's clip onto the training body (a style model must not read a rig's proportions as a style), and placing an
    output onto the rig it is written on, which then reads back as it was generated: onto_body(onto_body(x, rig), s)
    = onto_body(x, s). (Placing and reading were two different steps before; outputs on the CMU rig read back with
    their neck and head moved.) keep_sizes: only the pelvis, chest and neck move (a person's body, feet included, is
    an identity model's class). `lengths`: clips laid end to end, each with its own `shape` [clips, SHAPE_SIZE].
    in_place: written into `positions` (float32), for a long clip that must not be held twice."""
    out = positions if in_place else np.array(positions, np.float32, copy=True)
    if not len(out):
        return out
    first, end = clip_bounds(len(out), lengths)
    values, kept = _readings(out, keep=len(out) <= 4 * FRAME_BLOCK)  # (a long clip's read again below)
    own = _clip_shapes(values, len(out), lengths).reshape(len(first), SHAPE_SIZE)
    shape = np.broadcast_to(_full_shapes(shape), own.shape)
    with np.errstate(invalid="ignore", divide="ignore"):  # (a clip of no frames: NaN)
        scale = np.where(keep_sizes | (own[:, :_SIZES] < COLLAPSED), 1.0, shape[:, :_SIZES] / own[:, :_SIZES])
    turn = shape[:, PITCH] - own[:, PITCH]  # each clip's toes about their ankles: to the shape's pitch
    turn = np.where(np.isfinite(turn), turn, 0.0)
    clip = np.repeat(np.arange(len(first)), end - first)
    rotate = lambda axes, offsets: np.einsum("tij,tj->ti", axes, offsets)
    for block, frames in enumerate(frame_blocks(len(out))):  # float64 a block of frames at a time
        k = clip[frames]
        read = kept[block] if kept else _read_shape(_joint_major(out[frames]))
        size = read["values"][:, :_SIZES] * scale[k]
        q = np.empty((out.shape[1], len(k), 3), np.float64)  # joint-major, as `_read_shape`
        hips = read["hips"]
        q[_AT["left_hip"]] = hips + size[:, :1] * read["hip_across"]
        q[_AT["right_hip"]] = hips - size[:, :1] * read["hip_across"]
        q[_AT["spine"]] = hips + size[:, 2:3] * read["chain"][0]
        shoulders = q[_AT["spine"]] + size[:, 3:4] * read["chain"][1]
        q[_AT["left_shoulder"]] = shoulders + size[:, 1:2] * read["shoulder_across"]
        q[_AT["right_shoulder"]] = shoulders - size[:, 1:2] * read["shoulder_across"]
        q[_AT["head"]] = shoulders + size[:, 4:5] * read["chain"][2]
        hip_axes, _ = _frame(hips, q[_AT["left_hip"]], q[_AT["right_hip"]], shoulders)
        shoulder_axes, _ = _frame(shoulders, q[_AT["left_shoulder"]], q[_AT["right_shoulder"]], q[_AT["head"]])
        for n, (joint, axes, origin) in enumerate(zip(_PLACED, (hip_axes, shoulder_axes, shoulder_axes),
                                                      (hips, shoulders, shoulders))):
            q[_AT[joint]] = origin + rotate(axes, shape[k, _SIZES + 3 * n:_SIZES + 3 * n + 3])
        if keep_sizes:  # (the others as they were: a placeholder spine stays on its pelvis)
            out[frames, _PLACED_AT] = q[_PLACED_AT].transpose(1, 0, 2)
            continue
        limbs = read["limbs"]
        limbs[_TOE_BONES] = _pitched(limbs[_TOE_BONES], turn[k], _forward(read["hip_across"]))
        for n, joint in enumerate(_LIMB_JOINTS):  # parents first
            q[joint] = q[CANONICAL_PARENTS[joint]] + size[:, 5 + n, None] * limbs[n]
        out[frames] = q.transpose(1, 0, 2)
    return out


# ------------------------------------------------------------------------------------------------ joint maps

class JointMap(dict):
    """canonical -> source joint name, read from the file `path`: read once for a run of many clips, it still names
    that file in what it says about a joint it gets wrong (a plain dict names the clip)."""

    def __init__(self, names: dict[str, str], path: str | os.PathLike):
        super().__init__(names)
        self.path = str(path)


def read_joint_map(path: str | os.PathLike) -> JointMap:
    """canonical -> source joint name from a JSON object or 2-column CSV file; FormatError naming the file."""
    path = Path(path)
    refuse_unless_regular(path, "a joint map file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(path, f"cannot read the joint map: {unreadable(exc)}") from None
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            pairs = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FormatError(path, f"not a JSON joint map ({exc})") from exc
        if not isinstance(pairs, dict) or not all(isinstance(v, str) for v in pairs.values()):
            raise FormatError(path, 'a JSON joint map is one object of names: {"left_knee": "MyKnee_L", ...}')
    else:
        pairs = {}
        for number, row in enumerate(csv.reader(io.StringIO(text)), 1):
            row = [cell.strip() for cell in row]
            if not row or not row[0] or row[0].startswith("#") or [c.lower() for c in row] == ["canonical", "source"]:
                continue
            if len(row) != 2 or not row[1]:
                raise FormatError(path, f"line {number}: expected 'canonical,source', got {','.join(row)!r}")
            pairs[row[0]] = row[1]
    unknown = sorted(set(pairs) - set(CANONICAL_NAMES))
    if unknown:
        raise FormatError(path, f"unknown canonical joints {', '.join(unknown)} (known: {', '.join(CANONICAL_NAMES)})")
    return JointMap(pairs, path)


def names_a_joint(motion: Motion, joint_map: dict[str, str] | str | os.PathLike) -> bool:
    """Whether a joint map (canonical -> rig name, or its file) names any joint of `motion`: one that names none
    is another rig's (one map may serve several rigs), or the wrong file."""
    names = (joint_map if isinstance(joint_map, dict) else read_joint_map(joint_map)).values()
    return any(find_joint(motion.joint_names, name) is not None for name in names)


def map_joints_of_run(motion: Motion, joint_map: dict[str, str] | None) -> JointMapping:
    """`map_joints` of one clip of a run given one joint map: a map naming none of this rig's joints is for another
    clip's rig, and this one maps without it when it can; one naming some of them is this rig's, and a name it gets
    wrong is refused (it was dropped whole, the joints it named right with it, without a word)."""
    try:
        return map_joints(motion, joint_map)
    except FormatError as exc:
        if joint_map is None or names_a_joint(motion, joint_map):
            raise
        try:
            return map_joints(motion)
        except FormatError:
            raise exc from None


def names_no_joint(joint_map: dict[str, str], of: str) -> str:
    """What is wrong with a joint map that names no joint of `of`, with the first names it lists."""
    names = list(joint_map.values())
    if not names:
        return f"names no joint of {of} (it lists none: an empty file?)"
    listed = ", ".join(f"'{name}'" for name in names[:3]) + (", ..." if len(names) > 3 else "")
    return f"names no joint of {of} (it lists {listed}; a map of another rig, or the wrong file?)"


def _user_indices(motion: Motion, joint_map, origin) -> dict[str, int]:
    of = motion.source or "the motion"
    if not names_a_joint(motion, joint_map):
        raise FormatError(origin, f"joint map {names_no_joint(joint_map, of)}")
    found = {}
    for canonical, source in joint_map.items():
        i = find_joint(motion.joint_names, source)
        if i is None:
            raise FormatError(origin, f"joint map names '{source}' for {canonical}, which is not a joint of {of}")
        found[canonical] = i
    return found


# ------------------------------------------------------------------------------------------------ the tree

def _hierarchy(motion: Motion) -> np.ndarray | None:
    """The file's joint tree; for markers without one, the CMU tree when they carry the CMU joint names (marker
    exports of CMU / Xia rigs, synthetic RRIS, MHAD-style C3D); else None."""
    parents = motion.parents
    if len(parents) == motion.n_joints and (parents >= 0).any():
        return parents
    tree = body_hierarchy(motion.joint_names, None, np.zeros((0, 2), np.int64))  # the CMU table, or no bones
    return tree if (tree >= 0).any() else None


def _path_up(parents: np.ndarray, joint: int) -> list[int]:
    """joint, its parent, ... up to its root."""
    path = [joint]
    while parents[path[-1]] >= 0:
        path.append(int(parents[path[-1]]))
    return path


def _rest_lengths(motion: Motion, parents: np.ndarray) -> np.ndarray:
    """Time-median bone length of each joint to its parent (0 for roots); NaN-tolerant (markers)."""
    lengths = np.zeros(len(parents))
    for j, p in enumerate(parents.tolist()):  # one bone at a time: no float64 copy of the whole clip
        if p >= 0 and motion.n_frames:
            bone = bone_lengths(motion.positions[:, [p, j]], [-1, 0])[:, 1]  # float64, NaN where a marker is missing
            with np.errstate(all="ignore"):
                lengths[j] = nanmedian(np.where(np.isfinite(bone), bone, np.nan))
    return np.where((parents >= 0) & np.isfinite(lengths), lengths, 0.0)


def _fill_from_tree(found: dict, how: dict, parents: np.ndarray, lengths: np.ndarray) -> None:
    """chest = where the two arms meet, spine = half way (by length) from pelvis to chest, neck = first joint above
    the chest towards the head, for the ones not found yet."""
    if "chest" not in found and {"left_shoulder", "right_shoulder", "pelvis"} <= set(found):
        left, right = _path_up(parents, found["left_shoulder"]), _path_up(parents, found["right_shoulder"])
        common = next((j for j in left if j in right), None)
        if common is not None and found["pelvis"] in _path_up(parents, common) and common != found["pelvis"]:
            found["chest"], how["chest"] = common, "tree"
    if "chest" in found and "pelvis" in found and "spine" not in found:
        between = _path_up(parents, found["chest"])
        between = between[1:between.index(found["pelvis"])] if found["pelvis"] in between else []
        if between:
            chain = list(reversed(between)) + [found["chest"]]  # pelvis side first
            along = np.cumsum([lengths[j] for j in chain])  # each joint's way up from the pelvis
            middle = int(np.argmin(np.abs(along[:-1] - along[-1] / 2)))
            found["spine"], how["spine"] = chain[middle], "tree"
    if "chest" in found and "head" in found and "neck" not in found:
        above = _path_up(parents, found["head"])
        if found["chest"] in above and above.index(found["chest"]) >= 2:
            found["neck"], how["neck"] = above[above.index(found["chest"]) - 1], "tree"


_TORSO_NAME = re.compile(r"spine|chest", re.IGNORECASE)


def _torso_by_name(motion: Motion, found: dict, how: dict) -> None:
    """chest and spine of a rig's joints stored without their tree (a CSV of joints another tool wrote): the rig's
    Spine* / Chest* points between the pelvis and the shoulders, the chest the one nearest the shoulders' middle,
    the spine the one nearest half way up to it (the tree gives them otherwise: a Mixamo joint CSV without its
    parents line was 'no chest (the lab marker rules find no markers for them)')."""
    if "chest" in found or not {"pelvis", "left_shoulder", "right_shoulder"} <= set(found):
        return
    taken = set(found.values())
    names = [j for j, n in enumerate(motion.joint_names) if j not in taken and _TORSO_NAME.search(bare_name(n))]
    if not names:
        return
    some = np.asarray(motion.positions[::max(1, motion.n_frames // 2000)], np.float64)  # (a long take: a sample)
    with np.errstate(all="ignore"):
        place = nanmedian(some, axis=0)  # [J, 3]
    pelvis = place[found["pelvis"]]
    shoulders = (place[found["left_shoulder"]] + place[found["right_shoulder"]]) / 2
    up = shoulders - pelvis
    height = (place[names] - pelvis) @ up / max(float(up @ up), 1e-12)  # 0 at the pelvis, 1 at the shoulders
    inside = [(j, h) for j, h in zip(names, height) if 0 < h < 1.2]
    if not inside:
        return
    chest = min(inside, key=lambda c: np.linalg.norm(place[c[0]] - shoulders))
    found["chest"], how["chest"] = chest[0], "name and place"
    below = [c for c in inside if c[1] < chest[1]]
    if "spine" not in found and below:
        found["spine"], how["spine"] = min(below, key=lambda c: abs(c[1] - chest[1] / 2))[0], "name and place"


def _children(parents: np.ndarray) -> list[list[int]]:
    kids = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[int(p)].append(j)
    return kids


def _longest_path(kids, lengths, start: int) -> tuple[float, list[int]]:
    """(length, joints from `start` down to the leaf) of the longest way down from `start` (the first child wins a
    tie). Without recursion: a valid rig may be thousands of joints deep."""
    below = [start, *_descendants(kids, start)]
    down, step = {}, {}
    for j in reversed(below):  # children before their parents
        for k in kids[j]:
            if j not in step or down[k] + lengths[k] > down[j]:
                down[j], step[j] = down[k] + lengths[k], k
        down.setdefault(j, 0.0)
    path = [start]
    while path[-1] in step:
        path.append(step[path[-1]])
    return down[start], path


def _subtree_size(kids, j: int) -> int:
    return 1 + len(_descendants(kids, j))


def _limb(path: list[int], lengths: np.ndarray, kids=None, positions=None) -> list[int] | None:
    """(top, middle, end[, next]) of a limb path, zero-length bones dropped: with `kids`, the end is the first joint
    where fingers (shorter than the bone above) branch off (a CMU clavicle outgrows the forearm); else the two longest
    consecutive bones (thigh + shin, upper arm + forearm). None when the path has fewer than two bones.
    With `positions`, roll joints are dropped first (`_without_roll_joints`)."""
    kept = [path[0]] + [j for j in path[1:] if lengths[j] > 1e-6 * max(lengths[path].max(), 1e-12)]
    if positions is not None and len(kept) > 3:
        kept = _without_roll_joints(kept, positions)
    if len(kept) < 3:
        return None
    hand = next((j for j in path[1:] if kids is not None and len(kids[j]) >= 2
                 and _longest_path(kids, lengths, j)[0] < lengths[j]), None)  # fingers, not a helper bone
    if hand is not None:
        end = max(i for i, j in enumerate(kept) if path.index(j) <= path.index(hand))
        if end >= 2:
            return kept[end - 2:end + 2]
    pair = int(np.argmax([lengths[kept[i]] + lengths[kept[i + 1]] for i in range(1, len(kept) - 1)])) + 1
    return kept[pair - 1:pair + 3]


def _without_roll_joints(chain: list[int], positions: np.ndarray) -> list[int]:
    """`chain` without the inner joints that stay on the straight line from their neighbours (within 0.5 deg) in
    every frame (roll or twist joints along a bone, MHAD's 'LeftUpLegRoll'), when some joint of it moves (its angle
    changes by > 1 deg): a living elbow is never that straight, but a still bind pose's is, so it keeps them all."""
    p = positions[:, chain].astype(np.float64)
    a, b = p[:, 1:-1] - p[:, :-2], p[:, 2:] - p[:, 1:-1]
    with np.errstate(all="ignore"):
        cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    angles = np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1, 1)))
    if not (np.ptp(angles, axis=0) > 1).any():
        return chain
    return [chain[0]] + [j for j, bend in zip(chain[1:-1], angles.max(axis=0)) if bend > 0.5] + [chain[-1]]


def _head_end(path: list[int], names: list[str]) -> int:
    """The head joint at the end of the neck chain: an exporter's end bone ('HeadTop_End', 'HeadEnd', 'Head_Nub')
    hangs above the head, so it gives its parent."""
    last = names[path[-1]].lower()
    return path[-2] if len(path) > 1 and last.endswith(("end", "nub", "top", "site")) else path[-1]


def _big_branches(kids, lengths, j: int) -> list[tuple[float, int, list[int]]]:
    """(chain length, child, longest path) of the children of j whose subtree has at least three joints."""
    paths = {k: _longest_path(kids, lengths, k) for k in kids[j] if _subtree_size(kids, k) >= 3}
    return sorted((length + lengths[k], k, path) for k, (length, path) in paths.items())


def _topology(motion: Motion, parents: np.ndarray, lengths: np.ndarray) -> tuple[dict[str, int], str]:
    """Canonical joints from the tree alone (sides from names or the rest pose); ({}, why) when it is no humanoid."""
    kids = _children(parents)
    from_roots = [j for root in np.flatnonzero(parents < 0) for j in [int(root)] + _descendants(kids, int(root))]
    pelvis = next((j for j in from_roots if len(_big_branches(kids, lengths, j)) >= 3), None)
    if pelvis is None:
        return {}, "no joint has the three branches of two legs and a spine"
    branches = _big_branches(kids, lengths, pelvis)
    trunk = max(branches, key=lambda b: _subtree_size(kids, b[1]))
    legs = sorted((b for b in branches if b is not trunk), reverse=True)[:2]
    chest = next((j for j in [trunk[1]] + _descendants(kids, trunk[1])
                  if len(_big_branches(kids, lengths, j)) >= 2 and len(kids[j]) >= 3), None)
    arms = sorted(_big_branches(kids, lengths, chest), reverse=True)[:2] if chest is not None else []
    if not arms or legs[1][0] < 0.75 * legs[0][0] or arms[1][0] < 0.75 * arms[0][0]:
        return {}, "no pair of legs and pair of arms of similar lengths"
    head_path = max((_longest_path(kids, lengths, k) for k in kids[chest] if k not in (arms[0][1], arms[1][1])),
                    default=(0.0, []))[1]
    p = motion.positions
    limbs = [_limb([pelvis] + b[2], lengths, None, p) for b in legs] + [_limb(b[2], lengths, kids, p) for b in arms]
    if any(limb is None for limb in limbs) or not head_path:
        return {}, "a leg or arm chain has fewer than two bones"
    found = {"pelvis": pelvis, "chest": chest, "head": _head_end(head_path, motion.joint_names)}
    p = motion.positions.astype(np.float64)
    legs_down = nanmedian(p[:, [limbs[0][2], limbs[1][2]]].mean(axis=1) - p[:, pelvis], axis=0)
    spine_up = nanmedian(p[:, chest] - p[:, pelvis], axis=0)
    if not -(spine_up @ legs_down) > 0.4 * np.linalg.norm(spine_up) * np.linalg.norm(legs_down):  # < 66 deg
        return {}, "the trunk does not stand upright above the legs (a four-legged rig?)"
    sides = _sides(motion, limbs, found["head"])
    if sides is None:
        return {}, "cannot tell left from right (no side in the names, no toes, no travel)"
    for limb, side, names in zip(limbs, sides, (("hip", "knee", "ankle", "toe"),) * 2 +
                                 (("shoulder", "elbow", "wrist"),) * 2):
        found.update({f"{side}_{n}": j for n, j in zip(names, limb)})
    return found, ""


def _descendants(kids, j: int) -> list[int]:
    """Every joint below `j`, breadth first (each after its parent)."""
    out, queue = [], deque(kids[j])
    while queue:
        k = queue.popleft()
        out.append(k)
        queue.extend(kids[k])
    return out


def _sides(motion: Motion, limbs: list[list[int]], head: int) -> list[str] | None:
    """'left'/'right' for (leg, leg, arm, arm): from the names when they say, else from the rest pose."""
    names = [{body_side(motion.joint_names[j]) for j in limb[:3]} for limb in limbs]
    if all(len(n) == 1 and n != {"centre"} for n in names) and names[0] != names[1] and names[2] != names[3]:
        return [n.pop() for n in names]
    p = motion.positions.astype(np.float64)
    ankles = p[:, [limbs[0][2], limbs[1][2]]].mean(axis=1)
    up = nanmedian(p[:, head] - ankles, axis=0)
    toes = [limb[3] for limb in limbs[:2] if len(limb) > 3]
    forward = (nanmedian(p[:, toes].mean(axis=1) - ankles, axis=0) if len(toes) == 2
               else np.nanmean(p[-1:, limbs[0][0]] - p[:1, limbs[0][0]], axis=0))
    forward = forward - up * (forward @ up) / max(up @ up, 1e-12)
    if not np.isfinite(forward).all() or np.linalg.norm(forward) < 1e-3 * np.linalg.norm(up):
        return None
    left = np.cross(up, forward)
    out = []
    for a, b in ((0, 1), (2, 3)):
        first_left = float(nanmedian(p[:, limbs[a][0]] - p[:, limbs[b][0]], axis=0) @ left) > 0
        out += ["left", "right"] if first_left else ["right", "left"]
    return out


# ------------------------------------------------------------------------------------------------ mapping

def map_joints(motion: Motion, joint_map: dict[str, str] | str | os.PathLike | None = None) -> JointMapping:
    """The canonical joints of `motion`'s rig (see the module docstring for the order of rules).

    joint_map: canonical -> source name, or a joint map FILE. FormatError, one line naming the file and the
    canonical joints it could not find, for a rig that is no humanoid."""
    if joint_map is not None and not isinstance(joint_map, dict):
        joint_map = read_joint_map(joint_map)
    origin = getattr(joint_map, "path", None) or motion.source or None  # (a wrong name is the map file's)
    found = _user_indices(motion, joint_map, origin) if joint_map else {}
    how = {c: "user map" for c in found}
    convention, by_name = match_convention(motion.joint_names)
    for canonical, i in by_name.items():
        if canonical not in found:
            found[canonical], how[canonical] = i, f"rule:{convention}"
    parents = _hierarchy(motion)
    why = "the file has no joint hierarchy"
    if parents is not None:
        lengths = _rest_lengths(motion, parents)
        _fill_from_tree(found, how, parents, lengths)
        if any(c not in found for c in REQUIRED):
            by_tree, why = _topology(motion, parents, lengths)
            for canonical, i in by_tree.items():
                if canonical not in found:
                    found[canonical], how[canonical] = i, "topology"
            _fill_from_tree(found, how, parents, lengths)
    if parents is None:
        _torso_by_name(motion, found, how)
    missing = [c for c in REQUIRED if c not in found]
    if missing and parents is None:
        rules, missing_rules = match_markers(motion, found)
        if rules is not None and not missing_rules:
            return JointMapping({}, {c: rule.how for c, rule in rules.rules.items()}, list(motion.joint_names),
                                "lab markers", rules)
        if rules is not None:
            missing, why = missing_rules, "the lab marker rules find no markers for them"
            if set(missing) == set(REQUIRED) - set(LOWER_BODY):  # (none above the pelvis)
                why += ("; a lower-body marker set? The model reads a whole body, so a map helps only where the file "
                        "has those markers under other names")
    if missing:
        raise FormatError(motion.source or None, f"not a humanoid rig this can map: no {', '.join(missing)} "
                                                 f"({why or 'names unknown'}); {JOINT_MAP_HINT}")
    if parents is not None:
        _past_placeholders(motion, found, how, parents, lengths)
    _sides_as_the_toes_point(motion, found, how)
    order = {c: found[c] for c in CANONICAL_NAMES if c in found}
    _one_joint_each(motion, order, how, origin)
    _each_seen(motion, order)
    return JointMapping(order, {c: how[c] for c in order}, list(motion.joint_names), convention)


def _each_seen(motion: Motion, order: dict) -> None:
    """A joint-position file (a CSV, an NPZ) whose joint a required canonical one maps onto has no position in any
    frame is refused in one line naming it: its up axis, units and body cannot be read (it failed in a traceback,
    `All-NaN slice`)."""
    required = [(c, order[c]) for c in REQUIRED if c in order]
    seen = np.isfinite(motion.positions[:, [i for _, i in required]]).all(axis=-1).any(axis=0)
    never = [(c, i) for (c, i), ok in zip(required, seen) if not ok]
    if never and motion.n_frames:
        canonical, i = never[0]
        raise FormatError(motion.source or None, f"{motion.joint_names[i]} ({canonical}) has no position in any frame")


def _one_joint_each(motion: Motion, order: dict, how: dict, origin) -> None:
    """A user's map that gives one rig joint to two canonical joints (itself, or beside what the rules found)
    is refused in one line naming the map: the IK cannot put one joint in two places (it failed in a
    traceback)."""
    seen = {}
    for canonical, i in order.items():
        other = seen.setdefault(i, canonical)
        if other != canonical and "user map" in (how[other], how[canonical]):
            raise FormatError(origin, f"'{motion.joint_names[i]}' of {motion.source or 'the motion'} would be both "
                                      f"{other} ({how[other]}) and {canonical} ({how[canonical]}); map each "
                                      f"canonical joint onto a joint of its own")


def _past_placeholders(motion: Motion, found: dict, how: dict, parents: np.ndarray, lengths: np.ndarray) -> None:
    """A spine or neck found on a joint that sits on its parent (a placeholder of no length: the CMU rig's
    LowerBack on its Hips, Neck on Spine1) moves up to the next joint towards the chest / head that is a bone
    (Spine, Neck1), else it is left to `fill_missing`; a user's map stays as it is. A bone of no length has no
    direction: an output shaped on that rig's body (--skeleton content) put the chest, neck and head along the
    half-bone above it, 0.18 leg lengths off (0.11 with Spine, Neck1), and the stats judge read its style 0.17
    of the time (0.86 on the Bandai-Namco rig; 0.50 with Spine, Neck1)."""
    shortest = COLLAPSED * _leg_length(motion, found)
    for joint, (_, above) in _BETWEEN:
        if joint not in found or how[joint] == "user map" or lengths[found[joint]] >= shortest:
            continue
        path = _path_up(parents, found[above])
        up = path[1:path.index(found[joint])] if found[joint] in path else []  # above it, the nearest last
        bone = next((j for j in reversed(up) if lengths[j] >= shortest), None)
        if bone is None:
            del found[joint], how[joint]
        else:
            found[joint], how[joint] = bone, f"{how[joint]}, past a placeholder"


SIDES_SWAPPED = 0.8  # of frames in which a rig's named left hip is on the body's right: its names' sides are swapped


def _sides_as_the_toes_point(motion: Motion, found: dict, how: dict) -> None:
    """Left and right as the toes say where a rig's names say the other way (sides named from the viewer's place,
    a take mirrored with its names kept): read as named, the body faced backwards and its walk was restyled going
    the other way (a CMU walk with its Left and Right names swapped, restyled elderly: 18 units towards -63
    degrees, the take 68 towards +90). In each frame the body's left is up (ankles -> head) x forward (ankles ->
    toes); where the named left hip is on the right in `SIDES_SWAPPED` of the frames (at most ~500 read), every
    left / right pair is swapped. A user's map is left as it is."""
    need = ("head", "left_hip", "right_hip", "left_ankle", "right_ankle", "left_toe", "right_toe")
    pairs = [(c, "right" + c[4:]) for c in CANONICAL_NAMES if c.startswith("left_")]
    if any(c not in found for c in need) or any(how.get(c) == "user map" for pair in pairs for c in pair):
        return
    p = motion.positions[::max(1, motion.n_frames // 500)].astype(np.float64)
    at = {c: p[:, found[c]] for c in need}
    ankles = (at["left_ankle"] + at["right_ankle"]) / 2
    left = np.cross(at["head"] - ankles, (at["left_toe"] + at["right_toe"]) / 2 - ankles)
    side = np.einsum("ta,ta->t", at["left_hip"] - at["right_hip"], left)
    side = side[np.isfinite(side)]
    if not len(side) or np.mean(side < 0) < SIDES_SWAPPED:
        return
    for a, b in pairs:
        for c in (a, b):
            if c in how:
                how[c] = f"{how[c]}, sides as the toes point"
        fa, fb, ha, hb = found.pop(a, None), found.pop(b, None), how.pop(a, None), how.pop(b, None)
        for c, j, h in ((b, fa, ha), (a, fb, hb)):
            if j is not None:
                found[c], how[c] = j, h


_LEGS = tuple(f"{side}_{j}" for side in ("left", "right") for j in ("hip", "knee", "ankle"))


def leg_length(motion: Motion, mapping: JointMapping) -> float:
    """Hip -> knee -> ankle in the motion's units: the mean over both legs of the time-median lengths."""
    if mapping.markers is None:
        return _leg_length(motion, mapping.indices)
    return _legs(_tracks(motion, mapping, _LEGS))


def _leg_length(motion: Motion, indices: dict[str, int]) -> float:
    return _legs(np.stack([_track(motion, indices[j]) for j in _LEGS], axis=1))


def _legs(p: np.ndarray) -> float:
    """The leg length of hip, knee, ankle tracks [T, 6, 3] (left, then right)."""
    legs = [nanmedian(np.linalg.norm(p[:, k + 1] - p[:, k], axis=-1) + np.linalg.norm(p[:, k + 2] - p[:, k + 1],
                                                                                       axis=-1)) for k in (0, 3)]
    return float(np.mean(legs))


def detect_up_axis(motion: Motion, mapping: JointMapping) -> str:
    """The axis the head stands above the ankles along (time median), 'x', 'y' or 'z'; of a body head down (a
    file whose up axis points down), the axis it stands along upside down, which `to_canonical` refuses."""
    return "xyz"[int(np.nanargmax(np.abs(_head_above_ankles(motion, mapping))))]


def _head_above_ankles(motion: Motion, mapping: JointMapping) -> np.ndarray:
    """[3] the head less the ankles' middle, time median."""
    p = _tracks(motion, mapping, ("left_ankle", "right_ankle", "head"))
    return nanmedian(p[:, 2] - p[:, :2].mean(axis=1), axis=0)


def _tracks(motion: Motion, mapping: JointMapping, joints) -> np.ndarray:
    """Canonical joints' positions [T, K, 3] in float64: the rig's joints, or a marker file's joint centres."""
    if mapping.markers is not None:
        return mapping.markers.centres(motion.positions)[:, [CANONICAL_NAMES.index(j) for j in joints]]
    return _track(motion, [mapping.indices[j] for j in joints])


def _track(motion: Motion, joint) -> np.ndarray:
    """The positions of one joint [T, 3] (or of a list of joints, [T, K, 3]) in float64, copying only those."""
    return motion.positions[:, joint].astype(np.float64)


def body_space(motion: Motion) -> tuple[str, str] | None:
    """(units, up axis) of a humanoid rig detected from its body (leg length, head above feet), on at most ~240
    frames spread over the clip (medians need no more; a reader calls this on every file); of a lab file of the
    legs' markers only (a lower-body gait set, which maps to no whole humanoid) from its legs and its pelvis above
    its ankles; None otherwise."""
    sample = replace(motion, positions=motion.positions[::max(1, motion.n_frames // 240)])
    try:
        mapping = map_joints(sample)
    except FormatError:
        return _legs_space(sample)
    return guess_units(leg_length(sample, mapping), "leg"), detect_up_axis(sample, mapping)


def read_body_space(motion: Motion, units: bool, up: bool) -> None:
    """A reader's guesses from the body (`body_space`) where its file does not say: `motion`'s units (where the
    legs tell them) and up axis, each asked for set in place and noted in meta["units_guessed"] / ["up_guessed"];
    where no body maps, as the reader read it."""
    space = body_space(motion)
    if space is not None and units and space[0] != "unknown":
        motion.units = motion.meta["units_guessed"] = space[0]
    if space is not None and up:
        motion.up_axis = motion.meta["up_guessed"] = space[1]


def _legs_space(motion: Motion) -> tuple[str, str] | None:
    """`body_space` of lab markers whose rules find the pelvis and both legs (an OpenSim lower-body TRC, Y-up, was
    read Z-up: lying down); None for other files."""
    rules, _ = match_markers(motion)
    if rules is None or not {"pelvis", *_LEGS} <= set(rules.rules):
        return None
    legs = rules.centres(motion.positions)[:, [CANONICAL_NAMES.index(j) for j in _LEGS]]
    asis = motion.positions[:, list(rules.rules["pelvis"].markers[:2])].astype(np.float64).mean(axis=1)
    above = nanmedian(asis - 0.5 * (legs[:, 2] + legs[:, 5]), axis=0)  # (the ASIS: a file's PSIS are often lost)
    return guess_units(_legs(legs), "leg"), "xyz"[int(np.nanargmax(above))]


# ------------------------------------------------------------------------------------------------ the frame

def mapping_up_axis(motion: Motion, mapping: JointMapping, detected: str | None = None) -> str:
    """The up axis a mapping takes: the one the user gave (`--up`: motion.meta["up_declared"]), else the one the
    body stands along (`detected`, or `detect_up_axis`)."""
    return motion.meta.get("up_declared") or detected or detect_up_axis(motion, mapping)


def to_canonical(motion: Motion, mapping: JointMapping | None = None, units: str | None = None,
                 up: str | None = None) -> tuple[Motion, CanonicalFrame]:
    """The canonical joints of `motion` in the canonical frame (module docstring), and what undoes it.
    units / up override the motion's (a reader's guess); the up axis is otherwise the one the user gave
    (motion.meta["up_declared"], `--up`), else the one the body stands along (`detect_up_axis`; refused, in one
    line, where it stands head down along it); optional joints the rig lacks are NaN."""
    mapping = mapping or map_joints(motion)
    given = up or motion.meta.get("up_declared")
    up = (up or mapping_up_axis(motion, mapping)).lower()
    if not given and _head_above_ankles(motion, mapping)["xyz".index(up)] < 0:
        # (read along another axis, a camera's Y-down walk was restyled as a 0.6-s clip lying along x)
        raise FormatError(motion.source or None, f"the body stands head down along {up} (its head below its feet): "
                                                 f"an up axis of -{up}, such as a camera's Y-down frame, which dlord "
                                                 f"does not read: turn the clip over")
    units = units or motion.units
    index = [mapping.indices.get(c, -1) for c in CANONICAL_NAMES]
    absent = np.array(index) < 0
    rotation = up_rotation(up).T
    blocks = frame_blocks(motion.n_frames)  # a long clip: a block of frames at a time, two passes
    filled = _filled_joints(motion, index, absent, blocks) if mapping.markers is None else None

    def z_up(frames: slice) -> np.ndarray:  # float64, Z-up; frame by frame the same numbers as all at once
        if mapping.markers is not None:
            return mapping.markers.centres(motion.positions[frames]) @ rotation
        if filled is not None:
            return filled[frames] @ rotation
        p = motion.positions[frames][:, index].astype(np.float64)
        p[:, absent] = np.nan
        return p @ rotation

    first = z_up(blocks[0])[0] if mapping.markers is not None else z_up(slice(0, 1))[0]  # (gaps filled)
    yaw = facing_yaw(first[CANONICAL_NAMES.index("left_hip")] - first[CANONICAL_NAMES.index("right_hip")])
    if yaw is None:
        raise FormatError(motion.source or None, "the hips coincide in the ground plane at frame 0")
    scale = leg_length(motion, mapping)
    feet = [CANONICAL_NAMES.index(f"{s}_{j}") for j in ("ankle", "toe") for s in ("left", "right")]
    # the lowest ankle and toe, one pass over the clip (fmin: the toes a rig lacks are NaN)
    lowest = np.array([[np.fmin.reduce(z[:, :2], axis=None), np.fmin.reduce(z[:, 2:], axis=None)]
                       for z in (z_up(frames)[:, feet, 2] for frames in blocks)])
    ankle, toe = np.fmin.reduce(lowest, axis=0)
    # without toes the lowest ankle stands where a foot's ankle does over the floor, not on it (on it, the feet
    # `fill_missing` guesses lay flat at ankle height, and the 1D-conv judge took real Bandai-Namco takes solved
    # onto a toe-less MotionBuilder rig for another style: 0.46 against 0.91)
    floor = min(ankle, toe) if np.isfinite(toe) else ankle - TOE_BELOW_ANKLE * scale
    offset = np.array([*first[0, :2], floor])
    turn = yaw_matrix(yaw).T
    out = np.empty((motion.n_frames, len(CANONICAL_NAMES), 3), np.float32)
    for frames in blocks:
        p = z_up(frames)
        p -= offset
        p = p @ turn
        p /= scale
        out[frames] = p
    frame = CanonicalFrame(units, up, scale, yaw, offset)
    return Motion(positions=out, joint_names=list(CANONICAL_NAMES), parents=CANONICAL_PARENTS,
                  fps=motion.fps, units="leg", up_axis="z", source=motion.source), frame


def in_body_space(motion: Motion, frame: CanonicalFrame) -> Motion:
    """`motion` labelled with the space `to_canonical` read its body in, what its outputs are written in: the up
    axis it stands along where the file's label says another (a C3D's Y_SCREEN of +Z on a Y-up take, a plain CSV's
    y on a Z-up lab's: restyled, it was put 0.3-1.4 m off its start, its Y_SCREEN the label's), and where the file
    names no units those its leg's length suggests (`frame` too; unknown units are metres to foot locking, which
    then found no contact)."""
    if frame.units == "unknown":
        frame.units = guess_units(frame.leg_length, "leg")
    if (motion.units, motion.up_axis) == (frame.units, frame.up_axis):
        return motion
    return replace(motion, units=frame.units, up_axis=frame.up_axis)


def _filled_joints(motion: Motion, index: list[int], absent: np.ndarray, blocks) -> np.ndarray | None:
    """The mapped joints [T, 19, 3] (float64) with their missing samples interpolated (held at the ends), as a
    marker file's joint centres are, where a rig stored as positions (a CSV of joints) has gaps; None where it has
    none (a BVH, a long clip: nothing copied). A gap had stopped stylize: 'positions contain NaN'."""
    present = [i for i in index if i >= 0]
    if not any(np.isnan(motion.positions[frames][:, present]).any() for frames in blocks):
        return None
    joints = motion.positions[:, index].astype(np.float64)
    joints[:, absent] = np.nan
    seen = np.isfinite(joints).all(axis=-1).any(axis=0)  # (an optional joint missing in every frame stays so)
    never = [c for c, i, ok in zip(CANONICAL_NAMES, index, seen) if i >= 0 and not ok and c in REQUIRED]
    if never:
        raise FormatError(motion.source or None, f"{motion.joint_names[index[CANONICAL_NAMES.index(never[0])]]} "
                                                 f"({never[0]}) has no position in any frame")
    joints[:, seen] = fill_gaps(joints[:, seen], len(joints))[0]
    return joints


def canonical_body(motion: Motion, mapping: JointMapping | None = None) -> tuple[Motion, CanonicalFrame]:
    """What a model of the canonical body reads of `motion`, in training (preprocess) and in use (Engine) alike:
    `to_canonical` with the optional joints filled (`fill_missing`), and the frame carrying the rig's body shape."""
    body, frame = to_canonical(motion, mapping)
    # (a toe with a NaN is one `fill_missing` guesses, all of its frames)
    guessed_toes = any(np.isnan(body.positions[:, _AT[toe]]).any() for toe in ("left_toe", "right_toe"))
    fill_missing(body.positions, in_place=True)  # (its own array: no second copy of a long clip)
    frame.body_shape = body_shape(body.positions)
    if guessed_toes:  # a guessed toe tells no rig's pitch: its feet are placed as generated
        frame.body_shape[PITCH] = np.nan
    return body, frame


_BETWEEN = (("spine", ("pelvis", "chest")), ("neck", ("chest", "head")))  # optional joints: where a body has them
# Where a rig without toes has them (leg lengths, the heading frame): the mean toe of the Bandai-Namco training takes
# on the canonical body (dataset-2: 0.106 ahead of the ankle and 0.095 below it, the lowest ankle 0.094 above the
# floor; dataset-1: 0.098 / 0.102 / 0.094).
TOE_AHEAD, TOE_BELOW_ANKLE = 0.10, 0.095
COLLAPSED = 1e-3  # leg lengths: a bone shorter than this is a rig's placeholder joint, not a bone


def spread_collapsed(positions: np.ndarray, in_place: bool = False) -> np.ndarray:
    """Canonical positions [T, 19, 3] with a spine or neck joint that sits on its parent (a rig's placeholder: the
    CMU rig's LowerBack on its Hips, Neck on Spine1) put half way along, as `fill_missing` puts one a rig lacks.
    A bone of no length has no direction, so giving it a length (`onto_body`) would put its child anywhere:
    a style read on such a rig lost its neck and head by 0.28 leg lengths, and its style (0.83 -> 0.05).
    in_place: spread in `positions` (float32)."""
    p = positions if in_place else np.array(positions, np.float32, copy=True)
    at = {n: CANONICAL_NAMES.index(n) for n in CANONICAL_NAMES}
    for joint, (a, b) in _BETWEEN:
        collapsed = np.linalg.norm(p[:, at[joint]] - p[:, at[a]], axis=-1) < COLLAPSED
        p[collapsed, at[joint]] = 0.5 * (p[collapsed, at[a]] + p[collapsed, at[b]])
    return p


def fill_missing(positions: np.ndarray, in_place: bool = False) -> np.ndarray:
    """Canonical positions [T, 19, 3] with the optional joints a rig lacks (NaN) put where a body has them:
    spine half way from the pelvis to the chest, neck half way from the chest to the head, a toe `TOE_AHEAD` leg
    lengths ahead of its ankle (ahead = the hips' left x up) and `TOE_BELOW_ANKLE` lower, not under the floor.
    Models need every joint.
    in_place: filled in `positions` (float32)."""
    p = positions if in_place else np.array(positions, np.float32, copy=True)
    at = {n: CANONICAL_NAMES.index(n) for n in CANONICAL_NAMES}
    for joint, (a, b) in _BETWEEN:
        if np.isnan(p[:, at[joint]]).any():
            p[:, at[joint]] = 0.5 * (p[:, at[a]] + p[:, at[b]])
    left = p[:, at["left_hip"]] - p[:, at["right_hip"]]
    forward = np.cross(left, np.array([0.0, 0.0, 1.0], np.float32))
    forward[:, 2] = 0
    forward /= np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)
    for side in ("left", "right"):
        toe, ankle = at[f"{side}_toe"], p[:, at[f"{side}_ankle"]]
        if np.isnan(p[:, toe]).any():
            guess = ankle + TOE_AHEAD * forward - np.array([0, 0, TOE_BELOW_ANKLE], np.float32)
            guess[:, 2] = np.maximum(guess[:, 2], 0.0)
            p[:, toe] = guess
    return p


def from_canonical(positions: np.ndarray, frame: CanonicalFrame) -> np.ndarray:
    """Canonical positions [T, 19, 3] back in the source's units, up axis, place and heading."""
    positions = np.asarray(positions)
    turn, up = yaw_matrix(frame.yaw), up_rotation(frame.up_axis)
    out = np.empty(positions.shape, np.float32)
    for frames in frame_blocks(len(positions)):  # float64 a block of frames at a time
        p = rotated(np.multiply(positions[frames], frame.leg_length, dtype=np.float64), turn)
        p += frame.offset
        out[frames] = rotated(p, up)
    return out


def mapping_summary(motion: Motion, joint_map=None) -> dict:
    """How `motion`'s rig maps onto the canonical body, for `dlord info` (its --json): {"maps": True, "convention"
    (None: by topology), "units" (the motion's, which the mapping takes), "units_from_leg" (what its leg's length
    suggests) and "leg_length" (in file units), "up_axis" (the one the mapping takes),
    "up_detected" (the axis the body stands along), "joints": [{"canonical", "joint" (the rig's, or a marker file's
    markers joined by '+'; None: not in the rig), "rule" (how it was found; None: not in the rig)} in canonical
    order, and "markers" (the list) for a marker file]}; for a rig that does not map {"maps": False, "reason"}."""
    if joint_map is not None and not isinstance(joint_map, dict):
        joint_map = read_joint_map(joint_map)  # (a map that cannot be read is the user's file, not the rig)
    try:
        mapping = map_joints(motion, joint_map)
    except FormatError as exc:
        if exc.path is not None and exc.path == getattr(joint_map, "path", None):
            raise  # the user's file is wrong, not the rig
        return {"maps": False, "reason": exc.reason}
    length = leg_length(motion, mapping)
    detected = detect_up_axis(motion, mapping)
    joints = []
    for c in CANONICAL_NAMES:
        joint = {"canonical": c, "joint": mapping.source_name(c), "rule": mapping.how.get(c)}
        if mapping.markers is not None:
            rule = mapping.markers.rules.get(c)
            joint["markers"] = [mapping.source_names[i] for i in rule.markers] if rule is not None else []
        joints.append(joint)
    return {"maps": True, "convention": mapping.convention, "units": motion.units,
            "units_from_leg": guess_units(length, "leg"),
            "leg_length": float(length), "up_axis": mapping_up_axis(motion, mapping, detected),
            "up_detected": detected, "joints": joints}


def mapping_lines(summary: dict) -> list[str]:
    """`mapping_summary` as `dlord info` prints it: the convention, units and up axis, and canonical <- source (how)
    per joint; one line naming what is missing for a rig that does not map."""
    if not summary["maps"]:
        return [f"humanoid: {summary['reason']}"]
    up = summary["up_axis"]
    if up != summary["up_detected"]:  # (--up: what `to_canonical` takes)
        up = f"{up} (given; the body stands along {summary['up_detected']})"
    units = summary["units"]
    if units != summary["units_from_leg"]:  # (the file's word or --units: what `to_canonical` takes)
        units = f"{units} (the leg's length suggests {summary['units_from_leg']})"
    lines = [f"humanoid: convention {summary['convention'] or 'none (topology)'}, units {units} "
             f"(leg {summary['leg_length']:.4g} file units), up {up}"]
    lines += [f"  {j['canonical']:<15} <- {j['joint'] or '-'} "
              f"({j['rule'] if j['rule'] is not None else 'not in the rig'})" for j in summary["joints"]]
    return lines
