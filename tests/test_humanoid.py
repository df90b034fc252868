"""The canonical humanoid body and the joint mapping, on real rigs of many conventions (formats/body/humanoid.py)."""
from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.body.conventions import CONVENTIONS, match_convention
from dlord.formats.body.humanoid import (CANONICAL_NAMES, CANONICAL_PARENTS, REQUIRED, TOE_BELOW_ANKLE, body_space,
                                         detect_up_axis, from_canonical, map_joints, read_joint_map, to_canonical)
from dlord.formats.errors import FormatError
from dlord.formats.files.bvh import read_bvh
from dlord.formats.motion import Motion, UNIT_TO_METRES

from tests.conftest import FIXTURES, ROOT

RIGS = FIXTURES / "rigs"
# file -> (convention, units, up axis) the mapping must find without a joint map
FIXTURE_RIGS = {
    RIGS / "fairmotion_pfnn_hierarchy.bvh": ("cmu_xia", "m", "y"),
    RIGS / "bvhpython_test_freebvh.bvh": ("mixamo", "cm", "y"),
    RIGS / "pybvh_test1.bvh": ("humanik", "in", "z"),
    RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh": ("lafan1_ubisoft", "cm", "y"),
    FIXTURES / "bvh" / "angry_18_000.bvh": ("cmu_xia", "xia", "y"),
    FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh": ("bandai_namco", "cm", "y"),
    FIXTURES / "markers" / "skl_s01_a01_r01_pos_head150.csv": ("humanik", "cm", "y"),
}
EXTERNAL = {  # ../shared/data/external_bvh: every file but the 4-joint test rig maps
    "assimp_01_01.bvh": "cmu_xia", "bvhio_example.bvh": "biovision", "bvhpython_test_freebvh.bvh": "mixamo",
    "bvhpython_test_mocapbank.bvh": "motionbuilder_mocapbank", "dme_blender_example.bvh": "cmu_xia",
    "fairmotion_pfnn_hierarchy.bvh": "cmu_xia", "lafan1_gmr_walk1_subject1_cut8.bvh": "lafan1_ubisoft",
    "lafan1resolved_Geno_bind.bvh": "humanik", "pybvh_cmu_12_01_walk.bvh": "cmu_xia",
    "pybvh_test1.bvh": "humanik", "pybvh_rotation_first_root.bvh": None,
}


def _at(canonical: Motion, name: str) -> np.ndarray:
    return canonical.positions[:, CANONICAL_NAMES.index(name)].astype(np.float64)


def assert_a_body(canonical: Motion) -> None:
    """Where the canonical joints of a person land: sides, heights, limb lengths, floor and facing."""
    median = {n: np.median(_at(canonical, n), axis=0) for n in REQUIRED}
    for joint in ("knee", "shoulder", "elbow"):  # left = +y at frame 0 (a clip may turn later; a catwalk crosses feet)
        assert _at(canonical, f"left_{joint}")[0, 1] > _at(canonical, f"right_{joint}")[0, 1], joint
    for side in ("left", "right"):
        assert median[f"{side}_ankle"][2] < median[f"{side}_knee"][2] < median["pelvis"][2]
        assert median["pelvis"][2] < median["chest"][2] < median["head"][2]
        arm = (np.linalg.norm(_at(canonical, f"{side}_elbow") - _at(canonical, f"{side}_shoulder"), axis=-1)
               + np.linalg.norm(_at(canonical, f"{side}_wrist") - _at(canonical, f"{side}_elbow"), axis=-1))
        assert 0.45 < np.median(arm) < 1.0  # an arm is 0.6-0.8 leg lengths
        hip_below_pelvis = median["pelvis"][2] - median[f"{side}_hip"][2]
        assert -0.1 < hip_below_pelvis < 0.4
    assert 1.2 < median["head"][2] < 2.2  # a person stands about 2 leg lengths tall
    feet = [CANONICAL_NAMES.index(f"{s}_{j}") for s in ("left", "right") for j in ("ankle", "toe")]
    # feet on the floor; a rig without toes: its lowest ankle where a foot's ankle stands above it
    lowest = 0.0 if np.isfinite(canonical.positions[:, feet[1::2]]).any() else TOE_BELOW_ANKLE
    assert np.nanmin(canonical.positions[:, feet, 2]) == pytest.approx(lowest, abs=1e-5)
    assert np.nanmin(canonical.positions[..., 2]) > -0.25  # nothing deep below it
    np.testing.assert_allclose(_at(canonical, "pelvis")[0, :2], 0.0, atol=1e-5)
    if np.isfinite(_at(canonical, "left_toe")).all():  # facing +x: the toes ahead of the ankles at frame 0
        ahead = [_at(canonical, f"{s}_toe")[0, 0] - _at(canonical, f"{s}_ankle")[0, 0] for s in ("left", "right")]
        assert max(ahead) > 0  # (one foot may be flicked back)


