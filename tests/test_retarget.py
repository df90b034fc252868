"""Retargeting (class = body): RRIS split options, metrics, the left-foot figure, the T-pose class input of the
LORD baseline, and `--skeleton style|content` on marker (C3D) outputs. Real bodies: ../shared/data/synthetic_rris."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.datasets.layouts import RrisLayout
from dlord.formats.body.normalize import Normalizer
from dlord.formats.body.joints import CMU31_PARENTS
from dlord.formats.body.geometry import body_hierarchy, median_bone_lengths as bone_lengths
from dlord.models.retarget import (bone_length_error, reference_clips, report_lines, rest_pose, retarget_pairs,
                                   retarget_scores, root_travel, standing_height, tpose_clips)

RRIS = Path("synthetic_rris")


def run(*args):
    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def canonical(shared_data, subject, clip, frames=256):
    motion = formats.read(shared_data / RRIS / subject / f"{clip}.c3d")
    return Normalizer(frames).canonicalize(motion)[0], motion.joint_names


@pytest.fixture(scope="module")
def tiny_rris(tmp_path_factory):
    """Three bodies x (walk 01, walk 02, punch 01) copied from synthetic_rris, preprocessed at 32 frames with
    trial 02 held out, and a LORD model with the T-pose class input trained on it for a few epochs."""
    from tests.conftest import SHARED_DATA

    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent")
    root = tmp_path_factory.mktemp("rris")
    for subject in ("S01", "S02", "S03"):
        (root / "src" / subject).mkdir(parents=True)
        for clip in ("walk_01", "walk_02", "punch_01"):
            shutil.copy(SHARED_DATA / RRIS / subject / f"{clip}.c3d", root / "src" / subject)
    run("preprocess", root / "src", "-o", root / "tiny.h5", "--layout", "rris", "--test-trials", "2",
        "--frames", 32, "--workers", 1, "-q")
    run("train", root / "tiny.h5", "-o", root / "run", "--mode", "lord", "--class-input", "tpose", "--preset",
        "quick", "--epochs", "1=4,2a=4", "--device", "cpu", "-q")
    return root


# ----------------------------------------------------------------------------------------------- splits
def test_rris_test_trials_and_test_subjects_fix_the_split(tmp_path):
    files = [tmp_path / s / f"walk_{t}.c3d" for s in ("S01", "S02", "S03") for t in ("01", "07", "08")]
    by_trial = RrisLayout(test_trials=["7", "08"])
    labels = [by_trial.labels(f, tmp_path) for f in files]
    assert by_trial.split(labels) == ["train", "test", "test"] * 3  # "7" matches trial 07
    by_subject = RrisLayout(test_subjects=["s03"])
    labels = [by_subject.labels(f, tmp_path) for f in files]
    assert by_subject.split(labels) == ["train"] * 6 + ["test"] * 3
    both = RrisLayout(test_subjects=["S03"], test_trials=["01"])
    assert both.split([both.labels(f, tmp_path) for f in files]) == ["test", "train", "train"] * 2 + ["test"] * 3
    rotated = RrisLayout(test_trials=["s01:07", "S02:8", "S03:01"])  # SUBJECT:TRIAL holds out one body's trial
    assert rotated.split([rotated.labels(f, tmp_path) for f in files]) == ["train", "test", "train",
                                                                            "train", "train", "test",
                                                                            "test", "train", "train"]
    default = RrisLayout()  # unchanged: whole subjects 150 / 30 / 20
    assert set(default.split([default.labels(f, tmp_path) for f in files])) <= {"train", "val", "test"}


def test_preprocess_cli_test_trials_and_leave_one_subject_out(tiny_rris, tmp_path):
    from dlord.formats.datasets.cache import load_cache

    cache = load_cache(tiny_rris / "tiny.h5")
    assert [t for t, s in zip(cache.takes, cache.split) if s == "test"] == ["02"] * 3
    out = json.loads(run("preprocess", tiny_rris / "src", "-o", tmp_path / "loo.h5", "--layout", "rris",
                         "--test-subjects", "S02", "--frames", 32, "--workers", 1, "-q", "--json").stdout)
    assert out["splits"] == {"train": 6, "test": 3}
    loo = load_cache(tmp_path / "loo.h5")
    assert {loo.class_names[c] for c, s in zip(loo.class_labels, loo.split) if s == "test"} == {"S02"}


# ---------------------------------------------------------------------------------------------- metrics
def test_bone_error_and_stride_measure_the_bodies(shared_data):
    base, _ = canonical(shared_data, "S01", "walk_04")
    tall, _ = canonical(shared_data, "S02", "walk_04")  # legs 1.18, trunk 1.08, arms 1.10 x S01
    from dlord.formats.datasets.preprocess import derive_bones

    bones = derive_bones([base])
    assert bone_length_error(base[None], base[None], bones)[0] < 1e-6
    error = bone_length_error(tall[None], base[None], bones)[0]
    assert 0.08 < error < 0.18
    lengths = bone_lengths(np.stack([tall, base]), bones)
    assert np.allclose(np.sort(lengths[0][lengths[1] > 1] / lengths[1][lengths[1] > 1])[[0, -1]], [1.08, 1.18],
                       atol=0.005)
    assert root_travel(tall) / root_travel(base) == pytest.approx(1.18, rel=0.01)  # stride follows the legs


def test_a_motion_put_on_a_longer_legged_body_travels_as_far_as_that_body_does(shared_data):
    """S01's walk on S02's bones (legs 1.18x) with the root path scaled by the leg ratio is S02's real walk."""
    from dlord.formats.body.geometry import body_lengths, leg_ratio, scale_root_path, with_bone_lengths
    from dlord.formats.body.joints import foot_indices

    base, names = canonical(shared_data, "S01", "walk_04")
    tall, _ = canonical(shared_data, "S02", "walk_04")
    hierarchy = body_hierarchy(names, np.array([]), np.zeros((0, 2)))
    ratio = leg_ratio(body_lengths(base, hierarchy), body_lengths(tall, hierarchy), hierarchy, foot_indices(names))
    assert ratio == pytest.approx(1.18, rel=1e-4)
    reshaped = with_bone_lengths(base, hierarchy, body_lengths(tall, hierarchy))
    assert root_travel(reshaped) / root_travel(tall) == pytest.approx(1 / 1.18, rel=1e-3)  # bones alone: too short
    moved = scale_root_path(reshaped, ratio, hierarchy, floor=float(base[..., 2].min()))
    moved -= moved[:1, :1]  # canonical clips start with the root at the origin
    assert np.abs(moved - tall).max() < 1e-3 * standing_height(tall)[0]


