"""Issue #14's bad-input and fault corpus, run as a user would: each case's exit code, no traceback, and no input
or earlier output changed (checksums before and after). In process (CliRunner) except where a signal is the case."""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats.atomic import atomic_path, remove_stale_parts
from dlord.formats.errors import joint_mismatch
from tests.conftest import ROOT
from tests.corpus import DAMAGES, damage_cache, make_corpus

DEFAULT_MODEL = ROOT / "models" / "default" / "humanoid.dlord"
needs_model = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="the default model file is not built "
                                 "(examples/train_default_model.sh)")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("corpus")
    make_corpus(folder)
    result = CliRunner().invoke(cli, ["preprocess", str(folder / "src"), "-o", str(folder / "good.h5"), "--workers",
                                      "1", "-q", "--frames", "32"])
    assert result.exit_code == 0, result.output
    for damage in DAMAGES:
        damage_cache(folder / "good.h5", folder / f"{damage}.h5", damage)
    shutil.copy(folder / "good.h5", folder / "scrambled.h5")  # consistent, but its values are no normalized clips
    with h5py.File(folder / "scrambled.h5", "a") as f:
        f["positions"][...] = f["positions"][...] * 55 + 1
    shutil.copy(folder / "a" / "x.bvh", folder / "take")  # a clip saved without its extension
    points = CliRunner().invoke(cli, ["convert", str(folder / "a" / "x.bvh"), "-o", str(folder / "points.csv")])
    assert points.exit_code == 0, points.output
    (folder / "pairs_same_output.txt").write_text(f"a/x.bvh,b/x.bvh,{folder}/o/same.csv\n"
                                                  f"b/x.bvh,a/x.bvh,{folder}/o/same.csv\n")
    (folder / "earlier.csv").write_text("an output of an earlier run\n")
    (folder / "pairs_self.csv").write_text("a/x.bvh,b/x.bvh,pairs_self.csv\n")  # its own output: a typo
    (folder / "map.csv").write_text("left_knee,LeftLeg\n")
    (folder / "labels.csv").write_text("path,class,content\nsrc/angry_18_000.bvh,angry,walk\n")
    return folder


@pytest.fixture
def case(corpus, tmp_path) -> Path:
    """A fresh copy of the corpus for one case (cwd inside it, so relative paths in pairs files work)."""
    folder = tmp_path / "c"
    shutil.copytree(corpus, folder)
    pairs = folder / "pairs_same_output.txt"
    pairs.write_text(pairs.read_text().replace(str(corpus), str(folder)))
    cwd = os.getcwd()
    os.chdir(folder)
    yield folder
    os.chdir(cwd)