@pytest.mark.parametrize("path", list(FIXTURE_RIGS), ids=lambda p: p.name)
def test_fixture_rigs_map_by_name_onto_a_body(path):
    convention, units, up = FIXTURE_RIGS[path]
    motion = formats.read(path)
    mapping = map_joints(motion)
    assert mapping.convention == convention
    assert {mapping.how[c] for c in REQUIRED} <= {f"rule:{convention}", "tree"}
    assert body_space(motion) == (units, up)
    canonical, frame = to_canonical(motion, mapping)
    assert canonical.joint_names == list(CANONICAL_NAMES) and canonical.up_axis == "z" and canonical.units == "leg"
    np.testing.assert_array_equal(canonical.parents, CANONICAL_PARENTS)
    assert_a_body(canonical)
    back = from_canonical(canonical.positions, frame)
    mapped = [CANONICAL_NAMES.index(c) for c in mapping.indices]
    np.testing.assert_allclose(back[:, mapped], motion.positions[:, list(mapping.indices.values())],
                               atol=1e-4 * frame.leg_length)


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_each_convention_table_finds_its_joints(convention):
    """The CMU fixture renamed into each convention (its `requires` names and its first name per joint)."""
    motion = formats.read(RIGS / "fairmotion_pfnn_hierarchy.bvh")
    truth = map_joints(motion).indices
    requires, table = CONVENTIONS[convention]
    names = [f"extra{i}" for i in range(motion.n_joints)]
    spare = iter(i for i in range(motion.n_joints) if i not in truth.values())
    centre = {"pelvis": "Hips", "head": "Head", "neck": "Neck"}
    for canonical, i in truth.items():
        side, _, key = canonical.partition("_")
        if key:
            words = {"left": dict(Side="Left", side="left", S="L", s="l"),
                     "right": dict(Side="Right", side="right", S="R", s="r")}[side]
            names[i] = table[key][0].format(**words)
        elif canonical in centre:
            names[i] = table.get(canonical, (centre[canonical],))[0]
    for r in requires:  # the names that tell the convention apart, where the joints above do not have them
        if r.lower() not in [n.lower() for n in names]:
            names[next(spare)] = r
    if convention == "mixamo":
        names = [f"mixamorig:{n}" if not n.startswith("mixamorig:") else n for n in names]
    found, indices = match_convention(names)
    assert found == convention
    assert {c: i for c, i in indices.items()} == {c: i for c, i in truth.items() if c not in ("spine", "chest")}