def test_retarget_scores_perfect_output_and_copy_content():
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(0, 0.01, (40, 3, 3)), axis=0)
    walk[:, :, 0] += np.linspace(0, 4, 40)[:, None]  # the root travels 4 units
    walk[:, 1, 2] -= 1.0
    walk[:, 2, 2] -= 2.0
    big = walk * 1.2
    clips = np.stack([walk, walk, big, big])
    cls, content, takes = [0, 0, 1, 1], [0, 1, 0, 1], ["01", "01", "01", "01"]
    bones = np.array([[0, 1], [1, 2]])
    pairs = np.array([[2, 0], [3, 1]])  # body 1 takes body 0's clips
    assert reference_clips(pairs, cls, content, takes).tolist() == [2, 3]
    truth = clips[[2, 3]]
    scores = retarget_scores({"output": truth}, pairs, clips, cls, content, bones, takes=takes,
                             predict_content=lambda x: np.array([0, 1])[: len(x)])
    assert scores["methods"] == ["output", "copy_content"]
    assert scores["output"]["bone_length_error"] < 1e-9 and scores["output"]["stride_error"] < 1e-9
    assert scores["copy_content"]["bone_length_error"] == pytest.approx(1 / 6, rel=0.02)  # |1 - 1.2| / 1.2
    assert scores["copy_content"]["stride_ratio"] == pytest.approx(1 / 1.2, rel=0.02)
    assert scores["output"]["content_acc"] == 1.0 and scores["stride_pairs"] == 2
    assert scores["output"]["body_transfer"] == pytest.approx(1.0) == scores["output"]["stride_transfer"]
    assert scores["copy_content"]["body_transfer"] == 0.0 == scores["copy_content"]["stride_transfer"]
    half_way = retarget_scores({"output": (truth + clips[[0, 1]]) / 2}, pairs, clips, cls, content, bones, takes=takes)
    assert half_way["output"]["body_transfer"] == pytest.approx(np.log(1.1) / np.log(1.2), abs=1e-3)  # 1.1 x B
    table = "\n".join(report_lines(scores))
    assert "| output | 0.0 % |" in table and "| copy_content | 16.7 % |" in table


