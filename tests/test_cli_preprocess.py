"""`dlord preprocess`, `dlord info`, `dlord convert` on real data and on broken copies of it."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.datasets.cache import load_cache

BANDAI2 = Path("bandai_namco") / "Bandai-Namco-Research-Motiondataset-2"


def run(*args, input=None):
    return CliRunner().invoke(cli, [str(a) for a in args], input=input, catch_exceptions=False)


def preprocess_json(*args, input=None):
    result = run("preprocess", *args, "--workers", 2, "--quiet", "--json", input=input)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), result


def info_json(path):
    result = run("info", path, "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_xia_subset_gives_41_clips_of_21_joints(shared_data, tmp_path):
    summary, _ = preprocess_json(shared_data / "xia_subset", "-o", tmp_path / "xia.h5")
    assert summary["layout"] == "xia" and "auto" in summary["layout_reason"]
    info = info_json(tmp_path / "xia.h5")
    assert info["clips"] == 41 and len(info["joints"]) == 21 and info["joints"][0] == "Hips"
    assert len(info["classes"]) == 8 and set(info["contents"]) == {"walk", "run", "jump", "punch", "kick"}
    assert info["value_range"][0] >= 0 and info["value_range"][1] <= 1 + 1e-6
    assert info["splits"] == {"train": 33, "test": 8} and info["schema_version"] == 1 and info["skipped"] == []
    cache = load_cache(tmp_path / "xia.h5")
    assert cache.bvh_template is not None and len(cache.bvh_template["names"]) == 31
    assert cache.bones.shape == (20, 2) and cache.norm["metres_per_unit"] == pytest.approx(0.06894)
    assert len(cache.sha256[0]) == 64 and cache.sizes.min() > 0
    walks = [i for i in range(cache.n_clips) if cache.content_names[cache.content_labels[i]] == "walk"]
    assert all(cache.positions[i, -1, 0, 0] > cache.positions[i, 0, 0, 0] + 0.2 for i in walks)  # walks go +x


def test_bandai_dataset2_gives_280_clips_7_styles_10_actions(shared_data, tmp_path):
    summary, _ = preprocess_json(shared_data / BANDAI2, "-o", tmp_path / "b.h5", "--frames", 64)
    assert summary["layout"] == "bandai" and summary["clips"] == 280 and summary["ignored"] >= 2  # cfg/*.txt
    info = info_json(tmp_path / "b.h5")
    assert len(info["classes"]) == 7 and len(info["contents"]) == 10 and set(info["classes"].values()) == {40}
    assert info["frames"] == 64 and len(info["joints"]) == 21 and "joint_Root" not in info["joints"] and 0 <= info["value_range"][0] <= info["value_range"][1] <= 1


def test_mhad_sample_is_four_clips_of_s01_jumping(shared_data, tmp_path):
    summary, _ = preprocess_json(shared_data / "berkeley_mhad_sample", "-o", tmp_path / "m.h5", "--layout", "mhad")
    assert summary["clips"] == 4 and summary["classes"] == {"s01": 4}
    assert summary["contents"] == {"jumping in place": 4} and summary["joints"] == 30
    cache = load_cache(tmp_path / "m.h5")
    assert cache.positions[cache.indices("train")].min() >= 0 and cache.positions.max() <= 1 + 1e-6
    auto, _ = preprocess_json(shared_data / "berkeley_mhad_sample", "-o", tmp_path / "a.h5")
    assert auto["layout"] == "mhad"


def test_mhad_optical_never_mixes_with_skeletal(shared_data, tmp_path):
    folder = shared_data / "berkeley_mhad_sample"
    no_hips = run("preprocess", folder, "-o", tmp_path / "o.h5", "--source", "optical", "--max-gap", 3000,
                  "--workers", 2, "--quiet")
    assert no_hips.exit_code == 1 and "--hips" in no_hips.stderr and not (tmp_path / "o.h5").exists()
    summary, _ = preprocess_json(folder, "-o", tmp_path / "o.h5", "--source", "optical", "--max-gap", 3000,
                                 "--hips", "M01,M02")
    assert summary["clips"] == 1 and summary["joints"] == 43 and summary["ignored"] >= 4  # the skeletal CSVs
    assert sum(summary["gaps_filled"].values()) > 0  # occluded (0, 0, 0) samples were filled


def _bvh_corpus(fixtures: Path, folder: Path) -> list[str]:
    """Two good Xia BVH fixtures plus broken copies, all with Xia names; returns the bad names."""
    folder.mkdir()
    good = (fixtures / "bvh" / "angry_18_000.bvh").read_bytes()
    shutil.copy(fixtures / "bvh" / "angry_18_000.bvh", folder / "angry_18_000.bvh")
    shutil.copy(fixtures / "bvh" / "neutral_18_000.bvh", folder / "neutral_18_000.bvh")
    lines = good.split(b"\n")
    first = next(k for k, line in enumerate(lines) if line.startswith(b"Frame Time")) + 1
    nan, narrow = list(lines), list(lines)
    nan[first + 2] = b" ".join([b"nan"] + nan[first + 2].split()[1:])
    narrow[first + 1] = b" ".join(narrow[first + 1].split()[:-1])
    bad = {"old_18_000.bvh": good[: len(good) // 2], "proud_18_000.bvh": b"",
           "sexy_18_000.bvh": bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)),
           "angry_22_000.bvh": b"\n".join(nan), "proud_22_000.bvh": b"\n".join(narrow),
           "sexy_22_000.bvh": good.replace(b"LeftLeg", b"Left\xffLeg", 1),
           "strutting_18_000.bvh": b"garbage\x00\x01 " + good}  # its reason quotes a NUL
    for name, data in bad.items():
        (folder / name).write_bytes(data)
    return list(bad)


def test_bad_bvh_corpus_is_skipped_with_a_reason_each(fixtures, tmp_path):
    bad = _bvh_corpus(fixtures, tmp_path / "in")
    summary, result = preprocess_json(tmp_path / "in", "-o", tmp_path / "c.h5")
    assert summary["clips"] == 2 and len(summary["skipped"]) == len(bad)
    lines = [line for line in result.stderr.splitlines() if line.startswith("dlord: skipped")]
    assert sorted(Path(line.split()[2].rstrip(":")).name for line in lines) == sorted(bad)
    assert all(len(line.split(": ", 2)[-1]) > 5 for line in lines) and "Traceback" not in result.stderr
    skipped = dict((Path(p).name, r) for p, r in load_cache(tmp_path / "c.h5").skipped)
    assert set(skipped) == set(bad) and "'garbage\\x00\\x01'" in skipped["strutting_18_000.bvh"]
    strict = run("preprocess", tmp_path / "in", "-o", tmp_path / "s.h5", "--workers", 2, "--quiet", "--strict")
    assert strict.exit_code != 0 and not (tmp_path / "s.h5").exists() and "--strict" in strict.stderr


def test_bad_marker_corpus_in_the_rris_layout(shared_data, tmp_path):
    root = tmp_path / "rris"
    for subject in ("S01", "S02"):
        (root / subject).mkdir(parents=True)
        for task in ("walk_01", "jump_01"):
            shutil.copy(shared_data / "synthetic_rris" / subject / f"{task}.c3d", root / subject / f"{task}.c3d")
    c3d = (shared_data / "synthetic_rris" / "S01" / "run_01.c3d").read_bytes()
    csv_text = (shared_data / "berkeley_mhad_sample" / "skl_s01_a01_r01_pos.csv").read_bytes()
    csv_lines = csv_text.split(b"\n")[:200]
    bad = {"S01/run_02.c3d": c3d[: len(c3d) // 3], "S01/run_03.c3d": b"",
           "S02/run_02.c3d": bytes(np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8)),
           "S02/kick_01.csv": b"\n".join(csv_lines[:50] + [b"1.0, 2.0"] + csv_lines[51:]),
           "S02/kick_02.csv": b"\n".join(csv_lines).replace(b"Hips", b"Hi\xffps", 1),
           "S02/kick_03.csv": b"\n".join([csv_lines[0]] + [b", ".join([b"nan"] * (len(csv_lines[0].split(b",")))) ]
                                         * 100)}
    for name, data in bad.items():
        (root / name).write_bytes(data)
    holes = formats.read(shared_data / "synthetic_rris" / "S02" / "run_01.c3d")
    holes.positions[10:13, 5] = np.nan  # a 3-frame gap: filled
    formats.write(holes, root / "S02" / "run_01.c3d")
    holes.positions[20:80, 7] = np.nan  # a 60-frame gap: longer than --max-gap 30
    formats.write(holes, root / "S02" / "run_04.c3d")
    bad["S02/run_04.c3d"] = b""
    result = run("preprocess", root, "-o", tmp_path / "r.h5", "--layout", "rris", "--workers", 2, "--quiet", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["clips"] == 5 and summary["classes"] == {"S01": 2, "S02": 3}
    assert summary["gaps_filled"] == {str(root / "S02" / "run_01.c3d"): 1}
    skipped = {Path(item["path"]).relative_to(root).as_posix(): item["reason"] for item in summary["skipped"]}
    assert set(skipped) == set(bad) and all(skipped.values()) and "gap" in skipped["S02/run_04.c3d"]
    cache = load_cache(tmp_path / "r.h5")
    assert cache.units == "mm" and len(cache.joint_names) == 31 and set(cache.split) <= {"train", "val", "test"}
    assert len({cache.split[i] for i in range(5) if cache.class_names[cache.class_labels[i]] == "S01"}) == 1
    names = cache.joint_names
    bones = {(names[a], names[b]) for a, b in cache.bones}  # derived from rigid marker pairs
    assert len(cache.bones) == 30 and (("LeftUpLeg", "LeftLeg") in bones or ("LeftLeg", "LeftUpLeg") in bones)


def test_folder_layouts_and_stdin_lists(fixtures, tmp_path):
    tree = tmp_path / "tree"
    for who, name in (("ann", "angry_18_000.bvh"), ("bob", "neutral_18_000.bvh")):
        (tree / who / "punch").mkdir(parents=True)
        shutil.copy(fixtures / "bvh" / name, tree / who / "punch" / f"{who}-punch-1.bvh")
    summary, _ = preprocess_json(tree, "-o", tmp_path / "d.h5", "--layout", "folder")
    assert summary["classes"] == {"ann": 1, "bob": 1} and summary["contents"] == {"punch": 2}
    summary, _ = preprocess_json(tree, "-o", tmp_path / "r.h5", "--layout", "folder",
                                 "--pattern", r"(?P<content>[a-z]+)-(?P<take>\d)\.bvh$(?P<class>)")
    assert summary["contents"] == {"punch": 2}
    manifest = tmp_path / "labels.csv"
    manifest.write_text("path,class,content,take,split\ntree/ann/punch/ann-punch-1.bvh,angry,punch,1,train\n"
                        "tree/bob/punch/bob-punch-1.bvh,neutral,punch,1,test\n")
    summary, _ = preprocess_json(tree, "-o", tmp_path / "m.h5", "--layout", "folder", "--manifest", manifest)
    assert summary["classes"] == {"angry": 1, "neutral": 1} and summary["splits"] == {"train": 1, "test": 1}
    with open(manifest, "a") as f:  # a line whose file is not there is named, not dropped without a word
        f.write("tree/bob/punch/bob-punch-2.bvh,neutral,punch,2,train\n")
    summary, result = preprocess_json(tree, "-o", tmp_path / "m2.h5", "--manifest", manifest)
    assert summary["clips"] == 2 and [Path(s["path"]).name for s in summary["skipped"]] == ["bob-punch-2.bvh"]
    assert "listed in the labels manifest, but no such file" in result.stderr
    listing = "\n".join(str(p) for p in sorted(tree.rglob("*.bvh"))) + "\n"
    unfit = run("preprocess", "-", "-o", tmp_path / "u.h5", "--layout", "xia", "--quiet", input=listing)
    assert unfit.exit_code == 1 and "no file fits the xia layout" in unfit.stderr
    xia_names = tmp_path / "xia"
    xia_names.mkdir()
    for src in sorted(tree.rglob("*.bvh")):
        shutil.copy(src, xia_names / ("angry_18_000.bvh" if "ann" in src.name else "neutral_18_000.bvh"))
    summary, _ = preprocess_json("-", "-o", tmp_path / "s.h5", "--frames", 32,
                                 input="\n".join(str(p) for p in sorted(xia_names.iterdir())))
    assert summary["layout"] == "xia" and summary["clips"] == 2 and summary["frames"] == 32


def _labels_by_file(cache_path: Path) -> dict[Path, tuple[str, str, str, str]]:
    cache = load_cache(cache_path)
    return {Path(source).resolve(): (cache.class_names[cache.class_labels[i]], cache.content_names[
        cache.content_labels[i]], cache.takes[i], cache.split[i]) for i, source in enumerate(cache.sources)}


@pytest.mark.parametrize("layout", ["rris", "auto"])
def test_a_piped_rris_list_is_labelled_as_its_common_folder(shared_data, tmp_path, layout):
    """`find takes -name '*.c3d' | dlord preprocess - --layout rris`: each file's subject is its folder below the
    folder holding them all, as when that folder is given (each piped file was its own root: all refused)."""
    root = shared_data / "synthetic_rris"
    options = ("--layout", layout, "--frames", 16, "--test-trials", "S01:01,S02:03")
    from_folder, _ = preprocess_json(root, "-o", tmp_path / "folder.h5", *options)
    listing = "\n".join(str(p) for p in sorted(root.rglob("*.c3d"), reverse=True))  # the list's order is no label
    from_list, _ = preprocess_json("-", "-o", tmp_path / "list.h5", *options, input=listing)
    assert from_list["clips"] == from_folder["clips"] == len(listing.splitlines()) and from_list["skipped"] == []
    assert _labels_by_file(tmp_path / "list.h5") == _labels_by_file(tmp_path / "folder.h5")
    assert from_list["classes"] == from_folder["classes"] and from_list["splits"] == from_folder["splits"]


def test_a_piped_list_of_datasets_keeps_one_layout_per_folder_and_folder_levels_count_from_the_common_folder(
        fixtures, tmp_path):
    """Piped files of two datasets (Xia names, Bandai-Namco names) are two datasets, one per folder, as two SRC
    folders are; the folder layout's levels of a piped tree count from the folder holding them all."""
    for folder, names in (("xia", ("angry_18_000.bvh", "neutral_18_000.bvh")),
                          ("bandai", ("dataset-2_raise-up-both-hands_active_001.bvh",
                                      "dataset-2_raise-up-left-hand_active_003.bvh"))):
        (tmp_path / "mix" / folder).mkdir(parents=True)
        for name in names:
            shutil.copy(fixtures / "bvh" / name, tmp_path / "mix" / folder / name)
    listing = "\n".join(str(p) for p in sorted((tmp_path / "mix").rglob("*.bvh")))
    piped, _ = preprocess_json("-", "-o", tmp_path / "piped.h5", "--frames", 16, input=listing)
    given, _ = preprocess_json(tmp_path / "mix" / "xia", tmp_path / "mix" / "bandai", "-o", tmp_path / "given.h5",
                               "--frames", 16)
    assert piped["layout"] == given["layout"] == "mixed" and piped["clips"] == given["clips"] == 4
    assert _labels_by_file(tmp_path / "piped.h5") == _labels_by_file(tmp_path / "given.h5")
    tree = tmp_path / "tree"
    for who, name in (("ann", "angry_18_000.bvh"), ("bob", "neutral_18_000.bvh")):
        (tree / who / "punch").mkdir(parents=True)
        shutil.copy(fixtures / "bvh" / name, tree / who / "punch" / f"{who}-punch-1.bvh")
    listing = "\n".join(str(p) for p in sorted(tree.rglob("*.bvh")))
    piped, _ = preprocess_json("-", "-o", tmp_path / "t.h5", "--layout", "folder", "--frames", 16, input=listing)
    given, _ = preprocess_json(tree, "-o", tmp_path / "g.h5", "--layout", "folder", "--frames", 16)
    assert piped["classes"] == given["classes"] == {"ann": 1, "bob": 1} and piped["skipped"] == []
    assert _labels_by_file(tmp_path / "t.h5") == _labels_by_file(tmp_path / "g.h5")