@pytest.mark.parametrize("rig", ["bvhpython_test_freebvh.bvh", "lafan1_gmr_walk1_subject1_cut8.bvh", "pybvh_test1.bvh"])
def test_a_rig_s_joints_without_their_tree_map_by_name_and_place(rig):
    """A CSV of a rig's joints another tool wrote has no parents line: its chest (and spine) are the rig's Spine* /
    Chest* point nearest the shoulders' middle (and half way up to it), the chest the tree gives; a Mixamo joint CSV
    was refused 'no chest (the lab marker rules find no markers for them)'."""
    motion = formats.read(RIGS / rig)
    with_tree = map_joints(motion)
    bare = map_joints(Motion(motion.positions, motion.joint_names, np.zeros(0, np.int64), motion.fps, motion.units,
                             motion.up_axis))
    assert bare.markers is None and set(REQUIRED) <= set(bare.indices)
    assert bare.indices["chest"] == with_tree.indices["chest"] and bare.how["chest"] == "name and place"
    assert {c: i for c, i in bare.indices.items() if c != "spine"} == \
        {c: i for c, i in with_tree.indices.items() if c != "spine"}
    assert "spine" in bare.indices


def test_dlord_s_own_canonical_body_maps_every_joint(tmp_path):
    """What `dlord sample` and a BVH on the model's template write (the canonical names) reads back with its toes:
    left_toe / right_toe were 'not in the rig' (the SMPL table names toes {side}_foot), so the clip, read again as
    a style or content clip, stood on guessed toes."""
    motion = formats.read(RIGS / "fairmotion_pfnn_hierarchy.bvh")
    canonical, _ = to_canonical(motion)
    path = tmp_path / "canonical.csv"
    formats.write(canonical, path)
    mapping = map_joints(formats.read(path))
    assert {c: i for c, i in mapping.indices.items()} == {c: i for i, c in enumerate(CANONICAL_NAMES)}


def test_the_bvh_reader_detects_units_and_up_axis_and_takes_overrides():
    mixamo = read_bvh(RIGS / "bvhpython_test_freebvh.bvh")
    assert (mixamo.units, mixamo.up_axis) == ("cm", "y") and mixamo.meta["units_guessed"] == "cm"
    z_up = read_bvh(RIGS / "pybvh_test1.bvh")
    assert z_up.up_axis == z_up.meta["up_guessed"] == "z"
    given = read_bvh(RIGS / "pybvh_test1.bvh", units="cm", up="y")
    assert (given.units, given.up_axis) == ("cm", "y") and "up_guessed" not in given.meta


@pytest.mark.parametrize("unit", ["m", "cm", "mm", "in", "xia"])
def test_units_follow_the_leg_length(unit):
    metres = formats.read(RIGS / "fairmotion_pfnn_hierarchy.bvh")  # a CMU rig in metres
    scaled = replace(metres, positions=metres.positions / UNIT_TO_METRES[unit])
    assert body_space(scaled)[0] == unit


@pytest.mark.parametrize("up, rotation", [("z", [[1, 0, 0], [0, 0, -1], [0, 1, 0]]),
                                          ("x", [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])])
def test_up_axis_is_where_the_head_is(up, rotation):
    y_up = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    turned = replace(y_up, positions=y_up.positions @ np.array(rotation, np.float32).T)
    assert detect_up_axis(turned, map_joints(turned)) == up
    assert_a_body(to_canonical(turned)[0])


@pytest.mark.parametrize("up", ["y", "z"])
def test_a_body_standing_head_down_along_its_axis_is_refused_in_one_line(up):
    """A file whose up axis points down (a camera's Y-down frame) stands along no axis dlord reads: read along
    another (x), a Y-down CMU walk was restyled as a 0.6-s clip lying down. Refused, naming the axis; an up axis the
    user gives is read as given."""
    y_up = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    turn = {"y": [[1, 0, 0], [0, -1, 0], [0, 0, -1]], "z": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}[up]
    down = replace(y_up, positions=y_up.positions @ np.array(turn, np.float32).T, meta={})
    assert detect_up_axis(down, map_joints(down)) == up
    with pytest.raises(FormatError, match=f"head down along {up}"):
        to_canonical(down)
    to_canonical(replace(down, meta={"up_declared": up}))


