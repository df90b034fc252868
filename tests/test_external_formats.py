"""Real files from other labs and tools (issue #15): the reading options, the py-c3d fallback, odd TRC headers,
up axes that survive a conversion, End Sites in point formats, FBX in, HumanML3D joint arrays."""
from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats import FormatError
from dlord.formats.files.bvh import read_bvh
from dlord.formats.files.c3d import _parse
from dlord.formats.files.read_options import ReadOptions

from tests.fbx_ascii import write_fbx

READING_COMMANDS = ["info", "convert", "preprocess", "render", "export", "view", "stylize", "encode", "sample"]


@pytest.fixture
def external(fixtures):
    return fixtures / "external"


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


# ------------------------------------------------------------------------------------------------ reading options
@pytest.mark.parametrize("command", READING_COMMANDS)
def test_every_reading_command_offers_the_reading_options(command):
    text = run(command, "--help").output
    for option in ("--allow-truncated", "--markers", "--units", "--up"):
        assert option in text, f"dlord {command} lacks {option}"


def test_truncated_c3d_is_refused_naming_the_cli_option_and_read_with_it(external):
    path = external / "ezc3d_Optotrak.c3d"
    refused = run("info", path)
    assert refused.output.strip() == (f"dlord: error: {path}: truncated: header promises 1149 frames, file holds 29 "
                                      "(pass --allow-truncated to read the 29 it holds)")  # (no API keyword)
    assert refused.exit_code == 1
    motion = ReadOptions(allow_truncated=True).read(path)
    assert motion.n_frames == 29 and motion.meta["truncated"] == (1149, 29)
    shown = json.loads(run("info", "--allow-truncated", "--json", path).output)
    assert shown["frames"] == 29


def test_truncated_trc_reads_with_the_option(external):
    path = external / "pyc3dtools_Walking01_head40.trc"
    with pytest.raises(FormatError, match=r"\(pass --allow-truncated to read the 40 it holds\)$") as refused:
        formats.read(path)
    assert "allow_truncated" not in str(refused.value)
    motion = ReadOptions(allow_truncated=True).read(path)
    assert motion.n_frames == 40 and motion.n_joints == 16 and motion.meta["truncated"] == (375, 40)



def test_a_lower_body_trc_stands_along_its_own_up_axis(external):
    """A lab's lower-body marker set (pelvis and legs, no humanoid to map) in an OpenSim TRC is Y-up, as its ASIS
    stand above its ankles: it was read Z-up (lying down: rendered, converted and written so)."""
    motion = ReadOptions(allow_truncated=True).read(external / "pyc3dtools_Walking01_head40.trc")
    assert (motion.up_axis, motion.meta["up_guessed"]) == ("y", "y")
    asis = motion.positions[:, [motion.joint_names.index("LASI"), motion.joint_names.index("RASI")]].mean(axis=1)
    heels = motion.positions[:, [motion.joint_names.index("LHEE"), motion.joint_names.index("RHEE")]].mean(axis=1)
    assert np.all(asis[:, 1] - heels[:, 1] > 700)  # mm: the pelvis above the feet along Y

def test_model_output_only_c3d_needs_markers_all(external):
    path = external / "btk_others_Analysis.c3d"
    refused = run("info", path)
    assert refused.exit_code == 1 and "(pass --markers all to keep them)" in refused.output
    assert "markers='all'" not in refused.output
    motion = ReadOptions(markers="all").read(path)
    assert motion.n_joints > 0 and "excluded_points" not in motion.meta
    chosen = ReadOptions(markers=",".join(motion.joint_names[:2])).read(path)
    assert chosen.joint_names == motion.joint_names[:2]


def test_units_and_up_override_what_the_file_says(external):
    path = external / "osim_subject01_walk1_head40.trc"
    default = ReadOptions(allow_truncated=True).read(path)  # its lab markers map: the head stands along Y
    assert (default.up_axis, default.units, default.meta["up_guessed"]) == ("y", "mm", "y")
    shown = json.loads(run("info", "--allow-truncated", "--up", "y", "--units", "m", "--json", path).output)
    assert (shown["up_axis"], shown["units"]) == ("y", "m")
    # OpenSim's walk is Y-up: the vertical spread of the markers (a standing body) is along Y
    spread = np.nanmax(default.positions[0], axis=0) - np.nanmin(default.positions[0], axis=0)
    assert int(np.argmax(spread)) == 1


# ------------------------------------------------------------------------------------------------ C3D fallback
def test_c3d_that_ezc3d_rejects_is_read_by_py_c3d(external):
    path = external / "btk_sample13_golfswing.c3d"
    with pytest.raises(Exception, match="OFFSET"):
        _parse(path, parser="ezc3d")
    motion = formats.read(path)
    assert motion.meta["parser"] == "py-c3d" and "OFFSET" in motion.meta["fallback"]
    assert motion.n_frames == 514 and np.isfinite(motion.positions).any()