def test_style_synonyms_in_one_folder_are_one_label(fixtures, tmp_path):
    """old_punch.bvh and elderly_run.bvh in one folder are one style, by the name STYLE_SYNONYMS gives it, as
    across the datasets of a mixed run (they were two classes of one instruction); said on stderr and in --json.
    A synonym alone keeps the dataset's own word."""
    from dlord.formats.datasets.layouts import STYLE_SYNONYMS

    folder = tmp_path / "styles"
    folder.mkdir()
    elderly = STYLE_SYNONYMS["old"]
    for source, name in (("neutral_18_000.bvh", "old_punch.bvh"), ("neutral_13_000.bvh", f"{elderly}_run.bvh"),
                         ("angry_18_000.bvh", "angry_punch.bvh")):
        shutil.copy(fixtures / "bvh" / source, folder / name)
    options = ("--layout", "folder", "--pattern", r"^(?P<class>[a-z]+)_(?P<content>[a-z]+)\.bvh$", "--frames", 16)
    summary, result = preprocess_json(folder, "-o", tmp_path / "s.h5", *options)
    assert summary["classes"] == {elderly: 2, "angry": 1} and summary["styles_merged"] == {"old": elderly}
    assert f"old -> {elderly}" in result.stderr
    (folder / f"{elderly}_run.bvh").unlink()
    alone, result = preprocess_json(folder, "-o", tmp_path / "a.h5", *options)
    assert alone["classes"] == {"old": 1, "angry": 1} and alone["styles_merged"] == {} and "synonym" not in result.stderr


