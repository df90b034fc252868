"""The feet's pitch is a rig's convention (where it puts its ankle and toe joints), part of a body's shape:
outputs stand on the content rig's own feet, not on Bandai-Namco's 40 degrees (tiptoe on the CMU, LAFAN1 and
HumanIK rigs, the ankle ~7 cm above a grounded toe)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats import read
from dlord.formats.body.humanoid import (CANONICAL_NAMES, OFFSETS, PITCH, SHAPE_SIZE, body_shape, canonical_body,
                                         map_joints, median_shape, onto_body)

FIXTURES = Path(__file__).resolve().parent / "fixtures"
BANDAI = FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"  # feet at ~40 degrees
CMU = FIXTURES / "rigs" / "fairmotion_pfnn_hierarchy.bvh"  # ~11 degrees
LAFAN1 = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"  # ~24 degrees
FEET = [(CANONICAL_NAMES.index(f"{side}_ankle"), CANONICAL_NAMES.index(f"{side}_toe")) for side in ("left", "right")]
TOES = [toe for _, toe in FEET]


def foot_pitch(positions: np.ndarray) -> np.ndarray:
    """[T, 2] degrees below the horizontal of each foot's ankle -> toe (Z-up)."""
    bone = np.stack([positions[:, toe] - positions[:, ankle] for ankle, toe in FEET], axis=1).astype(np.float64)
    return np.degrees(np.arctan2(-bone[..., 2], np.hypot(bone[..., 0], bone[..., 1])))


def facing_pitch(positions: np.ndarray) -> np.ndarray:
    """[T, 2] degrees below the horizontal of each foot's ankle -> toe in the vertical plane the hips face: the
    angle onto_body turns feet by."""
    across = positions[:, CANONICAL_NAMES.index("left_hip")] - positions[:, CANONICAL_NAMES.index("right_hip")]
    forward = np.stack([across[:, 1], -across[:, 0], np.zeros(len(across))], axis=-1)
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    bone = toe_bones(positions).astype(np.float64)
    return np.degrees(np.arctan2(-bone[..., 2], np.sum(bone * forward[:, None], axis=-1)))


def hips_left(positions: np.ndarray) -> np.ndarray:
    """[T, 3] the horizontal unit axis across the hips, to the left: the axis onto_body turns feet about."""
    across = positions[:, CANONICAL_NAMES.index("left_hip")] - positions[:, CANONICAL_NAMES.index("right_hip")]
    across[:, 2] = 0
    return across / np.linalg.norm(across, axis=-1, keepdims=True)


def toe_bones(positions: np.ndarray) -> np.ndarray:
    """[T, 2, 3] each foot's ankle -> toe."""
    return np.stack([positions[:, toe] - positions[:, ankle] for ankle, toe in FEET], axis=1)


@pytest.fixture(scope="module")
def bandai():
    return canonical_body(read(BANDAI))[0].positions


@pytest.fixture(scope="module")
def cmu_shape():
    return canonical_body(read(CMU))[1].body_shape


def test_a_foot_placed_on_a_flatter_rig_takes_that_rigs_pitch(bandai, cmu_shape):
    """Every frame's feet turn about each ankle by the rig's pitch less the clip's, about the horizontal axis
    across the hips (their pitch in the plane the hips face changes by that angle, their reach across the hips
    not at all), so that the feet stand at the rig's pitch; their bones keep the length the rig's shape gives
    them and no other joint moves."""
    own = body_shape(bandai)
    assert np.degrees(own[PITCH]) > 35 and np.degrees(cmu_shape[PITCH]) < 15
    placed = onto_body(bandai, cmu_shape)
    assert body_shape(placed)[PITCH] == pytest.approx(cmu_shape[PITCH], abs=1e-5)
    np.testing.assert_allclose(facing_pitch(placed) - facing_pitch(bandai),
                               np.degrees(cmu_shape[PITCH] - own[PITCH]), atol=1e-3)
    level = onto_body(bandai, np.r_[cmu_shape[:PITCH], np.nan])  # the same body with no pitch to stand on
    others = [j for j in range(len(CANONICAL_NAMES)) if j not in TOES]
    np.testing.assert_array_equal(placed[:, others], level[:, others])
    np.testing.assert_allclose(np.linalg.norm(toe_bones(placed), axis=-1), np.linalg.norm(toe_bones(level), axis=-1),
                               atol=1e-6)
    unit = lambda p: toe_bones(p) / np.linalg.norm(toe_bones(p), axis=-1, keepdims=True)
    across = lambda p: np.sum(unit(p) * hips_left(p)[:, None], axis=-1)
    np.testing.assert_allclose(across(placed), across(bandai), atol=1e-5)  # turned about the hips' axis


