"""`dlord.formats.draw.render` and `dlord render`: GIF / PNG / MP4 from real clips, frame counts, sizes, motion over time."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.draw import plotstyle
from dlord.formats.errors import FormatError
from dlord.formats.body.joints import body_side
from dlord.formats.draw.render import Camera, find_ffmpeg, render
from dlord.formats.draw.scene import camera_azimuth, trail_joint

ROOT = Path(__file__).resolve().parents[1]
XIA_SHORT = ROOT / "tests" / "fixtures" / "bvh" / "neutral_18_000.bvh"  # 79 frames @ 120 fps: 0.65 s
JUMP = ROOT / "examples" / "data" / "neutral_jump.bvh"  # 150 frames @ 120 fps: 1.24 s
WALK = ROOT / "examples" / "data" / "proud_walk.bvh"  # 326 frames: 2.7 s, travels
BANDAI = ROOT / "tests" / "fixtures" / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"  # cm
MARKERS = ROOT / "tests" / "fixtures" / "markers" / "pc_real.c3d"  # no bones
LAB = ROOT / "tests" / "fixtures" / "markers" / "osim_subject01_walk1.trc"  # OpenSim lab markers, no bones


def gif_frames(path: Path) -> list[np.ndarray]:
    image = Image.open(path)
    frames = []
    for k in range(image.n_frames):
        image.seek(k)
        frames.append(np.asarray(image.convert("RGB")).astype(np.int16))
    return frames


def pixels_near(rgb: np.ndarray, colour: str, tolerance: int = 12) -> int:
    target = np.array(plotstyle.hex_to_rgba(colour)[:3]) * 255
    return int(np.sum(np.all(np.abs(rgb - target) <= tolerance, axis=-1)))


def expected_frames(motions, fps: float) -> int:
    return int(round(max(m.duration for m in motions) * fps)) + 1


def test_inputs_of_one_file_name_are_captioned_with_their_folders(tmp_path):
    """`dlord render walk.bvh out/walk.bvh` (a content clip and its output) captioned both panels 'walk.bvh'."""
    from dlord.formats.draw.scene import drawing_clips

    (tmp_path / "out").mkdir()
    shutil.copy(XIA_SHORT, tmp_path / "walk.bvh")
    shutil.copy(XIA_SHORT, tmp_path / "out" / "walk.bvh")
    motions = [formats.read(tmp_path / "walk.bvh"), formats.read(tmp_path / "out" / "walk.bvh"), formats.read(JUMP)]
    clips, _ = drawing_clips(motions, None, 10, None)
    assert [c.label for c in clips] == [f"{tmp_path.name}/walk.bvh", "out/walk.bvh", "neutral_jump.bvh"]
    clips, _ = drawing_clips(motions, ["a", "b", "c"], 10, None)
    assert [c.label for c in clips] == ["a", "b", "c"]


@pytest.mark.parametrize("fps", [None, 24, 240])
def test_a_gif_plays_in_the_clip_s_time(tmp_path, fps):
    """A GIF's delays are whole 1/100 s: at 30 fps (the default) each frame was stored as 3/100 s and the walk played
    11 % fast; now the delays (3, 3, 4, ...) add up to its time. Above 50 fps, where browsers play a delay under
    2/100 s as 1/10 s, it is drawn at 50."""
    walk = formats.read(WALK)
    out = tmp_path / "walk.gif"
    info = render([walk], out, fps=fps, size=(64, 64))
    image = Image.open(out)
    delays = []
    for k in range(image.n_frames):
        image.seek(k)
        delays.append(image.info["duration"])
    assert image.n_frames == info["frames"] == expected_frames([walk], info["fps"])
    assert info["fps"] == {None: 30, 24: 24, 240: 50}[fps] and min(delays) >= 20
    assert abs(sum(delays) / 1000 - image.n_frames / info["fps"]) <= 0.01


def test_two_input_gif_counts_sizes_and_holds_the_shorter_clip(tmp_path):
    short, jump = formats.read(XIA_SHORT), formats.read(JUMP)
    out = tmp_path / "pair.gif"
    seen = []
    info = render([short, jump], out, labels=["short", "jump"], fps=10, size=(240, 120),
                  on_frame=lambda done, total: seen.append((done, total)))
    frames = gif_frames(out)
    n = expected_frames([short, jump], 10)
    assert n == 13 and info["frames"] == n and len(frames) == n
    assert Image.open(out).size == (240, 120) and frames[0].shape == (120, 240, 3)
    assert seen[-1] == (n, n) and len(seen) == n
    left, right = (slice(None), slice(0, 120)), (slice(None), slice(120, 240))
    # The jump (right panel) moves in every step; the 0.65 s clip (left) moves, then holds its last frame.
    assert all(np.any(frames[k][right] != frames[k + 1][right]) for k in range(n - 1))
    assert np.any(frames[0][left] != frames[6][left])
    assert all(np.array_equal(frames[8][left], frames[k][left]) for k in range(9, n))
    # Left and right limbs in their two colours, in both panels.
    for panel in (left, right):
        assert pixels_near(frames[3][panel], plotstyle.LEFT) > 5
        assert pixels_near(frames[3][panel], plotstyle.RIGHT) > 5


def test_png_sheet_has_one_row_per_input_and_distinct_key_frames(tmp_path):
    out = tmp_path / "sheet.png"
    info = render([formats.read(JUMP), formats.read(WALK)], out, keyframes=3, size=(300, 220))
    image = np.asarray(Image.open(out).convert("RGB")).astype(np.int16)
    assert image.shape == (220, 300, 3) and info["frames"] == 6
    background = np.array(plotstyle.hex_to_rgba(plotstyle.BACKGROUND)[:3]) * 255
    cells = [image[r * 110 + 20:(r + 1) * 110, c * 100:(c + 1) * 100] for r in range(2) for c in range(3)]
    for cell in cells:  # every cell holds a figure ...
        assert np.sum(np.any(np.abs(cell - background) > 40, axis=-1)) > 50
    for a in range(6):  # ... and no two poses are the same picture
        for b in range(a + 1, 6):
            assert np.mean(np.any(cells[a] != cells[b], axis=-1)) > 0.005


def test_trail_grows_over_time(tmp_path):
    out = tmp_path / "trail.gif"
    render([formats.read(WALK)], out, fps=5, size=(200, 160), trail="LeftFoot")
    frames = gif_frames(out)
    assert pixels_near(frames[0], plotstyle.TRAIL) < 3
    counts = [pixels_near(f, plotstyle.TRAIL) for f in frames]
    assert counts[-1] > 20 and counts[-1] > counts[len(counts) // 2] > counts[1]


def test_a_canonical_trail_joint_is_found_in_every_rig():
    """--trail left_ankle is each rig's own left ankle (CMU LeftFoot, Bandai-Namco Foot_L, a lab file's marker
    nearest the ankle centre); a clip's own joint names come first; anything else is one line listing both kinds."""
    walk, bandai, lab = formats.read(WALK), formats.read(BANDAI), formats.read(LAB)
    assert walk.joint_names[trail_joint(walk, "left_ankle")] == "LeftFoot"
    assert bandai.joint_names[trail_joint(bandai, "Left_Ankle")] == "Foot_L"
    assert bandai.joint_names[trail_joint(bandai, "Foot_L")] == "Foot_L"
    assert lab.joint_names[trail_joint(lab, "left_toe")] == "L.Toe.Tip"
    assert lab.joint_names[trail_joint(lab, "left_ankle")].startswith("L.")
    with pytest.raises(FormatError, match=r"no joint 'LeftFoot' for --trail: give one of its joints \(joint_Root, "
                                          r"Hips, .* and \d+ more\) or a canonical joint \(pelvis, .*left_ankle, .*\)$"):
        trail_joint(bandai, "LeftFoot")
    with pytest.raises(FormatError, match="canonical joint names need a rig that maps onto the humanoid body"):
        trail_joint(formats.read(MARKERS), "left_ankle")