def test_skeleton_mismatch_is_skipped(fixtures, tmp_path):
    tree = tmp_path / "mixed"
    for who, name in (("ann", "angry_18_000.bvh"), ("bob", "neutral_18_000.bvh"),
                      ("cat", "dataset-2_raise-up-both-hands_active_001.bvh")):
        (tree / who / "act").mkdir(parents=True)
        shutil.copy(fixtures / "bvh" / name, tree / who / "act" / name)
    (tree / "dan" / "act").mkdir(parents=True)  # the Xia rig with one joint named otherwise: as many joints
    renamed = (fixtures / "bvh" / "neutral_13_000.bvh").read_text().replace("LeftLeg", "LeftKnee")
    (tree / "dan" / "act" / "neutral_13_000.bvh").write_text(renamed)
    summary, _ = preprocess_json(tree, "-o", tmp_path / "x.h5", "--layout", "folder", "--body", "rig")
    assert summary["clips"] == 2 and len(summary["skipped"]) == 2 and summary["body"] == "rig"
    why = {Path(s["path"]).parts[-3]: s["reason"] for s in summary["skipped"]}
    assert "joint set differs" in why["cat"] and "21 joints vs 31" in why["cat"] and "--body canonical" in why["cat"]
    assert "joint 'LeftKnee' where they have 'LeftLeg'" in why["dan"]  # not '31 joints vs 31'


