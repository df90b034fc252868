"""BVH reader/writer and the rotation maths: agreement with bvhio, every Euler order, bad input, round trips."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import bvhio
import numpy as np
import pytest

from dlord import formats
from dlord.formats.body.rotations import local_rotation_matrices
from dlord.formats.files import bvh_writer
from dlord.formats.files.bvh import read_bvh, write_bvh
from dlord.formats.errors import FormatError, FormatWarning
from dlord.formats.motion import BvhSkeleton, Motion
from dlord.formats.body.rotations import EULER_ORDERS, axis_angle, euler_to_matrix, matrix_to_euler
from dlord.formats.body.geometry import bone_lengths
from dlord.formats.body.skeleton import forward_kinematics, longest_chain

BVH_FIXTURES = Path(__file__).resolve().parent / "fixtures" / "bvh"
FIXTURE_FILES = sorted(BVH_FIXTURES.glob("*.bvh"))
XIA_FIXTURE = BVH_FIXTURES / "neutral_18_000.bvh"
BANDAI_FIXTURE = BVH_FIXTURES / "dataset-2_raise-up-left-hand_active_003.bvh"


def bvhio_positions(path: Path) -> tuple[list[str], np.ndarray]:
    """World positions [T, J, 3] of every joint (bvhio has no End Site joints) for every frame, via bvhio."""
    root = bvhio.readAsHierarchy(str(path))
    joints = [joint for joint, _, _ in root.layout()]
    n_frames = root.getKeyframeRange()[1] + 1
    frames = []
    for frame in range(n_frames):
        root.loadPose(frame)
        frames.append([tuple(joint.PositionWorld) for joint in joints])
    return [joint.Name for joint in joints], np.array(frames, dtype=np.float64)


def assert_matches_bvhio(path: Path) -> None:
    motion = read_bvh(path)
    names, expected = bvhio_positions(path)
    assert motion.joint_names == names
    assert motion.positions.shape == expected.shape
    error = np.abs(motion.positions - expected).max() / motion.meta["height"]
    assert error < 1e-4, f"{path.name}: max error {error:.2e} of the skeleton height"


def frame_lines(text: str) -> tuple[int, list[str]]:
    """(index of the first frame line, all lines) of a BVH text."""
    lines = text.split("\n")
    return next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1, lines


# ------------------------------------------------------------------------------------------ rotation maths

def explicit_axis_matrix(axis: str, degrees: float) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def explicit_euler(angles: np.ndarray, order: str) -> np.ndarray:
    result = np.eye(3)
    for axis, angle in zip(order, angles):
        result = result @ explicit_axis_matrix(axis, angle)
    return result


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_to_matrix_composes_left_to_right(order):
    angles = np.random.default_rng(1).uniform(-180, 180, (20, 3))
    expected = np.stack([explicit_euler(a, order) for a in angles])
    np.testing.assert_allclose(euler_to_matrix(angles, order), expected, atol=1e-12)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_inverts_including_gimbal_lock(order):
    rng = np.random.default_rng(2)
    angles = rng.uniform(-180, 180, (200, 3))
    angles[:, 1] = rng.uniform(-89.9, 89.9, 200)
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(angles, order), order), angles, atol=1e-9)
    locked = angles.copy()
    locked[:100, 1], locked[100:, 1] = 90.0, -90.0
    matrices = euler_to_matrix(locked, order)
    np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(matrices, order), order), matrices, atol=1e-9)


def geodesic_degrees(matrices: np.ndarray) -> np.ndarray:
    """[T - 1]: the angle each frame's rotation [T, 3, 3] turns from the frame before."""
    cosine = (np.einsum("tab,tab->t", matrices[1:], matrices[:-1]) - 1) / 2
    return np.degrees(np.arccos(np.clip(cosine, -1, 1)))