def checksums(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def invoke(folder: Path, args: list[str], allowed_changes: tuple[str, ...] = ()):
    """Run one command; assert no traceback, no leftover temp file, and no file of the corpus changed."""
    before = checksums(folder)
    result = CliRunner().invoke(cli, [a.replace("{C}", str(folder)) for a in args])
    after = checksums(folder)
    assert "Traceback" not in result.output, result.output
    assert not isinstance(result.exception, Exception) or isinstance(result.exception, SystemExit), \
        repr(result.exception)
    changed = [k for k in before if after.get(k) != before[k] and k not in allowed_changes]
    assert not changed, f"changed or removed: {changed}"
    assert not [k for k in after if Path(k).name.startswith(".") and ".part" in k]
    return result


# (case name, arguments, exit code, a regex the one-line error matches)
REFUSED = [
    # data loss: an output that is an input, or two jobs writing one file, is refused before any work
    ("preprocess -o an input", ["preprocess", "{C}/src", "-o", "{C}/src/angry_18_000.bvh", "-q"], 1,
     r"src/angry_18_000\.bvh: the output would overwrite the input"),
    ("stylize -o the content", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "b/x.bvh"], 1,
     "would overwrite the input"),
    ("stylize -o the style", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "{C}/a/x.bvh"], 1,
     "would overwrite the input"),
    ("convert two inputs one output", ["convert", "a/x.bvh", "b/x.bvh", "--to", "csv", "--out-dir", "o"], 1,
     r"o/x\.csv: two jobs of this run would write this one file \(a/x\.bvh and b/x\.bvh\)"),
    ("convert -o the input", ["convert", "a/x.bvh", "-o", "a/x.bvh"], 1, "would overwrite the input"),
    ("info of a file without an extension", ["info", "take"], 1,
     r"take: no reader for a file without an extension \(known: bvh, "),
    ("stylize --content -", ["stylize", "--style", "a/x.bvh", "--content", "-", "-o", "o.bvh"], 1,
     r"-: a clip is read from a file, not from stdin; give its file name$"),
    ("convert points to BVH", ["convert", "points.csv", "-o", "o.bvh"], 1, r"points\.csv: cannot write BVH from a "
     r"marker / joint-position file: it holds no joint rotations \(convert writes BVH and FBX from BVH or FBX\)$"),
    ("convert points to FBX", ["convert", "points.csv", "-o", "o.fbx"], 1, r"points\.csv: cannot write FBX from a "
     r"marker / joint-position file: it holds no joint rotations \(convert writes BVH and FBX from BVH or FBX\)$"),
    ("stylize --pairs over the pairs file --force", ["stylize", "--pairs", "pairs_self.csv", "--force"], 1,
     r"pairs_self\.csv: the output would overwrite the input"),
    ("stylize -o the --joint-map --force", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "--joint-map",
                                            "map.csv", "-o", "map.csv", "--force"], 1,
     r"map\.csv: the output would overwrite the input"),
    ("preprocess -o the --manifest --force", ["preprocess", "src", "--layout", "folder", "--manifest", "labels.csv",
                                              "-o", "labels.csv", "--force", "-q"], 1,
     r"labels\.csv: the output would overwrite the input"),
    ("preprocess -o a CSV", ["preprocess", "src", "-o", "cache.csv", "-q"], 1,
     r"cache\.csv: a cache is an HDF5 file; name it \.h5$"),
    ("stylize --pairs missing", ["stylize", "--pairs", "missing.csv"], 1,
     r"missing\.csv: cannot read the pairs file: no such file or directory$"),
    ("stylize --pairs a folder", ["stylize", "--pairs", "src"], 1, r"src: cannot read the pairs file: is a folder$"),
    ("stylize --pairs a C3D", ["stylize", "--pairs", "scale_inf.c3d"], 1,
     r"scale_inf\.c3d: cannot read the pairs file: not UTF-8 text \(byte 0x[0-9a-f]{2} at offset \d+\)$"),
    ("info --joint-map missing", ["info", "a/x.bvh", "--joint-map", "missing.json"], 1,
     r"missing\.json: cannot read the joint map: no such file or directory$"),
    ("info --joint-map a C3D", ["info", "a/x.bvh", "--joint-map", "scale_inf.c3d"], 1,
     r"scale_inf\.c3d: cannot read the joint map: not UTF-8 text \(byte 0x[0-9a-f]{2} at offset \d+\)$"),
    ("stylize --joint-map missing", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                                     "--joint-map", "missing.json"], 1,
     r"^dlord: error: missing\.json: cannot read the joint map: no such file or directory$"),
    ("encode --joint-map missing", ["encode", "a/x.bvh", "--joint-map", "missing.json"], 1,
     r"^dlord: error: missing\.json: cannot read the joint map: no such file or directory$"),
    ("encode --joint-map a folder", ["encode", "a/x.bvh", "--joint-map", "src"], 1,
     r"^dlord: error: src: cannot read the joint map: is a folder$"),
    ("encode -o the --joint-map --force", ["encode", "a/x.bvh", "--joint-map", "map.npz", "-o", "map.npz", "--force"],
     1, r"map\.npz: the output would overwrite the input"),
    ("stylize --pairs one output twice", ["stylize", "--pairs", "pairs_same_output.txt"], 1,
     r"same\.csv: two jobs .*\(pairs_same_output\.txt: line 1 and pairs_same_output\.txt: line 2\)"),
    ("render -o an input", ["render", "a/x.bvh", "-o", "a/x.bvh"], 1, "would overwrite the input"),
    ("convert -o the input --force", ["convert", "a/x.bvh", "-o", "a/x.bvh", "--force"], 1,
     "would overwrite the input"),
    ("stylize -o a folder", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "src", "-f"], 1,
     "src: is a folder; give an output file name"),
    # unbounded memory: limits on requested sizes, buffers sized by the data
    ("stylize --frames 10000000", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.csv",
                                   "--frames", "10000000"], 2, r"10000000 is not in the range 2<=x<=250000"),
    ("render --size 100000x100000", ["render", "a/x.bvh", "-o", "o.png", "--size", "100000x100000"], 1,
     "--size: each side must be 16 to 8192 pixels"),
    ("info Frames: 100000000", ["info", "huge_header.bvh"], 1, r"only 3 frames found, Frames: says 100000000"),
    # a one-line error where a traceback was
    ("--weights 1,nan", ["stylize", "--style", "a/x.bvh", "--style", "b/x.bvh", "--content", "b/x.bvh", "-o",
                         "o.csv", "--weights", "1,nan"], 1, "--weights: expected finite numbers"),
    ("--weights inf,1", ["stylize", "--style", "a/x.bvh", "--style", "b/x.bvh", "--content", "b/x.bvh", "-o",
                         "o.csv", "--weights", "inf,1"], 1, "--weights: expected finite numbers"),
    *[(f"--weights {weights}", ["stylize", "--style", "a/x.bvh", "--style", "b/x.bvh", "--content", "b/x.bvh", "-o",
                                "o.csv", "--weights", weights], 1,
       r"^dlord: error: --weights: weights must be non-negative with a positive sum$") for weights in ("0,0", "-1,2")],
    *[(f"train on a cache: {damage}", ["train", f"{damage}.h5", "-o", "run"], 1, f"{damage}.h5: damaged dlord cache")
      for damage in DAMAGES],
    ("train on a cache of damaged values", ["train", "scrambled.h5", "-o", "run"], 1,
     r"scrambled\.h5: train positions span 1 to 56, where the normalization puts them in 0\.\.1: a damaged cache"),
    ("C3D SCALE=inf", ["convert", "scale_inf.c3d", "-o", "o.csv"], 1, "POINT:SCALE is inf: it must be a finite"),
    ("C3D SCALE=nan", ["convert", "scale_nan.c3d", "-o", "o.csv"], 1, "POINT:SCALE is nan: it must be a finite"),
    ("--model random bytes", ["stylize", "--model", "random.dlord", "--style", "a/x.bvh", "--content", "b/x.bvh",
                              "-o", "o.csv"], 1, r"random\.dlord: not a dlord model bundle \(not a PyTorch zip"),
    ("--model a cache", ["encode", "a/x.bvh", "--model", "good.h5"], 1, r"good\.h5: .*it is an HDF5 file"),
    ("Frame Time 1e-300", ["info", "tiny_frame_time.bvh"], 1, r"Frame Time must be .* got 1e-300"),
    # write errors: a file where the output's folder should be
    ("convert into a file", ["convert", "a/x.bvh", "-o", "file_not_folder/o.csv"], 1,
     r"file_not_folder/o\.csv: cannot write the file: .*file_not_folder is a file, not a folder"),
    ("preprocess into a file", ["preprocess", "src", "-o", "file_not_folder/c.h5", "-q", "--workers", "1"], 1,
     "is a file, not a folder"),
    ("export into a file", ["export", "a/x.bvh", "-o", "file_not_folder/o.glb"], 1, "is a file, not a folder"),
    ("render into a file", ["render", "a/x.bvh", "-o", "file_not_folder/o.png"], 1, "is a file, not a folder"),
    # found by a new user's session: a page over the content, pictures checked only after the clip was written
    ("stylize --view onto the content", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                                         "--view", "b/x.bvh"], 1, r"b/x\.bvh: --view writes an \.html page"),
    ("stylize --render .txt", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                               "--render", "o.txt"], 1, r"o\.txt: cannot render to '\.txt'"),
    ("stylize --render and --view one file", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                                              "--render", "o.gif", "--view", "o.gif"], 1, "--view writes an .html"),
    ("stylize -o - --json", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "-", "--json"], 1,
     "--json and '-o -' both write to stdout"),
    ("stylize --threads abc", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh", "--threads",
                               "abc"], 1, r"^dlord: error: --threads 'abc': give auto or a positive number$"),
    ("sample --threads 0", ["sample", "--class", "elderly", "--content", "walk", "--threads", "0"], 1,
     r"^dlord: error: --threads '0': give auto or a positive number$"),
    ("stylize --fps nan", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh", "--fps", "nan"],
     2, "expected a finite number, got 'nan'"),
    ("stylize --strength nan", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                                "--strength", "nan"], 2, "expected a finite number, got 'nan'"),
    ("stylize --smooth inf", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.bvh",
                              "--smooth", "inf"], 2, "expected 'auto' or a number from 0 to 64"),
    ("sample -n 100000", ["sample", "--class", "elderly", "--content", "walk", "-n", "100000"], 2,
     r"100000 is not in the range 1<=x<=1000"),
    ("stylize -o without an extension", ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "noext"], 1,
     r"noext: give an output file name with its format's extension \(\.bvh"),
    ("BVH channel 1e30", ["info", "huge_value.bvh"], 1, r"1e\+30 value on line \d+ \(frame values must be finite, "
                                                          r"at most 1e\+15"),
    # found by the twenty-second session's QA pass: tracebacks (All-NaN slice, cannot reshape)
    ("a joint never seen: stylize", ["stylize", "--style", "elderly", "--content", "no_head.npz", "-o", "o.csv"], 1,
     r"no_head\.npz: Head \(head\) has no position in any frame$"),
    ("every position missing", ["stylize", "--style", "elderly", "--content", "all_missing.npz", "-o", "o.csv"], 1,
     r"all_missing\.npz: every position is missing \(NaN\): no joint is seen in any frame$"),
    ("no frames: NPZ", ["info", "no_frames.npz"], 1, r"no_frames\.npz: the file has 0 frames$"),
    ("no frames: convert", ["convert", "no_frames.npz", "-o", "o.csv"], 1, r"no_frames\.npz: the file has 0 frames$"),
    ("no frames: C3D", ["convert", "no_frames.c3d", "--allow-truncated", "-o", "o.csv"], 1,
     r"no_frames\.c3d: truncated: header promises \d+ frames, file holds none$"),
]


