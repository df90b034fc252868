"""Foot contacts: find them, measure how much the feet slide during them, and lock the feet (foot-skate cleanup).

Works on joint positions [T, J, 3] in any unit: thresholds are given in metres and metres per second and
converted with `metres_per_unit` (BVH files in centimetres: 0.01; the CMU / Xia skeleton: about 0.056). Given
`lengths`, the frames are several clips laid end to end (`geometry.clip_bounds`), each taken as if alone, with the
same numbers: a batch of outputs costs a few numpy calls, not a few per clip (measured on the built-in model's
outputs: 0.5 ms of locking per output in batches of 50, 1.9 alone).
"""
from __future__ import annotations

import numpy as np

from dlord.formats.body.geometry import (clip_bounds, clip_percentiles, dot_products, gaussian_kernel, median,
                                        percentile, smoothed_clips, vector_lengths)

_AXES = {"x": 0, "y": 1, "z": 2}
# The floor under each foot joint is its lowest level in the clip, read as a low percentile so that a
# single glitched frame does not set it.
FLOOR_PERCENTILE = 2.0
_TINY = 1e-9
# A locked ankle is kept this fraction of the leg's length inside its reach, so the knee never snaps straight.
_SLACK = 1e-3
# Seconds a locked foot's shift is eased over (`fix_foot_skate` given fps; `_eased_shift`). The Xia row of
# `benchmarks/bench_rigs.py` (120-fps runs and walks restyled), joint acceleration against the content clips: 1.68x
# not eased, 1.51x at 0.015 s, 1.49x at 0.02, 1.47x at 0.025; the median stance-foot slide of bench_slide's 190 runs
# and jumps 0.000 -> 0.041 m/s at 0.02 and 0.051 at 0.025 (their content clips' 0.03-0.31).
LOCK_EASE = 0.02
BEND_SMOOTH = 0.1  # seconds over which the way a knee bends is read (`leg_bends`)
# The share of the leg's length an ankle is moved by, or its old knee lies within off the hip-ankle line, from which
# the knee bends the way given (`two_bone_ik`'s `bend`), not its old knee's: an ankle left where it was keeps it.
_BEND_MOVE = 0.02


def floor_axes(up_axis: str) -> tuple[int, list[int]]:
    """(the up axis's index, the two axes along the floor)."""
    try:
        up = _AXES[up_axis.lower()]
    except KeyError:
        raise ValueError(f"unknown up axis '{up_axis}' (x, y or z)") from None
    return up, [a for a in range(3) if a != up]


def _check(positions: np.ndarray, foot_indices) -> tuple[np.ndarray, list[int]]:
    positions, feet = _checked_feet(positions, foot_indices)
    return np.asarray(positions, dtype=np.float64), feet


def _foot_joints(positions: np.ndarray, foot_indices) -> tuple[np.ndarray, list[int]]:
    """(the foot joints' positions [T, F, 3] in float64, their indices), the clip's other joints left as they are:
    what the measures of the feet read (a batch's float32 clips had been copied whole for them, ~5 ms each time
    for 50 outputs)."""
    positions, feet = _checked_feet(positions, foot_indices)
    return np.asarray(positions[:, feet], dtype=np.float64), feet


def _checked_feet(positions: np.ndarray, foot_indices) -> tuple[np.ndarray, list[int]]:
    positions = np.asarray(positions)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"positions must be [T, J, 3], got {list(positions.shape)}")
    feet = [int(f) for f in foot_indices]
    if not feet or not all(0 <= f < positions.shape[1] for f in feet):
        raise ValueError(f"foot indices {feet} must be joints of the {positions.shape[1]}-joint positions")
    return positions, feet


def runs(mask: np.ndarray, lengths=None) -> tuple[np.ndarray, np.ndarray]:
    """(starts, stops) of every run of True in a 1-D bool array (stops exclusive), none across two clips
    (`lengths`)."""
    mask = np.asarray(mask, dtype=bool)
    first, end = clip_bounds(len(mask), lengths)
    first, end = first[end > first], end[end > first]
    begins, ends = mask.copy(), mask.copy()
    begins[1:] &= ~mask[:-1]
    ends[:-1] &= ~mask[1:]
    begins[first], ends[end - 1] = mask[first], mask[end - 1]
    return np.flatnonzero(begins), np.flatnonzero(ends) + 1


def _drop_short(mask: np.ndarray, value: bool, shortest: np.ndarray, lengths) -> np.ndarray:
    """Flip runs of `value` in each column of `mask` [T, F] shorter than its clip's `shortest` frames (those
    touching neither end of their clip)."""
    n_frames, columns = mask.shape
    lengths = np.tile(np.array([n_frames] if lengths is None else lengths, np.int64), columns)
    flat = mask.T.reshape(-1)  # column after column: clips of `lengths`, once per column
    first, end = clip_bounds(len(flat), lengths)
    starts, stops = runs(flat == value, lengths)
    clip = np.searchsorted(end, starts, side="right")
    short = (stops - starts < np.tile(shortest, columns)[clip]) & (starts > first[clip]) & (stops < end[clip])
    inside = np.zeros(len(flat) + 1, np.int64)
    np.add.at(inside, starts[short], 1)
    np.add.at(inside, stops[short], -1)
    flat = np.where(np.cumsum(inside[:-1]) > 0, not value, flat)
    return flat.reshape(columns, n_frames).T


