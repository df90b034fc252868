"""`dlord evaluate`: the metrics on synthetic data with known answers, the classifier cache, and the command end to end
(on a tiny model trained here, and on the built-in default model with the Xia clips bundled in the repo)."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats.body.geometry import body_lengths
from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion
from dlord.models.output import body_parents
from dlord.formats.datasets.cache import Cache, load_cache, write_cache
from dlord.models.evaluate import metrics, protocol
from dlord.models.evaluate.model import ModelUnderTest, canonical, clip_transform
from dlord.models.evaluate.judges import (VERSION, ClassifierConfig, get_judges, judge_input, load_judges, on_bodies,
                                          reproportion, standardized, training_key)
from dlord.models.evaluate.neighbours import NearestJudge
from dlord.models.stylizer import mean_acceleration

FAST_JUDGE = ClassifierConfig(channels=(16, 32, 64), epochs=40, batch_size=16, members=2)
PARENTS, FEET = np.array([-1, 0, 1, 2]), [1]  # the synthetic chain (foot_indices of its joint names)
TINY = {"class_dim": 8, "content_dim": 8, "au_dim": 4, "mlp_hidden": 16, "fc_mult": 2,
        "encoder_channels": (8, 8, 8, 8, 8, 8), "encoder_fc": 16}
N_CLASS, N_CONTENT, TAKES, FRAMES, JOINTS = 3, 3, 3, 64, 4


def synthetic_clip(cls: int, content: int, rng: np.random.Generator) -> np.ndarray:
    """A 4-joint chain. Content = which joint swings (and at what rate); class = the body's height and a lean."""
    t = np.linspace(0, 2 * np.pi, FRAMES)
    clip = np.zeros((FRAMES, JOINTS, 3))
    clip[:, :, 2] = np.arange(JOINTS) * (0.5 + 0.25 * cls)
    clip[:, :, 0] = 0.15 * cls * np.arange(JOINTS) / JOINTS
    clip[:, content + 1, 1] += 0.4 * np.sin((content + 1) * t + rng.uniform(0, 0.3))
    return clip + rng.normal(0, 0.01, clip.shape)


def synthetic_cache(seed: int = 0, layout: str = "folder") -> Cache:
    """3 classes x 3 contents x 3 takes; takes 0-1 train, take 2 test; normalized as preprocess does (the train
    split in 0..1)."""
    rng = np.random.default_rng(seed)
    cells = [(c, e, k) for c in range(N_CLASS) for e in range(N_CONTENT) for k in range(TAKES)]
    positions = np.stack([synthetic_clip(c, e, rng) for c, e, _ in cells])
    train = positions[[k < TAKES - 1 for *_, k in cells]]
    offset = train.reshape(-1, 3).min(0)
    scale = float((train.reshape(-1, 3).max(0) - offset).max())
    positions = ((positions - offset) / scale).astype(np.float32)
    n = len(cells)
    return Cache(
        positions=positions, class_labels=np.array([c for c, _, _ in cells]),
        content_labels=np.array([e for _, e, _ in cells]), class_names=["tall", "mid", "short"][:N_CLASS],
        content_names=["swing1", "swing2", "swing3"][:N_CONTENT], takes=[f"{k:03d}" for *_, k in cells],
        split=["test" if k == TAKES - 1 else "train" for *_, k in cells],
        joint_names=["Hips", "LeftFoot", "Spine", "Head"], parents=np.array([-1, 0, 1, 2]),
        bones=np.array([[0, 1], [1, 2], [2, 3]]),
        norm={"method": "paper", "offset": offset.tolist(), "scale": scale, "frames": FRAMES},
        root_offset=np.zeros((n, 3)), yaw=np.zeros(n), n_frames=np.full(n, FRAMES), fps=np.full(n, 30.0),
        units="m", up_axis="z", sources=[f"clip{i}.bvh" for i in range(n)], sizes=np.zeros(n, np.int64),
        sha256=["0" * 64] * n, layout=layout)


# ------------------------------------------------------------------------------------------ pure metrics
def test_frechet_distance_and_cosine_have_their_closed_forms():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(400, 6))
    assert metrics.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)
    shift = np.array([3.0, 0, 0, 0, 0, 0])
    assert metrics.frechet_distance(a, a + shift) == pytest.approx(9.0, rel=1e-6)
    few = rng.normal(size=(5, 256))  # fewer points than dimensions: singular covariances stay finite
    assert np.isfinite(metrics.frechet_distance(few, few + 1.0))
    assert metrics.frechet_distance(a[:1], a) is None
    assert np.allclose(np.diag(metrics.cosine_rows(a, a)), 1.0)
    assert metrics.cosine_rows(np.array([[1.0, 0]]), np.array([[0.0, 2]]))[0, 0] == pytest.approx(0.0)


def test_probe_finds_real_structure_and_sits_at_chance_on_shuffled_labels():
    rng = np.random.default_rng(1)
    labels = np.repeat(np.arange(4), 60)
    codes = rng.normal(size=(240, 16)) + 5.0 * np.eye(16)[labels]
    acc, chance, how = metrics.probe_accuracy(codes, labels)
    assert acc > 0.95 and chance == pytest.approx(0.25) and "5-fold" in how
    shuffled = rng.permutation(labels)
    leak, chance, _ = metrics.probe_accuracy(codes, shuffled)
    assert abs(leak - chance) < 0.12
    single = metrics.probe_accuracy(codes[:3], np.array([0, 1, 2]))
    assert single[0] is None and single[2].startswith(metrics.NOT_MEASURED)


def test_probe_of_two_clips_a_label_is_not_measured():
    """Two clips a label make 2 folds whose training halves hold one clip a label, as many clips as labels: LDA
    refuses that (it raised sklearn's ValueError through `dlord evaluate`); one more clip a label is measured."""
    rng = np.random.default_rng(3)
    pairs = np.repeat(np.arange(5), 2)
    acc, chance, how = metrics.probe_accuracy(rng.normal(size=(10, 8)), pairs)
    assert acc is None and chance == pytest.approx(0.2)
    assert how == f"{metrics.NOT_MEASURED}: 2-fold stratified CV trains on 5 clips for 5 labels; LDA needs more " \
                  "clips than labels"
    triples = np.repeat(np.arange(5), 3)
    acc, chance, how = metrics.probe_accuracy(rng.normal(size=(15, 8)) + 5.0 * np.eye(8)[triples], triples)
    assert acc > 3 * chance and "3-fold" in how


