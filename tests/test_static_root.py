"""Static root markers (Bandai-Namco's `joint_Root`, a root at the world origin that never moves): the rule in
`skeleton.static_root_markers`, and that render and glTF export leave the false bone to the hips out."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from dlord import formats
from dlord.formats.body.skeleton import drop_static_roots, static_root_markers
from dlord.formats.draw.render import render
from dlord.formats.files.gltf import write_glb

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "tests" / "fixtures" / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"
XIA = ROOT / "tests" / "fixtures" / "bvh" / "neutral_18_000.bvh"
MHAD = ROOT / "tests" / "fixtures" / "markers" / "skl_s01_a01_r01_pos_head150.csv"


def test_rule_finds_the_bandai_root_and_nothing_else():
    bandai = formats.read(BANDAI)
    assert static_root_markers(bandai.positions, bandai.parents).tolist() == [True] + [False] * 21
    assert static_root_markers(bandai.positions[:1], bandai.parents)[0]  # a one-frame T-pose: at the origin
    for path in (XIA, MHAD):
        motion = formats.read(path)
        assert not static_root_markers(motion.positions, motion.parents).any()
    # Hips held still by a root-centred clip are a body joint: several children, rigid bones.
    xia = formats.read(XIA)
    centred = xia.positions - xia.positions[:, :1]
    assert not static_root_markers(centred, xia.parents).any()
    # A still root with one child at a fixed distance is a bone (e.g. a hips -> spine chain held in place).
    two = np.zeros((5, 2, 3))
    two[:, 1] = [0.0, 1.0, 0.0]
    two[:, 0] = [0.3, 0.0, 0.0]
    assert not static_root_markers(two, np.array([-1, 0])).any()
    two[:, 1, 0] = np.linspace(0, 1, 5)  # the child wanders: the link is no bone
    assert static_root_markers(two, np.array([-1, 0])).tolist() == [True, False]


def test_drop_static_roots_relinks_the_hips_as_root():
    bandai = formats.read(BANDAI)
    dropped = drop_static_roots(bandai)
    assert dropped.joint_names == bandai.joint_names[1:] and dropped.parents[0] == -1
    np.testing.assert_array_equal(dropped.positions, bandai.positions[:, 1:])
    xia = formats.read(XIA)
    assert drop_static_roots(xia) is xia


def test_render_draws_no_bone_to_the_origin(tmp_path):
    bandai = formats.read(BANDAI)
    # Move the body away from the origin: a drawn joint_Root bone would be long and change the framing.
    bandai.positions[:, 1:] += np.array([300.0, 0.0, 300.0], np.float32)
    hips_only = bandai.subset(bandai.joint_names[1:])
    render([bandai], tmp_path / "with_root.png", keyframes=2, size=(300, 220))
    render([hips_only], tmp_path / "without.png", keyframes=2, size=(300, 220))
    a = np.asarray(Image.open(tmp_path / "with_root.png"))
    b = np.asarray(Image.open(tmp_path / "without.png"))
    np.testing.assert_array_equal(a, b)


def test_glb_keeps_the_root_node_but_draws_no_bone_from_it(tmp_path):
    from tests.test_gltf import Glb

    def bound(path) -> set[int]:  # the joints the skinned mesh has vertices on
        write_glb(formats.read(path), tmp_path / "out.glb")
        return {int(j) for _, joints in Glb(tmp_path / "out.glb").skinned(0).values() for j in joints}

    assert formats.read(BANDAI).joint_names[0] == "joint_Root"
    assert 0 not in bound(BANDAI) and {1, 2, 3} <= bound(BANDAI)  # hips, spine, chest still carry their bones
    assert 0 in bound(MHAD)  # an ordinary root keeps its bones