def through_gimbal_lock(order: str) -> list[np.ndarray]:
    """Rotation paths [49, 3, 3] of `order` through its gimbal lock (middle angle +-90 exactly at frame 24) and
    near it: the middle angle crossing +90 and -90 with the other two turning, held at +90 while the first and
    third turn together, peaking 1 degree short of 90, and geodesics (one axis, a constant speed) through a
    locked rotation about random axes."""
    t = np.arange(49.0)
    i, j = "XYZ".index(order[0]), "XYZ".index(order[1])
    cyclic = 1.0 if (j - i) % 3 == 1 else -1.0  # at +90 the first and third add for XYZ, YZX, ZXY
    held = 90.0 - 2.5 * np.maximum(np.abs(t - 24) - 4, 0)
    paths = [np.stack([-40 + 1.5 * t, 90 + 2.5 * (t - 24), 70 - t], 1),
             np.stack([120 - 2 * t, -90 - 2.5 * (t - 24), -30 + 0.5 * t], 1),
             np.stack([10 + 2 * t, held, -50 + 2 * cyclic * t], 1),
             np.stack([25 + t, 89 - 0.02 * (t - 24) ** 2, 5 + cyclic * t], 1)]
    out = [euler_to_matrix(p, order) for p in paths]
    rng = np.random.default_rng(7)
    for _ in range(6):
        locked = euler_to_matrix(np.array([rng.uniform(-180, 180), rng.choice([-90.0, 90.0]),
                                           rng.uniform(-180, 180)]), order)
        axis = rng.normal(size=3)
        out.append(locked @ axis_angle(axis / np.linalg.norm(axis), np.radians(3.0) * (t - 24)))
    return out


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_written_euler_channels_step_with_the_rotation_through_gimbal_lock(tmp_path, order):
    """A rotation passing through (or near) its Euler order's gimbal lock, written from matrices: the channels
    give back the rotations, and no channel steps more than twice as far as the rotation turns (the middle angle
    taken past 90 and back rather than flipped to the other solution; at the lock the first and third angles share
    the turn, neither jumps to carry it all)."""
    skeleton = BvhSkeleton(names=["joint"], parents=np.array([-1]), offsets=np.zeros((1, 3)),
                           channels=[[f"{axis}rotation" for axis in order]], end_sites=[np.array([0.0, 1.0, 0.0])])
    for k, matrices in enumerate(through_gimbal_lock(order)):
        motion = Motion(np.zeros((len(matrices), 1, 3)), ["joint"], np.array([-1]), 30.0, skeleton=skeleton,
                        rotations=matrices[:, None])
        write_bvh(motion, tmp_path / f"{k}.bvh", precision=12)
        angles = read_bvh(tmp_path / f"{k}.bvh").rotations[:, 0].astype(np.float64)
        np.testing.assert_allclose(euler_to_matrix(angles, order), matrices, atol=1e-9)
        steps = np.abs(np.diff(angles, axis=0)).max(1)
        assert np.all(steps <= 2 * geodesic_degrees(matrices) + 1e-6), (k, (steps / geodesic_degrees(matrices)).max())


def test_forward_kinematics_and_bone_lengths_on_a_known_chain():
    parents = np.array([-1, 0, 1])
    offsets = np.array([[1.0, 2.0, 3.0], [0.0, 2.0, 0.0], [0.0, 1.0, 0.0]])
    rotations = np.stack([euler_to_matrix(np.array([[90.0, 0, 0], [0, 0, 0], [0, 0, 0]]), "ZYX"),
                          euler_to_matrix(np.array([[0.0, 0, 0], [90.0, 0, 0], [0, 0, 0]]), "ZYX")])
    positions, world = forward_kinematics(parents, offsets, rotations)
    # frame 0: the root turns 90 degrees about z, so the +y bones point along -x
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [-1, 2, 3], [-2, 2, 3]], atol=1e-12)
    # frame 1: only the middle joint turns, so just the last bone points along -x
    np.testing.assert_allclose(positions[1], [[1, 2, 3], [1, 4, 3], [0, 4, 3]], atol=1e-12)
    np.testing.assert_allclose(world[1, 2], euler_to_matrix(np.array([90.0, 0, 0]), "ZYX"), atol=1e-12)
    np.testing.assert_allclose(bone_lengths(positions, parents), [[0, 2, 1], [0, 2, 1]], atol=1e-12)
    with pytest.raises(ValueError, match="precede"):
        forward_kinematics(np.array([1, -1]), offsets[:2], rotations[:, :2])


def test_longest_chain_spans_two_branches():
    # a root with a 3+4 branch and a 10 branch: the longest path is 7 + 10 through the root
    parents = np.array([-1, 0, 1, 0])
    assert longest_chain(parents, np.array([0.0, 3.0, 4.0, 10.0])) == pytest.approx(17.0)