@pytest.mark.parametrize("name,args,code,message", REFUSED, ids=[c[0] for c in REFUSED])
def test_refused_with_one_line(case, name, args, code, message):
    result = invoke(case, args)
    assert result.exit_code == code, result.output
    usage = ("Usage:", "Try ")  # click's usage errors print the usage above the one-line error
    lines = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith(usage)]
    assert len(lines) == 1, result.stderr  # (convert of one file: its reason, not also "1 of 1 file(s) failed")
    assert re.search(message, lines[0]), result.stderr


# Every command that writes output files, run where an earlier run's output already is: (arguments, that output)
EARLIER = [
    pytest.param(["convert", "a/x.bvh", "-o", "o.csv"], "o.csv", id="convert"),
    pytest.param(["export", "a/x.bvh", "-o", "o.glb"], "o.glb", id="export"),
    pytest.param(["render", "a/x.bvh", "-o", "o.png"], "o.png", id="render"),
    pytest.param(["view", "a/x.bvh", "-o", "o.html"], "o.html", id="view"),
    pytest.param(["preprocess", "src", "-o", "o.h5", "-q", "--workers", "1", "--frames", "32"], "o.h5",
                 id="preprocess"),
    pytest.param(["encode", "a/x.bvh", "-o", "o.npz"], "o.npz", id="encode", marks=needs_model),
    pytest.param(["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.csv", "-q"], "o.csv",
                 id="stylize", marks=needs_model),
    pytest.param(["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "new.csv", "--render", "o.png",
                  "-q"], "o.png", id="stylize --render", marks=needs_model),
    pytest.param(["sample", "--class", "elderly", "--content", "walk", "-n", "1", "-o", "s", "--format", "csv"],
                 "s/elderly_walk_000.csv", id="sample", marks=needs_model),
]


def _no_work(monkeypatch, loads_model: bool) -> None:
    """Make reading a clip, loading a model, preprocessing and generating fail the test: a refusal must come first."""
    from dlord.formats.datasets import preprocess
    from dlord.formats.files.read_options import ReadOptions
    from dlord.models.engine import Engine
    from dlord.models.stylizer import Stylizer

    def work(*args, **kwargs):
        raise AssertionError("work done before the output was checked")

    for owner, name in [(ReadOptions, "read"), (preprocess, "preprocess"), (Stylizer, "sample"),
                        *([] if loads_model else [(Engine, "load")])]:
        monkeypatch.setattr(owner, name, work)


@pytest.mark.parametrize("args,output", EARLIER)
def test_an_earlier_output_is_refused_before_any_work_unless_forced(case, monkeypatch, args, output):
    (case / output).parent.mkdir(exist_ok=True)
    shutil.copy(case / "earlier.csv", case / output)
    with monkeypatch.context() as patched:
        _no_work(patched, loads_model=args[0] == "sample")  # (sample's output names need the model's labels)
        result = invoke(case, args)  # (and the earlier output unchanged)
    assert result.exit_code == 1, result.output
    line = result.stderr.strip()  # (stylize --render: "1 of the 2 outputs exists; " between)
    assert line.startswith(f"dlord: error: {output} exists (") and line.endswith("pass --force to overwrite)"), line
    assert "\n" not in line
    assert not (case / "new.csv").exists()  # stylize --render: not its clip either
    result = invoke(case, [*args, "-f"], allowed_changes=(output,))
    assert result.exit_code == 0, result.output
    assert (case / output).read_bytes() != (case / "earlier.csv").read_bytes()


@needs_model
def test_a_batch_names_its_first_earlier_output_and_how_many_exist(case):
    (case / "pairs.txt").write_text("a/x.bvh,b/x.bvh,o1.csv\nb/x.bvh,a/x.bvh,o2.csv\na/x.bvh,a/x.bvh,o3.csv\n")
    for name in ("o2.csv", "o3.csv", "s_s1.csv"):
        shutil.copy(case / "earlier.csv", case / name)
    result = invoke(case, ["stylize", "--pairs", "pairs.txt", "-q"])
    assert result.exit_code == 1 and not (case / "o1.csv").exists(), result.output
    assert "o2.csv exists (2 of the 3 outputs exist; pass --force to overwrite)" in result.stderr
    result = invoke(case, ["stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "s.csv", "--samples",
                           "3", "-q"])
    assert "s_s1.csv exists (1 of the 3 outputs exists; pass --force" in result.stderr
    assert not (case / "s_s0.csv").exists()
    result = invoke(case, ["convert", "a/x.bvh", "b/x.bvh", "--to", "csv"])  # a/x.csv, b/x.csv
    assert result.exit_code == 0, result.output
    result = invoke(case, ["convert", "a/x.bvh", "b/x.bvh", "--to", "csv"])
    assert result.exit_code == 1 and "a/x.csv exists (2 of the 2 outputs exist;" in result.stderr
    result = invoke(case, ["stylize", "--pairs", "pairs.txt", "-q", "--force"],
                    allowed_changes=("o2.csv", "o3.csv"))
    assert result.exit_code == 0 and (case / "o1.csv").exists(), result.output


