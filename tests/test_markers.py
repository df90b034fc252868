"""Marker formats: C3D (isolated parser, storage variants, truncation), CSV variants, TRC, MHAD text, NPZ, gaps."""
from __future__ import annotations

import functools
import io
import os
import pickle
import re
import signal
import sys
import time

import ezc3d
import numpy as np
import pytest

from dlord import formats
from dlord.formats import FormatError, Motion
from dlord.formats.files.c3d import _parse, read_c3d
from dlord.formats.files.isolated import parse_isolated
from dlord.formats.files.csv_markers import MHAD_PARENTS
from dlord.formats.body.gaps import GapError, fill_gaps

C3D_ORG = "c3d_marker_samples/BTKData/C3DSamples/c3d.org"
PYOMECA = "c3d_marker_samples/pyomeca"


@pytest.fixture
def markers(fixtures):
    return fixtures / "markers"


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=True)


# --------------------------------------------------------------------------------------------------------- C3D
def test_c3d_storage_variants_read_identically(markers):
    pc, dec, sgi = (formats.read(markers / name) for name in ("pc_real.c3d", "DEC_INT.C3D", "sgi_real.c3d"))
    assert pc.positions.shape == (89, 36, 3)
    assert same(pc.positions, dec.positions) and same(pc.positions, sgi.positions)
    assert pc.joint_names == dec.joint_names == sgi.joint_names and pc.joint_names[:3] == ["RFT1", "RFT2", "RFT3"]
    assert pc.fps == dec.fps == sgi.fps == 50.0
    assert pc.units == "mm" and pc.up_axis == "z" and len(pc.parents) == 0
    assert (pc.meta["storage"], dec.meta["storage"]) == ("float", "int")
    assert (dec.meta["processor"], sgi.meta["processor"], sgi.meta["parser"]) == ("DEC", "MIPS", "py-c3d")


def test_c3d_sample01_int_and_real_identical(shared_data):
    real = formats.read(shared_data / C3D_ORG / "sample01/Eb015pr.c3d")
    integer = formats.read(shared_data / C3D_ORG / "sample01/Eb015pi.c3d")
    assert real.positions.shape == (450, 26, 3) and real.fps == 50.0
    assert same(real.positions, integer.positions)


def test_c3d_missing_samples_are_nan_where_residual_negative(markers):
    motion = formats.read(markers / "pc_real.c3d")
    residuals = ezc3d.c3d(str(markers / "pc_real.c3d"))["data"]["meta_points"]["residuals"][0].T
    missing = np.isnan(motion.positions)
    assert missing.any()
    assert np.array_equal(missing.all(axis=2), residuals < 0) and np.array_equal(missing.any(axis=2), residuals < 0)


def test_c3d_isolated_and_in_process_agree(markers):
    isolated = read_c3d(markers / "sgi_real.c3d")
    direct = read_c3d(markers / "sgi_real.c3d", isolate=False)
    assert same(isolated.positions, direct.positions) and isolated.joint_names == direct.joint_names


