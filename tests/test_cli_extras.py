"""Smaller things people expect: `dlord info MODEL` (a model card), shell completion, one error line for a missing
input, and the rule that 1-2 frame clips get no confident label."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.motion import too_short_to_label

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "default" / "humanoid.dlord"
XIA = ROOT / "tests" / "fixtures" / "bvh" / "neutral_18_000.bvh"


def test_info_model_card(tmp_path):
    result = CliRunner().invoke(cli, ["info", str(MODEL), "--json"])
    assert result.exit_code == 0, result.output
    card = json.loads(result.stdout)
    assert card["kind"] == "model" and card["sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()
    assert "normal" in card["classes"] and "walk" in card["contents"] and "pelvis" in card["joints"]
    training = card["training"]
    assert training["preset"] and training["seconds"] > 0 and training["clips"] == len(training["sources"]) > 0
    assert card["scores"] is None
    text = CliRunner().invoke(cli, ["info", str(MODEL)])
    assert text.exit_code == 0
    assert f"sha256 {card['sha256']}" in text.stdout and "scores: none in the bundle" in text.stdout
    assert f"preset {training['preset']}" in text.stdout and "min on" in text.stdout
    fake = tmp_path / "fake.dlord"
    fake.write_bytes(b"PK\x03\x04 not really a bundle")
    bad = CliRunner().invoke(cli, ["info", str(fake)])
    assert bad.exit_code == 1 and bad.output.startswith(f"dlord: error: {fake}: not a dlord model bundle")


def test_help_documents_shell_completion_and_it_completes():
    help_text = CliRunner().invoke(cli, ["--help"]).stdout
    assert '_DLORD_COMPLETE=bash_source dlord' in help_text
    env = {**os.environ, "_DLORD_COMPLETE": "bash_complete", "COMP_WORDS": "dlord vi", "COMP_CWORD": "1"}
    done = subprocess.run([sys.executable, "-m", "dlord.cli.main"], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and "plain,view" in done.stdout.split()
    env["_DLORD_COMPLETE"] = "bash_source"
    script = subprocess.run([sys.executable, "-m", "dlord.cli.main"], env=env, capture_output=True, text=True,
                            timeout=60).stdout
    assert "_dlord_completion" in script and "complete -o nosort -F _dlord_completion dlord" in script


@pytest.mark.parametrize("args", [
    ["info", "{missing}"], ["render", "{missing}", "-o", "{tmp}/x.gif"], ["export", "{missing}", "-o", "{tmp}/x.glb"],
    ["view", "{missing}", "-o", "{tmp}/x.html"], ["convert", "{missing}", "-o", "{tmp}/x.csv"],
    ["preprocess", str(ROOT / "tests" / "fixtures" / "bvh"), "-o", "{tmp}/c.h5", "--manifest", "{missing}"],
])
def test_a_missing_input_is_one_error_line(tmp_path, args):
    missing = tmp_path / "missing.bvh"
    args = [a.format(missing=missing, tmp=tmp_path) for a in args]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.startswith("dlord: error:")]
    assert lines and str(missing) in result.output and "Invalid value" not in result.output
    assert "Traceback" not in result.output and "Usage:" not in result.output


def test_info_of_a_folder_is_one_error_line_and_of_a_run_folder_its_model_card(tmp_path):
    """`dlord info RUN` of a `dlord train -o RUN` folder was 'is a folder', where --model RUN takes it."""
    result = CliRunner().invoke(cli, ["info", str(tmp_path)])
    assert result.exit_code == 1 and result.output.startswith(f"dlord: error: {tmp_path}: is a folder")
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.dlord").symlink_to(MODEL)
    card = CliRunner().invoke(cli, ["info", str(run), "--json"])
    assert card.exit_code == 0, card.output
    assert json.loads(card.stdout)["sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()


def test_a_folder_given_as_style_is_said_to_be_one(tmp_path):
    """`--style clips/` (a folder, no style's name) was 'no such file, and not a style of the model'."""
    result = CliRunner().invoke(cli, ["stylize", "--style", str(tmp_path), "--content", str(XIA), "-o",
                                      str(tmp_path / "out.bvh")])
    assert result.exit_code == 1 and f"{tmp_path}: is a folder, not a motion file, and not a style" in result.output


def test_one_or_two_frames_or_under_a_quarter_second_are_too_short_to_label():
    motion = formats.read(XIA)
    assert too_short_to_label(motion) is None
    for n in (1, 2):
        pose = motion.subset(motion.joint_names)
        pose.positions = pose.positions[:n]
        warning = too_short_to_label(pose)
        assert warning and f"only {n} frame" in warning and str(XIA) in warning
    for n, short in ((4, True), (20, True), (40, False)):  # (at 120 fps, 0.16 and 0.33 s)
        cut = motion.subset(motion.joint_names)
        cut.positions = cut.positions[:n]
        warning = too_short_to_label(cut, "the action it gives is a guess")
        assert (warning is not None) == short, (n, warning)
        assert not short or ("less than a step: the action it gives is a guess" in warning and str(XIA) in warning)


@pytest.mark.parametrize("ext", ["h5", "npz"])
def test_info_shows_the_codes_encode_wrote(tmp_path, ext):
    """`dlord info CODES` of what `dlord encode -o CODES` wrote: its clips and their nearest labels, as encode printed
    them (it was 'not a dlord cache (HDF5 file without a schema_version attribute)' / 'not a dlord motion
    archive: missing array(s) positions, ...')."""
    codes = tmp_path / f"codes.{ext}"
    encoded = CliRunner().invoke(cli, ["encode", str(XIA), "-o", str(codes), "-q"])
    assert encoded.exit_code == 0, encoded.output
    text = CliRunner().invoke(cli, ["info", str(codes)])
    assert text.exit_code == 0, text.output
    lines = text.stdout.splitlines()
    assert lines[0].startswith(f"{codes}: dlord encode codes of 1 clip(s): class ") and lines[1:] == \
        encoded.stdout.splitlines()
    card = json.loads(CliRunner().invoke(cli, ["info", str(codes), "--json"]).stdout)
    assert card["kind"] == "codes" and card["clips"] == 1 and card["rows"][0]["file"] == str(XIA)
    assert set(card["code_sizes"]) == {"class", "content", "au"} and min(card["code_sizes"].values()) > 0


def test_stylize_warns_of_a_pose_given_as_style_or_content(tmp_path):
    """A T-pose (2 frames) given to stylize holds no style and no action: as encode does, it says so, once per
    file, on stderr (the output was written with no word of it)."""
    lines = XIA.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("Frames:"))
    pose = tmp_path / "tpose.bvh"
    pose.write_text("\n".join(lines[:at] + ["Frames: 2"] + lines[at + 1:at + 4]) + "\n")
    result = CliRunner().invoke(cli, ["stylize", "--style", str(pose), "--content", str(pose), "-o",
                                      str(tmp_path / "o.bvh"), "-q"])
    assert result.exit_code == 0, result.output
    assert result.stderr.count("only 2 frames") == 2, result.stderr
    assert f"{pose}: only 2 frames (a pose such as a T-pose, not a motion): the style it gives is a guess" in \
        result.stderr and "the action it gives is a guess" in result.stderr
    plain = CliRunner().invoke(cli, ["stylize", "--style", str(XIA), "--content", str(XIA), "-o",
                                     str(tmp_path / "p.bvh"), "-q"])
    assert plain.exit_code == 0 and "only" not in plain.stderr