def test_a_foot_pointing_down_turns_with_the_body_and_does_not_flick(bandai, cmu_shape):
    """A foot near straight down (toe-off, a kick) has no steady heading of its own: turned about the axis across
    it, a 2-degree wobble about the vertical swung the toe round a cone of the turn (the built-in model's outputs
    written on the CMU rig: feet turning up to 127 degrees in a frame). Turned about the axis across the hips, it
    turns like a flat one and moves about as fast as it did; read back onto its own body it is as it was."""
    clip = np.concatenate([bandai] * 5)
    frames = np.arange(60, 84)  # (under a fifth of the frames: the feet still stand at the clip's pitch)
    ankle, toe = (CANONICAL_NAMES.index(n) for n in ("left_ankle", "left_toe"))
    wobble, tilt = np.linspace(0, 4 * np.pi, len(frames)), np.radians(2)
    clip[frames, toe] = clip[frames, ankle] + 0.15 * np.stack(
        [np.sin(tilt) * np.cos(wobble), np.sin(tilt) * np.sin(wobble), -np.full(len(frames), np.cos(tilt))], -1)
    placed = onto_body(clip, cmu_shape)
    unit = lambda p: (lambda d: d / np.linalg.norm(d, axis=-1, keepdims=True))(p[frames, toe] - p[frames, ankle])
    speed = lambda d: np.degrees(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=-1), -1, 1)))
    assert speed(unit(placed)).max() < 1.5 * speed(unit(clip)).max() < 2.0  # (the hips turn a little; by heading: 15x)
    turn = np.degrees(cmu_shape[PITCH] - body_shape(clip)[PITCH])
    np.testing.assert_allclose(facing_pitch(placed)[frames, 0] - facing_pitch(clip)[frames, 0], turn, atol=1e-3)
    back = onto_body(placed, body_shape(clip))  # turns add: read back onto its own body, the clip's feet again
    np.testing.assert_allclose(unit(back), unit(clip), atol=1e-5)


def test_a_clips_pitch_is_where_its_feet_stand_not_their_swing(bandai):
    """A foot's pitch over all frames is half its swing, which is motion; the shape's is where the feet stand
    still (the densest fifth of each foot's frames): a standing take followed by twice as many frames of swing
    (the toes 5-45 degrees further down) keeps it, where the time median moves by over 10 degrees."""
    own = body_shape(bandai)
    turns = np.radians(np.linspace(5, 45, 2 * len(bandai)))
    frames = np.resize(np.arange(len(bandai)), len(turns))
    swing = onto_body(bandai[frames], own + turns[:, None] * (np.arange(SHAPE_SIZE) == PITCH),
                      lengths=[1] * len(turns))  # (one-frame clips, each turned its own way)
    walk = np.concatenate([bandai, swing])
    assert body_shape(walk)[PITCH] == pytest.approx(own[PITCH], abs=np.radians(0.5))
    assert np.median(foot_pitch(walk)) > np.degrees(own[PITCH]) + 10