def test_centroid_table_ratio_separates_clustered_from_mixed_codes():
    rng = np.random.default_rng(2)
    labels = np.repeat(np.arange(3), 20)
    clustered = rng.normal(0, 0.1, (60, 4)) + 5.0 * np.eye(4)[labels]
    table, ratio = metrics.centroid_table(clustered, labels, clustered, labels, 3)
    assert table.shape == (3, 3) and ratio < 0.1
    assert all(table[i, i] < table[i, j] for i in range(3) for j in range(3) if i != j)
    _, mixed = metrics.centroid_table(clustered, rng.permutation(labels), clustered, rng.permutation(labels), 3)
    assert mixed > 0.8


def test_clip_measures():
    rng = np.random.default_rng(3)
    rigid = np.zeros((50, 3, 3))
    rigid[:, 1, 0], rigid[:, 2, 0] = 1.0, 2.0
    rigid += rng.normal(size=(50, 1, 3))  # translating a rigid body keeps every bone length
    bones = np.array([[0, 1], [1, 2]])
    assert metrics.bone_variance(rigid, bones) == pytest.approx(0.0, abs=1e-18)
    wobbly = rigid.copy()
    wobbly[:, 2, 0] += rng.normal(0, 0.1, 50)
    assert metrics.bone_variance(wobbly, bones) == pytest.approx(np.var(wobbly[:, 2, 0] - wobbly[:, 1, 0], ddof=1) / 2,
                                                            rel=0.05)
    assert metrics.mpjpe(rigid, rigid + np.array([0.0, 3.0, 4.0])) == pytest.approx(5.0)
    assert metrics.mean_pairwise_distance(np.stack([rigid, rigid + [0, 0, 1.0], rigid + [0, 0, 2.0]])) == \
        pytest.approx(4.0 / 3.0)


def test_bone_rigidity_is_zero_for_a_moving_rigid_body_and_the_stretch_ratio_otherwise():
    frames = 40
    t = np.arange(frames) * 2 * np.pi / frames  # whole periods: mean sin = 0, mean sin^2 = 1/2
    turn = np.stack([np.cos(t), np.sin(t), np.zeros(frames)], -1)
    rigid = np.zeros((frames, 3, 3))
    rigid[:, 1] = turn  # joint 1 circles joint 0 at distance 1, joint 2 sits 2 above joint 1
    rigid[:, 2] = turn + [0, 0, 2.0]
    rigid += np.linspace(0, 5, frames)[:, None, None]  # and the whole body walks away
    bones = np.array([[0, 1], [1, 2]])
    assert np.allclose(metrics.bone_cv(rigid[None], bones), 0.0, atol=1e-12)
    stretched = []
    for amplitude in (0.1, 0.2):  # bone 1-2 has length 2 (1 + amplitude sin t): std / mean = amplitude / sqrt 2
        clip = rigid.copy()
        clip[:, 2, 2] = clip[:, 1, 2] + 2 * (1 + amplitude * np.sin(t))
        stretched.append(clip)
    cv = metrics.bone_cv(np.stack(stretched), bones)
    assert cv[0] == pytest.approx(0.0, abs=1e-12) and cv[1] == pytest.approx(0.15 / np.sqrt(2))
    quality = metrics.motion_quality(np.stack(stretched), bones)
    assert quality["bone_cv_max"] == pytest.approx(0.15 / np.sqrt(2))
    assert quality["bone_cv_mean"] == pytest.approx(0.075 / np.sqrt(2)) and quality["bones_rigid_frac"] == 0.5


def test_acceleration_is_zero_for_constant_velocity_and_rises_with_noise():
    t = np.linspace(0, 1, 60)
    steady = np.zeros((1, 60, 2, 3))
    steady[0, :, :, 0] = 3.0 * t[:, None]
    assert mean_acceleration(steady) == pytest.approx(0.0, abs=1e-12)
    zigzag = np.zeros((1, 10, 1, 3))
    zigzag[0, :, 0, 1] = 0.5 * (-1.0) ** np.arange(10)  # x[t+1] - 2 x[t] + x[t-1] = -+4 * 0.5
    assert mean_acceleration(zigzag) == pytest.approx(2.0)
    smooth = np.zeros((4, 60, 2, 3))
    smooth[..., 1] = np.sin(2 * np.pi * t)[None, :, None]
    noisy = smooth + np.random.default_rng(4).normal(0, 0.01, smooth.shape)
    clean = mean_acceleration(smooth)
    assert mean_acceleration(noisy) > 2 * clean
    quality = metrics.motion_quality(noisy, np.array([[0, 1]]), real_accel=clean)
    assert quality["accel_ratio"] == pytest.approx(mean_acceleration(noisy) / clean)
    assert mean_acceleration(smooth[:, :2]) is None


