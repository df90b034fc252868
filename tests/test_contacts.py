"""dlord.formats.body.contacts: foot contacts on real walks, skate measurement and foot locking."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dlord import formats
from dlord.formats.body.geometry import vector_lengths
from dlord.formats.body.contacts import (contact_locks, detect_contacts, fix_foot_skate, knees_forward, runs, skate_per_contact_frame,
                              two_bone_ik)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "data"
XIA_FEET = ["LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"]
BANDAI_FEET = ["Foot_L", "Toes_L", "Foot_R", "Toes_R"]
XIA_METRES_PER_UNIT = 0.056  # the CMU skeleton's unit (1/0.45 inch), what Aberman's Xia retarget uses
WALKS = [("xia_subset/neutral_01_000.bvh", XIA_FEET, XIA_METRES_PER_UNIT),
         ("xia_subset/old_01_000.bvh", XIA_FEET, XIA_METRES_PER_UNIT),
         ("bandai_namco/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_normal_001.bvh", BANDAI_FEET, 0.01),
         ("bandai_namco/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_active_002.bvh", BANDAI_FEET, 0.01)]


def load_walk(shared_data, relative, feet):
    motion = formats.read(shared_data / relative)
    return motion, [motion.joint_names.index(n) for n in feet]


def slide_feet(positions, parents, feet, contacts, speed_per_frame):
    """The clip with each ankle sliding along +x while on the ground (legs keep their lengths)."""
    out = positions.copy()
    for k in (0, 2):
        ankle, toe = feet[k], feet[k + 1]
        knee, hip = parents[ankle], parents[parents[ankle]]
        down = contacts[:, k] | contacts[:, k + 1]
        drift = np.zeros(len(positions))
        for t in range(1, len(positions)):  # grows during a contact, relaxes after it
            drift[t] = drift[t - 1] + speed_per_frame if down[t] else 0.8 * drift[t - 1]
        target = positions[:, ankle] + drift[:, None] * np.array([1.0, 0.0, 0.0])
        thigh = np.linalg.norm(positions[:, knee] - positions[:, hip], axis=-1)
        shin = np.linalg.norm(positions[:, ankle] - positions[:, knee], axis=-1)
        knee_new, ankle_new = two_bone_ik(positions[:, hip], positions[:, knee], target, thigh, shin)
        out[:, knee] = knee_new
        out[:, [ankle, toe]] += (ankle_new - positions[:, ankle])[:, None]
    return out


@pytest.mark.parametrize("walk", WALKS, ids=["xia_neutral", "xia_old", "bandai_normal", "bandai_active"])
def test_walks_have_alternating_contacts_with_a_walking_duty_factor(shared_data, walk):
    relative, feet, metres = walk
    motion, index = load_walk(shared_data, relative, feet)
    contacts = detect_contacts(motion.positions, index, motion.fps, up_axis="y", metres_per_unit=metres)
    left, right = contacts[:, 0] | contacts[:, 1], contacts[:, 2] | contacts[:, 3]
    for foot in (left, right):
        assert 0.35 < foot.mean() < 0.8  # walking: each foot on the ground a bit over half the time
    assert (~left & ~right).mean() < 0.05  # walking has (almost) no flight phase
    assert (left & right).mean() < 0.35  # ... and only short double support
    # Steps alternate: between two left foot-strikes there is a right one (stances open at frame 0 are no strike).
    starts = sorted([(s, "L") for s in runs(left)[0] if s > 0] + [(s, "R") for s in runs(right)[0] if s > 0])
    sides = [side for _, side in starts]
    assert len(sides) >= 3
    assert all(a != b for a, b in zip(sides, sides[1:]))


@pytest.mark.parametrize("walk", WALKS[::2], ids=["xia_neutral", "bandai_normal"])
def test_fixing_synthetic_sliding_removes_it_and_keeps_the_legs(shared_data, walk):
    relative, feet, metres = walk
    motion, index = load_walk(shared_data, relative, feet)
    positions = motion.positions.astype(np.float64)
    truth = detect_contacts(positions, index, motion.fps, up_axis="y", metres_per_unit=metres)
    sliding = slide_feet(positions, motion.parents, index, truth, 0.3 / metres / motion.fps)  # 0.3 m/s
    contacts = detect_contacts(sliding, index, motion.fps, up_axis="y", metres_per_unit=metres)
    fixed = fix_foot_skate(sliding, contacts, index, motion.parents)
    before = skate_per_contact_frame(sliding, contacts, index, up_axis="y")
    after = skate_per_contact_frame(fixed, contacts, index, up_axis="y")
    assert before * metres * motion.fps > 0.2  # the slide is there ...
    assert after < before / 20  # ... and mostly gone
    legs = set()
    for k in (0, 2):
        ankle, toe = index[k], index[k + 1]
        knee, hip = motion.parents[ankle], motion.parents[motion.parents[ankle]]
        legs |= {knee, ankle, toe}
        for a, b in ((hip, knee), (knee, ankle), (ankle, toe)):
            original = np.linalg.norm(positions[:, a] - positions[:, b], axis=-1)
            now = np.linalg.norm(fixed[:, a] - fixed[:, b], axis=-1)
            assert np.abs(now / original - 1).max() < 0.01
    body = [j for j in range(motion.n_joints) if j not in legs]
    np.testing.assert_array_equal(fixed[:, body], sliding[:, body])  # the rest of the body is unchanged
    # Locking does not make the feet jump: the fastest foot frame is not much faster than before.
    speed = lambda p: np.linalg.norm(np.diff(p[:, index], axis=0), axis=-1).max()  # noqa: E731
    assert speed(fixed) < 1.5 * speed(sliding)


@pytest.mark.parametrize("walk", WALKS[:2], ids=["xia_neutral", "xia_old"])
def test_at_120_fps_a_locked_foot_eases_into_its_lock_and_stands_still_in_it(shared_data, walk):
    relative, feet, metres = walk
    motion, index = load_walk(shared_data, relative, feet)
    assert motion.fps > 100  # (the Xia takes are 120 fps)
    positions = motion.positions.astype(np.float64)
    truth = detect_contacts(positions, index, motion.fps, up_axis="y", metres_per_unit=metres)
    sliding = slide_feet(positions, motion.parents, index, truth, 0.3 / metres / motion.fps)
    contacts = detect_contacts(sliding, index, motion.fps, up_axis="y", metres_per_unit=metres)
    in_frames = fix_foot_skate(sliding, contacts, index, motion.parents)  # blended over frames alone
    eased = fix_foot_skate(sliding, contacts, index, motion.parents, fps=motion.fps)
    ankle = index[0]
    jolt = lambda p: np.percentile(np.linalg.norm(p[2:, ankle] - 2 * p[1:-1, ankle] + p[:-2, ankle],  # noqa: E731
                                                  axis=-1), 99)
    assert jolt(in_frames) > 1.5 * jolt(sliding)  # a lock's corners, four frames long at 120 fps ...
    assert jolt(eased) < 1.2 * jolt(sliding)  # ... eased over LOCK_EASE seconds
    _, weight = contact_locks(sliding[:, ankle], contacts[:, 0], 4)
    starts, stops = runs(weight >= 1.0)
    still = np.concatenate([np.arange(a + 8, b - 8) for a, b in zip(starts, stops) if b - a > 17])
    speed = np.linalg.norm(eased[still + 1, ankle] - eased[still, ankle], axis=-1) * metres * motion.fps
    assert len(still) > 50 and speed.max() < 0.005  # m/s: held still inside each lock, a few frames from its ends
    assert skate_per_contact_frame(eased, contacts, index, up_axis="y") < \
        skate_per_contact_frame(sliding, contacts, index, up_axis="y") / 10


def test_units_scale_the_thresholds():
    rng = np.random.default_rng(0)
    fps = 30.0
    t = np.arange(90)
    foot = np.zeros((90, 1, 3))
    foot[:, 0, 0] = np.where(t < 30, 0.0, np.where(t < 60, (t - 30) * 0.05, 1.5))  # stand, swing 1.5 m/s, stand
    foot[:, 0, 2] = np.where((t >= 30) & (t < 60), 0.2, 0.0) + rng.normal(0, 0.002, 90)  # lifted while moving
    in_metres = detect_contacts(foot, [0], fps)
    in_cm = detect_contacts(foot * 100, [0], fps, metres_per_unit=0.01)
    np.testing.assert_array_equal(in_metres, in_cm)
    assert in_metres[:29].all() and in_metres[61:].all() and not in_metres[31:59].any()
    # Lifted but still (a held knee raise) is not a contact; on the floor and moving fast is not either.
    assert not detect_contacts(foot, [0], fps, height_thresh=0.01)[31:59].any()
    y_up = foot[..., [0, 2, 1]]
    np.testing.assert_array_equal(detect_contacts(y_up, [0], fps, up_axis="y"), in_metres)


def test_short_gaps_and_blips_are_removed():
    foot = np.zeros((60, 1, 3))
    foot[:, 0, 2] = 1.0
    foot[10:30, 0, 2] = 0.0
    foot[20, 0, 2] = 1.0  # one-frame glitch inside a stance
    foot[45, 0, 2] = 0.0  # one-frame dip during a swing
    foot[0, 0, 2] = 0.0
    contacts = detect_contacts(foot, [0], fps=60.0, velocity_thresh=1e9)[:, 0]
    assert contacts[10:30].all()
    assert not contacts[40:50].any()
    assert contacts[0]  # a run at the clip's edge is kept, however short


def test_skate_per_contact_frame_measures_horizontal_slide_only():
    t = np.arange(20.0)
    foot = np.zeros((20, 2, 3))
    foot[:, 0, 0] = 0.03 * t  # slides 0.03 per frame in x
    foot[:, 0, 2] = 0.5 * np.sin(t)  # vertical motion is not skate
    foot[:, 1, 1] = 5.0 * t  # the other joint moves fast but is never in contact
    contacts = np.zeros((20, 2), bool)
    contacts[5:15, 0] = True
    assert skate_per_contact_frame(foot, contacts, [0, 1]) == pytest.approx(0.03)
    assert skate_per_contact_frame(foot, np.zeros((20, 2), bool), [0, 1]) == 0.0


def test_two_bone_ik_keeps_lengths_reaches_and_keeps_the_bend_plane():
    rng = np.random.default_rng(2)
    hip = rng.normal(size=(100, 3))
    knee = hip + rng.normal(size=(100, 3))
    thigh = np.linalg.norm(knee - hip, axis=-1)
    shin = thigh * rng.uniform(0.8, 1.2, 100)
    target = hip + rng.normal(size=(100, 3)) * 0.5
    new_knee, new_ankle = two_bone_ik(hip, knee, target, thigh, shin)
    np.testing.assert_allclose(np.linalg.norm(new_knee - hip, axis=-1), thigh, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_ankle - new_knee, axis=-1), shin, rtol=1e-9)
    reachable = (np.linalg.norm(target - hip, axis=-1) < 0.999 * (thigh + shin)) & (
        np.linalg.norm(target - hip, axis=-1) > 1.001 * np.abs(thigh - shin))
    np.testing.assert_allclose(new_ankle[reachable], target[reachable], atol=1e-9)
    plane_normal = np.cross(target - hip, knee - hip)
    np.testing.assert_allclose(np.sum(plane_normal * (new_knee - hip), axis=-1), 0.0, atol=1e-9)
    assert (np.sum(np.cross(target - hip, new_knee - hip) * plane_normal, axis=-1) > 0).all()  # same side


def test_locks_blend_in_and_out():
    foot = np.zeros((30, 3))
    foot[:, 0] = np.arange(30.0)
    contact = np.zeros(30, bool)
    contact[10:20] = True
    lock, weight = contact_locks(foot, contact, blend_frames=3)
    np.testing.assert_allclose(lock[10:20, 0], 14.5)
    np.testing.assert_allclose(weight[6:24], [0, .25, .5, .75, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, .75, .5, .25, 0])
    assert (weight[:6] == 0).all() and (weight[24:] == 0).all()


def test_a_frame_between_two_contacts_takes_the_nearer_one_and_the_earlier_of_two_as_near():
    foot = np.arange(20.0)[:, None] * np.array([1.0, 0.0, 0.0])
    contact = np.zeros(20, bool)
    contact[2:5] = contact[10:12] = True  # runs at x = 3 and 10.5; frame 7 is 3 frames from each
    lock, weight = contact_locks(foot, contact, blend_frames=4)
    np.testing.assert_allclose(lock[:8, 0], 3.0)  # up to the frame as near to both: the earlier run
    np.testing.assert_allclose(lock[8:16, 0], 10.5)
    np.testing.assert_allclose(lock[16:], foot[16:])  # farther than blend_frames: free
    np.testing.assert_allclose(weight, [0.6, 0.8, 1, 1, 1, 0.8, 0.6, 0.4, 0.6, 0.8, 1, 1, 0.8, 0.6, 0.4, 0.2, 0, 0,
                                        0, 0])


def test_bad_arguments_are_refused():
    positions = np.zeros((10, 3, 3))
    with pytest.raises(ValueError, match="foot indices"):
        detect_contacts(positions, [5], 30.0)
    with pytest.raises(ValueError, match="up axis"):
        detect_contacts(positions, [0], 30.0, up_axis="w")
    with pytest.raises(ValueError, match="contacts must be"):
        fix_foot_skate(positions, np.zeros((9, 1), bool), [2], [-1, 0, 1])
    with pytest.raises(ValueError, match="knee"):
        fix_foot_skate(positions, np.zeros((10, 1), bool), [1], [-1, 0, 1])


def test_runs_end_at_the_end_of_their_clip():
    mask = np.array([1, 1, 1, 0, 1, 1, 1, 1], bool)
    starts, stops = runs(mask, [2, 1, 0, 5])
    assert list(zip(starts.tolist(), stops.tolist())) == [(0, 2), (2, 3), (4, 8)]
    starts, stops = runs(mask)
    assert list(zip(starts.tolist(), stops.tolist())) == [(0, 3), (4, 8)]
    with pytest.raises(ValueError, match="end to end"):
        runs(mask, [3, 3])


def test_clips_end_to_end_are_each_what_they_are_alone():
    """Clips laid end to end (`lengths`, a batch of outputs) are each taken alone: contacts, locks and skate the
    same numbers to the bit, at each clip's frame rate and units, with stances cut at a clip's end, clips of one
    to three frames, and sliding feet whose locks are out of the legs' reach (moved within it)."""
    walk, run = (formats.read(EXAMPLES / f"{name}.bvh") for name in ("proud_walk", "childlike_run"))
    assert walk.joint_names == run.joint_names
    index, parents = [walk.joint_names.index(n) for n in XIA_FEET], walk.parents
    pieces = [walk.positions[:140], walk.positions[140:], run.positions[:1], run.positions, walk.positions[7:9],
              run.positions[30:33], walk.positions[::2]]
    rates = [120.0, 120.0, 30.0, 120.0, 60.0, 120.0, 60.0]
    scales = [0.056, 0.056, 0.056, 0.05, 0.056, 0.056, 0.06]
    clips = []
    for positions, rate, metres in zip(pieces, rates, scales):
        positions = positions.astype(np.float64)
        if len(positions) > 3:
            truth = detect_contacts(positions, index, rate, up_axis="y", metres_per_unit=metres)
            positions = slide_feet(positions, parents, index, truth, 0.3 / metres / rate)
        clips.append(positions)
    lengths = [len(c) for c in clips]
    together = np.concatenate(clips)
    contacts = detect_contacts(together, index, rates, "y", metres_per_unit=scales, lengths=lengths)
    fixed = fix_foot_skate(together, contacts, index, parents, lengths=lengths)
    skate = skate_per_contact_frame(fixed, contacts, index, "y", lengths)
    bounds = np.cumsum([0] + lengths)
    for k, clip in enumerate(clips):
        rows = slice(bounds[k], bounds[k + 1])
        alone = detect_contacts(clip, index, rates[k], "y", metres_per_unit=scales[k])
        np.testing.assert_array_equal(contacts[rows], alone)
        np.testing.assert_array_equal(fixed[rows], fix_foot_skate(clip, alone, index, parents))
        assert skate[k] == skate_per_contact_frame(fixed[rows], alone, index, "y")
    assert contacts[bounds[1] - 1].any() and contacts[bounds[1]].any()  # a stance cut by the clips' end
    assert (skate > 0).sum() >= 3 and (fixed != together).any()