def test_stdout_is_never_an_earlier_output(case):
    (case / "-").write_text("a file named '-'\n")
    result = invoke(case, ["convert", "a/x.bvh", "-o", "-"])
    assert result.exit_code == 0 and result.stdout.startswith("# dlord markers"), result.stderr
    assert (case / "-").read_text() == "a file named '-'\n"


def test_cr_only_line_ends_read(case):
    result = invoke(case, ["info", "cr_only.bvh"])
    assert result.exit_code == 0 and "80 frames" in result.stdout, result.output


def test_deep_chain_writes_without_quadratic_indentation(case):
    result = invoke(case, ["convert", "deep.bvh", "-o", "deep_out.bvh"])
    assert result.exit_code == 0, result.output
    assert (case / "deep_out.bvh").stat().st_size < 5 * (case / "deep.bvh").stat().st_size


def test_duplicate_joint_names_warn_in_one_line(case):
    result = invoke(case, ["info", "duplicate_names.bvh"])
    assert result.exit_code == 0
    assert "dlord: warning: " in result.stderr and "LHipJoint" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_rig_with_two_joints_of_one_name_is_refused_where_an_output_goes_onto_it(case):
    """Two joints named LeftUpLeg: `info` reads the rig (warned), but an output cannot be solved onto it by name
    (a traceback, 'target joint names repeat'): one line naming the rig and the name; in a batch the other pairs
    are written."""
    result = invoke(case, ["stylize", "--style", "elderly", "--content", "duplicate_leg.bvh", "-o", "o.bvh"])
    assert result.exit_code == 1, result.output
    assert result.stderr.splitlines()[-1] == ("dlord: error: duplicate_leg.bvh: two joints of the rig are named "
                                              "'LeftUpLeg': rename one to write an output onto this rig")
    (case / "pairs.txt").write_text("a/x.bvh,duplicate_leg.bvh,p1.bvh\na/x.bvh,b/x.bvh,p2.bvh\n"
                                    "a/x.bvh,no_head.npz,p3.csv\n")
    batch = invoke(case, ["stylize", "--pairs", "pairs.txt", "-q"], allowed_changes=("pairs.txt",))
    assert batch.exit_code == 1 and (case / "p2.bvh").exists(), batch.output
    assert not (case / "p1.bvh").exists() and not (case / "p3.csv").exists()
    assert "two joints of the rig are named 'LeftUpLeg'" in batch.stderr
    assert "no_head.npz: Head (head) has no position in any frame" in batch.stderr
    described = invoke(case, ["info", "no_head.npz"])  # (info describes the file: what keeps it from the body)
    assert described.exit_code == 0 and "humanoid: Head (head) has no position in any frame" in described.stdout


def test_a_c3d_the_disk_could_not_hold_is_one_line_and_no_file(case, monkeypatch):
    """ezc3d's writer reports no failed write: on a full disk (a 100 kB tmpfs) `convert` said it wrote a C3D of
    half its bytes, exit 0. The written file is checked against its header."""
    import ezc3d

    write = ezc3d.c3d.write

    def on_a_full_disk(self, path, *args, **kwargs):
        write(self, path, *args, **kwargs)
        os.truncate(path, 4096)  # (what the disk took; ezc3d says nothing)

    monkeypatch.setattr(ezc3d.c3d, "write", on_a_full_disk)
    result = invoke(case, ["convert", "a/x.bvh", "-o", "o.c3d"])
    assert result.exit_code == 1, result.output
    assert re.fullmatch(r"dlord: error: o\.c3d: cannot write the file: 4096 of its \d+ bytes written \(is the disk "
                        r"full\?\)\n", result.stderr), result.stderr
    assert not (case / "o.c3d").exists()


def test_joint_mismatch_names_the_joints():
    assert joint_mismatch(["Hips", "Spine"], ["Hips", "Chest"]) == (
        "the model's joints (2) do not match the cache's (2): missing from the cache: Spine; only in the cache: Chest")
    assert "another order" in joint_mismatch(["a", "b"], ["b", "a"])
    assert joint_mismatch(["a"], ["a"]) is None


@pytest.mark.parametrize("args", [["convert", "a/x.bvh", "-o", "earlier.csv"],
                                  ["preprocess", "src", "-o", "earlier.h5", "-q", "--workers", "1"],
                                  ["export", "a/x.bvh", "-o", "earlier.glb"],
                                  ["render", "a/x.bvh", "-o", "earlier.png"]], ids=lambda a: a[0])
def test_disk_full_is_one_line_naming_the_output_and_keeps_the_earlier_file(case, monkeypatch, args):
    output = case / args[args.index("-o") + 1]
    if not output.exists():
        shutil.copy(case / "earlier.csv", output)

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    result = invoke(case, [*args, "--force"])
    assert result.exit_code == 1, result.output
    assert f"{args[args.index('-o') + 1]}: cannot write the file: No space left on device" in result.stderr
    assert ".part" not in result.stderr


