"""Joint-name knowledge, in one place: prefixes, lookup by name, body sides, hips, feet and the known skeletons.

Names differ between rigs and labs (Vicon prefixes every marker with 'Subject:'; rigs say LeftUpLeg, UpperLeg_L,
thigh_l ...). Every step that finds a joint by its name asks this module.
"""
from __future__ import annotations

import functools
import re
from typing import Sequence

# (left, right) hip names tried in order when a skeleton's are not given: Xia / CMU / MHAD, Bandai-Namco,
# Plug-in-Gait / Helen Hayes markers, common lower-case variants.
HIP_CANDIDATES = (
    ("LeftUpLeg", "RightUpLeg"), ("UpperLeg_L", "UpperLeg_R"), ("LASI", "RASI"), ("LHip", "RHip"),
    ("LeftHip", "RightHip"), ("L_Hip", "R_Hip"), ("hip_l", "hip_r"), ("LFWT", "RFWT"), ("left_hip", "right_hip"),
)
ROOT_CANDIDATES = ("Hips", "Pelvis", "pelvis", "hips", "Root")
# (ankle, toe) names per known skeleton (CMU / Xia, Bandai-Namco, dlord's canonical body), for foot contacts.
FOOT_JOINTS = (("LeftFoot", "LeftToeBase"), ("RightFoot", "RightToeBase"), ("Foot_L", "Toes_L"),
               ("Foot_R", "Toes_R"), ("left_ankle", "left_toe"), ("right_ankle", "right_toe"))
# The joints that bend as hinges, whose parent the inverse kinematics turns about its bone to keep the hinge's plane
# (`ik._keep_the_hinge`), of the canonical body and of the Xia / CMU set: the elbows, and the knees (their turn
# bounded: `ik.KNEE_TURN`).
HINGE_JOINTS = ("left_elbow", "right_elbow", "LeftForeArm", "RightForeArm")
KNEE_JOINTS = ("left_knee", "right_knee", "LeftLeg", "RightLeg")
# One left-foot joint or marker, in order of preference, for gait figures.
LEFT_FOOT = ("LeftFoot", "LeftAnkle", "LANK", "LHEE", "Foot_L", "LeftToeBase", "LTOE")
# DESIGN.md §2: the paper's (and Aberman et al.'s) 21 of the CMU skeleton's 31 joints.
XIA_JOINTS = (
    "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "Spine", "Spine1", "Neck1", "Head", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandIndex1", "RightArm",
    "RightForeArm", "RightHand", "RightHandIndex1",
)
# The CMU 31-joint set (Xia BVH, ../shared/data/synthetic_rris markers): each joint's anatomical parent, used when
# the markers carry no hierarchy (the cache's bones are then a spanning tree, which skips coincident markers).
CMU31_PARENTS = {
    "LHipJoint": "Hips", "LeftUpLeg": "LHipJoint", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
    "LeftToeBase": "LeftFoot", "RHipJoint": "Hips", "RightUpLeg": "RHipJoint", "RightLeg": "RightUpLeg",
    "RightFoot": "RightLeg", "RightToeBase": "RightFoot", "LowerBack": "Hips", "Spine": "LowerBack",
    "Spine1": "Spine", "Neck": "Spine1", "Neck1": "Neck", "Head": "Neck1", "LeftShoulder": "Spine1",
    "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm", "LeftFingerBase": "LeftHand",
    "LeftHandIndex1": "LeftFingerBase", "LThumb": "LeftHand", "RightShoulder": "Spine1", "RightArm": "RightShoulder",
    "RightForeArm": "RightArm", "RightHand": "RightForeArm", "RightFingerBase": "RightHand",
    "RightHandIndex1": "RightFingerBase", "RThumb": "RightHand",
}

