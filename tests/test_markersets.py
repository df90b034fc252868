"""Lab marker sets (formats/body/markersets.py): canonical joint centres by rule from Plug-in Gait / Helen Hayes /
OpenSim markers, and stylized outputs that carry the content file's own markers."""
from __future__ import annotations

import itertools
import json
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.formats import FormatError
from dlord.formats.body.humanoid import CANONICAL_NAMES, fill_missing, map_joints, mapping_lines, mapping_summary
from dlord.formats.body.markersets import _SEGMENTS, attach_markers, place_markers
from dlord.models.engine import DEFAULT_MODEL, Engine
from dlord.models.stylizer import Stylizer
from dlord.cli.main import cli

from conftest import FIXTURES

OSIM = FIXTURES / "markers" / "osim_subject01_walk1.trc"
PIG = "c3d_marker_samples/BTKData/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"
needs_model = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="the default model file is not built "
                                 "(examples/train_default_model.sh)")


def joints(motion):
    """{canonical joint: [T, 3]} of a marker file by its lab rules."""
    mapping = map_joints(motion)
    assert mapping.convention == "lab markers"
    centres = mapping.markers.centres(motion.positions)
    return {name: centres[:, k] for k, name in enumerate(CANONICAL_NAMES)}


def marker(motion, name):
    return motion.positions[:, motion.joint_names.index(name)].astype(np.float64)


def check_body(motion, up: int, asis: tuple[str, str], knees_apart: float = 1.3):
    """Each joint where its rule puts it: the hip centres inside the pelvis (between and below the ASIS), a knee
    between its hip and ankle, plausible bones, the head above the shoulders, the knees at most `knees_apart` x
    the hips' width apart."""
    j = joints(motion)
    left, right = marker(motion, asis[0]), marker(motion, asis[1])
    width = np.linalg.norm(left - right, axis=-1)
    for side, own in (("left", left), ("right", right)):
        hip = j[f"{side}_hip"]
        assert np.all(np.linalg.norm(hip - own, axis=-1) < width)  # nearer its ASIS than the ASIS width
        assert np.all(np.linalg.norm(hip - j["pelvis"], axis=-1) < 0.7 * width)
        assert np.all(hip[:, up] < 0.5 * (left + right)[:, up])  # below the ASIS
        assert np.all(j[f"{side}_ankle"][:, up] < j[f"{side}_knee"][:, up])
        assert np.all(j[f"{side}_knee"][:, up] < hip[:, up])
        for a, b in (("hip", "knee"), ("knee", "ankle")):
            bone = np.median(np.linalg.norm(j[f"{side}_{a}"] - j[f"{side}_{b}"], axis=-1))
            assert 330 < bone < 500, (side, a, b, bone)  # mm: an adult's thigh / shank
        assert np.all(j["head"][:, up] > j[f"{side}_shoulder"][:, up])
    hips = np.median(np.linalg.norm(j["left_hip"] - j["right_hip"], axis=-1))
    assert 0.5 * np.median(width) < hips < np.median(width)  # hip centres closer than the ASIS
    knees = np.min(np.linalg.norm(j["left_knee"] - j["right_knee"], axis=-1))
    assert knees < knees_apart * hips  # a functional (SCoRE) knee slid under its hip, not out at the thigh markers
    return j


def test_opensim_walk_maps_by_lab_rules_and_reads_y_up():
    motion = formats.read(OSIM)
    assert motion.up_axis == "y"  # detected from the mapped body (the file does not say)
    check_body(motion, 1, ("L.ASIS", "R.ASIS"))
    lines = mapping_lines(mapping_summary(motion))
    assert "convention lab markers" in lines[0] and "up y" in lines[0] and "units mm" in lines[0]
    text = "\n".join(lines)
    assert "Harrington 2007" in text and "SCoRE" in text and "R.Acromium" in text


def test_plug_in_gait_walk_maps_by_lab_rules(shared_data):
    path = shared_data / PIG
    if not path.exists():
        pytest.skip(f"{path} is absent")
    motion = formats.read(path)
    j = check_body(motion, 2, ("LASI", "RASI"))
    knee = marker(motion, "LKNE")
    assert np.allclose(np.linalg.norm(j["left_knee"] - knee, axis=-1), 55, atol=0.5)  # the PiG offset, in mm
    assert "moved 55 mm medially" in "\n".join(mapping_lines(mapping_summary(motion)))