def _run_dlord(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dlord.cli.main", *args], **kwargs)


def _as_terminal_job() -> None:
    """A child as a shell starts a foreground job: Ctrl-C and SIGTERM neither ignored nor blocked. (A test process
    may pass on an ignored or blocked SIGINT -- a child inherits both, and then rightly keeps running, as a
    background job of a script does.)"""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_closed_stdout_exits_quietly(case):
    child = _run_dlord("convert", "a/x.bvh", "-o", "-", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.read(100)
    child.stdout.close()  # `| head -c 100`
    assert child.wait(60) == 141
    assert child.stderr.read() == b""


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to follow the worker processes")
@pytest.mark.parametrize("signum,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGKILL, -9)],
                         ids=["SIGTERM", "SIGINT", "SIGKILL"])
def test_killed_preprocess_leaves_no_process_and_no_temp_file(case, signum, code):
    source = case / "many"
    source.mkdir()
    for i in range(40):
        for clip in (case / "src").iterdir():
            shutil.copy(clip, source / clip.name.replace("_18_", f"_{i:02d}_"))
    before = checksums(case)
    child = _run_dlord("preprocess", str(source), "-o", str(case / "c.h5"), "--workers", "2", "-q",
                       stderr=subprocess.PIPE, start_new_session=True, preexec_fn=_as_terminal_job)
    workers: set[int] = set()
    deadline = time.monotonic() + 60
    while len(workers) < 3 and time.monotonic() < deadline and child.poll() is None:  # forkserver + 2 workers
        workers |= _descendants(child.pid)
        time.sleep(0.05)
    assert child.poll() is None and len(workers) >= 3, "preprocess ended before it was killed"
    sent = time.monotonic()
    os.kill(child.pid, signum)
    assert child.wait(10) == code
    assert time.monotonic() - sent < 3  # acts at once, not after the chunks in flight
    while time.monotonic() - sent < 5 and any(_running(p) for p in workers):
        time.sleep(0.05)
    assert not [p for p in workers if _running(p)], "worker processes outlived preprocess"
    assert b"Traceback" not in child.stderr.read()
    after = checksums(case)
    assert all(after.get(k) == v for k, v in before.items())
    assert not (case / "c.h5").exists() and not list(case.glob(".c.h5*"))


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to see the worker processes start")
def test_ctrl_c_as_the_worker_processes_start_says_one_line(case):
    """A Ctrl-C goes to every process of the command (the terminal signals its process group): one that came as
    preprocess's forkserver was importing its modules printed the forkserver's traceback, and one after the workers
    ran left multiprocessing's resource tracker warning of leaked semaphores, under the one line."""
    def forkserver_of(pid: int) -> bool:
        return any(b"forkserver" in _cmdline(p) for p in _descendants(pid))

    source = case / "many"  # (enough clips that the workers are still reading: a run that had ended and was
    source.mkdir()  # leaving, its handlers already Python's defaults, died of the signal, no line at all)
    for i in range(40):
        for clip in (case / "src").iterdir():
            shutil.copy(clip, source / clip.name.replace("_18_", f"_{i:02d}_"))
    for delay in (0.05, 0.3):  # (as the forkserver imports its modules; as the workers read)
        child = _run_dlord("preprocess", str(source), "-o", str(case / "c.h5"), "--workers", "2", "-q",
                           stderr=subprocess.PIPE, start_new_session=True, preexec_fn=_as_terminal_job)
        deadline = time.monotonic() + 60
        while not forkserver_of(child.pid) and time.monotonic() < deadline and child.poll() is None:
            time.sleep(0.002)
        time.sleep(delay)
        assert child.poll() is None, "preprocess ended before it was interrupted"
        os.killpg(child.pid, signal.SIGINT)
        _, err = child.communicate(timeout=30)  # (until every process holding its stderr is gone)
        assert child.returncode == 130 and err == b"dlord: interrupted\n", (delay, err.decode()[-600:])
        assert not (case / "c.h5").exists()


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


IDLE_PIPE_INPUTS = [  # (arguments, what the one line asks for instead)
    (["stylize", "--model", "idle", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.csv"],
     "a model file (.dlord)"),
    (["stylize", "--joint-map", "idle", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "o.csv"],
     "a joint map file"),
    (["info", "a/x.bvh", "--joint-map", "idle"], "a joint map file"),
    (["evaluate", "idle"], "a cache file (.h5)"),
    (["train", "idle", "-o", "run"], "a cache file (.h5)"),
    (["preprocess", "src", "--layout", "folder", "--manifest", "idle", "-o", "c.h5", "-q"], "a manifest file (.csv)"),
]


def test_an_idle_named_pipe_as_an_input_is_one_line_not_a_hang(case):
    """A FIFO that nothing writes to, given where a file is read, kept the command waiting for ever; a --pairs
    pipe is read (`<(...)`), and an idle one has no pairs."""
    os.mkfifo(case / "idle")
    runs = [(_run_dlord(*args, stderr=subprocess.PIPE, text=True), f"dlord: error: idle: not a regular file (a pipe "
             f"or a device); give {give}\n") for args, give in IDLE_PIPE_INPUTS]
    runs.append((_run_dlord("stylize", "--pairs", "idle", stderr=subprocess.PIPE, text=True),
                 "dlord: error: idle: no pairs (a pipe that nothing was writing to)\n"))
    for child, said in runs:
        try:
            _, err = child.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            child.kill()
            _, err = child.communicate()
        assert (child.returncode, err) == (1, said), child.args


@needs_model
def test_a_pairs_pipe_is_read_relative_to_the_working_folder(case):
    """`--pairs <(printf ...)`: its paths were taken as /dev/fd's."""
    read_end, write_end = os.pipe()
    os.write(write_end, b"a/x.bvh,b/x.bvh,o.csv\n")
    os.close(write_end)
    child = _run_dlord("stylize", "--pairs", f"/dev/fd/{read_end}", "-q", pass_fds=(read_end,), stderr=subprocess.PIPE)
    os.close(read_end)
    _, err = child.communicate(timeout=300)
    assert child.returncode == 0 and (case / "o.csv").is_file(), err.decode()


def test_leftover_temp_file_of_a_killed_run_is_removed_by_the_next(case):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale = case / f".c.h5.{gone.pid}.abcdefgh.h5.part"
    running = case / f".c.h5.{os.getppid()}.abcdefgh.h5.part"  # a run still going: left alone
    stale.write_bytes(b"half a cache")
    running.write_bytes(b"another run's cache")
    result = CliRunner().invoke(cli, ["preprocess", "src", "-o", "c.h5", "-q", "--workers", "1", "--frames", "32"])
    assert result.exit_code == 0, result.output
    assert not stale.exists() and running.exists()


def test_an_output_name_near_the_folders_limit_is_written_and_its_leftovers_are_known(case):
    """A name the filesystem takes is written: its temp name `.NAME.PID.RANDOM.csv.part`, 25 bytes longer, was not."""
    limit = os.pathconf(case, "PC_NAME_MAX")
    near = "b" * (limit - 4) + ".csv"
    result = invoke(case, ["convert", "a/x.bvh", "-o", near], allowed_changes=(near,))
    assert result.exit_code == 0, result.output
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    with atomic_path(case / near) as tmp:
        assert len(tmp.name) <= limit and tmp.name.endswith(".csv.part")
        stale_name = tmp.name.replace(f".{os.getpid()}.", f".{gone.pid}.")  # (a longer pid cuts more of NAME)
        stale = case / ("." + stale_name[1 + max(0, len(stale_name) - limit):])
        stale.write_bytes(b"half a killed run's file")
        assert remove_stale_parts(case / near, again=True) == [stale]
    too_long = "b" * (limit - 3) + ".csv"
    result = invoke(case, ["convert", "a/x.bvh", "-o", too_long])
    assert result.exit_code == 1 and result.output == f"dlord: error: {too_long}: cannot write the file: File name " \
                                                      "too long\n"


@pytest.mark.parametrize("swallowed", [False, True], ids=["raised", "swallowed by a library"])
def test_interrupt_while_writing_removes_the_temp_file_and_is_not_lost(tmp_path, swallowed):
    target = tmp_path / "keep.bin"
    target.write_bytes(b"the earlier output")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1)
            except KeyboardInterrupt:
                if not swallowed:
                    raise
    assert target.read_bytes() == b"the earlier output"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.bin"]


def test_sigterm_while_writing_removes_the_temp_file(tmp_path):
    target = tmp_path / "keep.bin"
    with pytest.raises(SystemExit) as exit_info:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
    assert exit_info.value.code == 143
    assert list(tmp_path.iterdir()) == []


@needs_model
def test_one_unwritable_output_in_pairs_does_not_stop_the_others(case):
    (case / "pairs.txt").write_text("a/x.bvh,b/x.bvh,file_not_folder/o1.csv\nb/x.bvh,a/x.bvh,o2.csv\n")
    result = invoke(case, ["stylize", "--pairs", "pairs.txt", "--quiet"])
    assert result.exit_code == 1, result.output
    assert "file_not_folder/o1.csv: cannot write the file" in result.stderr
    assert (case / "o2.csv").exists()


@needs_model
def test_stylize_to_a_closed_stdout_exits_quietly(case):
    child = _run_dlord("stylize", "--style", "a/x.bvh", "--content", "b/x.bvh", "-o", "-", "--quiet",
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.read(100)
    child.stdout.close()
    assert child.wait(120) == 141
    assert b"Traceback" not in child.stderr.read()


def test_corpus_files_are_what_the_cases_say(corpus):
    """The generator really makes the bad files (guards the corpus against silently becoming good input)."""
    assert b"Frames: 100000000" in (corpus / "huge_header.bvh").read_bytes()
    assert b"\n" not in (corpus / "cr_only.bvh").read_bytes()
    import h5py

    with h5py.File(corpus / "label_out_of_range.h5") as f:
        assert (np.asarray(f["labels/class"]) == 99).all()


def test_written_files_take_the_umask_and_writing_never_sets_it(tmp_path, monkeypatch):
    """A file written atomically gets the mode a plain open() gives (mkstemp's 0600 would hide it from a group);
    reading the umask must not set it, even for a moment (os.umask can only read it by setting it), or a folder
    that another writer thread makes meanwhile would be world-writable."""
    previous = os.umask(0o027)
    try:
        calls = []
        real_umask = os.umask
        monkeypatch.setattr(os, "umask", lambda mask: calls.append(mask) or real_umask(mask))
        with atomic_path(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
        assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o640
        if Path("/proc/self/status").is_file():
            assert calls == []
    finally:
        os.umask(previous)


def test_threads_writing_the_first_files_of_a_process_find_every_format(tmp_path):
    """The format registry loads on first use; writer threads that start at once (`dlord sample` of labels reads
    nothing first) must all see it whole, not the part one of them has registered so far."""
    script = f"""
import threading, numpy as np
from dlord import formats
from dlord.formats.motion import Motion
motion = Motion(positions=np.zeros((3, 2, 3), np.float32), joint_names=["a", "b"], parents=np.array([-1, 0]),
                fps=30.0, units="m", up_axis="z")
start, errors = threading.Barrier(8), []
def write(k):
    start.wait()
    try:
        formats.write(motion, r"{tmp_path}/f%d.%s" % (k, ("csv", "npz", "trc", "c3d")[k % 4]))
    except Exception as exc:
        errors.append(str(exc))
threads = [threading.Thread(target=write, args=(k,)) for k in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
print(errors)
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "[]", result.stdout + result.stderr
    assert len(list(tmp_path.iterdir())) == 8


def test_style_names_take_any_case_and_the_documented_synonyms(tmp_path):
    """`--style old` is the README's synonym of elderly (STYLE_SYNONYMS), and a name's case is the user's."""
    content = str(ROOT / "examples" / "data" / "proud_walk.bvh")
    written = {}
    for name in ("elderly", "old", "Elderly"):
        out = tmp_path / f"{name}.npz"
        result = CliRunner().invoke(cli, ["stylize", "--style", name, "--content", content, "-o", str(out), "-q"])
        assert result.exit_code == 0, result.output
        written[name] = np.load(out)["positions"]
    np.testing.assert_array_equal(written["old"], written["elderly"])
    np.testing.assert_array_equal(written["Elderly"], written["elderly"])
    result = CliRunner().invoke(cli, ["stylize", "--style", "bogus", "--content", content, "-o",
                                      str(tmp_path / "b.npz")])
    assert result.exit_code == 1 and "not a style of the model" in result.output


@needs_model
def test_style_names_take_spaces_hyphens_and_underscores_alike(tmp_path):
    """`--style "not confident"` is the model's not-confident (so are Not_Confident and 'not - confident'); a
    name it does not know is one line naming the close labels first."""
    content = str(ROOT / "examples" / "data" / "proud_walk.bvh")
    written = {}
    for name in ("not-confident", "not confident", "Not_Confident", " not - confident "):
        out = tmp_path / f"{len(written)}.npz"
        result = CliRunner().invoke(cli, ["stylize", "--style", name, "--content", content, "-o", str(out), "-q"])
        assert result.exit_code == 0, result.output
        written[name] = np.load(out)["positions"]
    for name in written:
        np.testing.assert_array_equal(written[name], written["not-confident"])
    result = CliRunner().invoke(cli, ["stylize", "--style", "not confidnt", "--content", content, "-o",
                                      str(tmp_path / "b.npz")])
    assert result.exit_code == 1 and "(did you mean not-confident? class labels: active," in result.output
    assert len(result.output.strip().splitlines()) == 1
    result = CliRunner().invoke(cli, ["sample", "--class", "elderly", "--content", "Walk Left", "-n", "1", "-o",
                                      str(tmp_path / "s")])
    assert result.exit_code == 0 and (tmp_path / "s" / "elderly_walk-left_000.csv").exists(), result.output


def test_a_name_two_labels_read_alike_is_refused_naming_both():
    from types import SimpleNamespace

    from dlord.formats.errors import FormatError
    from dlord.models.engine import Engine

    names = ["walk_left", "walk-left", "run"]
    engine = SimpleNamespace(bundle=SimpleNamespace(label_names=lambda kind: names))
    assert Engine.label(engine, "walk_left", "content") == "walk_left"  # as written: that one
    assert Engine.label(engine, "RUN", "content") == "run" and Engine.label(engine, "jump", "content") is None
    with pytest.raises(FormatError, match="'walk left' could be any of the model's content labels walk_left, "
                                          "walk-left: give one of them as it is written"):
        Engine.label(engine, "walk left", "content")


def test_a_clip_with_a_joint_far_beyond_its_body_is_refused_in_one_line():
    """A glitched value of a marker file (no reader range to catch it) would overflow into NaN deep inside."""
    from dlord.formats import read
    from dlord.formats.errors import FormatError
    from dlord.models.engine import Engine

    motion = read(ROOT / "examples" / "data" / "proud_walk.bvh")
    motion.positions[40, 3] = 1e30
    with pytest.raises(FormatError, match="from the clip's middle \\(frame 40\\).*a damaged value"):
        Engine.load(None, runtime="numpy").prepare(motion)
    for value in (np.inf, -np.inf):  # (-inf: a -1e300 marker value read as float32)
        motion.positions[40, 3] = value
        with pytest.raises(FormatError, match="infinite at frame 40"):
            Engine.load(None, runtime="numpy").prepare(motion)


def test_a_pairs_file_saved_by_a_spreadsheet_is_read(tmp_path, monkeypatch):
    """A UTF-8 byte-order mark and a first line naming the columns (what Excel writes) are not a pair."""
    monkeypatch.chdir(tmp_path)  # (the empty output cell's default name is written here)
    pairs = tmp_path / "pairs.csv"
    walk = ROOT / "examples" / "data" / "proud_walk.bvh"
    pairs.write_bytes(f"\ufeffStyle,Content,Output\nelderly,{walk},{tmp_path / 'p1.npz'}\n".encode("utf-8"))
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "p1.npz").exists() and len(list(tmp_path.glob("*.npz"))) == 1
    # a row whose output cell is empty (other rows have one): the default output name
    pairs.write_text(f"style,content,out\nelderly,{walk},\n")
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "proud_walk_as_elderly.bvh").exists()


def test_several_samples_of_one_fixed_au_code_are_refused(tmp_path):
    """`--samples 2 --au content` wrote two outputs 1e-4 apart, as if diverse: refused before any work."""
    walk = ROOT / "examples" / "data" / "proud_walk.bvh"
    for au in ("content", "zero"):
        result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", str(walk), "--samples", "2",
                                          "--au", au, "-o", str(tmp_path / "o.npz")])
        assert result.exit_code == 1 and not list(tmp_path.iterdir())
        assert result.output.strip() == (f"dlord: error: --samples 2 with --au {au}: every sample would take one AU "
                                         "code, so the outputs would be one clip (--au sample, or auto, gives diverse "
                                         "ones)")