def test_sample_warns_of_a_pose_or_a_cut_given_as_its_class_or_content(tmp_path):
    """`sample --class FILE --content FILE` reads its example clips as stylize reads them, and warns as it does:
    a 2-frame pose as the class example, a 0.03-s cut as the content example."""
    lines = XIA.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("Frames:"))
    pose, cut = tmp_path / "tpose.bvh", tmp_path / "cut.bvh"
    pose.write_text("\n".join(lines[:at] + ["Frames: 2"] + lines[at + 1:at + 4]) + "\n")
    cut.write_text("\n".join(lines[:at] + ["Frames: 5"] + lines[at + 1:at + 7]) + "\n")
    result = CliRunner().invoke(cli, ["sample", "--class", str(pose), "--content", str(cut), "-n", "1", "-o",
                                      str(tmp_path / "out"), "-q"])
    assert result.exit_code == 0, result.output
    assert f"{pose}: only 2 frames (a pose such as a T-pose, not a motion): the style it gives is a guess" in \
        result.stderr, result.stderr
    assert f"{cut}: only 0.03 s of motion (5 frames), less than a step: the action it gives is a guess" in \
        result.stderr, result.stderr
    plain = CliRunner().invoke(cli, ["sample", "--class", str(XIA), "--content", str(XIA), "-n", "1", "-o",
                                     str(tmp_path / "plain"), "-q"])
    assert plain.exit_code == 0 and "only" not in plain.stderr