@pytest.mark.parametrize("path", list(FIXTURE_RIGS), ids=lambda p: p.name)
def test_a_rig_whose_names_swap_its_sides_maps_as_its_toes_point(path):
    """A rig whose Left and Right names are on the other side of the body (named from the viewer's place, a take
    mirrored with its names kept) faced backwards as named: its sides are those the toes say; a user's map stays."""
    motion = formats.read(path)
    swap = {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT",
            "_L": "_R", "_R": "_L", "_l": "_r", "_r": "_l", "L_": "R_", "R_": "L_"}
    pattern = re.compile("|".join(sorted(map(re.escape, swap), key=len, reverse=True)))
    swapped = replace(motion, joint_names=[pattern.sub(lambda m: swap[m.group()], n) for n in motion.joint_names])
    as_named, as_swapped = map_joints(motion), map_joints(swapped)
    assert as_swapped.indices == as_named.indices
    assert all("toes point" in h for c, h in as_swapped.how.items() if c.startswith(("left_", "right_")))
    assert not any("toes point" in h for h in as_named.how.values())
    user = {"left_hip": swapped.joint_names[as_named.indices["right_hip"]]}
    assert map_joints(swapped, user).indices["left_hip"] == as_named.indices["right_hip"]


@pytest.mark.parametrize("path", list(FIXTURE_RIGS), ids=lambda p: p.name)
def test_unknown_names_map_by_topology_to_the_same_joints(path):  # MHAD: with roll joints half way along bones
    motion = formats.read(path)
    by_name = map_joints(motion)
    anonymous = replace(motion, joint_names=[f"j{i}" for i in range(motion.n_joints)])
    by_tree = map_joints(anonymous)
    assert by_tree.convention is None and "topology" in by_tree.how.values()
    for canonical in REQUIRED:
        j, k = by_name.indices[canonical], by_tree.indices[canonical]
        # an end bone above the head ('HeadTop_End') cannot be told from the head without its name
        assert j == k or (canonical == "head" and motion.parents[k] == j), canonical
    assert_a_body(to_canonical(anonymous, by_tree)[0])


def test_markers_named_after_cmu_joints_map_without_a_hierarchy():
    """Marker files of a CMU / Xia rig (synthetic RRIS, marker exports) carry the joint names but no tree: the CMU
    tree of those names finds the same body as the BVH does."""
    motion = formats.read(FIXTURES / "bvh" / "angry_18_000.bvh")
    markers = Motion(positions=motion.positions, joint_names=list(motion.joint_names),
                     parents=np.full(motion.n_joints, -1), fps=motion.fps, units=motion.units,
                     up_axis=motion.up_axis, source="markers.c3d")
    assert map_joints(markers).indices == map_joints(motion).indices
    renamed = replace(markers, joint_names=[f"m{i}" for i in range(motion.n_joints)])  # names no rule knows
    with pytest.raises(FormatError, match="no joint hierarchy"):
        map_joints(renamed)


def _motion(names, parents, offsets, frames=3) -> Motion:
    offsets = np.asarray(offsets, np.float64)
    pose = np.zeros_like(offsets)
    for j, p in enumerate(parents):
        pose[j] = offsets[j] + (pose[p] if p >= 0 else 0)
    travel = np.linspace(0, 1, frames)[:, None, None] * np.array([0.3, 0, 0])
    return Motion(positions=pose[None] + travel, joint_names=names, parents=np.array(parents), fps=30,
                  units="m", up_axis="z", source="rig.bvh")


