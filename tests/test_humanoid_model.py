"""Models of the canonical humanoid body: several datasets in one cache, any rig in, the content rig out."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats import read
from dlord.formats.body.humanoid import CANONICAL_NAMES, TOE_AHEAD, fill_missing
from dlord.formats.datasets.cache import load_cache

XIA = ("angry_18_000.bvh", "neutral_18_000.bvh")
BANDAI = ("dataset-2_raise-up-both-hands_active_001.bvh", "dataset-2_raise-up-left-hand_active_003.bvh")


def _run(args, **kw):
    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False, **kw)
    return result


@pytest.fixture(scope="module")
def humanoid(tmp_path_factory, request):
    """A mixed Xia + Bandai-Namco canonical cache and a few-epoch model of it."""
    from tests.conftest import FIXTURES

    root = tmp_path_factory.mktemp("humanoid")
    for folder, names in (("xia", XIA), ("bandai", BANDAI)):
        (root / folder).mkdir()
        for name in names:
            shutil.copy(FIXTURES / "bvh" / name, root / folder / name)
    result = _run(["preprocess", root / "xia", root / "bandai", "-o", root / "h.h5", "--workers", "1", "--quiet",
                   "--json"])
    assert result.exit_code == 0, result.output
    result = _run(["train", root / "h.h5", "-o", root / "run", "--preset", "quick", "--epochs", "1=25,2a=10,2b=10",
                   "--device", "cpu", "--quiet"])
    assert result.exit_code == 0, result.output
    return root, root / "run" / "model.dlord"


def test_several_datasets_make_one_canonical_cache(humanoid):
    root, _ = humanoid
    cache = load_cache(root / "h.h5")
    assert cache.layout == "mixed" and cache.units == "leg" and cache.up_axis == "z"
    assert list(cache.joint_names) == list(CANONICAL_NAMES) and cache.norm["body"] == "canonical"
    # one style vocabulary: Xia's "neutral" is Bandai-Namco's "normal"
    assert sorted(cache.class_names) == ["active", "angry", "normal"]
    assert 0.6 < cache.norm["metres_per_unit"] < 1.1  # the median training clip's leg, in metres
    # rigid within each clip although the bodies differ between clips: limbs are bones of the skeleton loss
    bones = {(CANONICAL_NAMES[a], CANONICAL_NAMES[b]) for a, b in cache.bones}
    assert {("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_elbow", "right_wrist")} <= bones


def test_a_canonical_cache_holds_every_clip_on_one_body(humanoid):
    """The Xia (CMU rig) and Bandai-Namco clips are read onto the cache's body (`norm["body_shape"]`, the median of
    its train clips' shapes), the body every rig's input is read onto in use: a model of the cache does not learn
    two rigs' proportions and torso joints as two styles, nor their feet's pitch (Xia's ~12 degrees, Bandai-Namco's
    ~40) as two styles' feet."""
    from dlord.formats.body.humanoid import PITCH, SHAPE_SIZE, body_shape, canonical_body
    from dlord.models.evaluate.model import canonical

    root, _ = humanoid
    cache = load_cache(root / "h.h5")
    own = [canonical_body(read(root / cache.sources[i]))[1].body_shape[PITCH] for i in cache.indices("train")]
    assert cache.norm["body_shape"][PITCH] == pytest.approx(np.median(own), abs=1e-6) and np.ptp(own) > 0.3
    shapes = body_shape(canonical(cache.positions, cache.norm).reshape(-1, len(CANONICAL_NAMES), 3),
                        lengths=[cache.positions.shape[1]] * len(cache.positions))
    target = np.asarray(cache.norm["body_shape"])
    assert target.shape == (SHAPE_SIZE,)
    np.testing.assert_allclose(shapes, np.broadcast_to(target, shapes.shape), atol=2e-3)  # (resampled to 256 frames)