@pytest.mark.parametrize("name", ["preprocess", "train", "encode", "stylize", "evaluate", "render", "convert"])
def test_every_command_with_progress_has_quiet(name):
    result = CliRunner().invoke(cli, [name, "--help"])
    assert result.exit_code == 0 and "--quiet" in result.output


@pytest.mark.parametrize("name,out", [("export", "x.glb"), ("view", "x.html")])
def test_quiet_silences_the_summary_line_of_export_and_view(tmp_path, name, out):
    """A script passes -q to every command; export and view refused it and always wrote a summary to stderr."""
    lines = {}
    for quiet in ([], ["-q"]):
        result = CliRunner().invoke(cli, [name, str(XIA), "-o", str(tmp_path / out), "--force", *quiet])
        assert result.exit_code == 0, result.output
        assert result.stdout.strip() == str(tmp_path / out)
        lines[bool(quiet)] = result.stderr
    assert lines[False].startswith(f"dlord: {tmp_path / out}: ") and lines[True] == ""


def test_a_run_folder_given_as_model_is_the_model_it_wrote(tmp_path):
    """`--model run1` (the folder `train -o run1` writes) said 'Is a directory'."""
    run_dir = tmp_path / "run1"
    run_dir.mkdir()
    args = ["sample", "--model", str(run_dir), "--list-labels"]
    empty = CliRunner().invoke(cli, args)
    assert empty.exit_code == 1 and f"{run_dir}: a folder without a model.dlord (from --model)" in empty.output
    (run_dir / "model.dlord").write_bytes(MODEL.read_bytes())
    listed = CliRunner().invoke(cli, args)
    assert listed.exit_code == 0 and "elderly" in listed.output


