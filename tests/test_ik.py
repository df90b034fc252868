"""dlord.formats.body.ik: fitting real BVH skeletons to joint positions (Xia / CMU ZYX, Bandai-Namco ZXY with 6 channels)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dlord import formats
from dlord.formats.body.rotations import local_rotation_matrices
from dlord.formats.body.rotations import axis_angle, best_fit_rotation, swing
from dlord.formats.body.ik import IKClip, solve_ik, solve_ik_clips
from dlord.formats.body.rotations import euler_to_matrix, matrix_to_euler

BVH_FIXTURES = Path(__file__).resolve().parent / "fixtures" / "bvh"
RIGS = BVH_FIXTURES.parent / "rigs"
XIA_CLIP = BVH_FIXTURES / "neutral_18_000.bvh"  # CMU 31 joints, ZYX, 120 fps
BANDAI_CLIP = BVH_FIXTURES / "dataset-2_raise-up-both-hands_active_001.bvh"  # 22 joints, 6 channels each, ZXY
XIA_21 = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot",
          "RightToeBase", "Spine", "Spine1", "Neck1", "Head", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandIndex1",
          "RightArm", "RightForeArm", "RightHand", "RightHandIndex1"]


def clip_and_targets(path: Path):
    motion = formats.read(path)
    names = XIA_21 if "LThumb" in motion.joint_names else motion.joint_names[1:]  # Bandai: all but joint_Root
    return motion, names, motion.subset(names).positions.astype(np.float64)


def relative_error(result, motion) -> float:
    return result.meta["ik_error"]["max"] / motion.meta["height"]


def geodesic_steps(skeleton, rotations) -> np.ndarray:
    """Degrees each joint's local rotation turns from one frame to the next, [T-1, J]."""
    mats = local_rotation_matrices(skeleton, rotations)
    cos = (np.einsum("tjab,tjab->tj", mats[1:], mats[:-1]) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_swing_and_best_fit_rotation_recover_known_rotations():
    rng = np.random.default_rng(0)
    truth = euler_to_matrix(rng.uniform(-180, 180, (50, 3)), "ZXY")
    local = rng.normal(size=(50, 3, 3))
    world = np.einsum("tab,tnb->tna", truth, local)
    fitted, collinear = best_fit_rotation(local, world)
    np.testing.assert_allclose(fitted, truth, atol=1e-9)
    assert not collinear.any()
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0]  # the half-turn case
    rot = swing(a, b)
    turned = np.einsum("tab,tb->ta", rot, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(turned, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    # Minimal (no twist about a): the rotation turns about a x b, which it leaves in place.
    normal = np.cross(a[1:], b[1:])
    np.testing.assert_allclose(np.einsum("tab,tb->ta", rot[1:], normal), normal, atol=1e-9)


def test_axis_angle_turns_about_its_axis_by_its_angle():
    """The one Rodrigues rotation (the IK's toe turns, the feet's pitch): the swing between two directions is the
    turn about their cross product by the angle between them; the axis stays; angles add."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    axis = np.cross(a, b)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.arccos(np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1))
    np.testing.assert_allclose(axis_angle(axis, angle), swing(a, b), atol=1e-9)
    np.testing.assert_allclose(np.einsum("tab,tb->ta", axis_angle(axis, angle), axis), axis, atol=1e-12)
    twice = axis_angle(axis, 2 * angle)
    np.testing.assert_allclose(twice, axis_angle(axis, angle) @ axis_angle(axis, angle), atol=1e-9)
    quarter = axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)  # one axis, one angle: right-handed
    np.testing.assert_allclose(quarter @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_float32_swing_turns_opposite_directions_by_a_half_turn():
    """-1 + 1e-9 rounds to -1 in float32: the opposite case must still be seen (it was the identity)."""
    a = np.array([[0.3, -0.5, 0.8], [1.0, 0.0, 0.0]], np.float32)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    rot = swing(a, -a)
    np.testing.assert_allclose(np.einsum("tab,tb->ta", rot, a), -a, atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-5)


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_a_float32_walk_through_degenerate_targets_stays_on_the_float64_walk(path):
    """Frames whose targets all sit on one point, or on one line (tracking loss, a bad solve upstream), give
    no rotation to aim at: the float32 walk (a position file's) must stay as bounded as the float64 one (a
    start matrix that is not quite a rotation, left unnormalized, grew to 1e26 down the chain)."""
    motion, names, targets = clip_and_targets(path)
    degenerate = targets[:6].copy()
    degenerate[1] = degenerate[1, :1]  # every target on the root
    degenerate[2, 1:] = degenerate[2, :1] + 1e-12 * (degenerate[2, 1:] - degenerate[2, :1])
    degenerate[3] = degenerate[3, :1] + np.linspace(0.0, 1.0, len(names))[:, None] * np.array([0.0, 1.0, 0.0])
    for prior in (None, motion.rotations[:6]):
        walk64 = solve_ik(degenerate, names, motion.skeleton, prior, fps=motion.fps)
        walk32 = solve_ik_clips([IKClip(degenerate.astype(np.float32), prior)], names, motion.skeleton,
                                angles=False)[0]
        assert np.isfinite(walk32.positions).all()
        np.testing.assert_allclose(walk32.meta["ik_error"]["max"], walk64.meta["ik_error"]["max"], rtol=1e-3)
        assert np.abs(walk32.positions).max() < 2 * np.abs(walk64.positions).max()


def test_best_fit_rotation_is_the_svd_kabsch_rotation():
    """The element-wise best fit (Horn's quaternion by Newton's method) against Kabsch by SVD: well fitted,
    noisy, mirrored (a reflection fits best: the best rotation), two directions, missing (zero) directions,
    nearly and exactly collinear ones."""
    rng = np.random.default_rng(4)
    frames = 500
    truth = euler_to_matrix(rng.uniform(-180, 180, (frames, 3)), "ZYX")
    for n, noise, mirror in [(3, 0.0, False), (3, 0.2, False), (3, 1.5, False), (3, 0.2, True), (2, 0.1, False),
                             (4, 0.5, False)]:
        local = rng.normal(size=(frames, n, 3))
        local /= np.linalg.norm(local, axis=-1, keepdims=True)
        world = np.einsum("tab,tnb->tna", truth, local) + noise * rng.normal(size=(frames, n, 3))
        world *= -1.0 if mirror else 1.0
        world /= np.linalg.norm(world, axis=-1, keepdims=True)
        keep = rng.random((frames, n, 1)) > 0.1
        local, world = local * keep, world * keep
        local[:20] = local[:20, :1]  # collinear directions
        local[20:40, 1:] = local[20:40, :1] + 1e-4 * rng.normal(size=(20, n - 1, 3))  # nearly
        world[40:42] = 0.0  # nothing to fit
        u, singular, vt = np.linalg.svd(np.einsum("tni,tnj->tij", world, local))
        u[..., :, 2] *= np.sign(np.linalg.det(u @ vt))[..., None]
        kabsch, kabsch_collinear = u @ vt, singular[:, 1] < 1e-3 * np.maximum(singular[:, 0], 1e-9)
        fitted, collinear = best_fit_rotation(local, world)
        assert np.isfinite(fitted).all()
        np.testing.assert_array_equal(collinear, kabsch_collinear)
        assert collinear[:20].all() and collinear[40:42].all() and not collinear[60:].all()
        np.testing.assert_allclose(fitted[~collinear], kabsch[~collinear], atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(fitted), 1.0, atol=1e-12)
        # float32 directions (a position file's walk) are fitted in float64: only their rounding differs
        fitted32, collinear32 = best_fit_rotation(local.astype(np.float32), world.astype(np.float32))
        clear = ~collinear & (singular[:, 1] > 1e-2 * singular[:, 0])
        np.testing.assert_array_equal(collinear32[clear], False)
        np.testing.assert_allclose(fitted32[clear], kabsch[clear], atol=2e-6)


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_own_rotations_as_prior_reproduce_the_clip(path):
    motion, names, targets = clip_and_targets(path)
    result = solve_ik(targets, names, motion.skeleton, motion.rotations, fps=motion.fps)
    assert relative_error(result, motion) < 1e-6  # float32 targets: float error only
    np.testing.assert_allclose(result.positions, motion.positions, atol=1e-6 * motion.meta["height"])
    # The prior's twist is kept: every local rotation (targeted, intermediate and untouched joints) is the clip's.
    np.testing.assert_allclose(local_rotation_matrices(result.skeleton, result.rotations),
                               local_rotation_matrices(motion.skeleton, motion.rotations), atol=1e-4)
    assert set(result.meta["ik_error"]["per_joint"]) == set(names)
    assert result.meta["bone_length_mismatch"]["max"] < 1e-5 * motion.meta["height"]


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_without_prior_targets_are_still_reached(path):
    motion, names, targets = clip_and_targets(path)
    result = solve_ik(targets, names, motion.skeleton, fps=motion.fps)
    assert relative_error(result, motion) < 1e-4  # the brief asks < 1 % of height; intermediates make it exact
    assert result.positions.shape == motion.positions.shape  # FK of all J joints, untargeted ones included
    assert result.joint_names == motion.skeleton.names
    # Joints with no targeted descendant keep the identity (CMU thumbs and finger tips; Bandai leaves).
    xia = "LThumb" in motion.joint_names
    leaves = ["LThumb", "RThumb", "LeftHandIndex1", "Head"] if xia else ["Head", "Hand_L", "Toes_R"]
    for name in leaves:
        np.testing.assert_allclose(result.rotations[:, motion.skeleton.names.index(name)], 0.0, atol=1e-9)


def test_untargeted_intermediate_joints_keep_the_prior_and_correct_the_rest():
    """CMU: LHipJoint, LowerBack, Neck, LeftShoulder sit at zero offset between targeted joints. With a prior
    that is wrong for them, the targeted descendants must still land, and thumbs keep the prior exactly."""
    motion, names, targets = clip_and_targets(XIA_CLIP)
    prior = motion.rotations.copy()
    names_all = motion.skeleton.names
    for name in ("LHipJoint", "LowerBack", "Neck", "LeftShoulder", "LThumb"):
        prior[:, names_all.index(name)] += np.array([25.0, -15.0, 10.0])
    result = solve_ik(targets, names, motion.skeleton, prior)
    assert relative_error(result, motion) < 1e-5
    thumb = names_all.index("LThumb")
    np.testing.assert_allclose(result.rotations[:, thumb], prior[:, thumb], atol=1e-9)


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_written_bvh_reads_back_to_the_same_positions(path, tmp_path):
    motion, names, targets = clip_and_targets(path)
    result = solve_ik(targets, names, motion.skeleton, fps=motion.fps, units=motion.units)
    out = tmp_path / "fitted.bvh"
    formats.write(result, out)
    back = formats.read(out)
    assert back.skeleton.channels == motion.skeleton.channels  # each joint keeps its own channel order
    np.testing.assert_allclose(back.positions, result.positions, atol=1e-4 * motion.meta["height"])
    np.testing.assert_allclose(back.subset(names).positions, targets, atol=1e-4 * motion.meta["height"])


def test_euler_angles_are_continuous_through_full_turns():
    """The Xia root spun twice about the vertical: principal Euler angles wrap, the solved ones must not."""
    motion, names, targets = clip_and_targets(XIA_CLIP)
    angle = np.linspace(0.0, 4.0 * np.pi, len(targets))
    spin = euler_to_matrix(np.stack([np.zeros_like(angle), np.degrees(angle), np.zeros_like(angle)], 1), "XYZ")
    root = targets[:, :1]
    spun = root + np.einsum("tab,tjb->tja", spin, targets - root)
    result = solve_ik(spun, names, motion.skeleton)
    assert relative_error(result, motion) < 1e-5
    principal = matrix_to_euler(local_rotation_matrices(result.skeleton, result.rotations)[:, 0], "ZYX")
    assert np.abs(np.diff(principal, axis=0)).max() > 300  # the raw conversion does wrap here ...
    assert np.abs(np.diff(result.rotations, axis=0)).max() < 120  # ... the written angles do not


def test_a_joint_kept_through_gimbal_lock_is_written_on_channels_that_step_with_it():
    """A thumb that keeps its prior (no target below it) whose ZYX angles pass Y = 90 (gimbal lock) for a frame,
    then hold it while Z and X turn: written on the same rotations, no channel stepping more than twice as far as
    the thumb turns (at the lock Z and X share the turn, `continuous_euler`), whole or a window at a time (the
    same angles but for rounding, ~1e-14: a run of locked frames adds up its halves from where a window starts)."""
    motion, names, targets = clip_and_targets(XIA_CLIP)
    t = np.arange(motion.n_frames, dtype=np.float64)
    thumb = motion.skeleton.names.index("LThumb")
    prior = motion.rotations.astype(np.float64)
    prior[:, thumb] = np.stack([np.interp(t, [0, 60, 64, 78], [20, 60, 66, 80]),
                                np.interp(t, [0, 30, 45, 60, 64, 78], [40, 90, 115, 90, 90, 50]),
                                np.interp(t, [0, 60, 64, 78], [-35, 5, -1, 20])], 1)
    clip = IKClip(targets, prior, fps=motion.fps)
    whole = solve_ik_clips([clip], names, motion.skeleton)[0]
    kept = euler_to_matrix(prior[:, thumb], "ZYX")
    np.testing.assert_allclose(euler_to_matrix(whole.rotations[:, thumb], "ZYX"), kept, atol=1e-9)
    turns = np.degrees(np.arccos(np.clip((np.einsum("tab,tab->t", kept[1:], kept[:-1]) - 1) / 2, -1, 1)))
    assert np.all(np.abs(np.diff(whole.rotations[:, thumb], axis=0)).max(1) <= 2 * turns + 1e-6)
    for window in (7, 30):
        walked = solve_ik_clips([clip], names, motion.skeleton, window=window)[0]
        np.testing.assert_allclose(walked.rotations, whole.rotations, rtol=0, atol=1e-9)


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_noisy_targets_with_wrong_bone_lengths_give_smooth_finite_angles(path):
    motion, names, targets = clip_and_targets(path)
    rng = np.random.default_rng(1)
    parents = motion.subset(names).parents
    stretched = targets.copy()
    scale = 1.0 + rng.uniform(-0.03, 0.03, len(names))  # every bone up to 3 % too long or short
    for j, p in enumerate(parents):
        if p >= 0:
            stretched[:, j] = stretched[:, p] + scale[j] * (targets[:, j] - targets[:, p])
    kernel = np.ones(9) / 9.0  # slow wobble (what a generator's error looks like) plus a little jitter
    wobble = np.apply_along_axis(np.convolve, 0, rng.normal(size=stretched.shape), kernel, mode="same")
    height = motion.meta["height"]
    noisy = stretched + 0.01 * height * wobble + 0.0005 * height * rng.normal(size=stretched.shape)
    clean = solve_ik(targets, names, motion.skeleton)
    result = solve_ik(noisy, names, motion.skeleton)
    assert np.isfinite(result.rotations).all() and np.isfinite(result.positions).all()
    assert result.meta["ik_error"]["mean"] < 0.01 * height
    assert result.meta["bone_length_mismatch"]["max"] > 0.0
    assert np.abs(np.diff(result.rotations, axis=0)).max() < 180  # no wrap-around jumps
    extra = geodesic_steps(result.skeleton, result.rotations) - geodesic_steps(clean.skeleton, clean.rotations)
    assert np.percentile(extra, 99) < 20.0  # degrees per frame beyond the clean motion's own


@pytest.mark.parametrize("path", [XIA_CLIP, BANDAI_CLIP], ids=["xia_zyx", "bandai_zxy"])
def test_bone_lengths_from_the_targets_rebuild_a_scaled_body(path):
    motion, names, targets = clip_and_targets(path)
    offsets = motion.skeleton.offsets.copy()
    root = targets[:, :1]
    bigger = root + 1.1 * (targets - root)
    as_skeleton = solve_ik(bigger, names, motion.skeleton)
    as_targets = solve_ik(bigger, names, motion.skeleton, bone_lengths="targets")
    height = motion.meta["height"]
    assert as_skeleton.meta["ik_error"]["mean"] > 0.005 * height  # the file's body cannot reach 1.1x targets
    assert as_targets.meta["ik_error"]["max"] < 1e-5 * height
    mismatch = as_skeleton.meta["bone_length_mismatch"]["per_bone"]
    assert len(mismatch) == len(names) - 1
    # Each bone between targeted joints is 1.1x the file's (free joints such as Bandai's Hips keep theirs).
    sub_parents = motion.subset(names).parents
    index = [motion.skeleton.names.index(n) for n in names]
    for j, p in enumerate(sub_parents):
        if p < 0:
            continue
        old = np.linalg.norm(motion.positions[0, index[j]] - motion.positions[0, index[p]])
        new = np.linalg.norm(as_targets.positions[0, index[j]] - as_targets.positions[0, index[p]])
        assert new == pytest.approx(1.1 * old, rel=1e-4)
        assert mismatch[f"{names[p]}->{names[j]}"] == pytest.approx(-0.1 * old, abs=1e-4 * height)
    np.testing.assert_array_equal(motion.skeleton.offsets, offsets)  # the input skeleton is not touched


def test_a_blender_export_with_position_channels_below_the_hips_is_solved_as_its_source_is():
    """Blender's BVH exporter writes Z up and position channels on every joint whose bone is not connected to its
    parent's (LAFAN1's legs and spine, below the hips). They hold the offsets: joints below the targeted hips are
    no free joints. Taken as free, they slid on the pelvis (their local translations moved 14-18 cm on Blender's
    export of the mocapbank and Mixamo files, so a skinned character's thighs would come off its hips) and left
    the hips' fit, so the same targets solved otherwise than on the source file."""
    from dlord.formats.body.normalize import up_rotation

    source = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    blender = formats.read(RIGS / "blender_lafan1_gmr_walk1_subject1_cut8.bvh")
    below_hips = np.flatnonzero(blender.parents == 0)
    assert blender.up_axis == "z" and all(len(blender.skeleton.channels[j]) == 6 for j in below_hips)
    targets = source.positions.astype(np.float64)
    root = targets[:, :1]
    bigger = root + 1.1 * (targets - root)  # a body the skeleton cannot reach exactly
    to_blender = up_rotation("y")  # Blender's BVH import: (x, y, z) -> (x, -z, y)
    alone = solve_ik(bigger, source.joint_names, source.skeleton)
    exported = solve_ik(bigger @ to_blender.T, source.joint_names, blender.skeleton)
    np.testing.assert_allclose(exported.translations[:, 1:], np.broadcast_to(
        blender.skeleton.offsets[1:], exported.translations[:, 1:].shape), atol=1e-9)
    assert np.abs(exported.positions - alone.positions @ to_blender.T).max() < 1e-4 * source.meta["height"]


def test_bad_arguments_are_refused_with_a_reason():
    motion, names, targets = clip_and_targets(XIA_CLIP)
    with pytest.raises(ValueError, match="not in the skeleton"):
        solve_ik(targets, names[:-1] + ["Tail"], motion.skeleton)
    with pytest.raises(ValueError, match=r"\[T, K, 3\]"):
        solve_ik(targets[..., :2], names, motion.skeleton)
    with pytest.raises(ValueError, match="NaN"):
        solve_ik(np.where(np.arange(3) == 0, np.nan, targets), names, motion.skeleton)
    with pytest.raises(ValueError, match="bone_lengths"):
        solve_ik(targets, names, motion.skeleton, bone_lengths="median")
    with pytest.raises(ValueError, match="prior rotations"):
        solve_ik(targets, names, motion.skeleton, motion.rotations[:-1])
    with pytest.raises(ValueError, match="places the topmost"):
        solve_ik(targets[:, 1:], names[1:], motion.skeleton)  # no root target and no position channels on legs


@pytest.mark.parametrize("with_prior", [True, False], ids=["prior", "no_prior"])
def test_clips_solved_together_are_each_solved_alone(with_prior):
    """solve_ik_clips walks several clips' frames at once; each keeps its own bone lengths, reference, first-frame
    angles and fit error: the motion it gives alone (to float rounding: numpy may sum a one-frame clip's products in
    another order; without angles, to the float32 precision of that walk)."""
    from dlord.formats.body.ik import IKClip, solve_ik_clips

    motion, names, targets = clip_and_targets(XIA_CLIP)
    height = motion.meta["height"]
    rng = np.random.default_rng(2)
    cuts = [slice(0, 20), slice(20, 21), slice(21, 50), slice(50, None)]
    clips = []
    for k, cut in enumerate(cuts):  # each clip its own: spun about the vertical, stretched, its own prior
        spin = euler_to_matrix(np.array([0.0, 40.0 * k, 0.0]), "XYZ")
        part = (1.0 + 0.02 * k) * np.einsum("ab,tjb->tja", spin, targets[cut]) + rng.normal(size=3)
        prior = motion.rotations[cut] + 5.0 * k if with_prior else None
        translations = motion.translations[cut] if with_prior else None
        clips.append(IKClip(part, prior, translations, fps=30.0 + k))
    for mode in ("skeleton", "targets"):
        together = solve_ik_clips(clips, names, motion.skeleton, mode)
        positions_only = solve_ik_clips(clips, names, motion.skeleton, mode, angles=False)
        for clip, solved, unangled in zip(clips, together, positions_only):
            alone = solve_ik(clip.target_positions, names, motion.skeleton, clip.prior_rotations, mode,
                             prior_translations=clip.prior_translations, fps=clip.fps)
            for got, precision in ((solved, 1e-9), (unangled, 1e-5)):  # positions only: a float32 walk
                np.testing.assert_allclose(got.positions, alone.positions, rtol=0, atol=precision * height)
                np.testing.assert_allclose(got.skeleton.offsets, alone.skeleton.offsets, rtol=1e-12)
                assert got.meta["bone_length_mismatch"] == alone.meta["bone_length_mismatch"]
                for key in ("mean", "max"):
                    assert got.meta["ik_error"][key] == pytest.approx(alone.meta["ik_error"][key],
                                                                      abs=precision * height)
                assert got.fps == alone.fps
            np.testing.assert_allclose(solved.rotations, alone.rotations, rtol=0, atol=1e-8)  # degrees
            np.testing.assert_allclose(solved.translations, alone.translations, rtol=0, atol=1e-9 * height)
            assert unangled.rotations is None
        # Without the mismatch report (what stylize's outputs take): the same positions, no report.
        for unreported, unangled in zip(solve_ik_clips(clips, names, motion.skeleton, mode, angles=False,
                                                       report_mismatch=False), positions_only):
            assert "bone_length_mismatch" not in unreported.meta
            np.testing.assert_allclose(unreported.positions, unangled.positions, rtol=0, atol=1e-6 * height)
            np.testing.assert_array_equal(unreported.skeleton.offsets, unangled.skeleton.offsets)


def _leg_rig():
    """A leg on its own (metres, Y up, facing +z): hips, knee, ankle, toe, and the toe's End Site 8 cm ahead."""
    from dlord.formats.motion import BvhSkeleton

    rotation = ["Zrotation", "Xrotation", "Yrotation"]
    return BvhSkeleton(names=["Hips", "Knee", "Ankle", "Toe"], parents=np.array([-1, 0, 1, 2]),
                       offsets=np.array([[0.0, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, -0.45, 0.0], [0.0, -0.05, 0.15]]),
                       channels=[["Xposition", "Yposition", "Zposition", *rotation], rotation, rotation, rotation],
                       end_sites=[None, None, None, np.array([0.0, 0.0, 0.08])])


def test_a_toes_end_site_kept_above_its_floor_bends_the_toe_forwards_and_up_smoothly():
    """`IKClip.floors` of an End Site ("Toe_End"): a toe whose prior points its End Site straight down, swaying a
    little from frame to frame (ahead and behind the vertical, side to side: a Mixamo or CMU toe at push-off on a
    foot pitched otherwise than the content's), bends up about the axis across its foot and shin until the End Site
    is on the floor: forwards (never back towards the heel, where the End Site's own slight lean pointed), in the
    leg's plane, with no flick; every joint where it was, the same fit."""
    skeleton = _leg_rig()
    frames = 60
    t = np.arange(frames)
    lift = 0.06 * np.clip(np.sin(np.pi * (t - 20) / 30), 0.0, None)  # the foot leaves the floor half-way
    prior = np.zeros((frames, 4, 3))
    prior[:, 3, 1] = 90.0 + 3.0 * (-1.0) ** t  # Xrotation: the End Site down, 3 deg ahead of / behind vertical
    prior[:, 3, 0] = 2.0 * (-1.0) ** (t // 2)  # Zrotation: a sway to the side
    translations = np.broadcast_to(skeleton.offsets, (frames, 4, 3)).copy()
    translations[:, 0] = np.stack([np.zeros(frames), 1.0 + lift, 0.01 * t], axis=1)
    from dlord.formats.body.skeleton import forward_kinematics
    targets = forward_kinematics(skeleton.parents, translations, local_rotation_matrices(skeleton, prior))[0]
    names = skeleton.names
    kept, bent = (solve_ik_clips([IKClip(targets, prior, translations, fps=30.0, floors=floors)], names, skeleton,
                                 up_axis="y")[0] for floors in (None, {"Toe_End": 0.0}))

    def end_site(motion):
        world = forward_kinematics(skeleton.parents, motion.translations,
                                   local_rotation_matrices(skeleton, motion.rotations))[1][:, 3]
        return motion.positions[:, 3] + world @ skeleton.end_sites[3]

    assert end_site(kept)[:, 1].min() < -0.07  # through the floor, unbent
    tip = end_site(bent)
    assert tip[:, 1].min() > -1e-6
    ahead = tip - bent.positions[:, 3]
    assert (ahead[:, 2] > 0.05).all() and np.abs(ahead[:, 0]).max() < 0.003  # forwards, in the leg's plane
    np.testing.assert_allclose(bent.positions, kept.positions, atol=1e-12)
    assert bent.meta["ik_error"] == kept.meta["ik_error"]
    assert geodesic_steps(skeleton, bent.rotations)[:, 3].max() < 15.0  # (the prior's own sway: 6-7 deg a frame)
    with pytest.raises(ValueError, match="not in the skeleton"):
        solve_ik_clips([IKClip(targets, prior, translations, floors={"Knee_End": 0.0})], names, skeleton)


def test_a_long_clip_walked_in_windows_is_solved_as_it_is_whole():
    """A clip with a prior longer than the window (`ik.WINDOW`: a long take's output) is walked a window at a time,
    its floors' easing reading past each window and its Euler angles going on from the window before: the angles
    and translations it writes are the whole walk's to the bit, its positions those in float32 (a Bandai rig, six
    channels on every joint; a Xia clip whose toes keep above a floor they bend on, bone lengths of the targets)."""
    bandai, xia = formats.read(BANDAI_CLIP), formats.read(XIA_CLIP)
    rng = np.random.default_rng(3)
    for motion, floors, mode in ((bandai, None, "skeleton"), (xia, {"LeftToeBase": 1.0, "RightToeBase": 1.0}, "targets")):
        names = [n for n in motion.joint_names if "Hand" not in n and "Thumb" not in n and "Toe" not in n]
        targets = motion.positions[:, [motion.joint_names.index(n) for n in names]]
        targets = targets + rng.normal(0, 0.5, targets.shape).astype(np.float32)  # (not the prior's own pose)
        prior = motion.rotations + rng.normal(0, 20.0, motion.rotations.shape)  # (Euler turns to follow)
        clip = IKClip(targets, prior, motion.translations, fps=motion.fps, floors=floors)
        whole = solve_ik_clips([clip], names, motion.skeleton, mode, up_axis=motion.up_axis)[0]
        for window in (7, 50):
            walked = solve_ik_clips([clip], names, motion.skeleton, mode, up_axis=motion.up_axis, window=window)[0]
            np.testing.assert_array_equal(walked.rotations, whole.rotations)
            np.testing.assert_array_equal(walked.translations, whole.translations)
            np.testing.assert_array_equal(walked.positions, whole.positions.astype(np.float32))
            assert walked.positions.dtype == np.float32
            np.testing.assert_allclose(walked.meta["ik_error"]["mean"], whole.meta["ik_error"]["mean"], rtol=1e-12)
            assert walked.meta["ik_error"]["max"] == whole.meta["ik_error"]["max"]
            assert walked.meta["bone_length_mismatch"] == whole.meta["bone_length_mismatch"]


def hinged_bandai_arm_targets(twist_degrees: float):
    """The Bandai fixture with its elbows made pure hinges (LowerArm rotations about Y alone: its Z and X set to 0),
    and its targets those poses' joints with each elbow's forearm and hand turned `twist_degrees` about the upper
    arm: the targets' elbows bend in another plane than the prior's."""
    from dlord.formats.body.skeleton import forward_kinematics

    motion = formats.read(BANDAI_CLIP)
    prior = motion.rotations.copy()
    names = motion.skeleton.names
    for side in "LR":
        prior[:, names.index(f"LowerArm_{side}"), :2] = 0.0  # (channels Z X Y)
    positions, _ = forward_kinematics(motion.skeleton.parents, motion.translations,
                                      local_rotation_matrices(motion.skeleton, prior))
    targets = positions.copy()
    for side in "LR":
        shoulder, elbow, hand = (names.index(f"{part}_{side}") for part in ("UpperArm", "LowerArm", "Hand"))
        axis = positions[:, elbow] - positions[:, shoulder]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        turn = axis_angle(axis, np.full(len(axis), np.radians(twist_degrees)))
        targets[:, hand] = positions[:, elbow] + np.einsum("tab,tb->ta", turn, positions[:, hand] - positions[:, elbow])
    return motion, prior, names[1:], targets[:, 1:]


def test_an_elbow_bending_in_another_plane_than_the_priors_turns_the_upper_arm_and_only_bends():
    """An elbow (`hinges`) whose targets bend it in another plane than its prior's: the upper arm turns about its
    bone to that plane and the forearm only bends about the prior's hinge axis (a pure Y turn here). Without it the
    prior's upper arm twist is kept and the forearm turned about a far axis, where near a half turn it flipped."""
    motion, prior, names, targets = hinged_bandai_arm_targets(100.0)
    hinges = ("LowerArm_L", "LowerArm_R")
    hinged = solve_ik(targets, names, motion.skeleton, prior, fps=motion.fps, hinges=hinges)
    plain = solve_ik(targets, names, motion.skeleton, prior, fps=motion.fps)
    for result in (hinged, plain):
        assert relative_error(result, motion) < 1e-5  # the targets are reached either way
    for side in "LR":
        j = names.index(f"LowerArm_{side}") + 1
        shoulder, elbow, hand = (names.index(f"{part}_{side}") for part in ("UpperArm", "LowerArm", "Hand"))
        upper, lower = targets[:, elbow] - targets[:, shoulder], targets[:, hand] - targets[:, elbow]
        bend = np.degrees(np.arccos(np.sum(upper * lower, 1) / np.linalg.norm(upper, axis=1)
                                    / np.linalg.norm(lower, axis=1)))
        bent = bend > 35
        assert bent.sum() > 10
        assert np.abs(hinged.rotations[bent, j, :2]).max() < 1.0  # Z and X: the hinge only bends
        assert np.abs(plain.rotations[bent, j, :2]).max() > 30.0
    # An elbow bending in the prior's own plane is solved as without the rule (the prior's twist was right)
    motion, prior, names, targets = hinged_bandai_arm_targets(0.0)
    hinged, plain = (solve_ik(targets, names, motion.skeleton, prior, fps=motion.fps, hinges=h) for h in (hinges, ()))
    a, b = (local_rotation_matrices(motion.skeleton, r.rotations) for r in (hinged, plain))
    assert np.degrees(np.arccos(np.clip((np.einsum("tjab,tjab->tj", a, b) - 1) / 2, -1, 1))).max() < 0.01


def test_an_arm_the_targets_bend_a_little_backwards_is_straightened_not_broken():
    """Frames whose targets bend an elbow 15 degrees backwards (the generator's arm a few degrees from straight
    bends either way): the turn carried over from the frames about them keeps the prior's hinge, which would bend
    backwards; the upper arm is swung onto the line to the hand instead, so the elbow is straight there and the hand
    within a few per cent of the arm's length of its target (`_straightened`)."""
    motion, prior, names, targets = hinged_bandai_arm_targets(0.0)
    frames = np.arange(12, 20)
    arms = {}
    for side in "LR":
        shoulder, elbow, hand = (names.index(f"{part}_{side}") for part in ("UpperArm", "LowerArm", "Hand"))
        upper = targets[frames, elbow] - targets[frames, shoulder]
        lower = targets[frames, hand] - targets[frames, elbow]
        bend = np.arccos(np.sum(upper * lower, 1) / np.linalg.norm(upper, axis=1) / np.linalg.norm(lower, axis=1))
        across = np.cross(upper, lower)
        across /= np.linalg.norm(across, axis=1, keepdims=True)
        turn = axis_angle(across, -(bend + np.radians(15.0)))  # (the forearm on the upper arm's line, 15 degrees past)
        targets[frames, hand] = targets[frames, elbow] + np.einsum("tab,tb->ta", turn, lower)
        arms[side] = (shoulder, elbow, hand, np.linalg.norm(upper, axis=1) + np.linalg.norm(lower, axis=1))
    solved = solve_ik(targets, names, motion.skeleton, prior, fps=motion.fps, hinges=("LowerArm_L", "LowerArm_R"))
    for side, (shoulder, elbow, hand, arm) in arms.items():
        j = names.index(f"LowerArm_{side}") + 1
        forwards = np.sign(np.median(prior[:, j, 2]))  # (channels Z X Y: the hinge's bend is Y)
        assert (forwards * solved.rotations[frames, j, 2]).min() > -1.0  # not bent backwards
        reached = np.linalg.norm(solved.positions[frames, hand + 1] - targets[frames, hand], axis=1)
        assert (reached / arm).max() < 0.03
        others = np.setdiff1d(np.arange(len(targets)), frames)
        assert np.abs(solved.positions[others][:, [shoulder + 1, elbow + 1, hand + 1]]
                      - targets[others][:, [shoulder, elbow, hand]]).max() < 1e-3 * arm.mean()


def test_a_long_clip_with_hinges_walked_in_windows_is_solved_as_it_is_whole():
    """The elbows' turn carried over the frames an arm is straight reads `HINGE_GAP` seconds each side, within the
    window's halo: windows give the whole walk's angles to the bit."""
    motion, prior, names, targets = hinged_bandai_arm_targets(100.0)
    rng = np.random.default_rng(5)
    targets = (targets + rng.normal(0, 0.5, targets.shape)).astype(np.float32)
    clip = IKClip(np.repeat(targets, 4, axis=0), np.repeat(prior, 4, axis=0), np.repeat(motion.translations, 4, axis=0),
                  fps=motion.fps / 4)
    hinges = ("LowerArm_L", "LowerArm_R")
    whole = solve_ik_clips([clip], names, motion.skeleton, hinges=hinges)[0]
    walked = solve_ik_clips([clip], names, motion.skeleton, hinges=hinges, window=9)[0]
    np.testing.assert_array_equal(walked.rotations, whole.rotations)
    plain = solve_ik_clips([clip], names, motion.skeleton)[0]
    assert np.abs(plain.rotations - whole.rotations).max() > 10  # (the rule is on)


def test_an_elbows_turn_is_carried_over_the_frames_its_arm_is_straight():
    """`_carried_over`: between frames that show the arm's plane the turn goes in a line, the short way, from one
    to the other; a side counts less from half `HINGE_GAP` seconds away, nothing from `HINGE_GAP` on."""
    from dlord.formats.body.ik import HINGE_GAP, _carried_over

    fps = 10.0 / HINGE_GAP  # the gap's reach: 10 frames
    turn, known = np.zeros(40), np.zeros(40, bool)
    turn[[2, 6]], known[[2, 6]] = (3.0, -3.0), True  # across the half turn: the short way is through pi
    out = _carried_over(turn, known, [(slice(0, 40), fps)])
    np.testing.assert_allclose(np.unwrap(out[2:7]), np.linspace(3.0, 2 * np.pi - 3.0, 5))
    np.testing.assert_allclose(out[:3], 3.0)  # held where the other side is far, then fading:
    np.testing.assert_allclose(out[6:12], -3.0)
    np.testing.assert_allclose(out[[13, 14, 15]], [-3.0 * 0.6, -3.0 * 0.4, -3.0 * 0.2])
    assert not out[16:].any()
    short = _carried_over(turn[:8], known[:8], [(slice(0, 8), fps)])  # a clip shorter than the reach
    np.testing.assert_array_equal(short, out[:8])
    windowed = _carried_over(turn[3:], known[3:], [(slice(0, 37), fps)])  # frames 10 and more from the cut
    np.testing.assert_array_equal(windowed[10:], out[13:])


def test_an_elbow_with_no_prior_bends_about_one_axis_of_its_upper_arm():
    """With no prior (a label sample on the model's template rig) an elbow is kept on the axis the targets' arm bends
    about, its clip's mean in the upper arm's frame: the forearm stays in one plane of the upper arm while the arm's
    plane swings about it (without the rule the forearm turned about its bone: 105-171 degrees a frame in samples)."""
    motion, prior, names, targets = hinged_bandai_arm_targets(0.0)
    names_all = motion.skeleton.names
    shoulder, elbow, hand = (names.index(f"{part}_L") for part in ("UpperArm", "LowerArm", "Hand"))
    axis = targets[:, elbow] - targets[:, shoulder]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    swing = 70.0 * np.sin(np.linspace(0.0, 4 * np.pi, len(axis)))  # the arm's plane swings about it
    spin = axis_angle(axis, np.radians(swing))
    targets[:, hand] = targets[:, elbow] + np.einsum("tab,tb->ta", spin, targets[:, hand] - targets[:, elbow])

    def spread_off_one_plane(result) -> float:
        from dlord.formats.body.skeleton import forward_kinematics

        _, world = forward_kinematics(result.skeleton.parents, result.translations,
                                      local_rotation_matrices(result.skeleton, result.rotations))
        forearm = result.positions[:, names_all.index("Hand_L")] - result.positions[:, names_all.index("LowerArm_L")]
        local = np.einsum("tba,tb->ta", world[:, names_all.index("UpperArm_L")], forearm)
        local /= np.linalg.norm(local, axis=1, keepdims=True)
        local = local[bend > 35]  # (an arm nearly straight shows no plane: its turn is carried over)
        return float(np.linalg.svd(local, compute_uv=False)[-1] / np.sqrt(len(local)))

    upper, lower = targets[:, elbow] - targets[:, shoulder], targets[:, hand] - targets[:, elbow]
    bend = np.degrees(np.arccos(np.sum(upper * lower, 1) / np.linalg.norm(upper, axis=1)
                                / np.linalg.norm(lower, axis=1)))

    hinged = solve_ik(targets, names, motion.skeleton, fps=motion.fps, hinges=("LowerArm_L",))
    plain = solve_ik(targets, names, motion.skeleton, fps=motion.fps)
    assert relative_error(hinged, motion) < 1e-4
    assert spread_off_one_plane(hinged) < 0.02 < 0.2 < spread_off_one_plane(plain)


def test_a_knee_bending_in_another_plane_turns_the_thigh_as_far_as_its_bound():
    """Knees (`knees`) are kept on their plane as elbows are, the thigh's turn whole up to `KNEE_TURN` and less
    beyond, none at a half turn (a knee the targets bend backwards bends backwards: a thigh turned further turned
    the foot with it, which flipped). A Bandai dash (its knees bent), its shins and feet turned about the thighs."""
    from dlord.formats.body.ik import KNEE_TURN
    from dlord.formats.body.skeleton import forward_kinematics

    motion = formats.read(BVH_FIXTURES / "dataset-1_dash_normal_001.bvh")
    names_all = motion.skeleton.names
    names = names_all[1:]
    positions, _ = forward_kinematics(motion.skeleton.parents, motion.translations,
                                      local_rotation_matrices(motion.skeleton, motion.rotations))
    hip, knee, ankle = (names_all.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L"))
    thigh, shin = positions[:, knee] - positions[:, hip], positions[:, ankle] - positions[:, knee]
    bent = np.degrees(np.arccos(np.sum(thigh * shin, 1) / np.linalg.norm(thigh, axis=1)
                                / np.linalg.norm(shin, axis=1))) > 35
    assert bent.sum() >= 10
    thigh /= np.linalg.norm(thigh, axis=1, keepdims=True)
    local = lambda r, j: local_rotation_matrices(motion.skeleton, r.rotations)[:, j]
    beyond = np.degrees(KNEE_TURN) * 10 / (180 - np.degrees(KNEE_TURN))  # the turn for 170 degrees: 5
    for degrees, expected in ((40.0, 40.0), (170.0, beyond)):
        targets = positions.copy()
        turn = axis_angle(thigh, np.full(len(thigh), np.radians(degrees)))
        for j in (ankle, names_all.index("Toes_L")):
            targets[:, j] = positions[:, knee] + np.einsum("tab,tb->ta", turn, positions[:, j] - positions[:, knee])
        kept = solve_ik(targets[:, 1:], names, motion.skeleton, motion.rotations, fps=motion.fps,
                        knees=("LowerLeg_L",))
        plain = solve_ik(targets[:, 1:], names, motion.skeleton, motion.rotations, fps=motion.fps)
        assert relative_error(kept, motion) < 1e-5
        between = np.einsum("tba,tbc->tac", local(plain, hip), local(kept, hip))  # the thigh's turn against plain
        angle = np.degrees(np.arccos(np.clip((np.trace(between, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        if degrees == 40.0:  # its plane kept: the knee bends as the prior's, the thigh turned all the way
            np.testing.assert_allclose(local(kept, knee)[bent], local_rotation_matrices(
                motion.skeleton, motion.rotations)[bent, knee], atol=1e-6)
        np.testing.assert_allclose(angle[bent], expected, atol=2.0)
