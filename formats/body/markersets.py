"""Joint centres of the canonical body from the standard lab marker sets, and a file's own markers moved onto a
generated motion.

A lab's markers sit on the skin over bony landmarks, not at the joints a model of the canonical body reads, so
each canonical joint is a rule over markers (`match_markers`). Names are compared after `bare_name`, lower-case,
without '.', '_', '-' or spaces (R.ASIS = RASI's spelling R_ASIS = ASISr), in the spellings of Vicon Plug-in
Gait (LASI LKNE LANK LSHO LELB LWRA/LWRB LFHD C7 CLAV STRN T10 ...), Helen Hayes / Motion Analysis (VSAC, RKNE_2
= the medial knee), OpenSim (R.ASIS, V.Sacral, R.Knee.Medial, R.Acromium, R.Thigh.Upper, R.TH1 ...) and the
usual variants. The rules, in order of preference:

- pelvis: half way between the ASIS midpoint and the PSIS midpoint (else the sacrum marker);
- hips: Harrington et al. 2007 (J Biomech 40:595) in the pelvis frame (origin the ASIS midpoint; x forward,
  from the PSIS / sacrum; y up; z right): x = -0.24 PD - 9.9 mm, y = -0.30 PW - 10.9 mm, z = +-(0.33 PW + 7.3 mm),
  PW the ASIS width, PD the ASIS-to-PSIS depth (time medians);
- knee / ankle: the midpoint of the lateral and medial markers; else the lateral marker moved medially (along
  the hips' left-right axis, square to the bone above) by the Plug-in Gait offset, half a typical joint width
  plus a marker radius (knee 55 mm, ankle 42 mm); else, for marker clusters (OpenSim's R.Thigh.* and R.Shank.*),
  the functional joint centre of the two segments (SCoRE, Ehrig et al. 2006: the point fixed in both; a hinge
  leaves it anywhere on its axis: it is slid along the axis to the left-right offset of the joint above, so a
  knee is under its hip, an ankle under its knee, as on average in walking);
- toe, shoulder (acromion), elbow, wrist, head: the mean of the markers there; without head markers the head is
  estimated 0.3 of the pelvis-to-shoulders length above the shoulders' midpoint;
- chest: the mean of the thorax markers (C7, T10, CLAV, STRN, clavicles ...); spine and neck are left to
  `fill_missing`.
Joint tracks that miss samples (a marker's gap) are interpolated as the marker readers fill gaps (formats/body/gaps.py).

Outputs (`attach_markers`, `place_markers`): each marker rides on one body segment, the one whose joint it makes
(a knee marker on the thigh, a malleolus on the shank, ...), else the segment in whose frame it keeps the steadiest
coordinates over the content clip; it keeps its mean coordinates in that frame, on a limb in the bone's lengths: a
body of other proportions carries the content's segment scaled with its bone, so a marker stays at its joint and on
the skin (a generated foot 0.6-0.7x the content's has its heel that much nearer its lower ankle; with the content's
centimetres from the bone it stood under the floor).
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, replace

import numpy as np

from dlord.formats.body.gaps import fill_gaps
from dlord.formats.body.geometry import body_lengths, nanmedian, vector_lengths, with_bone_lengths
from dlord.formats.body.joints import bare_name
from dlord.formats.body.rotations import best_fit_rotation, unit_vectors
from dlord.formats.motion import UNIT_TO_METRES, metres_per_unit

# landmark -> its spellings after `_key`; {s}: l / r, {side}: left / right
_SIDED = {
    "asis": ("{s}asi", "{s}asis", "asis{s}", "{side}asis", "{s}fwt"),
    "psis": ("{s}psi", "{s}psis", "psis{s}", "{side}psis", "{s}bwt"),
    "knee_lat": ("{s}kne", "{s}knee", "{s}kneelat", "{s}kneelateral", "{side}knee"),
    "knee_med": ("{s}kneemed", "{s}kneemedial", "{s}knein", "{s}kne2", "{s}mkne", "{s}kneem"),
    "ankle_lat": ("{s}ank", "{s}ankle", "{s}anklelat", "{s}anklelateral", "{s}lmal", "{side}ankle"),
    "ankle_med": ("{s}anklemed", "{s}anklemedial", "{s}ankin", "{s}ank2", "{s}mmal", "{s}ankm"),
    "toe": ("{s}toe", "{s}toetip", "{s}toes", "{side}toe"),
    "shoulder": ("{s}sho", "{s}shoulder", "{s}acromium", "{s}acromion", "{s}acr", "{side}shoulder"),
    "elbow": ("{s}elb", "{s}elbow", "{s}elbowlat", "{s}elbowmed", "{s}elbowlateral", "{s}elbowmedial", "{s}elbin",
              "{side}elbow"),
    "wrist": ("{s}wra", "{s}wrb", "{s}wri", "{s}wrist", "{s}wristmed", "{s}wristlat", "{s}wristmedial",
              "{s}wristlateral", "{side}wrist"),
    "head": ("{s}fhd", "{s}bhd", "{s}temple", "{s}head"),
    "thorax": ("{s}clavicle",),
    "thigh": ("{s}thi", "{s}thigh", "{s}thighupper", "{s}thighfront", "{s}thighrear", "{s}th1", "{s}th2", "{s}th3",
              "{s}th4"),
    "shank": ("{s}tib", "{s}sha", "{s}shank", "{s}shankupper", "{s}shankfront", "{s}shankrear", "{s}sh1", "{s}sh2",
              "{s}sh3", "{s}sh4"),
    "foot": ("{s}hee", "{s}heel", "{s}toe", "{s}toetip", "{s}midfootsup", "{s}midfootlat", "{s}toelat", "{s}toemed",
             "{s}mt5", "{s}footmedial", "{s}footlateral", "{s}foo", "{s}foo2"),
}
_CENTRAL = {"sacrum": ("sacr", "sacrum", "vsacral", "vsac", "s2", "sacral"),
            "head": ("tophead", "head", "vertex"),
            "thorax": ("c7", "t10", "clav", "strn", "sternum", "ij", "px", "t1", "ster", "xiph")}
_SIDES = {"left": {"s": "l", "side": "left"}, "right": {"s": "r", "side": "right"}}
_MEDIAL_M = {"knee": 0.055, "ankle": 0.042}  # Plug-in Gait: half a typical joint width + a 7 mm marker radius
_HEAD_ABOVE = 0.3  # a head without markers: this much of the pelvis -> shoulders length above the shoulders
_RIDGE = 1e-4  # SCoRE's ridge, per frame: a hinge's free direction stays finite


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", bare_name(name).lower())


@dataclass(frozen=True)
class Rule:
    """How one canonical joint is made: `kind` 'mean' | 'hip' | 'medial' | 'score' | 'head'; `markers` the marker
    indices it reads; `params` what was fitted on the clip; `how` the line `dlord info` prints."""

    kind: str
    markers: tuple[int, ...]
    how: str
    params: tuple = ()


@dataclass
class MarkerRules:
    """A marker file's canonical joints as rules over its markers (`match_markers`)."""

    rules: dict[str, Rule]
    names: list[str]

    def centres(self, positions: np.ndarray) -> np.ndarray:
        """Canonical joints [T, 19, 3] (float64, NaN for joints without a rule) of marker positions [T, M, 3];
        a joint's missing samples are interpolated (held at the ends)."""
        from dlord.formats.body.humanoid import CANONICAL_NAMES

        p = np.asarray(positions, np.float64)
        out = np.full((len(p), len(CANONICAL_NAMES), 3), np.nan)
        at = {n: k for k, n in enumerate(CANONICAL_NAMES)}
        for joint in _ORDER:
            if joint in self.rules:
                out[:, at[joint]] = _evaluate(self.rules[joint], joint, p, lambda n: out[:, at[n]])
        some = [k for k in range(out.shape[1]) if np.isfinite(out[:, k]).all(axis=-1).any()]
        if len(p) and np.isnan(out[:, some]).any():
            out[:, some] = fill_gaps(out[:, some], len(p))[0]
        return out