def test_a_named_pipe_is_refused_by_every_command_that_reads_one(tmp_path):
    """`info x.bvh` on a FIFO waited for ever on its magic bytes; as a style or a --class it was 'no such file'."""
    pipe = tmp_path / "x.bvh"
    os.mkfifo(pipe)
    for args in (["info", str(pipe)], ["stylize", "--style", str(pipe), "--content", str(XIA), "-o",
                                       str(tmp_path / "o.bvh")],
                 ["sample", "--class", str(pipe), "--content", "walk", "-o", str(tmp_path / "s")]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 1 and f"{pipe}: not a regular file (a pipe or a device)" in result.output, args


def test_every_option_of_every_command_is_explained_in_its_help():
    """`dlord COMMAND --help` gives all options: sample's -o/--out-dir and --seed, train's and evaluate's --seed
    showed only their default, not what they are."""
    import click

    ctx = click.Context(cli)
    unexplained = [f"{name} {option.opts[-1]}" for name in cli.list_commands(ctx)
                   for option in cli.get_command(ctx, name).params
                   if isinstance(option, click.Option) and not option.hidden and not (option.help or "").strip()]
    assert unexplained == []


def test_a_batch_convert_writes_no_progress_to_a_redirected_stderr(tmp_path):
    """A pipeline's stderr is a file, not a terminal: it gets errors and warnings only, never a progress bar."""
    src = ROOT / "examples" / "data" / "proud_walk.bvh"
    inputs = []
    for k in range(9):
        inputs.append(tmp_path / f"walk{k}.bvh")
        inputs[-1].write_bytes(src.read_bytes())
    proc = subprocess.run([sys.executable, "-m", "dlord.cli.main", "convert", *map(str, inputs), "--to", "csv"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(p.with_suffix(".csv")) for p in inputs] and proc.stderr == ""


def test_a_long_task_says_where_it_is_on_a_redirected_stderr(monkeypatch, capsys):
    """A redirected stderr gets no bar: a task that runs long says where it is in a line every PLAIN_EVERY s (a
    quick one says nothing, as above); a second pass over the files (preprocess's second read) is timed anew."""
    from types import SimpleNamespace

    from dlord.cli import ui

    clock = SimpleNamespace(now=0.0)
    monkeypatch.setattr(ui, "time", SimpleNamespace(monotonic=lambda: clock.now))
    bar = ui.progress()
    assert isinstance(bar, ui._PlainProgress)  # (capsys: stderr is no terminal)
    task = bar.add_task("reading", total=None, info="", unit="files")
    bar.update(task, total=100, completed=0)
    for k in range(100):
        clock.now += 1.0
        bar.update(task, advance=1, info=f"clip{k}.bvh")
    clock.now += 10.0
    bar.update(task, total=100, completed=0)
    clock.now += 30.0
    bar.update(task, advance=50, info="again.bvh")
    assert capsys.readouterr().err.splitlines() == [
        "dlord: reading: 30/100 files, clip29.bvh; 30 s elapsed, ~1m10s left",
        "dlord: reading: 60/100 files, clip59.bvh; 1m00s elapsed, ~40 s left",
        "dlord: reading: 90/100 files, clip89.bvh; 1m30s elapsed, ~10 s left",
        "dlord: reading: 50/100 files, again.bvh; 30 s elapsed, ~30 s left"]


def test_info_reads_dlords_own_npz_motion_files(tmp_path):
    """An .npz is a zip archive like a model bundle: info must read it as the motion it is."""
    out = tmp_path / "walk.npz"
    assert CliRunner().invoke(cli, ["convert", str(ROOT / "examples" / "data" / "proud_walk.bvh"), "-o",
                                    str(out)]).exit_code == 0
    result = CliRunner().invoke(cli, ["info", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["frames"] == 326


def test_an_npz_is_named_as_itself_and_its_recorded_source_as_extra(tmp_path):
    """`info` and the errors about an .npz name the .npz, not the clip it was written from (which `info` shows as
    extra information)."""
    walk = ROOT / "examples" / "data" / "proud_walk.bvh"
    out = tmp_path / "walk.npz"
    assert CliRunner().invoke(cli, ["convert", str(walk), "-o", str(out)]).exit_code == 0
    shown = json.loads(CliRunner().invoke(cli, ["info", str(out), "--json"]).stdout)
    assert shown["source"] == str(out) and shown["original_source"] == str(walk)
    printed = CliRunner().invoke(cli, ["info", str(out)]).output.splitlines()
    assert printed[0].startswith(f"{out}: 326 frames") and printed[1] == f"written from: {walk}"
    points = tmp_path / "points.npz"  # a marker file that maps onto no body, as an archive
    assert CliRunner().invoke(cli, ["convert", str(ROOT / "tests" / "fixtures" / "markers" / "pc_real.c3d"), "-o",
                                    str(points)]).exit_code == 0
    for args in (["info", str(points)], ["stylize", "--style", "elderly", "--content", str(points), "-o",
                                         str(tmp_path / "o.csv")]):
        result = CliRunner().invoke(cli, args)
        lines = [line for line in result.output.splitlines() if "not a humanoid rig" in line]
        assert lines and all(line.startswith(("humanoid: ", f"dlord: error: {points}: ")) for line in lines)
        assert not [line for line in result.output.splitlines() if "pc_real.c3d" in line
                    and not line.startswith("written from: ")] and "Traceback" not in result.output
    assert result.exit_code == 1 and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("version,shown", [(np.array(["zz"]), "['zz']"), (np.array([]), "[]"),
                                           (np.float64("nan"), "nan")])
def test_an_npz_with_a_damaged_version_is_one_line(tmp_path, version, shown):
    """int() of the stored npz_version raised a TypeError's traceback for an array of text or of no value."""
    out = tmp_path / "walk.npz"
    assert CliRunner().invoke(cli, ["convert", str(ROOT / "examples" / "data" / "proud_walk.bvh"), "-o",
                                    str(out)]).exit_code == 0
    with np.load(out) as archive:
        arrays = dict(archive)
    np.savez(out, **{**arrays, "npz_version": version})
    result = CliRunner().invoke(cli, ["info", str(out)])
    assert result.exit_code == 1 and result.output == (f"dlord: error: {out}: inconsistent motion archive "
                                                       f"(npz_version is {shown}, not one integer)\n")


@pytest.mark.parametrize("command", ["convert", "encode", "preprocess"])
def test_a_motion_file_piped_into_a_file_list_is_one_line_not_a_name_per_line(tmp_path, fixtures, command):
    """'-' reads file names, one a line. `cat take.bvh | dlord convert - ...` took each line of the BVH for a file
    name (a 'no such file' per line, or '-o takes exactly one input, got 142'), and a C3D's bytes made a traceback
    (ValueError: embedded null byte) in convert and preprocess, and were printed back by encode."""
    walk = ROOT / "examples" / "data" / "proud_walk.bvh"
    c3d = next((fixtures / "markers").glob("*.c3d"))
    args = {"convert": ["convert", "-", "--to", "csv", "--out-dir", str(tmp_path)], "encode": ["encode", "-"],
            "preprocess": ["preprocess", "-", "-o", str(tmp_path / "x.h5")]}[command]
    for piped, what in ((walk.read_bytes(), "a BVH file's text"), (c3d.read_bytes(), "binary data")):
        result = CliRunner().invoke(cli, args, input=piped, catch_exceptions=False)
        assert result.exit_code == 1, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"dlord: error: -: stdin holds {what}"), lines
    assert list(tmp_path.iterdir()) == []
    if command == "convert":  # a list of names still works
        result = CliRunner().invoke(cli, args, input=f"{walk}\n\n", catch_exceptions=False)
        assert result.exit_code == 0 and result.stdout.strip() == str(tmp_path / "proud_walk.csv")


def test_a_folder_option_given_dash_is_refused_and_makes_no_folder_named_dash(tmp_path, monkeypatch):
    """`-o -` is stdout for a file output; `sample -o -`, `convert --out-dir -`, `train -o -` and `evaluate --report
    -` made a folder named '-' in the working folder and wrote their files into it."""
    monkeypatch.chdir(tmp_path)
    for args in (["sample", "--class", "old", "--content", "walk", "-n", "1", "-o", "-"],
                 ["convert", str(XIA), "--to", "csv", "--out-dir", "-"],
                 ["train", str(tmp_path / "x.h5"), "-o", "-"],
                 ["evaluate", str(tmp_path / "x.h5"), "--report", "-"]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 1, (args, result.output)
        assert result.output.startswith("dlord: error: -: ") and result.output.count("\n") == 1, args
        assert "folder" in result.output and not (tmp_path / "-").exists(), args