def test_fill_missing_puts_optional_joints_on_the_body():
    p = np.zeros((2, len(CANONICAL_NAMES), 3), np.float32)
    at = CANONICAL_NAMES.index
    p[:, at("chest")] = [0, 0, 0.5]
    p[:, at("head")] = [0, 0, 0.9]
    p[:, at("left_hip")], p[:, at("right_hip")] = [0, 0.1, 0], [0, -0.1, 0]
    p[:, at("left_ankle")], p[:, at("right_ankle")] = [0, 0.1, -0.9], [0, -0.1, -0.9]
    for joint in ("spine", "neck", "left_toe", "right_toe"):
        p[:, at(joint)] = np.nan
    filled = fill_missing(p)
    assert np.isfinite(filled).all()
    assert np.allclose(filled[0, at("spine")], [0, 0, 0.25]) and np.allclose(filled[0, at("neck")], [0, 0, 0.7])
    assert filled[0, at("left_toe"), 0] == pytest.approx(TOE_AHEAD)  # ahead of the ankle: faces +x (left = +y)


def test_a_rig_without_toes_stands_on_the_floor_its_feet_would():
    """A real take read as a rig without toe joints (MotionBuilder's mocapbank rig has none): the ankles stand
    over the floor as a foot's ankle does and the guessed toes reach the floor, so the body is where the same take
    with its real toes puts it (standing the ankles on the floor sank every joint by ~0.09 leg lengths and laid the
    guessed feet flat at ankle height)."""
    from dataclasses import replace

    from tests.conftest import FIXTURES
    from dlord.formats.body.humanoid import canonical_body, map_joints

    motion = read(FIXTURES / "bvh" / "dataset-2_raise-up-both-hands_active_001.bvh")
    mapping = map_joints(motion)
    toeless = replace(mapping, indices={c: i for c, i in mapping.indices.items() if not c.endswith("_toe")})
    real, _ = canonical_body(motion, mapping)
    guessed, _ = canonical_body(motion, toeless)
    at = CANONICAL_NAMES.index
    body = [at(n) for n in CANONICAL_NAMES if not n.endswith("_toe")]
    assert np.abs(guessed.positions[:, body] - real.positions[:, body]).max() < 0.02
    toes = [at("left_toe"), at("right_toe")]
    assert abs(float(guessed.positions[:, toes, 2].min())) < 0.02
    assert np.linalg.norm(guessed.positions[:, toes] - real.positions[:, toes], axis=-1).mean() < 0.03


def test_any_rig_keeps_its_hierarchy(humanoid, tmp_path):
    """Content clips of other rigs (LAFAN1, pybvh, a 55-joint MotionBuilder rig, CMU) map without a joint map;
    the written BVH has the content file's joints, order, offsets and channels."""
    from tests.conftest import FIXTURES

    _, model = humanoid
    style = FIXTURES / "bvh" / XIA[0]
    for rig in sorted((FIXTURES / "rigs").glob("*.bvh")):
        out = tmp_path / f"{rig.stem}_out.bvh"
        result = _run(["stylize", "--model", model, "--style", style, "--content", rig, "-o", out, "--json"])
        assert result.exit_code == 0, (rig.name, result.output)
        info = json.loads(result.stdout)[0]
        assert info["skeleton"] == "content" and "style model keeps the content clip's rig" in info["skeleton_why"]
        source, written = read(rig), read(out)
        assert written.skeleton.names == source.skeleton.names
        assert written.skeleton.channels == source.skeleton.channels
        assert np.allclose(written.skeleton.offsets, source.skeleton.offsets, atol=1e-4)


def test_unmapped_joints_keep_the_content_rotations(humanoid, tmp_path):
    from tests.conftest import FIXTURES

    _, model = humanoid
    rig = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"  # 55 joints: fingers outside the canonical body
    out = tmp_path / "o.bvh"
    assert _run(["stylize", "--model", model, "--style", FIXTURES / "bvh" / XIA[0], "--content", rig, "-o", out,
                 "--duration", "content"]).exit_code == 0
    source, written = read(rig), read(out)
    finger = next(i for i, n in enumerate(source.joint_names) if "index" in n.lower() and "2" in n)
    assert np.allclose(written.rotations[:, finger], source.rotations[:, finger], atol=1e-3)