def test_one_folder_of_several_rigs_is_put_on_the_canonical_body(fixtures, tmp_path):
    """--body auto meant canonical only for SRC folders of different datasets: one studio folder holding Xia, Bandai-
    Namco and Mixamo BVHs kept the most common rig's clips and skipped the rest. The clips' own joint sets tell the
    mix; the note says why, and --body rig is as it was."""
    studio = tmp_path / "studio"
    for style, folder, name in (("angry", "bvh", "angry_18_000.bvh"), ("neutral", "bvh", "neutral_18_000.bvh"),
                                ("active", "bvh", "dataset-2_raise-up-both-hands_active_001.bvh"),
                                ("active", "bvh", "dataset-2_raise-up-left-hand_active_003.bvh"),
                                ("angry", "rigs", "bvhpython_test_freebvh.bvh")):
        (studio / style / "act").mkdir(parents=True, exist_ok=True)
        shutil.copy(fixtures / folder / name, studio / style / "act" / name)
    options = ("--frames", 32)
    summary, result = preprocess_json(studio, "-o", tmp_path / "auto.h5", *options)
    assert summary["clips"] == 5 and summary["skipped"] == [] and summary["body"] == "canonical", summary
    assert summary["joints"] == 19 and load_cache(tmp_path / "auto.h5").norm["body"] == "canonical"
    assert ("dlord: --body auto: the clips are of 3 rigs: 2 clips of 21 joints, 2 of 31, 1 of 55; each is put on "
            "the canonical humanoid body (--body rig keeps one rig's clips)\n") in result.stderr
    canonical, _ = preprocess_json(studio, "-o", tmp_path / "canonical.h5", *options, "--body", "canonical")
    np.testing.assert_array_equal(load_cache(tmp_path / "auto.h5").positions,
                                  load_cache(tmp_path / "canonical.h5").positions)
    rig, result = preprocess_json(studio, "-o", tmp_path / "rig.h5", *options, "--body", "rig")
    assert rig["clips"] == 2 and len(rig["skipped"]) == 3 and rig["body"] == "rig"
    assert "--body auto" not in result.stderr and "joint set differs" in rig["skipped"][0]["reason"]
    shutil.rmtree(studio / "active")  # one rig: its own joints, no note
    (studio / "angry" / "act" / "bvhpython_test_freebvh.bvh").unlink()
    alone, result = preprocess_json(studio, "-o", tmp_path / "xia.h5", *options)
    assert alone["body"] == "rig" and alone["joints"] == 21 and "--body auto" not in result.stderr


def test_several_rigs_stay_on_one_rig_where_the_canonical_body_holds_fewer(fixtures, tmp_path):
    """--body auto puts a folder of several rigs on the canonical body only where that keeps as many clips: two takes
    of a rig the mapping cannot place (no hierarchy, joints J0.. but the hips) beside one Xia BVH stay a cache of
    their rig."""
    from dataclasses import replace

    xia = formats.read(fixtures / "bvh" / "neutral_13_000.bvh")
    names = [{2: "LeftUpLeg", 7: "RightUpLeg"}.get(i, f"J{i}") for i in range(xia.n_joints)]  # (hips: a facing)
    anonymous = replace(xia, joint_names=names, parents=np.array([], np.int64), skeleton=None, rotations=None,
                        translations=None)
    for style in ("angry", "neutral"):
        (tmp_path / "studio" / style / "run").mkdir(parents=True)
        formats.write(anonymous, tmp_path / "studio" / style / "run" / "anonymous.csv")
    shutil.copy(fixtures / "bvh" / "neutral_13_000.bvh", tmp_path / "studio" / "neutral" / "run" / "xia.bvh")
    summary, result = preprocess_json(tmp_path / "studio", "-o", tmp_path / "s.h5", "--frames", 32)
    assert summary["body"] == "rig" and summary["clips"] == 2 and summary["joints"] == 31, summary
    assert [Path(s["path"]).name for s in summary["skipped"]] == ["xia.bvh"]
    assert ("--body auto: the clips are of 2 rigs: 2 clips of 31 joints, 1 of 31; the canonical humanoid body holds "
            "fewer of them (1 vs 2), so one rig's clips are kept") in result.stderr


def test_a_xia_named_folder_holding_a_foreign_rig_is_put_on_the_canonical_body(fixtures, tmp_path):
    """A Bandai-Namco BVH named as a Xia take in a Xia folder was skipped under --body auto ('joints not in this
    file'): the rig read's joint subset never read it, so no second rig was seen. A file lacking a joint the rig read
    asks for is a clip of another rig; one rig alone is read once."""
    from dlord.formats.datasets.preprocess import PreprocessOptions, collect_paths, preprocess

    xia = tmp_path / "xia"
    xia.mkdir()
    for name in ("angry_18_000.bvh", "neutral_18_000.bvh", "neutral_13_000.bvh"):
        shutil.copy(fixtures / "bvh" / name, xia / name)
    options = PreprocessOptions(frames=32, workers=2)
    reads = []
    alone = preprocess(collect_paths([xia]), options, on_start=reads.append)
    assert reads == [3] and alone.body_note == "" and len(alone.cache.joint_names) == 21
    shutil.copy(fixtures / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh", xia / "angry_13_000.bvh")
    summary, result = preprocess_json(xia, "-o", tmp_path / "auto.h5", "--frames", 32)
    assert summary["layout"] == "xia" and summary["body"] == "canonical", summary
    assert summary["clips"] == 4 and summary["skipped"] == [] and summary["joints"] == 19
    assert ("dlord: --body auto: the clips are of 2 rigs: 3 clips of 21 joints, 1 of 22; each is put on the "
            "canonical humanoid body (--body rig keeps one rig's clips)\n") in result.stderr
    rig, result = preprocess_json(xia, "-o", tmp_path / "rig.h5", "--frames", 32, "--body", "rig")
    assert rig["clips"] == 3 and rig["body"] == "rig" and "--body auto" not in result.stderr
    assert [Path(s["path"]).name for s in rig["skipped"]] == ["angry_13_000.bvh"]
    assert rig["skipped"][0]["reason"].startswith("joints not in this file: LeftUpLeg, LeftLeg")


def _rewritten(source: Path, target: Path, scale: float = 1.0, z_up: bool = False) -> None:
    """`source` written again by dlord with every length `scale` times (cm -> m: 0.01), or turned to stand along Z
    (X kept, Y -> Z): the same take of the same rig in other units or another up axis."""
    from dataclasses import replace

    from dlord.formats.body.rotations import local_rotation_matrices

    motion = formats.read(source)
    turn = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]) if z_up else np.eye(3)
    skeleton = motion.skeleton
    moved = replace(skeleton, offsets=scale * skeleton.offsets @ turn.T,
                    end_sites=[None if e is None else scale * np.asarray(e) @ turn.T for e in skeleton.end_sites])
    formats.write(replace(motion, skeleton=moved, translations=scale * motion.translations @ turn.T,
                          rotations=turn @ local_rotation_matrices(skeleton, motion.rotations) @ turn.T), target)


