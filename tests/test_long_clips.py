"""A long clip's maths a block of frames at a time (issue #14): the canonical body of a clip (`Engine.prepare`)
and the inverse kinematics prior read again from the content file (`dlord stylize`) give the numbers of the
whole-clip maths."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dlord.formats.body import geometry, humanoid
from dlord.formats.files.bvh import read_bvh

pytest.importorskip("torch")
from dlord.models.engine import DEFAULT_MODEL, Engine  # noqa: E402

FIXTURES = Path(__file__).resolve().parent / "fixtures"
XIA = FIXTURES / "bvh" / "angry_18_000.bvh"
RIG = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="the default model file is not built")


@pytest.fixture(scope="module")
def engine():
    return Engine.load()


def small_blocks(monkeypatch, size: int = 7):
    """Frame blocks of `size` frames wherever the body maths cuts a long clip into them."""
    def blocks(n_frames, _size=None):
        return [slice(start, start + size) for start in range(0, n_frames, size)] or [slice(0, 0)]

    for module in (geometry, humanoid):
        monkeypatch.setattr(module, "frame_blocks", blocks)
    monkeypatch.setattr(humanoid, "FRAME_BLOCK", size)  # (onto_body reads a clip of over 4 blocks twice)


@pytest.mark.parametrize("path", [XIA, RIG], ids=lambda p: p.name)
def test_prepare_in_frame_blocks_equals_one_block(monkeypatch, engine, path):
    motion = read_bvh(path, channels=False)
    whole = engine.prepare(motion)
    with monkeypatch.context() as patch:
        small_blocks(patch)
        blocks = engine.prepare(motion)
    np.testing.assert_array_equal(blocks.normalized, whole.normalized)
    np.testing.assert_array_equal(blocks.body, whole.body)
    np.testing.assert_array_equal(blocks.frame.body_shape, whole.frame.body_shape)
    assert (blocks.transform.yaw, blocks.transform.n_frames) == (whole.transform.yaw, whole.transform.n_frames)


def test_the_canonical_body_in_place_equals_a_copy(engine):
    body, _ = humanoid.canonical_body(read_bvh(XIA, channels=False))
    norm = engine.bundle.norm
    before = body.positions.copy()
    copied = humanoid.onto_body(body.positions, norm["body_shape"])
    np.testing.assert_array_equal(body.positions, before)  # (a copy leaves its input alone)
    in_place = humanoid.onto_body(body.positions, norm["body_shape"], in_place=True)
    assert in_place is body.positions
    np.testing.assert_array_equal(in_place, copied)


def old_prior(motion, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The prior computed on the whole clip at once: its float32 channels, np.unwrap, resample; the three-channel
    joints' angles (but frame 0's) read off their quaternions, on one side from frame to frame, resampled."""
    from dlord.formats.body.normalize import resample
    from dlord.formats.body.rotations import (continuous, local_euler, local_rotation_matrices, matrix_to_quaternion,
                                             quaternion_to_matrix, three_channel_joints)

    unwrapped = np.rad2deg(np.unwrap(np.deg2rad(motion.rotations.astype(np.float32).astype(np.float64)), axis=0))
    angles = resample(unwrapped, frames)
    if frames not in (1, motion.n_frames):
        joints = three_channel_joints(motion.skeleton)
        quaternions = continuous(matrix_to_quaternion(local_rotation_matrices(motion.skeleton, unwrapped)[:, joints]))
        angles[1:, joints] = local_euler(motion.skeleton, quaternion_to_matrix(resample(quaternions, frames)[1:]),
                                         joints)
    return angles, resample(motion.translations.astype(np.float32), frames)