_SIDE_WORDS = {"left": re.compile(r"^left|left$", re.IGNORECASE), "right": re.compile(r"^right|right$", re.IGNORECASE)}
# A single letter counts only before a capital, digit or separator (LHipJoint, lShoulder, L_Hip, LASI) or after a
# separator (Hand_L, hip_l), so LowerBack and Root stay in the centre.
_SIDE_LETTERS = {"left": re.compile(r"^[Ll](?=[A-Z0-9_.\- ])|[_.\- ][Ll]$"),
                 "right": re.compile(r"^[Rr](?=[A-Z0-9_.\- ])|[_.\- ][Rr]$")}


def bare_name(name: str) -> str:
    """'Subject:LASI' -> 'LASI' (Vicon marker names carry the subject; Mixamo joints 'mixamorig:')."""
    return name.rsplit(":", 1)[-1]


def find_joint(names: Sequence[str], wanted: str) -> int | None:
    """Index of `wanted` in `names`: exact, then without a 'Subject:' prefix, then case-insensitive; None if absent."""
    names = list(names)
    if wanted in names:
        return names.index(wanted)
    bare = [bare_name(n) for n in names]
    if wanted in bare:
        return bare.index(wanted)
    lower = [b.lower() for b in bare]
    return lower.index(wanted.lower()) if wanted.lower() in lower else None


def body_side(name: str) -> str:
    """'left', 'right' or 'centre' from a joint or marker name (a Vicon 'Subject:' prefix is ignored)."""
    bare = bare_name(name)
    for side in ("left", "right"):
        if _SIDE_WORDS[side].search(bare) or _SIDE_LETTERS[side].search(bare):
            return side
    return "centre"


def side_sign(name: str) -> float:
    """+1 for a left joint, -1 for a right one, 0 in the centre (`body_side`)."""
    return {"left": 1.0, "right": -1.0}.get(body_side(name), 0.0)


def foot_indices(joint_names: Sequence[str]) -> list[int]:
    """Indices of the known ankle and toe joints (`FOOT_JOINTS`) present in `joint_names`."""
    return list(_foot_indices(tuple(joint_names)))


def toe_indices(joint_names: Sequence[str]) -> list[int]:
    """Indices of the known toe joints (the second of each `FOOT_JOINTS` pair) present in `joint_names`."""
    return list(_toe_indices(tuple(joint_names)))


def ankle_indices(joint_names: Sequence[str]) -> list[int]:
    """Indices of the known ankle joints present in `joint_names`: the foot joints that are no toe."""
    toes = set(toe_indices(joint_names))
    return [i for i in foot_indices(joint_names) if i not in toes]


def hip_pair(joint_names: Sequence[str]) -> tuple[int, int] | None:
    """Indices of the first known (left, right) hip joints (`HIP_CANDIDATES`) both present by exact name, or None."""
    return next(((joint_names.index(left), joint_names.index(right)) for left, right in HIP_CANDIDATES
                 if left in joint_names and right in joint_names), None)


def hinge_indices(joint_names: Sequence[str], names: tuple[str, ...] = HINGE_JOINTS) -> list[int]:
    """Indices of the known elbows (`HINGE_JOINTS`; or knees: `KNEE_JOINTS`) present in `joint_names`."""
    return list(_hinge_indices(tuple(joint_names), names))


@functools.lru_cache(maxsize=64)  # (as `_foot_indices`)
def _hinge_indices(joint_names: tuple[str, ...], names: tuple[str, ...]) -> tuple[int, ...]:
    return tuple(i for n in names if (i := find_joint(joint_names, n)) is not None)


@functools.lru_cache(maxsize=64)  # asked for a model's joints for every output it writes
def _foot_indices(joint_names: tuple[str, ...]) -> tuple[int, ...]:
    return tuple(i for pair in FOOT_JOINTS for n in pair if (i := find_joint(joint_names, n)) is not None)


@functools.lru_cache(maxsize=64)  # (as `_foot_indices`)
def _toe_indices(joint_names: tuple[str, ...]) -> tuple[int, ...]:
    return tuple(dict.fromkeys(i for _, toe in FOOT_JOINTS if (i := find_joint(joint_names, toe)) is not None))