def test_one_rig_in_other_units_or_up_axes_is_put_on_the_canonical_body(fixtures, tmp_path):
    """A Bandai-Namco folder holding a take in m beside the cm ones, and one standing along Z, lost both under
    --body auto ('units/up axis differ'), though a canonical cache measures in leg lengths: auto reads such a mix
    onto the canonical body, where each copy is its original; --body rig keeps the skips, saying why."""
    bandai = tmp_path / "bandai"
    bandai.mkdir()
    both, left = "dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"
    for name in (both, left):
        shutil.copy(fixtures / "bvh" / name, bandai / name)
    _rewritten(bandai / both, bandai / both.replace("001", "002"), scale=0.01)
    _rewritten(bandai / left, bandai / left.replace("003", "004"), z_up=True)
    assert (formats.read(bandai / both.replace("001", "002")).units,
            formats.read(bandai / left.replace("003", "004")).up_axis) == ("m", "z")
    summary, result = preprocess_json(bandai, "-o", tmp_path / "auto.h5", "--frames", 32)
    assert summary["body"] == "canonical" and summary["clips"] == 4 and summary["skipped"] == [], summary
    assert ("dlord: --body auto: the clips are of one rig in 3 units/up axes: 2 clips in cm, Y up, 1 in m, Y up, "
            "1 in cm, Z up; each is put on the canonical humanoid body") in result.stderr
    cache = load_cache(tmp_path / "auto.h5")
    clip = {Path(s).name: i for i, s in enumerate(cache.sources)}
    for original, copy in ((both, both.replace("001", "002")), (left, left.replace("003", "004"))):
        np.testing.assert_allclose(cache.positions[clip[copy]], cache.positions[clip[original]], atol=1e-4)
    rig, result = preprocess_json(bandai, "-o", tmp_path / "rig.h5", "--frames", 32, "--body", "rig")
    assert rig["body"] == "rig" and rig["clips"] == 2 and "--body auto" not in result.stderr
    why = {Path(s["path"]).name: s["reason"] for s in rig["skipped"]}
    assert why == {name: f"units/up axis {space} differ from the other clips' cm/y (one cache never mixes them: "
                         "--body canonical measures every clip in leg lengths)"
                   for name, space in ((both.replace("001", "002"), "m/y"), (left.replace("003", "004"), "cm/z"))}


def test_user_mistakes_are_one_line_errors(tmp_path):
    missing = run("preprocess", tmp_path / "nowhere", "-o", tmp_path / "x.h5")
    assert missing.exit_code == 1 and missing.stderr.startswith("dlord: error:") and "Traceback" not in missing.output
    (tmp_path / "empty").mkdir()
    none = run("preprocess", tmp_path / "empty", "-o", tmp_path / "x.h5", "--quiet")
    assert none.exit_code == 1 and "no motion files" in none.stderr and not (tmp_path / "x.h5").exists()
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    bad = run("info", junk)
    assert bad.exit_code == 1 and "junk.h5" in bad.stderr


def test_held_out_takes_that_match_no_clip_are_refused(fixtures, tmp_path):
    """A typo in --test-takes (or --test-subjects / --test-trials) stops in one line (it was a traceback for a non-number, or a cache
    with no test split without a word); a take given without its zeros is that take."""
    src = tmp_path / "bandai"
    src.mkdir()
    for name in ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"):
        shutil.copy(fixtures / "bvh" / name, src / name)
    for option, value, said in (("--test-takes", "abc", "'abc' is not a take number"),
                                ("--test-takes", "007", "--test-takes 007: no clip is held out by it")):
        result = run("preprocess", src, "-o", tmp_path / "x.h5", "--layout", "bandai", option, value, "--workers", 1,
                     "--quiet")
        assert result.exit_code == 1 and said in result.stderr and len(result.stderr.splitlines()) == 1
        assert "Traceback" not in result.output and not (tmp_path / "x.h5").exists()
    summary, _ = preprocess_json(src, "-o", tmp_path / "x.h5", "--test-takes", "3")
    assert summary["splits"] == {"train": 1, "test": 1}


def test_convert_bvh_to_csv_and_back_and_refusals(fixtures, tmp_path):
    src = fixtures / "bvh" / "angry_18_000.bvh"
    out = run("convert", src, "-o", tmp_path / "a.csv")
    assert out.exit_code == 0 and out.stdout.strip() == str(tmp_path / "a.csv")
    original, again = formats.read(src), formats.read(tmp_path / "a.csv")
    assert again.joint_names == formats.read(src, end_sites=True).joint_names  # End Sites become "<joint>_End"
    assert np.allclose(again.positions[:, :original.n_joints], original.positions,
                       atol=1e-3 * np.ptp(original.positions))
    assert again.fps == pytest.approx(original.fps, rel=1e-3)
    refused = run("convert", tmp_path / "a.csv", "-o", tmp_path / "a.bvh")
    assert refused.exit_code == 1 and "holds no joint rotations" in refused.stderr and not (tmp_path / "a.bvh").exists()
    streamed = run("convert", src, "-o", "-")
    assert streamed.exit_code == 0 and streamed.stdout.count("\n") > original.n_frames
    both = run("convert", src, "-o", tmp_path / "z.csv", "--to", "c3d")  # (wrote C3D data into z.csv)
    assert both.exit_code == 1 and "--to goes with batches" in both.stderr and not (tmp_path / "z.csv").exists()
    (tmp_path / "bad.bvh").write_text("HIERARCHY\nROOT")
    batch = run("convert", "-", "--to", "npz", "--out-dir", tmp_path / "npz",
                input=f"{src}\n{fixtures / 'bvh' / 'neutral_18_000.bvh'}\n{tmp_path / 'bad.bvh'}\n")
    assert batch.exit_code == 1 and "bad.bvh" in batch.stderr
    assert batch.stdout.split() == [str(tmp_path / "npz" / "angry_18_000.npz"),
                                    str(tmp_path / "npz" / "neutral_18_000.npz")]
    assert np.allclose(formats.read(tmp_path / "npz" / "angry_18_000.npz").positions, original.positions)