def test_a_pairs_files_first_line_may_name_its_columns_in_any_order(tmp_path):
    """'content,style,output' was read as a pair (a style clip named 'style' that no file is), then the pairs in
    the wrong columns: a first line of the column names, in any order, gives the order of the lines below it."""
    from dlord.cli.jobs import read_pairs
    from dlord.cli.ui import UserError

    pairs = tmp_path / "pairs.csv"
    pairs.write_text("content,style,output\nwalk.bvh,elderly,out.npz\nrun.bvh,angry,\n")
    walk, out = str(tmp_path / "walk.bvh"), str(tmp_path / "out.npz")
    assert [p[:3] for p in read_pairs(str(pairs))] == [("elderly", walk, out), ("angry", str(tmp_path / "run.bvh"), None)]
    pairs.write_text("Output,Content,Style\nout.npz,walk.bvh,elderly\n")
    assert [p[:3] for p in read_pairs(str(pairs))] == [("elderly", walk, out)]
    pairs.write_text("content,style\nwalk.bvh,elderly,out.npz\n")  # (more cells than the first line names)
    with pytest.raises(UserError, match="line 2: expected 'content,style', got 'walk.bvh,elderly,out.npz'"):
        read_pairs(str(pairs))
    pairs.write_text("style,style,out\nelderly,walk.bvh,out.npz\n")  # (no header: a pair, whose clip is no file)
    assert read_pairs(str(pairs))[0][:2] == ("style", str(tmp_path / "style"))


