"""The paper's normalization: canonical frame, [0, 1] scaling on train, and the exact inverse."""
from __future__ import annotations

import numpy as np
import pytest

from dlord import formats
from dlord.formats.errors import FormatError
from dlord.formats.body.joints import XIA_JOINTS
from dlord.formats.motion import Motion
from dlord.formats.body.normalize import Normalizer, NormStats, resample, up_rotation, upsample_smooth, yaw_matrix


def walker(up: str = "y", heading: float = 0.7, frames: int = 90, fps: float = 30.0) -> Motion:
    """Three joints (Hips, LeftUpLeg, RightUpLeg) walking 2 m along `heading` (radians, ground plane),
    built in a Z-up frame and rotated into a source with up axis `up`."""
    t = np.linspace(0, 1, frames)[:, None]
    facing = np.array([np.cos(heading), np.sin(heading), 0.0])
    left = np.cross([0.0, 0.0, 1.0], facing)  # right-handed, z up: left = up x forward
    start = np.array([3.0, -1.0, 0.9])
    hips = start + 2.0 * t * facing + np.c_[np.zeros(frames), np.zeros(frames), 0.02 * np.sin(8 * t[:, 0])]
    z_up = np.stack([hips, hips + 0.1 * left, hips - 0.1 * left], axis=1)
    source = z_up @ up_rotation(up)  # inverse of the to-Z-up rotation, row vectors
    return Motion(source, ["Hips", "LeftUpLeg", "RightUpLeg"], [-1, 0, 0], fps, units="m", up_axis=up)


@pytest.mark.parametrize("up", ["x", "y", "z"])
def test_up_rotation_is_proper_and_sends_up_to_z(up):
    rot = up_rotation(up)
    assert np.isclose(np.linalg.det(rot), 1.0) and np.allclose(rot @ rot.T, np.eye(3))
    assert np.allclose(rot @ np.eye(3)["xyz".index(up)], [0, 0, 1])


@pytest.mark.parametrize("up,heading", [("y", 0.7), ("z", -2.5), ("x", 3.0)])
def test_canonical_frame_faces_plus_x_with_hips_along_y(up, heading):
    array, transform = Normalizer(frames=64).canonicalize(walker(up, heading))
    assert array.shape == (64, 3, 3)
    assert np.allclose(array[0, 0], 0, atol=1e-6)  # root of frame 0 at the origin
    across = array[0, 1] - array[0, 2]
    assert across[1] > 0 and np.allclose(across[[0, 2]], 0, atol=1e-6)  # left -> right hip along +y
    travel = array[-1, 0] - array[0, 0]
    assert travel[0] == pytest.approx(2.0, abs=1e-5) and abs(travel[1]) < 1e-5  # walks +x
    assert transform.n_frames == 90 and transform.fps == 30.0 and transform.up_axis == up


def test_resample_is_linear_in_time():
    ramp = np.arange(10, dtype=float).reshape(10, 1, 1) * np.ones((1, 2, 3))
    out = resample(ramp, 19)
    assert out.shape == (19, 2, 3) and np.allclose(out[:, 0, 0], np.arange(19) / 2)
    assert np.allclose(resample(out, 10), ramp)
    assert resample(ramp[:1], 5).shape == (5, 2, 3)


def test_paper_scaling_fits_train_into_unit_box_with_one_scale():
    rng = np.random.default_rng(0)
    train = [rng.normal(size=(16, 4, 3)) * [5.0, 1.0, 2.0] for _ in range(6)]
    norm = Normalizer(frames=16)
    stats = norm.fit(train)
    scaled = np.stack([norm.apply(a, stats) for a in train])
    assert scaled.min() == pytest.approx(0, abs=1e-6) and scaled.max() == pytest.approx(1, abs=1e-6)
    extents = scaled.reshape(-1, 3).max(0) - scaled.reshape(-1, 3).min(0)
    assert extents[0] == pytest.approx(1) and extents[1] < 0.5  # x sets the one scale, y keeps its proportion
    restored = NormStats.from_dict(stats.to_dict())
    assert restored.method == "paper" and np.allclose(restored.offset, stats.offset)
    with pytest.raises(ValueError, match="unknown normalization"):
        Normalizer(method="zscore")


def test_forward_then_inverse_is_exact_at_the_original_length():
    motion = walker("y", 1.2, frames=90)
    norm = Normalizer(frames=90)
    array, transform = norm.canonicalize(motion)
    stats = norm.fit([array])
    back = norm.invert(norm.apply(array, stats), stats, transform)
    assert np.allclose(back, motion.positions, atol=1e-5)