def test_info_on_a_motion_file(fixtures):
    info = info_json(fixtures / "bvh" / "angry_18_000.bvh")
    motion = formats.read(fixtures / "bvh" / "angry_18_000.bvh")
    assert info["kind"] == "motion" and info["frames"] == motion.n_frames and len(info["joints"]) == 31
    assert info["duration"] == pytest.approx(motion.duration) and info["fps"] == pytest.approx(120, rel=1e-3)


def die_on_poison(path: str):
    """A reader stand-in that kills its own process for one file (as a segfaulting C extension would)."""
    import os
    import signal

    from dlord.formats.datasets.preprocess import ClipResult

    if "poison" in path:
        os.kill(os.getpid(), signal.SIGKILL)
    return ClipResult(path, True)


def test_a_file_that_kills_its_worker_fails_alone():
    from dlord.formats.datasets.preprocess import run_isolated

    paths = [f"clip{i:02d}.bvh" for i in range(20)]
    paths[7] = "poison.bvh"
    results = {}
    run_isolated(paths, die_on_poison, 2, lambda r: results.setdefault(r.path, r))
    assert set(results) == set(paths)
    assert not results["poison.bvh"].ok and "crashed" in results["poison.bvh"].reason
    assert all(results[p].ok for p in paths if p != "poison.bvh")


def test_bandai_static_root_is_left_out_and_only_rigid_links_are_bones(tmp_path):
    """Bandai-Namco's joint_Root stays at the origin while Hips carries the motion: it is not in the default
    joints, and with --joints all its link to Hips (length changes with the walk) is kept out of the bones."""
    from tests.conftest import FIXTURES

    src = tmp_path / "bvh"
    src.mkdir()
    for name in ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"):
        shutil.copy(FIXTURES / "bvh" / name, src / name)
    default = run("preprocess", src, "-o", tmp_path / "d.h5", "--frames", 64, "--workers", 1, "--quiet")
    assert default.exit_code == 0, default.output
    cache = load_cache(tmp_path / "d.h5")
    assert "joint_Root" not in cache.joint_names and len(cache.joint_names) == 21
    assert cache.joint_names[int(np.nonzero(cache.parents < 0)[0][0])] == "Hips"
    every = run("preprocess", src, "-o", tmp_path / "a.h5", "--frames", 64, "--workers", 1, "--quiet",
                    "--joints", "all")
    assert every.exit_code == 0, every.output
    cache = load_cache(tmp_path / "a.h5")
    root = cache.joint_names.index("joint_Root")
    assert len(cache.joint_names) == 22 and root not in cache.bones[:, 0]
    assert cache.norm["non_rigid_links"] == [["joint_Root", "Hips"]]
    assert len(cache.bones) == 20  # the 21 links of the hierarchy, less the loose one


def test_a_held_out_option_the_layout_does_not_use_is_said(tmp_path):
    """--test-subjects on Bandai-Namco files (whose layout holds out takes) was dropped without a word: now a
    warning says the layout's own split is used; an option some part of a mixed run uses says nothing."""
    from tests.conftest import FIXTURES

    src = tmp_path / "bandai"
    src.mkdir()
    for name in ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"):
        shutil.copy(FIXTURES / "bvh" / name, src / name)
    result = run("preprocess", src, "-o", tmp_path / "a.h5", "--frames", 32, "--workers", 1, "--quiet",
                 "--test-subjects", "S01")
    assert result.exit_code == 0, result.output
    assert "--test-subjects: the bandai layout does not hold out by it; its own split is used" in result.output
    result = run("preprocess", src, "-o", tmp_path / "b.h5", "--frames", 32, "--workers", 1, "--quiet",
                 "--test-takes", "003")
    assert result.exit_code == 0 and "does not hold out" not in result.output, result.output


def test_a_labelling_option_of_the_folder_layout_that_auto_does_not_use_is_said(fixtures, tmp_path):
    """--manifest (or --pattern) with --layout auto on files whose names fit a named layout was dropped without
    a word (its labels never used): a warning says so and how to use it; with --layout folder it labels."""
    src = tmp_path / "clips"
    src.mkdir()
    for name in ("angry_18_000.bvh", "neutral_18_000.bvh"):
        shutil.copy(fixtures / "bvh" / name, src / name)
    manifest = tmp_path / "labels.csv"
    manifest.write_text("path,class,content\nclips/angry_18_000.bvh,ann,punch\nclips/neutral_18_000.bvh,bob,punch\n")
    detected, result = preprocess_json(src, "-o", tmp_path / "a.h5", "--frames", 16, "--manifest", manifest)
    assert detected["layout"] == "xia" and "--manifest: the xia layout does not label by it" in result.stderr
    given, result = preprocess_json(src, "-o", tmp_path / "f.h5", "--frames", 16, "--manifest", manifest,
                                    "--layout", "folder")
    assert given["classes"] == {"ann": 1, "bob": 1} and "--manifest" not in result.stderr


def test_info_of_a_canonical_cache_reads_as_a_table(tmp_path):
    """`info` of a cache showed the training body's 25 shape values at full precision across a dozen table rows;
    it shows numbers to 4 digits and a long list by its first values and length, while --json keeps them all."""
    from tests.conftest import FIXTURES

    src = tmp_path / "bandai"
    src.mkdir()
    for name in ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"):
        shutil.copy(FIXTURES / "bvh" / name, src / name)
    assert run("preprocess", src, "-o", tmp_path / "c.h5", "--frames", 32, "--workers", 1, "--quiet",
               "--body", "canonical").exit_code == 0
    shown = " ".join(run("info", tmp_path / "c.h5").output.replace("│", " ").split())  # (the table wraps)
    assert "(25 values)]" in shown and "body=canonical" in shown
    assert len(info_json(tmp_path / "c.h5")["norm"]["body_shape"]) == 25