def _gradient(x: np.ndarray, first: np.ndarray, end: np.ndarray) -> np.ndarray:
    """np.gradient(axis=0) of each clip (its central and one-sided differences, the same numbers; 0 for a clip of
    one frame)."""
    out = np.zeros_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / 2.0
    one = end - first == 1
    out[first[one]] = 0.0
    first, end = first[end - first > 1], end[end - first > 1]
    out[first], out[end - 1] = x[first + 1] - x[first], x[end - 1] - x[end - 2]
    return out


def _above_floors(heights: np.ndarray, first: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Foot joints' heights [T, F] above each joint's floor in its clip (`FLOOR_PERCENTILE` of its frames), in
    place."""
    kept = end > first
    floors = clip_percentiles(heights, FLOOR_PERCENTILE, first[kept], end[kept])
    heights -= np.repeat(floors, (end - first)[kept], axis=0)
    return heights


def _smoothed(values: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian of `sigma` frames along the first axis of [n] or [n, k] (the ends held)."""
    kernel = gaussian_kernel(sigma)
    r = len(kernel) // 2
    padded = np.pad(values, [(r, r)] + [(0, 0)] * (values.ndim - 1), mode="edge")
    if values.ndim == 1:
        return np.convolve(padded, kernel, mode="valid")
    return np.stack([np.convolve(padded[:, c], kernel, mode="valid") for c in range(values.shape[1])], axis=1)


def _in_metres(foot: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The foot joints' positions [T, F, 3] (`_foot_joints`) in metres (`scale` [T]: metres per unit of each
    frame), scaled in place, in the layout their indexing gave (joint-major): into a new frame-major array it took
    4x as long."""
    foot *= scale[:, None, None]
    return foot


CONTACT_SPEED = 0.5  # metres per second: a foot joint near its floor that moves slower is on it


def detect_contacts(positions: np.ndarray, foot_indices, fps, up_axis: str = "z",
                    height_thresh: float = 0.05, velocity_thresh: float = CONTACT_SPEED, metres_per_unit=1.0,
                    min_duration: float = 0.05, lengths=None) -> np.ndarray:
    """bool [T, F]: foot joint f is on the ground at frame t. `fps` and `metres_per_unit`: one value, or one per
    clip (`lengths`).

    A joint is in contact where it is less than `height_thresh` metres above its floor level (its lowest
    level in the clip: an ankle stands above the floor by its own height) and moves slower than
    `velocity_thresh` metres per second (central differences). Gaps and contacts shorter than `min_duration`
    seconds are removed (gaps first, so that one noisy frame does not split a stance).
    """
    foot, feet = _foot_joints(positions, foot_indices)
    first, end = clip_bounds(len(foot), lengths)
    rate, scale = (np.broadcast_to(np.asarray(v, np.float64), first.shape) for v in (fps, metres_per_unit))
    if (rate <= 0).any() or (scale <= 0).any():
        raise ValueError(f"fps and metres_per_unit must be positive, got {fps} and {metres_per_unit}")
    up, _ = floor_axes(up_axis)
    clip = np.repeat(np.arange(len(first)), end - first)
    foot = _in_metres(foot, scale[clip])
    height = _above_floors(foot[..., up].copy(), first, end)
    speed = vector_lengths(_gradient(foot, first, end)) * rate[clip, None]
    contacts = (height < height_thresh) & (speed < velocity_thresh)
    shortest = np.maximum(1, np.round(min_duration * rate)).astype(np.int64)
    return _drop_short(_drop_short(contacts, False, shortest, lengths), True, shortest, lengths)


# A foot joint bears weight from GROUNDED_FULL metres above its floor down, and none from GROUNDED_NONE up; among
# the grounded joints of a frame the slowest bears it, softly (SUPPORT_SPEED metres per second apart: a third).
# The support's steps are smoothed over SUPPORT_SMOOTH seconds, so that a foot's frame-to-frame jitter does not
# shake the whole body (every output moved so, on the Bandai rig: 1.38x the content clip's acceleration unsmoothed,
# 1.17x at 0.05 s, against 1.11x unmoved; the sliding outputs alone at 0.1 s: 1.11x; docs/RESULTS.md (s)).
GROUNDED_FULL, GROUNDED_NONE, SUPPORT_SPEED, SUPPORT_SMOOTH = 0.02, 0.06, 0.05, 0.1


def _support(positions: np.ndarray, foot_indices, fps, up_axis: str, metres_per_unit, lengths):
    """What `on_its_support` reads: (the support's horizontal step [T, 2] in metres from each frame to the next,
    how grounded the support is [T] (0-1), clip starts, ends, rates, metres per unit, horizontal axes)."""
    foot, feet = _foot_joints(positions, foot_indices)
    first, end = clip_bounds(len(foot), lengths)
    rate, scale = (np.broadcast_to(np.asarray(v, np.float64), first.shape) for v in (fps, metres_per_unit))
    up, horizontal = floor_axes(up_axis)
    clip = np.repeat(np.arange(len(first)), end - first)
    foot = _in_metres(foot, scale[clip])
    height = _above_floors(foot[..., up].copy(), first, end)
    step = np.zeros((len(foot), len(feet), 2))  # frame t -> t + 1, within a clip
    step[:-1] = np.diff(foot[..., horizontal], axis=0)
    step[end[end > first] - 1] = 0.0
    middle = height.copy()
    middle[:-1] = 0.5 * (height[:-1] + height[1:])
    grounded = np.clip((GROUNDED_NONE - middle) / (GROUNDED_NONE - GROUNDED_FULL), 0.0, 1.0)
    speed = vector_lengths(step) * rate[clip, None]
    on = grounded > 0
    slowest = _over_feet(np.minimum, np.where(on, speed, np.inf))[:, None]
    behind = np.where(on, speed - np.where(np.isfinite(slowest), slowest, 0.0), 0.0)  # (>= 0 where grounded)
    share = grounded * np.exp(-behind / SUPPORT_SPEED)
    weighted = share[..., None] * step  # [T, F, 2], summed over the feet in order, as numpy's sum(axis=1) adds
    support = 0.0 + weighted[:, 0]  # them (from 0, one foot after another), ~2x faster on so short an axis
    for f in range(1, len(feet)):
        support += weighted[:, f]
    support /= np.maximum(_over_feet(np.add, share), _TINY)[:, None]
    return support, _over_feet(np.maximum, grounded), first, end, rate, scale, horizontal


def _over_feet(ufunc: np.ufunc, values: np.ndarray) -> np.ndarray:
    """ufunc.reduce(values [T, F], axis=1), the same numbers: the feet taken left to right, as numpy's reduction
    takes so short an axis, ~3x faster (from 8 columns on numpy's sum is pairwise: numpy's own then)."""
    if values.shape[1] >= 8:
        return ufunc.reduce(values, axis=1)
    out = values[:, 0].copy()
    for f in range(1, values.shape[1]):
        ufunc(out, values[:, f], out=out)
    return out


def support_speed(positions: np.ndarray, foot_indices, fps, up_axis: str = "z", metres_per_unit=1.0,
                  lengths=None) -> np.ndarray:
    """[clips] How fast the foot that bears the weight slides (m/s): the median over the frames some foot joint
    is near its floor (below `GROUNDED_NONE`) of the support's speed (`on_its_support`'s)."""
    support, grounded, first, end, rate, _, _ = _support(positions, foot_indices, fps, up_axis, metres_per_unit,
                                                         lengths)
    speed, down = vector_lengths(support), grounded > 0
    out = np.zeros(len(first))
    for k, (a, b) in enumerate(zip(first.tolist(), end.tolist())):
        grounded_speeds = speed[a:b - 1][down[a:b - 1]]
        if len(grounded_speeds):
            out[k] = float(median(grounded_speeds)) * rate[k]
    return out


def on_its_support(positions: np.ndarray, foot_indices, fps, up_axis: str = "z", metres_per_unit=1.0,
                   lengths=None, smooth: float = SUPPORT_SMOOTH) -> np.ndarray:
    """Positions [T, J, 3] moved along the floor, frame by frame, so that the foot joint bearing the weight stays
    where it stands: the body travels as far as its steps carry it.

    A generated walk can step less than its root travels (feet sliding a third of a metre per second and more,
    too fast for any contact to be found and locked). Per frame the support is the slowest foot joint near its
    floor (a soft choice, so that weight passes from heel to toe to the other foot smoothly); the whole body is
    moved back by the support's horizontal step, as far as some joint is grounded. With no foot near the floor (a
    jump, a run's flight) the path is the generated one; a foot that already stands still moves nothing. Heights
    are read above each joint's floor (`FLOOR_PERCENTILE`), speeds in metres per second (`fps`,
    `metres_per_unit`: one value or one per clip of `lengths`); the steps are smoothed over `smooth` seconds."""
    support, grounded, first, end, rate, scale, horizontal = _support(positions, foot_indices, fps, up_axis,
                                                                      metres_per_unit, lengths)
    support *= grounded[:, None]  # (partly grounded: partly held)
    back = np.zeros((len(positions), 2))  # each clip from its own first frame (alone, to the bit)
    for k, (a, b) in enumerate(zip(first, end)):
        if b - a > 1:  # (its last frame steps nowhere)
            back[a + 1:b] = -np.cumsum(_smoothed(support[a:b - 1], smooth * rate[k]), axis=0) / scale[k]
    out = np.array(positions, np.float64)  # (a copy: one, of float32 positions too)
    for k, axis in enumerate(horizontal):  # (an axis at a time: in place, no copy of the clip's two axes)
        out[..., axis] += back[:, None, k]
    return out


def _heights(positions: np.ndarray, foot_indices, up_axis: str, metres_per_unit, lengths):
    """(each frame's lowest foot joint above that joint's floor, metres [T]; clip starts, ends, metres per unit,
    the up axis)."""
    foot, _ = _foot_joints(positions, foot_indices)
    first, end = clip_bounds(len(foot), lengths)
    scale = np.broadcast_to(np.asarray(metres_per_unit, np.float64), first.shape)
    up, _ = floor_axes(up_axis)
    height = _above_floors(foot[..., up].copy(), first, end)
    clip = np.repeat(np.arange(len(first)), end - first)
    return height.min(axis=1) * scale[clip], first, end, scale, up


def support_joints(positions: np.ndarray, foot_indices, root: int, up_axis: str = "z",
                   metres_per_unit: float = 1.0) -> np.ndarray:
    """[T - 1] the joint a clip [T, J, 3] stands on at each frame but its last: its foot joint lowest over that
    joint's floor (`_above_floors`, of those frames), where it is within `GROUNDED_NONE` metres of it, else `root`
    (a run's flight): what a turn of the clip keeps planted (`stylizer._turned`)."""
    feet = list(foot_indices)
    if not feet:
        return np.full(max(len(positions) - 1, 0), root)
    foot, feet = _foot_joints(positions[:-1], feet)
    up, _ = floor_axes(up_axis)
    above = _above_floors(foot[..., up].copy(), *clip_bounds(len(foot), None)) * metres_per_unit
    lowest = np.argmin(above, axis=1)
    return np.where(above[np.arange(len(above)), lowest] <= GROUNDED_NONE, np.asarray(feet)[lowest], root)


def both_feet_down(positions: np.ndarray, left, right, up_axis: str = "z", metres_per_unit: float = 1.0
                   ) -> np.ndarray:
    """[T] whether both feet of a clip [T, J, 3] are on the floor (each some joint of `left` / `right` within
    `GROUNDED_FULL` of its floor): a frame the body cannot turn in without a foot sliding."""
    up, _ = floor_axes(up_axis)
    down = []
    for side in (left, right):
        foot = np.asarray(positions[:, list(side), up], np.float64)
        down.append((_above_floors(foot, *clip_bounds(len(foot), None)) * metres_per_unit <= GROUNDED_FULL).any(1))
    return down[0] & down[1]


def grounded_share(positions: np.ndarray, foot_indices, up_axis: str = "z", metres_per_unit=1.0,
                   lengths=None) -> np.ndarray:
    """[clips] The share of frames with some foot joint on its floor (within `GROUNDED_FULL`): about 1 for a walk,
    less for a run or a jump."""
    lowest, first, end, _, _ = _heights(positions, foot_indices, up_axis, metres_per_unit, lengths)
    frames = end - first
    grounded = np.bincount(np.repeat(np.arange(len(first)), frames), lowest <= GROUNDED_FULL, minlength=len(first))
    return np.where(frames > 0, grounded / np.maximum(frames, 1), 1.0)  # (each clip's mean, to the bit)


def on_the_ground(positions: np.ndarray, foot_indices, fps, up_axis: str = "z", metres_per_unit=1.0,
                  lengths=None) -> np.ndarray:
    """Positions [T, J, 3] lowered, frame by frame, by how far their lowest foot joint is above its floor
    (smoothed over `SUPPORT_SMOOTH` seconds, and never below it): a body whose feet hover stands on them. For a
    clip whose content keeps a foot on the floor (a walk) where the generated one floats over most of its frames
    (the styles learnt from a few short takes: median lowest foot 9 cm up)."""
    lowest, first, end, scale, up = _heights(positions, foot_indices, up_axis, metres_per_unit, lengths)
    rate = np.broadcast_to(np.asarray(fps, np.float64), first.shape)
    down = np.zeros(len(lowest))
    for k, (a, b) in enumerate(zip(first, end)):
        if b > a:
            above = np.maximum(lowest[a:b], 0.0)
            down[a:b] = np.minimum(_smoothed(above, SUPPORT_SMOOTH * rate[k]), above) / scale[k]
    out = np.array(positions, np.float64)  # (a copy: one, of float32 positions too)
    out[..., up] -= down[:, None]
    return out


CLIP_FLOOR_PERCENTILE = 10.0  # of frames: a clip's floor is where its lowest joint is but for brief dips and jumps


def floor_height(positions: np.ndarray, joints: list[int], axis: int) -> float:
    """The height a clip [T, J, 3] stands at: the lowest of its `joints`' heights, per frame, at
    CLIP_FLOOR_PERCENTILE of the frames (a toe that dips below the floor for a few frames, or a jump, does not move
    it). The one floor an output is put on and kept out of (`stylizer.on_floor_of`, `output.toe_floors`)."""
    heights = positions[:, joints, axis]
    seen = np.isfinite(heights).any(axis=1)  # (a marker file's foot marker may be missing for a while)
    if not seen.any():
        return float("nan")
    return float(percentile(np.nanmin(heights[seen], axis=1), CLIP_FLOOR_PERCENTILE))


EASING = 0.1  # seconds each side over which a correction of a body part out of the floor comes and goes


def eased(correction: np.ndarray, fps: float) -> np.ndarray:
    """A correction per frame [T] (how far a foot is under the floor, how far a toe bends up out of it) eased in
    and out: widened by `EASING` each side and smoothed, never less than itself, so the body part moves into it and
    back instead of snapping."""
    reach = max(1, int(round(EASING * fps)))
    return np.maximum(_smoothed(_widened(correction, reach), reach / 2), correction)


def _widened(values: np.ndarray, reach: int) -> np.ndarray:
    """[T] each frame's largest value within `reach` frames of it (the ends held), in O(T): the window's maxima
    from the running maxima of blocks of its width, forwards and backwards (van Herk / Gil-Werman). (The windows
    stacked, at 10,000 fps a 12-s output's 2,001 rows of 119,144 frames, held 1.9 GB for 6 s.)"""
    width = 2 * reach + 1
    padded = np.pad(np.asarray(values, np.float64), reach, mode="edge")
    blocks = np.pad(padded, (0, -len(padded) % width), constant_values=-np.inf).reshape(-1, width)
    forwards = np.maximum.accumulate(blocks, axis=1).ravel()
    backwards = np.maximum.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
    return np.maximum(backwards[:len(values)], forwards[width - 1:width - 1 + len(values)])


def out_of_the_floor(positions: np.ndarray, foot_indices, parents, floor: float, fps: float, up_axis: str = "z",
                     metres_per_unit: float = 1.0, tolerance: float = 0.03) -> np.ndarray:
    """Positions [T, J, 3] whose feet do not sink below `floor` (the height the clip stands at, in its units): where
    a foot's lowest joint goes under it by more than `tolerance` metres, its ankle is raised by as much (`eased`, so
    the foot rises into it and back) and the leg bends to it by two-bone IK (hip fixed; the foot's joints move with
    the ankle); the rest of the body is untouched. (A generated run's stance foot sank 18 cm for 0.3 s; a walk's
    toes dip a centimetre, and are left as they are.)"""
    positions, feet = _check(positions, foot_indices)
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    up, _ = floor_axes(up_axis)
    out = positions.copy()
    for ankle, knee, hip, toes in _legs(parents, feet):
        foot = [ankle, *toes]
        below = np.maximum(floor - positions[:, foot, up].min(axis=1), 0.0)
        if not len(below) or not np.isfinite(below).all() or below.max() * metres_per_unit <= tolerance:
            continue
        lift = eased(below, fps)
        frames = np.flatnonzero(lift > 0)
        old = out[frames]
        target = old[:, ankle].copy()
        target[:, up] += lift[frames]
        thigh = vector_lengths(old[:, knee] - old[:, hip])
        shin = vector_lengths(old[:, ankle] - old[:, knee])
        new_knee, new_ankle = two_bone_ik(old[:, hip], old[:, knee], target, thigh, shin,
                                          leg_bends(out, hip, knee, ankle, fps)[frames], old[:, ankle])
        old[:, knee] = new_knee
        old[:, _subtree(parents, ankle)] += (new_ankle - old[:, ankle])[:, None]
        out[frames] = old
    return out


def skate_per_contact_frame(positions: np.ndarray, contacts: np.ndarray, foot_indices, up_axis: str = "z",
                            lengths=None):
    """Mean horizontal displacement of a foot joint between two consecutive contact frames (position units); given
    `lengths`, an array of it per clip.

    Multiply by the frame rate for a sliding speed. 0 when no two consecutive frames are in contact.
    """
    foot, _ = _foot_joints(positions, foot_indices)
    _, horizontal = floor_axes(up_axis)
    first, end = clip_bounds(len(foot), lengths)
    contacts = np.asarray(contacts, dtype=bool)
    both = contacts[1:] & contacts[:-1]
    step = vector_lengths(np.diff(foot[..., horizontal], axis=0))
    skate = np.zeros(len(first))
    for k, (a, b) in enumerate(zip(first, end)):
        held = both[a:max(a, b - 1)]
        if held.any():
            skate[k] = step[a:b - 1][held].mean()
    return float(skate[0]) if lengths is None else skate


def contact_locks(foot: np.ndarray, contact: np.ndarray, blend_frames: int, centre: np.ndarray | None = None,
                  reach: np.ndarray | None = None, anchored: np.ndarray | None = None,
                  lengths=None) -> tuple[np.ndarray, np.ndarray]:
    """Where one foot joint should be ([T, 3]: one point per contact run) and how strongly ([T]: 1 during a
    run, falling linearly to 0 over `blend_frames` frames on each side).

    The point is the run's mean position, or its mean over the run's `anchored` frames [T] where it has some
    (a toe while its ankle is locked); given `centre` [T, 3] (the hip, for an ankle) and `reach` [T] (the leg's
    length), it is then moved to the nearest point that every frame of the run can reach (so the leg never has
    to stretch to it). A frame takes the run of its clip nearest it (the earlier of two as near): its weight
    falls with that distance.
    """
    n_frames = len(foot)
    starts, stops = runs(contact, lengths)
    if not len(starts):
        return foot.copy(), np.zeros(n_frames)
    frames = np.flatnonzero(contact)  # the runs' frames, run after run
    run = np.repeat(np.arange(len(starts)), stops - starts)
    held = anchored[frames] if anchored is not None else np.zeros(len(frames), bool)
    taken = held | ~np.bincount(run[held], minlength=len(starts)).astype(bool)[run]  # a run's anchored frames, if any
    points = _group_means(foot[frames[taken]], np.bincount(run[taken], minlength=len(starts)))
    if centre is not None:
        points = _reachable(points, centre[frames], reach[frames], run)
    first, end = clip_bounds(n_frames, lengths)
    clip = np.repeat(np.arange(len(first)), end - first)
    t = np.arange(n_frames)
    before = np.searchsorted(starts, t, side="right") - 1  # the last run starting at or before each frame
    after = np.minimum(before + 1, len(starts) - 1)
    beyond = n_frames + blend_frames + 1  # (no run on that side, in the frame's clip)
    left = np.where((before >= 0) & (clip[starts[np.maximum(before, 0)]] == clip),
                    t - (stops[np.maximum(before, 0)] - 1), beyond).clip(min=0)  # 0: in the run
    right = np.where((before + 1 < len(starts)) & (clip[starts[after]] == clip), starts[after] - t, beyond)
    weight = np.clip(1.0 - np.minimum(left, right) / (blend_frames + 1.0), 0.0, 1.0)
    nearest = np.where(left <= right, np.maximum(before, 0), after)
    lock = np.where((weight > 0)[:, None], points[nearest], foot)
    return lock, weight


def _group_means(rows: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The mean of each group of consecutive rows [M, 3] (`counts` [G] rows each, none empty), numpy's
    `mean(axis=0)` of each bit for bit: its rows added in order (groups of like sizes at once, padded with -0.0,
    which adds nothing, to at most twice their rows)."""
    out = np.empty((len(counts), rows.shape[1]))
    starts = np.cumsum(counts) - counts
    size = np.ceil(np.log2(counts)).astype(np.int64)
    for bucket in np.unique(size):
        groups = np.flatnonzero(size == bucket)
        width = np.arange(counts[groups].max())
        index = starts[groups, None] + width
        inside = width < counts[groups, None]
        padded = np.where(inside[..., None], rows[np.where(inside, index, 0)], -0.0)
        out[groups] = padded.sum(axis=1) / counts[groups, None]
    return out


def _reachable(points: np.ndarray, centres: np.ndarray, radii: np.ndarray, run: np.ndarray,
               iterations: int = 50) -> np.ndarray:
    """Each point [R, 3] moved near to where it lies inside every ball of its run (centres [N, 3], radii [N], `run`
    [N]: the point of each, ascending), by averaged projections."""
    points = points.copy()
    going = np.ones(len(points), bool)
    for _ in range(iterations):  # (the balls of the points still moving kept together, in order)
        offset = points[run] - centres
        distance = vector_lengths(offset)
        over = distance > radii
        counts = np.bincount(run[over], minlength=len(points))
        going &= counts > 0
        if not going.any():
            break
        pull = (distance[over] - radii[over])[:, None] * offset[over] / distance[over, None]
        points[going] = points[going] - _group_means(pull, counts[going])
        kept = going[run]
        if not kept.all():
            run, centres, radii = run[kept], centres[kept], radii[kept]
    return points


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle_target: np.ndarray, thigh: np.ndarray,
                shin: np.ndarray, bend: np.ndarray | None = None, ankle: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """New knee and ankle [T, 3] with |hip-knee| = thigh, |knee-ankle| = shin and the ankle as close to the
    target as the leg reaches; the knee stays in the plane of hip, target and the old knee (same bend), or, given
    `bend` [T, 3] (the way the leg bends, `leg_bends`) and the old `ankle`, of `bend` where the ankle moves or the
    old knee is on the line (by `_BEND_MOVE` of the leg's length; the old knee's where it stays, bent)."""
    reach = ankle_target - hip
    distance = vector_lengths(reach)
    direction = reach / np.maximum(distance, _TINY)[:, None]
    distance = np.clip(distance, np.abs(thigh - shin) + 1e-6 * (thigh + shin), (1.0 - 1e-6) * (thigh + shin))
    along = (thigh ** 2 - shin ** 2 + distance ** 2) / (2.0 * distance)
    out = np.sqrt(np.maximum(thigh ** 2 - along ** 2, 0.0))

    def off_the_line(v: np.ndarray) -> np.ndarray:
        return v - dot_products(v, direction)[:, None] * direction

    bend_of_knee = off_the_line(knee - hip)
    if bend is not None and ankle is not None:  # `bend`'s way where the ankle moves or the old knee is nearly
        # on the line (its own way is then millimetres and may flip from frame to frame), the old knee's elsewhere
        scale = _BEND_MOVE * (thigh + shin)
        given = np.maximum(vector_lengths(ankle_target - ankle) / scale, 1.0 - vector_lengths(bend_of_knee) / scale)
        given = np.clip(given, 0.0, 1.0)[:, None]
        unit = lambda v: v / np.maximum(vector_lengths(v), _TINY)[:, None]  # noqa: E731
        bend_of_knee = (1.0 - given) * unit(bend_of_knee) + given * unit(off_the_line(bend))
    bend = bend_of_knee
    bend_length = vector_lengths(bend)
    straight = bend_length < _TINY  # a straight leg gives no bend plane: bend along any perpendicular
    if np.any(straight):
        helper = np.where(np.abs(direction[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        bend = np.where(straight[:, None], np.cross(direction, helper), bend)
        bend_length = vector_lengths(bend)
    bend = bend / bend_length[:, None]
    return hip + along[:, None] * direction + out[:, None] * bend, hip + distance[:, None] * direction


def leg_bends(positions: np.ndarray, hip: int, knee: int, ankle: int, fps, lengths=None) -> np.ndarray:
    """[T, 3] the way a leg's knee bends, off its hip-ankle line, smoothed over `BEND_SMOOTH` seconds (each clip of
    `lengths` alone, at its `fps`): a nearly straight leg's knee lies a few millimetres off the line, on either side
    from frame to frame, and a knee bent in that plane flipped through the leg in a frame (a CMU climb restyled:
    the knee 7-16 cm in a frame, 20-30 m/s); the frames about it, bent, say which way it goes."""
    line = positions[:, ankle] - positions[:, hip]
    line = line / np.maximum(vector_lengths(line), _TINY)[:, None]
    bend = positions[:, knee] - positions[:, hip]
    return smoothed_clips(bend - dot_products(bend, line)[:, None] * line, BEND_SMOOTH * np.asarray(fps),
                          lengths)


KNEE_ACROSS = np.sin(np.radians(30.0))  # a leg nearer the pelvis's left-right axis than this (the sine) is mended
# less, none along it: there the side a knee lies on is no longer forward or back (a side kick, a split)


def knees_forward(positions: np.ndarray, foot_indices, parents, hips: tuple[int, int]) -> np.ndarray:
    """Positions [T, J, 3] whose knees bend forwards. A knee lies off its hip-ankle line on the side every real
    clip's does: its bend axis (thigh x shin) along the pelvis's left-right axis (`hips`: the left and right hip
    joints), in 107,264 of 107,268 frames bent more than 15 degrees of the Xia, Bandai-Namco and external_bvh
    takes. A generated leg nearly straight has its knee a few degrees the other way at times, and the feet's locks
    bend it further that way (a CMU jump restyled: 1,762 such frames in 266 outputs, up to 50 degrees), which a
    skinned character shows as a knee bent backwards. Such a knee is mirrored across the plane of its hip-ankle line
    and the pelvis's axis: the bone lengths, the hip and the foot stay (a standing knee locked a few degrees
    backwards, as a Xia stance's 2-6 degrees, is bent as far forwards)."""
    feet = [f for f in foot_indices if f is not None]
    if not feet or hips[0] == hips[1]:
        return positions
    out = np.array(positions, dtype=np.float64)
    across = out[:, hips[0]] - out[:, hips[1]]
    across /= np.maximum(vector_lengths(across), _TINY)[:, None]
    for ankle, knee, hip, _ in _legs(np.asarray(parents), feet):
        line = out[:, ankle] - out[:, hip]
        line /= np.maximum(vector_lengths(line), _TINY)[:, None]
        front = np.cross(line, across)  # (its length: how far the leg is from the pelvis's axis)
        size = vector_lengths(front)
        front /= np.maximum(size, _TINY)[:, None]
        offset = out[:, knee] - out[:, hip]
        along = dot_products(offset, line)[:, None] * line
        off = offset - along
        behind = np.minimum(dot_products(off, front), 0.0) * np.clip(size / KNEE_ACROSS, 0.0, 1.0)
        mended = off - 2.0 * behind[:, None] * front
        mended *= (vector_lengths(off) / np.maximum(vector_lengths(mended), _TINY))[:, None]
        out[:, knee] = out[:, hip] + along + mended
    return out.astype(np.asarray(positions).dtype, copy=False)


def _eased_shift(shift: np.ndarray, held: np.ndarray, fps, lengths) -> np.ndarray:
    """A foot's lock shift [T, 3] smoothed over `LOCK_EASE` seconds, each clip of `lengths` alone, and exact again
    within its `held` frames [T] (the ankle fully locked), from one ease inside their ends: the shift rises and
    falls linearly over a few frames at each end of a contact, and at 120 fps those corners, and the knee swinging
    through a near-straight leg to follow them, were most of a locked clip's added acceleration (the Xia row of
    `benchmarks/bench_rigs.py`: joint acceleration 1.68x the content clips' -> 1.49x; docs/RESULTS.md (z))."""
    smoothed = smoothed_clips(np.concatenate([shift, held[:, None].astype(np.float64)], axis=1),
                              LOCK_EASE * np.asarray(fps), lengths)
    eased, inside = smoothed[:, :3], smoothed[:, 3]
    exact = np.where(held, np.clip(2.0 * inside - 1.0, 0.0, 1.0), 0.0)[:, None]
    return eased + exact * (shift - eased)


def _subtree(parents: np.ndarray, joint: int) -> list[int]:
    inside = {joint}
    for j, p in enumerate(parents):
        if p in inside:
            inside.add(j)
    return sorted(inside)


def fix_foot_skate(positions: np.ndarray, contacts: np.ndarray, foot_indices, parents,
                   blend_frames: int = 4, lengths=None, fps=None) -> np.ndarray:
    """Positions [T, J, 3] with each foot joint held still during its contacts; only the legs move.

    foot_indices: ankle joints (their parent is the knee, its parent the hip) and optionally toe joints below
    them, with `contacts` [T, F] from `detect_contacts`. During a contact run a joint is pulled to the run's
    mean position (a toe: where it is while the ankle is locked, if the two overlap), blended in and out over
    `blend_frames`; the leg follows by two-bone IK (hip fixed, thigh and
    shin keep their per-frame lengths, the knee bends in its old plane); a toe keeps its distance to the ankle;
    everything below the ankle moves with it. The rest of the body is untouched. Given `fps` (one value or one per
    clip of `lengths`), each foot's shift is eased over `LOCK_EASE` seconds (`_eased_shift`).
    """
    positions, feet = _check(positions, foot_indices)
    contacts = np.asarray(contacts, dtype=bool)
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    if contacts.shape != (len(positions), len(feet)):
        raise ValueError(f"contacts must be [{len(positions)}, {len(feet)}], got {list(contacts.shape)}")
    if len(parents) != positions.shape[1]:
        raise ValueError(f"{len(parents)} parents for {positions.shape[1]} joints")
    out = positions.copy()
    column = {joint: f for f, joint in enumerate(feet)}
    for ankle, knee, hip, toes in _legs(parents, feet):
        thigh = vector_lengths(out[:, knee] - out[:, hip])
        shin = vector_lengths(out[:, ankle] - out[:, knee])
        reach = (1.0 - _SLACK) * (thigh + shin)
        lock, weight = contact_locks(positions[:, ankle], contacts[:, column[ankle]], blend_frames,
                                     centre=positions[:, hip], reach=reach, lengths=lengths)
        shift = weight[:, None] * (lock - positions[:, ankle])
        # A toe's lock is where it is while the foot is held by the ankle's lock, so that both agree when the
        # heel lifts and the foot rolls over the toe; the leg must reach it with the foot translated.
        toe_locks = {t: contact_locks(positions[:, t] + shift, contacts[:, column[t]], blend_frames,
                                      centre=positions[:, hip] + positions[:, t] - positions[:, ankle],
                                      reach=reach, anchored=weight >= 1.0, lengths=lengths) for t in toes}
        for t, (toe_lock, toe_weight) in toe_locks.items():  # a toe on the ground carries the foot with it
            shift += (1.0 - weight)[:, None] * toe_weight[:, None] * (toe_lock - positions[:, t])
        if fps is not None:
            shift = _eased_shift(shift, weight >= 1.0, fps, lengths)
        moving = vector_lengths(shift) > 0
        if not moving.any():
            continue
        frames = np.flatnonzero(moving)
        # earlier legs already fixed: this one changes only its own joints (the hip, knee and foot, `at` in `old`)
        leg = [hip, knee, *_subtree(parents, ankle)]
        at = {joint: k for k, joint in enumerate(leg)}
        rows = _joint_rows(frames, leg)
        old = out[rows]
        bends = None if fps is None else leg_bends(out, hip, knee, ankle, fps, lengths)[frames]
        new_knee, new_ankle = two_bone_ik(old[:, 0], old[:, 1], old[:, at[ankle]] + shift[frames],
                                          thigh[frames], shin[frames], bends, old[:, at[ankle]])
        moved = old.copy()
        moved[:, 1] = new_knee
        moved[:, 2:] += (new_ankle - old[:, at[ankle]])[:, None]
        for t, (toe_lock, toe_weight) in toe_locks.items():
            length = vector_lengths(old[:, at[t]] - old[:, at[parents[t]]])
            base = moved[:, at[parents[t]]]
            aim = moved[:, at[t]] + toe_weight[frames, None] * (toe_lock[frames] - moved[:, at[t]])
            reach = aim - base
            toe = base + length[:, None] * reach / np.maximum(vector_lengths(reach), _TINY)[:, None]
            moved[:, [at[j] for j in _subtree(parents, t)]] += (toe - moved[:, at[t]])[:, None]
        out[rows] = moved
    return out


def _joint_rows(frames: np.ndarray, joints: list[int]) -> tuple:
    """The index of `frames` [n] x `joints` into positions [T, J, 3]: the joints as a slice where they run on one
    after another (the canonical body's legs), ~7x faster to read and write than their fancy index."""
    if joints == list(range(joints[0], joints[0] + len(joints))):
        return frames, slice(joints[0], joints[0] + len(joints))
    return frames[:, None], joints


def _legs(parents: np.ndarray, feet: list[int]) -> list[tuple[int, int, int, list[int]]]:
    """(ankle, knee, hip, the toes below the ankle) of each leg of foot joints `feet` (ankles, and optionally toe
    joints below them); ValueError for an ankle without a knee (parent) and a hip (grandparent)."""
    legs = []
    for ankle in feet:
        if any(a in feet for a in _ancestors(parents, ankle)):
            continue  # a toe: with its ankle
        knee = parents[ankle]
        hip = parents[knee] if knee >= 0 else -1
        if hip < 0:
            raise ValueError(f"foot joint {ankle} needs a knee (parent) and a hip (grandparent)")
        toes = [t for t in feet if t != ankle and ankle in _ancestors(parents, t)]
        legs.append((int(ankle), int(knee), int(hip), toes))
    return legs


def _ancestors(parents: np.ndarray, joint: int) -> list[int]:
    chain = []
    p = parents[joint]
    while p >= 0:
        chain.append(int(p))
        p = parents[p]
    return chain