def test_one_canonical_trail_is_drawn_on_clips_of_two_rigs(tmp_path):
    """`dlord render walk.bvh bandai.bvh --trail left_wrist`: a trail in both panels (LeftHand failed on Hand_L)."""
    out = tmp_path / "two.gif"
    result = CliRunner().invoke(cli, ["render", str(WALK), str(BANDAI), "-o", str(out), "--fps", "5", "--size",
                                      "320x160", "--trail", "left_wrist", "-q"])
    assert result.exit_code == 0, result.output
    last = gif_frames(out)[-1]
    assert pixels_near(last[:, :160], plotstyle.TRAIL) > 10 and pixels_near(last[:, 160:], plotstyle.TRAIL) > 10
    result = CliRunner().invoke(cli, ["render", str(WALK), str(BANDAI), "-o", str(tmp_path / "no.gif"), "--trail",
                                      "LeftHand"])
    assert result.exit_code == 1 and "or a canonical joint (pelvis" in result.output
    assert not (tmp_path / "no.gif").exists()


def test_markers_without_bones_render_as_points(tmp_path):
    motion = formats.read(MARKERS)
    assert len(motion.parents) == 0
    out = tmp_path / "markers.gif"
    render([motion], out, fps=5, size=(160, 160))
    frames = gif_frames(out)
    assert len(frames) == expected_frames([motion], 5)
    assert np.any(frames[0] != frames[-1])
    assert pixels_near(frames[0], plotstyle.LEFT) + pixels_near(frames[0], plotstyle.RIGHT) > 10