def test_style_by_name_and_mixed_with_a_file(humanoid, tmp_path):
    from tests.conftest import FIXTURES

    _, model = humanoid
    content = FIXTURES / "bvh" / BANDAI[0]
    named = tmp_path / "named.bvh"
    assert _run(["stylize", "--model", model, "--style", "angry", "--content", content, "-o", named,
                 "--au", "zero"]).exit_code == 0
    from_file = tmp_path / "file.bvh"
    assert _run(["stylize", "--model", model, "--style", FIXTURES / "bvh" / XIA[0], "--content", content,
                 "-o", from_file, "--au", "zero"]).exit_code == 0
    mixed = tmp_path / "mixed.bvh"
    result = _run(["stylize", "--model", model, "--style", "normal", "--style", FIXTURES / "bvh" / XIA[0],
                   "--weights", "0.7,0.3", "--content", content, "-o", mixed, "--au", "zero"])
    assert result.exit_code == 0, result.output
    a, b, m = (read(p).positions for p in (named, from_file, mixed))
    assert a.shape[1] == b.shape[1] and not np.allclose(m[:min(len(m), len(a))], a[:min(len(m), len(a))])
    result = _run(["stylize", "--model", model, "--style", "grumpy", "--content", content, "-o", tmp_path / "x.bvh"])
    assert result.exit_code == 1 and "not a style of the model" in result.output and "angry" in result.output
    assert not (tmp_path / "x.bvh").exists()


def test_position_outputs_carry_the_content_rigs_joints(humanoid, tmp_path):
    from tests.conftest import FIXTURES

    _, model = humanoid
    rig = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"
    out = tmp_path / "o.csv"
    assert _run(["stylize", "--model", model, "--style", "angry", "--content", rig, "-o", out]).exit_code == 0
    assert read(out).joint_names == read(rig).joint_names


def test_joint_map_names_the_joints_of_an_unknown_rig(humanoid, tmp_path):
    """A joint map written for another rig does not stop a rig that maps by itself (one --joint-map serves a
    batch of rigs); `dlord info` with it names the joint it could not find."""
    from tests.conftest import FIXTURES

    _, model = humanoid
    bad = tmp_path / "bad.csv"
    bad.write_text("left_knee,NoSuchKnee\n")
    rig = FIXTURES / "rigs" / "pybvh_test1.bvh"
    result = _run(["stylize", "--model", model, "--style", "angry", "--content", rig, "-o", tmp_path / "o.bvh",
                   "--joint-map", bad])
    assert result.exit_code == 0  # the map names joints of another rig: this one maps without it
    result = _run(["info", rig, "--joint-map", bad])
    assert result.exit_code == 1 and "NoSuchKnee" in result.output and "Traceback" not in result.output
    typo = tmp_path / "typo.csv"  # this rig's map (its chest is right) with one name wrong: not dropped in silence
    typo.write_text("chest,Spine2\nleft_knee,NoSuchKnee\n")
    result = _run(["stylize", "--model", model, "--style", "angry", "--content", rig, "-o", tmp_path / "t.bvh",
                   "--joint-map", typo])
    assert result.exit_code == 1 and "typo.csv: joint map names 'NoSuchKnee'" in result.output
    assert not (tmp_path / "t.bvh").exists()


def test_label_samples_are_in_metres(humanoid, tmp_path):
    _, model = humanoid
    result = _run(["sample", "--model", model, "--class", "angry", "--content", "raise-up-both-hands", "-n", "1",
                   "-o", tmp_path, "--format", "csv", "--json"])
    assert result.exit_code == 0, result.output
    motion = read(json.loads(result.output)[0]["path"])
    height = np.ptp(motion.positions[0, :, 2])
    assert motion.units == "m" and 0.8 < height < 2.2  # a person (of a few-epoch model) in metres, Z-up