def test_placed_on_one_rig_then_another_is_placed_on_the_other(bandai, cmu_shape):
    """onto_body(onto_body(x, rig), s) = onto_body(x, s) holds for the feet: an output written on a flat-footed rig
    reads back onto the training body with the pitch it was generated with."""
    lafan1 = canonical_body(read(LAFAN1))[1].body_shape
    for first, then in ((cmu_shape, lafan1), (lafan1, cmu_shape), (cmu_shape, body_shape(bandai))):
        twice = onto_body(onto_body(bandai, first), then)
        assert np.abs(twice - onto_body(bandai, then)).max() < 1e-5  # leg lengths
    np.testing.assert_allclose(foot_pitch(onto_body(onto_body(bandai, cmu_shape), body_shape(bandai))),
                               foot_pitch(bandai), atol=1e-3)


def test_no_pitch_leaves_the_feet_pointing_as_they_were(bandai, cmu_shape):
    """No turn for a rig without toes (its guessed toes tell no pitch: NaN), an older dlord's 24-value shape
    (the shipped bundle's training body) or an identity model's reading (keep_sizes)."""
    motion = read(CMU)
    mapping = map_joints(motion)
    toeless = replace(mapping, indices={c: i for c, i in mapping.indices.items() if not c.endswith("_toe")})
    no_toes = canonical_body(motion, toeless)[1].body_shape
    assert np.isnan(no_toes[PITCH]) and np.isfinite(np.delete(no_toes, PITCH)).all()
    direction = lambda p: toe_bones(p) / np.linalg.norm(toe_bones(p), axis=-1, keepdims=True)
    for shape in (no_toes, cmu_shape[:PITCH]):
        np.testing.assert_allclose(direction(onto_body(bandai, shape)), direction(bandai), atol=1e-6)
    np.testing.assert_array_equal(onto_body(bandai, cmu_shape[:PITCH]), onto_body(bandai, np.r_[cmu_shape[:PITCH],
                                                                                                 np.nan]))
    kept = onto_body(bandai, cmu_shape, keep_sizes=True)
    np.testing.assert_array_equal(kept[:, TOES], bandai[:, TOES])
    with pytest.raises(ValueError, match="25 values"):
        onto_body(bandai, cmu_shape[:20])


def test_clips_end_to_end_mix_older_and_newer_shapes(bandai, cmu_shape):
    """Clips laid end to end (`lengths`) each take their own shape's pitch, one of no pitch keeping its feet."""
    shapes = np.stack([cmu_shape, np.r_[cmu_shape[:PITCH], np.nan]])
    together = onto_body(np.concatenate([bandai, bandai[::2]]), shapes, lengths=[len(bandai), len(bandai[::2])])
    np.testing.assert_array_equal(together[:len(bandai)], onto_body(bandai, shapes[0]))
    np.testing.assert_array_equal(together[len(bandai):], onto_body(bandai[::2], cmu_shape[:PITCH]))


def test_a_training_body_takes_the_median_pitch_of_the_clips_with_toes():
    shapes = np.tile(np.arange(SHAPE_SIZE, dtype=np.float64), (4, 1))
    shapes[:, PITCH] = [0.2, 0.7, np.nan, 0.6]
    shapes[:, 0] = [1, 2, 3, 10]
    body = median_shape(shapes)
    assert body[PITCH] == pytest.approx(0.6) and body[0] == 2.5
    np.testing.assert_array_equal(body[OFFSETS], shapes[0, OFFSETS])
    assert np.isnan(median_shape(shapes[2:3])[PITCH])


def test_an_engine_reads_inputs_onto_its_training_bodys_pitch():
    """A bundle whose training body has a pitch (the shipped one's: its train clips' 39.6 degrees) reads every
    rig's feet at it; an older bundle's 24 values (no pitch) leave an input's feet as they are."""
    from dlord.models.engine import DEFAULT_MODEL, Engine

    if not DEFAULT_MODEL.exists():
        pytest.skip("the default model file is not built")
    engine = Engine.load()
    clip = canonical_body(read(CMU))[0].positions
    training = engine.bundle.norm["body_shape"][PITCH]
    assert np.degrees(training) == pytest.approx(39.58, abs=0.01)
    assert body_shape(engine.onto_training_body(clip))[PITCH] == pytest.approx(training, abs=1e-5)
    engine.bundle.norm["body_shape"] = engine.bundle.norm["body_shape"][:PITCH]
    np.testing.assert_allclose(foot_pitch(engine.onto_training_body(clip)), foot_pitch(clip), atol=1e-4)