def test_durations_fall_back_to_the_content_clip_and_targets_to_the_style_class():
    cache = synthetic_cache()
    cache.fps = np.full(cache.n_clips, 10.0)
    cache.n_frames = 11 + 10 * cache.content_labels + cache.class_labels  # 1 + content + 0.1 class seconds
    idx = cache.indices("test")
    of = {(int(cache.class_labels[i]), int(cache.content_labels[i])): int(i) for i in idx}
    pairs = np.array([[of[0, 0], of[1, 2]], [of[2, 1], of[0, 0]]])
    seconds = metrics.clip_seconds(cache)
    assert seconds[of[1, 2]] == pytest.approx(3.1) and seconds[of[2, 1]] == pytest.approx(2.2)
    codes = np.zeros((2, 3))

    class NoAnswer:
        def output_seconds(self, class_codes, content_codes, own_class_codes, content_seconds):
            return None

    class Predictor:
        def output_seconds(self, class_codes, content_codes, own_class_codes, content_seconds):
            return np.array([4.0, 0.5])

    for engine in (object(), NoAnswer()):  # no predictor, or one that does not answer: B's duration
        out, source = metrics.output_seconds(engine, codes, codes, codes, seconds[pairs[:, 1]])
        assert np.allclose(out, [3.1, 1.0]) and source == "content clip"
    out, source = metrics.output_seconds(Predictor(), codes, codes, codes, seconds[pairs[:, 1]])
    assert np.allclose(out, [4.0, 0.5]) and source == "duration model"
    # target cells (0, 2) -> 3.0 s and (2, 0) -> 1.2 s; without cell (0, 2), every test clip of class 0: 1.5 s
    targets = metrics.duration_targets(pairs, cache, idx)
    assert np.allclose(targets, [3.0, 1.2])
    assert np.allclose(metrics.duration_targets(pairs, cache, idx[idx != of[0, 2]]), [1.5, 1.2])
    scores = metrics.duration_scores(np.array([3.1, 1.0]), targets, cache.class_labels[pairs[:, 0]], cache.class_names)
    assert scores["duration"] == {"tall": {"output_s": pytest.approx(3.1), "real_s": pytest.approx(3.0)},
                                  "short": {"output_s": pytest.approx(1.0), "real_s": pytest.approx(1.2)}}
    assert scores["duration_rel_error"] == pytest.approx((0.1 / 3.0 + 0.2 / 1.2) / 2)


def test_pairs_differ_in_both_labels_and_sampling_is_seeded():
    cache = synthetic_cache()
    idx = cache.indices("test")
    cls, con = cache.class_labels, cache.content_labels
    every = protocol.make_pairs(cache, idx, None, 0)
    assert len(every) == sum(1 for a in idx for b in idx if cls[a] != cls[b] and con[a] != con[b]) > 0
    assert (cls[every[:, 0]] != cls[every[:, 1]]).all() and (con[every[:, 0]] != con[every[:, 1]]).all()
    one_action = replace(cache, content_labels=np.zeros_like(con))  # e.g. identities doing one task: class only
    assert len(protocol.make_pairs(one_action, idx, None, 0)) == sum(1 for a in idx for b in idx if cls[a] != cls[b])
    some = protocol.make_pairs(cache, idx, 10, 7)
    assert len(some) == 10 and np.array_equal(some, protocol.make_pairs(cache, idx, 10, 7))
    assert {tuple(p) for p in some} <= {tuple(p) for p in every}


def test_a_split_without_a_transfer_pair_is_refused_in_one_line(tmp_path):
    """A test split whose clips share one class (2 of 10 Xia clips, both neutral) has no pair: it was a traceback
    from the duration model's empty input; refused before the model is read or the report folder made."""
    cache = synthetic_cache()
    split = ["test" if s == "test" and c == 0 else "train" for s, c in zip(cache.split, cache.class_labels)]
    write_cache(tmp_path / "one_class_test.h5", replace(cache, split=split))
    with pytest.raises(FormatError, match="no transfer pair in the 'test' split: none of its 3 clips differs"):
        protocol.evaluate(tmp_path / "one_class_test.h5", tmp_path / "never_read.dlord", tmp_path / "report")
    assert not (tmp_path / "report").exists()


# ----------------------------------------------------------------------------------- judges and transfer
@pytest.fixture(scope="module")
def judged(tmp_path_factory):
    cache = synthetic_cache()
    canon = canonical(cache.positions, cache.norm)
    train = cache.indices("train")
    folder = tmp_path_factory.mktemp("judges")
    judges, reused = get_judges(folder, canon[train], cache.content_labels[train], cache.class_labels[train],
                                cache.content_names, cache.class_names, PARENTS, FEET, FAST_JUDGE)
    assert not reused
    idx = cache.indices("test")
    every = np.arange(cache.n_clips)
    nearest = NearestJudge.fit(canon, cache.class_labels, cache.content_labels, every, PARENTS, FEET)
    return cache, canon, judges, protocol.real_reference(cache, idx, canon, judges), folder, nearest


def test_judges_recognise_real_test_clips(judged):
    cache, _, _, real, _, _ = judged
    idx = cache.indices("test")
    assert (real["content_pred"] == cache.content_labels[idx]).mean() == 1.0
    assert (real["class_pred"] == cache.class_labels[idx]).mean() == 1.0
    assert real["content_feat"].shape == (FAST_JUDGE.members, len(idx), 256)  # every member's features


def test_a_judge_is_its_members_mean_probability(judged):
    """Each judge is an ensemble: the verdict is the members' mean probability; the features are every member's."""
    cache, canon, judges, _, _, _ = judged
    for kind in ("conv", "stats"):
        judge = judges[kind]["class"]
        assert len(judge.nets) == FAST_JUDGE.members == 2
        first, second = (dict(net.state_dict()) for net in judge.nets)
        assert not all(torch.equal(first[k], second[k]) for k in first)  # members of other seeds
        clips = canon[:12]
        pred, feat = judge.run(clips)
        rows = judge_input(kind, clips)
        with torch.no_grad():
            probs = [torch.softmax(net(standardized(rows, m, s)), 1) for net, m, s in
                     zip(judge.nets, judge.means, judge.stds)]
            own = [net.features(standardized(rows, m, s)).numpy() for net, m, s in
                   zip(judge.nets, judge.means, judge.stds)]
        assert np.array_equal(pred, (probs[0] + probs[1]).argmax(1).numpy())
        assert feat.shape == (2, len(clips), 256) and np.allclose(feat, np.stack(own))