def test_inverse_timing_keeps_duration_or_rate():
    motion = walker(frames=91, fps=30.0)  # 3 s
    norm = Normalizer(frames=32)
    array, transform = norm.canonicalize(motion)
    stats = norm.fit([array])
    assert transform.timing(fps=60) == (181, 60.0)
    assert transform.timing(frames=46) == (46, 30.0)  # the clip's rate: 1.5 s
    assert transform.timing(frames=46, fps=15) == (46, 15.0)
    assert norm.invert(norm.apply(array, stats), stats, transform, fps=60).shape == (181, 3, 3)


def test_clear_errors_for_missing_hips_joints_and_nan():
    motion = walker()
    no_hips = Motion(motion.positions, ["Hips", "A", "B"], [-1, 0, 0], 30.0)
    with pytest.raises(FormatError, match="no hip joints"):
        Normalizer().canonicalize(no_hips)
    assert Normalizer(hips=("A", "B")).canonicalize(no_hips)[0].shape == (256, 3, 3)
    with pytest.raises(FormatError, match="Neck1"):
        Normalizer(joints=["Hips", "Neck1"]).canonicalize(motion)
    holes = motion.positions.copy()
    holes[5, 1] = np.nan
    with pytest.raises(FormatError, match="NaN"):
        Normalizer().canonicalize(Motion(holes, motion.joint_names, motion.parents, 30.0))


def test_marker_names_with_subject_prefix_are_found():
    motion = walker("z")
    prefixed = Motion(motion.positions, ["Sub:Pelvis", "Sub:LASI", "Sub:RASI"], [], 30.0, up_axis="z")
    array, _ = Normalizer(frames=8).canonicalize(prefixed)
    assert array[0, 1, 1] > 0 and np.allclose(array[0, 0], 0, atol=1e-6)


def _real_round_trip(path, joints, hips):
    motion = formats.read(path)
    subset = motion.subset(list(joints)) if joints else motion
    height = float(np.ptp(subset.positions[0], axis=0).max())
    exact = Normalizer(frames=motion.n_frames, joints=joints, hips=hips)
    array, transform = exact.canonicalize(motion)
    stats = exact.fit([array])
    back = exact.invert(exact.apply(array, stats), stats, transform)
    assert np.abs(back - subset.positions).max() < 1e-5 * max(height, stats.scale)
    paper = Normalizer(frames=256, joints=joints, hips=hips)
    array, transform = paper.canonicalize(motion)
    stats = paper.fit([array])
    back = paper.invert(paper.apply(array, stats), stats, transform)
    assert back.shape == subset.positions.shape
    assert np.abs(back - subset.positions).max() < 0.02 * height  # resampling only costs a little
    return array


def test_real_clips_invert_and_walk_plus_x(shared_data):
    xia = _real_round_trip(shared_data / "xia_subset" / "neutral_01_000.bvh", XIA_JOINTS, None)
    assert xia[-1, 0, 0] - xia[0, 0, 0] > 10 * abs(xia[-1, 0, 1] - xia[0, 0, 1])
    bandai = shared_data / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data"
    walk = _real_round_trip(bandai / "dataset-2_walk_normal_001.bvh", None, ("UpperLeg_L", "UpperLeg_R"))
    hips = 1  # joint_Root, Hips, ...
    assert walk[-1, hips, 0] - walk[0, hips, 0] > 100  # cm along +x
    assert walk[0, 5, 2] > 30 and walk[0, 16, 2] < -70  # Z-up: head (5) above the hips, left foot (16) below


def test_yaw_matrix_rotates_about_z():
    assert np.allclose(yaw_matrix(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(yaw_matrix(0.3) @ [0, 0, 1], [0, 0, 1])


def test_a_clip_is_upsampled_through_its_frames_without_corners():
    """A generated clip's frames stretched over more output frames (its 256 over a 10-s output at 120 fps) are
    joined by a spline, not straight lines: lines held every joint at one speed for five frames, then turned, the
    head's acceleration zero on two thirds of the frames (`upsample_smooth`)."""
    t = np.linspace(0.0, 2 * np.pi, 40)
    coarse = np.stack([np.sin(t), np.cos(t), t], axis=1)[:, None, :]
    fine_t = np.linspace(0.0, 2 * np.pi, 196)  # (every 5th frame is one of the coarse ones)
    truth = np.stack([np.sin(fine_t), np.cos(fine_t), fine_t], axis=1)[:, None, :]
    lines, spline = resample(coarse, 196), upsample_smooth(coarse, 196)
    np.testing.assert_allclose(spline[::5], coarse, atol=1e-12)  # through the frames
    assert np.abs(spline - truth).max() < np.abs(lines - truth).max()
    turn = lambda p: np.linalg.norm(np.diff(p[:, 0, :2], 2, axis=0), axis=-1)  # noqa: E731
    assert (turn(lines) < 1e-9).mean() > 0.6 and (turn(spline) < 1e-9).mean() == 0.0
    np.testing.assert_array_equal(upsample_smooth(coarse, 30), resample(coarse, 30))  # (fewer frames: as before)
