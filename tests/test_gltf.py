"""`dlord.formats.files.gltf` and `dlord export`: the GLB is re-read by a small parser here and its node TRS hierarchy, played
at given frames, must give back the source joint positions (BVH rotations, derived rotations, markers); its skin, put
through glTF's skinning equation, must move the bone mesh as rigid bones on those nodes."""
from __future__ import annotations

import json
import logging
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.motion import UNIT_TO_METRES, Motion
from dlord.formats.errors import FormatError
from dlord.formats.files.gltf import Y_UP_FROM_Z_UP, _bone_meshes, rig, write_glb
from dlord.formats.body.normalize import up_rotation
from dlord.formats.body.rotations import continuous, euler_to_matrix, matrix_to_quaternion, quaternion_to_matrix

ROOT = Path(__file__).resolve().parents[1]
XIA = ROOT / "tests" / "fixtures" / "bvh" / "neutral_18_000.bvh"  # ZYX, unknown units, Y up
BANDAI = ROOT / "tests" / "fixtures" / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"  # ZXY, cm, 6 channels
MHAD_SKELETON = ROOT / "tests" / "fixtures" / "markers" / "skl_s01_a01_r01_pos_head150.csv"  # positions + parents
MARKERS = ROOT / "tests" / "fixtures" / "markers" / "pc_real.c3d"  # markers, no bones, gaps
DASH = ROOT / "tests" / "fixtures" / "bvh" / "dataset-1_dash_normal_001.bvh"  # a root bone to hips off their offset

COMPONENTS = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