def test_preprocess_reads_a_take_as_stylize_does(fixtures, tmp_path):
    """A training clip is the take `Engine.prepare` reads (`take.the_take`): a bind pose a CMU conversion opens
    with is held at the take's first pose (it was the clip's first frame, a jump of 14 median steps, its place and
    heading), and a lab trial's frames before anything is seen are no part of it (BTK's Gait.c3d: skipped for a
    160-frame gap of frames no marker is in)."""
    from dataclasses import replace

    from dlord.formats.body.rotations import local_rotation_matrices
    from dlord.formats.body.skeleton import forward_kinematics

    walk = formats.read(fixtures / "bvh" / "neutral_13_000.bvh")
    rest = np.zeros((1, walk.n_joints, 3))
    pose = forward_kinematics(walk.parents, walk.skeleton.offsets, local_rotation_matrices(walk.skeleton, rest))[0]
    pose += walk.positions[0, 0] - pose[0, 0]
    first = walk.translations[:1]
    tree = {ext: tmp_path / ext / "neutral" / "run" for ext in ("bvh", "csv")}
    for folder in tree.values():
        folder.mkdir(parents=True)
    formats.write(replace(walk, positions=np.concatenate([pose.astype(np.float32), walk.positions]),
                          rotations=np.concatenate([rest, walk.rotations]),
                          translations=np.concatenate([first, walk.translations])), tree["bvh"] / "bind.bvh")
    formats.write(replace(walk, positions=np.concatenate([walk.positions[:1], walk.positions]),
                          rotations=np.concatenate([walk.rotations[:1], walk.rotations]),
                          translations=np.concatenate([first, walk.translations])), tree["bvh"] / "held.bvh")
    unseen = np.full((20, walk.n_joints, 3), np.nan, np.float32)  # the trial before its subject walks in
    points = replace(walk, skeleton=None, rotations=None, translations=None)
    formats.write(replace(points, positions=np.concatenate([unseen, walk.positions])), tree["csv"] / "late.csv")
    formats.write(points, tree["csv"] / "seen.csv")
    for ext in tree:
        summary, _ = preprocess_json(tmp_path / ext, "-o", tmp_path / f"{ext}.h5", "--layout", "folder",
                                     "--frames", 64, "--max-gap", 5)
        cache = load_cache(tmp_path / f"{ext}.h5")
        assert summary["clips"] == 2 and summary["skipped"] == [], summary
        np.testing.assert_allclose(cache.positions[0], cache.positions[1], atol=1e-6)
        np.testing.assert_allclose(cache.yaw[0], cache.yaw[1], atol=1e-9)


def test_a_folder_of_bandai_takes_leaves_the_static_root_out(fixtures, tmp_path):
    """The folder layout names no joints: it took Bandai-Namco's joint_Root, a point at the origin, as the model's
    root, so stylize read every walk as one that stays within 0.0 m of its start (and warned that the output
    leaves the spot). Left out as the bandai layout leaves it; `--joints all` keeps it."""
    tree = tmp_path / "studio" / "active" / "raise-hands"
    tree.mkdir(parents=True)
    for name in ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh"):
        shutil.copy(fixtures / "bvh" / name, tree / name.replace("dataset-2_", "Take "))
    for joints, expected in ((), 21), (("--joints", "all"), 22):
        summary, _ = preprocess_json(tmp_path / "studio", "-o", tmp_path / f"{expected}.h5", "--frames", 32,
                                     *joints)
        cache = load_cache(tmp_path / f"{expected}.h5")
        assert summary["layout"] == "folder" and len(cache.joint_names) == expected, summary
        root = cache.joint_names[int(np.nonzero(cache.parents < 0)[0][0])]
        assert root == ("Hips" if expected == 21 else "joint_Root")
        assert cache.bvh_template is not None and cache.bvh_template["names"][0] == "joint_Root"


def test_a_clip_a_manifest_leaves_out_is_named_and_the_manifest_is_no_clip(fixtures, tmp_path):
    """A studio's labels.csv beside its clips (a .csv, a motion extension) was counted as '1 ignored', and so was a
    clip the manifest forgot: a count, no name, on stdout only. The manifest is no clip; a file left out is named
    on stderr with its reason and listed in --json's ignored_files."""
    studio = tmp_path / "studio"
    studio.mkdir()
    for name in ("angry_18_000.bvh", "neutral_18_000.bvh"):
        shutil.copy(fixtures / "bvh" / name, studio / name.replace("_18_000", "-punch"))
    (studio / "labels.csv").write_text("path,class,content\nangry-punch.bvh,angry,punch\n")
    summary, result = preprocess_json(studio, "-o", tmp_path / "s.h5", "--layout", "folder", "--frames", 32,
                                      "--manifest", studio / "labels.csv")
    assert summary["clips"] == 1 and summary["ignored"] == 1, summary
    forgotten = str(studio / "neutral-punch.bvh")
    assert summary["ignored_files"] == [{"path": forgotten, "reason": "not listed in the labels manifest"}]
    assert f"ignored 1 file(s) the folder layout does not label: {forgotten} (not listed" in result.stderr
    assert "labels.csv" not in result.stderr


def test_a_joint_map_puts_a_rig_the_mapping_cannot_place_in_a_canonical_cache(fixtures, tmp_path):
    """A clip the humanoid mapping cannot place was skipped with 'pass --joint-map FILE', an option preprocess did
    not have. It has it now, as stylize's: the map is used for each clip that has its joints (a Xia BVH beside
    the anonymous rig maps as before), it makes --body auto canonical, and --body rig refuses it."""
    from dataclasses import replace

    xia = formats.read(fixtures / "bvh" / "neutral_13_000.bvh")
    folder = tmp_path / "studio" / "neutral" / "run"
    folder.mkdir(parents=True)
    formats.write(replace(xia, joint_names=[f"J{i}" for i in range(xia.n_joints)], parents=np.array([], np.int64),
                          skeleton=None, rotations=None, translations=None), folder / "anonymous.csv")
    shutil.copy(fixtures / "bvh" / "neutral_13_000.bvh", folder / "xia.bvh")
    at = {"pelvis": 0, "spine": 12, "chest": 13, "neck": 15, "head": 16, "left_hip": 2, "left_knee": 3,
          "left_ankle": 4, "left_toe": 5, "left_shoulder": 18, "left_elbow": 19, "left_wrist": 20, "right_hip": 7,
          "right_knee": 8, "right_ankle": 9, "right_toe": 10, "right_shoulder": 25, "right_elbow": 26,
          "right_wrist": 27}
    joint_map = tmp_path / "map.csv"
    joint_map.write_text("".join(f"{canonical},J{i}\n" for canonical, i in at.items()))
    summary, _ = preprocess_json(tmp_path / "studio", "-o", tmp_path / "plain.h5", "--body", "canonical")
    assert summary["clips"] == 1 and "--joint-map" in summary["skipped"][0]["reason"], summary
    summary, _ = preprocess_json(tmp_path / "studio", "-o", tmp_path / "mapped.h5", "--joint-map", joint_map)
    assert summary["clips"] == 2 and summary["skipped"] == [] and summary["joints"] == 19, summary
    cache = load_cache(tmp_path / "mapped.h5")
    np.testing.assert_allclose(cache.positions[0], cache.positions[1], atol=1e-6)  # the same take, both rigs
    refused = run("preprocess", tmp_path / "studio", "-o", tmp_path / "rig.h5", "--body", "rig", "--joint-map",
                  joint_map)
    assert refused.exit_code == 1 and "give --body canonical" in refused.stderr
    assert not (tmp_path / "rig.h5").exists()