# ------------------------------------------------------------------------------------------ reading real files

@pytest.mark.parametrize("path", FIXTURE_FILES, ids=lambda p: p.name)
def test_positions_match_bvhio_on_fixtures(path):
    assert_matches_bvhio(path)


def test_positions_match_bvhio_on_shared_data(shared_data):
    bandai = shared_data / "bandai_namco"
    files = sorted((shared_data / "xia_subset").glob("*.bvh"))
    for k in (1, 2):  # 10 clips spread over each Bandai-Namco dataset (bvhio's parser is the slow part)
        clips = sorted((bandai / f"Bandai-Namco-Research-Motiondataset-{k}" / "data").glob("*.bvh"))
        files += clips[:: max(1, len(clips) // 10)][:10]
    assert len(files) >= 60
    for path in files:
        assert_matches_bvhio(path)


def test_xia_skeleton_channels_and_units():
    motion = read_bvh(XIA_FIXTURE)
    skeleton = motion.skeleton
    assert motion.n_joints == len(skeleton.names) == 31
    assert skeleton.channels[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    assert all(c == ["Zrotation", "Yrotation", "Xrotation"] for c in skeleton.channels[1:])
    assert motion.fps == pytest.approx(1 / 0.008333)
    assert motion.up_axis == "y"
    assert motion.units == motion.meta["units_guessed"] == "xia"  # CMU/Xia units: a leg ~ 14.8 units
    start, lines = frame_lines(XIA_FIXTURE.read_text())
    first = np.array(lines[start].split(), dtype=float)
    np.testing.assert_allclose(motion.translations[0, 0], first[:3])
    np.testing.assert_allclose(motion.translations[0, 1:], skeleton.offsets[1:])
    np.testing.assert_allclose(motion.rotations[0, 0], first[3:6])  # in channel order: z, y, x
    np.testing.assert_allclose(motion.rotations[0, 1], first[6:9])


def test_bandai_every_joint_has_six_channels_and_cm():
    motion = read_bvh(BANDAI_FIXTURE)
    assert all(c == ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
               for c in motion.skeleton.channels)
    assert motion.units == "cm" and 150 < motion.meta["height"] < 250
    assert motion.fps == pytest.approx(30, rel=1e-5)
    start, lines = frame_lines(BANDAI_FIXTURE.read_text())
    first = np.array(lines[start].split(), dtype=float).reshape(22, 6)
    np.testing.assert_allclose(motion.translations[0], first[:, :3])
    np.testing.assert_allclose(motion.rotations[0], first[:, 3:])


def test_units_argument_overrides_the_guess():
    motion = read_bvh(XIA_FIXTURE, units="in")
    assert motion.units == "in" and "units_guessed" not in motion.meta


def test_end_sites_become_extra_joints():
    plain, motion = read_bvh(XIA_FIXTURE), read_bvh(XIA_FIXTURE, end_sites=True)
    owners = [j for j, site in enumerate(motion.skeleton.end_sites) if site is not None]
    assert len(owners) == XIA_FIXTURE.read_text().count("End Site") == 7
    assert motion.n_joints == plain.n_joints + len(owners)
    assert motion.joint_names[plain.n_joints:] == [f"{plain.joint_names[j]}_End" for j in owners]
    assert list(motion.parents[plain.n_joints:]) == owners
    np.testing.assert_array_equal(motion.positions[:, :plain.n_joints], plain.positions)
    # each End Site stays at its offset's distance from its parent in every frame
    site_lengths = bone_lengths(motion.positions, motion.parents)[:, plain.n_joints:]
    expected = [np.linalg.norm(motion.skeleton.end_sites[j]) for j in owners]
    np.testing.assert_allclose(site_lengths, np.broadcast_to(expected, site_lengths.shape), atol=1e-4)


def test_crlf_tabs_and_trailing_spaces_parse_identically(tmp_path):
    text = BANDAI_FIXTURE.read_text()
    messy = tmp_path / "messy.bvh"
    messy.write_bytes("\r\n".join("\t" + line.replace(" ", " \t ") + "  " for line in text.split("\n"))
                      .encode())
    np.testing.assert_array_equal(read_bvh(messy).positions, read_bvh(BANDAI_FIXTURE).positions)


# ------------------------------------------------------------------------------------------ synthetic files

CHAIN_TEMPLATE = """HIERARCHY
ROOT Root
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {root}
  JOINT Mid
  {{
    OFFSET 1.5 2.0 -0.5
    CHANNELS {mid}
    JOINT Tip
    {{
      OFFSET 0.3 1.1 0.7
      CHANNELS {tip}
      End Site
      {{
        OFFSET 0 1 0
      }}
    }}
  }}
}}
MOTION
Frames: {frames}
Frame Time: 0.04
{data}
"""


def rotation_channels(order: str) -> str:
    return " ".join(f"{axis}rotation" for axis in order)


def write_chain(path: Path, root: str, mid: str, tip: str, values: np.ndarray) -> Path:
    data = "\n".join(" ".join(f"{v:.9f}" for v in row) for row in values)
    path.write_text(CHAIN_TEMPLATE.format(root=root, mid=mid, tip=tip, frames=len(values), data=data))
    return path


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_every_rotation_order_against_explicit_matrices_and_bvhio(tmp_path, order):
    tip_order = order[2] + order[:2]  # a second order in the same file
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-10, 10, (6, 3)), rng.uniform(-180, 180, (6, 9))], axis=1)
    path = write_chain(tmp_path / f"{order}.bvh", rotation_channels(order), f"3 {rotation_channels(order)}",
                       f"3 {rotation_channels(tip_order)}", values)
    motion = read_bvh(path, end_sites=True)
    for frame, row in enumerate(values):
        root_rot = explicit_euler(row[3:6], order)
        mid_rot = root_rot @ explicit_euler(row[6:9], order)
        tip_rot = mid_rot @ explicit_euler(row[9:12], tip_order)
        root = row[:3]
        mid = root + root_rot @ [1.5, 2.0, -0.5]
        tip = mid + mid_rot @ [0.3, 1.1, 0.7]
        end = tip + tip_rot @ [0, 1, 0]
        np.testing.assert_allclose(motion.positions[frame], [root, mid, tip, end], atol=1e-5)
    np.testing.assert_allclose(motion.positions[:, :3], bvhio_positions(path)[1], atol=1e-4)


