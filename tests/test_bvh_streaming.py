"""The streaming BVH reader (issue #14): blocks of frame text cut anywhere give the whole-text reader's numbers,
positions-only reading, header frame counts that disagree with the file, and memory sized by the file's bytes."""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from dlord.formats.body.geometry import frame_blocks
from dlord.formats.errors import FormatError, FormatWarning
from dlord.formats.files import bvh
from dlord.formats.files.bvh import read_bvh, with_end_sites
from dlord.formats.files.read_options import ReadOptions

FIXTURES = Path(__file__).resolve().parent / "fixtures"
CLIPS = sorted((FIXTURES / "bvh").glob("*.bvh")) + sorted((FIXTURES / "rigs").glob("*.bvh"))
XIA = FIXTURES / "bvh" / "angry_18_000.bvh"


def whole_text_read(path: Path, monkeypatch, **options):
    """The reader with streaming switched off: the whole text at once (the reference)."""
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_read_streaming", lambda *args: None)
        return read_bvh(path, **options)


def streamed_read(path: Path, monkeypatch, block_bytes: int, **options):
    """The reader with frame blocks of `block_bytes`, checked to have taken the streaming path."""
    taken = []
    streaming = bvh._read_streaming

    def spy(*args):
        result = streaming(*args)
        taken.append(result is not None)
        return result

    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", block_bytes)
        patch.setattr(bvh, "_read_streaming", spy)
        motion = read_bvh(path, **options)
    assert taken == [True], f"{path.name} was not streamed"
    return motion


def frame_text(path: Path) -> tuple[str, list[str]]:
    text = path.read_text()
    head, rest = text.split("Frame Time:", 1)
    time_line, frames = rest.split("\n", 1)
    return head + "Frame Time:" + time_line + "\n", [line for line in frames.split("\n") if line.strip()]


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
@pytest.mark.parametrize("block_bytes", [37, 1000, 1 << 20])  # 37: cuts inside numbers and inside lines
def test_blocks_cut_anywhere_give_the_whole_text_readers_numbers(monkeypatch, path, block_bytes):
    expected = whole_text_read(path, monkeypatch)
    motion = streamed_read(path, monkeypatch, block_bytes)
    assert motion.positions.dtype == np.float32
    np.testing.assert_array_equal(motion.positions, expected.positions)
    np.testing.assert_array_equal(motion.rotations, expected.rotations)
    np.testing.assert_array_equal(motion.translations, expected.translations)
    assert motion.meta == expected.meta
    assert (motion.units, motion.up_axis, motion.fps) == (expected.units, expected.up_axis, expected.fps)


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
def test_positions_only_reading_keeps_positions_skeleton_and_detection(monkeypatch, path):
    full = read_bvh(path)
    light = streamed_read(path, monkeypatch, 1000, channels=False)
    assert light.rotations is None and light.translations is None
    assert light.skeleton.names == full.skeleton.names and light.skeleton.channels == full.skeleton.channels
    np.testing.assert_array_equal(light.positions, full.positions)
    assert light.meta == full.meta and (light.units, light.up_axis) == (full.units, full.up_axis)
    # the unusual-file path (whole text) honours channels=False too
    whole = whole_text_read(path, monkeypatch, channels=False)
    assert whole.rotations is None and whole.translations is None
    np.testing.assert_array_equal(whole.positions, full.positions)


def test_read_options_pass_positions_only_to_bvh_alone(tmp_path):
    assert ReadOptions().read(XIA, channels=False).rotations is None
    assert ReadOptions().read(XIA).rotations is not None


def test_windows_line_ends_across_blocks(monkeypatch, tmp_path):
    crlf = tmp_path / "crlf.bvh"
    crlf.write_bytes(XIA.read_bytes().replace(b"\n", b"\r\n"))
    np.testing.assert_array_equal(streamed_read(crlf, monkeypatch, 53).positions, read_bvh(XIA).positions)


@pytest.mark.parametrize("block_bytes", [41, 1 << 20])
def test_fewer_frames_than_the_header_is_refused_as_truncated(monkeypatch, tmp_path, block_bytes):
    head, frames = frame_text(XIA)
    short = tmp_path / "short.bvh"
    short.write_text(head.replace(f"Frames: {len(frames)}", f"Frames: {len(frames) + 5}") + "\n".join(frames) + "\n")
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", block_bytes)
        with pytest.raises(FormatError, match=rf"only {len(frames)} frames found, Frames: says {len(frames) + 5}"):
            read_bvh(short)