def test_retarget_pairs_only_where_the_body_never_performed_the_motion_in_training():
    cls = np.array([0, 0, 1, 1, 2, 2])
    content = np.zeros(6, np.int64)
    takes = ["01", "02"] * 3
    # trials 02 held out of every body: content clips are other bodies' trial 02 (their reference is held out)
    seen = retarget_pairs(cls, content, ["train", "test"] * 3, takes=takes)
    assert len(seen) == 6 and all(cls[a] != cls[b] for a, b in seen)
    assert set(seen.ravel()) == {1, 3, 5}
    # a left-out body: every clip of the other bodies is a content clip
    left_out = retarget_pairs(cls, content, ["train"] * 4 + ["test"] * 2, takes=takes)
    assert set(left_out[:, 0]) == {4, 5} and set(left_out[:, 1]) == {0, 1, 2, 3}
    assert len(retarget_pairs(cls, content, ["train"] * 4 + ["test"] * 2, takes=takes, limit=3)) == 3
    # trials rotated over bodies (body 0 holds out 01, body 1 holds out 02, body 2 none): a content clip is a
    # training clip of another body whose take the style body has held out
    rotated = retarget_pairs(cls, content, ["test", "train", "train", "test", "train", "train"], takes=takes)
    assert sorted(map(tuple, rotated.tolist())) == [(0, 2), (0, 4), (3, 1), (3, 5)]
    refs = reference_clips(rotated, cls, content, takes)
    assert all(takes[r] == takes[b] and cls[r] == cls[a] for r, (a, b) in zip(refs, rotated))


# ---------------------------------------------------------------------------------------------- T-pose
def test_rest_pose_is_a_t_pose_with_the_body_bone_lengths(shared_data):
    clip, names = canonical(shared_data, "S04", "run_03")
    hierarchy = body_hierarchy(names, np.array([]), np.zeros((0, 2)))
    assert [names[p] if p >= 0 else None for p in hierarchy] == [CMU31_PARENTS.get(n) for n in names]
    pose = rest_pose(clip, names, hierarchy)
    j = {n: i for i, n in enumerate(names)}
    for child, parent in CMU31_PARENTS.items():
        median = np.median(np.linalg.norm(clip[:, j[child]] - clip[:, j[parent]], axis=-1))
        assert np.linalg.norm(pose[j[child]] - pose[j[parent]]) == pytest.approx(median, abs=1e-3)
    hips, head = pose[j["Hips"]], pose[j["Head"]]
    assert np.allclose(pose[j["LeftFoot"], [0]], hips[0]) and pose[j["LeftFoot"], 2] < hips[2] - 800
    assert pose[j["LeftFoot"], 1] > hips[1] > pose[j["RightFoot"], 1]  # facing +x: left is +y
    assert pose[j["LeftHand"], 1] - pose[j["LeftArm"], 1] > 400  # arms straight out sideways
    assert pose[j["LeftHand"], 2] == pytest.approx(pose[j["LeftArm"], 2])
    assert head[2] > hips[2] + 400 and np.allclose(head[:2], hips[:2])