def test_mp4_through_ffmpeg(tmp_path):
    ffmpeg = find_ffmpeg()
    if ffmpeg is None:
        pytest.skip("no ffmpeg (install dlord[video], i.e. imageio-ffmpeg): MP4 output not testable here")
    out = tmp_path / "pair.mp4"
    motions = [formats.read(XIA_SHORT), formats.read(JUMP)]
    render(motions, out, fps=10, size=(241, 121))  # odd sizes are rounded down to even for H.264
    probe = subprocess.run([ffmpeg, "-i", str(out), "-map", "0:v", "-f", "null", "-"], capture_output=True, text=True)
    assert probe.returncode == 0 and "240x120" in probe.stderr and "h264" in probe.stderr
    assert int(re.findall(r"frame=\s*(\d+)", probe.stderr)[-1]) == expected_frames(motions, 10)


def test_mp4_without_ffmpeg_is_one_line_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails, as when the extra is not installed
    monkeypatch.setattr(shutil, "which", lambda name: None)
    out = tmp_path / "x.mp4"
    with pytest.raises(FormatError, match=r"dlord\[video\].*\.gif"):
        render([formats.read(XIA_SHORT)], out)
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_mp4_looks_ffmpeg_up_once(tmp_path, monkeypatch):
    """`render` and `stylize --render` find ffmpeg once per picture (the check before any work finds the one
    that encodes it), with a stand-in ffmpeg that takes the frames and writes a file."""
    import dlord.formats.draw.render as drawing

    fake = tmp_path / "ffmpeg"
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > /dev/null\nprintf mp4 > "$last"\n')
    fake.chmod(0o755)
    looked = []
    monkeypatch.setattr(drawing, "find_ffmpeg", lambda: looked.append(1) or str(fake))
    render([formats.read(XIA_SHORT)], tmp_path / "one.mp4", fps=5, size=(64, 64))
    assert (tmp_path / "one.mp4").read_bytes() == b"mp4" and len(looked) == 1
    model = ROOT / "models" / "default" / "humanoid.dlord"
    if not model.exists():
        pytest.skip("the default model file is not built (examples/train_default_model.sh)")
    looked.clear()
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", str(XIA_SHORT), "-o", "o.npz",
                                      "--render", "o.mp4", "-q"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "o.mp4").read_bytes() == b"mp4" and len(looked) == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"labels": ["one"]}, "1 labels for 2 inputs"),
    ({"keyframes": 3}, "key frames"),
    ({"trail": "NoSuchJoint"}, "no joint 'NoSuchJoint'"),
    ({"fps": -1}, "fps must be positive"),
    ({"size": (4, 4)}, "too small"),
])
def test_bad_options_fail_cleanly(tmp_path, kwargs, message):
    out = tmp_path / "bad.gif"
    with pytest.raises(FormatError, match=message):
        render([formats.read(XIA_SHORT), formats.read(JUMP)], out, **kwargs)
    assert not list(tmp_path.iterdir())


