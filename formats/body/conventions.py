"""Joint-name rules of the common rig conventions, as data: one table per convention, canonical joint -> the
source names it may have. `{Side}` / `{side}` / `{S}` / `{s}` stand for Left|Right, left|right, L|R, l|r.

Names are compared after `bare_name` (a Vicon 'Subject:' or Mixamo 'mixamorig:' prefix is dropped), after a
prefix every joint shares ('Bip01 ', 'Skeleton_'), and case-insensitively. A table counts only when the rig
has its `requires` names, so conventions that share names (CMU's LeftShoulder is a clavicle, MotionBuilder's the
upper arm) are told apart. Spine and chest (and a neck no name gives) come from the tree (formats/body/humanoid.py).
"""
from __future__ import annotations

import os
from typing import Sequence

from dlord.formats.body.joints import bare_name

_SIDES = {"left": {"Side": "Left", "side": "left", "S": "L", "s": "l"},
          "right": {"Side": "Right", "side": "right", "S": "R", "s": "r"}}

# convention -> (requires, {canonical joint without its side: names}); first match wins among equally good tables.
# Limb keys are expanded per side: "hip" -> "left_hip", "right_hip"; pelvis / head / neck default to `_CENTRE`.
CONVENTIONS: dict[str, tuple[tuple[str, ...], dict[str, tuple[str, ...]]]] = {
    "mixamo": (("mixamorig:Hips",), {
        "hip": ("{Side}UpLeg",), "knee": ("{Side}Leg",), "ankle": ("{Side}Foot",), "toe": ("{Side}ToeBase",),
        "shoulder": ("{Side}Arm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
    "cmu_xia": (("LHipJoint", "LowerBack"), {
        "hip": ("{Side}UpLeg",), "knee": ("{Side}Leg",), "ankle": ("{Side}Foot",), "toe": ("{Side}ToeBase",),
        "shoulder": ("{Side}Arm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
    "lafan1_ubisoft": (("LeftToe",), {
        "hip": ("{Side}UpLeg",), "knee": ("{Side}Leg",), "ankle": ("{Side}Foot",), "toe": ("{Side}Toe",),
        "shoulder": ("{Side}Arm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
    "bandai_namco": (("UpperLeg_L",), {
        "hip": ("UpperLeg_{S}",), "knee": ("LowerLeg_{S}",), "ankle": ("Foot_{S}",), "toe": ("Toes_{S}",),
        "shoulder": ("UpperArm_{S}",), "elbow": ("LowerArm_{S}",), "wrist": ("Hand_{S}",)}),
    "unity_humanoid": (("LeftUpperLeg",), {
        "hip": ("{Side}UpperLeg",), "knee": ("{Side}LowerLeg",), "ankle": ("{Side}Foot",), "toe": ("{Side}Toes",),
        "shoulder": ("{Side}UpperArm",), "elbow": ("{Side}LowerArm",), "wrist": ("{Side}Hand",)}),
    "unreal_mannequin": (("thigh_l",), {
        "pelvis": ("pelvis",), "neck": ("neck_01", "neck"),
        "hip": ("thigh_{s}",), "knee": ("calf_{s}",), "ankle": ("foot_{s}",), "toe": ("ball_{s}",),
        "shoulder": ("upperarm_{s}",), "elbow": ("lowerarm_{s}",), "wrist": ("hand_{s}",)}),
    # SMPL, and dlord's own canonical body (`sample` outputs, BVH on the model's template), whose toe is {side}_toe
    "smpl": (("left_hip", "left_knee"), {
        "pelvis": ("pelvis",),
        "hip": ("{side}_hip",), "knee": ("{side}_knee",), "ankle": ("{side}_ankle",),
        "toe": ("{side}_foot", "{side}_toe"),
        "shoulder": ("{side}_shoulder",), "elbow": ("{side}_elbow",), "wrist": ("{side}_wrist",)}),
    "optitrack_motive": (("LThigh", "LShin"), {
        "pelvis": ("Hip", "Hips"),
        "hip": ("{S}Thigh",), "knee": ("{S}Shin",), "ankle": ("{S}Foot",), "toe": ("{S}Toe",),
        "shoulder": ("{S}UArm",), "elbow": ("{S}FArm",), "wrist": ("{S}Hand",)}),
    "rokoko": (("LeftThigh", "LeftShin"), {
        "hip": ("{Side}Thigh",), "knee": ("{Side}Shin",), "ankle": ("{Side}Foot",), "toe": ("{Side}Toe",),
        "shoulder": ("{Side}Arm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
    "vicon_blade": (("LFemur", "LTibia"), {
        "pelvis": ("Hips", "Pelvis", "Root"),
        "hip": ("{S}Femur",), "knee": ("{S}Tibia",), "ankle": ("{S}Foot",), "toe": ("{S}Toes", "{S}Toe"),
        "shoulder": ("{S}Humerus",), "elbow": ("{S}Radius",), "wrist": ("{S}Hand",)}),
    "max_biped": (("L Thigh", "L Calf"), {
        "pelvis": ("Pelvis",),
        "hip": ("{S} Thigh",), "knee": ("{S} Calf",), "ankle": ("{S} Foot",), "toe": ("{S} Toe0",),
        "shoulder": ("{S} UpperArm",), "elbow": ("{S} Forearm",), "wrist": ("{S} Hand",)}),
    "motionbuilder_mocapbank": (("LeftHip", "LeftKnee"), {
        "hip": ("{Side}Hip",), "knee": ("{Side}Knee",), "ankle": ("{Side}Ankle",), "toe": ("{Side}Toe",),
        "shoulder": ("{Side}Shoulder",), "elbow": ("{Side}Elbow",), "wrist": ("{Side}Wrist",)}),
    "biovision": (("LeftUpArm", "LeftLowArm"), {
        "hip": ("{Side}UpLeg",), "knee": ("{Side}LowLeg",), "ankle": ("{Side}Foot",), "toe": ("{Side}Toe",),
        "shoulder": ("{Side}UpArm",), "elbow": ("{Side}LowArm",), "wrist": ("{Side}Hand",)}),
    # Poser, Second Life and DAZ Studio (Genesis: the bend bones carry the limb; cgspeed's "Daz-friendly" CMU BVH)
    "daz_poser": (("lShin", "lCollar"), {
        "pelvis": ("hip",), "neck": ("neck", "neckLower"), "head": ("head",),
        "hip": ("{s}Thigh", "{s}ThighBend"), "knee": ("{s}Shin",), "ankle": ("{s}Foot",), "toe": ("{s}Toe",),
        "shoulder": ("{s}Shldr", "{s}ShldrBend"), "elbow": ("{s}ForeArm", "{s}ForearmBend"), "wrist": ("{s}Hand",)}),
    # Blender's Rigify: its metarig, and the deform bones of a generated rig (beside its ORG- / MCH- bones)
    "rigify": (("thigh.L", "shin.L"), {
        "pelvis": ("spine",), "neck": ("spine.004", "neck"), "head": ("spine.006", "head"),
        "hip": ("thigh.{S}",), "knee": ("shin.{S}",), "ankle": ("foot.{S}",), "toe": ("toe.{S}",),
        "shoulder": ("upper_arm.{S}",), "elbow": ("forearm.{S}",), "wrist": ("hand.{S}",)}),
    "rigify_deform": (("DEF-thigh.L", "DEF-shin.L"), {
        "pelvis": ("DEF-spine",), "neck": ("DEF-spine.004", "DEF-neck"), "head": ("DEF-spine.006", "DEF-head"),
        "hip": ("DEF-thigh.{S}",), "knee": ("DEF-shin.{S}",), "ankle": ("DEF-foot.{S}",), "toe": ("DEF-toe.{S}",),
        "shoulder": ("DEF-upper_arm.{S}",), "elbow": ("DEF-forearm.{S}",), "wrist": ("DEF-hand.{S}",)}),
    # Xsens MVN (segments Pelvis, L5, L3, T12, T8, Neck, Head; UpperLeg / LowerLeg / ForeArm / Toe)
    "xsens_mvn": (("LeftUpperLeg", "T8"), {
        "pelvis": ("Pelvis",),
        "hip": ("{Side}UpperLeg",), "knee": ("{Side}LowerLeg",), "ankle": ("{Side}Foot",), "toe": ("{Side}Toe",),
        "shoulder": ("{Side}UpperArm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
    # Microsoft Kinect v1 / v2 (HipCenter or SpineBase) and Azure Kinect (PELVIS, HIP_LEFT), whose foot is the toe
    "kinect": (("HipLeft", "KneeLeft"), {
        "pelvis": ("SpineBase", "HipCenter"), "neck": ("Neck", "ShoulderCenter"),
        "hip": ("Hip{Side}",), "knee": ("Knee{Side}",), "ankle": ("Ankle{Side}",), "toe": ("Foot{Side}",),
        "shoulder": ("Shoulder{Side}",), "elbow": ("Elbow{Side}",), "wrist": ("Wrist{Side}",)}),
    "azure_kinect": (("HIP_LEFT", "KNEE_LEFT"), {
        "pelvis": ("PELVIS",), "neck": ("NECK",), "head": ("HEAD",),
        "hip": ("HIP_{Side}",), "knee": ("KNEE_{Side}",), "ankle": ("ANKLE_{Side}",), "toe": ("FOOT_{Side}",),
        "shoulder": ("SHOULDER_{Side}",), "elbow": ("ELBOW_{Side}",), "wrist": ("WRIST_{Side}",)}),
    # HumanIK / MotionBuilder characters and the rigs that copy them (Geno, Shogun, many BVH exporters).
    "humanik": (("LeftUpLeg",), {
        "hip": ("{Side}UpLeg",), "knee": ("{Side}Leg",), "ankle": ("{Side}Foot",), "toe": ("{Side}ToeBase",),
        "shoulder": ("{Side}Arm",), "elbow": ("{Side}ForeArm",), "wrist": ("{Side}Hand",)}),
}
_CENTRE = {"pelvis": ("Hips",), "head": ("Head",), "neck": ("Neck",)}


def _comparable(names: Sequence[str]) -> list[str]:
    """Lower-case bare names without the prefix every joint shares ('Bip01 ', 'Skeleton1_')."""
    bare = [bare_name(n) for n in names]
    prefix = os.path.commonprefix(bare) if len(bare) > 1 else ""
    cut = max(prefix.rfind(" "), prefix.rfind("_")) + 1
    return [b[cut:].lower() if len(b) > cut else b.lower() for b in bare]


def _expand(key: str, patterns: tuple[str, ...]) -> dict[str, list[str]]:
    if key in _CENTRE:
        return {key: [p.lower() for p in patterns]}
    return {f"{side}_{key}": [p.format(**words).lower() for p in patterns] for side, words in _SIDES.items()}


def match_convention(names: Sequence[str]) -> tuple[str | None, dict[str, int]]:
    """(convention, canonical joint -> index into `names`) of the table that finds most joints; (None, {})."""
    lower, raw = _comparable(names), [n.lower() for n in names]
    best: tuple[str | None, dict[str, int]] = (None, {})
    for convention, (requires, table) in CONVENTIONS.items():
        if not all(r.lower() in raw or r.lower() in lower for r in requires):
            continue
        found = {}
        for key, patterns in {**_CENTRE, **table}.items():
            for canonical, options in _expand(key, patterns).items():
                hit = next((lower.index(o) for o in options if o in lower), None)
                if hit is not None:
                    found[canonical] = hit
        if len(found) > len(best[1]):
            best = (convention, found)
    return best