def test_a_pose_or_a_clip_shorter_than_a_step_is_no_training_clip(fixtures, tmp_path):
    """A studio folder's T-pose (bvhio's 2-frame example, LAFAN1's 8 frames cut) became a training clip labelled
    as its folder, where stylize and encode say such a clip holds no style or action: skipped with that reason."""
    studio = tmp_path / "studio" / "normal" / "walk"
    studio.mkdir(parents=True)
    shutil.copy(fixtures / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh", studio / "cut.bvh")
    shutil.copy(fixtures / "bvh" / "neutral_13_000.bvh", studio / "take.bvh")
    from dataclasses import replace

    walk = formats.read(fixtures / "bvh" / "neutral_13_000.bvh")
    formats.write(replace(walk, positions=walk.positions[:2], skeleton=None, rotations=None, translations=None),
                  studio / "pose.csv")
    summary, result = preprocess_json(tmp_path / "studio", "-o", tmp_path / "s.h5", "--body", "canonical",
                                      "--frames", 32)
    why = {Path(s["path"]).name: s["reason"] for s in summary["skipped"]}
    assert summary["clips"] == 1 and set(why) == {"cut.bvh", "pose.csv"}, summary
    assert why["pose.csv"] == "only 2 frames (a pose such as a T-pose, not a motion): no style or action to learn"
    assert why["cut.bvh"].startswith("only 0.23 s of motion (8 frames), less than a step")


def test_info_clips_lists_each_clip_with_the_labels_preprocess_gave_it(fixtures, tmp_path):
    """`info CACHE --clips`: a line per clip (file, labels, split, frames, rate as read), what a user checks a
    layout's labelling by, file by file; refused for a file that is no cache."""
    manifest = tmp_path / "labels.csv"
    for who, name in (("ann", "angry_18_000.bvh"), ("bob", "neutral_18_000.bvh")):
        shutil.copy(fixtures / "bvh" / name, tmp_path / f"{who}.bvh")
    manifest.write_text("path,class,content,take,split\nann.bvh,angry,punch,7,train\nbob.bvh,neutral,kick,2,test\n")
    preprocess_json(tmp_path, "-o", tmp_path / "c.h5", "--layout", "folder", "--manifest", manifest)
    result = run("info", tmp_path / "c.h5", "--clips")
    assert result.exit_code == 0, result.output
    header, *lines = result.stdout.splitlines()
    assert header.split("\t") == ["source", "class", "content", "take", "split", "frames", "fps"]
    rows = {Path(cells[0]).name: cells[1:] for cells in (line.split("\t") for line in lines)}
    ann = formats.read(tmp_path / "ann.bvh")
    assert rows["ann.bvh"] == ["angry", "punch", "7", "train", str(ann.n_frames), f"{round(ann.fps, 3)}"]
    assert rows["bob.bvh"][:4] == ["neutral", "kick", "2", "test"] and len(rows) == 2
    listed = json.loads(run("info", tmp_path / "c.h5", "--clips", "--json").stdout)["clip_list"]
    assert [(Path(c["source"]).name, c["class"], c["split"]) for c in listed] == [("ann.bvh", "angry", "train"),
                                                                                  ("bob.bvh", "neutral", "test")]
    refused = run("info", tmp_path / "ann.bvh", "--clips")
    assert refused.exit_code == 1 and "ann.bvh is a motion file" in refused.output


def test_the_summary_line_and_info_count_train_before_test(fixtures, tmp_path):
    """The splits were counted in the order the clips came: a cache whose first clip is a test clip (an RRIS
    `--test-trials S01:01,...`) printed `(40 test, 120 train)` where every other says `(120 train, 40 test)`."""
    tree = tmp_path / "tree"
    for who, name in (("ann", "angry_18_000.bvh"), ("bob", "neutral_18_000.bvh")):
        (tree / who / "punch").mkdir(parents=True)
        shutil.copy(fixtures / "bvh" / name, tree / who / "punch" / f"{who}-punch-1.bvh")
    manifest = tmp_path / "labels.csv"
    manifest.write_text("path,class,content,take,split\ntree/ann/punch/ann-punch-1.bvh,angry,punch,1,test\n"
                        "tree/bob/punch/bob-punch-1.bvh,neutral,punch,1,train\n")
    result = run("preprocess", tree, "-o", tmp_path / "m.h5", "--manifest", manifest, "--workers", 2, "--quiet")
    assert result.exit_code == 0, result.output
    assert "2 clips (1 train, 1 test)" in result.stdout
    assert list(info_json(tmp_path / "m.h5")["splits"]) == ["train", "test"]
    assert "(train 1, test 1)" in run("info", tmp_path / "m.h5").stdout


def test_convert_to_a_format_it_cannot_write_is_refused_before_any_file(fixtures, tmp_path):
    """`--to npy-joints` (a reader only) failed once a file ('has no writer'), and `--to xyz` listed mhad-txt and
    npy-joints among the formats to choose: one line, before any file, naming the formats --to writes."""
    takes = [fixtures / "bvh" / "neutral_18_000.bvh", fixtures / "bvh" / "angry_18_000.bvh"]
    for fmt, what in (("npy-joints", "a format dlord reads but does not write"), ("xyz", "unknown format")):
        result = run("convert", *takes, "--to", fmt, "--out-dir", tmp_path / "out")
        assert result.exit_code == 1 and result.stdout == "", result.output
        assert result.stderr == f"dlord: error: --to {fmt}: {what} (--to takes bvh, c3d, csv, fbx, glb, npz, trc)\n"
        assert not (tmp_path / "out").exists()