def test_a_chain_and_a_quadruped_are_refused_in_one_line():
    chain = _motion(["a", "b", "c"], [-1, 0, 1], [[0, 0, 1], [0, 0, 0.5], [0, 0, 0.5]])
    with pytest.raises(FormatError, match=r"^rig.bvh: not a humanoid rig .*no pelvis.*--joint-map FILE"):
        map_joints(chain)
    # hips with two hind legs and a horizontal spine to shoulders with two front legs and a neck + head
    names = ["hips", "spine", "chest", "fl1", "fl2", "fl3", "fr1", "fr2", "fr3", "neck", "head",
             "hl1", "hl2", "hl3", "hr1", "hr2", "hr3", "tail1", "tail2"]
    parents = [-1, 0, 1, 2, 3, 4, 2, 6, 7, 2, 9, 0, 11, 12, 0, 14, 15, 0, 17]
    down = [0, 0, -0.3]
    offsets = [[0, 0, 0.6], [0.3, 0, 0], [0.3, 0, 0], [0, 0.1, 0], down, down, [0, -0.1, 0], down, down,
               [0.2, 0, 0.2], [0.1, 0, 0.1], [0, 0.1, 0], down, down, [0, -0.1, 0], down, down,
               [-0.2, 0, 0], [-0.2, 0, 0]]
    with pytest.raises(FormatError) as refused:
        map_joints(_motion(names, parents, offsets))
    assert "\n" not in str(refused.value) and "upright" in str(refused.value) and "--joint-map" in str(refused.value)


def test_a_joint_map_file_names_what_the_rules_cannot(tmp_path):
    motion = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    anonymous = replace(motion, joint_names=[f"j{i}" for i in range(motion.n_joints)])
    truth = map_joints(motion)
    csv_map = tmp_path / "rig.csv"
    csv_map.write_text("canonical,source\n# the knees, swapped on purpose\nleft_knee,j{}\nright_knee,j{}\n".format(
        truth.indices["right_knee"], truth.indices["left_knee"]))
    mapped = map_joints(anonymous, csv_map)
    assert mapped.how["left_knee"] == "user map" and mapped.indices["left_knee"] == truth.indices["right_knee"]
    json_map = tmp_path / "rig.json"
    json_map.write_text(json.dumps({c: f"j{i}" for c, i in truth.indices.items()}))
    assert map_joints(anonymous, json_map).indices == truth.indices
    assert set(map_joints(anonymous, json_map).how.values()) == {"user map"}


@pytest.mark.parametrize("text, reason", [
    ("left_knee,j3,extra\n", "line 1: expected 'canonical,source'"),
    ("left_kneecap,j3\n", "unknown canonical joints left_kneecap"),
    ('{"left_knee": 3}', "one object of names"),
    ("head,Head\nleft_knee,NoSuchJoint\n", "names 'NoSuchJoint' for left_knee, which is not a joint of"),
    ("left_knee,NoSuchJoint\n", "names no joint of"),  # another rig's map, or the wrong file
    ("spine,Spine2\nchest,Spine2\n", "'Spine2' of "),  # one rig joint for two canonical ones: the IK's traceback
    ("left_knee,RightLeg\n", "both left_knee (user map) and right_knee (rule:lafan1_ubisoft)"),
])
def test_a_bad_joint_map_is_one_line_naming_the_file(tmp_path, text, reason):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    motion = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    with pytest.raises(FormatError) as bad:
        map_joints(motion, path)
    assert str(bad.value).startswith(f"{path}: ") and reason in str(bad.value) and "\n" not in str(bad.value)


def test_read_joint_map_reads_both_formats(tmp_path):
    (tmp_path / "m.csv").write_text("head, Kopf\n")
    (tmp_path / "m.json").write_text('{"head": "Kopf"}')
    assert read_joint_map(tmp_path / "m.csv") == read_joint_map(tmp_path / "m.json") == {"head": "Kopf"}