def test_slow_ezc3d_is_cut_short_and_py_c3d_reads(shared_data):
    path = shared_data / "external_markers" / "btk_sample22_BKINtechnologies.c3d"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    motion = formats.read(path, ezc3d_timeout=1.0)
    assert motion.meta["parser"] == "py-c3d" and "timed out after 1 s" in motion.meta["fallback"]
    assert motion.n_frames == 5065


def test_every_external_marker_file_reads_with_the_cli_options(shared_data):
    folder = shared_data / "external_markers"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".c3d", ".trc"))
    assert len(paths) >= 8
    for path in paths:
        result = run("info", "--allow-truncated", "--markers", "all", "--json", path)
        assert result.exit_code == 0, f"{path.name}: {result.output}"
        assert json.loads(result.output)["frames"] > 0


# ------------------------------------------------------------------------------------------------ TRC headers
def test_trc_with_doubled_tabs_in_the_header(external):
    path = external / "osim_motion_capture_walk_head40.trc"
    motion = ReadOptions(allow_truncated=True).read(path)
    assert (motion.fps, motion.n_joints, motion.units, motion.n_frames) == (100.0, 41, "mm", 40)
    assert motion.joint_names[:2] == ["R.Shoulder", "L.Shoulder"]
    first_row = path.read_text().splitlines()[6].split("\t")
    assert np.allclose(motion.positions[0, 0], [float(v) for v in first_row[2:5]])


# ------------------------------------------------------------------------------------------- conversions keep things
def test_bvh_to_c3d_keeps_the_up_axis_and_the_end_sites(fixtures, tmp_path):
    source = fixtures / "bvh" / "angry_18_000.bvh"
    out = tmp_path / "out.c3d"
    assert run("convert", source, "-o", out).exit_code == 0
    written = formats.read(out)
    with_sites = read_bvh(source, end_sites=True)
    assert written.up_axis == "y" == json.loads(run("info", "--json", out).output)["up_axis"]
    assert written.joint_names == with_sites.joint_names and any(n.endswith("_End") for n in written.joint_names)
    assert written.units == "mm"  # Xia units are no C3D unit: in mm, the same metres
    assert np.allclose(written.positions * 0.001, with_sites.positions * with_sites.metres_per_unit(), atol=1e-6)


def test_bvh_to_csv_and_trc_keep_the_end_sites(fixtures, tmp_path):
    source = fixtures / "bvh" / "angry_18_000.bvh"
    with_sites = read_bvh(source, end_sites=True)
    for suffix in ("csv", "trc"):
        out = tmp_path / f"out.{suffix}"
        assert run("convert", source, "-o", out).exit_code == 0
        written = formats.read(out)
        assert written.joint_names == with_sites.joint_names
        assert written.units == {"csv": "xia", "trc": "mm"}[suffix]  # a TRC in a unit other tools read
        assert np.allclose(written.positions * written.metres_per_unit(),
                           with_sites.positions * with_sites.metres_per_unit(), atol=1e-6)


# ----------------------------------------------------------------------------------------------------------- FBX
def _by_name(motion, names):
    return motion.positions[:, [motion.joint_names.index(n) for n in names]]


def test_fbx_reads_and_converts_to_bvh_on_the_same_positions(fixtures, tmp_path):
    pytest.importorskip("ufbx", reason="FBX needs the ufbx package (pip install 'dlord[fbx]')")
    for name, joints, frames, fps in (("assimp_huesitos.fbx", 11, 40, 25.0),
                                      ("assimp_animation_with_skeleton.fbx", 17, 21, 24.0)):
        path = fixtures / "fbx" / name
        motion = formats.read(path)
        assert (motion.n_joints, motion.n_frames, motion.fps, motion.units, motion.up_axis) == (
            joints, frames, fps, "cm", "y")
        assert (motion.parents >= 0).sum() == joints - 1 and np.ptp(motion.positions, axis=0).max() > 0  # it moves
        out = tmp_path / f"{path.stem}.bvh"
        result = run("convert", path, "-o", out)
        assert result.exit_code == 0, result.output
        bvh = read_bvh(out)
        error = np.abs(_by_name(bvh, motion.joint_names) - motion.positions).max()
        assert error < 1e-4 * motion.meta["height"]


def test_fbx_rest_pose_agrees_with_assimp(fixtures):
    pytest.importorskip("ufbx", reason="FBX needs the ufbx package (pip install 'dlord[fbx]')")
    assimp = pytest.importorskip("assimp_py", reason="the second reader, assimp-py, is not installed")
    path = fixtures / "fbx" / "assimp_huesitos.fbx"  # its take starts in the rest pose
    world = {}

    def walk(node, parent):
        matrix = parent @ np.asarray(node.transformation, float).reshape(4, 4)
        world.setdefault(node.name, matrix[:3, 3])
        for child in node.children:
            walk(child, matrix)

    walk(assimp.import_file(str(path), assimp.Process_Triangulate).root_node, np.eye(4))
    motion = formats.read(path)
    expected = np.array([world[n] for n in motion.joint_names])
    assert np.abs(motion.positions[0] - expected).max() < 1e-4 * motion.meta["height"]