def test_unsupported_output_extension(tmp_path):
    with pytest.raises(FormatError, match=r"\.avi"):
        render([formats.read(XIA_SHORT)], tmp_path / "x.avi")


@pytest.mark.parametrize("output, reason", [
    ("-", "a picture cannot be written to stdout; give a .gif, .mp4 or .png file name"),
    ("r14", "no extension to tell the picture's kind: give a .gif, .mp4 or .png file name"),
])
def test_an_output_without_a_pictures_extension_says_what_is_wrong(tmp_path, monkeypatch, output, reason):
    """Both said `cannot render to '.'`."""
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli, ["render", str(XIA_SHORT), "-o", output])
    assert result.exit_code == 1 and result.output == f"dlord: error: {output}: {reason}\n"
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("name, side", [
    ("LeftFoot", "left"), ("LHipJoint", "left"), ("LThumb", "left"), ("lShoulder", "left"), ("Hand_L", "left"),
    ("hip_l", "left"), ("LASI", "left"), ("Subject:LFHD", "left"), ("RightArm", "right"), ("RHipJoint", "right"),
    ("UpperLeg_R", "right"), ("rKnee", "right"), ("RASI", "right"), ("LowerBack", "centre"), ("Root", "centre"),
    ("Hips", "centre"), ("Neck1", "centre"), ("joint_Root", "centre"), ("Spine", "centre"),
])
def test_body_side_from_names(name, side):
    assert body_side(name) == side


def test_camera_sees_a_walk_from_the_side_moving_right():
    motion = formats.read(WALK)
    from dlord.formats.draw.scene import drawing_clips

    clips, _ = drawing_clips([motion], None, 10.0, None)
    camera = Camera(camera_azimuth(clips, [motion]))
    path = clips[0].source_positions[:, 0]
    screen, _ = camera.project(path[-1] - path[0])
    assert screen[0] > 0.8 * np.linalg.norm((path[-1] - path[0])[:2])  # mostly across the screen, to the right
    up, _ = camera.project(np.array([0.0, 0.0, 1.0]))
    assert up[1] > 0.9 and abs(up[0]) < 1e-9  # Z up stays vertical


def test_unknown_units_beside_metres_are_scaled_to_a_body():
    from dlord.formats.draw.scene import ASSUMED_CHAIN_M, _unit_scales
    from dlord.formats.body.geometry import bone_lengths
    from dlord.formats.body.skeleton import longest_chain

    xia, bandai = formats.read(XIA_SHORT, units="unknown"), formats.read(BANDAI)  # Xia units, as if not detected
    assert xia.metres_per_unit() is None and bandai.units == "cm"
    assert _unit_scales([xia, xia]) == [1.0, 1.0]  # nothing known: drawn as they are, sizes comparable
    xia_scale, bandai_scale = _unit_scales([xia, bandai])
    assert bandai_scale == 0.01
    chain = longest_chain(xia.parents, np.median(bone_lengths(xia.positions, xia.parents), axis=0))
    assert chain * xia_scale == pytest.approx(ASSUMED_CHAIN_M)