def test_info_prints_the_mapping_and_a_refusal_line(tmp_path, monkeypatch):
    result = CliRunner().invoke(cli, ["info", str(RIGS / "bvhpython_test_freebvh.bvh")])
    assert result.exit_code == 0, result.output
    assert "humanoid: convention mixamo, units cm" in result.output and ", up y" in result.output
    assert "left_knee       <- mixamorig:LeftLeg (rule:mixamo)" in result.output
    assert "chest           <- mixamorig:Spine2 (tree)" in result.output
    # the spine is the joint half way up from the pelvis to the chest by length: Spine1, 21.7 of Mixamo's 35.2 cm
    # (the rule summed the bones chest first and took Spine, 10 cm up; the IK onto the rig missed it by twice as much)
    assert "spine           <- mixamorig:Spine1 (tree)" in result.output
    rig = tmp_path / "chain.bvh"
    rig.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n JOINT b\n {\n"
                   "  OFFSET 0 10 0\n  CHANNELS 0\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\n"
                   "MOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0\n")
    refused = CliRunner().invoke(cli, ["info", str(rig)])
    assert refused.exit_code == 0
    assert [line for line in refused.output.splitlines() if line.startswith("humanoid:")] == [
        line for line in refused.output.splitlines() if "--joint-map FILE" in line]
    bad_map = tmp_path / "bad.csv"
    bad_map.write_text("elbow,b\n")
    failed = CliRunner().invoke(cli, ["info", str(rig), "--joint-map", str(bad_map)])
    assert failed.exit_code != 0 and f"{bad_map}: unknown canonical joints elbow" in failed.output
    monkeypatch.chdir(tmp_path)  # the map named as './bad.csv': still the user's file that is wrong, not the rig
    failed = CliRunner().invoke(cli, ["info", str(rig), "--joint-map", "./bad.csv"])
    assert failed.exit_code == 1 and failed.output.startswith("dlord: error: bad.csv: unknown canonical joints elbow")


def test_info_json_gives_the_mapping_as_data(tmp_path):
    """`info --json`: the mapping as objects (canonical, joint, rule), the units and up axis found, not the printed
    lines; a rig that does not map says why; the printed lines are those objects' lines."""
    rig = RIGS / "bvhpython_test_freebvh.bvh"
    shown = json.loads(CliRunner().invoke(cli, ["info", "--json", str(rig)]).output)["humanoid"]
    assert {k: shown[k] for k in ("maps", "convention", "units", "up_axis", "up_detected")} == {
        "maps": True, "convention": "mixamo", "units": "cm", "up_axis": "y", "up_detected": "y"}
    assert shown["leg_length"] == pytest.approx(82.7, abs=0.05)
    assert [j["canonical"] for j in shown["joints"]] == list(CANONICAL_NAMES)
    by_name = {j["canonical"]: j for j in shown["joints"]}
    assert by_name["left_knee"] == {"canonical": "left_knee", "joint": "mixamorig:LeftLeg", "rule": "rule:mixamo"}
    assert by_name["chest"] == {"canonical": "chest", "joint": "mixamorig:Spine2", "rule": "tree"}
    printed = CliRunner().invoke(cli, ["info", str(rig)]).output
    assert "chest           <- mixamorig:Spine2 (tree)" in printed
    assert json.loads(CliRunner().invoke(cli, ["info", "--json", "--up", "z", str(rig)]).output)["humanoid"][
        "up_axis"] == "z"
    markers = json.loads(CliRunner().invoke(cli, ["info", "--json", str(FIXTURES / "markers" / "pc_real.c3d")])
                         .output)["humanoid"]
    assert markers["maps"] is False and "--joint-map" in markers["reason"] and set(markers) == {"maps", "reason"}
    lab = json.loads(CliRunner().invoke(cli, ["info", "--json", str(FIXTURES / "markers" / "osim_subject01_walk1.trc")])
                     .output)["humanoid"]
    pelvis = lab["joints"][0]
    assert lab["convention"] == "lab markers" and "L.ASIS" in pelvis["markers"]
    assert pelvis["joint"] == "+".join(pelvis["markers"])


def test_info_shows_the_units_the_mapping_takes():
    """--units is what maps the body (to_canonical takes motion.units), so info shows it, with what the leg's length
    suggests beside it where the two differ; a file read without --units shows the detected units alone."""
    rig = RIGS / "bvhpython_test_freebvh.bvh"
    given = json.loads(CliRunner().invoke(cli, ["info", "--json", "--units", "m", str(rig)]).output)["humanoid"]
    assert (given["units"], given["units_from_leg"]) == ("m", "cm")
    printed = CliRunner().invoke(cli, ["info", "--units", "m", str(rig)]).output
    assert "units m (the leg's length suggests cm)" in printed
    assert "units cm (leg" in CliRunner().invoke(cli, ["info", str(rig)]).output