@pytest.mark.parametrize("path", [XIA, RIG], ids=lambda p: p.name)
def test_the_prior_read_again_from_the_file_in_blocks_is_the_whole_clips(monkeypatch, path):
    from dlord.formats.files import bvh
    from dlord.models.output import prior_channels

    full = read_bvh(path)
    light = read_bvh(path, channels=False)
    for frames in (full.n_frames, 1, 2, full.n_frames // 3, 2 * full.n_frames + 1):
        angles, translations = old_prior(full, frames)
        with monkeypatch.context() as patch:
            patch.setattr(bvh, "_FRAME_BYTES", 500)  # blocks of a frame or two
            small_blocks(patch, 5)
            for motion in (light, full, read_bvh(path, channels="float32")):  # from the file, from memory
                got_angles, got_translations = prior_channels(motion, frames)
                assert got_angles.dtype == angles.dtype and got_translations.dtype == translations.dtype
                np.testing.assert_array_equal(got_angles, angles)
                np.testing.assert_array_equal(got_translations, translations)


def test_a_slowed_prior_turns_a_joint_the_short_way_where_its_angles_change_euler_triple():
    """A file's angles may jump from one Euler triple of a pose to the other (a Xia forearm passing its middle
    angle's 90 degrees: the first and third angles each turn 180 in a frame while the pose hardly moves). The prior
    of a slower output turns between those frames as the rotations do; blending the angles spun the joint a whole
    turn about its bone in the frames between."""
    from dlord.formats.body.rotations import euler_to_matrix, full_rotation_order
    from dlord.models.output import prior_channels

    motion = read_bvh(XIA)
    j = motion.joint_names.index("RightForeArm")
    order = full_rotation_order(motion.skeleton.channels[j])
    t = np.arange(motion.n_frames, dtype=np.float64)
    triple = np.stack([10 + 0.5 * t, 87 + 2.5 * np.sin(t / 3), -20 + 0.3 * t], axis=-1)  # near the lock at 90
    dual = triple + [180.0, 0.0, 180.0]
    dual[:, 1] = 180.0 - triple[:, 1]
    jumping = np.where((t % 10 < 5)[:, None], triple, dual)  # the other triple of the same poses every 5 frames
    np.testing.assert_allclose(euler_to_matrix(jumping, order), euler_to_matrix(triple, order), atol=1e-9)
    motion.rotations[:, j] = jumping
    turn = lambda r: np.degrees(np.arccos(np.clip((np.einsum("tij,tij->t", r[1:], r[:-1]) - 1) / 2, -1, 1)))
    own = turn(euler_to_matrix(triple.astype(np.float32).astype(np.float64), order)).max()
    angles, _ = prior_channels(motion, 4 * motion.n_frames)
    assert turn(euler_to_matrix(angles[:, j], order)).max() < own  # a quarter of the content's step each frame
    np.testing.assert_allclose(angles[0], motion.rotations[0].astype(np.float32), atol=1e-9)  # frame 0: its own


def test_unwrapping_in_blocks_is_numpys_whole_clip():
    from dlord.models.output import _unwrap

    rng = np.random.default_rng(3)
    radians = np.cumsum(rng.normal(scale=2.5, size=(200, 4, 3)), axis=0)
    radians[100:120, 0, 0] = [np.pi, -np.pi] * 10  # steps of exactly 2 pi, and of pi (a tie)
    radians[130:, 1, 1] = radians[129, 1, 1] + np.pi
    expected = np.unwrap(radians, axis=0)
    for size in (1, 2, 7, 200):
        state, parts = None, []
        for start in range(0, len(radians), size):
            part, state = _unwrap(radians[start:start + size], state)
            parts.append(part)
        np.testing.assert_array_equal(np.concatenate(parts), expected)


def test_a_content_file_changed_since_it_was_read_is_refused(tmp_path):
    from dlord.formats.errors import FormatError
    from dlord.models.output import prior_channels

    copy = tmp_path / "clip.bvh"
    copy.write_bytes(XIA.read_bytes())
    motion = read_bvh(copy, channels=False)
    copy.write_bytes(RIG.read_bytes())
    with pytest.raises(FormatError, match="changed since it was read"):
        prior_channels(motion, 10)


@pytest.mark.parametrize("max_bytes", [64 << 20, 0])  # keeps the unwrapped clip; reads it again for each length
def test_the_prior_cache_gives_the_whole_clips_prior(max_bytes):
    from dlord.models.output import PriorCache

    full, light = read_bvh(XIA), read_bvh(XIA, channels=False)
    cache = PriorCache(max_bytes)
    for frames in (33, full.n_frames, 33, 200):
        angles, translations, _ = cache.prior(light, frames)
        expected = old_prior(full, frames)
        np.testing.assert_array_equal(angles, expected[0])
        np.testing.assert_array_equal(translations, expected[1])


def test_stylize_writes_the_same_file_with_the_channels_read_again(engine, tmp_path):
    from dlord.models.stylizer import Stylizer

    style = engine.prepare(read_bvh(FIXTURES.parent.parent / "examples" / "data" / "neutral_jump.bvh",
                                    channels=False))
    written = []
    for channels in (True, False):  # in memory (exact), or read again from the file when the output is written
        stylizer = Stylizer(engine)
        (out,), = stylizer.stylize([([style], None, engine.prepare(read_bvh(XIA, channels=channels)))])
        stylizer.write(out, str(tmp_path / f"{channels}.bvh"))
        written.append((tmp_path / f"{channels}.bvh").read_bytes())
    assert written[0] == written[1]


def test_feet_turned_in_frame_blocks_equal_one_block(monkeypatch):
    """A rig's foot pitch (`onto_body` turning the toes) a block of frames at a time, read once or twice (over 4
    blocks), in place or on a copy: the numbers of the whole clip at once."""
    body, _ = humanoid.canonical_body(read_bvh(XIA, channels=False))
    shape = humanoid.canonical_body(read_bvh(FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh",
                                             channels=False))[1].body_shape
    whole = humanoid.onto_body(body.positions, shape)
    assert humanoid.body_shape(whole)[humanoid.PITCH] == pytest.approx(shape[humanoid.PITCH], abs=1e-5)
    for size in (7, len(body.positions) // 3):
        with monkeypatch.context() as patch:
            small_blocks(patch, size)
            np.testing.assert_array_equal(humanoid.onto_body(body.positions, shape), whole)
            np.testing.assert_array_equal(humanoid.onto_body(body.positions.copy(), shape, in_place=True), whole)


def test_a_clip_turned_on_its_planted_foot_keeps_it_planted():
    """`_turned` with `pivots`: each step turns about the joint the body stands on, which stays where it is (a
    locked foot), where a turn about the root slid it by its distance from the root times the angle's step."""
    from dlord.models.stylizer import _turned

    frames = 50
    clip = np.zeros((frames, 3, 3), np.float32)  # root, a planted foot, a hand; x, y the floor, z up
    clip[:, 0] = np.stack([np.linspace(0, 1, frames), np.zeros(frames), np.ones(frames)], 1)
    clip[:, 1] = [0.5, 0.1, 0.0]
    clip[:, 2] = clip[:, 0] + [0.2, 0.3, 0.4]
    angles = np.linspace(0, np.radians(20), frames)
    on_root = _turned(clip, angles, 0, (0, 1))
    on_foot = _turned(clip, angles, 0, (0, 1), pivots=np.ones(frames - 1, np.int64))
    assert np.abs(on_foot[:, 1] - clip[:, 1]).max() < 1e-5  # planted
    assert np.abs(on_root[:, 1] - clip[:, 1]).max() > 0.02
    for out in (on_root, on_foot):  # each pose turned about its root by its frame's angle, heights kept
        offset = out[:, 2, :2] - out[:, 0, :2]
        np.testing.assert_allclose(np.arctan2(offset[:, 1], offset[:, 0]) - np.arctan2(0.3, 0.2), angles, atol=1e-5)
        np.testing.assert_array_equal(out[..., 2], clip[..., 2])