def test_markers_that_are_no_lab_set_or_no_whole_body_are_refused_in_one_line(fixtures):
    for path in (fixtures / "markers" / "pc_real.c3d", fixtures / "markers" / "pyomeca_markers.trc"):
        motion = formats.read(path, allow_truncated=True)
        with pytest.raises(FormatError) as caught:
            map_joints(motion)
        assert "\n" not in str(caught.value) and "--joint-map" in str(caught.value)
    assert "lab marker rules" in str(caught.value)  # pyomeca's arm: ASIS / PSIS only, no legs
    assert "lower-body" not in str(caught.value)


def test_a_lower_body_marker_set_is_said_to_be_one(fixtures):
    """A clinical gait lab's lower-body set (Plug-in Gait's 16 markers: pelvis and legs) was told to pass a joint map,
    which cannot give it the chest, head and arms the model reads; the line says why it does not map."""
    motion = formats.read(fixtures / "external" / "pyc3dtools_Walking01_head40.trc", allow_truncated=True)
    with pytest.raises(FormatError) as caught:
        map_joints(motion)
    message = str(caught.value)
    assert "\n" not in message and "no chest, head, left_shoulder" in message and "lower-body marker set" in message
    walk = formats.read(OSIM)
    with pytest.raises(FormatError) as caught:  # (a whole body but for its shoulders' markers is none)
        map_joints(walk.subset([name for name in walk.joint_names if "Acromium" not in name]))
    assert "no left_shoulder, right_shoulder" in str(caught.value) and "lower-body" not in str(caught.value)


def test_markers_ride_their_segments_on_the_content_clip():
    motion = formats.read(OSIM)
    body = np.stack(list(joints(motion).values()), axis=1)
    filled = fill_missing(body.astype(np.float32))  # spine / neck as a model reads them
    attachment = attach_markers(motion, filled, map_joints(motion).markers)
    error = np.linalg.norm(place_markers(attachment, filled) - motion.positions, axis=-1)
    assert np.median(error) < 10  # mm: skin markers move on their segments by a few mm