def test_copy_baselines_score_the_judges_real_accuracy(judged):
    cache, canon, judges, real, _, nearest = judged
    idx = cache.indices("test")
    pairs = protocol.make_pairs(cache, idx, None, 0)
    copy_content = protocol.transfer_scores(canon[pairs[:, 1]], pairs, cache, judges, real, 0.0, nearest)
    copy_style = protocol.transfer_scores(canon[pairs[:, 0]], pairs, cache, judges, real, 0.0, nearest)
    position = {int(i): k for k, i in enumerate(idx)}
    b_correct = [real["content_pred"][position[b]] == cache.content_labels[b] for b in pairs[:, 1]]
    a_correct = [real["class_pred"][position[a]] == cache.class_labels[a] for a in pairs[:, 0]]
    assert copy_content["content_acc"] == pytest.approx(np.mean(b_correct))
    assert copy_style["class_acc"] == pytest.approx(np.mean(a_correct))
    # a copy of B has B's class, never A's; a copy of A has B's content only where the contents agree
    assert copy_content["class_acc"] == 0.0 and copy_content["joint_acc"] == 0.0
    same_content = np.mean(cache.content_labels[pairs[:, 0]] == cache.content_labels[pairs[:, 1]])
    assert copy_style["content_acc"] == pytest.approx(same_content)
    # a copy of B does not move with A at all, a copy of A not with B
    assert copy_content["class_effect"] == 0.0 and copy_content["content_effect"] > 0
    assert copy_style["content_effect"] == 0.0 and copy_style["class_effect"] > 0


def test_an_ideal_transfer_beats_both_copies_and_identical_clips_have_csdf_one(judged):
    cache, canon, judges, real, _, nearest = judged
    idx = cache.indices("test")
    pairs = protocol.make_pairs(cache, idx, None, 0)
    # every target cell has exactly one real test clip: outputting it is a perfect transfer
    target = {(int(cache.class_labels[i]), int(cache.content_labels[i])): i for i in idx}
    ideal = canon[[target[(int(cache.class_labels[a]), int(cache.content_labels[b]))] for a, b in pairs]]
    scores = protocol.transfer_scores(ideal, pairs, cache, judges, real, None, nearest)
    assert scores["content_csdf"] == pytest.approx(1.0, abs=1e-6)
    assert scores["class_csdf"] == pytest.approx(1.0, abs=1e-6)
    assert scores["joint_acc"] == 1.0 and scores["csdf_fallback_pairs"] == 0
    copy = protocol.transfer_scores(canon[pairs[:, 1]], pairs, cache, judges, real, 0.0, nearest)
    assert copy["class_csdf"] < scores["class_csdf"] and copy["joint_acc"] < scores["joint_acc"]


def test_real_target_takes_are_train_takes_of_each_pairs_cell(judged):
    """The FID yardstick of real motion: per pair a train take of (A's class, B's content), -1 where none."""
    cache, canon, judges, real, _, _ = judged
    idx, train = cache.indices("test"), cache.indices("train")
    pairs = protocol.make_pairs(cache, idx, None, 0)
    drop = train[(cache.class_labels[train] == 0) & (cache.content_labels[train] == 1)]
    kept = np.setdiff1d(train, drop)  # one cell without a train take
    takes = protocol.real_target_takes(cache, kept, pairs, 0)
    found = takes >= 0
    assert np.isin(takes[found], kept).all()
    assert np.array_equal(cache.class_labels[takes[found]], cache.class_labels[pairs[found, 0]])
    assert np.array_equal(cache.content_labels[takes[found]], cache.content_labels[pairs[found, 1]])
    no_take = (cache.class_labels[pairs[:, 0]] == 0) & (cache.content_labels[pairs[:, 1]] == 1)
    assert no_take.any() and np.array_equal(~found, no_take)
    fid = protocol.real_target_fid(cache, kept, canon, pairs, judges, real, 0)
    content_feat = judges["conv"]["content"].run(canon[takes[found]])[1]
    assert fid["pairs"] == found.sum()
    members = [metrics.frechet_distance(f, r) for f, r in zip(content_feat, real["content_feat"])]
    assert fid["fid_members"]["content"] == pytest.approx(members) and members[0] != pytest.approx(members[1])
    assert fid["content_fid"] == pytest.approx(np.mean(members))  # the mean over the members' feature spaces
    drawn = protocol.real_target_fid(cache, kept, canon, pairs, judges, real, 0, draws=3)
    assert drawn["content_fid"] == fid["content_fid"] and drawn["draws"]["draws"] == 3  # draw 0 is the headline
    second = protocol.real_target_takes(cache, kept, pairs, 1)  # the next draw: other takes of the same cells
    second_feat = judges["conv"]["content"].run(canon[second[second >= 0]])[1]
    assert drawn["draws"]["content_fid"]["draws"][1] == pytest.approx(
        np.mean([metrics.frechet_distance(f, r) for f, r in zip(second_feat, real["content_feat"])]))
    assert drawn["draws"]["content_fid"]["min"] <= drawn["draws"]["content_fid"]["mean"] <= \
        drawn["draws"]["content_fid"]["max"]


def test_missing_target_cell_falls_back_to_each_judges_label(judged):
    cache, canon, judges, _, _, nearest = judged
    idx = cache.indices("test")
    keep = idx[~((cache.class_labels[idx] == 0) & (cache.content_labels[idx] == 1))]  # drop cell (0, 1)
    real = protocol.real_reference(cache, keep, canon, judges)
    pairs = np.array([[a, b] for a in keep for b in keep
                      if cache.class_labels[a] == 0 and cache.content_labels[b] == 1 and cache.class_labels[b] != 0])
    scores = protocol.transfer_scores(canon[pairs[:, 1]], pairs, cache, judges, real, 0.0, nearest)
    assert scores["csdf_fallback_pairs"] == len(pairs) > 0
    # the content judge's reference is then the real clips of B's content, which include B itself
    assert scores["content_csdf"] > 0.5