def test_lord_with_tpose_class_input_codes_a_body_not_a_motion(tiny_rris):
    import torch

    from dlord.formats.datasets.cache import load_cache
    from dlord.models.bundle import load_bundle
    from dlord.models.networks import to_channels

    cache = load_cache(tiny_rris / "tiny.h5")
    bundle = load_bundle(tiny_rris / "run" / "model.dlord")
    assert bundle.mode == "lord" and bundle.train_config["class_input"] == "tpose"
    poses = tpose_clips(cache.positions, cache.joint_names, cache.parents, cache.bones, cache.norm)
    assert np.ptp(poses, axis=1).max() < 1e-6  # static clips
    codes = bundle.encode(cache.positions)[0].numpy()
    distance = np.linalg.norm(codes[:, None] - codes[None], axis=-1)
    same = cache.class_labels[:, None] == cache.class_labels[None]
    assert distance[same].max() < 0.01 * distance[~same].min()  # walk and punch of one body: one code
    with torch.no_grad():  # the bundle's class code is E_c of the T-pose clip, whatever the motion
        direct = bundle.encoders.class_enc(bundle.encoders.standardize(to_channels(torch.from_numpy(poses))))
    assert np.allclose(codes, direct.numpy(), atol=1e-5)


def test_skeleton_choice_reshapes_marker_outputs(tiny_rris, tmp_path):
    """style / content: that clip's body exactly; generated: the body the style clip's class code stands for
    (the bundle's body read-out), here S02's, although the content is S03's punch."""
    from dlord.formats.datasets.preprocess import derive_bones
    from dlord.models.bundle import load_bundle

    style, content = tiny_rris / "src" / "S02" / "walk_01.c3d", tiny_rris / "src" / "S03" / "punch_01.c3d"
    body = {p: bone_lengths(formats.read(p).positions, derive_bones([formats.read(style).positions]))[0]
            for p in (style, content)}
    bones = derive_bones([formats.read(style).positions])
    keep = body[style] > 1
    assert load_bundle(tiny_rris / "run" / "model.dlord").body["train_rel_error"] < 0.01
    for choice, wanted, tolerance in (("style", style, 1e-3), ("content", content, 1e-3),
                                      ("generated", style, 0.02)):
        out = tmp_path / f"{choice}.c3d"
        run("stylize", "--model", tiny_rris / "run" / "model.dlord", "--style", style, "--content", content,
            "-o", out, "--skeleton", choice)
        got = bone_lengths(formats.read(out).positions, bones)[0]
        assert np.abs(got[keep] / body[wanted][keep] - 1).max() < tolerance, choice
    assert np.abs(body[content][keep] / body[style][keep] - 1).max() > 0.05  # the two bodies differ
    by_name = CliRunner().invoke(cli, ["stylize", "--model", str(tiny_rris / "run" / "model.dlord"), "--style", "S02",
                                       "--content", str(content), "-o", str(tmp_path / "name.c3d")])
    assert by_name.exit_code == 1 and "a person model's auto" in by_name.stderr  # no --skeleton was given
    assert "--skeleton generated" in by_name.stderr and not (tmp_path / "name.c3d").exists()
    out = json.loads(run("sample", "--model", tiny_rris / "run" / "model.dlord", "--class", "S02", "--content",
                         "walk_01", "-n", 1, "--format", "c3d", "-o", tmp_path / "samples", "--json").stdout)
    got = bone_lengths(formats.read(out[0]["path"]).positions, bones)[0]  # labels only (LORD: a clip's)
    assert np.abs(got[keep] / body[style][keep] - 1).max() < 0.02