def test_a_marker_missing_in_every_frame_rides_no_segment_and_warns_nothing():
    """A lab file's marker with no sample (BTK's Gait.trc has 13) is on no segment; its spread was numpy's "Degrees
    of freedom <= 0" RuntimeWarning, printed on stderr by every `dlord stylize` of such a file."""
    motion = formats.read(OSIM)
    ghost = np.full((motion.n_frames, 1, 3), np.nan, np.float32)
    motion = formats.Motion(np.concatenate([motion.positions, ghost], axis=1), motion.joint_names + ["Ghost"], [],
                            fps=motion.fps, units=motion.units, up_axis=motion.up_axis)
    body = fill_missing(np.stack(list(joints(motion).values()), axis=1).astype(np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        attachment = attach_markers(motion, body, map_joints(motion).markers)
    assert attachment.segments[-1] == -1 and np.isnan(place_markers(attachment, body)[:, -1]).all()

def _rigid_pairs(attachment, content, output):
    """Per pair of markers on one segment that keep their distance in the content (30 mm or more apart, within 2%
    of it in 90% of the frames; a hand's markers on the forearm do not): the output's median distance / the
    content's."""
    ratios = []
    for segment in set(attachment.segments.tolist()) - {-1}:
        for a, b in itertools.combinations(np.flatnonzero(attachment.segments == segment), 2):
            before = np.linalg.norm(content.positions[:, a] - content.positions[:, b], axis=-1)
            typical = np.nanmedian(before)
            if typical > 30 and np.nanpercentile(np.abs(before / typical - 1), 90) < 0.02:
                after = np.nanmedian(np.linalg.norm(output.positions[:, a] - output.positions[:, b], axis=-1))
                ratios.append(after / typical)
    return np.array(ratios)


@needs_model
def test_stylized_opensim_walk_carries_its_markers(tmp_path):
    """The output holds the content's markers (names, rate, units), rigid where the segments are, and its joint
    centres re-read by the same rules are the stylized joints."""
    engine = Engine.load()
    content = formats.read(OSIM)
    clip = engine.prepare(content)
    stylizer = Stylizer(engine)
    out = stylizer.stylize([(["elderly"], None, clip)], seed=0)[0][0]
    stylizer.write(out, str(tmp_path / "out.trc"))
    back = formats.read(tmp_path / "out.trc")
    assert back.joint_names == content.joint_names and back.fps == content.fps and back.units == "mm"
    assert back.up_axis == "y"
    ratios = _rigid_pairs(clip.markers, content, back)
    assert len(ratios) > 20 and np.all(np.abs(ratios - 1) < 0.03)
    rules = map_joints(back).markers
    reread = rules.centres(back.positions)
    error = reread - out.positions
    at = CANONICAL_NAMES.index
    for side in ("left", "right"):  # a functional (SCoRE) knee or ankle of an output's legs, which bend as hinges,
        # is anywhere along the hinge's axis: the error across it
        hip, knee, ankle = (out.positions[:, at(f"{side}_{j}")].astype(np.float64) for j in ("hip", "knee", "ankle"))
        axis = np.cross(knee - hip, ankle - knee)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        for joint in (f"{side}_knee", f"{side}_ankle"):
            assert rules.rules[joint].kind == "score"
            e = error[:, at(joint)]
            error[:, at(joint)] = e - np.sum(e * axis, axis=-1, keepdims=True) * axis
    error = np.linalg.norm(error, axis=-1)[:, [k for k, n in enumerate(CANONICAL_NAMES) if n not in ("spine", "neck")]]
    assert error.mean() < 10 and error.mean(axis=0).max() < 25  # mm


@needs_model
def test_markers_on_a_body_of_other_proportions_are_a_scaled_copy_and_stay_above_the_floor(tmp_path):
    """On the generated body (--skeleton generated, `dlord sample`'s default) a foot's markers ride a foot of
    other length: they are the content's foot scaled with the bone, so the heel keeps its height over the floor
    (it kept the content's centimetres under a lower ankle, and stood at a fifth of its height, or under the
    floor)."""
    engine = Engine.load()
    content = formats.read(OSIM)
    clip = engine.prepare(content)
    stylizer = Stylizer(engine, skeleton="generated")
    out = stylizer.stylize([(["elderly"], None, clip)], seed=0)[0][0]
    _, back = stylizer.write(out, str(tmp_path / "out.trc"))
    up = "xyz".index(content.up_axis)
    centres, at = joints(content), CANONICAL_NAMES.index
    segments = list(_SEGMENTS)
    for side in ("left", "right"):
        foot = np.flatnonzero(clip.markers.segments == segments.index(f"{side}_foot"))
        assert len(foot) >= 3
        bone = [np.median(np.linalg.norm(centres[f"{side}_toe"] - centres[f"{side}_ankle"], axis=-1)),
                np.median(np.linalg.norm(out.positions[:, at(f"{side}_toe")] - out.positions[:, at(f"{side}_ankle")],
                                         axis=-1))]
        assert abs(bone[1] / bone[0] - 1) > 0.2  # (a foot of other length indeed)
        for a, b in itertools.combinations(foot, 2):  # the foot's shape, at the bone's scale
            before, after = (np.median(np.linalg.norm(m.positions[:, a] - m.positions[:, b], axis=-1))
                             for m in (content, back))
            assert after / before == pytest.approx(bone[1] / bone[0], rel=0.1), (back.joint_names[a],
                                                                                back.joint_names[b])
        for k in foot:  # each foot marker as high over the floor where it stands (5 % of frames) as the content's,
            # within the foot's scale
            before, after = (np.percentile(m.positions[:, k, up], 5) for m in (content, back))
            assert after > 0.5 * before > 0, back.joint_names[k]


@needs_model
def test_dlord_stylize_writes_the_content_markers(tmp_path, shared_data):
    path = shared_data / PIG
    if not path.exists():
        pytest.skip(f"{path} is absent")
    result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", str(path), "-o",
                                      str(tmp_path / "out.c3d"), "--json"],
                                catch_exceptions=False)
    assert result.exit_code == 0, result.output
    content, back = formats.read(path), formats.read(tmp_path / "out.c3d")
    assert back.joint_names == content.joint_names and back.fps == content.fps and back.units == content.units
    assert json.loads(result.stdout)[0]["joints"] == content.n_joints
    engine = Engine.load()
    ratios = _rigid_pairs(engine.prepare(content).markers, content, back)
    assert len(ratios) > 50 and np.all(np.abs(ratios - 1) < 0.03)
    # a body the same rules read again; its legs keep the generated directions from the content's hip centres (a
    # wider body's than the training one's), so they stand farther apart
    check_body(back, 2, ("LASI", "RASI"), knees_apart=1.4)