def test_cli_render_gif_and_errors(tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli.gif"
    result = runner.invoke(cli, ["render", str(XIA_SHORT), str(JUMP), "-o", str(out), "--fps", "5", "--size",
                                 "200x100", "--labels", "style: neutral | content: jump", "-q"])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == str(out)
    frames = expected_frames([formats.read(XIA_SHORT), formats.read(JUMP)], 5)
    assert Image.open(out).size == (200, 100) and Image.open(out).n_frames == frames
    bad = runner.invoke(cli, ["render", str(XIA_SHORT), "-o", str(tmp_path / "y.gif"), "--size", "big"])
    assert bad.exit_code == 1 and "WIDTHxHEIGHT" in bad.output and "Traceback" not in bad.output
    missing = runner.invoke(cli, ["render", str(tmp_path / "nope.bvh"), "-o", str(tmp_path / "z.gif")])
    assert missing.exit_code == 1 and "no such file" in missing.output


def test_plotstyle_figure_is_exact_and_style_does_not_leak():
    import matplotlib

    before = matplotlib.rcParams["font.size"]

    @plotstyle.styled
    def draw():
        fig = plotstyle.figure(321, 123)
        fig.canvas.draw()
        return fig.canvas.get_width_height(), matplotlib.rcParams["font.size"]

    size, inside = draw()
    assert size == (321, 123) and inside == plotstyle.FONT_SIZE
    assert matplotlib.rcParams["font.size"] == before


def test_importing_formats_stays_light():
    code = ("import sys, dlord.formats, dlord.formats.draw.render, dlord.formats.files.gltf, dlord.formats.draw.plotstyle, dlord.cli.main; "
            "dlord.formats.registry.formats(); "
            "print(sorted(m for m in ('matplotlib', 'PIL', 'trimesh', 'torch') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_frames_with_every_marker_missing_render_without_warnings(tmp_path):
    import warnings
    from dataclasses import replace

    motion = formats.read(MARKERS)
    positions = motion.positions.copy()
    positions[10:14] = np.nan  # a dropout: no marker seen for four frames
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        render([replace(motion, positions=positions)], tmp_path / "gap.gif", fps=10, size=(120, 120))
        render([replace(motion, positions=positions)], tmp_path / "gap.png", keyframes=2, size=(160, 100))
    assert Image.open(tmp_path / "gap.gif").n_frames == expected_frames([motion], 10)



def test_a_key_frame_with_every_marker_missing_is_drawn(tmp_path):
    """A sheet's key frame in which no marker is seen (BTK's Gait.c3d begins with one) is drawn about the nearest
    frame that shows the figure (its centre was NaN: 'arange: cannot compute length', a traceback)."""
    from dataclasses import replace

    motion = formats.read(MARKERS)
    positions = motion.positions.copy()
    positions[:3] = np.nan
    out = tmp_path / "sheet.png"
    render([replace(motion, positions=positions)], out, keyframes=3, size=(240, 100))
    assert Image.open(out).size == (240, 100)

def test_inputs_of_different_rates_share_one_time_axis():
    from dlord.formats.draw.scene import drawing_clips

    bandai, xia = formats.read(BANDAI), formats.read(XIA_SHORT)  # 37 @ 30 fps (1.2 s), 79 @ 120 fps (0.65 s)
    clips, times = drawing_clips([bandai, xia], None, 10.0, None)
    assert len(times) == expected_frames([bandai, xia], 10) == 13
    for clip, motion, moving in ((clips[0], bandai, range(13)), (clips[1], xia, range(7))):
        for k in moving:  # output frame k is the source frame at k / 10 s (the files' rates are 30.00003, 120.0048)
            source = clip.source_positions[min(round(k / 10.0 * motion.fps), motion.n_frames - 1)]
            np.testing.assert_allclose(clip.positions[k], source, atol=0.002 * np.ptp(source[:, 2]))
    for k in range(8, 13):  # past its end the shorter clip holds its last frame
        np.testing.assert_array_equal(clips[1].positions[k], clips[1].source_positions[-1])


def test_a_frame_rate_for_a_png_sheet_is_refused(tmp_path):
    """--fps was silently ignored for a .png key-frame sheet (it draws poses evenly over time, at no rate)."""
    with pytest.raises(FormatError, match="frame rate is a video's"):
        render([formats.read(XIA_SHORT)], tmp_path / "sheet.png", fps=10)
    assert not list(tmp_path.iterdir())