@pytest.mark.parametrize("block_bytes", [41, 1 << 20])
def test_a_frame_cut_in_the_middle_is_refused_as_truncated(monkeypatch, tmp_path, block_bytes):
    head, frames = frame_text(XIA)
    cut = tmp_path / "cut.bvh"
    cut.write_text(head + "\n".join(frames)[: -len(frames[-1]) // 2])
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", block_bytes)
        with pytest.raises(FormatError, match=rf"ends inside frame {len(frames)} .*truncated\?"):
            read_bvh(cut)


def test_more_frames_than_the_header_reads_the_header_count(monkeypatch, tmp_path):
    head, frames = frame_text(XIA)
    fewer = tmp_path / "fewer.bvh"
    fewer.write_text(head.replace(f"Frames: {len(frames)}", "Frames: 30") + "\n".join(frames) + "\n")
    with pytest.warns(FormatWarning, match=f"fewer.bvh: {len(frames) - 30} more rows after the 30 frames"):
        motion = streamed_read(fewer, monkeypatch, 97)  # (rows counted across blocks, each once)
    assert motion.n_frames == 30
    np.testing.assert_array_equal(motion.positions, read_bvh(XIA).positions[:30])


def test_a_header_promising_100m_frames_allocates_by_the_files_bytes(tmp_path):
    head, frames = frame_text(XIA)
    huge = tmp_path / "huge.bvh"
    huge.write_text(head.replace(f"Frames: {len(frames)}", "Frames: 100000000") + "\n".join(frames[:3]) + "\n")
    tracemalloc.start()
    try:
        with pytest.raises(FormatError, match="only 3 frames found, Frames: says 100000000: truncated"):
            read_bvh(huge)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20, f"{peak / 2**20:.0f} MiB for a 3-frame file"  # 100M frames would be gigabytes


def test_end_sites_in_frame_blocks_equal_one_block(monkeypatch):
    motion = read_bvh(XIA)
    whole = with_end_sites(motion)
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "frame_blocks", lambda n: frame_blocks(n, 7))  # (end_site_points' blocks of frames)
        blocks = with_end_sites(motion)
    assert blocks.joint_names == whole.joint_names and len(whole.joint_names) > motion.n_joints
    np.testing.assert_array_equal(blocks.positions, whole.positions)
    np.testing.assert_array_equal(blocks.positions[:, :motion.n_joints], motion.positions)
    sites = read_bvh(XIA, end_sites=True)  # the reader's own End Sites agree within float32
    np.testing.assert_allclose(blocks.positions, sites.positions, rtol=0, atol=1e-4)


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
def test_the_writer_in_blocks_writes_the_same_text(monkeypatch, tmp_path, path):
    from dlord.formats.files import bvh_writer

    motion = read_bvh(path)
    bvh.write_bvh(motion, tmp_path / "one.bvh")
    with monkeypatch.context() as patch:
        patch.setattr(bvh_writer, "_WRITE_FRAMES", 7)
        bvh.write_bvh(motion, tmp_path / "blocks.bvh")
    assert (tmp_path / "blocks.bvh").read_bytes() == (tmp_path / "one.bvh").read_bytes()
    # the text keeps the file's values: every frame value as written in the source (6 decimals here)
    _, source = frame_text(path)
    _, written = frame_text(tmp_path / "blocks.bvh")
    if all(len(v.split(".")[-1]) == 6 for v in source[0].split()):
        assert [line.split() for line in written] == [line.split() for line in source[:len(written)]]


def test_the_writer_refuses_a_bad_value_in_a_later_block_before_writing(monkeypatch, tmp_path):
    from dlord.formats.files import bvh_writer

    motion = read_bvh(XIA)
    motion.rotations = motion.rotations.copy()
    motion.rotations[-1, 3, 1] = np.nan
    target = tmp_path / "out.bvh"
    target.write_text("keep")
    with monkeypatch.context() as patch:
        patch.setattr(bvh_writer, "_WRITE_FRAMES", 7)
        with pytest.raises(FormatError, match="NaN or inf"):
            bvh.write_bvh(motion, target)
    assert target.read_text() == "keep"


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
@pytest.mark.parametrize("block_bytes", [37, 1 << 20])
def test_convert_streams_the_text_reading_and_writing_whole_writes(monkeypatch, tmp_path, path, block_bytes):
    bvh.write_bvh(whole_text_read(path, monkeypatch), tmp_path / "whole.bvh")
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", block_bytes)
        streamed = bvh.convert_bvh(path, tmp_path / "streamed.bvh")
    if bvh._read_streaming(path) is None:  # an unusual file: left to the whole-text path, nothing written
        assert not streamed and not (tmp_path / "streamed.bvh").exists()
        return
    assert streamed
    assert (tmp_path / "streamed.bvh").read_bytes() == (tmp_path / "whole.bvh").read_bytes()


@pytest.mark.parametrize("block_bytes", [41, 1 << 20])
def test_convert_of_a_truncated_file_writes_nothing_and_the_command_names_it(monkeypatch, tmp_path, block_bytes):
    from click.testing import CliRunner

    from dlord.cli.main import cli

    head, frames = frame_text(XIA)
    cut = tmp_path / "cut.bvh"
    cut.write_text(head + "\n".join(frames)[: -len(frames[-1]) // 2])
    target = tmp_path / "out.bvh"
    target.write_text("keep")
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", block_bytes)
        assert not bvh.convert_bvh(cut, target)  # found out after frames were written: the write is undone
        result = CliRunner().invoke(cli, ["convert", str(cut), "-o", str(target), "--force"])  # (it exists)
    assert result.exit_code == 1 and "truncated?" in result.output
    assert target.read_text() == "keep" and sorted(p.name for p in tmp_path.iterdir()) == ["cut.bvh", "out.bvh"]


def test_convert_command_streams_a_plain_bvh(monkeypatch, tmp_path):
    from click.testing import CliRunner

    from dlord.cli.main import cli

    def no_read(*args, **kwargs):
        raise AssertionError("read whole")

    with monkeypatch.context() as patch:
        patch.setattr(ReadOptions, "read", no_read)
        result = CliRunner().invoke(cli, ["convert", str(XIA), "-o", str(tmp_path / "out.bvh")])
    assert result.exit_code == 0, result.output
    bvh.write_bvh(read_bvh(XIA), tmp_path / "whole.bvh")
    assert (tmp_path / "out.bvh").read_bytes() == (tmp_path / "whole.bvh").read_bytes()


def test_convert_memory_does_not_grow_with_the_frames(monkeypatch, tmp_path):
    head, frames = frame_text(XIA)
    repeats = 300
    long = tmp_path / "long.bvh"
    long.write_text(head.replace(f"Frames: {len(frames)}", f"Frames: {len(frames) * repeats}")
                    + "\n".join(frames * repeats) + "\n")
    values_bytes = len(frames) * repeats * len(frames[0].split()) * 8  # the clip's channels in float64
    with monkeypatch.context() as patch:
        patch.setattr(bvh, "_FRAME_BYTES", 1 << 16)
        patch.setattr(bvh, "_CHUNK_BYTES", 1 << 16)  # (the header's read, whose frames are the first blocks)
        tracemalloc.start()
        try:
            assert bvh.convert_bvh(long, tmp_path / "out.bvh")
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert peak < values_bytes / 10, f"{peak / 2**20:.1f} MiB for {values_bytes / 2**20:.1f} MiB of channels"


def test_a_file_read_again_for_its_channels_is_warned_about_once(tmp_path):
    """An unusual file (a byte-order mark: the whole-text reader) whose rows outrun 'Frames:' is warned about when it
    is read, not again when stylize reads its channels back as the IK prior."""
    import warnings

    head, frames = frame_text(XIA)
    odd = tmp_path / "odd.bvh"
    odd.write_text("\ufeff" + head + "\n".join(frames + frames[:1]) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        motion = read_bvh(odd, channels=False)
        assert len(list(bvh.read_channel_blocks(odd, motion.skeleton, motion.n_frames))) == 1
    assert [str(w.message) for w in caught if issubclass(w.category, FormatWarning)] == [
        f"{odd}: 1 more row after the {len(frames)} frames 'Frames:' promises; read {len(frames)} (correct "
        "'Frames:' to read them)"]