def test_a_body_that_glides_on_its_feet_stands_and_one_in_the_air_flies_on():
    """`on_its_support`: a generated path that runs ahead of its steps. A body gliding along the floor at 0.4 m/s
    with planted-looking feet goes nowhere while a foot is down; in the air (a jump's frames, feet 30 cm up) it
    keeps its flight; and it does so per clip of a batch."""
    from dlord.formats.body.contacts import on_its_support

    fps, frames = 30.0, 91
    t = np.arange(frames) / fps
    body = np.zeros((frames, 3, 3))  # pelvis, left ankle, right ankle (z up, metres)
    body[:, 0, 2] = 0.9
    body[:, 1, 1], body[:, 2, 1] = 0.1, -0.1
    body[:, :, 0] += 0.4 * t[:, None]  # gliding along x
    air = slice(30, 60)
    body[air, 1:, 2] = 0.3
    held = on_its_support(body, [1, 2], fps)
    step = np.diff(held[:, 0, 0]) * fps
    assert np.abs(step[3:20]).max() < 0.01 and np.abs(step[70:87]).max() < 0.01  # on the floor: standing
    assert np.allclose(step[40:50], 0.4, atol=1e-6)  # in the air: the generated flight
    np.testing.assert_allclose(held[..., 1:], body[..., 1:])  # nothing moves sideways or up
    # a walk whose stance feet stand still moves nothing (the real walk of the examples, Xia units)
    walk = formats.read(EXAMPLES / "proud_walk.bvh")
    index = [walk.joint_names.index(n) for n in XIA_FEET]
    real = walk.positions.astype(np.float64)
    planted = on_its_support(real, index, walk.fps, "y", metres_per_unit=XIA_METRES_PER_UNIT)
    travel = lambda p: np.linalg.norm(p[-1, 0, [0, 2]] - p[0, 0, [0, 2]])  # noqa: E731
    assert abs(travel(planted) / travel(real) - 1) < 0.1
    # clips end to end (each at its own rate) are each what they are alone
    other = body[::-1, :, [1, 0, 2]] * 100.0  # (the other way, along y, in cm, at 60 fps)
    together = on_its_support(np.concatenate([body, other]), [1, 2], [fps, 60.0], metres_per_unit=[1.0, 0.01],
                              lengths=[frames, frames])
    np.testing.assert_array_equal(together[:frames], held)
    np.testing.assert_array_equal(together[frames:], on_its_support(other, [1, 2], 60.0, metres_per_unit=0.01))