def test_nearest_judge_finds_the_other_takes_of_a_cell_whatever_the_body(judged):
    cache, canon, judges, real, _, nearest = judged
    idx = cache.indices("test")
    content, classes = cache.content_labels[idx], cache.class_labels[idx]
    # leave-one-out: each real test clip against the other clips; its cell's two train takes are nearest
    assert [np.array_equal(v, want) for v, want in zip(nearest.judge(canon[idx], content, idx), (content, classes))] \
        == [True, True]
    # on other bodies the verdicts do not change: every clip is put on one body before it is compared
    moved = reproportion(canon[idx], PARENTS, FEET, 0.15, np.random.default_rng(0))
    assert all(np.array_equal(a, b) for a, b in zip(nearest.judge(moved, content, idx),
                                                    nearest.judge(canon[idx], content, idx)))
    assert np.array_equal(nearest.judge(canon[idx[:1]], content[:1], cache.indices("train")[:1])[1], classes[:1])
    pairs = protocol.make_pairs(cache, idx, None, 0)
    copy = protocol.transfer_scores(canon[pairs[:, 1]], pairs, cache, judges, real, 0.0, nearest)
    assert copy["judges"]["nearest"]["class_acc"] == 0.0 and copy["judges"]["nearest"]["content_acc"] == 1.0
    assert set(copy["judges"]) == {"conv", "stats", "nearest"} and copy["agreed"]["class_acc"] == 0.0
    target = {(int(cache.class_labels[i]), int(cache.content_labels[i])): i for i in idx}
    ideal = canon[[target[(int(cache.class_labels[a]), int(cache.content_labels[b]))] for a, b in pairs]]
    scores = protocol.transfer_scores(ideal, pairs, cache, judges, real, None, nearest)
    assert scores["judges"]["nearest"]["joint_acc"] == 1.0
    panel = protocol.real_panel(cache, idx, canon, judges, nearest, real, PARENTS, FEET, 0)
    assert panel["real"]["judges"]["nearest"]["class_acc"] == 1.0
    assert panel["reproportioned"]["judges"]["nearest"] == panel["real"]["judges"]["nearest"]
    assert panel["reproportioned"]["judges"]["conv"]["content_acc"] >= 0.8


def test_agreement_counts_a_pair_only_where_every_judge_says_so():
    want_content, want_class = np.array([0, 1, 2, 0]), np.array([1, 1, 0, 2])
    same = {name: (want_content, want_class) for name in ("a", "b", "c")}
    scores = protocol.panel_scores(same, want_content, want_class)
    assert scores["agreed"] == {"content_acc": 1.0, "class_acc": 1.0, "joint_acc": 1.0}
    assert set(scores["agreement"]["class"]) == {"a~b", "a~c", "b~c"}
    assert all(v == 1.0 for task in scores["agreement"].values() for v in task.values())
    split = dict(same, c=(want_content, np.array([1, 0, 0, 0])))  # c says the target class only on pairs 0 and 2
    scores = protocol.panel_scores(split, want_content, want_class)
    assert scores["judges"]["c"]["class_acc"] == 0.5 and scores["judges"]["a"]["class_acc"] == 1.0
    assert scores["agreed"]["class_acc"] == 0.5 and scores["agreed"]["content_acc"] == 1.0
    assert scores["agreement"]["class"] == {"a~b": 1.0, "a~c": 0.5, "b~c": 0.5}
    assert scores["agreement"]["content"]["a~c"] == 1.0


def test_reproportion_changes_bone_lengths_within_the_spread_and_keeps_directions():
    rng = np.random.default_rng(5)
    cache = synthetic_cache()
    clips = canonical(cache.positions, cache.norm)[:6]
    rigid = on_bodies(clips, PARENTS, FEET, body_lengths(clips, PARENTS))  # the clips at their own median bones
    moved = reproportion(rigid, PARENTS, FEET, 0.15, rng)
    ratio = body_lengths(moved, PARENTS)[:, 1:] / body_lengths(rigid, PARENTS)[:, 1:]
    assert ((ratio > 0.85 ** 2 - 1e-4) & (ratio < 1.15 ** 2 + 1e-4)).all()
    assert ratio.std(axis=1).min() > 0.005  # an independent factor per bone, not one scale
    bones = lambda x: x[..., 1:, :] - x[..., PARENTS[1:], :]
    unit = lambda b: b / np.linalg.norm(b, axis=-1, keepdims=True)
    assert np.allclose(unit(bones(moved)), unit(bones(rigid)), atol=1e-4)
    lengths = np.linalg.norm(bones(moved), axis=-1)  # rigid bodies: every frame on the new lengths
    assert np.allclose(lengths, lengths[:, :1], rtol=1e-4)


def test_classifier_cache_is_reused_only_on_an_exact_match(judged, tmp_path):
    cache, canon, _, _, folder, _ = judged
    train = cache.indices("train")
    args = (canon[train], cache.content_labels[train], cache.class_labels[train], cache.content_names,
            cache.class_names)
    judges, reused = get_judges(folder, *args, PARENTS, FEET, FAST_JUDGE)
    assert reused and set(judges) == {"conv", "stats"} and all(set(j) == {"content", "class"} for j in judges.values())
    key = training_key(*args, FAST_JUDGE, PARENTS, FEET)
    assert load_judges(folder / "classifiers.pt", key) is not None
    shuffled = np.roll(cache.class_labels[train], 1)
    assert training_key(args[0], args[1], shuffled, args[3], args[4], FAST_JUDGE, PARENTS, FEET) != key
    assert training_key(*args, ClassifierConfig(epochs=41), PARENTS, FEET) != key
    assert training_key(*args, replace(FAST_JUDGE, proportions=0.0), PARENTS, FEET) != key
    assert training_key(*args, replace(FAST_JUDGE, members=1), PARENTS, FEET) != key
    assert training_key(*args, FAST_JUDGE, np.array([-1, 0, 0, 2]), FEET) != key

    class Payload:  # a pickled object: refused by weights_only=True, so the judges are retrained
        def __reduce__(self):
            return (print, ("ran",))

    torch.save({"format": "dlord-classifiers", "version": VERSION, "key": key, "evil": Payload()}, tmp_path / "x.pt")
    assert load_judges(tmp_path / "x.pt", key) is None
    # a cache whose stats judge was taken out, or whose weights do not fit its net, is not used
    payload = torch.load(folder / "classifiers.pt", weights_only=True)
    meta = json.loads(payload["meta_json"])
    del meta["judges"]["stats/class"]
    torch.save(dict(payload, meta_json=json.dumps(meta)), tmp_path / "no_stats.pt")
    assert load_judges(tmp_path / "no_stats.pt", key) is None
    bad = {k: (v[:-1] if k == "stats/class/1/head.1.weight" else v) for k, v in payload["tensors"].items()}
    torch.save(dict(payload, tensors=bad), tmp_path / "bad_shape.pt")
    assert load_judges(tmp_path / "bad_shape.pt", key) is None


