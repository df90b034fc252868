"""Dataset layouts: file names -> labels, splits, auto-detection."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from dlord.formats.errors import FormatError
from dlord.formats.datasets.layouts import (BandaiLayout, ClipLabels, FolderLayout, MhadLayout, RrisLayout, XiaLayout,
                             detect_layout, group_split, make_layout, stratified_split)


def test_xia_names_give_style_and_coarse_action():
    xia = XiaLayout()
    assert xia.labels(Path("angry_01_000.bvh")) == ClipLabels("angry", "walk", "000")
    assert xia.labels(Path("sexy_13_001.bvh")) == ClipLabels("sexy", "run", "001")
    assert xia.labels(Path("old_22_000.bvh")).content == "kick"
    assert xia.labels(Path("neutral_jump.bvh")) == ClipLabels("neutral", "jump", "")
    assert xia.labels(Path("proud_walk_s1_002.bvh")) == ClipLabels("proud", "walk", "002")


def test_xia_rejects_with_reasons():
    xia = XiaLayout()
    assert "transition" in xia.labels(Path("old_24_000.bvh"))
    assert XiaLayout(include_transitions=True).labels(Path("old_24_000.bvh")).content == "trans"
    assert "not a Xia style" in xia.labels(Path("happy_01_000.bvh"))
    assert "outside" in xia.labels(Path("angry_29_000.bvh"))
    assert ".c3d" in xia.labels(Path("angry_01_000.c3d"))


def test_mhad_sources_never_mix():
    skeletal, optical = MhadLayout(), MhadLayout(source="optical")
    lab = skeletal.labels(Path("x/skl_s03_a05_r02_pos.csv"))
    assert (lab.cls, lab.content, lab.take) == ("s03", "waving two hands", "r02")
    assert skeletal.labels(Path("skl_s01_a01_r01.bvh")).content == "jumping in place"
    assert "optical" in skeletal.labels(Path("moc_s01_a01_r01.txt"))
    assert optical.labels(Path("moc_s01_a11_r01.txt")).content == "stand up"
    assert "skeletal" in optical.labels(Path("skl_s01_a01_r01.bvh"))
    assert "a12" in skeletal.labels(Path("skl_s01_a12_r01.bvh"))


def test_mhad_split_ten_train_two_test_subjects_configurable():
    labels = [MhadLayout().labels(Path(f"skl_s{s:02d}_a01_r01.bvh")) for s in range(1, 13)]
    split = MhadLayout().split(labels)
    assert [lab.cls for lab, s in zip(labels, split) if s == "test"] == ["s11", "s12"]
    custom = MhadLayout(test_subjects=("1", "s02"))
    split = custom.split([custom.labels(Path(f"skl_s{s:02d}_a01_r01.bvh")) for s in range(1, 13)])
    assert split[:3] == ["test", "test", "train"] and split.count("test") == 2


def test_rris_labels_and_subject_split(tmp_path):
    rris = RrisLayout()
    lab = rris.labels(tmp_path / "P017" / "sit-to-stand_03.c3d", tmp_path)
    assert (lab.cls, lab.content, lab.take, lab.group) == ("P017", "sit-to-stand", "03", "P017")
    assert "subject" in rris.labels(tmp_path / "walk_01.c3d", tmp_path)
    labels = [ClipLabels(f"P{s:03d}", "walk", str(t), group=f"P{s:03d}") for s in range(200) for t in range(2)]
    split = rris.split(labels, seed=3)
    per_subject = {lab.group: s for lab, s in zip(labels, split)}
    assert len({(lab.group, s) for lab, s in zip(labels, split)}) == 200  # a subject is never in two splits
    assert Counter(per_subject.values()) == {"train": 150, "val": 30, "test": 20}
    assert split == rris.split(labels, seed=3) and split != rris.split(labels, seed=4)
    four = [ClipLabels(f"S0{s}", "walk", group=f"S0{s}") for s in range(1, 5)]
    assert Counter(rris.split(four)) == {"train": 3, "test": 1}  # (was 3 / 1 val / no test: nothing to evaluate)
    assert Counter(rris.split(four[:2])) == {"train": 1, "test": 1} and rris.split(four[:1]) == ["train"]


def test_rris_detection_counts_subject_folders_not_the_root(tmp_path):
    paths = [(tmp_path / s / f"walk_0{t}.c3d", tmp_path) for s in ("S01", "S02") for t in (1, 2)]
    _, reason = RrisLayout().detect(paths + [(tmp_path / "SOURCE.txt", tmp_path)])  # a note beside the subjects
    assert "in 2 subject folders" in reason


def test_group_split_always_keeps_a_train_group():
    labels = [ClipLabels("a", "walk", group="a")]
    assert group_split(labels, 0, {"train": 1, "val": 1, "test": 5}) == ["train"]


def test_bandai_names_json_cross_check_and_test_takes(tmp_path):
    data, cfg = tmp_path / "data", tmp_path / "cfg"
    data.mkdir(), cfg.mkdir()
    (cfg / "content_label.txt").write_text("dataset-2_walk\ndataset-2_run\n")
    (cfg / "style_label.txt").write_text("dataset-2_active\ndataset-2_elderly\n")
    good, bad = data / "dataset-2_run_elderly_003.bvh", data / "dataset-2_walk_active_001.bvh"
    good.with_suffix(".json").write_text(json.dumps({"content": 1, "style": 1}))
    bad.with_suffix(".json").write_text(json.dumps({"content": 1, "style": 0}))
    bandai = BandaiLayout()
    assert bandai.labels(good) == ClipLabels("elderly", "run", "003")
    assert "says run/active" in bandai.labels(bad)
    assert BandaiLayout(cross_check=False).labels(bad).content == "walk"
    assert "dataset-K" in bandai.labels(data / "walk_active_001.bvh")
    takes = BandaiLayout(test_takes=("3",))
    assert takes.split([takes.labels(good), takes.labels(data / "dataset-1_bow_sad_001.bvh")]) == ["test", "train"]


def test_stratified_split_on_a_one_clip_per_cell_grid_keeps_every_label_in_train():
    labels = [ClipLabels(s, c) for s in "abcdefgh" for c in ("walk", "run", "jump", "punch", "kick")]
    split = stratified_split(labels, seed=0)
    assert split.count("test") == 8
    assert {lab.cls for lab, s in zip(labels, split) if s == "train"} == set("abcdefgh")
    assert len({lab.content for lab, s in zip(labels, split) if s == "train"}) == 5
    assert split == stratified_split(labels, seed=0) and split != stratified_split(labels, seed=1)


def test_stratified_split_takes_a_fifth_of_each_full_cell():
    labels = [ClipLabels(s, c, f"{t:03d}") for s in "abc" for c in "xy" for t in range(10)]
    split = stratified_split(labels, seed=5)
    per_cell = Counter((lab.cls, lab.content) for lab, s in zip(labels, split) if s == "test")
    assert set(per_cell.values()) == {2} and len(per_cell) == 6


def test_folder_layout_levels_regex_manifest(tmp_path):
    levels = FolderLayout(class_level=1, content_level=0)
    lab = levels.labels(tmp_path / "kick" / "alice" / "t1.bvh", tmp_path)
    assert (lab.cls, lab.content, lab.take) == ("alice", "kick", "t1")
    assert "folder level" in levels.labels(tmp_path / "kick" / "t1.bvh", tmp_path)
    regex = FolderLayout(pattern=r"(?P<class>[a-z]+)-(?P<content>[a-z]+)-(?P<take>\d+)")
    assert regex.labels(Path("bob-walk-07.c3d")) == ClipLabels("bob", "walk", "07")
    assert "pattern" in regex.labels(Path("bob_walk.c3d"))
    with pytest.raises(FormatError, match="named groups"):
        FolderLayout(pattern=r"(?P<who>\w+)")
    manifest = tmp_path / "labels.csv"
    manifest.write_text("path,class,content,take,split\nclips/a.bvh,ann,walk,1,test\nclips/b.bvh,bob,run,,\n")
    listed = FolderLayout(manifest=manifest)
    a, b = listed.labels(tmp_path / "clips" / "a.bvh"), listed.labels(tmp_path / "clips" / "b.bvh")
    assert a == ClipLabels("ann", "walk", "1", split="test") and b.cls == "bob" and b.split is None
    assert "manifest" in listed.labels(tmp_path / "clips" / "c.bvh")
    assert listed.split([a, b])[0] == "test"
    bad = tmp_path / "bad.csv"
    bad.write_text("path,class,content,split\nx.bvh,a,b,holdout\n")
    with pytest.raises(FormatError, match="holdout"):
        FolderLayout(manifest=bad)


def test_make_layout_drops_options_a_layout_does_not_take():
    assert make_layout("mhad", source="optical", test_takes=("001",)).source == "optical"
    with pytest.raises(FormatError, match="unknown layout"):
        make_layout("cmu")


def test_auto_detect_on_the_real_folder_names(shared_data):
    def files(folder):
        return [(p, folder) for p in sorted(folder.rglob("*")) if p.suffix.lower() in (".bvh", ".c3d", ".csv", ".txt")]

    cases = {"xia": shared_data / "xia_subset",
             "bandai": shared_data / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2",
             "mhad": shared_data / "berkeley_mhad_sample", "rris": shared_data / "synthetic_rris"}
    for expected, folder in cases.items():
        layout, reason = detect_layout(files(folder))
        assert layout.name == expected, reason
        assert expected in reason


def test_auto_detect_falls_back_to_folders_and_refuses_nonsense(tmp_path):
    layout, reason = detect_layout([(tmp_path / "alice" / "walk" / "x.bvh", tmp_path)])
    assert layout.name == "folder" and "fallback" in reason
    with pytest.raises(FormatError, match="--layout"):
        detect_layout([(tmp_path / "x.bvh", tmp_path)])


def test_a_pattern_with_a_slash_reads_the_folders_below_the_root(tmp_path):
    """A studio's class folders of files named by action (angry/walk_01.bvh) could be labelled by no option but a
    manifest: --pattern saw the file name only. A pattern with a '/' is matched against the path below the root;
    one without still reads the name alone (its '^' anchors there)."""
    studio = tmp_path / "studio"
    below = FolderLayout(pattern=r"(?P<class>[^/]+)/(?P<content>[a-z]+)_(?P<take>\d+)")
    assert below.labels(studio / "angry" / "walk_01.bvh", studio) == ClipLabels("angry", "walk", "01")
    assert "path does not match" in below.labels(studio / "walk_01.bvh", studio)
    named = FolderLayout(pattern=r"^(?P<content>[a-z]+)_(?P<take>\d+)(?P<class>)")
    assert named.labels(studio / "angry" / "walk_01.bvh", studio) == ClipLabels("", "walk", "01")


def test_class_and_content_of_one_folder_level_are_refused():
    """--class-level 0 --content-level 0 made a cache whose every clip's content was its class name (angry/walk_01
    -> class angry, content angry): refused in one line; a pattern or manifest labels without the levels."""
    with pytest.raises(FormatError, match="both folder level 0: class and content would be one label"):
        FolderLayout(class_level=0, content_level=0)
    assert FolderLayout(class_level=0, content_level=0, pattern=r"(?P<class>[a-z]+)_(?P<content>[a-z]+)").pattern