_ORDER = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_toe",
          "right_toe", "chest", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
          "right_wrist", "head")


def _direction(v: np.ndarray) -> np.ndarray:
    return unit_vectors(v)[0]


def _pelvis_frame(p: np.ndarray, markers: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(origin [T, 3], axes [T, 3, 3], columns forward, up, right) of (LASIS, RASIS, posterior markers...)."""
    left, right, back = p[:, markers[0]], p[:, markers[1]], p[:, list(markers[2:])].mean(axis=1)
    origin = 0.5 * (left + right)
    z = _direction(right - left)
    x = origin - back
    x = _direction(x - z * np.sum(x * z, axis=-1, keepdims=True))
    return origin, np.stack([x, np.cross(z, x), z], axis=-1)


def _cluster_pose(points: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid [T, 3], rotation [T, 3, 3]) that best carries a cluster's reference `shape` [K, 3] (centred) onto
    `points` [T, K, 3] (Kabsch, by `best_fit_rotation`)."""
    centre = points.mean(axis=1)
    turn, _ = best_fit_rotation(np.broadcast_to(shape, points.shape), points - centre[:, None])
    return centre, turn


def _cluster(p: np.ndarray, markers: tuple[int, ...], joints: tuple[str, ...], joint) -> np.ndarray:
    return np.concatenate([p[:, list(markers)], *(joint(j)[:, None] for j in joints)], axis=1)


def _evaluate(rule: Rule, joint: str, p: np.ndarray, joint_track) -> np.ndarray:
    """One joint's track [T, 3] by its rule; `joint_track(name)` gives a joint made before it."""
    if rule.kind == "mean":  # of the markers, or of the means of groups of them (`params`)
        return np.mean([p[:, list(g)].mean(axis=1) for g in rule.params or (rule.markers,)], axis=0)
    if rule.kind == "hip":
        origin, axes = _pelvis_frame(p, rule.markers)
        return origin + np.einsum("tij,j->ti", axes, rule.params[0])
    if rule.kind == "medial":
        above, distance, sign = rule.params
        lateral = p[:, rule.markers[0]]
        axis = _direction(lateral - joint_track(above))
        across = _direction(joint_track("left_hip") - joint_track("right_hip"))
        medial = across - axis * np.sum(across * axis, axis=-1, keepdims=True)
        return lateral - sign * distance * _direction(medial)
    if rule.kind == "score":
        (m1, j1, shape1, a), (m2, j2, shape2, b) = rule.params
        o1, r1 = _cluster_pose(_cluster(p, m1, j1, joint_track), shape1)
        o2, r2 = _cluster_pose(_cluster(p, m2, j2, joint_track), shape2)
        return 0.5 * (o1 + np.einsum("tij,j->ti", r1, a) + o2 + np.einsum("tij,j->ti", r2, b))
    shoulders = 0.5 * (joint_track("left_shoulder") + joint_track("right_shoulder"))  # "head": an estimate
    return shoulders + _HEAD_ABOVE * (shoulders - joint_track("pelvis"))


# ------------------------------------------------------------------------------------------------ matching

def _landmarks(names: list[str], present: np.ndarray) -> dict[str, list[int]]:
    """'left_asis', 'sacrum', ... -> indices of the markers spelled so (a name may serve several landmarks), of
    those `present` (seen in some frame: a file may list markers it never recorded)."""
    keys = [_key(n) if seen else "" for n, seen in zip(names, present)]
    found: dict[str, list[int]] = {}
    for landmark, spellings in _SIDED.items():
        for side, words in _SIDES.items():
            wanted = {s.format(**words) for s in spellings}
            hits = [i for i, k in enumerate(keys) if k in wanted]
            if hits:
                found[f"{side}_{landmark}"] = hits
    for landmark, spellings in _CENTRAL.items():
        hits = [i for i, k in enumerate(keys) if k in spellings]
        if hits:
            found.setdefault(landmark, []).extend(hits)
    return found


def _subjects(names: list[str], present: np.ndarray) -> tuple[list[str], list[str]]:
    """(each marker's subject, its prefix: 'Anna' of 'Anna:LASI'; the subjects whose markers are lab landmarks,
    in the order of their first landmark)."""
    subjects = [n.rsplit(":", 1)[0] if ":" in n else "" for n in names]
    landmarks = sorted(i for k in _landmarks(names, present).values() for i in k)
    return subjects, list(dict.fromkeys(subjects[i] for i in landmarks))


def _one_subject(names: list[str], present: np.ndarray) -> np.ndarray:
    """`present` kept to one subject's markers where a file holds several ('Anna:LASI', 'Bob:LASI': two people in
    one Vicon trial), the first whose markers are lab landmarks: the rules read every marker of a name, and made
    one body of both (a chest between them, a head 2.9 m up)."""
    subjects, bodies = _subjects(names, present)
    return present if len(bodies) < 2 else present & (np.array(subjects) == bodies[0])


def first_subject(motion):
    """`motion` with the first subject's markers only where a file holds several (`_one_subject`), the subjects
    named in meta["subjects"]: the others rode the first one's segments in its outputs (2 m aside, some under the
    floor)."""
    names = list(motion.joint_names)
    if not any(":" in n for n in names):
        return motion
    subjects, bodies = _subjects(names, np.isfinite(motion.positions).all(axis=-1).any(axis=0))
    if len(bodies) < 2:
        return motion
    kept = motion.subset([n for n, s in zip(names, subjects) if s == bodies[0]])
    return replace(kept, meta={**motion.meta, "subjects": bodies})


def _file_metres(motion, width: float) -> float:
    """Metres per file unit: the reader's units, else the one that makes the ASIS width a pelvis's (0.15-0.45 m)."""
    known = metres_per_unit(motion.units)
    if known:
        return known
    return next((m for m in (UNIT_TO_METRES[u] for u in ("mm", "cm", "m")) if 0.15 <= width * m <= 0.45), 1.0)


def match_markers(motion, given: dict[str, int] | None = None) -> tuple[MarkerRules | None, list[str]]:
    """(the rules this marker file's names allow, the canonical joints that stay without one); (None, []) when no
    name is a lab landmark. `given`: canonical -> marker index a user's joint map names (wins over the rules)."""
    from dlord.formats.body.humanoid import REQUIRED

    names = list(motion.joint_names)
    p = motion.positions.astype(np.float64)
    marks = _landmarks(names, _one_subject(names, np.isfinite(p).all(axis=-1).any(axis=0)))
    if not any(k.endswith(("asis", "knee_lat", "ankle_lat", "shoulder")) for k in marks):
        return None, []
    rules = {c: Rule("mean", (i,), "user map") for c, i in (given or {}).items()}
    tracks: dict[str, np.ndarray] = {}

    def track(joint: str) -> np.ndarray:
        if joint not in tracks:
            tracks[joint] = _evaluate(rules[joint], joint, p, track)
        return tracks[joint]

    def add(joint: str, rule: Rule | None) -> None:
        if joint not in rules and rule is not None:
            rules[joint] = rule

    back = ([marks["left_psis"][0], marks["right_psis"][0]] if "left_psis" in marks and "right_psis" in marks
            else marks.get("sacrum", [])[:1])
    metres = metres_per_unit(motion.units)
    if "left_asis" in marks and "right_asis" in marks and back:
        pelvis = (marks["left_asis"][0], marks["right_asis"][0], *back)
        add("pelvis", Rule("mean", pelvis, "ASIS midpoint and PSIS / sacrum midpoint, halved",
                           (pelvis[:2], tuple(back))))
        width = float(nanmedian(vector_lengths(p[:, pelvis[0]] - p[:, pelvis[1]])))
        depth = float(nanmedian(vector_lengths(0.5 * (p[:, pelvis[0]] + p[:, pelvis[1]])
                                               - p[:, list(back)].mean(axis=1))))
        metres = _file_metres(motion, width)
        mm = 0.001 / metres
        for side, sign in (("left", -1.0), ("right", 1.0)):
            offset = np.array([-0.24 * depth - 9.9 * mm, -0.30 * width - 10.9 * mm, sign * (0.33 * width + 7.3 * mm)])
            add(f"{side}_hip", Rule("hip", pelvis, "Harrington 2007 regression", (offset,)))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for joint, above, cluster_above, cluster in (("knee", "hip", "thigh", "shank"), ("ankle", "knee", "shank",
                                                                                        "foot")):
            lat, med = marks.get(f"{side}_{joint}_lat"), marks.get(f"{side}_{joint}_med")
            name, parent = f"{side}_{joint}", f"{side}_{above}"
            if lat and med:
                add(name, Rule("mean", (lat[0], med[0]), "lateral / medial midpoint"))
            elif (lat or med) and parent in rules and "left_hip" in rules and metres:
                one = (lat or med)[0]
                add(name, Rule("medial", (one,), f"moved {_MEDIAL_M[joint] * 1000:.0f} mm medially",
                               (parent, _MEDIAL_M[joint] / metres, sign if lat else -sign)))
            elif parent in rules and f"{side}_{cluster}" in marks:
                add(name, _score(p, marks.get(f"{side}_{cluster_above}", []), (parent,),
                                 marks[f"{side}_{cluster}"], track))
        for joint in ("toe", "shoulder", "elbow", "wrist"):
            if f"{side}_{joint}" in marks:
                ids = tuple(marks[f"{side}_{joint}"][:1] if joint == "toe" else marks[f"{side}_{joint}"])
                add(f"{side}_{joint}", Rule("mean", ids, "mean" if len(ids) > 1 else "marker"))
    for joint in ("chest", "head"):
        region = "thorax" if joint == "chest" else "head"
        ids = tuple(marks.get(region, []) + marks.get(f"left_{region}", []) + marks.get(f"right_{region}", []))
        if ids:
            add(joint, Rule("mean", ids, "mean" if len(ids) > 1 else "marker"))
    if {"left_shoulder", "right_shoulder", "pelvis"} <= set(rules):
        add("head", Rule("head", (), f"estimated: {_HEAD_ABOVE:g} x pelvis -> shoulders above the shoulders"))
    rules = {c: rules[c] for c in _ORDER if c in rules}
    return MarkerRules(rules, names), [c for c in REQUIRED if c not in rules]


def _score(p, above: list[int], above_joints: tuple[str, ...], below: list[int], track) -> Rule | None:
    """The functional centre (SCoRE) of the joint between two marker clusters (each with 3+ points, a joint made
    before counting as one): the point that moves with both, by least squares over the clip."""
    first = _cluster(p, tuple(above), above_joints, track)
    second = p[:, below]
    if first.shape[1] < 3 or second.shape[1] < 3:
        return None
    valid = np.isfinite(first).all(axis=(1, 2)) & np.isfinite(second).all(axis=(1, 2))
    if valid.sum() < 10:
        return None
    shapes = []
    for points in (first, second):
        ref = points[np.flatnonzero(valid)[0]]
        shapes.append(ref - ref.mean(axis=0))
    o1, r1 = _cluster_pose(first[valid], shapes[0])
    o2, r2 = _cluster_pose(second[valid], shapes[1])
    a = np.concatenate([r1, -r2], axis=2)  # [T, 3, 6]: r1 c1 + o1 = r2 c2 + o2
    normal = np.einsum("tki,tkj->ij", a, a)
    x = np.linalg.solve(normal + _RIDGE * len(a) * np.eye(6), np.einsum("tki,tk->i", a, o2 - o1))
    # slid along the hinge (the least determined direction) to the left-right offset of the joint above
    free = np.linalg.eigh(normal)[1][:, 0]
    centre = 0.5 * (o1 + np.einsum("tij,j->ti", r1, x[:3]) + o2 + np.einsum("tij,j->ti", r2, x[3:]))
    along = 0.5 * (np.einsum("tij,j->ti", r1, free[:3]) + np.einsum("tij,j->ti", r2, free[3:]))
    across = _direction(track("left_hip") - track("right_hip"))[valid]
    pelvis = track("pelvis")[valid]
    wanted = np.sum((track(above_joints[0])[valid] - pelvis) * across, axis=-1)
    reach = float(np.mean(np.sum(along * across, axis=-1)))
    if abs(reach) > 0.5:  # the hinge runs left-right
        x = x + free * float(np.mean(wanted - np.sum((centre - pelvis) * across, axis=-1))) / reach
    ids = tuple(above) + tuple(below)
    return Rule("score", ids, "functional centre, SCoRE",
                ((tuple(above), above_joints, shapes[0], x[:3]), (tuple(below), (), shapes[1], x[3:])))


# ------------------------------------------------------------------------------------------------ outputs

# segment -> (origin joint, joints the bone runs to (their midpoint), lateral reference); a leg's (an arm's)
# reference is the normal of its hip-knee-ankle (shoulder-elbow-wrist) plane, steadied by the hips' (shoulders')
# left-right axis where the limb is straight
_SEGMENTS = {
    "pelvis": ("pelvis", ("left_hip", "right_hip"), "hips"), "torso": ("chest", ("pelvis",), "shoulders"),
    "head": ("head", ("neck",), "shoulders"),
    **{f"{side}_{segment}": (top, (bottom,), limb) for side in ("left", "right") for segment, top, bottom, limb in (
        ("thigh", f"{side}_hip", f"{side}_knee", f"{side}_leg"), ("shank", f"{side}_knee", f"{side}_ankle",
                                                                    f"{side}_leg"),
        ("foot", f"{side}_ankle", f"{side}_toe", f"{side}_leg"),
        ("upper_arm", f"{side}_shoulder", f"{side}_elbow", f"{side}_arm"),
        ("forearm", f"{side}_elbow", f"{side}_wrist", f"{side}_arm"))},
}
# the segment a joint's own markers ride on: the one the joint ends (or starts) where it is rigid
_JOINT_SEGMENT = {"pelvis": "pelvis", "chest": "torso", "head": "head", "left_hip": "pelvis", "right_hip": "pelvis",
                  **{f"{side}_{joint}": f"{side}_{segment}" for side in ("left", "right") for joint, segment in (
                      ("knee", "thigh"), ("ankle", "shank"), ("toe", "foot"), ("shoulder", "upper_arm"),
                      ("elbow", "upper_arm"), ("wrist", "forearm"))}}
_RIGID = ("pelvis", "torso", "head")  # segments whose markers spread far past a short bone (pelvis -> hips)
_STEADY = 0.2  # the weight of the hips' / shoulders' axis in a limb's reference: a straight limb's plane is none


@dataclass
class MarkerAttachment:
    """A marker file's markers on the canonical body's segments: per marker its segment (`_SEGMENTS` order, -1
    for one never recorded) and mean coordinates there (across, forward, along the bone: in its lengths, the
    content's median one across and forward, each frame's along; file units on a `_RIGID` segment)."""

    names: list[str]
    segments: np.ndarray
    local: np.ndarray
    parents: np.ndarray | None = None  # a rig's tree (its points are joints, `attach_points`), None: markers
    joint_of: np.ndarray | None = None  # per point, the canonical joint it is (-1: none; `attach_points`)
    lengths: np.ndarray | None = None  # per point, its bone to its tree parent in the content (`attach_points`)


def _segment_frames(joints: np.ndarray, segment: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin [T, 3], axes [T, 3, 3]: columns across, forward, along the bone, length [T] (1 for `_RIGID`)) of a
    segment of canonical joints [T, 19, 3]."""
    from dlord.formats.body.humanoid import CANONICAL_NAMES

    j = lambda name: joints[:, CANONICAL_NAMES.index(name)]  # noqa: E731
    top, ends, reference = _SEGMENTS[segment]
    bone = np.mean([j(e) for e in ends], axis=0) - j(top)
    length = vector_lengths(bone)
    along = bone / np.maximum(length[:, None], 1e-12)
    if reference in ("hips", "shoulders"):
        ref = j(f"left_{reference[:-1]}") - j(f"right_{reference[:-1]}")
    else:
        side, limb = reference.split("_")
        a, b, c = ((f"{side}_hip", f"{side}_knee", f"{side}_ankle") if limb == "leg" else
                   (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"))
        bend = np.cross(j(b) - j(a), j(c) - j(b)) * (1.0 if limb == "leg" else -1.0)
        bend /= np.maximum((vector_lengths(j(b) - j(a)) * vector_lengths(j(c) - j(b)))[:, None], 1e-12)
        pair = "hip" if limb == "leg" else "shoulder"
        ref = bend + _STEADY * _direction(j(f"left_{pair}") - j(f"right_{pair}"))
    across = _direction(ref - along * np.sum(ref * along, axis=-1, keepdims=True))
    if segment in _RIGID:  # file units along the bone: its markers keep their distances, whatever the bone's length
        length = np.ones_like(length)
    return j(top), np.stack([across, np.cross(along, across), along], axis=-1), length


def _local(markers: np.ndarray, frames) -> np.ndarray:
    """Markers [T, M, 3] in a segment's frames: [T, M, 3], the last coordinate in bone lengths."""
    origin, axes, length = frames
    local = np.einsum("tji,tmj->tmi", axes, markers - origin[:, None])
    local[..., 2] /= np.maximum(length[:, None], 1e-12)
    return local


def attach_markers(motion, joints: np.ndarray, rules: MarkerRules,
                   own: dict[int, str] | None = None) -> MarkerAttachment:
    """Each of `motion`'s markers on a segment of its canonical joints [T, 19, 3] (in the motion's frame, every
    joint filled): a joint's own markers on that joint's segment (`_JOINT_SEGMENT`; `own`: marker -> segment,
    given), the others on the segment in whose frame they are steadiest (least variance, the along-bone
    coordinate in file units)."""
    markers = np.asarray(motion.positions, np.float64)
    names = list(_SEGMENTS)
    if own is None:
        own = {i: _JOINT_SEGMENT[joint] for joint, rule in rules.rules.items() if rule.kind != "score"
               for i in rule.markers}
    spread = np.full((len(names), markers.shape[1]), np.inf)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker missing in every frame: no spread (inf), no warning
        for k, segment in enumerate(names):  # one segment at a time: a long clip's coordinates are held once
            frames = _segment_frames(joints, segment)
            local = _local(markers, frames)
            local[..., 2] *= np.nanmedian(frames[2])
            var = np.nanvar(local, axis=0).sum(-1)
            spread[k] = np.where(np.isfinite(var), var, np.inf)
    segments = np.where(np.isfinite(spread).any(0), np.argmin(spread, 0), -1)
    for i, segment in own.items():
        segments[i] = names.index(segment)
    local = np.full((markers.shape[1], 3), np.nan)
    for k, segment in enumerate(names):
        on = np.flatnonzero(segments == k)
        if len(on):
            frames = _segment_frames(joints, segment)
            size = np.nanmedian(frames[2])  # (the bone's length in the content; 1 on a rigid segment)
            local[on] = _rigid_mean(_local(markers[:, on], frames) * np.array([1.0, 1.0, size])) / size
    local[segments < 0] = np.nan
    return MarkerAttachment(list(motion.joint_names), segments, local)


def attach_points(motion, joints: np.ndarray, indices: dict[str, int]) -> MarkerAttachment:
    """`attach_markers` for a rig stored as positions (a CSV of joints, a C3D / TRC with its tree; no BVH channels
    to solve onto): a point that is a canonical joint (`indices`: canonical name -> the rig's point) comes back at
    that joint, every other point (fingers, twist bones, a clavicle, props) rides on the segment of its nearest
    mapped ancestor (a clavicle on the chest's, fingers on the forearm); the rig's tree is kept for the file."""
    from dlord.formats.body.humanoid import CANONICAL_NAMES

    segment_of = {**_JOINT_SEGMENT, "spine": "torso", "neck": "torso"}
    canonical_at = {i: c for c, i in indices.items() if i >= 0}
    parents = np.asarray(motion.parents, np.int64)
    tree = len(parents) == len(motion.joint_names)  # (no tree: only the mapped points have a segment of their own)
    own = {}
    for point in range(len(motion.joint_names)):
        j = point
        for _ in range(len(parents) if tree else 0):  # (bounded: a malformed tree may hold a cycle)
            if j < 0 or j in canonical_at:
                break
            j = int(parents[j])
        if j in canonical_at:
            own[point] = segment_of[canonical_at[j]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a point missing in every frame: no place, no length
        attached = attach_markers(motion, joints, MarkerRules({}, list(motion.joint_names)), own)
        lengths = body_lengths(motion.positions, parents) if tree else None
    joint_of = np.full(len(attached.names), -1, np.int64)
    for i, c in canonical_at.items():
        joint_of[i] = CANONICAL_NAMES.index(c)
    if not tree:
        return replace(attached, joint_of=joint_of)
    return replace(attached, parents=parents, joint_of=joint_of, lengths=lengths)


def _rigid_mean(local: np.ndarray) -> np.ndarray:
    """[K, 3]: markers' coordinates [T, K, 3] in a segment's frames as one rigid shape (their mean after each frame
    is turned onto the first, Procrustes) at their mean pose: skin and a segment frame made of joints move against
    each other, and plain means would pull markers that swing about the frame together (a head's, by 10%)."""
    whole = local[np.isfinite(local).all(axis=(1, 2))]
    if len(whole) == 0 or local.shape[1] < 3:
        with np.errstate(all="ignore"):
            return np.nanmean(local, axis=0)
    first = whole[0] - whole[0].mean(axis=0)
    centre, turn = _cluster_pose(whole, first)
    shape = np.einsum("tji,tkj->tki", turn, whole - centre[:, None]).mean(axis=0)
    centre, turn = _cluster_pose(whole.mean(axis=0)[None], shape)
    return centre[0] + shape @ turn[0].T


def place_markers(attachment: MarkerAttachment, joints: np.ndarray) -> np.ndarray:
    """The attached markers [T, M, 3] (float32) on canonical joints [T, 19, 3]: each in its segment's frames; a
    rig's point that is a canonical joint (`joint_of`) at that joint."""
    out = np.full((len(joints), len(attachment.names), 3), np.nan, np.float32)
    for k, segment in enumerate(_SEGMENTS):
        on = np.flatnonzero(attachment.segments == k)
        if len(on):
            origin, axes, length = _segment_frames(np.asarray(joints, np.float64), segment)
            local = attachment.local[on][None] * length[:, None, None]
            out[:, on] = origin[:, None] + np.einsum("tij,tmj->tmi", axes, local)
    if attachment.joint_of is not None:
        own = np.flatnonzero(attachment.joint_of >= 0)
        out[:, own] = np.asarray(joints)[:, attachment.joint_of[own]]
    if attachment.lengths is not None:  # a rig's other points at its own bone lengths, from their placed parents:
        # a point's mean place in its segment's frames is pulled towards the joint it swings about (a hand's
        # fingers about the wrist, on the forearm's segment: 2.6 % short; a toe's end 2.4 %)
        held = np.where((attachment.joint_of >= 0) | ~np.isfinite(attachment.lengths), -1, attachment.parents)
        out = with_bone_lengths(out, held, np.nan_to_num(attachment.lengths), in_place=True)
        bridges = _bridge(out, attachment.parents, attachment.joint_of, attachment.lengths)
        held[bridges] = -1
        if np.isin(held, bridges).any():  # a bridge's other points, from where it now is
            out = with_bone_lengths(out, held, np.nan_to_num(attachment.lengths), in_place=True)
    return out


def _bridge(out: np.ndarray, parents: np.ndarray, joint_of: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Move each point of a rig that is no canonical joint but the parent of exactly one (a clavicle before the
    shoulder, a twist bone before the knee, a spine joint the body skips) onto the circle where both its bones keep
    the rig's lengths, nearest where its segment put it: placed from its parent alone, the bone to that joint took
    whatever the body's pose gave (a HumanIK TRC's Spine -> Spine1 4.5 in: 2.9 to 13 in). In place; the points
    moved."""
    mapped, known = joint_of >= 0, np.isfinite(lengths)
    child = np.flatnonzero(mapped & known & (parents >= 0))
    bridge = parents[child]
    fits = ~mapped[bridge] & known[bridge] & (parents[bridge] >= 0)
    child, bridge = child[fits], bridge[fits]
    ids, counts = np.unique(bridge, return_counts=True)
    single = np.isin(bridge, ids[counts == 1])  # (two joints hanging from one point: no circle keeps both)
    child, bridge = child[single], bridge[single]
    if not len(bridge):
        return bridge
    top = out[:, parents[bridge]].astype(np.float64)
    span = out[:, child] - top
    d = np.maximum(vector_lengths(span), 1e-12)[..., None]
    axis = span / d
    first, second = lengths[bridge][:, None], lengths[child][:, None]
    along = np.clip((first ** 2 - second ** 2 + d ** 2) / (2 * d), -first, first)
    guess = out[:, bridge] - top
    side = guess - axis * np.sum(guess * axis, axis=-1, keepdims=True)
    side /= np.maximum(vector_lengths(side), 1e-12)[..., None]
    out[:, bridge] = top + axis * along + side * np.sqrt(np.maximum(first ** 2 - along ** 2, 0.0))
    return bridge