def test_a_body_whose_feet_hover_is_put_on_them_and_a_run_keeps_its_flight():
    """`on_the_ground` lowers each frame by its lowest foot joint's height above the floor (smoothed); a frame on
    its feet stays; `grounded_share` counts the frames with a foot on the floor."""
    from dlord.formats.body.contacts import grounded_share, on_the_ground

    fps, frames = 30.0, 90
    body = np.zeros((frames, 3, 3))  # pelvis, two ankles (z up, metres)
    body[:, 0, 2] = 0.9
    body[:, 1:, 2] = 0.08  # hovering 8 cm ...
    touching = (np.arange(frames) % 30) < 4  # ... but for 4 frames a second, each foot
    body[touching, 1, 2] = 0.0
    body[np.roll(touching, 15), 2, 2] = 0.0
    assert grounded_share(body, [1, 2])[0] == pytest.approx(24 / 90)
    down = on_the_ground(body, [1, 2], fps)
    lowest = down[:, 1:, 2].min(axis=1)
    assert np.median(lowest) < 0.01 and (lowest > 0.03).mean() < 0.25  # on its feet (8 cm up on 73 % before)
    np.testing.assert_allclose(down[:, 0, 2] - down[:, 1, 2], body[:, 0, 2] - body[:, 1, 2])  # legs as they were
    assert grounded_share(down, [1, 2])[0] > 0.7  # (from 0.27)
    standing = body.copy()
    standing[:, 1:, 2] = 0.0
    np.testing.assert_array_equal(on_the_ground(standing, [1, 2], fps), standing)
    assert grounded_share(np.concatenate([standing, body]), [1, 2], lengths=[frames, frames]).tolist() == \
        [1.0, pytest.approx(24 / 90)]