def test_a_rigs_torso_puts_pelvis_chest_and_neck_where_that_rig_has_them():
    """keep_sizes (an identity model's reading, a person's body being its class): a clip's own shape gives the clip
    back but for its pelvis, chest and neck at their median places; another rig's moves those three only (the Xia
    rig's placeholder spine stays on its pelvis)."""
    from dlord.formats.body.humanoid import OFFSETS, body_shape, onto_body, to_canonical
    from tests.conftest import FIXTURES

    xia, _ = to_canonical(read(FIXTURES / "bvh" / XIA[0]))
    bandai, _ = to_canonical(read(FIXTURES / "bvh" / BANDAI[0]))
    xia = xia.positions
    placed = [CANONICAL_NAMES.index(n) for n in ("pelvis", "chest", "neck")]
    own = onto_body(xia, body_shape(xia), keep_sizes=True)
    moved = np.linalg.norm(own - xia, axis=-1)
    assert np.delete(moved, placed, axis=1).max() == 0 and moved[:, placed].mean() < 0.03  # leg lengths: their
    # sway about their median places
    other = onto_body(xia, body_shape(bandai.positions), keep_sizes=True)
    changed = np.linalg.norm(other - xia, axis=-1).mean(0)
    assert (changed[placed[:2]] > 0.02).all() and np.delete(changed, placed).max() == 0
    np.testing.assert_allclose(body_shape(other)[OFFSETS], body_shape(bandai.positions)[OFFSETS], atol=1e-6)
    kept = np.r_[:OFFSETS.start, OFFSETS.stop:len(body_shape(xia))]  # the lengths and the feet's pitch
    np.testing.assert_allclose(body_shape(other)[kept], body_shape(xia)[kept], atol=1e-6)


def test_an_output_placed_on_a_rig_reads_back_as_it_was_generated():
    """Placing a clip onto a rig's body and reading it back onto the training body is the reading of the clip
    itself, for every rig: an output written on a user's rig is judged (and read again) as the model made it. The
    two steps were different before (a torso fit, then every bone at the rig's length, walked from the moved pelvis
    and chest): real clips' arms came back 0.048 leg lengths off on the Mixamo and CMU rigs, the style of outputs
    on the CMU rig fell from 0.81 to 0.56 (1D-conv judge)."""
    from dlord.formats.body.humanoid import body_shape, canonical_body, onto_body
    from tests.conftest import FIXTURES

    training = body_shape(canonical_body(read(FIXTURES / "bvh" / BANDAI[1]))[0].positions)
    clips = [canonical_body(read(FIXTURES / "bvh" / name))[0].positions for name in (XIA[0], BANDAI[0])]
    for rig in sorted((FIXTURES / "rigs").glob("*.bvh")):
        shape = canonical_body(read(rig))[1].body_shape
        for clip in clips:
            on_rig = onto_body(clip, shape)
            told = np.isfinite(shape)  # (a rig without toes tells no pitch: mocapbank's)
            np.testing.assert_allclose(body_shape(on_rig)[told], shape[told], atol=1e-5)
            back, direct = onto_body(on_rig, training), onto_body(clip, training)
            assert np.abs(back - direct).max() < 1e-4, rig.name  # leg lengths