# --------------------------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A synthetic identity ('rris') cache and a tiny model trained on it for a few epochs."""
    from dlord.models.train import train

    root = tmp_path_factory.mktemp("evaluate")
    cache = synthetic_cache(layout="rris")
    write_cache(root / "c.h5", cache)
    model = train(load_cache(root / "c.h5"), root / "run", preset="quick", epochs={"1": 4, "2a": 3, "2b": 3},
                  model_overrides=TINY, device="cpu")
    return root, model


def test_more_pairs_asked_than_the_split_has_is_said(tiny_run, tmp_path):
    """--pairs 100000 on a small split scores every pair it has; a line on stderr says so (it said nothing)."""
    root, model = tiny_run
    result = CliRunner().invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--report",
                                      str(tmp_path / "r"), "--pairs", "100000", "--json", "-q"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["pairs"] == report["pairs_total"] < 100000
    assert f"--pairs 100000: the test split has {report['pairs_total']} pairs; all {report['pairs']} are scored" \
        in result.stderr


def test_a_long_step_says_where_it_is_on_a_redirected_stderr(tiny_run, tmp_path, monkeypatch):
    """evaluate said nothing between 'judges on real train clips' and the report (minutes of judge training, of
    transfer on every pair): its long steps go through `ui.progress`, a line every PLAIN_EVERY s on a redirected
    stderr (0 here: a line per epoch and per chunk of outputs), none with --quiet; the report is the same."""
    import re

    from dlord.cli import ui
    from dlord.models.evaluate.judges import KINDS, TASKS

    root, model = tiny_run
    monkeypatch.setattr(ui, "PLAIN_EVERY", 0.0)
    said, reports = {}, {}
    for run in ("shown", "quiet"):
        result = CliRunner().invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--report",
                                          str(tmp_path / run), "--pairs", "20", "--json"]
                                    + (["--quiet"] if run == "quiet" else []))
        assert result.exit_code == 0, result.output
        reports[run] = {k: v for k, v in json.loads(result.stdout).items() if k != "seconds"}
        said[run] = [re.match(r"dlord: (judge epochs|transfer outputs): (\d+)/(\d+)(;|$)", line)
                     for line in result.stderr.splitlines()]
    counts = {}
    for line in filter(None, said["shown"]):
        counts.setdefault(line[1], []).append((int(line[2]), int(line[3])))
    epochs = ClassifierConfig().members * len(KINDS) * len(TASKS) * ClassifierConfig().epochs
    assert [done for done, _ in counts["judge epochs"]] == list(range(epochs + 1))
    assert {total for _, total in counts["judge epochs"]} == {epochs}
    outputs = reports["shown"]["pairs"] * reports["shown"]["samples"]  # one per pair and AU draw
    assert counts["transfer outputs"][0] == (0, outputs) and counts["transfer outputs"][-1] == (outputs, outputs)
    assert not any(said["quiet"]) and reports["shown"] == reports["quiet"]