@pytest.mark.parametrize("name", sorted(EXTERNAL))
def test_every_external_bvh_maps_or_is_refused(shared_data, name):
    motion = formats.read(shared_data / "external_bvh" / name)
    if EXTERNAL[name] is None:
        with pytest.raises(FormatError, match="--joint-map"):
            map_joints(motion)
        return
    mapping = map_joints(motion)
    assert mapping.convention == EXTERNAL[name]
    assert_a_body(to_canonical(motion, mapping)[0])


def test_the_xia_subset_and_bandai_namco_map(shared_data):
    xia = sorted((shared_data / "xia_subset").glob("*.bvh"))
    bandai = sorted((shared_data / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data").glob("*.bvh"))
    if not xia or not bandai:
        pytest.skip("the Xia subset or Bandai-Namco dataset-2 is absent from ../shared/data")
    for path, convention, units in [(p, "cmu_xia", "xia") for p in xia] + [(p, "bandai_namco", "cm")
                                                                            for p in bandai[::14]]:
        motion = read_bvh(path)
        assert (map_joints(motion).convention, motion.units, motion.up_axis) == (convention, units, "y"), path
        assert_a_body(to_canonical(motion)[0])


def test_the_mhad_skeleton_maps(shared_data):
    for path in sorted((shared_data / "berkeley_mhad_sample").glob("skl_*_pos.csv")):
        motion = formats.read(path)
        assert map_joints(motion).convention == "humanik" and body_space(motion) == ("cm", "y")
        assert_a_body(to_canonical(motion)[0])


@pytest.mark.parametrize("prefix", ["Kim:", "Skeleton1_", "Bip01 "])
def test_vicon_and_shared_prefixes_do_not_hide_the_names(prefix):
    motion = formats.read(RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")
    prefixed = replace(motion, joint_names=[prefix + n for n in motion.joint_names])
    mapped = map_joints(prefixed)
    assert mapped.convention == "lafan1_ubisoft" and mapped.indices == map_joints(motion).indices


def test_a_placeholder_spine_or_neck_maps_to_the_next_bone():
    """The CMU rig's LowerBack sits on its Hips and its Neck on Spine1 (bones of no length): its spine and neck are
    the joints above them, Spine and Neck1, so its canonical body has a bone wherever a body has one (an output shaped
    on it put its head 0.18 leg lengths off); a user's map naming the placeholders stays as it is."""
    from dlord.formats.body.geometry import body_lengths
    from dlord.formats.body.humanoid import COLLAPSED, canonical_body

    motion = read_bvh(RIGS / "fairmotion_pfnn_hierarchy.bvh")
    mapping = map_joints(motion)
    assert (mapping.source_name("spine"), mapping.source_name("neck")) == ("Spine", "Neck1")
    assert "past a placeholder" in mapping.how["neck"]
    lengths = body_lengths(canonical_body(motion, mapping)[0].positions, np.array(CANONICAL_PARENTS))
    assert (lengths[1:] > 50 * COLLAPSED).all()
    user = map_joints(motion, {"spine": "LowerBack", "neck": "Neck"})
    assert (user.source_name("spine"), user.source_name("neck")) == ("LowerBack", "Neck")


def test_a_placeholder_spine_or_neck_is_spread_before_the_body_is_read():
    """A user's map may name the CMU rig's placeholders (LowerBack on its Hips, Neck on Spine1): bones of no length,
    no direction. Read as they are, the spine's direction from the hips and the neck's place would be anywhere (a
    style read there lost its head by 0.28 leg lengths); spread half way first, they keep the rig's pelvis-to-chest
    and chest-to-head lines, on another body too."""
    from dlord.formats.body.geometry import body_lengths
    from dlord.formats.body.humanoid import body_shape, canonical_body, onto_body, spread_collapsed

    motion = read_bvh(RIGS / "fairmotion_pfnn_hierarchy.bvh")
    body, _ = canonical_body(motion, map_joints(motion, {"spine": "LowerBack", "neck": "Neck"}))
    at = {n: CANONICAL_NAMES.index(n) for n in CANONICAL_NAMES}
    p = body.positions
    parents = np.array(CANONICAL_PARENTS)
    own = body_lengths(p, parents)
    assert own[at["spine"]] < 1e-3 and own[at["neck"]] < 1e-3  # the placeholders, as the rig has them
    spread = spread_collapsed(p)
    np.testing.assert_allclose(spread[:, at["neck"]], 0.5 * (p[:, at["chest"]] + p[:, at["head"]]), atol=1e-6)
    np.testing.assert_allclose(spread[:, at["spine"]], 0.5 * (p[:, at["pelvis"]] + p[:, at["chest"]]), atol=1e-6)
    keep = [at[n] for n in CANONICAL_NAMES if n not in ("spine", "neck")]
    np.testing.assert_array_equal(spread[:, keep], p[:, keep])  # nothing else moves
    bandai, _ = canonical_body(read_bvh(FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"))
    moved = onto_body(p, body_shape(bandai.positions))
    np.testing.assert_allclose(body_shape(moved), body_shape(bandai.positions), atol=1e-5)  # on that body
    lengths = body_lengths(moved, parents)
    assert lengths[at["spine"]] > 0.1 and lengths[at["neck"]] > 0.05  # bones now, as the body's are
    head_up = moved[:, at["head"], 2] - moved[:, at["chest"], 2]
    assert (head_up > 0.2).all()  # the head above the chest, not fallen onto it


@pytest.mark.parametrize("ext", ["trc", "c3d"])
def test_a_cmu_rig_written_as_points_reads_back_standing_and_maps(tmp_path, ext):
    """TRC / C3D keep no hierarchy, and write a BVH's End Sites as points `J_End`: the CMU table must still give
    the tree (it gave none, so the file read back Z-up, lying down, and could not be stylized)."""
    from dlord import formats
    from dlord.formats.body.humanoid import map_joints

    source = formats.read(ROOT / "examples" / "data" / "proud_walk.bvh")
    formats.write(source, tmp_path / f"walk.{ext}")
    points = formats.read(tmp_path / f"walk.{ext}")
    assert any(n.endswith("_End") for n in points.joint_names) and points.up_axis == source.up_axis == "y"
    assert map_joints(points).indices["chest"] == points.joint_names.index("Spine1")


@pytest.mark.parametrize("ext", ["trc", "c3d"])
@pytest.mark.parametrize("rig", [RIGS / "bvhpython_test_freebvh.bvh", RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh",
                                 RIGS / "pybvh_test1.bvh",
                                 FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"],
                         ids=["mixamo", "lafan1", "humanik_z_up", "bandai_namco"])
def test_any_rig_written_as_points_reads_back_connected_standing_and_maps(tmp_path, rig, ext):
    """A C3D / TRC written from a rig records its joint tree: a Mixamo, LAFAN1, HumanIK or Bandai-Namco rig (any
    rig outside the CMU table) read back as unconnected points, so it could not be mapped ('no chest') and hence not
    be stylized, encoded or drawn with bones, and a TRC of a Y-up rig read back Z-up, lying down."""
    from dlord import formats
    from dlord.formats.body.humanoid import map_joints

    source = formats.read(rig)
    formats.write(source, tmp_path / f"clip.{ext}")
    points = formats.read(tmp_path / f"clip.{ext}")
    n = len(source.joint_names)
    assert points.joint_names[:n] == source.joint_names and len(points.joint_names) > n  # + the End Sites
    assert np.array_equal(points.parents[:n], source.parents)
    assert [points.joint_names[p] for p in points.parents[n:]] == [j[:-len("_End")] for j in points.joint_names[n:]]
    assert points.up_axis == source.up_axis
    assert map_joints(points).indices == map_joints(source).indices