def test_skeleton_style_from_markers_puts_that_body_on_the_content_rig(humanoid, tmp_path):
    """`--skeleton style` with a style person of markers (an MHAD CSV): the BVH keeps the content rig's HIERARCHY
    and takes that person's bone lengths (was: refused, 'needs a BVH style clip')."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit
    from tests.conftest import FIXTURES

    _, model = humanoid
    style, content = FIXTURES / "markers" / "skl_s01_a01_r01_pos_head150.csv", FIXTURES / "bvh" / BANDAI[1]
    out = tmp_path / "on_the_person.bvh"
    result = _run(["stylize", "--model", model, "--style", style, "--content", content, "--skeleton", "style",
                   "-o", out, "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)[0]["ik_error_mean_cm"] < 2

    def bones(path):
        motion = read(path)
        at, p = map_joints(motion).indices, motion.positions * metres_per_unit(motion.units)
        return np.array([np.median(np.linalg.norm(p[:, at[a]] - p[:, at[b]], axis=-1)) for a, b in (
            ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_shoulder", "right_elbow"))])

    written, person, rig = bones(out), bones(style), bones(content)
    np.testing.assert_allclose(written, person, rtol=0.02)
    assert np.abs(rig / person - 1).max() > 0.04  # the content actor's body differs
    assert read(out).joint_names == read(content).joint_names


def test_the_content_body_of_a_cmu_rig_clip_has_every_bone():
    """A style model writes onto the content clip's body (--skeleton auto = content): bone lengths of the clip's
    canonical joints. The CMU rig's LowerBack (on its Hips) and Neck (on Spine1) mapped as spine and neck gave bones of
    no length, and the output's chest, neck and head went along the half-bones above them (0.18 leg lengths off,
    style read by the stats judge 0.17 of the time instead of 0.86)."""
    from dlord.formats.body.humanoid import COLLAPSED
    from dlord.models.engine import Engine
    from dlord.models.output import body_of
    from tests.conftest import FIXTURES

    engine = Engine.load(None)
    clip = engine.prepare(read(FIXTURES / "rigs" / "fairmotion_pfnn_hierarchy.bvh"))
    lengths = body_of(engine, clip, clip.motion.units) / clip.frame.leg_length
    assert engine.canonical and (lengths[1:] > 50 * COLLAPSED).all(), lengths.round(3)


def test_a_gap_stays_in_its_frames_on_another_body():
    """A marker file's gap (NaN) is NaN in its frames only: the body's medians skip it (one missing wrist sample
    once made every frame NaN); a clip of no frames comes back as it is."""
    from dlord.formats.body.humanoid import body_shape, canonical_body, onto_body
    from tests.conftest import FIXTURES

    clip = canonical_body(read(FIXTURES / "bvh" / XIA[0]))[0].positions
    shape = canonical_body(read(FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"))[1].body_shape
    gap = clip.copy()
    gap[5, CANONICAL_NAMES.index("left_wrist")] = np.nan
    moved = onto_body(gap, shape)
    assert np.flatnonzero(np.isnan(moved).any(axis=(1, 2))).tolist() == [5]
    assert np.isfinite(body_shape(gap)).all()
    assert onto_body(clip[:0], shape).shape == (0, 19, 3)


def test_a_cache_of_several_datasets_records_where_each_clip_came_from(humanoid, tmp_path):
    """`clips/dataset` holds each clip's SRC folder; a cache of one dataset writes none (and reads back [])."""
    from dataclasses import replace

    from dlord.formats.datasets.cache import write_cache

    root, _ = humanoid
    cache = load_cache(root / "h.h5")
    assert [d for d in cache.datasets] == [str(root / ("xia" if "xia" in s else "bandai")) for s in cache.sources]
    write_cache(tmp_path / "one.h5", replace(cache, datasets=[]))
    assert load_cache(tmp_path / "one.h5").datasets == []


def test_each_dataset_has_a_class_code_part_of_its_own(humanoid):
    """Training: a clip's class code is its class's row plus its dataset's, and a cross-construction partner
    shares both (its class code is the clip's own); a cache of one dataset trains as before, without them."""
    from dataclasses import replace

    import torch

    from dlord.models.config import preset
    from dlord.models.data import training_data
    from dlord.models.networks import DLordModel

    root, _ = humanoid
    cache = load_cache(root / "h.h5")
    n = cache.n_clips
    same_class = replace(cache, class_labels=np.zeros(n, np.int64), content_labels=np.array([0, 1, 0, 1]),
                         split=["train"] * n, datasets=["a", "a", "b", "b"])
    assert training_data(same_class).n_domains == 1  # not asked for: one dataset, as before
    data = training_data(same_class, by_dataset=True)
    assert data.domain_names == ["a", "b"] and data.domain_labels.tolist() == [0, 0, 1, 1]
    assert [p.tolist() for p in data.partners] == [[1], [0], [3], [2]]
    assert [p.tolist() for p in training_data(replace(same_class, datasets=[]), by_dataset=True).partners] == [[1, 3], [0, 2],
                                                                                              [1, 3], [0, 2]]
    cfg = preset("quick")[0]
    model = DLordModel(cfg, 19, 3, 4, n, n_domains=2)
    tables = model.tables
    with torch.no_grad():
        tables.domain_codes.normal_()
    code = tables.class_code(torch.tensor([2, 2]), torch.tensor([0, 1]))
    torch.testing.assert_close(code, tables.class_codes[[2, 2]] + tables.domain_codes[[0, 1]])
    assert not torch.equal(code[0], code[1])
    expected = tables.class_codes.detach() + tables.domain_codes.detach()[[1, 0, 1]]
    tables.fold_domains(torch.tensor([1, 0, 1]))
    torch.testing.assert_close(tables.class_codes.detach(), expected)
    assert tables.domain_codes is None and not any("domain" in k for k in model.state_dict())
    assert DLordModel(cfg, 19, 3, 4, n).tables.domain_codes is None