def test_residual_retargeting_keeps_bs_steps_on_the_new_legs(tiny_rris):
    """An identity model's default transfer: B plus what A's class changes about the root, on B's floor, the root
    on B's own path scaled by the legs' ratio (the classical rule), whatever path the generator makes."""
    from dlord.formats.body.geometry import body_lengths, leg_ratio
    from dlord.formats.body.joints import foot_indices
    from dlord.models.engine import Engine
    from dlord.models.output import body_parents
    from dlord.models.stylizer import Stylizer

    engine = Engine.load(tiny_rris / "run" / "model.dlord")
    stylizer = Stylizer(engine, smooth=0)
    assert stylizer.transfer == "residual" and stylizer.duration == "content"  # auto, for a person
    a, b = (engine.prepare(formats.read(tiny_rris / "src" / p)) for p in ("S02/walk_01.c3d", "S03/walk_02.c3d"))
    codes, own = stylizer.encode_jobs([([a], None, b)])
    out = stylizer.generate(codes, sources=(b.normalized[None], own))[0]
    parents, feet = body_parents(engine), foot_indices(engine.bundle.joint_names)
    ratio = leg_ratio(body_lengths(b.normalized, parents), body_lengths(out, parents), parents, feet)
    path = b.normalized[:, 0, :2]
    np.testing.assert_allclose(out[:, 0, :2], path[:1] + ratio * (path - path[:1]), atol=1e-5)
    assert out[..., 2].min() == pytest.approx(b.normalized[..., 2].min(), abs=1e-6)
    # the rule itself, on legs 20 % longer than the source's: 20 % longer steps, the pose about the root kept
    from dlord.formats.body.geometry import with_bone_lengths
    from dlord.models.stylizer import steps_follow_legs

    body = body_lengths(b.normalized, parents)
    legs = np.zeros(len(body), bool)
    legs[[j for f in feet for j in (f, parents[f])]] = True
    longer = with_bone_lengths(b.normalized, parents, np.where(legs, 1.2 * body, body))
    moved = steps_follow_legs(longer[None], b.normalized[None], parents, feet)[0]
    np.testing.assert_allclose(moved[:, 0, :2], path[:1] + 1.2 * (path - path[:1]), atol=1e-5)
    np.testing.assert_allclose(moved - moved[:, :1], longer - longer[:, :1], atol=1e-5)
    assert np.linalg.norm(path[-1] - path[0]) > 0.05  # B walks: the steps are there to scale


def test_evaluate_has_a_retargeting_section_for_identity_layouts(tiny_rris):
    report_dir = tiny_rris / "report"
    result = run("evaluate", tiny_rris / "tiny.h5", "--model", tiny_rris / "run" / "model.dlord", "--report",
                 report_dir, "--pairs", 6, "--samples", 1, "--json", "-q")
    section = json.loads(result.stdout)["retargeting"]
    assert section["pairs"] == 6 == section["cross_body_pairs"] == section["pairs_with_reference"]
    copy = section["copy_content"]
    assert 0.05 < copy["bone_length_error"] < 0.3  # S01-S03 bodies differ by 8-18 % per region
    # a LORD model: no sampled-AU row; both transfers; the generator's own bones next to the body read-out
    assert section["methods"] == ["dlord, AU of B, decode", "dlord, AU of B, decode, generator's bones",
                                  "dlord, AU of B, decode, --skeleton style", "dlord, AU of B, residual",
                                  "dlord, AU of B, residual, --skeleton style", "classical retargeting",
                                  "copy_content"]
    assert (section["dlord, AU of B, decode"]["bone_length_error"]
            < section["dlord, AU of B, decode, generator's bones"]["bone_length_error"])
    for method in ("dlord, AU of B, decode, --skeleton style", "dlord, AU of B, residual, --skeleton style",
                   "classical retargeting"):
        assert section[method]["bone_length_error"] < 1e-3, method  # A's clip is A's body
    # the synthetic bodies were made by classical retargeting: it is the ground truth here, up to the smoothing
    # of the cache's resampling, far closer than B itself
    assert section["classical retargeting"]["mpjpe"] < 0.2 * copy["mpjpe"]
    assert section["stylize_default"] == "dlord, AU of B, residual, --skeleton style"  # identity model: auto
    # residual: B's motion plus what A's class changes, so far nearer A's real take of it than the decoded clip
    assert (section["dlord, AU of B, residual, --skeleton style"]["mpjpe"]
            < 0.5 * section["dlord, AU of B, decode, --skeleton style"]["mpjpe"])
    for method in section["methods"]:
        assert set(section[method]) >= {"bone_length_error", "stride_error", "stride_ratio", "content_acc", "mpjpe"}
    text = (report_dir / "report.md").read_text()
    assert "## Retargeting (class = body)" in text and "| classical retargeting |" in text
    assert "| **dlord, AU of B, residual, --skeleton style** (`stylize`, no flags) |" in text
    assert (report_dir / "gait.png").stat().st_size > 0