def test_a_foot_through_the_floor_is_raised_onto_it_and_the_leg_bends():
    """`out_of_the_floor`: an ankle that sinks 15 cm for a few frames is raised onto the floor by bending its leg
    (thigh and shin keep their lengths, the hip and the other leg stay); a centimetre's dip is left as it is."""
    from dlord.formats.body.contacts import out_of_the_floor

    fps, frames = 30.0, 60
    parents = [-1, 0, 1, 2, 0, 4, 5]  # pelvis; left hip, knee, ankle; right hip, knee, ankle (z up, metres)
    body = np.zeros((frames, 7, 3))
    body[:, 0] = [0.0, 0.0, 0.95]
    for hip, side in ((1, 0.1), (4, -0.1)):
        body[:, hip] = [0.0, side, 0.9]
        body[:, hip + 1] = [0.05, side, 0.48]
        body[:, hip + 2] = [0.0, side, 0.05]
    sunk = body.copy()
    sunk[25:35, 3, 2] -= 0.15  # the left ankle 10 cm under the floor (and the shin longer: as generated)
    raised = out_of_the_floor(sunk, [3, 6], parents, floor=0.05, fps=fps)
    assert raised[:, 3, 2].min() >= 0.05 - 1e-9
    thigh = lambda p: np.linalg.norm(p[:, 2] - p[:, 1], axis=1)  # noqa: E731
    shin = lambda p: np.linalg.norm(p[:, 3] - p[:, 2], axis=1)  # noqa: E731
    np.testing.assert_allclose(thigh(raised), thigh(sunk))
    np.testing.assert_allclose(shin(raised), shin(sunk))
    np.testing.assert_array_equal(raised[:, [0, 1, 4, 5, 6]], sunk[:, [0, 1, 4, 5, 6]])
    np.testing.assert_array_equal(raised[:15], sunk[:15])  # (away from the dip: as it was)
    dipped = body.copy()
    dipped[25:35, 3, 2] -= 0.01
    np.testing.assert_array_equal(out_of_the_floor(dipped, [3, 6], parents, floor=0.05, fps=fps), dipped)