@needs_model
def test_the_frames_before_and_after_the_subject_is_seen_are_no_part_of_the_clip():
    """A lab trial that starts before its subject walks into the capture volume and ends after they leave it (BTK's
    Gait.c3d: 133 and 160 of its 487 frames with no marker) is the frames it sees: those of no position were held
    at the first and last pose, a standing still that made that walk a bow (restyled: 7.1 s over 2.4 m)."""
    engine = Engine.load()
    walk = formats.read(OSIM)
    empty = lambda n: np.full((n, walk.n_joints, 3), np.nan, np.float32)  # noqa: E731
    trial = formats.Motion(np.concatenate([empty(30), walk.positions, empty(20)]), walk.joint_names, walk.parents,
                           fps=walk.fps, units=walk.units, up_axis=walk.up_axis, source="trial.trc")
    clip, seen = engine.prepare(trial), engine.prepare(walk)
    assert clip.motion.n_frames == walk.n_frames
    np.testing.assert_array_equal(clip.normalized, seen.normalized)
    np.testing.assert_allclose(engine.encode([clip]).content, engine.encode([seen]).content, atol=1e-6)


@needs_model
def test_a_clip_labelled_in_another_space_than_its_body_is_written_in_its_bodys(tmp_path):
    """A file whose label says another up axis than its body stands along (a C3D's Y_SCREEN of +Z on a Y-up take,
    a plain CSV's y on a Z-up lab's), and no units, is restyled and written in the space its body was read in:
    the output is the one of the file labelled right (it was put 0.3-1.4 m off its start, labelled as the file,
    and its feet, in 'unknown' units taken as metres, were never locked)."""
    from dataclasses import replace

    engine = Engine.load()
    right = formats.read(OSIM)
    wrong = replace(right, up_axis="z", units="unknown")
    outs = []
    for k, content in enumerate((right, wrong)):
        clip = engine.prepare(content)
        stylizer = Stylizer(engine)
        out = stylizer.stylize([(["elderly"], None, clip)], seed=0)[0][0]
        outs.append(stylizer.write(out, str(tmp_path / f"out{k}.trc"))[1])
    assert (outs[1].up_axis, outs[1].units) == ("y", "mm")
    np.testing.assert_allclose(outs[1].positions, outs[0].positions, atol=0.01)


@needs_model
def test_a_marker_walk_travels_as_a_rig_s_walk_does(shared_data):
    """A lab marker walk goes somewhere (its pelvis centre, which is no marker, goes), so --duration content cuts
    the style's walk to its length at the style's tempo: a marker file's never travelled, and its steps were played
    faster (the Plug-in Gait walk restyled elderly: 11 left heel strikes in 3.15 s at 2 m/s, the content's 3)."""
    from dlord.models.stylizer import Placement

    path = shared_data / PIG
    if not path.exists():
        pytest.skip(f"{path} is absent")
    engine = Engine.load()
    walk = Placement.of(engine.prepare(formats.read(path)))
    assert walk.mapping.markers is not None and walk.travels(engine)


def test_two_subjects_in_one_file_map_the_first_one_s_body():
    """A Vicon trial of two people ('Anna:LASI', 'Bob:LASI') maps the first one's markers: the rules read every
    marker of a name and made one body of both (a chest between them; restyled, a head 2.9 m up)."""
    from dlord.formats import Motion

    one = formats.read(OSIM)
    other = one.positions + np.array([0.0, 0.0, 2000.0], np.float32)  # (Y-up: 2 m aside)
    two = Motion(np.concatenate([one.positions, other], axis=1), [f"Anna:{n}" for n in one.joint_names]
                 + [f"Bob:{n}" for n in one.joint_names], np.zeros(0, np.int64), one.fps, one.units, one.up_axis)
    rules = map_joints(two).markers
    assert all(two.joint_names[i].startswith("Anna:") for rule in rules.rules.values() for i in rule.markers)
    np.testing.assert_allclose(rules.centres(two.positions), map_joints(one).markers.centres(one.positions),
                               atol=1e-3)


@needs_model
def test_two_subjects_in_one_file_restyle_the_first_one_alone(tmp_path):
    """Restyled, a two-person trial's second subject rode the first one's segments 2 m aside (some of its markers
    under the floor): the output carries the first subject's markers, and the user is told which was read."""
    from dlord.formats import Motion

    one = formats.read(OSIM)
    other = one.positions + np.array([0.0, 0.0, 2000.0], np.float32)
    two = Motion(np.concatenate([one.positions, other], axis=1), [f"Anna:{n}" for n in one.joint_names]
                 + [f"Bob:{n}" for n in one.joint_names], np.zeros(0, np.int64), one.fps, one.units, one.up_axis)
    formats.write(two, tmp_path / "two.trc")
    result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", str(tmp_path / "two.trc"),
                                      "-o", str(tmp_path / "out.trc"), "--seed", "1"])
    assert result.exit_code == 0, result.output
    assert "2 subjects (Anna, Bob): Anna's markers are read" in result.stderr
    assert formats.read(tmp_path / "out.trc").joint_names == [f"Anna:{n}" for n in one.joint_names]