def test_mhad_sample_end_to_end_as_the_readme_runs_it(shared_data, tmp_path):
    """README's MHAD smoke test on the four real skeletal CSV clips: preprocess (mhad layout) -> train -> stylize
    to BVH and CSV; the BVH carries the body the subject's class code reads out, on the model's joints."""
    from dlord.formats.datasets.cache import load_cache
    from dlord.models.bundle import load_bundle
    from dlord.formats.body.geometry import body_lengths

    sample = shared_data / "berkeley_mhad_sample"
    out = json.loads(run("preprocess", sample, "-o", tmp_path / "mhad.h5", "--frames", 64, "--workers", 1, "-q",
                         "--json").stdout)
    assert out["layout"] == "mhad" and out["clips"] == 4 and out["classes"] == {"s01": 4}
    run("train", tmp_path / "mhad.h5", "-o", tmp_path / "run", "--preset", "quick", "--epochs", "1=6,2a=4,2b=4",
        "--device", "cpu", "-q")
    model = tmp_path / "run" / "model.dlord"
    style, content = sample / "skl_s01_a01_r01_pos.csv", sample / "skl_s01_a01_r02_pos.csv"
    for ext in ("bvh", "csv"):
        run("stylize", "--model", model, "--style", style, "--content", content, "-o", tmp_path / f"out.{ext}")
    source, bvh, csv = (formats.read(p) for p in (content, tmp_path / "out.bvh", tmp_path / "out.csv"))
    cache, bundle = load_cache(tmp_path / "mhad.h5"), load_bundle(model)
    assert bvh.joint_names == csv.joint_names == list(cache.joint_names) and bvh.n_frames == csv.n_frames > 0
    hierarchy = np.asarray(bundle.body["hierarchy"])
    read_out = bundle.predict_body(bundle.class_table.numpy())[0]
    for written in (bvh, csv):
        assert np.allclose(body_lengths(written.positions, hierarchy), read_out, rtol=1e-3, atol=1e-3)
    real = body_lengths(source.positions, hierarchy)  # one subject: the read-out is that subject's body
    has_bone = real > 0.05 * real.max()
    assert np.abs(read_out[has_bone] / real[has_bone] - 1).mean() < 0.02


def test_what_a_class_is_is_set_at_training_and_drives_the_auto_choices(tiny_rris, tmp_path):
    """`dlord train --class-is`: an rris cache's classes are people by default (the bundle says "person"); the
    same cache trained as styles gets a style model's choices (content rig, sampled AU, decoding, no retargeting
    section)."""
    from dlord.models.bundle import load_bundle
    from dlord.models.engine import Engine
    from dlord.models.stylizer import Stylizer, resolve_au

    assert load_bundle(tiny_rris / "run" / "model.dlord").train_config["class_kind"] == "person"
    run("train", tiny_rris / "tiny.h5", "-o", tmp_path / "as_styles", "--mode", "lord", "--preset", "quick",
        "--epochs", "1=2,2a=2", "--class-is", "style", "--device", "cpu", "-q")
    engine = Engine.load(tmp_path / "as_styles" / "model.dlord")
    stylizer = Stylizer(engine)
    assert not engine.class_is_identity and engine.bundle.train_config["class_kind"] == "style"
    assert (stylizer.skeleton, stylizer.transfer, stylizer.duration) == ("content", "decode", "predicted")
    assert resolve_au(engine, "auto")[0] == "sample"
    report = json.loads(run("evaluate", tiny_rris / "tiny.h5", "--model", tmp_path / "as_styles" / "model.dlord",
                            "--report", tmp_path / "report", "--pairs", 4, "--samples", 1, "--json", "-q").stdout)
    assert "retargeting" not in report
    cards = [json.loads(run("info", m, "--json").stdout) for m in (tiny_rris / "run" / "model.dlord",
                                                                   tmp_path / "as_styles" / "model.dlord")]
    assert [card["class_is"] for card in cards] == ["person", "style"]