def test_a_pairs_file_with_quoted_cells_is_read_as_csv(tmp_path, monkeypatch):
    """A spreadsheet quotes a cell holding a space or a comma ("a b.bvh","c.bvh"; "" is a quote): read as CSV, with
    what plain lines have (a header, in quotes too, and an empty output cell)."""
    from dlord.cli.jobs import read_pairs

    monkeypatch.chdir(tmp_path)
    walk = tmp_path / "proud walk, take 1.bvh"
    shutil.copy(ROOT / "examples" / "data" / "proud_walk.bvh", walk)
    pairs = tmp_path / "pairs.csv"
    pairs.write_text(f'"Style","Content","Output"\n"elderly","{walk}","{tmp_path / "out, 1.npz"}"\n'
                     f'elderly, "{walk}",""\n')
    assert [p[:3] for p in read_pairs(str(pairs))] == [("elderly", str(walk), str(tmp_path / "out, 1.npz")),
                                      ("elderly", str(walk), None)]
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out, 1.npz").exists() and (tmp_path / "proud walk, take 1_as_elderly.bvh").exists()
    pairs.write_text('"a b.bvh","c ""2"".bvh"\n')
    assert [p[:3] for p in read_pairs(str(pairs))] == [(str(tmp_path / "a b.bvh"), str(tmp_path / 'c "2".bvh'), None)]
    pairs.write_text('elderly,"a.bvh\n')  # an unclosed quote: one cell too few, one line naming the file
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 1 and "pairs.csv: line 1" in result.output and "Traceback" not in result.output
    assert "unclosed quote" in result.output


def test_a_pairs_file_written_by_hand_may_space_its_quoted_cells(tmp_path):
    """A person puts spaces (or tabs) around cells, quoted ones too: `"a b.bvh" , c.bvh` (the csv module refused
    the space after the closing quote); text after a closing quote is still refused, not read as a name."""
    from dlord.cli.jobs import read_pairs

    pairs = tmp_path / "pairs.csv"
    pairs.write_text('"a b.bvh" , c.bvh\n  "d, 1.bvh"\t,\t"e ""2"".bvh"  ,  "o 1.csv"  \n f.bvh ,"g.bvh" , \n')
    assert [p[:3] for p in read_pairs(str(pairs))] == [
        tuple(str(tmp_path / c) if c else None for c in cells)  # (each beside the pairs file)
        for cells in (("a b.bvh", "c.bvh", None), ("d, 1.bvh", 'e "2".bvh', "o 1.csv"), ("f.bvh", "g.bvh", None))]
    pairs.write_text('a.bvh,c.bvh\n"a" b.bvh,c.bvh\n')
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 1 and result.output.strip() == (
        f"""dlord: error: {pairs}: line 2: text after a closing quote in '"a" b.bvh,c.bvh'""")