def test_geno_fbx_matches_its_bvh(shared_data, tmp_path):
    pytest.importorskip("ufbx", reason="FBX needs the ufbx package (pip install 'dlord[fbx]')")
    folder = shared_data / "external_fbx"
    if not (folder / "lafan1resolved_Geno_bind.fbx").exists():
        pytest.skip(f"{folder} has no Geno_bind.fbx")
    fbx = formats.read(folder / "lafan1resolved_Geno_bind.fbx")
    bvh = read_bvh(folder / "lafan1resolved_Geno_bind.bvh")
    assert set(fbx.joint_names) == set(bvh.joint_names) and fbx.n_joints == 75
    height = bvh.meta["height"]
    assert np.abs(_by_name(bvh, fbx.joint_names) - fbx.positions).max() < 1e-4 * height
    out = tmp_path / "geno.bvh"
    assert run("convert", folder / "lafan1resolved_Geno_bind.fbx", "-o", out).exit_code == 0
    assert np.abs(_by_name(read_bvh(out), fbx.joint_names) - fbx.positions).max() < 1e-4 * height


def test_an_animated_mixamo_fbx_reads_every_time_on_its_rig(fixtures, tmp_path):
    """The binding crashed where an evaluated scene went before its node wrappers: `dlord convert` of this 69-frame
    take failed about one run in two ("FBX parser crashed (signal 11, SIGSEGV): the file is corrupt")."""
    pytest.importorskip("ufbx", reason="FBX needs the ufbx package (pip install 'dlord[fbx]')")
    bvh = read_bvh(fixtures / "rigs" / "bvhpython_test_freebvh.bvh")
    path = write_fbx(bvh, tmp_path / "mixamo_take.fbx")
    for k in range(16):  # (it fell with the address layout: one run is not enough to see it)
        result = run("convert", path, "-o", tmp_path / f"take{k}.bvh")
        assert result.exit_code == 0, result.output
    fbx = formats.read(path)
    assert (fbx.n_frames, fbx.fps, fbx.units, fbx.up_axis) == (69, 30.0, "cm", "y")
    assert np.abs(_by_name(bvh, fbx.joint_names) - fbx.positions).max() < 1e-5 * bvh.meta["height"]


def test_fbx_errors_are_one_line(fixtures, tmp_path, monkeypatch):
    garbage = tmp_path / "garbage.fbx"
    garbage.write_bytes(b"Kaydara FBX Binary  \x00" + bytes(range(256)) * 8)
    import importlib.util

    if importlib.util.find_spec("ufbx") is not None:
        result = run("info", garbage)
        assert result.exit_code == 1 and result.output.startswith(f"dlord: error: {garbage}: not a valid FBX file")
        assert result.output.count("\n") == 1
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ufbx" else real_find_spec(name, *a))
    with pytest.raises(FormatError, match=r"pip install 'dlord\[fbx\]'"):
        formats.read(fixtures / "fbx" / "assimp_huesitos.fbx")


# ------------------------------------------------------------------------------------------- HumanML3D joint arrays
def test_humanml3d_joint_array_reads_on_the_smpl_tree(fixtures, tmp_path):
    from dlord.formats.files.npy_joints import SMPL_JOINTS

    path = fixtures / "npy" / "mhad_s01_a01_smpl22.npy"
    motion = formats.read(path)
    assert motion.joint_names == SMPL_JOINTS[:22] and (motion.fps, motion.units, motion.up_axis) == (20.0, "m", "y")
    assert np.array_equal(motion.positions, np.load(path))
    # the SMPL tree fits the body: every bone keeps its length through the clip (a wrong parent would not)
    lengths = np.linalg.norm(motion.positions[:, 1:] - motion.positions[:, motion.parents[1:]], axis=2)
    assert (np.ptp(lengths, axis=0) < 0.01).all() and (lengths > 0.02).all()
    shown = json.loads(run("info", "--json", "--up", "z", path).output)
    assert shown["joints"][0] == "pelvis" and shown["up_axis"] == "z" and shown["hierarchy"]
    features = tmp_path / "vecs.npy"
    np.save(features, np.zeros((10, 263), np.float32))
    with pytest.raises(FormatError, match=r"\[T, 22, 3\].*new_joints"):
        formats.read(features)
    pickled = tmp_path / "objects.npy"
    np.save(pickled, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="not a plain numeric"):
        formats.read(pickled)


def test_preprocess_passes_the_reading_options_to_its_workers(external, tmp_path):
    import shutil

    for who in ("ann", "bob"):
        (tmp_path / "tree" / who / "walk").mkdir(parents=True)
        shutil.copy(external / "pyc3dtools_Walking01_head40.trc", tmp_path / "tree" / who / "walk" / f"{who}.trc")
    args = ["preprocess", tmp_path / "tree", "-o", tmp_path / "c.h5", "--layout", "folder", "--frames", 16,
            "--hips", "LASI,RASI", "--workers", 2, "--quiet", "--json"]
    refused = run(*args)
    assert refused.exit_code == 1 and "--allow-truncated" in refused.output and not (tmp_path / "c.h5").exists()
    summary = json.loads(run(*args, "--allow-truncated", "--units", "m").output)
    assert summary["clips"] == 2 and summary["units"] == "m" and not summary["skipped"]
