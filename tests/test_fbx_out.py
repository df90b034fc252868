"""FBX out (`formats/files/fbx_writer.py`): what `convert`, `stylize` and `sample` write as .fbx reads back, with
dlord's own FBX reader (ufbx), on the same rig (joint names, order, tree), frames, rate, units and up axis, and at the
same joint world positions. Blender 4.2's import of such files is checked by hand (benchmarks/blender_check.py)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.files.bvh import read_bvh

pytest.importorskip("ufbx", reason="reading FBX back needs the ufbx package (pip install 'dlord[fbx]')")

TOLERANCE = 1e-4  # of the rig's height: keys are float32


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _same_rig(written, source, height: float) -> None:
    """`written` is `source`'s rig, frame for frame: the same joints in the same order and tree, units, up axis,
    frame count and Frame Time (an FBX's rate is the whole rate a BVH's rounded Frame Time stands for)."""
    assert written.joint_names == source.joint_names
    assert np.array_equal(written.parents, source.parents)
    assert (written.units, written.up_axis, written.n_frames) == (source.units, source.up_axis, source.n_frames)
    assert abs(1 / written.fps - 1 / source.fps) < 1e-6
    assert np.abs(written.positions - source.positions).max() < TOLERANCE * height


@pytest.mark.parametrize("name", ["bvh/angry_18_000.bvh",  # Xia: its own unit, 120.0048 fps
                                  "bvh/dataset-1_dash_normal_001.bvh",  # Bandai-Namco: a root above the hips
                                  "rigs/bvhpython_test_freebvh.bvh",  # Mixamo: 55 joints, fingers, colons in names
                                  "rigs/pybvh_test1.bvh",  # inches, Z up
                                  "rigs/fairmotion_pfnn_hierarchy.bvh"])  # metres
def test_a_bvh_converted_to_fbx_reads_back_on_its_rig(fixtures, tmp_path, name):
    source = fixtures / name
    out = tmp_path / "take.fbx"
    result = run("convert", source, "-o", out)
    assert result.exit_code == 0 and result.output == f"{out}\n", result.output
    assert [p.name for p in tmp_path.iterdir()] == ["take.fbx"]  # (written atomically: no temp file left)
    bvh = read_bvh(source)
    written = formats.read(out)
    _same_rig(written, bvh, bvh.meta["height"])
    assert written.meta["takes"] == ["take"]


@pytest.mark.parametrize("name", ["assimp_huesitos.fbx", "assimp_animation_with_skeleton.fbx"])
def test_a_real_fbx_converted_to_fbx_reads_back_the_same(fixtures, tmp_path, name):
    source = tmp_path / name
    shutil.copyfile(fixtures / "fbx" / name, source)
    out = tmp_path / "again.fbx"
    assert run("convert", source, "-o", out).exit_code == 0
    original = formats.read(source)
    _same_rig(formats.read(out), original, original.meta["height"])
    kept = source.read_bytes()
    refused = run("convert", source, "-o", source, "--force")  # an input is never overwritten, even with --force
    assert refused.exit_code == 1 and refused.output == (f"dlord: error: {source}: the output would overwrite the "
                                                         f"input {source}\n")
    assert source.read_bytes() == kept


def test_stylize_writes_fbx_content_as_an_fbx_on_its_rig_and_fbx_as_it_writes_bvh(fixtures, tmp_path, monkeypatch):
    """With no -o an FBX content clip's output is an .fbx on its own rig (all 55 joints of this Mixamo rig,
    fingers included, its bones); `-o out.fbx` of a BVH content clip is the motion `-o out.bvh` writes, at the rate
    its line says."""
    pytest.importorskip("torch")
    bvh = read_bvh(fixtures / "rigs" / "bvhpython_test_freebvh.bvh")
    monkeypatch.chdir(tmp_path)
    formats.write(bvh, "mixamo.fbx")
    content = formats.read("mixamo.fbx")
    result = run("stylize", "--style", "elderly", "--content", "mixamo.fbx", "-q")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mixamo.fbx", "mixamo_as_elderly.fbx"]
    written = formats.read("mixamo_as_elderly.fbx")
    assert written.joint_names == content.joint_names and len(written.joint_names) == 55
    assert np.array_equal(written.parents, content.parents)
    assert (written.units, written.up_axis) == (content.units, content.up_axis)
    assert np.abs(written.skeleton.offsets - content.skeleton.offsets)[1:].max() < 1e-4 * content.meta["height"]
    for ext in ("bvh", "fbx"):
        result = run("stylize", "--style", "elderly", "--content", fixtures / "bvh" / "angry_18_000.bvh",
                     "-o", f"out.{ext}", "--json")
        assert result.exit_code == 0, result.output
    as_bvh, as_fbx = read_bvh("out.bvh"), formats.read("out.fbx")
    _same_rig(as_fbx, as_bvh, as_bvh.meta["height"])
    assert json.loads(result.output)[0]["fps"] == as_fbx.fps == 120.0  # what the file holds (the BVH: 120.0048)


def test_sample_format_fbx_is_the_motion_of_format_bvh(tmp_path):
    pytest.importorskip("torch")
    for ext in ("bvh", "fbx"):
        result = run("sample", "--class", "elderly", "--content", "walk", "-n", "1", "--format", ext,
                     "-o", tmp_path / ext, "-q")
        assert result.exit_code == 0, result.output
    as_bvh = read_bvh(tmp_path / "bvh" / "elderly_walk_000.bvh")
    _same_rig(formats.read(tmp_path / "fbx" / "elderly_walk_000.fbx"), as_bvh, as_bvh.meta["height"])


def test_an_fbx_written_from_a_skinned_fbx_says_its_meshes_are_not_carried(fixtures, tmp_path):
    """A user's FBX character (its skin a mesh) converted or restyled comes back as the skeleton and its animation:
    said in one line on stderr, for convert and stylize alike, not for an FBX from a BVH (which had no mesh)."""
    source = tmp_path / "huesitos.fbx"
    shutil.copyfile(fixtures / "fbx" / "assimp_huesitos.fbx", source)
    assert formats.read(source).meta["meshes"] == 1
    converted = run("convert", source, "-o", tmp_path / "again.fbx")
    assert converted.exit_code == 0 and converted.stderr == (
        f"dlord: {tmp_path / 'again.fbx'}: the skeleton and its animation only: the mesh of {source} (its skin) "
        "is not written; import the take onto your character\n")
    assert formats.read(tmp_path / "again.fbx").meta["meshes"] == 0
    assert run("convert", source, "-o", tmp_path / "again.bvh").stderr == ""  # (a BVH holds no mesh: nothing lost)
    from_bvh = run("convert", fixtures / "rigs" / "bvhpython_test_freebvh.bvh", "-o", tmp_path / "rig.fbx")
    assert from_bvh.exit_code == 0 and from_bvh.stderr == ""