def test_a_pairs_files_paths_are_relative_to_its_folder(tmp_path, monkeypatch):
    """proj/pairs.csv naming clips/a.bvh means proj/clips/a.bvh from any working folder (as a dataset manifest's
    paths); a style name stays a name; stdin's paths are the working folder's."""
    project, elsewhere = tmp_path / "proj", tmp_path / "elsewhere"
    (project / "clips").mkdir(parents=True)
    elsewhere.mkdir()
    shutil.copy(ROOT / "examples" / "data" / "proud_walk.bvh", project / "clips" / "walk.bvh")
    (project / "pairs.csv").write_text("clips/walk.bvh,clips/walk.bvh,out/a.npz\nelderly,clips/walk.bvh,out/b.npz\n")
    (project / "out").mkdir()
    monkeypatch.chdir(elsewhere)
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(project / "pairs.csv"), "-q"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (project / "out").iterdir()) == ["a.npz", "b.npz"]
    assert not list(elsewhere.iterdir())
    from dlord.cli.jobs import read_pairs
    assert read_pairs(str(project / "pairs.csv"))[1].style == "elderly"
    (project / "elderly").write_text("")  # a file of that name beside the pairs file: a clip, as --style takes it
    assert read_pairs(str(project / "pairs.csv"))[1].style == str(project / "elderly")
    (project / "elderly").unlink()
    monkeypatch.chdir(project)
    result = CliRunner().invoke(cli, ["stylize", "--pairs", "-", "-q"], input="elderly,clips/walk.bvh,c.npz\n")
    assert result.exit_code == 0 and (project / "c.npz").exists(), result.output


def test_a_pairs_file_named_by_a_relative_path_never_overwrites_its_inputs(tmp_path, monkeypatch):
    """`--pairs proj/pairs.csv` run from proj's parent: its cells are proj's (QA: 'clips/a.bvh: no such file'
    unless run from proj/), and an output cell naming an input by the pairs file's folder (`clips/a.bvh`, or
    the pairs file itself) is refused before any work, --force or not; stdin's cells, by the working folder."""
    project = tmp_path / "proj"
    (project / "clips").mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "data" / "proud_walk.bvh", project / "clips" / "a.bvh")
    pairs = project / "pairs.csv"
    monkeypatch.chdir(tmp_path)
    pairs.write_text("elderly,clips/a.bvh,out.npz\n")
    result = CliRunner().invoke(cli, ["stylize", "--pairs", "proj/pairs.csv", "-q"])
    assert result.exit_code == 0 and (project / "out.npz").exists(), result.output
    before = (project / "clips" / "a.bvh").read_bytes()
    for out, named in (("clips/a.bvh", "proj/clips/a.bvh"), ("pairs.csv", "proj/pairs.csv")):
        pairs.write_text(f"elderly,clips/a.bvh,{out}\n")
        result = CliRunner().invoke(cli, ["stylize", "--pairs", "proj/pairs.csv", "-q", "--force"])
        assert result.exit_code == 1 and result.output.strip() == (
            f"dlord: error: {named}: the output would overwrite the input {named}"), result.output
    assert (project / "clips" / "a.bvh").read_bytes() == before
    monkeypatch.chdir(project)
    result = CliRunner().invoke(cli, ["stylize", "--pairs", "-", "-q", "--force"],
                                input="elderly,clips/a.bvh,clips/a.bvh\n")
    assert result.exit_code == 1 and "clips/a.bvh: the output would overwrite the input clips/a.bvh" in result.output
    assert (project / "clips" / "a.bvh").read_bytes() == before


def test_a_bad_pair_is_named_by_its_pairs_file_line(tmp_path, monkeypatch):
    """In a batch of a thousand lines, 'pair 7' is not where to look: a pair that fails (or the only one) is named
    by its file and line, comments and blank lines counted as the editor counts them."""
    monkeypatch.chdir(tmp_path)
    walk = str(ROOT / "examples" / "data" / "proud_walk.bvh")
    pairs = tmp_path / "pairs.csv"
    pairs.write_text(f"# style,content,out\n\nelderly,{walk},a.npz\nno_such_style.bvh,{walk},b.npz\n")
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 1 and (tmp_path / "a.npz").exists() and not (tmp_path / "b.npz").exists()
    assert f"{pairs}: line 4: skipped: {tmp_path / 'no_such_style.bvh'}: no such file" in result.output
    pairs.write_text(f"# one pair\nno_such_style.bvh,{walk},b.npz\n")
    result = CliRunner().invoke(cli, ["stylize", "--pairs", str(pairs), "-q"])
    assert result.exit_code == 1 and result.output.startswith(
        f"dlord: error: {pairs}: line 2: {tmp_path / 'no_such_style.bvh'}: ")
    twice = f"elderly,{walk},c.npz\nelderly,{walk},c.npz\n"
    result = CliRunner().invoke(cli, ["stylize", "--pairs", "-", "-q"], input=twice)
    assert result.exit_code == 1 and "stdin: line 1 and stdin: line 2" in result.output
    for text, said in (('elderly,"a\n', "stdin: line 1: unclosed quote"), ("", "stdin: no pairs")):  # (not '-:')
        result = CliRunner().invoke(cli, ["stylize", "--pairs", "-", "-q"], input=text)
        assert result.exit_code == 1 and result.output.startswith(f"dlord: error: {said}"), result.output


def test_a_folder_named_like_a_label_is_not_a_clip(tmp_path, monkeypatch):
    """`sample --class angry -o angry` twice: the second run must not take the folder for a class clip."""
    monkeypatch.chdir(tmp_path)
    for again in ([], ["--force"]):
        result = CliRunner().invoke(cli, ["sample", "--class", "angry", "--content", "walk", "-n", "1", "-o", "angry",
                                          *again])
        assert result.exit_code == 0, result.output
    (tmp_path / "elderly").mkdir()
    walk = str(ROOT / "examples" / "data" / "proud_walk.bvh")
    result = CliRunner().invoke(cli, ["stylize", "--style", "elderly", "--content", walk, "-o", "w.npz", "-q"])
    assert result.exit_code == 0, result.output