def test_evaluate_writes_the_documented_report(tiny_run):
    root, model = tiny_run
    report_dir = root / "report"
    runner = CliRunner()
    args = ["evaluate", str(root / "c.h5"), "--model", str(model), "--report", str(report_dir), "--pairs", "8",
            "--compare", str(model), "--compare", f"again={model}", "--json", "-q"]
    result = runner.invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    saved = json.loads((report_dir / "report.json").read_text())
    assert saved["transfer"] == report["transfer"]
    assert set(report["reconstruction"]) >= {"mpjpe", "bone_var_ratio"}
    assert set(report["disentanglement"]) >= {"class_ratio", "content_ratio", "leak_class_to_content",
                                              "leak_content_to_class", "chance_class", "chance_content"}
    assert set(report["classifiers"]) >= {"content_real_acc", "class_real_acc"}
    assert set(report["transfer"]) == {"dlord", "copy_content", "copy_style", "compare", "again"}
    assert report["compare_models"] == {"compare": str(model), "again": str(model)}
    for scores in report["transfer"].values():
        assert set(scores) >= {"content_acc", "class_acc", "content_csdf", "class_csdf", "content_fid",
                               "class_fid", "diversity", "joint_acc"}
        assert set(scores["judges"]) == {"conv", "stats", "nearest"} and set(scores["agreed"]) == {
            "content_acc", "class_acc", "joint_acc"} and set(scores["agreement"]["class"]) == {
            "conv~stats", "conv~nearest", "stats~nearest"}
        assert scores["judges"]["conv"]["class_acc"] == scores["class_acc"]  # the conv judges are the headline's
        for task in ("content", "class"):  # each FID is the mean over the judge members' feature spaces
            members = scores["fid_members"][task]
            assert len(members) == ClassifierConfig().members and scores[f"{task}_fid"] == pytest.approx(np.mean(members))
    for method in ("dlord", "compare", "again"):  # every generated method on each of its 4 AU draws
        draws = report["transfer"][method]["au_draws"]
        assert draws["draws"] == report["samples"] == 4
        for key in ("content_acc", "class_acc", "joint_acc", "content_fid", "class_fid"):
            values = draws[key]["draws"]
            assert values[0] == report["transfer"][method][key]  # draw 0 is the headline
            assert draws[key]["min"] == min(values) <= draws[key]["mean"] <= max(values) == draws[key]["max"]
        assert len(set(draws["content_fid"]["draws"])) > 1  # the draws decode other AU codes
    assert report["transfer"]["again"]["au_draws"] == report["transfer"]["dlord"]["au_draws"]  # same model, seed
    assert "au_draws" not in report["transfer"]["copy_content"]  # a copy has no AU code
    assert "### Over the AU draws" in (report_dir / "report.md").read_text()
    assert report["real_target_fid"]["pairs"] > 0 and report["real_target_fid"]["content_fid"] >= 0
    assert "A real take of the target cell" in (report_dir / "report.md").read_text()
    assert "- Content FID in each member's feature space: dlord " in (report_dir / "report.md").read_text()
    for clips in ("real", "reproportioned"):  # every judge on the real test clips, and on other bodies
        assert set(report["classifiers"][clips]["judges"]) == {"conv", "stats", "nearest"}
    assert report["classifiers"]["real"]["judges"]["conv"]["class_acc"] == report["classifiers"]["class_real_acc"]
    assert report["classifiers"]["augmented"] is True and report["classifiers"]["proportions"] == 0.15
    assert report["pairs"] == 8 and report["seed"] == 0 and report["model"] == str(model)
    # the same model as --compare, on the same pairs and seeds: the same numbers
    assert report["transfer"]["compare"] == report["transfer"]["dlord"] == report["transfer"]["again"]
    assert report["transfer"]["dlord"]["diversity"] > 0 and report["transfer"]["copy_content"]["diversity"] == 0
    assert report["diversity_reference"]["cells"] == N_CLASS * N_CONTENT
    assert report["disentanglement"]["chance_class"] == pytest.approx(1 / N_CLASS)
    assert 0.0 <= report["disentanglement"]["class_encoder_acc"] <= 1.0
    body = report["retargeting"]  # rris: class = identity; compared models get a row each
    assert body["methods"] == [
        "dlord, AU of B, decode", "dlord, AU of B, decode, generator's bones",
        "dlord, AU of B, decode, --skeleton style",
        "dlord, AU of B, residual", "dlord, AU of B, residual, --skeleton style",
        "dlord, AU sampled (as stylize --au sample)", "classical retargeting",
        *[f"{name}, AU of B, {row}" for name in ("compare", "again")
          for row in ("decode", "decode, generator's bones", "residual")], "copy_content"]
    assert body["compare, AU of B, decode"] == body["dlord, AU of B, decode"] != body["dlord, AU of B, residual"]
    assert body["again, AU of B, residual"] == body["dlord, AU of B, residual"]
    assert body["dlord, AU of B, decode"] != body["dlord, AU sampled (as stylize --au sample)"]
    for png in ("class_codes.png", "content_codes.png", "transfer.png", "gait.png"):  # rris: class = identity
        assert (report_dir / png).read_bytes()[:4] == b"\x89PNG"
    assert "| dlord |" in (report_dir / "report.md").read_text()
    quality = report["quality"]
    assert set(quality) == {"real", "dlord", "copy_content", "copy_style", "compare", "again"}
    assert quality["compare"] == quality["dlord"] and quality["real"]["accel_ratio"] is None
    for method, scores in quality.items():
        keys = ["bone_cv_mean", "bone_cv_max", "bones_rigid_frac", "accel"] + \
            ([] if method == "real" else ["accel_ratio", "duration_rel_error"])
        assert all(np.isfinite(scores[k]) for k in keys), (method, scores)
        if method != "real":
            assert set(scores["duration"]) == set(report["class_names"])
    # every synthetic clip lasts as long as the others: copying either clip gets the duration exactly
    assert quality["copy_content"]["duration_rel_error"] == 0.0 == quality["copy_style"]["duration_rel_error"]
    assert quality["copy_content"]["bones_rigid_frac"] == quality["copy_style"]["bones_rigid_frac"]
    markdown = (report_dir / "report.md").read_text()
    assert "## Motion quality" in markdown and "### Duration per style (seconds)" in markdown
    assert "## Every judge" in markdown and "| real test clips, re-proportioned |" in markdown
    # a second run reuses the judges; the headline table goes to stdout without --json
    again = runner.invoke(cli, args[:-2] + ["-q"], catch_exceptions=False)
    assert again.exit_code == 0 and "| copy_style |" in again.output
    assert json.loads((report_dir / "report.json").read_text())["classifiers"]["reused"] is True


def test_generation_is_stylizes_path(tiny_run):
    from dlord.models.engine import Clip
    from dlord.models.stylizer import Placement, Stylizer, seconds_of

    root, model = tiny_run
    cache = load_cache(root / "c.h5")
    canon = canonical(cache.positions, cache.norm)
    mut = ModelUnderTest.load(model, cache)
    codes = mut.encode(canon)
    pairs = np.array([[0, 20], [26, 5]])
    draw = 2  # the third of each pair's 3 AU samples (draw 0 is evaluate's headline; every draw is scored)
    outputs, _ = protocol.generate(mut, codes, pairs, 3, seed=11, canon=canon, seconds=metrics.clip_seconds(cache),
                                   draw=draw)
    for p, (a, b) in enumerate(pairs):
        clip = lambda i: Clip(Motion(canon[i], list(cache.joint_names), cache.parents, 30.0, cache.units, "z"),
                              mut.to_model(canon[i]), clip_transform(cache, i), 1.0, list(cache.joint_names),
                              body_lengths(canon[i], body_parents(mut.engine)))
        stylizer = Stylizer(mut.engine)  # as `dlord stylize` runs it: --smooth auto, --skeleton auto
        # a style model keeps the content clip's body, an identity model (this cache's) takes the style clip's
        assert stylizer.skeleton == ("style" if cache.layout in ("mhad", "rris") else "content")
        job_codes, own = stylizer.encode_jobs([([clip(a)], None, clip(b))])
        assert stylizer.transfer == ("residual" if cache.layout in ("mhad", "rris") else "decode")  # --transfer auto
        sources = (np.repeat(clip(b).normalized[None], 3, 0), own.repeat(3))
        timings = stylizer.timings([Placement.of(clip(b))], job_codes.class_, job_codes.content, own.class_)
        assert stylizer.sigma_seconds is not None  # the smoothing is a width in time: each output's own frames
        expected = mut.to_canonical(stylizer.generate(stylizer.with_au(job_codes, "sample", 3, seed=11 + p),
                                                      sources=sources, seconds=seconds_of(timings * 3))[draw])
        body = stylizer.body(job_codes.class_[0], cache.units, [clip(a)], clip(b))
        source = a if stylizer.skeleton == "style" else b
        assert np.allclose(body, body_lengths(canon[source], body_parents(mut.engine)), rtol=1e-4)
        shaped = stylizer.shape(expected, body)
        shaped -= shaped[:1, 0]  # canonical clips start with the root (joint 0 here) at the origin
        assert np.allclose(mut.to_model(outputs[p]), mut.to_model(shaped), atol=1e-5)