@pytest.mark.parametrize("name", ["pc_real.c3d", "sgi_real.c3d", "DEC_INT.C3D"])
def test_c3d_truncated_file_is_reported(markers, tmp_path, name):
    data = (markers / name).read_bytes()
    cut = tmp_path / name
    cut.write_bytes(data[:len(data) * 3 // 4])
    with pytest.raises(FormatError, match=r"truncated: header promises 89 frames, file holds (\d+) \(pass "
                                          r"--allow-truncated to read the \1 it holds\)$") as info:
        formats.read(cut)
    assert str(cut) in str(info.value)
    assert "allow_truncated" not in str(info.value)  # (the library's keyword, which a command-line user cannot pass)
    partial = formats.read(cut, allow_truncated=True)
    promised, found = partial.meta["truncated"]
    assert promised == 89 and 0 < found < 89 == formats.read(markers / name).n_frames
    assert partial.n_frames == found
    assert same(partial.positions, formats.read(markers / name).positions[:found])


def test_c3d_parser_crash_fails_only_that_file(markers, tmp_path):
    # One byte in the parameter section of a valid file makes ezc3d segfault (found by fuzzing).
    data = bytearray((markers / "pc_real.c3d").read_bytes())
    data[2674] = 67
    crash = tmp_path / "crash.c3d"
    crash.write_bytes(bytes(data))
    with pytest.raises(FormatError, match=r"C3D parser crashed \(signal 11") as info:
        parse_isolated(functools.partial(_parse, parser="ezc3d"), crash, timeout=60)
    assert str(info.value).startswith(str(crash))
    # py-c3d then reads what ezc3d crashed on; the crash is kept as the reason for the fallback
    rescued = formats.read(crash)
    assert rescued.meta["parser"] == "py-c3d" and rescued.meta["fallback"].startswith("ezc3d: C3D parser crashed")
    assert formats.read(markers / "pc_real.c3d").n_frames == 89  # this process is alive and still reads


def test_c3d_garbage_files_are_format_errors(markers, tmp_path):
    rng = np.random.default_rng(0)
    valid = (markers / "pc_real.c3d").read_bytes()
    cases = {
        "random.c3d": rng.bytes(4096),
        "header_then_garbage.c3d": valid[:512] + rng.bytes(8192),
        "garbage_parameters.c3d": valid[:516] + rng.bytes(400) + valid[916:],
        "tiny.c3d": b"\x02P",
    }
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(FormatError) as info:
            formats.read(path)
        assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_c3d_spawn_fallback_reports_crash(markers, tmp_path):
    """The path taken where os.fork does not exist (Windows): same results, same crash report."""
    from dlord.formats.files.isolated import _run_spawned

    good = pickle.loads(_run_spawned(_parse, markers / "sgi_real.c3d", timeout=60))
    assert good[0] == "ok" and same(good[1]["xyz"], _parse(markers / "sgi_real.c3d")["xyz"])
    data = bytearray((markers / "pc_real.c3d").read_bytes())
    data[2674] = 67
    (tmp_path / "crash.c3d").write_bytes(bytes(data))
    with pytest.raises(FormatError, match=r"C3D parser crashed \(signal 11, SIGSEGV\)"):
        _run_spawned(_parse, tmp_path / "crash.c3d", timeout=60)


def test_c3d_parse_timeout(markers):
    def hang(path):
        time.sleep(30)

    start = time.monotonic()
    with pytest.raises(FormatError, match="timed out after 0.5 s"):
        parse_isolated(hang, markers / "pc_real.c3d", timeout=0.5)
    assert time.monotonic() - start < 10


def test_c3d_model_outputs_excluded_by_default(shared_data):
    path = shared_data / "c3d_marker_samples/BTKData/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"
    default = formats.read(path)
    everything = formats.read(path, markers="all")
    assert everything.n_joints == 193
    assert "LKneeAngles" in everything.joint_names and "LKneeAngles" not in default.joint_names
    assert "LKneeAngles" in default.meta["excluded_points"] and "LAnklePower" in default.meta["excluded_points"]
    assert default.n_joints + len(default.meta["excluded_points"]) == 193 and "LASI" in default.joint_names
    # (in no group: restyled, the centre of mass rode a segment and its floor projection left the floor)
    assert {"CentreOfMass", "CentreOfMassFloor"} <= set(default.meta["excluded_points"])
    chosen = formats.read(path, markers=["RASI", "LASI"])
    assert chosen.joint_names == ["RASI", "LASI"]
    assert same(chosen.positions[:, 1], everything.positions[:, everything.joint_index("LASI")])
    with pytest.raises(FormatError, match="markers not in file: NOPE"):
        formats.read(path, markers=["NOPE"])


def test_c3d_writer_round_trip(markers, tmp_path):
    original = formats.read(markers / "pc_real.c3d", up_axis="y")
    assert original.up_axis == "y"
    out = tmp_path / "copy.c3d"
    formats.write(original, out)
    again = formats.read(out)
    assert same(again.positions, original.positions)
    assert again.joint_names == original.joint_names and again.fps == 50.0 and again.units == "mm"
    residuals = ezc3d.c3d(str(out))["data"]["meta_points"]["residuals"][0].T
    assert np.array_equal(residuals < 0, np.isnan(original.positions).any(axis=2))  # NaN written as residual -1
    assert [p.name for p in tmp_path.iterdir()] == ["copy.c3d"]  # no temporary left behind


def test_c3d_writer_more_than_255_labels(tmp_path):
    rng = np.random.default_rng(1)
    positions = rng.normal(size=(4, 300, 3)).astype(np.float32) * 100
    positions[2, 7] = np.nan
    motion = Motion(positions, [f"m{i}" for i in range(300)], [], fps=120.0, units="m")
    formats.write(motion, tmp_path / "many.c3d")
    again = formats.read(tmp_path / "many.c3d")
    assert again.joint_names == motion.joint_names and again.units == "m" and again.fps == 120.0
    assert same(again.positions, motion.positions)



@pytest.mark.filterwarnings("ignore:No analog data found")  # (py-c3d, of a points-only file)
def test_c3d_of_more_than_65535_frames_reads_back_whole_for_both_parsers(tmp_path):
    """Past 65535 frames the header's and POINT:FRAMES' 16-bit words overflow: a written clip of 66000 frames
    re-read as its first 65535 (dlord, ezc3d and py-c3d alike, no warning); it records its count in
    TRIAL:ACTUAL_START_FIELD / END_FIELD and POINT:LONG_FRAMES. Such a file written by py-c3d was read by ezc3d
    to its end, 16 frames of the last block's padding at the origin too."""
    import c3d

    frames = 66000
    positions = np.zeros((frames, 1, 3), np.float32)
    positions[:, 0, 0] = np.arange(frames)
    out = tmp_path / "long.c3d"
    formats.write(Motion(positions, ["a"], [], fps=100.0, units="mm"), out)
    with open(out, "rb") as handle:
        reader = c3d.Reader(handle)
        assert (reader.first_frame, reader.last_frame) == (1, frames)
        assert np.array_equal([p[0, 0] for _, p, _ in reader.read_frames()], positions[:, 0, 0])
    assert same(formats.read(out).positions, positions)
    writer = c3d.Writer(point_rate=100.0)
    writer.add_frames([(np.array([[x, 0, 0, 0, 0]], np.float32), np.zeros((0, 0))) for x in positions[:, 0, 0]])
    writer.set_point_labels(["a"])
    with open(tmp_path / "py-c3d.c3d", "wb") as handle:
        writer.write(handle)
    assert same(formats.read(tmp_path / "py-c3d.c3d").positions, positions)

# --------------------------------------------------------------------------------------------------------- CSV
def test_csv_mhad_skeletal_table(markers):
    motion = formats.read(markers / "skl_s01_a01_r01_pos_head150.csv")
    assert motion.positions.shape == (150, 30, 3)
    assert motion.meta["variant"] == "table" and motion.units == "cm" and motion.up_axis == "y"
    assert motion.fps == pytest.approx(480, abs=1)
    assert motion.joint_names[:4] == ["Hips", "spine", "spine1", "spine2"]
    assert motion.parents[motion.joint_index("RightShoulder")] == motion.joint_index("spine2")
    assert motion.parents[motion.joint_index("Hips")] == -1 and len(motion.bones) == 29
    lengths = np.linalg.norm(motion.positions[:, motion.bones[:, 1]] - motion.positions[:, motion.bones[:, 0]],
                             axis=2)
    assert lengths.std(axis=0).max() < 1e-3  # every bone of the table is rigid in the real data
    assert motion.positions[0, 0] == pytest.approx([53.6075, 85.6165, 10.5242])


def test_mhad_hierarchy_covers_the_joint_set(markers):
    header = (markers / "skl_s01_a01_r01_pos_head150.csv").read_text().splitlines()[0].split(",")
    assert {h.strip()[:-2] for h in header[1:]} == set(MHAD_PARENTS)


def test_csv_vicon_equals_paired_c3d(shared_data):
    vicon = formats.read(shared_data / PYOMECA / "markers.csv")
    c3d = formats.read(shared_data / PYOMECA / "markers_analogs.c3d")
    assert vicon.meta["variant"] == "vicon" and vicon.fps == 100.0 and vicon.units == "mm"
    assert vicon.joint_names == c3d.joint_names and vicon.positions.shape == (580, 51, 3)
    assert np.array_equal(np.isnan(vicon.positions), np.isnan(c3d.positions)) and np.isnan(vicon.positions).any()
    assert np.nanmax(np.abs(vicon.positions - c3d.positions)) < 0.01


def test_a_clip_read_from_a_vicon_csv_is_written_back_in_nexus_layout(fixtures, tmp_path):
    """A Nexus CSV's clip (meta variant "vicon") is written as a Nexus "Trajectories" section (rate, Subject:Marker
    names, Frame / Sub Frame from 1, units), which Nexus and Mokka read back; dlord reads it as it was. Restyling a
    lab's Nexus CSV gives that layout back too: it was dlord's own CSV, which those tools cannot open."""
    from dataclasses import replace

    from click.testing import CliRunner

    from dlord.cli.main import cli

    trial = formats.read(fixtures / "external" / "osim_subject01_walk1_head40.trc", allow_truncated=True)
    names = [f"Subject:{name}" for name in trial.joint_names]
    positions = trial.positions.copy()
    positions[3, 2] = np.nan  # (a gap: an empty cell)
    nexus = replace(trial, joint_names=names, positions=positions, meta={"variant": "vicon"})
    formats.write(nexus, tmp_path / "trial.csv")
    lines = (tmp_path / "trial.csv").read_text().splitlines()
    assert lines[:2] == ["Trajectories", f"{trial.fps:g}"]
    assert lines[2].split(",")[2:6] == [names[0], "", "", names[1]]
    assert lines[3].startswith("Frame,Sub Frame,X,Y,Z,X") and lines[4].split(",")[2:5] == [trial.units] * 3
    assert lines[5].startswith("1,0,") and lines[5 + 3].split(",")[2 + 3 * 2] == ""
    back = formats.read(tmp_path / "trial.csv")
    assert back.meta["variant"] == "vicon" and back.joint_names == names and back.fps == trial.fps
    assert back.units == trial.units and same(back.positions, positions)
    result = CliRunner().invoke(cli, ["stylize", "--style", "proud", "--content", str(tmp_path / "trial.csv"),
                                      "-o", str(tmp_path / "out.csv"), "-q", "--up", "y"])
    assert result.exit_code == 0, result.output
    out = formats.read(tmp_path / "out.csv")
    assert (tmp_path / "out.csv").read_text().startswith("Trajectories\n")
    assert out.meta["variant"] == "vicon" and out.joint_names == names and out.units == trial.units
    assert out.n_frames > 40 and np.isfinite(out.positions).all()


def test_csv_vicon_trajectories_after_a_devices_section(shared_data, tmp_path):
    original = (shared_data / PYOMECA / "markers.csv").read_text()
    path = tmp_path / "full_export.csv"
    path.write_text("Devices\n1000\n,,Force plate,,\nFrame,Sub Frame,Fx\n,,N\n1,0,5.5\n1,1,5.6\n\n" + original)
    assert same(formats.read(path).positions, formats.read(shared_data / PYOMECA / "markers.csv").positions)


def test_csv_dlord_round_trip_keeps_fps_units_axis_parents(markers, tmp_path):
    motion = formats.read(markers / "skl_s01_a01_r01_pos_head150.csv")
    motion.positions[3, 5] = np.nan
    out = tmp_path / "out.csv"
    formats.write(motion, out)
    text = out.read_text()
    assert text.startswith("# dlord markers csv v1\n") and "\nframe,Hips_x,Hips_y,Hips_z," in text
    again = formats.read(out)
    assert again.meta["variant"] == "dlord"
    assert same(again.positions, motion.positions) and again.joint_names == motion.joint_names
    assert again.fps == motion.fps and again.units == "cm" and again.up_axis == "y"
    assert np.array_equal(again.parents, motion.parents)


def test_csv_round_trip_unconnected_markers_with_awkward_names(tmp_path):
    positions = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) / 7
    motion = Motion(positions, ["Sub:A", "b,c", 'q"x'], [], fps=100.0, units="mm", up_axis="z")
    formats.write(motion, tmp_path / "m.csv")
    again = formats.read(tmp_path / "m.csv")
    assert again.joint_names == motion.joint_names and len(again.parents) == 0
    assert same(again.positions, motion.positions) and (again.fps, again.units, again.up_axis) == (100.0, "mm", "z")


def test_csv_write_to_stdout(markers, tmp_path, monkeypatch):
    motion = formats.read(markers / "pc_real.c3d")
    captured = io.StringIO()
    monkeypatch.setattr(sys, "stdout", captured)
    formats.write(motion, "-")
    assert not list(tmp_path.iterdir())
    (tmp_path / "piped.csv").write_text(captured.getvalue())
    again = formats.read(tmp_path / "piped.csv")
    assert same(again.positions, motion.positions) and again.fps == 50.0 and again.up_axis == "z"


def test_csv_plain_table_needs_a_rate(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("frame,A_x,A_y,A_z\n0,1,2,3\n1,4,5,\n")
    with pytest.raises(FormatError, match="no frame rate"):
        formats.read(path)
    motion = formats.read(path, fps=30)
    assert motion.fps == 30 and np.isnan(motion.positions[1, 0, 2]) and motion.positions[1, 0, 1] == 5


# ------------------------------------------------------------------------------------------------ bad inputs
BAD_CSV = {
    "empty.csv": (b"", "empty file"),
    "blank.csv": (b"\n  \n", "empty file"),
    "binary.csv": (bytes(range(256)) * 4, "binary data"),
    "latin1.csv": ("time,Caf\u00e9.x,Caf\u00e9.y,Caf\u00e9.z\n0,1,2,3\n".encode("latin-1"), "not UTF-8"),
    "ragged.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0.1,1,2\n", "line 3: 3 cells, expected 4"),
    "nan_text.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0.1,1,NaN,3\n", "line 3: 'NaN' is not a number"),
    "inf_text.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0.1,1,inf,3\n", "'inf' is not a number"),
    "words.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0.1,1,two,3\n", "line 3, column 3: 'two' is not a number"),
    "no_coordinates.csv": (b"time,speed,weight\n0,1,2\n", "not an x, y, z triple"),
    "duplicates.csv": (b"time,A.x,A.y,A.z,A.x,A.y,A.z\n0,1,2,3,4,5,6\n", "duplicate marker names A"),
    "header_only.csv": (b"time,A.x,A.y,A.z\n", "no data rows"),
    "time_backwards.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0,1,2,3\n", "time column does not increase"),
    "tree_cycle.csv": (b"# fps: 30\n# parents: 1 2 0\nframe,A.x,A.y,A.z,B.x,B.y,B.z,C.x,C.y,C.z\n"
                       b"0,0,0,0,0,1,0,0,2,0\n", "joint tree: 'B' is its own ancestor (a cycle)"),
    "zero_fps.csv": (b"# fps: 0\nframe,A.x,A.y,A.z\n0,1,2,3\n1,1,2,3\n", "frame rate 0 is not positive"),
    "beyond_float32.csv": (b"time,A.x,A.y,A.z\n0,1,2,3\n0.1,1,1e300,3\n",
                           "'A' is infinite at frame 1 (a value beyond float32's range)"),
    "vicon_short.csv": (b"Trajectories\n100\n", "shorter than its 5 header lines"),
    "vicon_devices_only.csv": (b"Devices\n1000\n,,FP\nFrame,Sub Frame,Fx\n,,N\n1,0,5\n", "no marker data"),
    "vicon_ragged.csv": (b"Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n1,0,1,2,3\n2,0,1\n",
                         "line 7: 3 cells, expected 5"),
}
BAD_OTHER = {
    "empty.trc": (b"", "empty file"),
    "garbage.trc": (b"hello\nworld\n", "not a TRC file"),
    "nan.trc": (b"PathFileType\t4\t(X/Y/Z)\tx\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
                b"100\t100\t1\t1\tmm\nFrame#\tTime\tA\nX1\tY1\tZ1\n\n1\t0\tnan\t1\t2\n", "'nan' is not a number"),
    "beyond_float32.trc": (b"PathFileType\t4\t(X/Y/Z)\tx\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
                           b"100\t100\t1\t1\tmm\nFrame#\tTime\tA\nX1\tY1\tZ1\n\n1\t0\t1e300\t1\t2\n",
                           "'A' is infinite at frame 0"),
    "no_rate.trc": (b"PathFileType\t4\nDataRate\tNumMarkers\n100\t1\nFrame#\tTime\tA\n\t\tX1\tY1\tZ1\n",
                    "TRC header has no NumFrames"),
    "empty.txt": (b"", "empty file"),
    "notes.txt": (b"some notes\nabout a session\n", "not MHAD optical text"),
    "short_row.txt": (("1 " * 131 + "\n" + "1 " * 130 + "\n").encode(), "line 2: 130 cells, expected 131"),
    "garbage.npz": (b"PK\x03\x04 not really a zip", "not a NumPy .npz archive"),
    "random.npz": (bytes(range(200)), "not a NumPy .npz archive"),
}