def test_on_floor_of_keeps_the_feet_out_of_the_floor_when_asked_not_when_given_the_tree():
    """`stylizer.on_floor_of` puts an output on its floor, and keeps its feet out of it (`out_of_the_floor`) only
    where `feet_out_of_it` says so (--fix-feet); the model's tree and rate given alone no longer switch it on."""
    from dlord.models.stylizer import Placement, on_floor_of

    names = ["pelvis", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle"]
    parents = np.array([-1, 0, 1, 2, 0, 4, 5])
    body = np.zeros((60, 7, 3))
    body[:, 0] = [0.0, 0.0, 0.95]
    for hip, side in ((1, 0.1), (4, -0.1)):
        body[:, hip] = [0.0, side, 0.9]
        body[:, hip + 1] = [0.05, side, 0.48]
        body[:, hip + 2] = [0.0, side, 0.05]
    body[28:32, 3, 2] -= 0.2  # the left ankle 15 cm under the floor for 4 frames (too few to move the floor)
    sample = Placement(transform=None)  # a label-only sample: its floor is the ground plane, height 0
    placed = on_floor_of(body, sample, names, "z", parents=parents, fps=30.0)
    np.testing.assert_allclose(placed, body - [0.0, 0.0, 0.05], atol=1e-6)  # lowered onto it, and only that
    raised = on_floor_of(body, sample, names, "z", feet_out_of_it=True, parents=parents, fps=30.0)
    assert raised[:, 3, 2].min() >= -1e-6 and placed[:, 3, 2].min() < -0.14
    with pytest.raises(ValueError, match="parents"):
        on_floor_of(body, sample, names, "z", feet_out_of_it=True)


def test_a_nearly_straight_legs_knee_bends_the_way_the_frames_about_it_bend():
    """A foot under the floor is raised with its leg bent (`out_of_the_floor`), the knee in the plane the leg bends
    in: a nearly straight generated leg's knee lies millimetres off its line and crossed it for a frame, and bent in
    that frame's plane the knee went through the leg (a CMU climb restyled: 20-30 m/s); it now bends the way the
    frames about it do (`leg_bends`)."""
    from dlord.formats.body.contacts import out_of_the_floor

    fps, frames = 120.0, 60
    parents = np.array([-1, 0, 1, 2])  # hip (at the root), knee, ankle, toe
    leg = np.zeros((frames, 4, 3))
    leg[:, 0] = [0.0, 0.0, 0.9]
    leg[:, 1] = [0.004, 0.0, 0.48]  # the knee 4 mm ahead of a leg nearly straight ...
    leg[28:31, 1, 0] = -0.001  # ... and behind its line for three frames
    leg[:, 2] = [0.0, 0.0, 0.06]
    leg[:, 3] = [0.12, 0.0, 0.0]
    leg[:, 2:, 2] -= 0.08  # the foot 8 cm under the floor
    raised = out_of_the_floor(leg, [2, 3], parents, floor=0.0, fps=fps)
    assert raised[:, 3, 2].min() > -0.035  # (raised out of it)
    assert (raised[:, 1, 0] > 0.02).all()  # the knee bent forward in every frame, those three too
    speed = np.linalg.norm(np.diff(raised[:, 1], axis=0), axis=-1) * fps
    assert speed.max() < 1.0  # m/s


def test_an_eased_correction_is_its_window_maximum_smoothed_in_memory_of_its_length():
    """`eased` widens a correction to its largest value within `EASING` each side, then smooths it: the same
    numbers as the windows stacked, without holding them (at 10,000 fps, `stylize --fps 10000`'s 12-s output,
    2,001 rows of 119,144 frames: 1.9 GB, and a Ctrl-C waited 5 s for them)."""
    import tracemalloc

    from dlord.formats.body.contacts import EASING, _smoothed, eased

    rng = np.random.default_rng(0)
    for frames, fps in ((1, 30), (5, 30), (200, 30), (1000, 120)):
        correction = np.maximum(rng.normal(size=frames), 0.0)
        reach = max(1, int(round(EASING * fps)))
        padded = np.pad(correction, reach, mode="edge")
        windows = np.max(np.stack([padded[k:k + frames] for k in range(2 * reach + 1)]), axis=0)
        assert np.array_equal(eased(correction, fps), np.maximum(_smoothed(windows, reach / 2), correction))
    long = np.zeros(119_144)
    long[50_000:50_010] = 0.02  # (a foot 2 cm under the floor for 1 ms)
    tracemalloc.start()
    try:
        lifted = eased(long, 10_000.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 40e6, peak
    assert lifted[50_000] > 0 and lifted[50_000 - 1000] > 0 and lifted[0] == 0.0


def test_a_knee_bent_backwards_is_mirrored_forwards_with_its_bones_and_a_real_takes_knees_are_left_as_they_are():
    """`knees_forward`: a knee behind its hip-ankle line (its bend axis against the pelvis's left-right axis, as no
    real take's is) goes to the front, the bone lengths, hips and feet as they were; a knee in front, or on a leg
    along the pelvis's axis (a side kick), is left to the bit; and real takes' knees bent more than 10 degrees (CMU,
    Bandai-Namco rigs) do not move (a Xia stance's knee locked 2-6 degrees backwards is bent as far forwards)."""
    # pelvis, left hip, knee, ankle, right hip, knee, ankle; x forwards, y to the left, z up
    parents = np.array([-1, 0, 1, 2, 0, 4, 5])
    hips, ankles = (1, 4), [3, 6]
    pose = np.array([[0, 0, 1], [0, .1, 1], [.08, .1, .55], [0, .1, .1], [0, -.1, 1], [-.08, -.1, .55], [0, -.1, .1]])
    sideways = pose.copy()
    sideways[[2, 3]] = [[0, .55, 1.03], [0, 1.0, 1.0]]  # (a side kick: the left leg along the pelvis's axis, bent)
    positions = np.stack([pose, sideways])
    out = knees_forward(positions, ankles, parents, hips)
    np.testing.assert_array_equal(out[:, [0, 1, 3, 4, 6]], positions[:, [0, 1, 3, 4, 6]])
    np.testing.assert_array_equal(out[:, 2], positions[:, 2])  # (in front, and along the axis: as it was)
    np.testing.assert_allclose(out[0, 5], [0.08, -0.1, 0.55])  # the right knee, behind: mirrored to the front
    for knee, hip, ankle in ((2, 1, 3), (5, 4, 6)):
        for a, b in ((knee, hip), (knee, ankle)):
            np.testing.assert_allclose(np.linalg.norm(out[:, a] - out[:, b], axis=-1),
                                       np.linalg.norm(positions[:, a] - positions[:, b], axis=-1))
    bent_frames = 0
    for name, feet in (("angry_18_000.bvh", XIA_FEET), ("neutral_13_000.bvh", XIA_FEET),
                       ("dataset-1_kick_normal_001.bvh", BANDAI_FEET)):
        motion = formats.read(Path(__file__).parent / "fixtures" / "bvh" / name)
        names = motion.joint_names
        legs = [names.index(f) for f in feet[::2]]
        hip_pair = tuple(motion.parents[motion.parents[j]] for j in legs)
        moved = vector_lengths(knees_forward(motion.positions, legs, motion.parents, hip_pair) - motion.positions)
        p = motion.positions
        for ankle in legs:
            knee, hip = motion.parents[ankle], motion.parents[motion.parents[ankle]]
            thigh, shin = p[:, knee] - p[:, hip], p[:, ankle] - p[:, knee]
            bend = np.degrees(np.arccos(np.sum(thigh * shin, 1) / vector_lengths(thigh) / vector_lengths(shin)))
            bent_frames += (bend > 10).sum()
            assert moved[bend > 10, knee].max(initial=0.0) < 1e-4 * vector_lengths(thigh).mean(), name
            assert moved[:, knee].max() < 0.2 * vector_lengths(thigh).mean(), name
    assert bent_frames > 500