def test_a_shared_content_name_gets_a_row_per_dataset_and_its_home_row_in_the_table():
    """`rows_by_dataset`: a name keeps its row in the dataset with most of its clips (the first by name on a tie);
    each further dataset's clips of it get a row of their own after the names."""
    from dlord.models.data import rows_by_dataset

    rows, names = rows_by_dataset(np.array([0, 0, 0, 1, 1, 0]), ["b", "b", "a", "a", "c", "c"], 3)
    assert rows.tolist() == [0, 0, 3, 1, 5, 4]  # name 0: home b (2 clips); name 1: a and c tie, home a
    assert names.tolist() == [0, 1, 2, 0, 0, 1]
    rows, names = rows_by_dataset(np.array([2, 1]), ["a", "b"], 3)  # no name shared: the labels as they were
    assert rows.tolist() == [2, 1] and names.tolist() == [0, 1, 2]


def test_a_model_with_dataset_contents_reads_as_the_caches_vocabulary(humanoid, tmp_path):
    """`train --dataset-contents`: training sees one content row per (dataset, name); the bundle keeps each name's
    home row, the cache's names and labels, and says which dataset each kept row came from."""
    from dataclasses import replace

    import torch

    from dlord.models.bundle import load_bundle
    from dlord.models.train import fit, write_bundle

    root, _ = humanoid
    cache = load_cache(root / "h.h5")
    n = cache.n_clips
    shared = replace(cache, content_labels=np.zeros(n, np.int64), split=["train"] * n,
                     datasets=["a", "a", "a", "b"])  # 4 clips
    trainer = fit(shared, tmp_path / "run", preset="quick", epochs={"1": 3, "2a": 2, "2b": 2}, device="cpu",
                  train_overrides={"dataset_contents": True})
    assert trainer.data.n_contents == len(cache.content_names) + 1
    assert trainer.data.content_labels.tolist() == [0, 0, 0, len(cache.content_names)]
    learnt = trainer.model.tables.content_codes.detach().clone()
    assert not torch.equal(learnt[0], learnt[-1])  # two codes for one name
    bundle = load_bundle(write_bundle(trainer, shared, tmp_path / "run"))
    assert bundle.content_names == list(cache.content_names)
    torch.testing.assert_close(bundle.model.tables.content_codes.detach(), learnt[:len(cache.content_names)])
    assert bundle.train_content_labels.tolist() == [0] * n
    assert bundle.summary["content_datasets"] == {cache.content_names[0]: {"home": "a", "others": ["b"]}}
    assert bundle.train_config["dataset_contents"] is True


def test_a_model_of_several_datasets_names_each_styles_home(humanoid, tmp_path):
    """`train --dataset-codes`: the bundle holds each class's code as learnt on the dataset most of its clips came
    from (the dataset rows are folded in, so a bundle is read as any other) and says which that is."""
    from dlord.models.bundle import load_bundle

    root, plain = humanoid
    assert "datasets" not in load_bundle(plain).summary  # not asked for
    result = _run(["train", root / "h.h5", "-o", tmp_path / "run", "--preset", "quick", "--dataset-codes",
                   "--epochs", "1=3,2a=2,2b=2", "--device", "cpu", "--quiet"])
    assert result.exit_code == 0, result.output
    bundle = load_bundle(tmp_path / "run" / "model.dlord")
    assert bundle.train_config["dataset_codes"] is True
    assert not any("domain" in k for k in bundle.weights)
    home = bundle.summary["datasets"]["class_home"]
    assert home == {"angry": str(root / "xia"), "normal": str(root / "xia"), "active": str(root / "bandai")}
    assert bundle.model.tables.domain_codes is None  # loads as any bundle does