def test_position_channels_on_a_non_root_joint(tmp_path):
    rng = np.random.default_rng(4)
    n = 5
    values = np.concatenate([rng.uniform(-10, 10, (n, 3)), rng.uniform(-90, 90, (n, 3)),  # root
                             rng.uniform(-5, 5, (n, 3)), rng.uniform(-90, 90, (n, 3)),  # Mid: position + ZXY
                             rng.uniform(-5, 5, (n, 1))], axis=1)  # Tip: Yposition only, no rotation
    path = write_chain(tmp_path / "moving.bvh", "Zrotation Yrotation Xrotation",
                       "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation", "1 Yposition", values)
    motion = read_bvh(path)
    np.testing.assert_allclose(motion.translations[:, 1], values[:, 6:9], atol=1e-8)
    np.testing.assert_allclose(motion.translations[:, 2], np.c_[np.full(n, 0.3), values[:, 12], np.full(n, 0.7)],
                               atol=1e-8)
    for frame, row in enumerate(values):
        root_rot = explicit_euler(row[3:6], "ZYX")
        mid = row[:3] + root_rot @ row[6:9]
        tip = mid + root_rot @ explicit_euler(row[9:12], "ZXY") @ [0.3, row[12], 0.7]
        np.testing.assert_allclose(motion.positions[frame], [row[:3], mid, tip], atol=1e-5)
    np.testing.assert_allclose(motion.positions, bvhio_positions(path)[1], atol=1e-4)


# ------------------------------------------------------------------------------------------ bad input

def _replace_value(text: str, frame: int, column: int, new: str) -> tuple[str, int]:
    start, lines = frame_lines(text)
    row = lines[start + frame].split()
    row[column] = new
    lines[start + frame] = " ".join(row)
    return "\n".join(lines), start + frame + 1


def _drop_value(text: str, frame: int) -> tuple[str, int]:
    start, lines = frame_lines(text)
    lines[start + frame] = " ".join(lines[start + frame].split()[:-1])
    return "\n".join(lines), start + frame + 1