# ------------------------------------------------------------------------------ a small independent GLB reader
class Glb:
    def __init__(self, path: Path):
        data = Path(path).read_bytes()
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        assert magic == b"glTF" and version == 2 and length == len(data)
        json_length, json_type = struct.unpack_from("<II", data, 12)
        assert json_type == 0x4E4F534A and json_length % 4 == 0
        self.doc = json.loads(data[20:20 + json_length])
        bin_length, bin_type = struct.unpack_from("<II", data, 20 + json_length)
        assert bin_type == 0x004E4942 and bin_length % 4 == 0
        self.bin = data[28 + json_length:28 + json_length + bin_length]
        assert len(self.bin) >= self.doc["buffers"][0]["byteLength"]

    def accessor(self, index: int) -> np.ndarray:
        acc = self.doc["accessors"][index]
        view = self.doc["bufferViews"][acc["bufferView"]]
        dtype = COMPONENTS[acc["componentType"]]
        width = WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        assert start % 4 == 0
        values = np.frombuffer(self.bin, dtype=dtype, count=acc["count"] * width, offset=start)
        return values.reshape(acc["count"], width) if width > 1 else values

    def channels(self) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
        out = {}
        for animation in self.doc.get("animations", []):
            for channel in animation["channels"]:
                sampler = animation["samplers"][channel["sampler"]]
                key = (channel["target"]["node"], channel["target"]["path"])
                out[key] = (self.accessor(sampler["input"]), self.accessor(sampler["output"]))
        return out

    def world(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Node world positions [N, 3] and rotations [N, 3, 3] at key `frame`, from the TRS hierarchy."""
        nodes, channels = self.doc["nodes"], self.channels()
        positions, rotations = np.zeros((len(nodes), 3)), np.zeros((len(nodes), 3, 3))

        def visit(i: int, parent_pos: np.ndarray, parent_rot: np.ndarray) -> None:
            node = nodes[i]
            t = np.array(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
            q = np.array(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
            if (i, "translation") in channels:
                t = channels[i, "translation"][1][frame].astype(np.float64)
            if (i, "rotation") in channels:
                q = channels[i, "rotation"][1][frame].astype(np.float64)
            positions[i] = parent_pos + parent_rot @ t
            rotations[i] = parent_rot @ quaternion_matrix(q)
            for child in node.get("children", []):
                visit(child, positions[i], rotations[i])

        for root in self.doc["scenes"][self.doc.get("scene", 0)]["nodes"]:
            visit(root, np.zeros(3), np.eye(3))
        return positions, rotations

    def skinned(self, frame: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """material name -> (vertices [V, 3] at key `frame` by glTF's skinning equation: sum over a vertex's
        influences of weight x (joint node's world matrix x its inverse bind matrix) x bind-pose vertex; the
        joint of each vertex's first influence [V])."""
        (node,) = [n for n in self.doc["nodes"] if "skin" in n]
        skin = self.doc["skins"][node["skin"]]
        positions, rotations = self.world(frame)
        world = np.zeros((len(positions), 4, 4))
        world[:, :3, :3], world[:, :3, 3], world[:, 3, 3] = rotations, positions, 1.0
        inverse_bind = self.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)  # by column
        joint_matrices = world[skin["joints"]] @ inverse_bind.astype(np.float64)
        out = {}
        for primitive in self.doc["meshes"][node["mesh"]]["primitives"]:
            attributes = primitive["attributes"]
            vertices = self.accessor(attributes["POSITION"]).astype(np.float64)
            joints, weights = self.accessor(attributes["JOINTS_0"]), self.accessor(attributes["WEIGHTS_0"])
            moved = np.einsum("vk,vkab,vb->va", weights, joint_matrices[joints],
                              np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1))
            out[self.doc["materials"][primitive["material"]]["name"]] = moved[:, :3], joints[:, 0]
        return out


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def expected_positions(motion, scale: float) -> np.ndarray:
    """The source positions in glTF's frame: Z up as the cache does it, then Y up; metres."""
    return scale * motion.positions.astype(np.float64) @ (Y_UP_FROM_Z_UP @ up_rotation(motion.up_axis)).T


def rest_positions(motion) -> np.ndarray:
    """A BVH's rest pose (its offsets, no rotation) in glTF's frame, metres: the pose its skin is bound in."""
    offsets = motion.skeleton.offsets
    rest = np.zeros_like(offsets)
    for j, p in enumerate(motion.parents):
        rest[j] = offsets[j] + (rest[p] if p >= 0 else 0.0)
    return expected_positions(replace(motion, positions=rest[None]), motion.metres_per_unit())[0]


def chain(n_joints: int = 300) -> Motion:
    """A made-up chain of more joints than an unsigned byte can index, two frames, in metres."""
    steps = np.random.default_rng(5).normal(scale=0.05, size=(2, n_joints, 3))
    return Motion(np.cumsum(steps, axis=1), [f"j{i}" for i in range(n_joints)], np.arange(n_joints) - 1, 30.0, "m",
                  "z")


def export(motion, tmp_path: Path, **opts) -> Glb:
    out = tmp_path / "out.glb"
    formats.write(motion, out, **opts)  # through the registry: the "glb" writer format
    return Glb(out)


# ------------------------------------------------------------------------------------------------- the tests
@pytest.mark.parametrize("path, scale", [(XIA, UNIT_TO_METRES["xia"]), (BANDAI, 0.01)])  # the units read
def test_bvh_export_plays_back_the_source_positions(tmp_path, path, scale):
    motion = formats.read(path)
    glb = export(motion, tmp_path)
    doc = glb.doc
    assert [n["name"] for n in doc["nodes"][:motion.n_joints]] == motion.joint_names  # one node per joint, in order
    assert doc["scenes"][0]["nodes"] == [0, motion.n_joints]  # the root joint and the skinned mesh
    times = {tuple(t) for t, _ in glb.channels().values()}
    assert len(times) == 1
    (time_axis,) = times
    assert len(time_axis) == motion.n_frames
    assert time_axis[-1] == pytest.approx(motion.duration, rel=1e-6)
    acc = doc["accessors"][doc["animations"][0]["samplers"][0]["input"]]
    assert acc["max"][0] == pytest.approx(motion.duration, rel=1e-6)
    rotation_channels = [node for node, kind in glb.channels() if kind == "rotation"]
    assert len(rotation_channels) >= motion.n_joints - 8  # BVH rotations animate (nearly) every joint
    expected = expected_positions(motion, scale)
    height = np.ptp(expected[..., 1])
    for frame in (0, motion.n_frames // 2, motion.n_frames - 1):
        positions, _ = glb.world(frame)
        np.testing.assert_allclose(positions[:motion.n_joints], expected[frame], atol=1e-5 * height + 1e-6)


def bind_pose(glb: Glb) -> np.ndarray:
    """[J, 4, 4] the joint nodes' world matrices in the bind pose (the inverses of the inverse bind matrices)."""
    inverse_bind = glb.accessor(glb.doc["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    return np.linalg.inv(inverse_bind.astype(np.float64))


def turns_from_bind(glb: Glb, frame: int) -> np.ndarray:
    """[J, 3, 3] each joint node's world rotation at `frame` relative to its bind pose."""
    _, rotations = glb.world(frame)
    n_joints = len(glb.doc["skins"][0]["joints"])
    return rotations[:n_joints] @ np.swapaxes(bind_pose(glb)[:, :3, :3], -1, -2)


def test_bvh_rotations_are_the_channels(tmp_path):
    """Not only positions: a joint turns from its bind pose as its BVH local rotation turns it from the rest pose
    (up to the axis change)."""
    motion = formats.read(XIA)
    glb = export(motion, tmp_path)
    j = motion.joint_index("LeftForeArm")
    p = motion.parents[j]
    order = motion.skeleton.rotation_orders[j]
    frame = 40
    turns = turns_from_bind(glb, frame)
    np.testing.assert_allclose(turns[p].T @ turns[j], euler_to_matrix(motion.rotations[frame, j], order), atol=1e-6)


@pytest.mark.parametrize("path", [XIA, BANDAI, MHAD_SKELETON])
def test_each_node_points_its_y_axis_along_its_bone(tmp_path, path):
    """glTF importers take a node's +Y as its bone (Blender's default "Bone Dir": a bone's tip is on its node's +Y):
    in the bind pose each joint's +Y runs to its one child, the mean of its children or its End Site, and a joint
    whose bone has no length (CMU's LHipJoint at the hips) goes on as its parent's. Blender showed every bone of
    dlord's GLB pointing straight up, the legs through the body, when the nodes kept the BVH's axes."""
    motion = formats.read(path)
    bind = bind_pose(export(motion, tmp_path))
    heads, axes = bind[:, :3, 3], bind[:, :3, :3]
    sites = motion.skeleton.end_sites if motion.skeleton is not None else [None] * motion.n_joints
    checked = 0
    for j in range(motion.n_joints):
        children = np.flatnonzero(motion.parents == j)
        if sites[j] is not None:
            bone = axes[j] @ (Y_UP_FROM_Z_UP @ up_rotation(motion.up_axis) @ sites[j])  # rest axes are the world's
        else:
            bone = heads[children].mean(0) - heads[j] if len(children) else np.zeros(3)
        if np.linalg.norm(bone) > 1e-6:
            np.testing.assert_allclose(axes[j][:, 1], bone / np.linalg.norm(bone), atol=2e-5)  # float32 file
            checked += 1
        elif motion.parents[j] >= 0:
            np.testing.assert_allclose(axes[j][:, 1], axes[motion.parents[j]][:, 1], atol=1e-6)
    assert checked > motion.n_joints // 2


def test_positions_with_bones_get_rotations_that_follow_the_bones(tmp_path):
    motion = formats.read(MHAD_SKELETON)
    assert motion.skeleton is None and len(motion.parents) == motion.n_joints
    glb = export(motion, tmp_path)
    assert [n["name"] for n in glb.doc["nodes"][:motion.n_joints]] == motion.joint_names
    assert motion.units == "cm"
    expected = expected_positions(motion, 0.01)
    first, _ = glb.world(0)
    for frame in (0, 75, motion.n_frames - 1):
        positions, _ = glb.world(frame)
        rotations = turns_from_bind(glb, frame)
        np.testing.assert_allclose(positions[:motion.n_joints], expected[frame], atol=1e-6)  # float32: ~1e-7 of 1 m
        for j in range(motion.n_joints):  # a joint with one bone turns that bone from rest onto its direction now
            children = np.flatnonzero(motion.parents == j)
            if len(children) == 1:
                c = children[0]
                rest, now = first[c] - first[j], positions[c] - positions[j]
                if np.linalg.norm(rest) > 1e-6:
                    turned = rotations[j] @ rest
                    cosine = turned @ now / (np.linalg.norm(turned) * np.linalg.norm(now))
                    assert cosine > 1 - 1e-6
    assert any(kind == "rotation" for _, kind in glb.channels())
    bound = np.concatenate([joints for _, joints in glb.skinned(0).values()])
    assert set(bound) == set(motion.parents[1:])  # every joint with a bone carries it, and no other


@pytest.mark.parametrize("ext", ["csv", "trc", "c3d"])
def test_a_tree_listed_child_before_parent_plays_back_every_joint(tmp_path, ext):
    """A point file may list a valid joint tree in any order (here the MHAD skeleton reversed: every parent after
    its children); the export walks it parents first (it raised check_parents' ValueError) and each joint's node
    plays back that joint's positions."""
    motion = formats.read(MHAD_SKELETON)
    last = motion.n_joints - 1
    parents = np.array([-1 if p < 0 else last - p for p in motion.parents[::-1]])
    assert (parents > np.arange(motion.n_joints)).sum() == motion.n_joints - 1
    reversed_path = tmp_path / f"reversed.{ext}"
    formats.write(Motion(motion.positions[:, ::-1], motion.joint_names[::-1], parents, motion.fps, motion.units,
                         motion.up_axis), reversed_path)
    read = formats.read(reversed_path)
    assert read.joint_names == motion.joint_names[::-1] and np.array_equal(read.parents, parents)
    result = CliRunner().invoke(cli, ["export", str(reversed_path), "-o", str(tmp_path / "out.glb")])
    assert result.exit_code == 0, result.output
    glb = Glb(tmp_path / "out.glb")
    names = [node["name"] for node in glb.doc["nodes"][:read.n_joints]]
    assert sorted(names) == sorted(read.joint_names)
    assert glb.doc["scenes"][0]["nodes"] == [names.index("Hips"), read.n_joints]
    node_of = [names.index(name) for name in read.joint_names]
    expected = expected_positions(read, read.metres_per_unit())
    for frame in (0, read.n_frames - 1):
        positions, _ = glb.world(frame)
        np.testing.assert_allclose(positions[node_of], expected[frame], atol=1e-6)


def test_a_tree_with_a_cycle_is_refused_in_one_line(tmp_path):
    """A file's cycle is refused where it is read (`formats.read`); a Motion made in code is refused by the export."""
    motion = formats.read(MHAD_SKELETON)
    hips, spine = motion.joint_index("Hips"), motion.joint_index("spine")
    cyclic = tmp_path / "cyclic.csv"
    formats.write(motion, cyclic)
    text = cyclic.read_text()
    listed = " ".join(map(str, motion.parents))
    assert motion.parents[spine] == hips and f"# parents: {listed}\n" in text
    cyclic.write_text(text.replace(listed, " ".join(map(str, np.where(np.arange(motion.n_joints) == hips, spine,
                                                                       motion.parents)))))
    for command in ("export", "convert"):
        result = CliRunner().invoke(cli, [command, str(cyclic), "-o", str(tmp_path / "out.glb")])
        assert result.exit_code == 1 and "Traceback" not in result.output
        assert result.output == f"dlord: error: {cyclic}: joint tree: 'spine' is its own ancestor (a cycle)\n"
        assert not (tmp_path / "out.glb").exists()
    looped = replace(motion, parents=np.where(np.arange(motion.n_joints) == hips, spine, motion.parents))
    with pytest.raises(FormatError, match=f"the joint tree has a cycle: {motion.n_joints} joints never reach a root "
                                          r"\(Hips, spine, spine1, spine2, \.\.\.\)"):
        write_glb(looped, tmp_path / "out.glb")


@pytest.mark.parametrize("case", ["xia", "bandai", "dash", "positions", "300 joints"])
def test_the_skin_moves_the_mesh_as_rigid_bones_on_the_joint_nodes(tmp_path, case):
    """The joint nodes are the skin (the root its skeleton), bound in the BVH rest pose or a position motion's first
    frame; the one skinned mesh sits at the scene root, and glTF's skinning equation puts every capsule where a rigid
    copy of its bone geometry on its joint's node is (within 1e-5 m), at the first and the last frame."""
    motion = {"xia": lambda: formats.read(XIA), "bandai": lambda: formats.read(BANDAI),
              "dash": lambda: formats.read(DASH), "positions": lambda: formats.read(MHAD_SKELETON), "300 joints": chain}[case]()
    n_joints = motion.n_joints
    glb = export(motion, tmp_path)
    doc = glb.doc
    (skin,) = doc["skins"]
    assert skin["joints"] == list(range(n_joints)) and skin["skeleton"] == 0
    assert [i for i, node in enumerate(doc["nodes"]) if "mesh" in node or "skin" in node] == [n_joints]
    assert doc["scenes"][0]["nodes"] == [0, n_joints]  # the mesh node under no joint: its transform is ignored
    inverse_bind = glb.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)
    assert len(inverse_bind) == n_joints and np.array_equal(inverse_bind[:, 3], np.tile([0.0, 0, 0, 1], (n_joints, 1)))
    bind = (rest_positions(motion) if motion.skeleton is not None
            else expected_positions(motion, motion.metres_per_unit())[0])
    np.testing.assert_allclose(np.linalg.inv(inverse_bind)[:, :3, 3], bind, atol=1e-5)

    for primitive in doc["meshes"][0]["primitives"]:
        joints, weights = (primitive["attributes"][key] for key in ("JOINTS_0", "WEIGHTS_0"))
        assert doc["accessors"][joints]["componentType"] == (5121 if n_joints <= 256 else 5123)
        assert glb.accessor(joints).max() < n_joints
        np.testing.assert_allclose(glb.accessor(weights).sum(axis=1), 1.0, atol=1e-6)
    bones = _bone_meshes(rig(motion))  # joint -> {side: its capsules in its own frame}
    for frame in (0, motion.n_frames - 1):
        positions, rotations = glb.world(frame)
        skinned = glb.skinned(frame)
        assert {(int(j), side) for side, (_, joints) in skinned.items() for j in joints} == {
            (j, side) for j, by_side in bones.items() for side in by_side}
        for side, (vertices, joints) in skinned.items():
            for j in np.unique(joints):
                rigid = bones[j][side].vertices @ rotations[j].T + positions[j]
                np.testing.assert_allclose(vertices[joints == j], rigid, rtol=0, atol=1e-5)


def test_markers_without_bones_animate_translations_only(tmp_path):
    motion = formats.read(MARKERS)
    assert len(motion.parents) == 0 and np.isnan(motion.positions).any()
    glb = export(motion, tmp_path)
    assert len(glb.doc["nodes"]) == motion.n_joints
    assert sorted(glb.doc["scenes"][0]["nodes"]) == list(range(motion.n_joints))
    assert {kind for _, kind in glb.channels()} == {"translation"}
    assert "skins" not in glb.doc and all("mesh" in node for node in glb.doc["nodes"])  # no tree to skin: spheres
    scale = motion.metres_per_unit()
    expected = expected_positions(motion, scale)
    for frame in (0, motion.n_frames - 1):
        positions, _ = glb.world(frame)
        seen = np.isfinite(expected[frame]).all(axis=1)
        np.testing.assert_allclose(positions[seen], expected[frame][seen], atol=1e-5)
        assert np.isfinite(positions).all()  # gaps are filled, never NaN in the file
    assert glb.doc["extras"]["mode"].startswith("translations only")


def test_mesh_geometry_is_valid_and_trimesh_reads_it(tmp_path):
    motion = formats.read(XIA)
    glb = export(motion, tmp_path)
    materials = {m["name"] for m in glb.doc["materials"]}
    assert materials == {"left", "right", "centre"}
    for mesh in glb.doc["meshes"]:
        for primitive in mesh["primitives"]:
            vertices = glb.accessor(primitive["attributes"]["POSITION"])
            normals = glb.accessor(primitive["attributes"]["NORMAL"])
            indices = glb.accessor(primitive["indices"])
            assert len(vertices) == len(normals) and indices.max() < len(vertices) and len(indices) % 3 == 0
            np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
            acc = glb.doc["accessors"][primitive["attributes"]["POSITION"]]
            np.testing.assert_allclose(acc["min"], vertices.min(0), rtol=1e-6)
    import trimesh

    logging.getLogger("trimesh").setLevel(logging.CRITICAL)  # it logs about missing scipy while loading
    scene = trimesh.load(tmp_path / "out.glb", force="scene")
    assert len(scene.geometry) == sum(len(m["primitives"]) for m in glb.doc["meshes"])
    # trimesh ignores the skin: it places the mesh as bound, around the joints of the BVH's rest pose.
    expected = rest_positions(motion)
    bounds = scene.bounds
    assert np.all(bounds[0] <= expected.min(0) + 1e-3) and np.all(bounds[1] >= expected.max(0) - 1e-3)
    assert np.all(bounds[1] - bounds[0] < 1.2 * np.ptp(expected, axis=0) + 0.2 * np.ptp(expected))


def test_quaternions_round_trip_and_stay_continuous():
    rng = np.random.default_rng(3)
    matrices = euler_to_matrix(rng.uniform(-180, 180, (500, 3)), "ZXY")
    q = matrix_to_quaternion(matrices)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.array([quaternion_matrix(v) for v in q]), matrices, atol=1e-9)
    np.testing.assert_allclose(quaternion_to_matrix(-2.5 * q), matrices, atol=1e-12)  # any sign, any length
    spin = euler_to_matrix(np.stack([np.linspace(0, 720, 200), np.zeros(200), np.zeros(200)], 1), "ZXY")
    smooth = continuous(matrix_to_quaternion(spin))
    assert np.all(np.sum(smooth[1:] * smooth[:-1], axis=1) > 0.99)


def test_bad_exports(tmp_path):
    motion = formats.read(XIA)
    with pytest.raises(FormatError, match="stdout"):
        formats.write(motion, "-", format="glb")
    with pytest.raises(FormatError, match="unknown units 'furlong'"):
        formats.write(motion, tmp_path / "x.glb", units="furlong")
    assert not list(tmp_path.iterdir())  # nothing half-written
    export(motion, tmp_path)
    with pytest.raises(FormatError, match="no reader"):  # a write-only format
        formats.read(tmp_path / "out.glb")


def test_cli_export(tmp_path):
    runner = CliRunner()
    out = tmp_path / "walk.glb"
    result = runner.invoke(cli, ["export", str(BANDAI), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == str(out)
    assert "22 joints, 37 frames" in result.stderr and "rotations from the BVH" in result.stderr
    assert len(Glb(out).doc["skins"][0]["joints"]) == 22
    wrong = runner.invoke(cli, ["export", str(BANDAI), "-o", str(tmp_path / "walk.gltf")])
    assert wrong.exit_code == 1 and ".glb" in wrong.output
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    broken = runner.invoke(cli, ["export", str(bad), "-o", str(tmp_path / "b.glb")])
    assert broken.exit_code == 1 and "broken.bvh" in broken.output and "Traceback" not in broken.output
    assert not (tmp_path / "b.glb").exists()


def test_stylize_writes_a_skinned_glb_of_the_bvh_it_would_write(tmp_path):
    """`stylize -o out.glb` solves onto the content rig as for a BVH: the armature a DCC imports is the content
    file's, playing the restyled motion (the same as exporting the written BVH, to its text's precision)."""
    runner = CliRunner()
    common = ["stylize", "--style", "proud", "--content", str(XIA), "--quiet"]
    glb, bvh = tmp_path / "out.glb", tmp_path / "out.bvh"
    for out in (glb, bvh):
        result = runner.invoke(cli, common + ["-o", str(out)])
        assert result.exit_code == 0, result.output
    exported = tmp_path / "exported.glb"
    assert runner.invoke(cli, ["export", str(bvh), "-o", str(exported)]).exit_code == 0
    direct, via_bvh = Glb(glb), Glb(exported)
    content = formats.read(XIA)
    assert [n["name"] for n in direct.doc["nodes"][:content.n_joints]] == content.joint_names
    assert direct.doc["skins"][0]["joints"] == list(range(content.n_joints))
    frames = direct.doc["extras"]["frames"]
    assert frames == via_bvh.doc["extras"]["frames"] > content.n_frames // 2
    for frame in (0, frames // 2, frames - 1):
        np.testing.assert_allclose(direct.world(frame)[0], via_bvh.world(frame)[0], atol=1e-5)
    for side, (vertices, _) in direct.skinned(frames - 1).items():
        np.testing.assert_allclose(vertices, via_bvh.skinned(frames - 1)[side][0], atol=1e-5)
