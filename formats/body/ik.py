"""Inverse kinematics: joint positions (e.g. what the generator emits) -> local rotations on a real BVH skeleton.

`solve_ik` walks the skeleton once, parents before children, every step vectorized over frames (`solve_ik_clips`:
over the frames of several clips onto one skeleton at once, each clip's own steps kept its own; the arrays are
element-major, [J, 3, 3, T], so each step is a few numpy calls on contiguous runs of frames). At each joint it
knows the joint's world position (from its parent) and chooses the world rotation that points its bones at the
targets:

* the "aims" of a joint are its nearest targeted descendants, reached through untargeted joints (CMU's
  LHipJoint, LowerBack, Neck, LeftShoulder, LeftFingerBase ... sit between two targeted joints, at zero offset);
  the vector to an aim, in the joint's frame, goes through those intermediate joints at their current (prior or
  identity) rotation;
* one aim: swing alignment, the smallest rotation taking the current bone direction onto the target direction,
  applied on top of the prior rotation (so the prior's twist is kept) or, without a prior, on top of a per-clip
  reference (the smallest rotation from the rest direction to the clip's mean direction: minimal twist, and no
  180-degree flip where a rig's rest pose points a bone away from where it goes, e.g. Bandai-Namco's legs);
* several aims (hips: both legs + spine; chest: neck + both shoulders): the best-fit rotation of the unit
  directions (Kabsch / Wahba, `best_fit_rotation`), falling back to swing alignment where they are collinear;
* the parent of a hinge (`hinges`, the elbows: an upper arm), after its swing, is turned about its bone so that the
  hinge bends about the axis it bends about in the prior (the clip's mean; with no prior, the axis the targets'
  limb bends about, its clip's mean in the parent's frame) across the targets' limb: the forearm
  then only bends, as the content's does, where the swing kept the prior's twist and an elbow bending another way
  than the content's turned, and flipped, about its bone (`_keep_the_hinge`); an arm nearly straight that the
  turn carried over from its bent frames would bend backwards is straightened (`_straightened`); a knee (`knees`)
  likewise, its thigh's turn bounded (`KNEE_TURN`);
* untargeted intermediate joints are solved by the same rule after their parent, so their swing corrects what
  the parent's best fit could not (with the clip's own prior that correction is the identity: they keep the
  prior's rotation); joints with no targeted descendant (fingers, thumbs, leaves) keep the prior rotation;
* but for a clip's `floors` (`IKClip`): an untargeted joint, or an End Site, kept at or above a height on the up
  axis, where the prior would put it under, turns its nearest targeted ancestor (one with no targeted descendant:
  a toe; for an End Site, its own joint where that is one) up, just enough, about the axis across the foot and
  shin it hangs from: as a toe bends. A toe's end keeps the content's toe rotation, and a foot pitched otherwise
  put it through the floor: a JOINT past the toe (LAFAN1 Geno's RightToeBaseEnd) 2.5 cm at push-off, the End Site
  of a Mixamo toe 7.5 cm, of a CMU toe 9 cm; so a toe bends on the floor.

Local translations are the skeleton's offsets (fixed bone lengths) except where a joint moves freely: the
skeleton root, a child of an untargeted root that has position channels (Bandai-Namco's Hips below its ground
joint `joint_Root`), and the topmost targeted joint if it has position channels; a targeted free joint is placed
exactly on its target. Every other position channel (Bandai-Namco puts six on every joint) is written as the
offset. So the remaining error is the difference between the targets' and the skeleton's bone lengths, which
`bone_lengths="targets"` removes by rescaling the offsets to the targets' time-median bone lengths.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dlord.formats.body.contacts import EASING, eased
from dlord.formats.body.geometry import gaussian_kernel, median, vector_lengths
from dlord.formats.body.rotations import (POSITION_CHANNELS, axis_angle, best_fit_rotation, continuous_euler, cross,
                                         full_rotation_order, local_rotation_matrices, swing, three_channel_joints,
                                         unit_vectors)
from dlord.formats.motion import BvhSkeleton, Motion

BONE_LENGTH_MODES = ("skeleton", "targets")
_TINY = 1e-9


def solve_ik(target_positions: np.ndarray, target_names: list[str], skeleton: BvhSkeleton,
             prior_rotations: np.ndarray | None = None, bone_lengths: str = "skeleton", *,
             prior_translations: np.ndarray | None = None, fps: float = 30.0, units: str = "unknown",
             up_axis: str = "y", prior_matrices: np.ndarray | None = None, hinges: tuple[str, ...] = (),
             knees: tuple[str, ...] = ()) -> Motion:
    """Fit local rotations of `skeleton` so that its forward kinematics lands on `target_positions`.

    target_positions: [T, K, 3] world positions of the joints `target_names` (a subset of skeleton.names), in the
    skeleton's units and axes. prior_rotations: [T, J, 3] Euler degrees (each joint's channel order) whose twist
    is kept and which untargeted joints keep; prior_translations: [T, J, 3], used only for untargeted free joints;
    prior_matrices: `joint_major(local_rotation_matrices(skeleton, prior_rotations))` [J, 3, 3, T] when the caller
    has it already (several solves onto one rig with one prior); it is not modified. hinges, knees: the joints that
    bend as hinges, the elbows and the knees (`joints.HINGE_JOINTS`, `KNEE_JOINTS`; see `_Walk.hinge_parents`).
    bone_lengths: "skeleton" keeps the offsets; "targets" rescales each bone along its rest direction to the
    time-median target bone length (the returned motion's skeleton then has the new offsets).
    Returns a Motion on the (possibly rescaled) skeleton with rotations, translations and the FK positions of all
    J joints; meta["ik_error"] = {"mean", "max", "per_joint"} (FK vs targets, skeleton units) and
    meta["bone_length_mismatch"] = {"mean", "max", "per_bone"} (skeleton minus target median bone length,
    before any rescaling).
    """
    clip = IKClip(target_positions, prior_rotations, prior_translations, prior_matrices, fps)
    return solve_ik_clips([clip], target_names, skeleton, bone_lengths, units=units, up_axis=up_axis,
                          hinges=hinges, knees=knees)[0]


@dataclass
class IKClip:
    """One clip's part of a `solve_ik_clips` call: what `solve_ik` takes for it (targets, priors, fps)."""

    target_positions: np.ndarray
    prior_rotations: np.ndarray | None = None
    prior_translations: np.ndarray | None = None
    prior_matrices: np.ndarray | None = None
    fps: float = 30.0
    # joint, or End Site ("<joint>_End": `BvhSkeleton.end_site_name`) -> the height (on the up axis) it keeps at or
    # above (see above)
    floors: dict[str, float] | None = None


def solve_ik_clips(clips: list[IKClip], target_names: list[str], skeleton: BvhSkeleton,
                   bone_lengths: str = "skeleton", *, units: str = "unknown", up_axis: str = "y",
                   angles: bool = True, report_mismatch: bool = True, window: int | None = None,
                   hinges: tuple[str, ...] = (), knees: tuple[str, ...] = ()) -> list[Motion]:
    """`solve_ik` for several clips onto one skeleton, in one walk over their frames one after another (the walk's
    numpy calls then cost once for all of them); each clip's own steps (its bone lengths, its prior, its
    continuous angles, its fit error) stay its own, so a clip gives the same motion alone or among others.
    Every clip must have a prior or none must. angles=False leaves out the Euler angles (the motions' rotations are
    None) and walks in float32: a position file of the rig's joints needs only their positions.
    report_mismatch=False leaves out meta["bone_length_mismatch"] (its time-medians of every bone of every clip
    were 8 % of a `stylize --pairs` batch that never read them).
    One clip with a prior longer than `window` frames (default `WINDOW`) is walked a window at a time
    (`_solve_in_windows`): the same motion, in working memory that does not grow with it."""
    if bone_lengths not in BONE_LENGTH_MODES:
        raise ValueError(f"bone_lengths must be one of {', '.join(BONE_LENGTH_MODES)}, got '{bone_lengths}'")
    if not clips:
        return []
    use_prior = clips[0].prior_rotations is not None
    if any((c.prior_rotations is not None) != use_prior for c in clips):
        raise ValueError("either every clip has prior rotations or none has")
    # Without angles the walk is in float32, the precision position files keep (~1e-6 of the body's size; 1.2x
    # faster on the built-in model's outputs); the bone medians and offsets are in float64 whatever the walk's type.
    real = np.float64 if angles else np.float32
    need_medians = bone_lengths == "targets" or report_mismatch
    lengths = [_check_inputs(np.asarray(c.target_positions), target_names, skeleton, c.prior_rotations,
                             c.prior_translations)[0] for c in clips]
    parents = skeleton.parents
    target_of = {skeleton.names.index(n): k for k, n in enumerate(target_names)}
    free = _free_joints(skeleton, target_of)
    unplaced = [skeleton.names[j] for j in target_of
                if j not in free and not _has_targeted_ancestor(parents, j, target_of)]
    if unplaced and any(c.prior_translations is None for c in clips):
        raise ValueError(f"nothing places the topmost targeted joint(s) {', '.join(unplaced)}: they have no "
                         "position channels and no targeted ancestor (target the root or give prior_translations)")
    aims = _aims(parents, target_of, free)
    bones = [(a, path) for a in target_of for path in aims[a]]  # (targeted joint, path to a targeted child)
    skeletons, mismatches = [skeleton] * len(clips), [None] * len(clips)
    if need_medians:
        bone_medians = [_median_lengths(c.target_positions, target_of, bones) for c in clips]
        if report_mismatch:
            mismatches = _bone_mismatches(skeleton, bone_medians, bones)
        if bone_lengths == "targets":
            skeletons = [_rescaled(skeleton, m, bones, free) for m in bone_medians]
    walk = _Walk(skeleton, target_of, free, aims, use_prior, real, up_axis, hinges, knees)
    # (the targets' precision as the fit error compares them: that of the bone medians where they are taken)
    compared = np.float64 if need_medians else real
    if len(clips) == 1 and use_prior and lengths[0] > (window or WINDOW):
        return [_solve_in_windows(walk, clips[0], skeletons[0], compared, window or WINDOW, angles, units,
                                  up_axis, bone_lengths, mismatches[0] if report_mismatch else None)]

    starts = np.cumsum([0] + lengths[:-1])
    targets = [np.asarray(c.target_positions, dtype=compared) for c in clips]
    goals = np.concatenate([t.transpose(1, 2, 0) for t in targets], axis=-1, dtype=real)  # [K, 3, T]
    if not use_prior:
        local = np.broadcast_to(np.eye(3, dtype=real)[:, :, None], (len(skeleton.names), 3, 3, sum(lengths))).copy()
    else:
        local = np.concatenate([_prior_matrices(skeleton, c, n) for c, n in zip(clips, lengths)], axis=-1,
                               dtype=real)
    translations = walk.translations(clips, skeletons, lengths, [slice(None)] * len(clips))
    world_pos = walk(goals, local, translations, clips, skeletons, lengths, starts,
                     walk.hinge_axes(local, translations, starts))
    if angles:
        first_priors = (np.stack([np.asarray(c.prior_rotations, dtype=np.float64)[0] for c in clips]) if use_prior
                        else np.zeros((len(clips), len(skeleton.names), 3)))
        rotations = _continuous_euler(local, skeleton, first_priors, starts)
    # The walk is forward kinematics of (translations, local): the written angles are those rotations (Euler round
    # trip, ~1e-15), so its positions are the FK of the result.
    motions = []
    for k, (clip, start, n) in enumerate(zip(clips, starts, lengths)):
        frames = slice(start, start + n)
        positions = np.ascontiguousarray(world_pos[..., frames].transpose(2, 0, 1))
        clip_angles = walk.kept_unsolved(rotations[frames].copy(), clip, slice(None)) if angles else None
        meta = {"ik_error": _fit_error(positions, targets[k], target_of, skeleton.names), "bone_lengths": bone_lengths}
        if report_mismatch:
            meta["bone_length_mismatch"] = mismatches[k]
        motions.append(Motion(positions=positions, joint_names=list(skeleton.names), parents=parents,
                              fps=clip.fps, units=units, up_axis=up_axis, skeleton=skeletons[k], rotations=clip_angles,
                              translations=np.ascontiguousarray(translations[..., frames].transpose(2, 0, 1)),
                              meta=meta))
    return motions


WINDOW = 8192  # frames of one clip walked at once (`_solve_in_windows`): its working arrays, [J, 3, 3, WINDOW] float64,
# ~18 MB each on a 31-joint rig, whatever its length (a 220,000-frame output walked whole held 2.4 GB)


class _Walk:
    """The walk over a skeleton's joints, parents before children, of frames one after another (several clips', or a
    window of one clip's), each step vectorized over the frames: all that is per frame, so a window of a clip's
    frames walks as they do in the whole but for the floors' easing (`_Walk.halo` frames each side)."""

    def __init__(self, skeleton: BvhSkeleton, target_of: dict[int, int], free: set[int], aims, use_prior: bool,
                 real, up_axis: str, hinges: tuple[str, ...] = (), knees: tuple[str, ...] = ()):
        self.skeleton, self.target_of, self.free, self.aims = skeleton, target_of, free, aims
        self.use_prior, self.real, self.up_axis = use_prior, real, up_axis
        free_turning = set(three_channel_joints(skeleton))
        self.rotatable = [j in free_turning for j in range(len(skeleton.names))]
        self.untargeted_free = [j for j in free if j not in target_of]
        self.hinge_parents = self._hinge_parents(hinges, knees)

    def _hinge_parents(self, hinges: tuple[str, ...], knees: tuple[str, ...] = ()) -> dict[int, tuple]:
        """{a targeted joint whose one aim is a hinge (an upper arm, a thigh: `joints.HINGE_JOINTS`, `KNEE_JOINTS`):
        (its path to the hinge, the hinge's one path on, whether its turn is bounded)}. Such a joint is turned about
        its bone so the hinge bends in the plane it bends in on the targets (`_keep_the_hinge`): the swing alone
        kept the prior's twist, so an elbow that bends another way than the content's was turned about a far axis,
        and near a half turn from the prior it flipped (a Bandai forearm, a pure hinge in the file, turned 60-116
        degrees a frame about its bone). `knees`: hinges whose turn is bounded (`KNEE_TURN`)."""
        out = {}
        names = self.skeleton.names
        for name in hinges + knees:
            hinge = names.index(name) if name in names else None
            if hinge is None or hinge not in self.target_of or len(self.aims[hinge]) != 1 or not self.rotatable[hinge]:
                continue
            for j, paths in enumerate(self.aims):
                if len(paths) == 1 and paths[0][-1] == hinge and self.rotatable[j]:
                    out[j] = (paths[0], self.aims[hinge][0], name in knees)
        return out

    def translations(self, clips: list[IKClip], skeletons: list[BvhSkeleton], lengths: list[int],
                     frames: list[slice]) -> np.ndarray:
        """[J, 3, T]: each clip's skeleton's offsets, and its prior's translations of the free joints no target
        places, over its `frames` (`lengths` of them)."""
        n_joints = len(self.skeleton.names)
        out = np.concatenate([np.broadcast_to(s.offsets[:, :, None], (n_joints, 3, n))
                              for s, n in zip(skeletons, lengths)], axis=-1, dtype=self.real)
        if self.untargeted_free and clips[0].prior_translations is not None:
            out[self.untargeted_free] = np.concatenate(
                [np.asarray(c.prior_translations[rows], dtype=np.float64)[:, self.untargeted_free].transpose(1, 2, 0)
                 for c, rows in zip(clips, frames)], axis=-1)
        return out

    def halo(self, clip: IKClip) -> int:
        """Frames each side of a window its floors' easing (`contacts.eased`) reads: its widening and smoothing."""
        hinges = int(np.ceil(HINGE_GAP * clip.fps)) if self.hinge_parents and self.use_prior else 0
        if not clip.floors:
            return hinges
        reach = max(1, int(round(EASING * clip.fps)))
        return max(hinges, reach + len(gaussian_kernel(reach / 2)) // 2)

    def kept_unsolved(self, angles: np.ndarray, clip: IKClip, frames: slice) -> np.ndarray:
        """Euler degrees [T, J, 3] whose joints with fewer than three rotation channels, never solved, keep the
        prior's angles exactly (over its `frames`), or 0 without one."""
        unsolved = [j for j, ok in enumerate(self.rotatable) if not ok]
        angles[:, unsolved] = (np.asarray(clip.prior_rotations[frames], dtype=np.float64)[:, unsolved]
                               if self.use_prior else 0.0)
        return angles

    def hinge_axes(self, local, translations, starts: np.ndarray) -> dict[int, np.ndarray]:
        """{hinge parent (`hinge_parents`): [clips, 3]}: each clip's mean axis its hinge bends about in the prior,
        in the parent's frame (the mean over the clip's frames, from `starts`, of the cross product of the
        directions to the hinge and on from it; its length the mean sine of the bend), from the prior's `local`
        [J, 3, 3, T] and `translations` [J, 3, T] (or their rows of the joints on the way, by joint); none without
        a prior (`_targets_hinge_axes` then reads the targets')."""
        if not self.use_prior or not self.hinge_parents:
            return {}
        out = {}
        for j, (to_hinge, onward, _) in self.hinge_parents.items():
            rest = _chain_vector(to_hinge, local, translations)
            bend = _plane_vector(to_hinge, onward, local, translations)
            out[j] = _clip_means(cross(unit_vectors(rest.T)[0], unit_vectors(bend.T)[0]), starts)
        return out

    def long_hinge_axes(self, clip: IKClip, skeleton: BvhSkeleton) -> dict[int, np.ndarray]:
        """`hinge_axes` of one long clip (`_solve_in_windows`), read a `WINDOW` of frames at a time: its whole
        clip's means, from only the joints on the way."""
        if not self.use_prior or not self.hinge_parents:
            return {}
        n = len(clip.target_positions)
        joints = sorted({m for to_hinge, onward, _ in self.hinge_parents.values() for m in to_hinge + onward})
        out = {j: np.zeros((1, 3)) for j in self.hinge_parents}
        for a in range(0, n, WINDOW):
            rows = slice(a, min(n, a + WINDOW))
            local = dict(zip(joints, _prior_rows(skeleton, clip, joints, rows)))
            offsets = {m: np.broadcast_to(skeleton.offsets[m][:, None], (3, rows.stop - a)) for m in joints}
            for j, axes in self.hinge_axes(local, offsets, np.zeros(1, np.int64)).items():
                out[j] += axes * (rows.stop - a) / n
        return out

    def __call__(self, goals: np.ndarray, local: np.ndarray, translations: np.ndarray, clips: list[IKClip],
                 skeletons: list[BvhSkeleton], lengths: list[int], starts: np.ndarray,
                 hinge_axes: dict[int, np.ndarray]) -> np.ndarray:
        """World positions [J, 3, T] of the skeleton posed on `goals` [K, 3, T]; `local` [J, 3, 3, T] (the prior,
        or identities) and `translations` [J, 3, T] are solved in place. The clips' frames one after another
        (`lengths` from `starts`); `hinge_axes`: theirs (`hinge_axes`)."""
        skeleton, target_of, aims, real, rotatable = self.skeleton, self.target_of, self.aims, self.real, self.rotatable
        parents, free = skeleton.parents, self.free
        grounded = _grounded(skeleton, skeletons, clips, lengths, target_of, aims, rotatable, real)
        up = "xyz".index(self.up_axis.lower()) if grounded else None
        spans = [(slice(start, start + n), c.fps) for c, start, n in zip(clips, starts, lengths)]
        n_joints, n_frames = len(skeleton.names), sum(lengths)
        world_pos = np.empty((n_joints, 3, n_frames), real)
        world_rot = np.empty((n_joints, 3, 3, n_frames), real)
        identity = np.broadcast_to(np.eye(3, dtype=real)[:, :, None], (3, 3, n_frames))
        for j, p in enumerate(parents.tolist()):
            parent_rot = world_rot[p] if p >= 0 else identity
            if p < 0:
                if j in target_of:  # a free root stands on its target
                    translations[j] = goals[target_of[j]]
                world_pos[j] = translations[j]
            else:
                if j in free and j in target_of:
                    translations[j] = _unrotate(parent_rot, goals[target_of[j]] - world_pos[p])
                world_pos[j] = world_pos[p] + _rotate(parent_rot, translations[j])
            if aims[j] and rotatable[j]:
                rest = np.stack([_chain_vector(path, local, translations) for path in aims[j]])
                goal = np.stack([goals[target_of[path[-1]]] for path in aims[j]]) - world_pos[j]
                world = _aim(parent_rot, local[j], rest, goal, self.use_prior, starts)
                if j in self.hinge_parents:
                    to_hinge, onward, bounded = self.hinge_parents[j]
                    lower = goals[target_of[onward[-1]]] - goals[target_of[to_hinge[-1]]]
                    axes = hinge_axes[j] if self.use_prior else _targets_hinge_axes(world, goal[0], lower, starts)
                    world = _keep_the_hinge(world, np.repeat(axes, lengths, axis=0), goal[0], lower, spans,
                                            bounded)
                local[j] = world if p < 0 else _compose(parent_rot, world, transpose_first=True)
            world_rot[j] = local[j] if p < 0 else _compose(parent_rot, local[j])
            if j in grounded:
                knee = world_pos[parents[p]] if parents[p] >= 0 else world_pos[p]
                world_rot[j] = _above_floors(world_rot[j], world_pos[j], world_pos[j] - world_pos[p],
                                             knee - world_pos[p], grounded[j], local, translations, up, spans)
                local[j] = world_rot[j] if p < 0 else _compose(parent_rot, world_rot[j], transpose_first=True)
        return world_pos


def _solve_in_windows(walk: _Walk, clip: IKClip, skeleton: BvhSkeleton, compared, window: int, angles: bool,
                      units: str, up_axis: str, bone_lengths: str, mismatch: dict | None) -> Motion:
    """`solve_ik_clips` of one clip with a prior, `window` frames at a time: each window walked with `_Walk.halo`
    frames of its neighbours each side (the floors' easing reads them), its Euler angles going on from those of the
    frame before (`_continuous_euler`), so each frame is solved as in the whole clip. Only the result is of the
    clip's length: [T, J, 3] angles and translations as written, and the positions in float32, what a
    Motion holds (no file of angles writes them). The fit error is summed window by window (its mean then rounds
    otherwise than the whole clip's)."""
    n, names = len(clip.target_positions), walk.skeleton.names
    halo, real, n_joints = walk.halo(clip), walk.real, len(names)
    positions = np.empty((n, n_joints, 3), np.float32)
    translations = np.empty((n, n_joints, 3), real)
    rotations = np.empty((n, n_joints, 3)) if angles else None
    joints = sorted(walk.target_of)
    total, worst, per_joint, euler = 0.0, 0.0, np.zeros(len(joints)), None
    hinge_axes = walk.long_hinge_axes(clip, skeleton)
    for a in range(0, n, window):
        b = min(n, a + window)
        lo, hi = max(0, a - halo), min(n, b + halo)
        rows = slice(lo, hi)
        goals = np.ascontiguousarray(np.asarray(clip.target_positions[rows], dtype=compared).transpose(1, 2, 0),
                                     dtype=real)
        local = (np.array(clip.prior_matrices[..., rows], dtype=real) if clip.prior_matrices is not None else
                 joint_major(local_rotation_matrices(skeleton, np.asarray(clip.prior_rotations[rows], np.float64)))
                 .astype(real, copy=False))
        moved = walk.translations([clip], [skeleton], [hi - lo], [rows])
        world_pos = walk(goals, local, moved, [clip], [skeleton], [hi - lo], np.zeros(1, np.int64), hinge_axes)
        kept = slice(a - lo, b - lo)
        posed = world_pos[..., kept].transpose(2, 0, 1)
        positions[a:b] = posed
        translations[a:b] = moved[..., kept].transpose(2, 0, 1)
        if angles:
            before = np.asarray(clip.prior_rotations[0], np.float64) if a == 0 else euler[-1]
            euler = _continuous_euler(local[..., kept], walk.skeleton, before[None], np.zeros(1, np.int64))
            rotations[a:b] = walk.kept_unsolved(euler.copy(), clip, slice(a, b))
        goal_rows = np.asarray(clip.target_positions[a:b], dtype=compared)
        distance = vector_lengths(posed[:, joints] - goal_rows[:, [walk.target_of[j] for j in joints]])
        total, worst, per_joint = total + distance.sum(), max(worst, float(distance.max())), per_joint + distance.sum(0)
    error = {"mean": float(total / (n * len(joints))), "max": worst,
             "per_joint": dict(zip([names[j] for j in joints], (per_joint / n).tolist()))}
    meta = {"ik_error": error, "bone_lengths": bone_lengths}
    if mismatch is not None:
        meta["bone_length_mismatch"] = mismatch
    return Motion(positions=positions, joint_names=list(names), parents=walk.skeleton.parents, fps=clip.fps,
                  units=units, up_axis=up_axis, skeleton=skeleton, rotations=rotations, translations=translations,
                  meta=meta)


def joint_major(matrices: np.ndarray) -> np.ndarray:
    """[T, J, 3, 3] -> a contiguous [J, 3, 3, T], each matrix element a run of frames (what `solve_ik` walks; give
    it as prior_matrices to reuse)."""
    return np.ascontiguousarray(np.asarray(matrices, np.float64).transpose(1, 2, 3, 0))


def _prior_rows(skeleton: BvhSkeleton, clip: IKClip, joints: list[int], rows: slice) -> list[np.ndarray]:
    """The prior's local rotations of some joints over some frames, each [3, 3, t] (element-major)."""
    if clip.prior_matrices is not None:
        return [np.asarray(clip.prior_matrices[j][..., rows], np.float64) for j in joints]
    matrices = local_rotation_matrices(skeleton, np.asarray(clip.prior_rotations[rows], np.float64)[:, joints], joints)
    return list(np.moveaxis(matrices, (0, 1), (-1, 0)))


def _prior_matrices(skeleton: BvhSkeleton, clip: IKClip, n_frames: int) -> np.ndarray:
    if clip.prior_matrices is None:
        return joint_major(local_rotation_matrices(skeleton, np.asarray(clip.prior_rotations, dtype=np.float64)))
    if np.shape(clip.prior_matrices) != (len(skeleton.names), 3, 3, n_frames):
        raise ValueError(f"prior matrices must be [{len(skeleton.names)}, 3, 3, {n_frames}] (joint-major), "
                         f"got {list(np.shape(clip.prior_matrices))}")
    return clip.prior_matrices  # not written: the walk works on a concatenated copy


# Products of element-major rotations [3, 3, T] and vectors [3, T].
def _rotate(rotation: np.ndarray, vector: np.ndarray) -> np.ndarray:
    return np.einsum("abt,bt->at", rotation, vector)


def _unrotate(rotation: np.ndarray, vector: np.ndarray) -> np.ndarray:
    return np.einsum("bat,bt->at", rotation, vector)


def _compose(a: np.ndarray, b: np.ndarray, transpose_first: bool = False) -> np.ndarray:
    return np.einsum("bat,bct->act" if transpose_first else "abt,bct->act", a, b)


# ------------------------------------------------------------------------------------------ structure

def _check_inputs(targets, target_names, skeleton, prior_rotations, prior_translations) -> tuple[int, int]:
    if targets.ndim != 3 or targets.shape[2] != 3 or targets.shape[0] == 0:
        raise ValueError(f"target positions must be [T, K, 3] with T > 0, got {list(targets.shape)}")
    if targets.shape[1] != len(target_names):
        raise ValueError(f"{len(target_names)} target names for {targets.shape[1]} target joints")
    unknown = [n for n in target_names if n not in skeleton.names]
    if unknown:
        raise ValueError(f"target joints not in the skeleton: {', '.join(unknown)}")
    if len(set(target_names)) != len(target_names):
        raise ValueError("target joint names repeat")
    if not np.isfinite(targets).all():
        raise ValueError("target positions contain NaN or inf (fill gaps first)")
    n_frames, n_joints = targets.shape[0], len(skeleton.names)
    for name, array in (("prior rotations", prior_rotations), ("prior translations", prior_translations)):
        if array is not None and np.shape(array) != (n_frames, n_joints, 3):
            raise ValueError(f"{name} must be [{n_frames}, {n_joints}, 3], got {list(np.shape(array))}")
    return n_frames, n_joints


def _has_position_channels(channels: list[str]) -> bool:
    return any(c in POSITION_CHANNELS for c in channels)


def _free_joints(skeleton: BvhSkeleton, target_of: dict[int, int]) -> set[int]:
    """Joints whose translation follows the motion rather than a fixed offset (see the module docstring)."""
    parents = skeleton.parents
    free = {j for j, p in enumerate(parents) if p < 0}
    free |= {j for j, p in enumerate(parents)  # below a root no target places (a ground marker)
             if p >= 0 and parents[p] < 0 and p not in target_of and _has_position_channels(skeleton.channels[j])}
    for j in target_of:
        if not _has_targeted_ancestor(parents, j, target_of) and _has_position_channels(skeleton.channels[j]):
            free.add(j)
    return free


def _has_targeted_ancestor(parents: np.ndarray, j: int, target_of: dict[int, int]) -> bool:
    p = parents[j]
    while p >= 0:
        if p in target_of:
            return True
        p = parents[p]
    return False


def _aims(parents: np.ndarray, target_of: dict[int, int], free: set[int]) -> list[list[list[int]]]:
    """For every joint, the paths (child ... targeted joint) to its nearest targeted descendants.

    Paths stop at a targeted joint and never enter a free joint (it is placed by its own translation).
    """
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)

    def paths_from(c: int) -> list[list[int]]:
        if c in free:
            return []
        if c in target_of:
            return [[c]]
        return [[c] + rest for g in children[c] for rest in paths_from(g)]

    return [[path for c in children[j] for path in paths_from(c)] for j in range(len(parents))]


def _rest_vector(skeleton: BvhSkeleton, path: list[int]) -> np.ndarray:
    """The vector spanned by a path's offsets with its intermediate joints at rest (identity rotation)."""
    return skeleton.offsets[path].sum(axis=0)


def _median_lengths(targets: np.ndarray, target_of, bones) -> np.ndarray:
    """[B]: the time-median length of each bone (targeted joint, path to a targeted child) of one clip's targets
    [T, K, 3], in float64, a bone at a time (a long clip's [B, T] lengths are never whole)."""
    lengths = [vector_lengths(np.asarray(targets[:, target_of[path[-1]]], np.float64)
                              - np.asarray(targets[:, target_of[a]], np.float64)) for a, path in bones]
    return np.array([median(length) for length in lengths]) if bones else np.zeros(0)


def _bone_name(skeleton: BvhSkeleton, a: int, e: int) -> str:
    return f"{skeleton.names[a]}->{skeleton.names[e]}"


def _bone_mismatches(skeleton, lengths: list[np.ndarray], bones) -> list[dict]:
    """Per clip: the skeleton's bone lengths minus the clip's targets' median ones [B] (its rest lengths and bone
    names taken once for all clips)."""
    names = [_bone_name(skeleton, a, path[-1]) for a, path in bones]
    rest = np.array([vector_lengths(_rest_vector(skeleton, path)) for _, path in bones])
    out = []
    for clip_lengths in lengths:
        differences = rest - clip_lengths
        values = np.abs(differences) if len(differences) else np.zeros(1)
        out.append({"mean": float(values.mean()), "max": float(values.max()),
                    "per_bone": dict(zip(names, differences.tolist()))})
    return out


def _rescaled(skeleton: BvhSkeleton, lengths: np.ndarray, bones, free) -> BvhSkeleton:
    """A copy of `skeleton` whose bones between targeted joints have the targets' median lengths.

    Every offset on a bone's path is scaled by the same factor (along its rest direction); joints on no such
    path (fingers, thumbs) and End Sites take the median factor, free joints keep theirs.
    """
    scale = np.full(len(skeleton.names), np.nan)
    for (a, path), length in zip(bones, lengths.tolist()):
        rest = np.linalg.norm(_rest_vector(skeleton, path))
        if rest > _TINY:
            factor = length / rest
            for j in path:
                if np.isnan(scale[j]):
                    scale[j] = factor
    body = float(median(scale[np.isfinite(scale)])) if np.isfinite(scale).any() else 1.0
    scale = np.where(np.isnan(scale), body, scale)
    scale[sorted(free)] = 1.0
    offsets = skeleton.offsets * scale[:, None]
    end_sites = [None if site is None else np.asarray(site) * body for site in skeleton.end_sites]
    return replace(skeleton, offsets=offsets, end_sites=end_sites)


def _grounded(skeleton: BvhSkeleton, skeletons: list[BvhSkeleton], clips: list[IKClip], lengths: list[int],
              target_of: dict[int, int], aims, rotatable: list[bool], real) -> dict[int, list[tuple]]:
    """The clips' `floors` by the joint that turns for them: {its nearest targeted ancestor (an End Site's: its
    joint or that joint's), one with no targeted descendant and three rotation channels: [(path from its child to
    the floored joint or the End Site's, the End Site's offset per frame [3, T] (each clip's skeleton's) or None, the
    floor per frame [T])]} (a clip without one: -inf); the floors of other joints, and of End Sites on their joint
    (offset 0: LAFAN1 Geno's, that joint's floor), are left out."""
    ends = {skeleton.end_site_name(j): j for j, site in enumerate(skeleton.end_sites)
            if site is not None and skeleton.end_site_name(j) not in skeleton.names}
    named = sorted({name for c in clips for name in (c.floors or {})})
    unknown = [name for name in named if name not in skeleton.names and name not in ends]
    if unknown:
        raise ValueError(f"floors of joints or End Sites not in the skeleton: {', '.join(unknown)}")
    out: dict[int, list] = {}
    for name in named:
        site = name not in skeleton.names
        if site and not np.any(skeleton.end_sites[ends[name]]):
            continue
        path = [ends[name] if site else skeleton.names.index(name)]
        while path[0] >= 0 and path[0] not in target_of:
            path.insert(0, int(skeleton.parents[path[0]]))
        pivot = path.pop(0)
        if (path or site) and pivot >= 0 and skeleton.parents[pivot] >= 0 and not aims[pivot] and rotatable[pivot]:
            floor = np.array([(c.floors or {}).get(name, np.nan) for c in clips], np.float64)
            floor = np.where(np.isnan(floor), -np.inf, floor)
            tip = None if not site else np.concatenate(
                [np.broadcast_to(np.asarray(s.end_sites[ends[name]], np.float64)[:, None], (3, n))
                 for s, n in zip(skeletons, lengths)], axis=1).astype(real)
            out.setdefault(pivot, []).append((path, tip, np.repeat(floor, lengths).astype(real)))
    return out


def _above_floors(rotation, origin, foot, shin, chains, local, translations, up: int, spans) -> np.ndarray:
    """A joint's world rotation [3, 3, T] (at `origin` [3, T]) turned, frame by frame, by as much as each chain's end
    (`_grounded`, one after another) would sink below its floor, eased in and out (`contacts.eased`, each clip's
    frames and rate: `spans`), no further than that end's highest: about the axis across `foot` (the bone [3, T]
    from its parent to it) and `shin` (from that parent up to the next), as a toe bends, up towards the shin; where
    the foot lies along the shin, about the horizontal axis across the foot. (About the horizontal axis across the
    chain's bone, or across the foot, an End Site pointing down at push-off, or a foot stood past vertical, flicked
    with their slightest sway: 130-175 deg a frame on CMU and Mixamo walks.) Frames with nothing to turn keep their
    rotation."""
    vertical = np.zeros((1, 3))
    vertical[0, up] = 1.0
    across, size = unit_vectors(cross(foot.T, shin.T))
    flat, flat_size = unit_vectors(cross(foot.T, vertical))
    angled = size > 1e-3 * np.maximum(vector_lengths(foot.T) * vector_lengths(shin.T), _TINY)  # (not in line)
    axis = np.where(angled[:, None], across, flat)  # [T, 3]
    usable = angled | (flat_size > _TINY * np.maximum(vector_lengths(foot.T), 1.0))
    for path, tip, floor in chains:
        bone = _rotate(rotation, _chain_vector(path, local, translations, tip)).T  # [T, 3]
        along = (bone * axis).sum(axis=1)
        perpendicular, ahead = bone[:, up] - along * axis[:, up], cross(axis, bone)[:, up]
        reach, phase = np.hypot(perpendicular, ahead), np.arctan2(perpendicular, ahead)  # height: along + reach sin
        need = (floor - origin[up] - along * axis[:, up]) / np.maximum(reach, _TINY)
        sinking = (origin[up] + bone[:, up] < floor) & (reach > _TINY) & usable
        turn = np.where(sinking, np.mod(np.arcsin(np.clip(need, -1.0, 1.0)) - phase, 2 * np.pi), 0.0)
        for frames, fps in spans:
            turn[frames] = eased(turn[frames], fps)
        turn = np.where(usable, np.minimum(turn, np.mod(np.pi / 2 - phase, 2 * np.pi)), 0.0)
        turned = turn > 0
        if turned.any():
            rotation = np.where(turned, _compose(np.moveaxis(axis_angle(axis, turn), (-2, -1), (0, 1)), rotation),
                                rotation)
    return rotation


# ------------------------------------------------------------------------------------------ rotations

def _chain_vector(path: list[int], local: np.ndarray, translations: np.ndarray,
                  tip: np.ndarray | None = None) -> np.ndarray:
    """[3, T]: from the joint above `path` to its last joint, or past it to `tip` [3, T] (an End Site's offset in
    that last joint's frame, the joint above's own where `path` is empty), in the joint above's frame
    (intermediates as they are); local [J, 3, 3, T] and translations [J, 3, T]."""
    vector, through = (translations[path[-1]], path[:-1]) if tip is None else (tip, path)
    for m in reversed(through):
        vector = translations[m] + _rotate(local[m], vector)
    return vector


def _plane_vector(to_hinge: list[int], onward: list[int], local: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """[3, T]: from a hinge to its aim (`onward`), in the frame of the joint above `to_hinge` (its path to the
    hinge), the hinge and the joints between at their current rotations (the prior's, not yet solved)."""
    vector = _chain_vector(onward, local, translations)
    for m in reversed(to_hinge):
        vector = _rotate(local[m], vector)
    return vector


HINGE_BENT = np.sin(np.radians(30.0))  # a limb bent less than this (the sine of its bend) shows no plane of its own
# (the elbows alone, turns of more than 90 degrees a frame at 30 fps over 266 outputs on 14 rigs: from 20 degrees 86
# frames, 30: 72, 35: 74, 45: 79)
PRIOR_BENT = np.sin(np.radians(5.0))  # a prior whose hinge bends less than this on average shows no axis
HINGE_GAP = 1.0  # seconds over which a limb's turn is carried into the frames it is straight (0.5: 77 frames as above)


def _targets_hinge_axes(world: np.ndarray, upper: np.ndarray, lower: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """[clips, 3]: each clip's mean axis the targets' limb (`upper`, `lower` [3, T]) bends about, in the frame of
    the joint's world rotation `world` [3, 3, T] (its length the mean sine of the bend): the axis a hinge with no
    prior is kept on (`_keep_the_hinge`), so that it bends about one axis of its parent whatever the arm does."""
    across = cross(unit_vectors(upper.T)[0], lower.T) / np.maximum(vector_lengths(lower.T), _TINY)[:, None]
    return _clip_means(_unrotate(world, across.T).T, starts)


def _clip_means(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """[clips, k]: the mean of values [T, k] over each clip's frames (clips one after another, from `starts`)."""
    counts = np.diff(np.append(starts, len(values)))
    return np.add.reduceat(values, starts, axis=0) / counts[:, None]


def _keep_the_hinge(world: np.ndarray, hinge_axis: np.ndarray, upper: np.ndarray, lower: np.ndarray,
                    spans: list[tuple[slice, float]], bounded: bool = False) -> np.ndarray:
    """A joint's world rotation [3, 3, T] whose bone already points along `upper` [3, T] (to its hinge), turned
    about that bone so that the hinge's axis `hinge_axis` [T, 3] (in the joint's frame: `_Walk.hinge_axes`) lies
    across the targets' limb (upper, and `lower` [3, T]: the hinge to its aim), bending it the same way: the hinge
    then only bends. A limb nearly straight (`HINGE_BENT`) shows no plane: its turn is carried over from the nearest
    frames each side that show one (`_carried_over`), and where that bends it backwards it is straightened
    (`_straightened`). `bounded`: a knee's turn, taken only so far (`_bounded`)."""
    axis, _ = unit_vectors(upper.T)  # [T, 3]
    hinge = _rotate(world, hinge_axis.T).T
    hinge -= (hinge * axis).sum(1, keepdims=True) * axis
    across = cross(axis, lower.T)  # the targets' bend axis (upper x lower), its length the sine of the bend
    bent = vector_lengths(across) / np.maximum(vector_lengths(lower.T), _TINY)
    known = vector_lengths(hinge_axis) >= PRIOR_BENT
    planar = (bent >= HINGE_BENT) & known
    turned = world
    if planar.any():
        turn = _carried_over(np.arctan2((cross(hinge, across) * axis).sum(1), (hinge * across).sum(1)), planar,
                             spans)
        turn = _bounded(_wrap_radians(turn)) if bounded else turn
        turned = _compose(np.moveaxis(axis_angle(axis, turn), (-2, -1), (0, 1)), world)
    if bounded:  # (a knee's targets bend forwards already: `contacts.knees_forward`)
        return turned
    return _straightened(turned, hinge_axis, axis, upper, lower, known & ~planar)


def _straightened(world: np.ndarray, hinge_axis: np.ndarray, axis: np.ndarray, upper: np.ndarray,
                  lower: np.ndarray, carried: np.ndarray) -> np.ndarray:
    """A hinge's parent's world rotation [3, 3, T] (`_keep_the_hinge`, its bone along unit `axis` [T, 3]) swung,
    where the limb shows no plane (`carried` [T]) and its carried turn leaves the hinge bending backwards (against
    `hinge_axis`), towards the line from the joint to the limb's end (`upper` + `lower`), wholly where it bends
    straight back, less as it bends sideways: the limb is then straight there, its end where the targets' is but for
    the few per cent a bent limb is shorter, its hinge off the targets' by up to a quarter of the upper bone. A limb
    a few degrees from straight bends either way on the targets from frame to frame, and the carried turn bent such
    an elbow backwards by up to 26 degrees (an animator's skinned arm broken backwards; 1,646 frames of 266
    outputs)."""
    hinge = unit_vectors(_rotate(world, hinge_axis.T).T)[0]
    across = unit_vectors(cross(axis, lower.T))[0]
    onward = (axis * lower.T).sum(1) > 0  # (nearly straight, not folded: the sine of a fold is small too)
    back = np.where(carried & onward, np.clip(-(hinge * across).sum(1), 0.0, 1.0), 0.0)
    rows = np.flatnonzero(back)  # (the other frames as they are, to the bit)
    if not len(rows):
        return world
    whole = unit_vectors((upper[:, rows] + lower[:, rows]).T)[0]
    way = unit_vectors(axis[rows] + back[rows, None] * (whole - axis[rows]))[0]
    out = world.copy()
    out[..., rows] = _compose(np.moveaxis(swing(axis[rows], way), (-2, -1), (0, 1)), world[..., rows])
    return out


def _carried_over(turn: np.ndarray, known: np.ndarray, spans: list[tuple[slice, float]]) -> np.ndarray:
    """Angles [T] (radians) where `known` [T], and between: from the nearest known frame each side, of each clip
    (`spans`) alone, as a line from one to the other (the short way round); a side more than half `HINGE_GAP`
    seconds away counts less, nothing from `HINGE_GAP` on (a frame that far from both is 0). Every frame reads only
    known frames that near (its distances are capped there), so a window of frames with that many more each side
    gives the same angles as the whole clip. All clips at once."""
    n = len(turn)
    at = np.arange(n)
    first = np.concatenate([np.full(f.stop - f.start, f.start) for f, _ in spans])  # each frame's clip's
    end = np.concatenate([np.full(f.stop - f.start, f.stop) for f, _ in spans])
    reach = np.concatenate([np.full(f.stop - f.start, max(HINGE_GAP * fps, 1.0)) for f, fps in spans])
    before = np.maximum.accumulate(np.where(known, at, -1))
    after = np.minimum.accumulate(np.where(known, at, n)[::-1])[::-1]
    has_left, has_right = before >= first, after < end  # (no known frame that side: as far as it reads)
    left = np.where(has_left, np.minimum(at - before, reach), reach)
    right = np.where(has_right, np.minimum(after - at, reach), reach)
    weight_left, weight_right = (np.clip(2.0 * (1.0 - d / reach), 0.0, 1.0) for d in (left, right))
    from_left = turn[np.clip(before, 0, n - 1)]
    from_right = turn[np.clip(after, 0, n - 1)]
    from_right = np.where(left < reach, from_left + _wrap_radians(from_right - from_left), from_right)
    along = right * weight_left + left * weight_right  # (a line between them where both count whole)
    line = (right * weight_left * from_left + left * weight_right * from_right) / np.maximum(along, _TINY)
    return np.where(known, turn, line * np.maximum(weight_left, weight_right))


KNEE_TURN = np.radians(60.0)  # a knee's plane is kept up to this turn, less beyond (none at a half turn): a thigh
# turned to a plane further off turned the foot with it, 178 degrees where the targets' knee bent backwards, and the
# foot flipped (266 outputs, turns of more than 90 degrees a frame: the knees' turn whole 95 frames, up to 90 degrees
# 81, 60: 75, 40: 73, none 71; their knees more than 20 degrees out of the content's plane in 0.1, 0.1, 0.2, 0.4
# and 4.7 % of the frames of 48 outputs)


def _bounded(turn: np.ndarray) -> np.ndarray:
    """A knee's turn [T] (radians, within a half turn): whole up to `KNEE_TURN`, then less, down to none at a half
    turn (a knee bent backwards bends backwards), as fast as the turn changes at most."""
    size = np.abs(turn)
    return np.where(size <= KNEE_TURN, turn, np.sign(turn) * KNEE_TURN * (np.pi - size) / (np.pi - KNEE_TURN))


def _wrap_radians(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2 * np.pi) - np.pi


def _aim(parent_rot, prior_local, rest, goal, use_prior: bool, starts: np.ndarray) -> np.ndarray:
    """World rotation [3, 3, T] pointing the rest vectors [N, 3, T] (joint frame) along goal [N, 3, T] (world);
    `starts`: where each clip's frames begin (the reference without a prior is each clip's own)."""
    rest_dir, rest_len = unit_vectors(np.moveaxis(rest, 1, -1))  # [N, T, 3] views of element-major arrays
    goal_dir, goal_len = unit_vectors(np.moveaxis(goal, 1, -1))
    valid = (rest_len > _TINY) & (goal_len > _TINY)
    if use_prior:
        start = _compose(parent_rot, prior_local)
    else:  # per-clip reference: from the rest direction to the mean direction of the first aim, in the parent
        counts = np.diff(np.append(starts, rest.shape[-1]))
        mean_local = np.add.reduceat(_unrotate(parent_rot, goal_dir[0].T), starts, axis=-1).T  # [clips, 3]
        mean_rest = np.add.reduceat(rest_dir[0].T, starts, axis=-1).T / counts[:, None]
        reference = np.where((vector_lengths(mean_local) > _TINY)[:, None, None],
                             swing(mean_rest, mean_local), np.eye(3))
        start = _compose(parent_rot, np.repeat(reference.transpose(1, 2, 0), counts, axis=-1))
    fitted = collinear = None
    if rest.shape[0] > 1:  # several aims: their best fit, the first aim's swing only where they are collinear
        weights = valid[..., None].astype(rest_dir.dtype)
        fitted, collinear = best_fit_rotation(np.moveaxis(rest_dir * weights, 0, 1),
                                              np.moveaxis(goal_dir * weights, 0, 1))
        fitted = np.moveaxis(fitted, 0, -1)
        if not collinear.any():
            return fitted
    first = _rotate(start, rest_dir[0].T)
    world = _compose(np.moveaxis(swing(first.T, goal_dir[0]), 0, -1), start)
    if not valid[0].all():
        world = np.where(valid[0], world, start)
    return world if fitted is None else np.where(collinear, world, fitted)


def _continuous_euler(local: np.ndarray, skeleton: BvhSkeleton, previous: np.ndarray, starts: np.ndarray
                      ) -> np.ndarray:
    """`continuous_euler` of element-major local rotations [J, 3, 3, T] of clips one after another (from
    `starts`), each clip's first frame nearest `previous` [clips, J, 3] (its prior's first frame, else 0; or for a
    window of a clip, `_solve_in_windows`, the angles of the frame before it: those after are the whole clip's)."""
    return continuous_euler(np.moveaxis(local, -1, 0), [full_rotation_order(c) for c in skeleton.channels],
                            previous, starts)


def _fit_error(positions, targets, target_of, names) -> dict:
    joints = sorted(target_of)
    distance = vector_lengths(positions[:, joints] - targets[:, [target_of[j] for j in joints]])
    return {"mean": float(distance.mean()), "max": float(distance.max()),
            "per_joint": dict(zip([names[j] for j in joints], distance.mean(axis=0).tolist()))}


__all__ = ["BONE_LENGTH_MODES", "IKClip", "joint_major", "solve_ik", "solve_ik_clips"]