def test_outputs_take_the_au_code_stylize_would(tiny_run, tmp_path):
    root, model = tiny_run
    cache = load_cache(root / "c.h5")
    canon = canonical(cache.positions, cache.norm)
    mut = ModelUnderTest.load(model, cache)
    codes = mut.encode(canon)
    pairs, seconds = np.array([[0, 20], [26, 5]]), metrics.clip_seconds(cache)
    run = lambda au, draw=0: protocol.generate(mut, codes, pairs, 3, seed=11, canon=canon, seconds=seconds,
                                               draw=draw, au=au)
    own, own_2, zero, sampled = run("content"), run("content", 2), run("zero"), run("sample")
    assert np.array_equal(own[0], own_2[0]) and own[1] == 0.0  # B's own code: every draw alike, no spread
    assert not np.allclose(own[0], zero[0]) and not np.allclose(own[0], sampled[0]) and sampled[1] > 0
    by_hand = mut.decode(codes.class_[pairs[:, 0]], codes.content[pairs[:, 1]], codes.au[pairs[:, 1]],
                         mut.bodies_for(canon, pairs), (canon[pairs[:, 1]], codes[pairs[:, 1]]),
                         mut.output_seconds(codes, pairs, seconds))
    assert np.allclose(own[0], by_hand, atol=1e-6)
    result = CliRunner().invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--report",
                                      str(tmp_path / "r"), "--pairs", "4", "--au", "zero", "--json", "-q"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["au"] == "zero" and report["transfer"]["dlord"]["au_draws"]["draws"] == 1
    assert report["transfer"]["dlord"]["diversity"] == 0.0


def test_bad_inputs_are_one_line_errors(tiny_run, tmp_path, monkeypatch):
    root, model = tiny_run
    monkeypatch.chdir(tmp_path)  # the default --report folder, 'report', is made here if at all
    runner = CliRunner()
    result = runner.invoke(cli, ["evaluate", str(tmp_path / "none.h5"), "--model", str(model)])
    assert result.exit_code == 1 and "no such cache file" in result.output
    result = runner.invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--pairs", "zero"])
    assert result.exit_code == 1 and "--pairs" in result.output
    result = runner.invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--split", "val"])
    assert result.exit_code == 1 and "no clips in the 'val' split" in result.output
    assert "Traceback" not in result.output
    result = runner.invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--compare", f"a={model}",
                                 "--compare", f"a={model}"])
    assert result.exit_code == 1 and "the name 'a' is given twice" in result.output
    result = runner.invoke(cli, ["evaluate", str(root / "c.h5"), "--model", str(model), "--report",
                                 str(tmp_path / "r"), "--compare", f"copy_style={model}"])
    assert result.exit_code == 1 and "'copy_style' is taken" in result.output
    assert not (tmp_path / "report").exists() and not (tmp_path / "r").exists()  # refused before any folder is made


XIA_NAMES = {"neutral_jump.bvh": "neutral_16_000.bvh", "proud_walk.bvh": "proud_01_000.bvh",
             "old_kick.bvh": "old_22_000.bvh", "childlike_run.bvh": "childlike_13_000.bvh"}


def test_default_model_on_bundled_xia_clips(fixtures, tmp_path):
    """The built-in model on the 7 distinct Xia clips in the repo (angry_punch.bvh is angry_18_000.bvh), within a
    minute. One clip per cell leaves a single test clip, so the pairs come from the train split. The probes need two
    clips of a label, and LDA more training clips than labels (run and punch have two clips each: 2 folds of one clip
    a label), so they report 'not measured' instead of a number (it was sklearn's ValueError), and say so."""
    from conftest import ROOT
    from dlord.models.engine import DEFAULT_MODEL

    if not DEFAULT_MODEL.exists():
        pytest.skip(f"the built-in model {DEFAULT_MODEL} is not built (examples/train_default_model.sh)")
    data = tmp_path / "xia"
    data.mkdir()
    for example, xia_name in XIA_NAMES.items():
        shutil.copy(ROOT / "examples" / "data" / example, data / xia_name)
    for name in ("angry_18_000.bvh", "neutral_18_000.bvh", "neutral_13_000.bvh"):
        shutil.copy(fixtures / "bvh" / name, data / name)
    runner = CliRunner()
    result = runner.invoke(cli, ["preprocess", str(data), "-o", str(tmp_path / "xia.h5"), "--layout", "xia",
                                 "--body", "canonical", "--workers", "1", "--quiet"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    result = runner.invoke(cli, ["evaluate", str(tmp_path / "xia.h5"), "--split", "train", "--pairs", "8",
                                 "--report", str(tmp_path / "rep"), "--json", "-q"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["pairs"] == 8 and report["model"] == str(DEFAULT_MODEL)
    # the model was trained on these clips (they are in the Xia subset): in leg lengths, mostly the drift of the
    # integrated root velocity (docs/RESULTS.md), against the clips read onto the model's body (0.67; the model
    # trained on each rig's own body read so: 0.95)
    assert report["units"] == "leg" and 0 < report["reconstruction"]["mpjpe"] < 1.0
    assert report["transfer"]["copy_content"]["class_acc"] == 0.0
    probes = report["disentanglement"]
    assert probes["leak_class_to_content"] is None and probes["content_to_content"] is None
    not_fitted = f"{metrics.NOT_MEASURED}: 2-fold stratified CV trains on 2 clips for 2 labels"
    assert probes["probes"]["content_to_content"].startswith(not_fitted)
    assert f"warning: {tmp_path / 'xia.h5'}: the content_to_content probe is {not_fitted}" in result.stderr
    assert "| content codes -> content labels | not measured |" in (tmp_path / "rep" / "report.md").read_text()
    assert (tmp_path / "rep" / "transfer.png").exists() and not (tmp_path / "rep" / "gait.png").exists()