@pytest.mark.parametrize("name", sorted(BAD_CSV) + sorted(BAD_OTHER))
def test_bad_inputs_are_one_line_format_errors(tmp_path, name):
    data, reason = {**BAD_CSV, **BAD_OTHER}[name]
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(FormatError) as info:
        formats.read(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and reason in message and "\n" not in message


def test_a_named_pipe_is_refused_not_waited_on(tmp_path):
    """`info x.bvh` on a FIFO blocked for ever in its reader's open."""
    os.mkfifo(tmp_path / "x.bvh")
    with pytest.raises(FormatError, match="x.bvh: not a regular file"):
        formats.read(tmp_path / "x.bvh")


def test_an_npz_joint_tree_with_a_cycle_is_refused(tmp_path):
    """Every reader's tree is checked where `formats.read` takes it (a cycle hung `map_joints` for ever)."""
    arrays = dict(positions=np.zeros((2, 3, 3), np.float32), joint_names=np.array(["a", "b", "c"]), fps=np.float64(30))
    np.savez(tmp_path / "cycle.npz", parents=np.array([-1, 2, 1]), **arrays)
    with pytest.raises(FormatError, match="cycle.npz: joint tree: 'b' is its own ancestor"):
        formats.read(tmp_path / "cycle.npz")
    np.savez(tmp_path / "range.npz", parents=np.array([-1, 0, 7]), **arrays)
    with pytest.raises(FormatError, match=r"range.npz: joint tree: parent indices must be -1\.\.2"):
        formats.read(tmp_path / "range.npz")
    np.savez(tmp_path / "tree.npz", parents=np.array([1, -1, 1]), **arrays)  # (a child before its parent: a tree)
    assert formats.read(tmp_path / "tree.npz").parents.tolist() == [1, -1, 1]


def test_npz_without_positions_and_with_pickles_refused(tmp_path):
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    with pytest.raises(FormatError, match="missing array"):
        formats.read(tmp_path / "other.npz")
    np.savez(tmp_path / "pickled.npz", positions=np.array([{"a": 1}], dtype=object), joint_names=np.array(["a"]),
             parents=np.zeros(0), fps=np.float64(1))
    with pytest.raises(FormatError, match="pickled objects, refused"):
        formats.read(tmp_path / "pickled.npz")


def test_failed_write_keeps_the_existing_file(tmp_path):
    target = tmp_path / "keep.csv"
    target.write_text("old content\n")
    bad = Motion(np.zeros((1, 1, 3)), ["line\nbreak"], [], fps=10)
    with pytest.raises(FormatError):
        formats.write(bad, target)
    assert target.read_text() == "old content\n" and [p.name for p in tmp_path.iterdir()] == ["keep.csv"]


# --------------------------------------------------------------------------------------------------------- TRC
def test_trc_truncated_header_comma_separated(markers):
    path = markers / "pyomeca_markers.trc"
    with pytest.raises(FormatError, match="truncated: header promises 652 frames, file holds 93"):
        formats.read(path)
    motion = formats.read(path, allow_truncated=True)
    assert motion.meta["truncated"] == (652, 93) and motion.positions.shape == (93, 51, 3)
    assert motion.joint_names[:3] == ["ASISl", "ASISr", "PSISl"] and motion.fps == 100.0 and motion.units == "mm"
    assert motion.positions[0, 0] == pytest.approx([733.7041, 80.9832, 191.8668])


def test_trc_tab_crlf_with_gaps_and_unnamed_markers(shared_data):
    motion = formats.read(shared_data / "c3d_marker_samples/BTKData/TRCSamples/Gait.trc")
    assert motion.positions.shape == (487, 66, 3) and motion.fps == 100.0 and motion.units == "mm"
    assert motion.joint_names[:2] == ["R.Shoulder", "R.Offset"] and motion.joint_names[32:34] == ["PX", "Marker34"]
    assert np.isnan(motion.positions[0]).all()  # frame 1 is a row of empty cells
    assert motion.positions[243, 0] == pytest.approx([640.56439, 155.33781, 1381.36707])
    assert motion.meta["undeclared_rows"] > 0


def test_trc_writer_round_trip(markers, tmp_path):
    motion = formats.read(markers / "pc_real.c3d")
    formats.write(motion, tmp_path / "out.trc")
    again = formats.read(tmp_path / "out.trc")
    assert again.joint_names == motion.joint_names and again.fps == 50.0 and again.units == "mm"
    assert np.array_equal(np.isnan(again.positions), np.isnan(motion.positions))
    assert np.nanmax(np.abs(again.positions - motion.positions)) < 1e-3


@pytest.mark.parametrize("ext", ["c3d", "trc"])
def test_a_unit_other_tools_do_not_know_is_written_in_mm(fixtures, tmp_path, ext):
    """A Xia clip's own unit ("xia") is no C3D POINT:UNITS / TRC Units other tools read: its positions are
    written in mm, and read back the same in metres (`dlord convert` writes the same file)."""
    from click.testing import CliRunner

    from dlord.cli.main import cli

    source = fixtures / "bvh" / "angry_18_000.bvh"
    xia = formats.read(source)
    assert xia.units == "xia"
    out = tmp_path / f"xia.{ext}"
    formats.write(xia, out)
    again = formats.read(out)
    unit = (ezc3d.c3d(str(out))["parameters"]["POINT"]["UNITS"]["value"][0] if ext == "c3d" else
            out.read_text().splitlines()[2].split("\t")[4])
    assert unit == again.units == "mm"
    assert again.joint_names[:xia.n_joints] == xia.joint_names  # (the End Sites follow the joints)
    np.testing.assert_allclose(again.positions[:, :xia.n_joints] * again.metres_per_unit(),
                               xia.positions * xia.metres_per_unit(), rtol=1e-5, atol=1e-6)
    result = CliRunner().invoke(cli, ["convert", str(source), "-o", str(tmp_path / f"cli.{ext}")])
    assert result.exit_code == 0, result.output
    converted = formats.read(tmp_path / f"cli.{ext}")
    assert converted.units == "mm" and np.allclose(converted.positions, again.positions, rtol=1e-5, atol=1e-3)


# --------------------------------------------------------------------------------------------------- MHAD txt
def test_mhad_optical_text(markers):
    path = markers / "moc_s01_a01_r01_head150.txt"
    motion = formats.read(path)
    assert motion.positions.shape == (150, 43, 3) and motion.joint_names[0] == "M01"
    assert motion.fps == pytest.approx(480, abs=2) and motion.units == "mm" and motion.up_axis == "y"
    raw = np.loadtxt(path)[:, :129].reshape(150, 43, 3)
    zeros = np.all(raw == 0, axis=2)
    assert zeros.sum() == 253 and np.array_equal(np.isnan(motion.positions).any(axis=2), zeros)
    heights = np.nanmedian(motion.positions[:, :, 1], axis=0)
    assert heights[:3].min() > 1400 and heights[[33, 34, 41, 42]].max() < 150  # head up high, feet on the floor


def test_mhad_optical_full_clip_rate(shared_data):
    motion = formats.read(shared_data / "berkeley_mhad_sample/moc_s01_a01_r01.txt")
    assert motion.n_frames == 2799 and motion.fps == pytest.approx(480.02, abs=0.01)
    assert motion.meta["dropped_frames"] == 0


# --------------------------------------------------------------------------------------------------------- NPZ
def test_npz_round_trip(markers, tmp_path):
    for source in ("skl_s01_a01_r01_pos_head150.csv", "pc_real.c3d"):
        motion = formats.read(markers / source)
        out = tmp_path / (source + ".npz")
        formats.write(motion, out)
        again = formats.read(out)
        assert same(again.positions, motion.positions) and again.joint_names == motion.joint_names
        assert np.array_equal(again.parents, motion.parents) and again.fps == motion.fps
        assert (again.units, again.up_axis, again.source) == (motion.units, motion.up_axis, str(out))
        assert again.meta["original_source"] == motion.source  # (the archive itself is the source read)
        with np.load(out, allow_pickle=False) as archive:
            assert archive["joint_names"].dtype.kind == "U"


# -------------------------------------------------------------------------------------------------------- gaps
def test_fill_gaps_interpolates_and_holds_edges():
    positions = np.tile(np.arange(10, dtype=np.float64)[:, None, None], (1, 2, 3))
    positions[3:5, 0] = np.nan  # interior gap of 2
    positions[0, 1] = np.nan  # leading gap of 1
    positions[9, 1, 2] = np.nan  # one coordinate missing: the whole sample counts as missing
    filled, report = fill_gaps(positions, max_gap=2, names=["A", "B"])
    assert np.allclose(filled[:, 0], np.arange(10)[:, None])
    assert np.allclose(filled[0, 1], 1.0) and np.allclose(filled[9, 1], 8.0)  # held nearest valid sample
    assert report.gaps == {"A": 1, "B": 2} and report.frames == {"A": 2, "B": 2} and report.total_frames == 4
    assert np.isnan(positions).sum() == 10  # input untouched


@pytest.mark.parametrize("rows, reason", [
    (slice(2, 6), "marker B: interior gap of 4 frames (frames 2-5) exceeds max_gap 3"),
    (slice(0, 4), "marker B: leading gap of 4 frames"),
    (slice(6, 10), "marker B: trailing gap of 4 frames"),
    (slice(0, 10), "marker B is missing in every frame"),
])
def test_fill_gaps_rejects_long_gaps(rows, reason):
    positions = np.ones((10, 2, 3))
    positions[rows, 1] = np.nan
    with pytest.raises(GapError, match=re.escape(reason)) as info:
        fill_gaps(positions, max_gap=3, names=["A", "B"])
    assert isinstance(info.value, ValueError)


def test_fill_gaps_on_real_c3d(markers):
    motion = formats.read(markers / "pc_real.c3d")
    missing = np.isnan(motion.positions).any(axis=2)
    with pytest.raises(GapError, match="exceeds max_gap 0"):
        fill_gaps(motion.positions, max_gap=0, names=motion.joint_names)
    filled, report = fill_gaps(motion.positions, max_gap=motion.n_frames, names=motion.joint_names)
    assert not np.isnan(filled).any() and report.total_frames == missing.sum()
    assert np.array_equal(filled[~missing], motion.positions[~missing])


# ---------------------------------------------------------------------------------------------------- registry
def test_registry_dispatch(markers):
    from dlord.formats import registry

    names = {ext: registry.for_path(f"x.{ext}", want="reader").name for ext in ("c3d", "C3D", "csv", "trc", "txt",
                                                                                 "npz")}
    assert names == {"c3d": "c3d", "C3D": "c3d", "csv": "csv", "trc": "trc", "txt": "mhad-txt", "npz": "npz"}
    assert registry.get("mhad-txt").sniff(markers / "moc_s01_a01_r01_head150.txt")
    assert not registry.get("mhad-txt").sniff(markers / "SOURCE.md")
    assert registry.get("csv").sniff(markers / "skl_s01_a01_r01_pos_head150.csv")


def test_csv_on_stdout_is_written_in_pieces_a_closed_pipe_always_refuses(monkeypatch):
    """One write larger than a pipe holds, cut short by a reader that left, can end without an error (the command
    then exited 0 having written part, 1 run in 40 under load); `dlord ... -o -` writes 8 KB at a time, each of
    which gets the broken pipe. The pieces add up to the same text."""
    from dlord.formats.files import csv_markers

    motion = Motion(np.random.default_rng(0).normal(size=(300, 31, 3)).astype(np.float32),
                    [f"j{k}" for k in range(31)], np.full(31, -1), 30.0, "m", "y")
    sizes, out = [], io.StringIO()

    class Recorder(io.StringIO):
        def write(self, text):
            sizes.append(len(text))
            return out.write(text)

    monkeypatch.setattr(sys, "stdout", Recorder())
    csv_markers.write_csv_markers(motion, "-")
    assert max(sizes) <= csv_markers.STDOUT_PIECE and sum(sizes) > 10 * csv_markers.STDOUT_PIECE
    whole = io.StringIO()
    csv_markers._write_rows(motion, whole)
    assert out.getvalue().endswith(whole.getvalue())


def test_c3d_records_a_rigs_tree_past_255_points_for_both_parsers_and_relinks_a_subset(tmp_path):
    """POINT:DLORD_PARENTS holds the tree of a rig written as points (255 values a parameter: a C3D dimension is
    one byte, a longer one made a file ezc3d refuses); ezc3d and py-c3d read it; a marker subset hangs each kept
    point from its nearest kept ancestor; points without a tree stay unconnected."""
    from dlord.formats.files.c3d import _continued

    n = 300
    parents = np.arange(n) - 1
    parents[150] = 0  # a second branch from the root
    positions = np.cumsum(np.ones((3, n, 3), np.float32), axis=1)
    path = tmp_path / "chain.c3d"
    formats.write(Motion(positions, [f"j{k}" for k in range(n)], parents, fps=30.0, units="cm", up_axis="y"), path)
    again = formats.read(path)
    assert np.array_equal(again.parents, parents) and again.n_joints == n
    for parser in ("ezc3d", "py-c3d"):
        parsed = _parse(path, parser)
        assert np.array_equal(_continued(parsed["tree"], "DLORD_PARENTS", parsed["used"]), parents), parser
    part = formats.read(path, markers=["j0", "j5", "j149", "j151"])
    assert part.parents.tolist() == [-1, 0, 1, 0]
    loose = tmp_path / "loose.c3d"
    formats.write(Motion(positions[:, :4], ["a", "b", "c", "d"], [], fps=30.0, units="mm"), loose)
    assert len(formats.read(loose).parents) == 0


def test_trc_records_a_rigs_tree_in_a_parents_cell_and_ignores_a_bad_one(tmp_path):
    """write_trc adds a Parents cell (comma-separated, no spaces: OpenSim splits at spaces) after the standard
    header cells; a cell that is no tree of the file's markers is ignored, not an error."""
    parents = np.array([-1, 0, 1, 1])
    motion = Motion(np.random.default_rng(0).normal(size=(5, 4, 3)).astype(np.float32), list("abcd"), parents,
                    fps=60.0, units="mm", up_axis="z")
    path = tmp_path / "rig.trc"
    formats.write(motion, path)
    keys, values = (line.split("\t") for line in path.read_text().splitlines()[1:3])
    assert keys[-1] == "Parents" and values[-1] == "-1,0,1,1" and len(keys) == len(values)
    assert np.array_equal(formats.read(path).parents, parents)
    for bad in ("-1,0,1", "-1,0,9,1", "1,0,1,1", "-1,x,1,1"):  # too short, out of range, a cycle, no number
        text = path.read_text().replace("\t-1,0,1,1\n", f"\t{bad}\n")
        (tmp_path / "bad.trc").write_text(text)
        assert len(formats.read(tmp_path / "bad.trc").parents) == 0, bad


def test_trc_keeps_the_rate_and_up_axis_it_was_written_with(fixtures, tmp_path):
    """A TRC re-reads at the rate its Time column was computed with (a Xia BVH's 120.0048 fps was written as
    DataRate '120.005', the times with the exact rate) and along the up axis it was written with (MHAD's Y-up
    optical markers, which no humanoid rule maps, re-read Z-up: lying down)."""
    for source in (fixtures / "bvh" / "angry_18_000.bvh", fixtures / "markers" / "moc_s01_a01_r01_head150.txt"):
        motion = formats.read(source)
        path = tmp_path / f"{source.stem}.trc"
        formats.write(motion, path)
        again = formats.read(path)
        assert again.up_axis == motion.up_axis == "y", source.name
        assert again.fps == pytest.approx(motion.fps, rel=1e-10), source.name
        lines = path.read_text().splitlines()
        rate = float(dict(zip(lines[1].split("\t"), lines[2].split("\t")))["DataRate"])
        rows = np.array([[float(cell) for cell in line.split("\t")[:2]] for line in lines[6:]])
        np.testing.assert_allclose(rows[:, 1], (rows[:, 0] - 1) / rate, atol=1e-6)


def test_a_c3d_without_y_screen_stands_along_its_markers_up_axis(markers, tmp_path):
    """A C3D that records no POINT:Y_SCREEN is read along the axis its markers stand along, as a TRC is (a Y-up
    OpenSim walk saved as such a C3D was read Z-up: drawn lying, restyled 1.4 m off its start)."""
    motion = formats.read(markers / "osim_subject01_walk1.trc")
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [motion.fps]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(motion.joint_names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    points = np.ones((4, motion.n_joints, motion.n_frames))
    points[:3] = np.nan_to_num(motion.positions).transpose(2, 1, 0)
    c3d["data"]["points"] = points
    c3d.write(str(tmp_path / "y_up.c3d"))
    again = formats.read(tmp_path / "y_up.c3d")
    assert (again.up_axis, again.meta["up_guessed"]) == ("y", "y")
    assert formats.read(tmp_path / "y_up.c3d", up_axis="z").up_axis == "z"  # (the user's word)


def test_a_plain_csv_table_takes_the_units_and_up_axis_its_body_shows(markers, tmp_path):
    """A table of x, y, z columns says neither units nor up axis: a lab's Z-up markers in mm were read 'unknown'
    and Y-up (drawn lying; restyled, metres to foot locking); now what its body shows, as a BVH's or a TRC's."""
    motion = formats.read(markers / "osim_subject01_walk1.trc")
    z_up = motion.positions[..., [0, 2, 1]] * np.array([1, -1, 1])  # (x, y, z) Y-up -> (x, -z, y) Z-up
    header = "time," + ",".join(f"{n}.x,{n}.y,{n}.z" for n in motion.joint_names)
    rows = [f"{t / motion.fps:.5f}," + ",".join("" if np.isnan(v) else f"{v:.3f}" for v in frame.ravel())
            for t, frame in enumerate(z_up)]
    (tmp_path / "plain.csv").write_text("\n".join([header, *rows]) + "\n")
    again = formats.read(tmp_path / "plain.csv")
    assert (again.units, again.up_axis) == ("mm", "z")
    assert (again.meta["units_guessed"], again.meta["up_guessed"]) == ("mm", "z")
    given = formats.read(tmp_path / "plain.csv", units="cm", up_axis="y")  # (the user's word)
    assert (given.units, given.up_axis) == ("cm", "y") and "up_guessed" not in given.meta


def test_a_parser_that_crashes_once_is_run_again(tmp_path):
    """A child that dies once (a fork of a threaded parent, a parser's rare crash: a dlord-written FBX once in ~250
    reads) is run once more before its file is called corrupt; one that crashes every time is reported."""
    def crashes_first(path):
        marker = tmp_path / "crashed"
        if not marker.exists():
            marker.write_text("once")
            os.kill(os.getpid(), signal.SIGSEGV)
        return {"read": path.name}

    def crashes(path):
        os.kill(os.getpid(), signal.SIGSEGV)

    path = tmp_path / "take.c3d"
    path.write_bytes(b"")
    assert parse_isolated(crashes_first, path, timeout=30) == {"read": "take.c3d"}
    assert (tmp_path / "crashed").exists()
    with pytest.raises(FormatError, match=r"C3D parser crashed \(signal 11, SIGSEGV\): the file is corrupt"):
        parse_isolated(crashes, path, timeout=30)