def _bad_corpus() -> dict[str, tuple[bytes, str]]:
    """name -> (file bytes, a regex the FormatError reason must match)."""
    text = XIA_FIXTURE.read_text()
    start, lines = frame_lines(text)
    motion_at = text.index("MOTION")
    nan_text, nan_line = _replace_value(text, 3, 10, "nan")
    inf_text, inf_line = _replace_value(text, 5, 0, "-inf")
    word_text, word_line = _replace_value(text, 7, 20, "abc")
    narrow_text, narrow_line = _drop_value(text, 10)
    rng = np.random.default_rng(5)
    return {
        "empty": (b"", r"empty file"),
        "blank": (b" \n\r\n\t\n", r"empty file"),
        "garbage_bytes": (rng.integers(0, 256, 4000, dtype=np.uint8).tobytes(), r"not UTF-8"),
        "garbage_text": (b"PK\x03\x04 this is no bvh\n" * 50, r"does not start with HIERARCHY"),
        "non_utf8": (text.replace("LeftUpLeg", "Links\xfcH\xfcfte").encode("latin-1"), r"not UTF-8.*0xfc"),
        "truncated_hierarchy": (text[: motion_at // 2].encode(), r"ends inside the hierarchy.*truncated"),
        "missing_motion": (text[:motion_at].encode(), r"no MOTION section"),
        "ends_after_motion": (text[: motion_at + 7].encode(), r"no 'Frames:' line after MOTION"),
        "missing_frames": (text.replace("Frames: 79\n", "").encode(), r"expected 'Frames: N'"),
        "missing_frame_time": (text.replace("Frame Time: 0.008333\n", "").encode(), r"expected 'Frame Time"),
        "zero_frame_time": (text.replace("Frame Time: 0.008333", "Frame Time: 0").encode(), r"positive"),
        "negative_frame_time": (text.replace("Frame Time: 0.008333", "Frame Time: -0.01").encode(), r"positive"),
        "zero_frames": (("\n".join(lines[:start]).replace("Frames: 79", "Frames: 0") + "\n").encode(),
                        r"0 frames"),
        "truncated_mid_frame": (text[: len(text) - len(text) // 3].encode(),
                                r"frame data ends inside frame \d+ .*Frames: says 79: truncated"),
        "truncated_at_line": (("\n".join(lines[: start + 40]) + "\n").encode(),
                              r"only 40 frames found, Frames: says 79"),
        "nan": (nan_text.encode(), rf"nan value on line {nan_line} "),
        "inf": (inf_text.encode(), rf"-inf value on line {inf_line} "),
        "non_numeric": (word_text.encode(), rf"non-numeric value 'abc' on line {word_line}$"),
        "wrong_width": (narrow_text.encode(), rf"line {narrow_line} has 95 values, expected 96"),
        "unknown_channel": (text.replace("Zrotation Yrotation Xrotation", "Zrotation Yrotation Xscale", 1).encode(),
                            r"unknown channel 'Xscale'"),
        "bad_offset": (text.replace("OFFSET 1.363060", "OFFSET 1.3x", 1).encode(), r"OFFSET .* not a number"),
    }


@pytest.fixture(scope="module")
def bad_results(tmp_path_factory) -> dict[str, dict]:
    """Read every bad file in a child process with a timeout, so that a parser hang fails the tests."""
    folder = tmp_path_factory.mktemp("bad_bvh")
    corpus = _bad_corpus()
    for name, (content, _) in corpus.items():
        (folder / f"{name}.bvh").write_bytes(content)
    script = (
        "import json, sys, pathlib, formats\n"
        "out = {}\n"
        "for p in sorted(pathlib.Path(sys.argv[1]).glob('*.bvh')):\n"
        "    try:\n"
        "        formats.read(p)\n"
        "        out[p.stem] = {'error': None}\n"
        "    except formats.FormatError as e:\n"
        "        out[p.stem] = {'error': str(e), 'path': e.path, 'reason': e.reason}\n"
        "print(json.dumps(out))\n"
    )
    done = subprocess.run([sys.executable, "-c", script, str(folder)], capture_output=True, text=True,
                          timeout=60, check=True)
    results = json.loads(done.stdout)
    return {name: {**results[name], "file": str(folder / f"{name}.bvh"), "pattern": corpus[name][1]}
            for name in corpus}


@pytest.mark.parametrize("case", list(_bad_corpus()))
def test_bad_input_gives_a_specific_format_error(bad_results, case):
    result = bad_results[case]
    assert result["error"] is not None, f"{case} was read without an error"
    assert result["path"] == result["file"]
    assert result["error"] == f"{result['file']}: {result['reason']}" and "\n" not in result["error"]
    assert re.search(result["pattern"], result["reason"]), result["reason"]


def test_extra_frame_lines_beyond_frames_are_read_as_promised_with_a_warning(tmp_path):
    """A file whose 'Frames:' was not updated after an edit: the promised frames, as other readers play them, and a
    warning that counts the rows left (the whole-text reader's, the end-site path)."""
    text = XIA_FIXTURE.read_text()
    start, lines = frame_lines(text)
    longer = tmp_path / "longer.bvh"
    longer.write_text(text.rstrip("\n") + "\n" + lines[start] + "\n\n" + lines[start] + "\n")
    for end_sites in (False, True):
        with pytest.warns(FormatWarning, match=r"longer.bvh: 2 more rows after the \d+ frames 'Frames:' promises"):
            longer_motion = read_bvh(longer, end_sites=end_sites)
        np.testing.assert_array_equal(longer_motion.positions, read_bvh(XIA_FIXTURE, end_sites=end_sites).positions)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FormatWarning)
        read_bvh(XIA_FIXTURE)  # (no rows after its frames: no warning)
        read_bvh(XIA_FIXTURE, end_sites=True)


# ------------------------------------------------------------------------------------------ writing

@pytest.mark.parametrize("path", FIXTURE_FILES, ids=lambda p: p.name)
def test_round_trip_reproduces_positions_and_layout(tmp_path, path):
    original = read_bvh(path, end_sites=True)
    out = tmp_path / path.name
    write_bvh(original, out)
    again = read_bvh(out, end_sites=True)
    error = np.abs(again.positions - original.positions).max() / original.meta["height"]
    assert error < 1e-5, f"round trip error {error:.2e} of the height"
    assert again.joint_names == original.joint_names
    assert again.skeleton.channels == original.skeleton.channels
    np.testing.assert_array_equal(again.skeleton.parents, original.skeleton.parents)
    np.testing.assert_allclose(again.skeleton.offsets, original.skeleton.offsets, atol=1e-6)
    assert [s is None for s in again.skeleton.end_sites] == [s is None for s in original.skeleton.end_sites]
    assert again.fps == pytest.approx(original.fps, rel=1e-9) and again.n_frames == original.n_frames
    assert again.meta["frame_time"] == original.meta["frame_time"]


def test_writer_accepts_rotation_matrices(tmp_path):
    original = read_bvh(BANDAI_FIXTURE)
    matrices = local_rotation_matrices(original.skeleton, original.rotations)
    as_matrices = Motion(original.positions, original.joint_names, original.parents, original.fps,
                         skeleton=original.skeleton, rotations=matrices, translations=original.translations)
    write_bvh(as_matrices, tmp_path / "m.bvh")
    again = read_bvh(tmp_path / "m.bvh")
    assert np.abs(again.positions - original.positions).max() / original.meta["height"] < 1e-5


def test_writer_needs_a_skeleton(tmp_path):
    positions_only = Motion(np.zeros((4, 2, 3)), ["a", "b"], [-1, 0], 30.0)
    with pytest.raises(FormatError, match="a BVH needs a skeleton"):
        write_bvh(positions_only, tmp_path / "out.bvh")
    assert not list(tmp_path.iterdir())


def test_writer_refuses_incomplete_or_broken_skeleton_data(tmp_path):
    motion = read_bvh(XIA_FIXTURE)
    motion.translations = None
    with pytest.raises(FormatError, match="translations"):
        write_bvh(motion, tmp_path / "out.bvh")
    motion = read_bvh(XIA_FIXTURE)
    motion.rotations = motion.rotations[:, :5]
    with pytest.raises(FormatError, match=r"rotations must be \[T, 31, 3\]"):
        write_bvh(motion, tmp_path / "out.bvh")
    motion = read_bvh(XIA_FIXTURE)
    motion.skeleton.channels[3] = ["Xscale"]
    with pytest.raises(FormatError, match="unknown channel Xscale"):
        write_bvh(motion, tmp_path / "out.bvh")
    assert not list(tmp_path.iterdir())


def test_failing_write_leaves_the_existing_file_untouched(tmp_path, monkeypatch):
    target = tmp_path / "keep.bvh"
    target.write_bytes(XIA_FIXTURE.read_bytes())
    motion = read_bvh(BANDAI_FIXTURE)

    def disk_full(values, precision):  # the disk fills once the header is written, at the frames
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bvh_writer, "fixed_point_text", disk_full)
    with pytest.raises(FormatError, match=r"keep\.bvh: cannot write the file: No space"):
        write_bvh(motion, target)
    assert target.read_bytes() == XIA_FIXTURE.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == ["keep.bvh"]  # no temporary file left behind


def test_registry_dispatch_reads_and_writes_bvh(tmp_path):
    spec = formats.registry.get("bvh")
    assert spec.reader is read_bvh and spec.writer is write_bvh and spec.description
    motion = formats.read(XIA_FIXTURE)
    np.testing.assert_array_equal(motion.positions, read_bvh(XIA_FIXTURE).positions)
    assert formats.read(XIA_FIXTURE, end_sites=True).n_joints == 31 + 7
    formats.write(motion, tmp_path / "copy.BVH")
    np.testing.assert_allclose(formats.read(tmp_path / "copy.BVH").positions, motion.positions, atol=1e-3)


def test_write_to_stdout(capsys, tmp_path):
    motion = read_bvh(BANDAI_FIXTURE)
    formats.write(motion, "-", format="bvh")
    copy = tmp_path / "stdout.bvh"
    copy.write_text(capsys.readouterr().out)
    assert np.abs(read_bvh(copy).positions - motion.positions).max() < 1e-3


def test_frame_text_is_what_savetxt_writes_character_for_character():
    import io

    rng = np.random.default_rng(3)
    blocks = [rng.uniform(-400, 400, (300, 96)),  # angles and positions as a BVH holds them
              rng.normal(size=(40, 9)) * 10.0 ** rng.integers(-9, 13, (40, 9)),  # every magnitude, both signs
              np.arange(-3000, 3000).reshape(60, 100) / 128.0,  # exact ties at 6 decimals (k / 128): half to even
              np.array([[0.0, -0.0, 1e-9, -1e-9, 0.5, 1.5, 2.5, 999999.9999995, 1e15, -3e17]]),
              np.array([[1e19, -1.0]])]  # beyond int64 digits
    for values in blocks:
        for precision in (0, 3, 6, 9):
            expected = io.StringIO()
            np.savetxt(expected, values, fmt=f"%.{precision}f", delimiter=" ")
            assert bvh_writer.fixed_point_text(values, precision) == expected.getvalue()


@pytest.mark.parametrize("rig", ["bvhpython_test_freebvh.bvh", "pybvh_test1.bvh"])
def test_end_site_points_of_a_clip_read_for_its_positions_only(rig, monkeypatch):
    """`end_site_points`: the End Sites of some joints in every frame, where `read_bvh(end_sites=True)` puts them
    (Mixamo's toes and fingers, the Z-up HumanIK rig's), from the clip's own channels or, for a clip read for its
    positions only (`dlord stylize`'s content), from its file read again a block of frames at a time."""
    from dlord.formats.files import bvh
    from dlord.formats.files.bvh import end_site_points

    path = Path(__file__).resolve().parent / "fixtures" / "rigs" / rig
    whole, positions_only = read_bvh(path, end_sites=True), read_bvh(path, channels=False)
    owners = [j for j, site in enumerate(positions_only.skeleton.end_sites) if site is not None][::-1]
    expected = whole.positions[:, [whole.joint_names.index(positions_only.skeleton.end_site_name(j)) for j in owners]]
    monkeypatch.setattr(bvh, "frame_blocks", lambda n: [slice(a, a + 7) for a in range(0, n, 7)])
    for motion in (read_bvh(path), positions_only):
        points = end_site_points(motion, owners)
        assert points.dtype == np.float32
        np.testing.assert_allclose(points, expected, atol=1e-4 * whole.meta["height"])