def test_a_rig_without_toes_is_read_with_its_guessed_toes_as_they_are():
    """A rig without toes (MotionBuilder's mocapbank rig has none) gets toes guessed where the training takes have
    theirs; a training body's pitch does not turn them (they read 43 degrees, the training body 40: turned, the
    mocapbank row's style fell 0.04 and its content 0.04 by the 1D-conv judge, bench_rigs)."""
    from dlord.models.engine import DEFAULT_MODEL, Engine

    if not DEFAULT_MODEL.exists():
        pytest.skip("the default model file is not built")
    motion = read(CMU)
    toes = {i for c, i in map_joints(motion).indices.items() if c.endswith("_toe")}
    below = [j for j in range(motion.n_joints) if j in toes or any(
        p in toes for p in _ancestors(motion.parents, j))]
    toeless = motion.subset([n for j, n in enumerate(motion.joint_names) if j not in below])
    plain, pitched = Engine.load(), Engine.load()
    plain.bundle.norm["body_shape"] = plain.bundle.norm["body_shape"][:PITCH]  # an older bundle: no pitch
    pitched.bundle.norm["body_shape"] = [*plain.bundle.norm["body_shape"], np.radians(30.0)]
    assert np.isnan(pitched.prepare(toeless).frame.body_shape[PITCH])
    np.testing.assert_array_equal(pitched.prepare(toeless).normalized, plain.prepare(toeless).normalized)
    assert not np.array_equal(pitched.prepare(motion).normalized, plain.prepare(motion).normalized)  # (toes: turned)


def _ancestors(parents: np.ndarray, joint: int) -> list[int]:
    chain = []
    while parents[joint] >= 0:
        joint = int(parents[joint])
        chain.append(joint)
    return chain


def planted_pitch(path: Path) -> float:
    """Degrees: the feet's median pitch over the frames whose ankle is in its lowest fifth (standing on the floor)."""
    p = canonical_body(read(path))[0].positions
    pitch = foot_pitch(p)
    return float(np.mean([np.median(pitch[p[:, ankle, 2] <= np.percentile(p[:, ankle, 2], 20), k])
                          for k, (ankle, _) in enumerate(FEET)]))


def test_stylize_writes_the_content_rigs_own_foot_pitch(tmp_path):
    """The built-in model on the LAFAN1 rig (24 degrees): the output's planted feet stand near that rig's pitch
    (27 degrees, the model's own stance a little steeper than its training clips'; 41 before, on tiptoe)."""
    from dlord.models.engine import DEFAULT_MODEL

    if not DEFAULT_MODEL.exists():
        pytest.skip("the default model file is not built")
    out = tmp_path / "elderly.bvh"
    result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", str(LAFAN1), "-o", str(out)],
                                catch_exceptions=False)
    assert result.exit_code == 0, result.output
    content, written = planted_pitch(LAFAN1), planted_pitch(out)
    assert 20 < content < 28 and abs(written - content) < 6, (content, written)


def test_a_training_body_of_another_size_is_refused_in_one_line():
    """A bundle whose training body has neither 24 (an older dlord) nor 25 values is no model this dlord reads: one
    line naming it at load, not a traceback at the first clip."""
    from dlord.formats.errors import FormatError
    from dlord.models.bundle import load_bundle
    from dlord.models.engine import DEFAULT_MODEL, Engine

    if not DEFAULT_MODEL.exists():
        pytest.skip("the default model file is not built")
    bundle = load_bundle(DEFAULT_MODEL)
    bundle.norm["body_shape"] = [*bundle.norm["body_shape"], 0.1]
    with pytest.raises(FormatError, match="training body has 26 values.*newer dlord"):
        Engine(bundle, path=DEFAULT_MODEL)
