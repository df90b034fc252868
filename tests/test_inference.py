"""encode / stylize / sample on real clips with the built-in default model (issue: inference)."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dlord import formats
from dlord.formats import Motion
from dlord.cli.main import cli
from dlord.formats.body.geometry import bone_lengths
from dlord.formats.body.humanoid import map_joints
from tests.conftest import FIXTURES, ROOT, SHARED_DATA

pytest.importorskip("torch")
from dlord.models.engine import DEFAULT_MODEL, Engine

EXAMPLES = ROOT / "examples" / "data"
STYLE = EXAMPLES / "neutral_jump.bvh"
CONTENT = EXAMPLES / "proud_walk.bvh"

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="the default model file is not built "
                                "(examples/train_default_model.sh)")


def run(*args, input=None):
    result = CliRunner().invoke(cli, [str(a) for a in args], input=input, catch_exceptions=False)
    return result


@pytest.fixture(scope="module")
def engine():
    return Engine.load()


@pytest.fixture(scope="module")
def stylized(tmp_path_factory):
    out = tmp_path_factory.mktemp("stylize") / "out.bvh"
    result = run("stylize", "--style", STYLE, "--content", CONTENT, "-o", out, "--json", "--seed", "3")
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)[0]


def test_bvh_output_rereads_on_the_content_skeleton(stylized):
    out, info = stylized
    content, motion = formats.read(CONTENT), formats.read(out)
    assert motion.joint_names == content.joint_names  # all 31 joints of B, not just the model's 21
    assert motion.meta["frame_time"] == pytest.approx(content.meta["frame_time"], rel=1e-6)
    assert motion.n_frames == info["frames"]  # the model's duration for this style and action, at B's rate
    lengths = bone_lengths(motion.positions, motion.parents)
    moving = lengths.mean(0) > 1e-6
    assert (lengths[:, moving].std(0) / lengths[:, moving].mean(0)).max() < 0.01


def test_ik_error_is_reported_and_small(stylized, engine):
    """The BVH carries B's bone lengths, so it re-reads to the generated positions up to that difference."""
    out, info = stylized
    height = formats.read(CONTENT).meta["height"]
    assert 0 <= info["ik_error_mean"] < 0.05 * height
    assert info["ik_error_max"] >= info["ik_error_mean"]


def test_output_starts_where_the_content_clip_starts(stylized):
    out, _ = stylized
    content, motion = formats.read(CONTENT), formats.read(out)
    root = content.joint_names.index("Hips")
    start_gap = np.linalg.norm(motion.positions[0, root] - content.positions[0, root])
    assert start_gap < 0.1 * content.meta["height"]
    # the root trajectory is the generated one, not a copy of B's
    frames = min(motion.n_frames, content.n_frames)
    assert not np.allclose(motion.positions[:frames, root], content.positions[:frames, root], atol=1e-3)


def test_samples_are_diverse_and_seeded(tmp_path):
    def three(folder):
        result = run("stylize", "--style", STYLE, "--content", CONTENT, "-o", folder / "o.npz", "--samples", "3",
                     "--seed", "1")
        assert result.exit_code == 0, result.output
        return [formats.read(folder / f"o_s{k}.npz").positions for k in range(3)]

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, again = three(tmp_path / "a"), three(tmp_path / "b")
    for k in range(3):
        np.testing.assert_array_equal(first[k], again[k])
    assert not np.allclose(first[0], first[1]) and not np.allclose(first[1], first[2])


def test_au_zero_is_deterministic_and_au_content_differs(tmp_path):
    outs = {}
    for mode, seed in (("zero", 1), ("zero", 2), ("content", 1)):
        path = tmp_path / f"{mode}{seed}.npz"
        assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", path, "--au", mode,
                   "--seed", seed).exit_code == 0
        outs[mode + str(seed)] = formats.read(path).positions
    np.testing.assert_array_equal(outs["zero1"], outs["zero2"])
    assert not np.allclose(outs["zero1"], outs["content1"])


def test_style_mixing_interpolates_class_codes(engine):
    from dlord.models.stylizer import Stylizer

    a, c = engine.prepare(formats.read(STYLE)), engine.prepare(formats.read(EXAMPLES / "old_kick.bvh"))
    b = engine.prepare(formats.read(CONTENT))
    stylizer = Stylizer(engine, smooth=0)

    def stylize(styles, weights=None):
        return stylizer.generate(stylizer.with_au(stylizer.job_codes([(styles, weights, b)]), "zero"))

    only_a = stylize([a, c], weights=[1.0, 0.0])
    plain_a = stylize([a])
    mixed = stylize([a, c], weights=[0.5, 0.5])
    np.testing.assert_allclose(only_a, plain_a, atol=1e-5)
    assert np.abs(mixed - plain_a).max() > 1e-3


def test_residual_transfer_adds_only_what_the_codes_change(engine):
    """--transfer residual: B + G(codes) - G(B's own codes), standing on B's floor; where the style sets the
    tempo (a style model's --duration auto), B and its reconstruction are first put on the generated clip's steps.
    B's own codes give B back, without the reconstruction error."""
    from dlord.models.stylizer import Stylizer, smooth
    from dlord.models.timewarp import timing_of, warp

    a, b = engine.prepare(formats.read(STYLE)), engine.prepare(formats.read(CONTENT))
    on_b = Stylizer(engine, smooth=2, transfer="residual", duration="content")
    styled = Stylizer(engine, smooth=2, transfer="residual")
    plain = Stylizer(engine, smooth=2, transfer="decode")
    assert (on_b.style_timing, styled.style_timing, plain.style_timing) == (False, True, False)
    codes, own = on_b.encode_jobs([([a], None, b)])
    # (the same codes, up to float32 rounding of a batch of two clips against one)
    assert np.allclose(own.content, codes.content, atol=1e-5) and np.allclose(own.class_, engine.encode([b]).class_,
                                                                            atol=1e-5)
    sources = (b.normalized[None], own)
    generated = engine.decode(codes.class_, codes.content, codes.au)
    reconstructed = engine.decode(own.class_, own.content, own.au)
    frames = timing_of(generated, reconstructed, 0)
    assert np.abs(frames - np.arange(frames.shape[1])).max() > 1  # the style moves B's steps
    for stylizer, base, difference in (
            (on_b, b.normalized[None], generated - reconstructed),
            (styled, warp(b.normalized[None], frames), generated - warp(reconstructed, frames))):
        out = stylizer.generate(codes, sources=sources)[0]
        moved = base[0] + smooth(difference, 2)[0]
        assert out[..., 2].min() == pytest.approx(b.normalized[..., 2].min(), abs=1e-6)  # on B's floor
        lift = out[..., 2] - moved[..., 2]
        np.testing.assert_allclose(lift, lift.flat[0], atol=1e-5)  # the whole clip moved up or down alike
        np.testing.assert_allclose(out[..., :2], moved[..., :2], atol=1e-5)
        np.testing.assert_allclose(stylizer.generate(own, sources=sources), b.normalized[None], atol=1e-5)
    reconstruction = plain.generate(own, sources=sources)  # decode: the generator's own clip
    assert np.abs(reconstruction - b.normalized[None]).max() > 1e-3
    decoded, free = plain.generate(codes, sources=sources)[0], plain.generate(codes)[0]  # on B's floor, or not
    assert decoded[..., 2].min() == pytest.approx(b.normalized[..., 2].min(), abs=1e-5)
    lift = decoded - free
    np.testing.assert_allclose(lift[..., :2], 0, atol=1e-6)
    np.testing.assert_allclose(lift[..., 2], lift[0, 0, 2], atol=1e-5)
    # the whole path: a style model's auto is decode; both write B's rig, and the outputs differ
    assert Stylizer(engine).transfer == "decode"
    first, second = (s.stylize([([a], None, b)], au="content")[0][0].positions for s in (plain, styled))
    assert first.shape == second.shape and np.abs(first - second).max() > 1e-3


def test_style_strength_scales_what_the_style_changes(engine):
    """--strength 0: the content as the transfer makes it (residual: B itself; decode: B's reconstruction),
    1: the transfer, 2: twice the change (on the style's timing the steps' shift is scaled too, so not linearly)."""
    from dlord.models.stylizer import Stylizer

    a, b = engine.prepare(formats.read(STYLE)), engine.prepare(formats.read(CONTENT))
    codes, own = Stylizer(engine).encode_jobs([([a], None, b)])
    sources = (b.normalized[None], own)
    for transfer, duration, ratio in (("decode", "auto", (1.6, 2.4)), ("residual", "content", (1.6, 2.4)),
                                      ("residual", "predicted", (1.3, 4.0))):
        out = {k: Stylizer(engine, smooth=2, transfer=transfer, strength=k, duration=duration).generate(
            codes, sources=sources)[0] for k in (0.0, 1.0, 2.0)}
        content = Stylizer(engine, smooth=2, transfer=transfer, duration=duration).generate(own, sources=sources)[0]
        np.testing.assert_allclose(out[0.0], content, atol=1e-5)
        change = [np.abs(out[k] - content).mean() for k in (1.0, 2.0)]
        assert ratio[0] < change[1] / change[0] < ratio[1], (transfer, duration, change)
    with pytest.raises(ValueError, match="strength"):
        Stylizer(engine, strength=float("nan"))


def test_auto_smoothing_is_a_width_in_time(engine):
    """--smooth auto holds the model's measured sigma as a width in seconds: a clip's T generator frames span its
    whole length, so a short output gets more frames of smoothing and a long one fewer (Xia's 1-2-s takes restyled
    at one sigma in frames jittered 1.85x their own, docs/RESULTS.md (q))."""
    from dlord.models.stylizer import Stylizer, mean_acceleration, smooth, smoothing_sigma

    auto = Stylizer(engine, duration="content")
    sigma, typical = smoothing_sigma(engine), np.sqrt(np.mean(engine.bundle.train_seconds() ** 2))
    np.testing.assert_allclose(auto.sigmas(np.array([typical, typical / 2, 2 * typical]), 3),
                               [sigma, 2 * sigma, sigma / 2], rtol=1e-9)
    assert (Stylizer(engine, smooth=2).sigmas(np.array([1.0, 9.0]), 2) == 2).all()  # a number: generator frames
    b = engine.prepare(formats.read(FIXTURES / "bvh" / "neutral_18_000.bvh"))  # (a punch: played whole)
    seconds = (b.motion.n_frames - 1) / b.motion.fps
    assert seconds < typical / 2  # a short Xia take, kept at its length (--duration content)
    job = [(["elderly"], None, b)]
    fixed = Stylizer(engine, smooth=sigma, duration="content")
    out_auto, out_fixed = (s.stylize(job, au="zero")[0][0].positions for s in (auto, fixed))
    assert out_auto.shape == out_fixed.shape
    assert mean_acceleration(out_auto[None]) < 0.8 * mean_acceleration(out_fixed[None])
    codes = auto.job_codes(job)
    raw = Stylizer(engine, smooth=0).generate(codes)
    np.testing.assert_allclose(auto.generate(codes, seconds=np.array([seconds])),
                               smooth(raw, sigma * typical / seconds), atol=1e-6)
    two = np.concatenate([raw, raw])  # one sigma per clip
    np.testing.assert_allclose(smooth(two, np.array([1.0, 3.0])), np.concatenate([smooth(raw, 1.0), smooth(raw, 3.0)]))


def test_transfer_choice_is_printed_and_in_json(tmp_path):
    out = json.loads(run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "r.bvh",
                         "--transfer", "residual", "--json").output)
    assert out[0]["transfer"] == "residual" and out[0]["transfer_why"] == "--transfer residual"
    line = run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "d.bvh").output
    assert "transfer: decode (auto)" in line


def test_class_guidance_steps_past_the_style_and_is_in_json(tmp_path):
    """--guidance G gives the generator B's own class code + G x (the style's - B's own), said in --json: 1 (the
    default) is the style's code as it is, 0 B's own style whichever style is asked (at one length: the duration
    still reads the style's code), and above 1 a step past the style."""
    from dlord.models.codes import Codes
    from dlord.models.stylizer import guided

    out = json.loads(run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "a.bvh", "--json",
                         "--guidance", "1.3").output)
    assert out[0]["guidance"] == 1.3

    def positions(name, style, *options):
        run("stylize", "--style", style, "--content", CONTENT, "-o", tmp_path / name, "--frames", "90",
            "--au", "zero", *options)
        return formats.read(tmp_path / name).positions

    own = positions("own.bvh", CONTENT)
    np.testing.assert_allclose(positions("zero.bvh", STYLE, "--guidance", "0"), own, atol=1e-3)
    plain, past = positions("plain.bvh", STYLE), positions("past.bvh", STYLE, "--guidance", "1.3")
    assert np.abs(plain - own).max() > 1.0 and np.abs(past - plain).max() > 0.1
    np.testing.assert_array_equal(positions("one.bvh", STYLE, "--guidance", "1"), plain)
    rng = np.random.default_rng(0)
    codes, b = (Codes(*(rng.normal(size=(3, 4)).astype(np.float32) for _ in range(3))) for _ in range(2))
    assert guided(codes, b, 1.0) is codes
    np.testing.assert_allclose(guided(codes, b, 1.5).class_, b.class_ + 1.5 * (codes.class_ - b.class_), rtol=1e-6)
    np.testing.assert_array_equal(guided(codes, b, 1.5).content, codes.content)


def test_mixing_from_the_cli(tmp_path):
    result = run("stylize", "--style", STYLE, "--style", EXAMPLES / "old_kick.bvh", "--weights", "0.7,0.3",
                 "--content", CONTENT, "-o", tmp_path / "mix.csv")
    assert result.exit_code == 0, result.output
    assert formats.read(tmp_path / "mix.csv").joint_names == formats.read(CONTENT).joint_names  # B's rig
    bad = run("stylize", "--style", STYLE, "--weights", "0.7,0.3", "--content", CONTENT, "-o", tmp_path / "x.csv")
    assert bad.exit_code != 0 and "2 weights for 1" in bad.output


def test_weights_are_relative_however_large(tmp_path):
    """1e308,1e308 is 1,1: their sum overflowed to inf (numpy's overflow warning, and another mix)."""
    outputs = []
    for weights in ("1,1", "1e308,1e308"):
        outputs.append(tmp_path / f"{weights}.bvh")
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            result = run("stylize", "--style", STYLE, "--style", EXAMPLES / "old_kick.bvh", "--weights", weights,
                         "--content", CONTENT, "-o", outputs[-1])
        assert result.exit_code == 0, result.output
    assert outputs[0].read_bytes() == outputs[1].read_bytes()


@pytest.mark.parametrize("ext", ["csv", "c3d", "npz"])
def test_position_outputs_keep_the_content_timing(tmp_path, ext):
    out = tmp_path / f"o.{ext}"
    assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", out, "--duration", "content").exit_code == 0
    content, motion = formats.read(CONTENT), formats.read(out)
    assert motion.n_frames == content.n_frames
    assert motion.fps == pytest.approx(content.fps, rel=1e-3)
    assert motion.joint_names == content.joint_names  # a canonical-body model writes the content rig's joints


def test_position_outputs_hold_every_bone_at_one_length(tmp_path):
    """Each bone at one length, so a position file is a rigid body (here: the content rig, solved by IK)."""
    out = tmp_path / "o.npz"
    assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", out).exit_code == 0
    motion = formats.read(out)
    child = np.nonzero(motion.parents >= 0)[0]
    lengths = np.linalg.norm(motion.positions[:, child] - motion.positions[:, motion.parents[child]], axis=-1)
    bones = lengths.mean(0) > 1e-6  # CMU's zero-length links (LHipJoint ...) are no bones
    assert (lengths[:, bones].std(0) / lengths[:, bones].mean(0)).max() < 1e-4
    engine = Engine.load()  # the generator alone wobbles: a real difference for the step to remove
    style, content = engine.prepare(formats.read(STYLE)), engine.prepare(formats.read(CONTENT))
    codes = engine.encode([style, content])
    au = np.zeros((1, engine.bundle.config.au_dim), np.float32)
    (generated,) = engine.to_source(engine.decode(codes.class_[:1], codes.content[1:], au), [content.transform],
                                    [1.0], [(None, None)], [None])
    parents = np.asarray(engine.bundle.parents)
    kids = np.nonzero(parents >= 0)[0]
    raw_lengths = np.linalg.norm(generated[:, kids] - generated[:, parents[kids]], axis=-1)
    assert (raw_lengths.std(0) / raw_lengths.mean(0)).max() > 1e-3


def test_frames_and_fps_options(tmp_path):
    out = tmp_path / "o.npz"
    assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", out, "--fps", "30",
               "--duration", "content").exit_code == 0
    content, motion = formats.read(CONTENT), formats.read(out)
    assert motion.fps == 30
    assert abs(motion.duration - content.duration) <= 1 / 30 + 1e-6


def test_frames_alone_are_played_at_the_contents_rate(tmp_path):
    """--frames 100 on a 30 fps clip of 2.3 s wrote 100 frames at 43.68 fps (squeezed into the clip's length): an
    animator asking for 100 frames gets them at the scene's rate (3.3 s), or at --fps when given too."""
    rig = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"
    assert formats.read(rig).fps == pytest.approx(30.0, rel=1e-4)
    for out, rate in ((tmp_path / "out.bvh", []), (tmp_path / "out60.npz", ["--fps", 60])):
        result = run("stylize", "--style", "proud", "--content", rig, "--frames", 100, "-o", out, *rate)
        fps = 60.0 if rate else 30.0
        assert result.exit_code == 0 and f"wrote {out}: 100 frames at {fps:g} fps" in result.output, result.output
        written = formats.read(out)
        assert written.n_frames == 100 and written.fps == pytest.approx(fps, rel=1e-4)


def test_duration_follows_the_models_duration_model(tmp_path):
    """A bundle with a duration model sets the output length (at the content clip's rate) unless told
    --duration content or --frames (here a bundle whose duration model says 2.5 s for everything)."""
    import torch

    payload = torch.load(DEFAULT_MODEL, map_location="cpu", weights_only=True)
    meta = json.loads(payload["meta_json"])
    dims = meta["model_cfg"]["class_dim"] + meta["model_cfg"]["content_dim"]
    meta["duration"] = {"weights": [0.0] * dims, "bias": float(np.log(2.5))}  # every output lasts 2.5 s
    payload["meta_json"] = json.dumps(meta)
    model = tmp_path / "timed.dlord"
    torch.save(payload, model)
    content = formats.read(CONTENT)
    lengths = {}
    for mode in ("predicted", "content"):
        out = tmp_path / f"{mode}.npz"
        assert run("stylize", "--style", STYLE, "--content", CONTENT, "--model", model, "--duration", mode,
                   "-o", out).exit_code == 0
        lengths[mode] = formats.read(out)
    assert lengths["predicted"].n_frames == round(2.5 * content.fps) + 1
    assert lengths["predicted"].fps == pytest.approx(content.fps)
    assert lengths["content"].n_frames == content.n_frames
    assert run("stylize", "--style", STYLE, "--content", CONTENT, "--model", model, "--frames", 50,
               "-o", tmp_path / "f.npz").exit_code == 0
    assert formats.read(tmp_path / "f.npz").n_frames == 50
    assert formats.read(tmp_path / "f.npz").fps == pytest.approx(content.fps)  # at the scene's rate, not squeezed
    assert run("sample", "--model", model, "--class", "elderly", "--content", "walk", "-n", 1, "-o", tmp_path / "s",
               "--format", "npz").exit_code == 0
    sampled = formats.read(next((tmp_path / "s").glob("*.npz")))
    assert sampled.n_frames == round(2.5 * sampled.fps) + 1


def test_an_unusually_long_take_keeps_its_own_length_at_the_styles_tempo():
    """`Engine.output_seconds`: the model's duration where the content clip is of the usual length for its own
    class and content (within TYPICAL x of the model's duration for it) or shorter, the clip's own length times the
    style's tempo change where it is UNLIKE x or more longer (up to UNLIKE x the model's duration), in between a
    share of each."""
    from dlord.models.engine import TYPICAL, UNLIKE

    class Model:  # the duration model: 2 s for the clip's own class (code 0), 3 s for the target's (code 1)
        def predict_duration(self, class_codes, content_codes):
            return np.where(class_codes[:, 0] > 0.5, 3.0, 2.0)

        def class_table_log_seconds(self, content_codes):  # (the class table's lengths: 2, 3 and 2.5 s)
            return np.log(np.tile([2.0, 3.0, 2.5], (len(content_codes), 1)))

    target, own, content = np.ones((4, 1)), np.zeros((4, 1)), np.zeros((4, 1))
    seconds = np.array([2.0, 2.0 * TYPICAL, 2.0 * UNLIKE, 20.0])
    out = Engine.output_seconds(Model(), target, content, own, seconds)
    assert out[:2] == pytest.approx([3.0, 3.0])  # a take of the usual length: the model's duration
    assert out[2] == pytest.approx(2.0 * UNLIKE * 1.5)  # its own length, 1.5x the tempo
    assert out[3] == pytest.approx(3.0 * UNLIKE)  # and no more than UNLIKE x the model's duration
    between = Engine.output_seconds(Model(), target[:1], content[:1], own[:1], np.array([2.0 * 2.0]))
    assert 3.0 < between[0] < 4.0 * 1.5
    assert Engine.output_seconds(Model(), target[:1], content[:1], own[:1], np.zeros(1)) == pytest.approx([3.0])
    short = Engine.output_seconds(Model(), target[:2], content[:2], own[:2], np.array([2.0 / TYPICAL, 2.0 / UNLIKE]))
    assert short == pytest.approx([3.0, 3.0])  # a short take: the model's duration, its steps at the model's pace


def test_a_cell_learnt_from_a_take_cut_short_does_not_make_a_take_long():
    """The clip's own class's length for its action far under the action's usual one (Bandai-Namco dataset-1's
    normal walk-back: one 1.0-s take, its other styles' 6-13 s) made a 9-s walk back six takes long: restyled proud
    it lasted 3x the style's length (47.7 s). Read as the action's median length, it is a take of the usual length."""
    from dlord.models.engine import SHORT_CELL, UNLIKE

    class Model:  # 1 s for the clip's own class (code 0), 15 s for the target's; the table's median 9 s
        def predict_duration(self, class_codes, content_codes):
            return np.where(class_codes[:, 0] > 0.5, 15.0, 1.0)

        def class_table_log_seconds(self, content_codes):
            return np.log(np.tile([1.0, 6.0, 9.0, 13.0, 15.0], (len(content_codes), 1)))

    assert 1.0 < SHORT_CELL * 9.0
    out = Engine.output_seconds(Model(), np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([9.3]))
    assert out[0] == pytest.approx(15.0, rel=0.05) and out[0] < UNLIKE * 15.0 / 2


BANDAI_WALK = SHARED_DATA / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data" / \
    "dataset-2_walk_normal_003.bvh"


@pytest.mark.skipif(not BANDAI_WALK.exists(), reason="needs ../shared/data (a Bandai-Namco dataset-2 walk)")
def test_a_walk_played_backwards_restyled_lasts_about_the_style_s_take():
    """A 9.3-s normal walk played backwards, read as the built-in model's normal walk back (the cell learnt from a
    1.0-s take), restyled proud lasted 47.7 s; the style's walk back is 15.9 s."""
    from dlord.models.stylizer import Stylizer

    walk = formats.read(BANDAI_WALK)
    engine = Engine.load(None, runtime="numpy")
    backwards = engine.prepare(replace(walk, positions=walk.positions[::-1], rotations=walk.rotations[::-1]))
    assert engine.bundle.content_names[int(np.sqrt(engine.squared_distances(
        engine.backend.encode(backwards.normalized[None].astype(np.float32))[1], "content")).argmin())] == "walk-back"
    (written,), = Stylizer(engine).stylize([(["proud"], None, backwards)])
    assert len(written.positions) / written.fps < 2 * walk.duration


def test_a_long_take_is_not_squeezed_into_the_models_usual_duration(tmp_path):
    """The plain command on a take ten times as long as the example walk (its frames ten times over: 27 s, where
    the duration model gives it 10 s for its own class) writes more than the model's duration for the target
    style, and less than twice the take's own length (Bandai-2's elderly walks are 1.5x its normal ones)."""
    walk = formats.read(CONTENT)
    long = replace(walk, positions=np.concatenate([walk.positions] * 10),
                   rotations=np.concatenate([walk.rotations] * 10),
                   translations=np.concatenate([walk.translations] * 10))
    formats.write(long, tmp_path / "long_walk.bvh")
    engine = Engine.load(None)
    clip = engine.prepare(formats.read(tmp_path / "long_walk.bvh"))
    own, elderly = engine.encode([clip]), engine.label_code("elderly", "class")
    usual = engine.predicted_frames(elderly, own.content[0], clip.transform.fps)
    result = run("stylize", "--style", "elderly", "--content", tmp_path / "long_walk.bvh", "-o", tmp_path / "out.npz")
    assert result.exit_code == 0
    frames = formats.read(tmp_path / "out.npz").n_frames
    assert 1.2 * usual < frames < 2 * long.n_frames, (frames, usual, long.n_frames)
    assert re.search(r"s from a 27\.2-s content clip: restyled in \d+ pieces, at the style's tempo\)", result.output)


BANDAI_WALK = SHARED_DATA / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data"
BANDAI_WALK = BANDAI_WALK / "dataset-2_walk_normal_003.bvh"


@pytest.mark.skipif(not BANDAI_WALK.exists(), reason="needs ../shared/data (a Bandai-Namco test walk)")
def test_a_long_walk_keeps_its_length_steps_and_route_in_its_own_style(tmp_path):
    """A 75-s walk (a Bandai-2 test take eight times over, each time turned 20 degrees more: a 140-degree arc)
    restyled in its own style: its pieces are of the model's duration for it (`Stylizer.take_pieces`), so it keeps
    its length and its steps (its 12-s pieces each came out as one 6-s clip: 47.6 s, 72 of 143 steps), and its route
    turns as the take's does (`on_the_route`: the pieces, each turned to go on as the one before ended, went
    straight on, 0 degrees)."""
    walk = formats.read(BANDAI_WALK)
    root, pieces = walk.joint_names.index("Hips"), []
    for k in range(8):
        turn = np.deg2rad(20 * k)
        lap = walk.positions.astype(np.float64) - walk.positions[0, root] * [1, 0, 1]
        x, z = lap[..., 0].copy(), lap[..., 2].copy()
        lap[..., 0], lap[..., 2] = np.cos(turn) * x - np.sin(turn) * z, np.sin(turn) * x + np.cos(turn) * z
        if pieces:
            lap[..., [0, 2]] += pieces[-1][-1, root, [0, 2]] - lap[0, root, [0, 2]]
        pieces.append(lap)
    take = Motion(np.concatenate(pieces).astype(np.float32), list(walk.joint_names), walk.parents, walk.fps,
                  walk.units, walk.up_axis, "a long walk")
    formats.write(take, tmp_path / "long.npz")
    assert run("stylize", "--style", "normal", "--content", tmp_path / "long.npz", "-o",
               tmp_path / "out.npz").exit_code == 0
    out = formats.read(tmp_path / "out.npz")

    def steps_and_turn(motion: Motion) -> tuple[int, float]:
        feet = motion.positions[:, [motion.joint_names.index("Foot_L"), motion.joint_names.index("Foot_R")]]
        path = motion.positions[:, root][:, [0, 2]].astype(np.float64)
        ahead = np.gradient(path, axis=0)
        ahead = np.stack([np.convolve(ahead[:, k], np.ones(61) / 61, mode="same") for k in range(2)], axis=1)
        ahead /= np.maximum(np.linalg.norm(ahead, axis=1, keepdims=True), 1e-9)
        apart = np.sum((feet[:, 0] - feet[:, 1])[:, [0, 2]] * ahead, axis=1)
        side = np.sign(apart[np.abs(apart) > 8.0])  # (8 cm: a tenth of the leg)
        window = int(3 * motion.fps)
        first, last = path[window] - path[0], path[-1] - path[-1 - window]
        turn = np.degrees(np.arctan2(last[1], last[0]) - np.arctan2(first[1], first[0]))
        return int(np.sum(side[1:] != side[:-1])), (turn + 180) % 360 - 180

    (steps, turn), (own_steps, own_turn) = steps_and_turn(out), steps_and_turn(take)
    assert abs(out.duration / take.duration - 1) < 0.15, (out.duration, take.duration)
    assert abs(steps / own_steps - 1) < 0.25, (steps, own_steps)
    assert abs(turn - own_turn) < 12, (turn, own_turn)  # (140 degrees off before the route; 6 with its knots
    # alone, 9.4 since the take's turns are followed between them too, which brings a take there and back home)
    # two laps (18.6 s), cut into three pieces (a count rounded up): each at its own length at the style's tempo,
    # not at the model's whole duration for a take (21.9 s)
    formats.write(replace(take, positions=take.positions[:2 * walk.n_frames]), tmp_path / "two.npz")
    assert run("stylize", "--style", "normal", "--content", tmp_path / "two.npz", "-o",
               tmp_path / "out_two.npz").exit_code == 0
    two = formats.read(tmp_path / "out_two.npz")
    assert abs(two.duration / (2 * walk.duration) - 1) < 0.08, two.duration


GAIT_C3D = SHARED_DATA / "c3d_marker_samples" / "BTKData" / "C3DSamples" / "others" / "Gait.c3d"


@pytest.mark.skipif(not GAIT_C3D.exists(), reason="needs ../shared/data (BTK's Gait.c3d, a lab walk of markers)")
def test_a_long_marker_take_goes_the_takes_way(tmp_path):
    """A lab's marker walk (2 s of Gait.c3d's markers) laid end to end 14 times, each lap turned 10 degrees more:
    its output turns as the take does, the route read on the markers' pelvis centre (the rig has no pelvis joint;
    before, each piece went on straight: 2 degrees of the take's 129)."""
    walk = formats.read(GAIT_C3D)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # (frames of no marker)
        centre = np.nanmean(walk.positions.astype(np.float64), axis=1)
    seen = np.flatnonzero(np.isfinite(centre).all(axis=1))
    markers, centre = walk.positions[seen[0]:seen[-1] + 1].astype(np.float64), centre[seen[0]:seen[-1] + 1]
    laps = []
    for k in range(14):
        turn, lap = np.deg2rad(10 * k), markers.copy()
        lap[..., :2] -= centre[0, :2]  # (Z up)
        x, y = lap[..., 0].copy(), lap[..., 1].copy()
        lap[..., 0], lap[..., 1] = np.cos(turn) * x - np.sin(turn) * y, np.sin(turn) * x + np.cos(turn) * y
        if laps:
            lap[..., :2] += np.nanmean(laps[-1][-1], axis=0)[:2] - np.nanmean(lap[0], axis=0)[:2]
        laps.append(lap)
    take = Motion(np.concatenate(laps).astype(np.float32), list(walk.joint_names), walk.parents, walk.fps, walk.units,
                  walk.up_axis, "laps")
    formats.write(take, tmp_path / "laps.c3d")
    assert run("stylize", "--style", "normal", "--content", tmp_path / "laps.c3d", "-o",
               tmp_path / "out.c3d").exit_code == 0

    def heading_change(motion: Motion) -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # (frames of missing markers)
            path = np.nanmean(motion.positions.astype(np.float64), axis=1)[:, :2]
        edge = int(1.5 * motion.fps)
        first, last = path[edge] - path[0], path[-1] - path[-1 - edge]
        turn = np.degrees(np.arctan2(last[1], last[0]) - np.arctan2(first[1], first[0]))
        return (turn + 180) % 360 - 180

    assert walk.up_axis == "z"
    own, got = heading_change(take), heading_change(formats.read(tmp_path / "out.c3d"))
    assert own > 100 and abs(got - own) < 30, (got, own)


def test_a_style_only_xia_has_walks_at_a_walking_pace(engine):
    """The built-in model's duration model has a term per dataset and is read at Bandai-2's (the generator makes
    that dataset's step counts): the example walk restyled sexy, a style only the Xia subset's 2-s takes have,
    lasts as a walk of about nine steps does (5.5 s), not Xia's segment length (2.0 s before: 4.4 steps a second)."""
    from dlord.models.stylizer import Stylizer

    read_at = engine.bundle.duration["read_at"]  # (the folder the script's preprocess was given)
    assert read_at.endswith("bandai-2") and engine.bundle.duration["datasets"][read_at] == 0.0
    assert min(engine.bundle.duration["datasets"].values()) < np.log(0.5)  # Xia's takes: a third as long
    b = engine.prepare(formats.read(CONTENT))
    out = Stylizer(engine).stylize([(["sexy"], None, b)])[0][0]
    assert (len(out.positions) - 1) / out.fps > 4.0


def grounding_model(engine) -> Engine:
    """The built-in engine with a duration model of three styles and three actions (one-hot codes): log seconds =
    style tempo (1, 2, 0.5) + action (2, 4, 3 s) + products, where the training clips had every style of action 0,
    styles 0 and 1 of action 1 (style 1 slowing it a further 1.2x) and style 0 of action 2; the products give the
    cells no clip had 10x (style 2, action 1) and 5x (styles 1 and 2, action 2)."""
    products = np.zeros((3, 3))
    products[1, 1], products[2, 1], products[1:, 2] = np.log(1.2), np.log(10.0), np.log(5.0)
    weights = np.concatenate([np.log([1.0, 2.0, 0.5]), np.log([2.0, 4.0, 3.0]), products.ravel()])
    seen = [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (0, 2)]  # (style, action) of each training clip
    bundle = replace(engine.bundle, class_names=["s0", "s1", "s2"], content_names=["a0", "a1", "a2"],
                     weights={**engine.bundle.weights, "tables.class_codes": np.eye(3, dtype=np.float32),
                              "tables.content_codes": np.eye(3, dtype=np.float32)},
                     train_class_labels=np.array([c for c, _ in seen]), train_content_labels=np.array([a for _, a in seen]),
                     duration={"weights": weights, "bias": 0.0, "interactions": True,
                               "low": float(np.log(0.5)), "high": float(np.log(60.0))})
    return Engine(bundle)


def test_a_style_gives_an_action_no_length_its_training_cells_do_not_ground(engine):
    """`Engine.predict_duration` on cells no training clip had: the products' 10x and 5x are ungrounded, so style 2
    lasts about half as long as style 0 on action 1 too (as on action 0, give or take the 1.2x the seen styles of
    action 1 differ by), and on action 2, seen with style 0 alone, styles 1 and 2 keep their own tempo (2x, 0.5x)."""
    model = grounding_model(engine)
    codes = np.eye(3)
    classes, contents = np.repeat(codes, 3, 0), np.tile(codes, (3, 1))
    raw = model.bundle.predict_seconds(classes, contents).reshape(3, 3)
    held = model.predict_duration(classes, contents).reshape(3, 3)
    assert raw[2, 1] / raw[0, 1] == pytest.approx(5.0) and raw[1, 2] / raw[0, 2] == pytest.approx(10.0)
    assert 0.5 / 1.2 < held[2, 1] / held[0, 1] < 0.5 * 1.2, held
    assert held[2, 1] <= held[:2, 1].max()  # within the lengths the action's seen styles have
    assert 2.0 / 1.2 < held[1, 2] / held[0, 2] < 2.0 * 1.2, held
    assert 0.5 / 1.2 < held[2, 2] / held[0, 2] < 0.5 * 1.2, held
    half = model.predict_duration(np.array([[0.5, 0.0, 0.5]]), codes[1:2])  # a mix of a seen and an unseen style
    assert held[2, 1] < half[0] < held[0, 1]


def test_a_seen_style_and_action_keep_the_duration_model_s_length(engine):
    """The cells training clips had, and mixes of their styles, keep the duration model's own length exactly."""
    model = grounding_model(engine)
    seen = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0.3, 0.7, 0]])
    actions = np.eye(3)[[0, 0, 0, 1, 1, 2, 1]]
    np.testing.assert_array_equal(model.predict_duration(seen, actions), model.bundle.predict_seconds(seen, actions))


def dash_lengths(engine, styles: list) -> tuple[np.ndarray, float]:
    """(the built-in model's lengths of the fixture's dash restyled by each class code of `styles`, the longest
    length of the styles training clips had dashing), checking that the latter are the duration model's own."""
    dash = engine.encode([engine.prepare(formats.read(FIXTURES / "bvh" / "dataset-1_dash_normal_001.bvh"))]).content
    b = engine.bundle
    seen = engine.seen_cells[b.content_names.index("dash")]
    table, content = b.table("class"), np.repeat(dash, len(b.class_names), 0)
    lengths = engine.predict_duration(table, content)
    np.testing.assert_array_equal(lengths[seen], b.predict_seconds(table, content)[seen])
    return engine.predict_duration(np.stack(styles), np.repeat(dash, len(styles), 0)), float(lengths[seen].max())


def test_a_dash_restyled_in_a_style_never_seen_dashing_lasts_as_dashes_do(engine):
    """The built-in model never saw strutting (a Xia style) dash (a Bandai-Namco action): its products gave the
    fixture's 0.6-s dash 20 s restyled strutting. Now the style, and its mix with one seen dashing, last no longer
    than the styles seen dashing do, whose lengths are the model's own."""
    b = engine.bundle
    strutting, elderly = (engine.label_code(name, "class") for name in ("strutting", "elderly"))
    dash = engine.encode([engine.prepare(formats.read(FIXTURES / "bvh" / "dataset-1_dash_normal_001.bvh"))]).content
    assert b.predict_seconds(strutting[None], dash)[0] > 15.0  # (the products' length)
    held, longest = dash_lengths(engine, [strutting, 0.5 * strutting + 0.5 * elderly])
    assert (held <= longest).all(), (held, longest)


def test_a_strutting_clip_restyles_a_dash_at_a_dash_s_length(engine, shared_data):
    """As `test_a_dash_restyled_in_a_style_never_seen_dashing_lasts_as_dashes_do`, the class code a Xia strutting
    walk encodes to."""
    clip = engine.prepare(formats.read(shared_data / "xia_subset" / "strutting_01_000.bvh"))
    held, longest = dash_lengths(engine, list(engine.encode([clip]).class_))
    assert held[0] <= longest, (held, longest)


def test_a_kneeling_take_is_restyled_on_its_floor(tmp_path):
    """The floor an output is put on is where the content touches it, whatever joint does: MotionBuilder's
    kneeling take rests on its knee with its ankles off the floor, and with the feet alone the output floated 7 cm
    (its ankles at 17 cm, the content's at 10-11). Its feet are then kept out of their own floor, not the knee's: on
    this rig without toes an ankle that dipped to 2 cm put the foot's end 16 cm into the floor."""
    from dlord.formats.body.contacts import CLIP_FLOOR_PERCENTILE

    content = FIXTURES / "rigs" / "bvhpython_test_mocapbank.bvh"
    out = tmp_path / "kneel.bvh"
    assert run("stylize", "--style", "elderly", "--content", content, "-o", out, "--duration", "content").exit_code == 0
    source, written = formats.read(content), formats.read(out)
    ankles = [source.joint_names.index(n) for n in ("LeftAnkle", "RightAnkle")]
    floor = lambda m, joints: np.percentile(m.positions[:, joints, 1].min(axis=1), CLIP_FLOOR_PERCENTILE)  # noqa: E731
    everything = list(range(source.n_joints))
    assert floor(source, everything) < 5 < 9 < floor(source, ankles)  # cm: (the take kneels, its ankles at 10)
    assert abs(floor(written, ankles) - floor(source, ankles)) < 1.0
    standing = np.median(written.positions[:, ankles, 1].min(axis=1))  # (the output does not kneel: it stands)
    assert abs(standing - np.median(source.positions[:, ankles, 1].min(axis=1))) < 1.5


def test_stdout_streams_csv():
    """The clip on stdout; what was written (its frames, length, feet) on stderr, as a file's line says it."""
    result = CliRunner().invoke(cli, ["stylize", "--style", str(STYLE), "--content", str(CONTENT), "-o", "-",
                                      "--duration", "content"])
    assert result.exit_code == 0
    lines = [l for l in result.stdout.splitlines() if l and not l.startswith("#")]
    assert lines[0].startswith("frame,") and len(lines) == formats.read(CONTENT).n_frames + 1
    assert result.stderr.startswith(f"dlord: wrote stdout: {formats.read(CONTENT).n_frames} frames at ")
    assert "stance foot slides" in result.stderr
    quiet = CliRunner().invoke(cli, ["stylize", "--style", str(STYLE), "--content", str(CONTENT), "-o", "-", "-q"])
    assert quiet.exit_code == 0 and quiet.stderr == ""


def test_default_output_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run("stylize", "--style", STYLE, "--content", CONTENT).exit_code == 0
    assert (tmp_path / "proud_walk_as_neutral_jump.bvh").exists()
    # a mix names every style: a later run of its first style alone must not take its file
    assert run("stylize", "--style", STYLE, "--style", "elderly", "--weights", "0.7,0.3",
               "--content", CONTENT).exit_code == 0
    assert (tmp_path / "proud_walk_as_neutral_jump+elderly.bvh").exists()


def test_default_output_extension_is_one_dlord_writes():
    from dlord.cli.jobs import default_output

    assert default_output(["a.bvh"], "clips/walk.c3d") == "walk_as_a.c3d"
    assert default_output(["elderly"], "take.FBX") == "take_as_elderly.fbx"  # on its rig
    assert default_output(["elderly"], "moc_s01.txt") == "moc_s01_as_elderly.csv"  # MHAD text: points only



def test_the_printed_line_says_when_no_foot_contact_was_found():
    """An output whose feet never stop (a generated walk too fast for its steps) has no contact to lock: the line
    said 'foot skate 0 -> 0 per contact frame', which reads as feet that do not slide."""
    from dlord.cli.jobs import written_line

    info = {"path": "out.bvh", "frames": 63, "fps": 30.0, "joints": 22}
    assert written_line({**info, "skate_before": 0.0, "skate_after": 0.0, "contact_frames": 0}).endswith(
        ", feet: no contact found, none locked")
    assert written_line({**info, "skate_before": 0.5, "skate_after": 0.001, "contact_frames": 40}).endswith(
        ", foot skate 0.5 -> 0.001 per contact frame")
    measured = {**info, "skate_before": 0.5, "skate_after": 0.001, "contact_frames": 40, "stance_slide": 0.0123}
    assert written_line(measured).endswith(", stance foot slides 0.01 m/s")
    assert written_line({**measured, "content_stance_slide": 0.06}).endswith(
        ", stance foot slides 0.01 m/s (content 0.06)")
    assert written_line({**measured, "contact_frames": 0}).endswith(
        ", feet: no contact found, none locked, stance foot slides 0.01 m/s")


def test_the_printed_line_says_when_the_style_sets_a_much_other_length(tmp_path):
    """The Xia proud walk (2.7 s) restyled elderly lasts 12 s, the model's elderly walk, without a word; a length
    within 1.5x either way of the content's, or one asked for (--duration content, --frames), goes unsaid. stylize
    names the option that keeps the clip's length."""
    from dlord.cli.jobs import written_line

    info = {"path": "out.bvh", "frames": 63, "fps": 30.0, "joints": 22, "content_seconds": 2.7}
    assert written_line({**info, "seconds": 12.25, "duration": "predicted"}).startswith(
        "wrote out.bvh: 63 frames at 30 fps, 22 joints (12.2 s from a 2.7-s content clip: the style's duration for "
        "the action)")
    assert "content clip" not in written_line({**info, "seconds": 3.9, "duration": "predicted"})
    pose = {**info, "seconds": 5.3, "content_seconds": 0.03, "duration": "predicted"}
    assert "content clip" not in written_line(pose)
    assert "content clip" not in written_line({**info, "seconds": 12.25, "duration": "given"})
    out = tmp_path / "o.bvh"
    default = run("stylize", "--style", "elderly", "--content", CONTENT, "-o", out)
    assert default.exit_code == 0 and re.search(r"\(\d+\.\d s from a 2\.7-s content clip: the style's duration "
                                                r"for the action; --duration content keeps its 2\.7 s\)",
                                                default.output)
    kept = run("stylize", "--style", "elderly", "--content", CONTENT, "-o", out, "--force", "--duration", "content",
               "--json")
    assert kept.exit_code == 0 and json.loads(kept.output)[0]["duration"] == "given"
    assert abs(json.loads(kept.output)[0]["seconds"] - formats.read(CONTENT).duration) < 0.01


def test_fbx_content_is_written_as_an_fbx_on_its_rig_by_default(tmp_path, monkeypatch, shared_data):
    """With no -o an FBX content clip's output is an FBX of its own rig (every joint, in its order, its bones, units
    and up axis) that an animator opens where the content opened, not a CSV of points; that the character's skin
    (the file's mesh) is not in it is said in one line."""
    pytest.importorskip("ufbx")
    fbx = shared_data / "external_fbx" / "lafan1resolved_Geno_stance.fbx"
    monkeypatch.chdir(tmp_path)
    result = run("stylize", "--style", "elderly", "--content", fbx, "-q")
    assert result.exit_code == 0, result.output
    assert (f"dlord: lafan1resolved_Geno_stance_as_elderly.fbx: the skeleton and its animation only: the mesh of "
            f"{fbx} (its skin) is not written; import the take onto your character\n") in result.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["lafan1resolved_Geno_stance_as_elderly.fbx"]
    content, written = formats.read(fbx), formats.read(tmp_path / "lafan1resolved_Geno_stance_as_elderly.fbx")
    assert written.joint_names == content.joint_names and len(written.joint_names) == 75
    assert np.array_equal(written.parents, content.parents)
    assert (written.units, written.up_axis) == (content.units, content.up_axis)
    bones = lambda m: dict(zip(m.joint_names, bone_lengths(m.positions[0], m.parents)))  # noqa: E731
    mine, rig = bones(written), bones(content)
    assert max(abs(mine[name] - rig[name]) for name in rig) < 0.01  # cm


def test_pairs_batch_from_stdin(tmp_path):
    lines = "\n".join([f"{STYLE},{CONTENT},{tmp_path / 'p1.csv'}",
                       f"{EXAMPLES / 'old_kick.bvh'},{EXAMPLES / 'angry_punch.bvh'},{tmp_path / 'p2.bvh'}"])
    result = run("stylize", "--pairs", "-", "--json", "--duration", "content", input=lines + "\n")
    assert result.exit_code == 0, result.output
    written = json.loads(result.stdout)
    assert [Path(w["path"]).name for w in written] == ["p1.csv", "p2.bvh"]
    assert formats.read(tmp_path / "p2.bvh").n_frames == formats.read(EXAMPLES / "angry_punch.bvh").n_frames


def test_other_rigs_map_and_unmappable_ones_name_the_missing_joints(tmp_path):
    bandai = FIXTURES / "bvh" / "dataset-2_raise-up-both-hands_active_001.bvh"  # Bandai-Namco's rig: maps
    result = run("stylize", "--style", STYLE, "--content", bandai, "-o", tmp_path / "b.bvh")
    assert result.exit_code == 0, result.output
    assert formats.read(tmp_path / "b.bvh").joint_names == formats.read(bandai).joint_names
    chain = "".join(f"{'  ' * k}JOINT J{k}\n{'  ' * k}{{\n{'  ' * k}  OFFSET 0 1 0\n"
                    f"{'  ' * k}  CHANNELS 3 Zrotation Xrotation Yrotation\n" for k in range(1, 4))
    chain += "    End Site\n    {\n      OFFSET 0 1 0\n    }\n" + "".join(f"{'  ' * k}}}\n" for k in range(3, 0, -1))
    snake = tmp_path / "snake.bvh"  # a four-joint chain: no humanoid
    snake.write_text("HIERARCHY\nROOT J0\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation "
                     "Xrotation Yrotation\n" + chain + "}\nMOTION\nFrames: 2\nFrame Time: 0.033333\n"
                     + "0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n" * 2)
    result = run("stylize", "--style", STYLE, "--content", snake, "-o", tmp_path / "x.bvh")
    assert result.exit_code == 1 and len(result.output.strip().splitlines()) == 1
    assert "snake.bvh" in result.output and "left_hip" in result.output and "--joint-map" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "x.bvh").exists()


def test_a_joint_map_that_names_no_joint_of_any_clip_is_said(tmp_path):
    """A --joint-map naming no joint of any clip of the run was not used, without a word: stylize says so in one
    line naming the map and what it lists (the clips map by themselves, as a batch whose map is for another rig
    of it does), and stays silent where the map names a joint of one clip; `info`, whose one clip is what the
    map is given for, refuses it, as it refuses a map for a file that is no motion."""
    lafan, other = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh", FIXTURES / "rigs" / "pybvh_test1.bvh"
    wrong = tmp_path / "wrong.csv"
    wrong.write_text("left_knee,NoSuchKnee\nright_knee,NoSuchKneeR\nhead,NoSuchHead\nchest,NoSuchChest\n")
    cases = {"the clip": ["--style", "elderly", "--content", other],
             "any of the 2 clips": ["--style", lafan, "--content", other]}
    for which, (what, clips) in enumerate(cases.items()):
        out = tmp_path / f"o{which}.bvh"
        result = run("stylize", *clips, "-o", out, "--joint-map", wrong)
        assert result.exit_code == 0 and out.exists(), result.output
        said = [line for line in result.stderr.splitlines() if "--joint-map" in line]
        assert len(said) == 1 and f"{wrong} names no joint of {what}" in said[0] and "not used" in said[0]
        assert "'NoSuchKnee', 'NoSuchKneeR', 'NoSuchHead', ..." in said[0]
    lafans = tmp_path / "lafan.csv"  # names a joint of the style clip's rig only: silent for the content clip
    lafans.write_text("left_toe,LeftToe\n")
    assert "LeftToe" in formats.read(lafan).joint_names and "LeftToe" not in formats.read(other).joint_names
    result = run("stylize", *cases["any of the 2 clips"], "-o", tmp_path / "fits.bvh", "--joint-map", lafans)
    assert result.exit_code == 0 and "--joint-map" not in result.stderr, result.output
    refused = run("info", other, "--joint-map", wrong)
    assert refused.exit_code == 1 and len(refused.output.strip().splitlines()) == 1
    assert refused.output.startswith(f"dlord: error: {wrong}: joint map names no joint of {other}")
    refused = run("info", DEFAULT_MODEL, "--joint-map", wrong)  # a model has no rig of its own to map
    assert refused.exit_code == 1 and "not a motion file" in refused.output and "Traceback" not in refused.output


def test_an_empty_joint_map_is_said_to_list_nothing(tmp_path):
    """An empty map was said to list `(it lists ; ...)`."""
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    result = run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "o.bvh", "--joint-map", empty)
    assert result.exit_code == 0, result.output
    assert [line for line in result.stderr.splitlines() if "--joint-map" in line] == [
        f"dlord: --joint-map {empty} names no joint of any of the 2 clips (it lists none: an empty file?): not used"]


def _anonymous_rig(tmp_path: Path) -> tuple[Path, Motion, Path, Path]:
    """A LAFAN1 rig's joint positions as a CSV of names nothing goes by (j0, j1, ...) and no tree, which only a
    --joint-map places: (the rig's BVH, its motion, the CSV, the map)."""
    lafan = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"
    named = formats.read(lafan, channels=False)
    anonymous = tmp_path / "anonymous.csv"
    formats.write(replace(named, joint_names=[f"j{i}" for i in range(named.n_joints)], parents=np.array([], int),
                          skeleton=None), anonymous)
    joint_map = tmp_path / "rig.json"
    joint_map.write_text(json.dumps({c: f"j{i}" for c, i in map_joints(named).indices.items()}))
    return lafan, named, anonymous, joint_map


def test_encode_takes_a_joint_map_for_a_rig_the_mapping_cannot_place(tmp_path):
    """A rig's joint positions under names nothing goes by (j0, j1, ...) and without a tree map only by a
    --joint-map: encode takes one as stylize does (it had no such option), and the clip encodes as the named rig
    it was written from; a map naming no joint of any clip is said in one line, as stylize says it."""

    lafan, named, anonymous, joint_map = _anonymous_rig(tmp_path)
    refused = run("encode", anonymous)
    assert refused.exit_code == 1 and "anonymous.csv: not a humanoid rig" in refused.stderr
    result = run("encode", anonymous, lafan, "--json", "--joint-map", joint_map)
    assert result.exit_code == 0 and "--joint-map" not in result.stderr, result.output
    by_map, by_name = json.loads(result.stdout)["clips"]
    assert (by_map["class"], by_map["content"]) == (by_name["class"], by_name["content"])
    np.testing.assert_allclose(by_map["class_code"], by_name["class_code"], atol=1e-3)
    wrong = tmp_path / "wrong.csv"
    wrong.write_text("left_knee,NoSuchKnee\n")
    result = run("encode", lafan, lafan, "--joint-map", wrong)
    said = [line for line in result.stderr.splitlines() if "--joint-map" in line]
    assert result.exit_code == 0 and len(said) == 1, result.output
    assert f"{wrong} names no joint of any of the 2 clips (it lists 'NoSuchKnee'" in said[0] and "not used" in said[0]


def test_sample_takes_a_joint_map_for_its_example_clips(tmp_path):
    """`sample --class FILE --content FILE` of a rig only a --joint-map places (j0, j1, ... without a tree) was
    refused: sample had no such option (the README QA pass). It takes one as stylize and encode do; the map is an
    input, never overwritten."""
    _, named, anonymous, joint_map = _anonymous_rig(tmp_path)
    refused = run("sample", "--class", "elderly", "--content", anonymous, "-n", "1", "-o", tmp_path / "no")
    assert refused.exit_code == 1 and "anonymous.csv: not a humanoid rig" in refused.stderr
    out = tmp_path / "out"
    result = run("sample", "--class", "elderly", "--content", anonymous, "-n", "1", "-o", out, "--json",
                 "--joint-map", joint_map)
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    written = formats.read(info["path"])
    assert written.joint_names == [f"j{i}" for i in range(named.n_joints)]  # (on the example's own points)
    assert written.n_frames > 10


def test_a_joint_map_is_read_once_for_a_run_of_many_clips(tmp_path, monkeypatch):
    """stylize and encode read the --joint-map file once, not again for every clip; a name it gets wrong still
    names the file, after the clip it made encode skip."""
    from dlord.formats.body import humanoid

    reads = []
    read_joint_map = humanoid.read_joint_map
    monkeypatch.setattr(humanoid, "read_joint_map", lambda path: reads.append(path) or read_joint_map(path))
    lafan, other = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh", FIXTURES / "rigs" / "pybvh_test1.bvh"
    joint_map = tmp_path / "lafan.csv"
    joint_map.write_text("left_toe,LeftToe\n")
    assert run("encode", lafan, other, CONTENT, "--joint-map", joint_map).exit_code == 0 and len(reads) == 1
    result = run("stylize", "--style", lafan, "--content", other, "-o", tmp_path / "o.npz", "--joint-map", joint_map)
    assert result.exit_code == 0 and len(reads) == 2, result.output
    joint_map.write_text("left_toe,LeftToe\nleft_knee,NoSuchKnee\n")
    result = run("encode", lafan, "--joint-map", joint_map)
    assert result.exit_code == 1  # the clip is what was skipped, for what its map says
    assert f"skipped {lafan}: {joint_map}: joint map names 'NoSuchKnee'" in result.stderr, result.stderr


@pytest.mark.parametrize("content, up, units", [("rigs/pybvh_test1.bvh", "y", "cm"),  # a Z-up rig in inches
                                                 ("markers/skl_s01_a01_r01_pos_head150.csv", "z", "mm")])  # Y-up, cm
def test_the_up_axis_and_units_given_for_the_content_are_the_outputs(tmp_path, content, up, units):
    """--up / --units name the content clip's frame (the user's scene), and the output is written in it: it stands
    along the axis given, in a file that says that axis and those units. (The humanoid mapping took its own look at
    the body over the user's word: the output stood along the body's axis in a file that said the user's.)"""
    from dlord.formats.body.humanoid import detect_up_axis, map_joints

    written = {}
    for ext in ("csv", "c3d"):
        out = tmp_path / f"out.{ext}"
        result = run("stylize", "--style", "elderly", "--content", FIXTURES / content, "--up", up, "--units", units,
                     "-o", out, "-q")
        assert result.exit_code == 0, result.output
        written[ext] = formats.read(out)
        assert (written[ext].up_axis, written[ext].units) == (up, units)
    assert detect_up_axis(written["csv"], map_joints(written["csv"])) == up  # (the C3D: the same points, no tree)
    np.testing.assert_allclose(written["c3d"].positions, written["csv"].positions, rtol=1e-5, atol=1e-3)
    shown = run("info", FIXTURES / content, "--up", up).output  # what the mapping takes, and what it sees
    assert f"up {up} (given; the body stands along " in shown


@pytest.mark.parametrize("feet", ["--fix-feet", "--no-fix-feet"])
@pytest.mark.parametrize("rig", ["bvhpython_test_freebvh.bvh", "lafan1_gmr_walk1_subject1_cut8.bvh", "pybvh_test1.bvh"])
def test_a_written_bvh_stands_on_the_content_clips_floor(tmp_path, rig, feet):
    """The output on the content rig (its bone lengths, IK onto its HIERARCHY) stands where the content's feet
    stand: the height its lowest foot joint keeps (`floor_height`) within 0.5 cm (Mixamo, LAFAN1: cm; the Z-up
    HumanIK rig: inches). Grounding only before the rig's bone lengths were put on sank the Mixamo and LAFAN1
    walks' stance feet 1.7-2.4 cm into the floor and the HumanIK one 1.1 inches; with --no-fix-feet the output was
    not put on the floor at all (Mixamo 2.6 cm into it, HumanIK 1 inch)."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.body.contacts import floor_height

    out = tmp_path / "out.bvh"
    result = run("stylize", "--style", "elderly", "--content", FIXTURES / "rigs" / rig, "-o", out, "-q", feet)
    assert result.exit_code == 0, result.output
    floors = []
    for motion in (formats.read(FIXTURES / "rigs" / rig), formats.read(out)):
        mapping = map_joints(motion)
        feet = [mapping.indices[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")
                if mapping.indices.get(n, -1) >= 0]
        floors.append(floor_height(motion.positions, feet, "xyz".index(motion.up_axis)))
    cm = 2.54 if rig == "pybvh_test1.bvh" else 1.0
    assert abs(floors[1] - floors[0]) * cm < 0.5, floors


@pytest.mark.parametrize("rig", ["bvhpython_test_freebvh.bvh", "lafan1_gmr_walk1_subject1_cut8.bvh", "pybvh_test1.bvh"])
def test_a_written_bvh_stands_on_its_feet_not_over_them(tmp_path, rig):
    """Where the feet stand flat (the ankles' floor) the output stands as low as the content does, within 1 cm: the
    lowest point of a walk is a toe at push-off, which the rig's feet's pitch moves, and aligned by it alone the
    stance feet of outputs on these flatter-footed rigs floated 2.0-2.6 cm over the floor (HumanIK 0.7 inch); the
    toes stay out of the floor but for TOE_DIP."""
    from dlord.formats.body.contacts import floor_height
    from dlord.formats.body.humanoid import map_joints
    from dlord.models.stylizer import TOE_DIP

    out = tmp_path / "out.bvh"
    result = run("stylize", "--style", "elderly", "--content", FIXTURES / "rigs" / rig, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    floors = []
    for motion in (formats.read(FIXTURES / "rigs" / rig), formats.read(out)):
        at = map_joints(motion).indices
        up = "xyz".index(motion.up_axis)
        floors.append([floor_height(motion.positions, [at[f"{side}_{j}"] for side in ("left", "right")], up)
                       for j in ("ankle", "toe")])
    cm = 2.54 if rig == "pybvh_test1.bvh" else 1.0
    (content_ankles, content_toes), (ankles, toes) = floors
    assert abs(ankles - content_ankles) * cm < 1.0, floors
    assert (toes - content_toes) * cm > -100 * TOE_DIP, floors


def test_a_lab_walk_stands_on_its_ankles_though_no_marker_is_one(tmp_path):
    """A lab marker file has no marker at the ankle (OpenSim's subject01: shank, heel, midfoot and toe markers): its
    ankles' floor is where its mapping puts them, and the output stands on it, within 1 cm (it stood 1.9 cm over it,
    the heel markers 1.1-1.7 cm over the content's)."""
    from dlord.formats.body.contacts import floor_height
    from dlord.formats.body.humanoid import CANONICAL_NAMES, canonical_body, from_canonical

    content = FIXTURES / "markers" / "osim_subject01_walk1.trc"
    out = tmp_path / "out.trc"
    result = run("stylize", "--style", "elderly", "--content", content, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    ankles = [CANONICAL_NAMES.index(n) for n in ("left_ankle", "right_ankle")]
    floors = []
    for motion in (formats.read(content), formats.read(out)):
        body, frame = canonical_body(motion)
        floors.append(floor_height(from_canonical(body.positions, frame), ankles, "xyz".index(motion.up_axis)))
    assert abs(floors[1] - floors[0]) < 10.0, floors  # (mm)


def test_a_joint_past_the_toe_bends_on_the_floor_and_nothing_else_moves(engine, tmp_path):
    """LAFAN1 Geno's rig has a JOINT past each toe (RightToeBaseEnd, outside the canonical body), which keeps the
    content's toe rotation: an output whose foot pitches at push-off as the content's never does put it 2.5 cm
    through the floor (the content holds it 0.9 cm under the floor of its mapped joints, never lower). The toe
    now bends up on the floor, eased in and out: that joint stays where the content holds it or higher, the toe
    turns no faster than its foot, and every other joint of the output is where it was (the same IK fit)."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.body.rotations import local_rotation_matrices
    from dlord.models.output import ik_task, solve_tasks
    from dlord.formats.body.contacts import floor_height
    from dlord.models.stylizer import Stylizer

    content = formats.read(FIXTURES / "rigs" / "lafan1resolved_Geno_bind.bvh")
    for skeleton in ("content", "generated"):
        stylizer = Stylizer(engine, skeleton=skeleton)
        out = stylizer.stylize([(["elderly"], None, engine.prepare(content))], seed=0)[0][0]
        stylizer.write(out, str(tmp_path / "out.bvh"))
        written = formats.read(tmp_path / "out.bvh")
        up = "xyz".index(content.up_axis)
        floor = floor_height(content.positions, list(map_joints(content).indices.values()), up)
        ends = [content.joint_names.index(name) for name in ("LeftToeBaseEnd", "RightToeBaseEnd")]
        held = np.minimum(content.positions[:, ends, up].min(axis=0), floor)  # where the content holds them
        assert (written.positions[:, ends, up].min(axis=0) > held - 0.1).all(), skeleton  # cm
        task = ik_task(engine, out.positions, out.fps, out.content, skeleton, content_joints=out.content_joints)
        (_, bent), (_, kept) = solve_tasks([task, replace(task, clip=replace(task.clip, floors=None))])
        assert (kept.positions[:, ends, up].min(axis=0) < held - 1.0).all()  # through the floor, unbent
        assert np.abs(bent.positions - written.positions).max() < 1e-3
        others = [j for j in range(len(content.joint_names)) if j not in ends]
        assert np.abs(bent.positions[:, others] - kept.positions[:, others]).max() < 1e-6
        assert bent.meta["ik_error"]["mean"] == pytest.approx(kept.meta["ik_error"]["mean"])
        turns = local_rotation_matrices(bent.skeleton, bent.rotations)
        for side in ("Left", "Right"):
            step = [np.arccos(np.clip((np.einsum("tij,tij->t", turns[:-1, j], turns[1:, j]) - 1) / 2, -1, 1)).max()
                    for j in (content.joint_names.index(f"{side}ToeBase"), content.joint_names.index(f"{side}Foot"))]
            assert step[0] <= step[1], (skeleton, side, np.degrees(step))


def test_a_toes_end_site_stays_out_of_the_floor_and_nothing_else_moves(engine, tmp_path):
    """A Mixamo toe ends in an End Site (mixamorig:LeftToeBase_End, not a joint the solve places), which kept the
    content's toe rotation while the output's foot pitched otherwise: 7.5 cm through the floor (`dlord stylize
    --style elderly`), where the content holds it on the floor (0.07 cm under at its lowest). The toe now bends up
    as for a joint past it (Geno's), from the End Site's offset and the toe's rotation: that End Site stays where the
    content holds it or higher, the toe turns no faster than its foot, every joint of the output is where it was
    (the same IK fit)."""
    from dlord.formats.body.contacts import floor_height
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.body.rotations import local_rotation_matrices
    from dlord.formats.files.bvh import read_bvh, with_end_sites
    from dlord.models.output import ik_task, solve_tasks
    from dlord.models.stylizer import Stylizer

    path = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"
    content, own = formats.read(path), read_bvh(path, end_sites=True)
    up = "xyz".index(content.up_axis)
    floor = floor_height(content.positions, list(map_joints(content).indices.values()), up)
    ends = [own.joint_names.index(f"mixamorig:{side}ToeBase_End") for side in ("Left", "Right")]
    held = np.minimum(own.positions[:, ends, up].min(axis=0), floor)  # where the content holds them
    assert (held > floor - 0.1).all()
    for skeleton in ("content", "generated"):
        stylizer = Stylizer(engine, skeleton=skeleton)
        out = stylizer.stylize([(["elderly"], None, engine.prepare(content))], seed=0)[0][0]
        stylizer.write(out, str(tmp_path / "out.bvh"))
        written = read_bvh(tmp_path / "out.bvh", end_sites=True)
        assert (written.positions[:, ends, up].min(axis=0) > held - 0.1).all(), skeleton  # cm
        task = ik_task(engine, out.positions, out.fps, out.content, skeleton, content_joints=out.content_joints)
        assert sorted(task.clip.floors) == sorted(own.joint_names[e] for e in ends)
        (_, bent), (_, kept) = solve_tasks([task, replace(task, clip=replace(task.clip, floors=None))])
        assert (with_end_sites(kept).positions[:, ends, up].min(axis=0) < held - 3.0).all()  # through it, unbent
        np.testing.assert_allclose(with_end_sites(bent).positions, written.positions, atol=1e-3)
        np.testing.assert_array_equal(bent.positions, kept.positions)  # (no joint past a Mixamo toe)
        assert bent.meta["ik_error"] == kept.meta["ik_error"]
        turns = local_rotation_matrices(bent.skeleton, bent.rotations)
        for side in ("Left", "Right"):
            step = [np.arccos(np.clip((np.einsum("tij,tij->t", turns[:-1, j], turns[1:, j]) - 1) / 2, -1, 1)).max()
                    for j in (content.joint_names.index(f"mixamorig:{side}ToeBase"),
                              content.joint_names.index(f"mixamorig:{side}Foot"))]
            assert step[0] <= step[1], (skeleton, side, np.degrees(step))


def test_the_floors_past_the_toes_are_read_once_per_content_clip(engine, tmp_path, monkeypatch):
    """Outputs onto one content rig share how far under its floor the content holds the points past its toes
    (`content_depths`, a pass over the whole content clip): read once for a batch of outputs (it was read again for
    every one), giving each the floors it has alone."""
    from dlord.models import output
    from dlord.models.stylizer import Stylizer

    original, calls = output.content_depths, []

    def counted(*args):
        calls.append(args[2])
        return original(*args)

    monkeypatch.setattr(output, "content_depths", counted)
    content = formats.read(FIXTURES / "rigs" / "lafan1resolved_Geno_bind.bvh")
    stylizer = Stylizer(engine)
    outs = stylizer.stylize([(["elderly"], None, engine.prepare(content))], samples=3, seed=0)[0]
    written = stylizer.write_many(outs, [str(tmp_path / f"out{k}.bvh") for k in range(len(outs))])
    assert len(outs) == 3 and not [w for w in written if isinstance(w, Exception)]
    assert [set(points) for points in calls] == [{"LeftToeBaseEnd", "RightToeBaseEnd"}]
    for out in outs:
        alone = output.ik_task(engine, out.positions, out.fps, out.content, content_joints=out.content_joints)
        shared = output.ik_task(engine, out.positions, out.fps, out.content, content_joints=out.content_joints,
                                cache=stylizer.priors)
        assert alone.clip.floors == shared.clip.floors and set(alone.clip.floors) == set(calls[0])
    assert len(calls) == 4  # (alone: read again each time; shared: from the batch's)


def test_a_turn_in_place_restyled_keeps_its_feet_planted(tmp_path):
    """The Mixamo take turns on the spot; the built-in model makes it an exhausted walk whose path ran ahead of
    its steps: the foot bearing the weight slid ~0.5 m/s (`support_speed`; the content's 0.006), too fast for any
    contact to be found and locked. The written BVH now travels as far as its steps carry it (`on_its_support`):
    over AU seeds 0-3 that foot slides under 0.08 m/s, and the slower ankle (median over frames) at most half as
    fast as with --no-fix-feet."""
    from dlord.formats.body.contacts import support_speed
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit

    def speeds(path):
        motion = formats.read(path)
        indices = map_joints(motion).indices
        metres = motion.positions.astype(np.float64) * metres_per_unit(motion.units)
        ankles = [np.linalg.norm(np.diff(metres[:, indices[j], ::2], axis=0), axis=1) * motion.fps  # (Y-up)
                  for j in ("left_ankle", "right_ankle")]
        feet = [indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
        return support_speed(metres, feet, motion.fps, "y")[0], float(np.median(np.minimum(*ankles)))

    content = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"
    assert speeds(content)[0] < 0.02
    for seed in ("0", "1", "2", "3"):
        measured = []
        for feet in ("--fix-feet", "--no-fix-feet"):
            out = tmp_path / f"{seed}{feet}.bvh"
            result = run("stylize", "--style", "exhausted", "--content", content, "-o", out, "--seed", seed, "-q", feet)
            assert result.exit_code == 0, result.output
            measured.append(speeds(out))
        (support, ankle), (loose_support, loose_ankle) = measured
        assert support < 0.08 and loose_support > 0.4 and ankle < loose_ankle / 1.8, measured


def test_only_outputs_whose_locked_feet_still_slide_leave_the_generated_path(monkeypatch):
    """The path is the generator's wherever the locking holds the feet (a Xia walk restyled elderly or exhausted: its
    clip and the same with the second pass switched off are one), and moves only where the weight-bearing foot
    still slides faster than the content's own does (`content_gaits`: a run's landing foot rolls 0.3 m/s)."""
    import dlord.models.output as output
    from dlord.models.stylizer import Stylizer

    engine = Engine.load(None)
    walk = engine.prepare(formats.read(CONTENT))
    turn = engine.prepare(formats.read(FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"))
    run_clip = engine.prepare(formats.read(EXAMPLES / "childlike_run.bvh"))
    walk_gait, run_gait, no_clip = output.content_gaits(engine, [walk.motion, run_clip.motion, None],
                                                         [walk.joints, run_clip.joints, None])
    assert walk_gait.slide < 0.05 and walk_gait.allowed == output.STILL_SLIDING and walk_gait.grounded == 1.0
    assert run_gait.slide > 2 * output.STILL_SLIDING and run_gait.grounded < 0.7  # (it leaves the floor)
    assert no_clip == output.Gait()  # (a label sample: no content clip)
    jobs = [(["elderly"], None, walk), (["exhausted"], None, walk), (["exhausted"], None, turn)]
    moved = [out[0].positions for out in Stylizer(engine).stylize(jobs)]
    monkeypatch.setattr(output, "STILL_SLIDING", np.inf)
    monkeypatch.setattr(output, "HOVERING", np.inf)
    kept = [out[0].positions for out in Stylizer(engine).stylize(jobs)]
    np.testing.assert_array_equal(moved[0], kept[0])
    np.testing.assert_array_equal(moved[1], kept[1])
    assert np.abs(moved[2] - kept[2]).max() > 10  # cm: the exhausted walk on the spot steps back where it stands


def _stance_slide(path) -> tuple[float, float]:
    """(how fast a written clip's weight-bearing foot slides, m/s; the share of frames a foot is on the floor)."""
    from dlord.formats.body.contacts import grounded_share, support_speed
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit

    motion = formats.read(path)
    indices = map_joints(motion).indices
    feet = [indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
    scale = metres_per_unit(motion.units)
    return (support_speed(motion.positions, feet, motion.fps, motion.up_axis, metres_per_unit=scale)[0],
            grounded_share(motion.positions, feet, motion.up_axis, metres_per_unit=scale)[0])


def test_the_residual_transfer_keeps_the_stance_foot_planted(tmp_path):
    """`--transfer residual` adds the generator's change to B's own motion, and on the Xia walk that change moved
    the feet 0.2 m/s with a foot on the floor a third of the time: its path was taken for B's, so nothing carried
    it. It is checked against the content's gait as a decoded path is (`fix_feet`'s `gaits`): the stance foot
    stays put, and the printed line says how fast it slides, beside the content's own: read on the written file (it
    was read before the inverse kinematics and the floor, up to 0.08 m/s below the file's), --no-fix-feet too."""
    from dlord.cli.jobs import written_line

    speeds, printed = {}, {}
    for feet in ("--fix-feet", "--no-fix-feet"):
        out = tmp_path / f"{feet}.bvh"
        result = run("stylize", "--style", "elderly", "--content", CONTENT, "--transfer", "residual", "-o", out, feet,
                     "--json")
        assert result.exit_code == 0, result.output
        speeds[feet], printed[feet] = _stance_slide(out), json.loads(result.output)[0]
    (slide, grounded), (loose, loose_grounded) = speeds["--fix-feet"], speeds["--no-fix-feet"]
    assert slide < 0.05 < 0.3 < loose and grounded > 0.9 > 0.5 > loose_grounded, speeds
    for feet, info in printed.items():
        assert info["stance_slide"] == pytest.approx(speeds[feet][0], abs=0.005), (feet, info)  # (the file rounds)
        assert info["content_stance_slide"] == pytest.approx(0.03, abs=0.005)
    assert f"stance foot slides {printed['--fix-feet']['stance_slide']:.2f} m/s (content 0.03)" in \
        written_line(printed["--fix-feet"])


def test_a_strong_style_that_floats_and_slides_is_put_on_its_feet(shared_data, tmp_path):
    """`--strength 2` on a CMU walk (pybvh's 12_01) floated and slid: a foot on the floor on 23 % of the frames
    (the content's 53 %), the stance foot at 0.67 m/s, where the support had no foot to stand on and the lowering
    waits for 50 % fewer grounded frames than the content's (`HOVERING`). A clip that still slides once carried
    by its steps is now put on its feet first: the stance foot stays put, no faster than the content's allows (the
    locks' ease, `contacts.LOCK_EASE`, leaves it 0.08 m/s of frame-to-frame jitter at 120 fps, the content's own
    0.06), and within a contact it drifts less than the content's feet do (0.5 cm, the take's 3.4)."""
    from dlord.formats.body.contacts import detect_contacts, runs
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit
    from dlord.models import output

    content = shared_data / "external_bvh" / "pybvh_cmu_12_01_walk.bvh"
    out = tmp_path / "strong.bvh"
    result = run("stylize", "--style", "elderly", "--content", content, "--strength", "2", "-o", out)
    assert result.exit_code == 0, result.output
    slide, grounded = _stance_slide(out)
    assert slide < max(output.STILL_SLIDING, _stance_slide(content)[0]) and grounded > 0.8, (slide, grounded)

    def drift(path) -> float:  # cm: the median distance a foot joint moves from a contact's first frame to its last
        motion = formats.read(path)
        indices = map_joints(motion).indices
        feet = [indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
        scale = metres_per_unit(motion.units)
        contacts = detect_contacts(motion.positions, feet, motion.fps, motion.up_axis, metres_per_unit=scale)
        return 100 * scale * float(np.median([np.linalg.norm(motion.positions[b - 1, j] - motion.positions[a, j])
                                              for k, j in enumerate(feet) for a, b in zip(*runs(contacts[:, k]))
                                              if b - a >= 6]))
    assert drift(out) < 1.0 < drift(content)


def test_a_strong_style_on_a_run_or_a_jump_keeps_its_stance_foot_planted(tmp_path):
    """`--strength 2` on the examples' run and jump slid 0.65 and 0.69 m/s (their contents 0.23 and 0.05): carried
    by steps smoothed over 0.1 s, the stance foot still slid 0.5-2 m/s, too fast to be found as a contact and
    locked. Such a clip is carried and locked again (`output.STILL_STEPS`): its stance foot slides no faster than
    its content's allows, as printed, and the body still goes where it went (more than half as far as the
    generated path, --no-fix-feet)."""
    for name in ("childlike_run", "neutral_jump"):
        travelled = []
        for feet in ("--fix-feet", "--no-fix-feet"):
            out = tmp_path / f"{name}{feet}.bvh"
            result = run("stylize", "--style", "elderly", "--content", EXAMPLES / f"{name}.bvh", "--strength", "2",
                         "-o", out, feet, "--json")
            assert result.exit_code == 0, result.output
            root = formats.read(out).positions[::12, 0][:, ::2]  # (the hips along the floor, every 0.1 s; Y up)
            travelled.append(np.linalg.norm(np.diff(root, axis=0), axis=1).sum())
            if feet == "--fix-feet":
                info = json.loads(result.output)[0]
                slide, _ = _stance_slide(out)
                allowed = max(0.1, info["content_stance_slide"])
                assert slide < allowed and info["stance_slide"] < allowed, (name, slide, info)
        assert travelled[0] > travelled[1] / 2, (name, travelled)


def test_an_output_that_slides_once_on_its_floor_is_locked_again_there(tmp_path):
    """The floor comes after the feet are locked, and raises a foot that went through it with its leg bent: the
    examples' run restyled strutting slid 0.02 m/s once locked and 0.39 in the written file (its content 0.23). An
    output that slides once on its floor is locked again there (`Stylizer.locked_on_the_floor`)."""
    out = tmp_path / "strutting.bvh"
    result = run("stylize", "--style", "strutting", "--content", EXAMPLES / "childlike_run.bvh", "-o", out, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)[0]
    slide, _ = _stance_slide(out)
    assert slide < info["content_stance_slide"] and info["stance_slide"] < info["content_stance_slide"], (slide, info)


def test_a_rig_root_that_carries_the_root_motion_goes_with_the_output(tmp_path):
    """A rig root outside the model that travels with the hips (Bandai-Namco dataset-1's joint_Root in 4 of its
    174 takes; an Unreal mannequin's root) kept the content clip's path: restyled, the hips ended 1.2 m from it,
    where a game engine reads the root motion. It now goes with the output's hips, as the content's does; a root
    that stays put (the other Bandai-Namco takes) stays put."""
    content = FIXTURES / "bvh" / "dataset-1_dash_normal_001.bvh"
    still = FIXTURES / "bvh" / "dataset-2_raise-up-both-hands_active_001.bvh"
    for clip in (content, still):
        out = tmp_path / clip.name
        assert run("stylize", "--style", "strutting", "--content", clip, "-o", out).exit_code == 0
        for motion in (formats.read(clip), formats.read(out)):
            root, hips = (motion.positions[:, motion.joint_names.index(n)] for n in ("joint_Root", "Hips"))
            apart = np.linalg.norm((hips - root)[:, [0, 2]], axis=1).max()  # (cm, along the floor; Y up)
            if clip == content:
                assert apart < 15, (motion.source, apart)  # (the take's own: 10 cm)
            else:
                assert np.allclose(root, root[0]), motion.source


def test_skeleton_style_writes_the_output_on_the_style_rigs_shape(tmp_path):
    """`--skeleton style` writes on the style clip's rig, but the output had been placed on the content rig's shape
    (where its pelvis, chest and neck joints sit, its feet's pitch) with the style's bone lengths only: from the
    CMU proud walk onto the LAFAN1 rig the IK fit error was 5.7 cm mean, 11 cm max. On the style rig's shape it
    fits as the content rig does."""
    style = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"
    out = tmp_path / "on_style.bvh"
    result = run("stylize", "--style", style, "--content", CONTENT, "--skeleton", "style", "-o", out, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)[0]
    assert info["skeleton"] == "style" and info["ik_error_mean_cm"] < 0.5 and info["ik_error_max_cm"] < 2.0, info
    assert formats.read(out).skeleton.names == formats.read(style).skeleton.names


def _toe_floor(path) -> float:
    """Metres a clip's own toe joints stand above its 0 (`floor_height`, along its up axis)."""
    from dlord.formats.body.contacts import floor_height
    from dlord.formats.body.joints import toe_indices
    from dlord.formats.motion import metres_per_unit

    motion = formats.read(path)
    return floor_height(motion.positions, toe_indices(motion.joint_names),
                        "xyz".index(motion.up_axis)) * metres_per_unit(motion.units)


def test_skeleton_style_stands_on_the_floor_as_the_style_rigs_own_takes_do(tmp_path):
    """Rigs put their foot joints at their own heights over the floor: a Bandai-Namco take's toes 4.25 cm (its
    joint_Root at 0), the Xia walk's -0.6 cm. `--skeleton style` wrote on the style rig but on the content rig's
    floor: the Bandai rig's toes 0.6 cm under the floor from the Xia walk (4.8 cm lower than its own takes'), the
    Xia rig's 4.5 cm over it from a Bandai take. On the style rig it stands as the style clip does; on the content
    rig (--skeleton auto), as the content clip does."""
    bandai = FIXTURES / "bvh" / "dataset-2_raise-up-both-hands_active_001.bvh"
    for style, content, skeleton, own in ((bandai, CONTENT, "style", bandai), (CONTENT, bandai, "style", CONTENT),
                                          (bandai, CONTENT, "auto", CONTENT)):
        out = tmp_path / f"{style.stem}_{content.stem}_{skeleton}.bvh"
        assert run("stylize", "--style", style, "--content", content, "--skeleton", skeleton,
                   "-o", out).exit_code == 0
        assert abs(_toe_floor(out) - _toe_floor(own)) < 0.01, (style.name, skeleton, _toe_floor(out), _toe_floor(own))


def test_a_label_sample_on_the_style_rig_is_solved_in_its_own_units(tmp_path):
    """A label sample (no content clip) is generated in its frame's metres, but its inverse kinematics took the
    positions for the model's units (leg lengths): onto a Bandai-Namco style rig the targets were converted 0.8x
    too small, 4.8 cm mean fit error, 16.5 max. Solved in the output's own units it fits as a stylized clip does."""
    style = FIXTURES / "bvh" / "dataset-2_raise-up-both-hands_active_001.bvh"
    result = run("sample", "--class", style, "--content", "walk", "-n", "1", "--skeleton", "style", "--format", "bvh",
                 "-o", tmp_path, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)[0]
    assert info["ik_error_mean_cm"] < 1.0 and info["ik_error_max_cm"] < 3.0, info
    written = formats.read(info["path"])
    assert written.skeleton.names == formats.read(style).skeleton.names
    hips = written.positions[:, written.joint_names.index("Hips"), 1]
    assert 80 < np.median(hips) < 100  # cm: the style actor's hips (91 cm in the take), not 0.8x them


def test_sample_says_what_it_wrote_as_stylize_does_and_takes_q(tmp_path):
    """`sample` printed frames and rate only, and took no -q (every other command that writes files does; as
    stylize's, it silences progress, not the data on stdout)."""
    said = run("sample", "--class", "elderly", "--content", "walk", "-n", "1", "-o", tmp_path / "a", "--format", "bvh")
    assert said.exit_code == 0, said.output
    assert re.fullmatch(r"wrote \S+: \d+ frames at 30 fps, 19 joints, IK fit error mean [^,]+ cm, max [^,]+ cm, "
                        r"body: generated \(auto\), stance foot slides \d\.\d\d m/s\n", said.output), said.output
    quiet = run("sample", "--class", "elderly", "--content", "walk", "-n", "1", "-o", tmp_path / "a", "--format",
                "bvh", "-q", "--force")
    assert quiet.exit_code == 0 and quiet.output == said.output, quiet.output


def _travel(motion) -> float:
    """Metres the pelvis goes along the floor, read every 0.1 s."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit

    up = "xyz".index(motion.up_axis)
    root = motion.positions[::max(1, round(motion.fps / 10)), map_joints(motion).indices["pelvis"]]
    floor = np.delete(root, up, axis=1) * metres_per_unit(motion.units)
    return float(np.linalg.norm(np.diff(floor, axis=0), axis=1).sum())


def test_pieces_are_stitched_facing_and_going_on_as_the_one_before_ended():
    """Each piece of a long take is placed in its piece's heading, but turns as its own steps take it: a CMU
    climb's second piece started half a turn from where the first ended (joints at 16 m/s through the seam). The
    next piece is turned to face as the one before ended, moved on from where it ended and eased from its pose."""
    from dlord.models.stylizer import stitched

    body = np.array([[0, 0, 1.0], [0, 0.1, 0.9], [0, -0.1, 0.9], [0.3, 0.4, 1.2]], np.float32)  # root, hips, a hand
    steps = np.arange(60, dtype=np.float32)[:, None, None] * np.array([0.02, 0, 0], np.float32)
    first = body[None] + steps  # (walks along +x, its hips across it)
    quarter = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], np.float32)  # (a quarter turn about z)
    second = (body @ quarter.T)[None] + steps @ quarter.T + np.array([5, 5, 0], np.float32)  # (elsewhere, along +y)
    joined = stitched([first, second], 0, "z", 30.0, hips=(1, 2))
    assert joined.shape == (120, 4, 3)
    np.testing.assert_allclose(joined[60], first[-1] + (first[-1] - first[-2]), atol=1e-5)  # (one step on)
    np.testing.assert_allclose(joined[61:] - joined[60:-1], np.broadcast_to(first[1] - first[0], (59, 4, 3)),
                               atol=1e-5)  # (along +x, facing as the first piece)


def test_a_pieces_pose_eases_in_over_half_a_second():
    """The pose a piece starts in is eased from where the one before would have been (an inertialized transition):
    over a quarter of a second a hand whipped through every seam of a long take restyled proud (6.1 m/s against its
    3.8 elsewhere); over `TRANSITION`, half a second, a 0.6-m jump in a hand's place moves it at under 2 m/s."""
    from dlord.models.stylizer import TRANSITION, stitched

    body = np.array([[0, 0, 1.0], [0, 0.1, 0.9], [0, -0.1, 0.9], [0.3, 0.4, 1.2]], np.float32)  # root, hips, a hand
    first, second = np.repeat(body[None], 30, axis=0), np.repeat(body[None], 60, axis=0)
    second[:, 3, 2] -= 0.6  # (the second piece's hand starts 0.6 m lower)
    joined = stitched([first, second], 0, "z", 30.0, hips=(1, 2))
    speed = np.linalg.norm(np.diff(joined[:, 3], axis=0), axis=1) * 30.0
    assert TRANSITION == 0.5 and speed.max() < 2.0, speed.max()
    np.testing.assert_allclose(joined[-1], second[-1], atol=1e-6)  # (eased in, then the piece as it is)


def _long_walk(engine, path):
    """The example walk laid end to end, each lap on from where the last one ended, just longer than the longest
    take `engine` restyles whole, written to `path` and read back."""
    walk = formats.read(CONTENT)
    copies = int(np.ceil(engine.longest_motion() / walk.duration)) + 1
    root, up = walk.joint_names.index("Hips"), "xyz".index(walk.up_axis)
    laps = [walk.positions]
    for _ in range(copies - 1):
        lap = walk.positions.copy()
        shift = laps[-1][-1, root] - lap[0, root] + (laps[-1][-1, root] - laps[-1][-2, root])
        shift[up] = 0.0
        laps.append(lap + shift)
    formats.write(replace(walk, positions=np.concatenate(laps), skeleton=None, rotations=None), path)
    return formats.read(path)


def test_a_long_content_file_is_sampled_in_pieces_as_stylize_restyles_it(tmp_path):
    """`sample --content FILE` generated one clip for the whole take, so a take longer than the model's clips came
    out as a few slowed steps (a 74.6-s Bandai walk sampled elderly: 13.5 m of its 81.2, stylize's 59.1). It is
    restyled as stylize restyles it (`Stylizer.stylize`: in pieces, one after another): sample 0 of a seed is
    stylize's output of that seed."""
    taken = _long_walk(Engine.load(None), tmp_path / "long.csv")
    sampled = run("sample", "--class", "elderly", "--content", tmp_path / "long.csv", "-n", "2", "-o", tmp_path,
                  "--format", "csv")
    assert sampled.exit_code == 0, sampled.output
    stylized = run("stylize", "--style", "elderly", "--content", tmp_path / "long.csv", "-o", tmp_path / "out.csv")
    assert stylized.exit_code == 0, stylized.output
    first, second, reference = (formats.read(tmp_path / name) for name in
                                ("elderly_long_000.csv", "elderly_long_001.csv", "out.csv"))
    assert _travel(first) > 0.9 * _travel(taken) and _travel(second) > 0.75 * _travel(taken), \
        (_travel(first), _travel(second), _travel(taken))
    assert first.n_frames == reference.n_frames and abs(_travel(first) - _travel(reference)) < 0.01 * _travel(taken)


def test_a_content_file_is_sampled_on_its_own_rig_as_stylize_writes_it(tmp_path):
    """`sample --content my_rig.bvh` wrote the rig's HIERARCHY with the generated body's bone lengths (--skeleton
    generated by default): a Mixamo take sampled elderly had its rest offsets moved by up to 4.6 cm and sample 0
    was 19 cm from stylize's output of the seed. Its --skeleton auto is stylize's: the content file's rig."""
    rig = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"
    assert run("sample", "--class", "elderly", "--content", rig, "-n", "1", "-o", tmp_path).exit_code == 0
    assert run("stylize", "--style", "elderly", "--content", rig, "-o", tmp_path / "out.bvh").exit_code == 0
    sampled, stylized, content = (formats.read(path) for path in
                                  (tmp_path / "elderly_bvhpython-test-freebvh_000.bvh", tmp_path / "out.bvh", rig))
    assert np.abs(sampled.skeleton.offsets - content.skeleton.offsets).max() < 1e-6
    assert np.abs(sampled.positions - stylized.positions).max() < 1e-3


def test_a_take_longer_than_the_models_clips_is_restyled_in_pieces(tmp_path):
    """The model reads a clip as one motion in its 256 frames: a walk twice the length of its training clips came
    out as a few slow steps over its length (18.6 s and 20 m restyled elderly: 6 m). A take longer than the model's
    clips is restyled in pieces (`Engine.pieces`), one after another (`stitched`): it goes on walking, and no joint
    jumps where one piece meets the next."""
    from dlord.models.stylizer import Stylizer

    engine = Engine.load(None)
    taken = _long_walk(engine, tmp_path / "long.csv")
    pieces = engine.pieces(engine.prepare(taken))
    assert len(pieces) == int(np.ceil(taken.duration * 1.25 / engine.longest_motion())) == 2
    out = tmp_path / "out.csv"
    result = run("stylize", "--style", "elderly", "--content", tmp_path / "long.csv", "-o", out)
    assert result.exit_code == 0, result.output
    written = formats.read(out)
    assert _travel(written) > 0.9 * _travel(taken), (_travel(written), _travel(taken))  # (restyled whole: 0.6)
    ((first,),) = Stylizer(engine).stylize([(["elderly"], None, pieces[0])])
    seam, around = len(first.positions), int(0.25 * written.fps)  # (where the second piece starts)
    speed = np.linalg.norm(np.diff(written.positions, axis=0), axis=-1).max(axis=1)
    near = np.zeros(len(speed), bool)
    near[seam - around:seam + around] = True
    assert speed[near].max() < 1.5 * np.percentile(speed[~near], 99), (speed[near].max(), speed[~near].max())
    given = run("stylize", "--style", "elderly", "--content", tmp_path / "long.csv", "-o", out, "--frames",
                taken.n_frames, "--force")
    assert given.exit_code == 0 and formats.read(out).n_frames == taken.n_frames, given.output  # (--frames: of
    # the whole, shared over the pieces: the take's walking kept, not one clip slowed over its length)
    assert _travel(formats.read(out)) > 0.75 * _travel(taken), (_travel(formats.read(out)), _travel(taken))


def test_frames_that_squeeze_a_long_take_give_one_clip_and_its_pieces_are_bounded_together(tmp_path):
    """--frames N far under a long take's own frames gave each piece a few frames (a 650-s walk in 176 frames, 2 a
    piece: 194 m in 5.9 s): under a third it is one clip of the model's kind (`squeezed`). And the 250,000-frame
    bound was checked per piece: --fps 2000 on a 239-s take wrote 493,678 frames. Its pieces' frames are bounded
    together."""
    from dlord.formats.errors import FormatError
    from dlord.models.stylizer import Stylizer

    engine = Engine.load(None)
    taken = _long_walk(engine, tmp_path / "long.csv")
    clip = engine.prepare(taken)
    ((kept,),) = Stylizer(engine, frames=taken.n_frames).stylize([(["elderly"], None, clip)])
    ((squeezed,),) = Stylizer(engine, frames=taken.n_frames // 4).stylize([(["elderly"], None, clip)])
    assert kept.pieces > 1 and squeezed.pieces == 1 and len(squeezed.positions) == taken.n_frames // 4
    ((plain,),) = Stylizer(engine).stylize([(["elderly"], None, clip)])
    bound = Stylizer(engine, max_frames=len(plain.positions) - 1)  # (each piece under it, the whole over it)
    with pytest.raises(FormatError, match="at most"):
        bound.stylize([(["elderly"], None, clip)])


KICKS = FIXTURES / "bvh" / "dataset-1_kick_normal_001.bvh"  # (three kicks on the spot, 4.4 s apart)


def _kicks(motion) -> int:
    """How many times a foot is raised high: peaks of the higher ankle's height, at least half its largest rise
    above its usual, 0.4 s apart."""
    from scipy.signal import find_peaks

    names, up = motion.joint_names, "xyz".index(motion.up_axis)
    height = motion.positions[:, [names.index("Foot_L"), names.index("Foot_R")], up].max(axis=1)
    height = height - np.percentile(height, 5)
    peaks, _ = find_peaks(height, height=0.5 * height.max(), prominence=0.3 * height.max(),
                          distance=int(0.4 * motion.fps))
    return len(peaks)


def test_a_take_of_a_repeated_action_keeps_its_repetitions(tmp_path, monkeypatch):
    """One generated clip is one take of the style: Bandai-Namco's take of three kicks restyled proud (a style
    learnt from Xia's single kicks) came out as one proud kick in 2.5 s. A repeated action on the spot whose
    output as one clip would be shorter than one of its repetitions is played once a repetition
    (`repeated_takes`)."""
    from dlord.models.stylizer import Stylizer

    assert _kicks(formats.read(KICKS)) == 3
    out = tmp_path / "proud.bvh"
    result = run("stylize", "--style", "proud", "--content", KICKS, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    written = formats.read(out)
    assert info["repetitions"] == 3 and written.n_frames % 3 == 0, info
    assert _kicks(written) == 3
    stylizer = Stylizer(Engine.load(None))  # each kick its own AU draw, not one clip played three times; the
    # first the plain output's
    codes, _ = stylizer.encode_jobs([(["proud"], None, stylizer.engine.prepare(formats.read(KICKS)))] * 3)
    plain, drawn = stylizer.with_au(codes, samples=2), stylizer.with_au(codes, samples=2, repetition=np.arange(3))
    assert np.array_equal(drawn.au[:2], plain.au[:2]) and len(np.unique(drawn.au, axis=0)) == 6
    line = run("stylize", "--style", "proud", "--content", KICKS, "-o", tmp_path / "line.bvh")
    assert "its 3 repetitions, each at the style's duration for the action" in line.output, line.output
    kept = run("stylize", "--style", "proud", "--content", KICKS, "-o", tmp_path / "kept.bvh", "--json",
               "--duration", "content")  # (the take's own length: one clip over it, not three takes' worth)
    assert kept.exit_code == 0 and "repetitions" not in json.loads(kept.stdout)[0], kept.output
    assert formats.read(tmp_path / "kept.bvh").n_frames == formats.read(KICKS).n_frames
    residual = run("stylize", "--style", "proud", "--content", KICKS, "-o", tmp_path / "residual.bvh", "--json",
                   "--transfer", "residual")  # (the take is its base: its own kicks, not three copies of it)
    assert residual.exit_code == 0 and "repetitions" not in json.loads(residual.stdout)[0], residual.output
    monkeypatch.setattr(Stylizer, "repeated_takes", lambda *args: {})  # (as one clip, as before)
    once = run("stylize", "--style", "proud", "--content", KICKS, "-o", tmp_path / "once.bvh", "--json")
    assert once.exit_code == 0 and "repetitions" not in json.loads(once.stdout)[0], once.output
    single = formats.read(tmp_path / "once.bvh")
    assert written.n_frames == 3 * single.n_frames and _kicks(single) == 1


def test_a_long_take_of_a_repeated_action_keeps_its_repetitions(tmp_path):
    """A take longer than the model's clips was cut in pieces before its repetitions were read: the take of kicks
    laid end to end twice (23.8 s, six kicks) restyled proud came out 4.2 s with two. Its action is read from its
    first round (`section`), whose own kicks count too (`repeats_of`): six kicks."""
    taken = formats.read(KICKS)
    twice = replace(taken, positions=np.concatenate([taken.positions] * 2), skeleton=None, rotations=None)
    formats.write(twice, tmp_path / "kicks2.csv")
    result = run("stylize", "--style", "proud", "--content", tmp_path / "kicks2.csv", "-o", tmp_path / "out.csv",
                 "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    written = formats.read(tmp_path / "out.csv")
    assert info["repetitions"] == 6 and _kicks(written) == 6, (info, _kicks(written))


def test_only_an_action_repeated_on_the_spot_is_played_once_a_repetition(tmp_path):
    """A walk's strides repeat too, but each goes on (`repetitions`: 1; a long walk is cut in pieces instead); a
    still pose repeats nothing; a style whose one clip of the kicks lasts longer than a kick (the take's own,
    normal: 14 s) keeps them in one clip."""
    from dlord.models.stylizer import Stylizer

    engine = Engine.load(None)
    stylizer = Stylizer(engine)
    kicks = engine.prepare(formats.read(KICKS))
    assert stylizer.repetitions(kicks)[0] == 3
    walk = formats.read(CONTENT)
    root = walk.joint_names.index("Hips")
    lap = walk.positions.copy()
    lap[..., [0, 2]] += (walk.positions[-1, root] - walk.positions[0, root] + walk.positions[-1, root]
                         - walk.positions[-2, root])[[0, 2]]  # (the second lap goes on from where the first ended)
    assert stylizer.repetitions(engine.prepare(replace(walk, positions=np.concatenate([walk.positions, lap]),
                                                       skeleton=None, rotations=None)))[0] == 1
    pose = formats.read(KICKS)
    still = replace(pose, positions=np.repeat(pose.positions[:1], pose.n_frames, axis=0), skeleton=None,
                    rotations=None)
    assert stylizer.repetitions(engine.prepare(still))[0] == 1
    ((normal,), (proud,)) = stylizer.stylize([(["normal"], None, kicks), (["proud"], None, kicks)])
    assert (normal.pieces, normal.repeated) == (1, False) and (proud.pieces, proud.repeated) == (3, True)


def test_an_output_that_leaves_a_content_on_the_spot_is_warned_of(tmp_path):
    """An action the model does not know reads as one it knows: Mixamo's turn on the spot (its root 0.01 m from
    where it starts, 0.9 m at most) reads as walk-turn-left, and restyled proud its output walks 7.5 m. Nothing
    said so; a one-line warning does now, and --json has how far each goes. A walk, one there and back, and
    Bandai-Namco's kicks on the spot are not warned of."""
    turn = FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh"
    result = run("stylize", "--style", "proud", "--content", turn, "-o", tmp_path / "turn.bvh", "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    assert info["leaves_the_spot"] and info["content_reach_m"] < 1.0 and info["reach_m"] > 2.0, info
    assert "its content stays within" in result.stderr and "dlord encode" in result.stderr, result.stderr
    walk = formats.read(CONTENT)  # (a walk there and back ends where it started, but goes somewhere)
    there_and_back = replace(walk, positions=np.concatenate([walk.positions, walk.positions[::-1]]), skeleton=None,
                             rotations=None)
    formats.write(there_and_back, tmp_path / "back.csv")
    for content in (CONTENT, KICKS, tmp_path / "back.csv"):
        quiet = run("stylize", "--style", "proud", "--content", content, "-o", tmp_path / "other.bvh", "--json",
                    "--force")
        assert quiet.exit_code == 0 and not json.loads(quiet.stdout)[0]["leaves_the_spot"], quiet.output
        assert "stays within" not in quiet.stderr


def test_period_finds_the_lag_a_motion_repeats_at():
    from dlord.formats.body.geometry import period

    t = np.arange(200)
    repeated = np.stack([np.sin(2 * np.pi * t / 40), np.cos(2 * np.pi * t / 40) ** 3], axis=1)
    lag, r = period(repeated)
    assert lag == 40 and r > 0.99
    assert period(np.stack([t, t ** 2], axis=1).astype(float))[1] < 0.0  # (a motion that goes on, never back)
    assert period(np.ones((50, 3))) == (0, 0.0)  # (nothing moves)
    noisy = repeated + np.random.default_rng(0).normal(0, 1.0, repeated.shape)
    assert period(noisy)[1] < 0.8


def test_sample_k_of_a_seed_is_the_same_whatever_the_count(tmp_path):
    """AU samples were drawn from one stream (every z, then every noise), so `sample -n 1` and `-n 3` wrote
    different first clips and `stylize --samples 2`'s first output was not the plain command's: sample k of a seed
    is now its own stream, the first the seed's."""
    engine = Engine.load(None)
    np.testing.assert_array_equal(engine.au_codes("sample", 3, 7)[:1], engine.au_codes("sample", 1, 7))
    three = engine.au_codes("sample", 3, 7)
    assert len({row.tobytes() for row in three}) == 3
    np.testing.assert_array_equal(three[2:], engine.au_codes("sample", 4, 7)[2:3])
    written = {}
    for n in ("1", "3"):
        assert run("sample", "--class", "elderly", "--content", "walk", "-n", n, "--seed", "7", "-o", tmp_path / n,
                   "--format", "npz").exit_code == 0
        written[n] = formats.read(tmp_path / n / "elderly_walk_000.npz").positions
    np.testing.assert_allclose(written["1"], written["3"], atol=1e-5)  # (metres; a batch of 3 rounds otherwise)
    one, two = tmp_path / "one.npz", tmp_path / "two.npz"
    assert run("stylize", "--style", "elderly", "--content", CONTENT, "-o", one, "--seed", "3").exit_code == 0
    assert run("stylize", "--style", "elderly", "--content", CONTENT, "-o", two, "--seed", "3",
               "--samples", "2").exit_code == 0
    np.testing.assert_allclose(formats.read(one).positions, formats.read(tmp_path / "two_s0.npz").positions,
                               atol=1e-3)  # (cm)
    assert not np.allclose(formats.read(one).positions, formats.read(tmp_path / "two_s1.npz").positions)


def test_duration_content_cuts_a_walk_at_the_styles_tempo(tmp_path):
    """--duration content played the model's 12-s elderly walk in the Xia walk's 2.7 s: steps 4.5x too fast, the
    stance foot at 0.66 m/s (the content's 0.03). A clip that goes somewhere (`Placement.travels`) now takes the
    style's tempo, cut to its own length; a punch on the spot is still played in its length, whole."""
    from dlord.models.stylizer import Placement

    engine = Engine.load(None)
    punch = FIXTURES / "bvh" / "neutral_18_000.bvh"
    assert Placement.of(engine.prepare(formats.read(CONTENT))).travels(engine)
    assert not Placement.of(engine.prepare(formats.read(punch))).travels(engine)
    out = tmp_path / "kept.bvh"
    result = run("stylize", "--style", "elderly", "--content", CONTENT, "--duration", "content", "-o", out)
    assert result.exit_code == 0, result.output
    slide, grounded = _stance_slide(out)
    assert formats.read(out).n_frames == formats.read(CONTENT).n_frames and slide < 0.05 and grounded > 0.9


def test_a_style_that_floats_over_a_walk_stands_on_its_feet(tmp_path):
    """The styles learnt from a few short Xia takes float: restyled sexy, the Xia walk's output had no foot within
    4 cm of the floor on 70 % of its frames (the content: none), its lowest foot 7 cm up (median). The written file
    now stands on its feet (`on_the_ground`), while --no-fix-feet writes the generated clip as it is."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit

    def lowest(path):  # each frame's lowest foot joint above its floor, metres
        motion = formats.read(path)
        indices = map_joints(motion).indices
        feet = [indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
        height = motion.positions[:, feet, 1] * metres_per_unit(motion.units)  # (Y-up)
        return (height - np.percentile(height, 2, axis=0)).min(axis=1)

    heights = {}
    for feet in ("--fix-feet", "--no-fix-feet"):
        out = tmp_path / f"{feet}.bvh"
        assert run("stylize", "--style", "sexy", "--content", CONTENT, "-o", out, "-q", feet).exit_code == 0
        heights[feet] = lowest(out)
    assert np.median(lowest(CONTENT)) < 0.01 and (lowest(CONTENT) > 0.04).mean() == 0
    assert np.median(heights["--no-fix-feet"]) > 0.05 and (heights["--no-fix-feet"] > 0.04).mean() > 0.5
    assert np.median(heights["--fix-feet"]) < 0.03 and (heights["--fix-feet"] > 0.04).mean() < 0.1


def test_a_run_restyled_does_not_sink_a_foot_into_the_floor(tmp_path):
    """The Xia run (a test take) restyled proud: the generator put the stance foot 18 cm under the floor for 0.3 s
    (--no-fix-feet writes it so); the written file's feet now stay on it, the leg bent onto it
    (`out_of_the_floor`)."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.motion import metres_per_unit
    from dlord.formats.body.contacts import floor_height

    content = formats.read(FIXTURES / "bvh" / "neutral_13_000.bvh")
    feet = [map_joints(content).indices[j] for j in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
    floor = floor_height(content.positions, feet, 1)
    deepest = {}
    for option in ("--fix-feet", "--no-fix-feet"):
        out = tmp_path / f"{option}.bvh"
        result = run("stylize", "--style", "proud", "--content", content.source, "-o", out, "-q", option)
        assert result.exit_code == 0, result.output
        motion = formats.read(out)
        deepest[option] = float((motion.positions[:, feet, 1].min() - floor) * metres_per_unit(motion.units))
    assert deepest["--no-fix-feet"] < -0.1 and deepest["--fix-feet"] > -0.03, deepest


def test_the_floor_of_a_clip_with_a_foot_marker_missing_is_its_other_feet():
    """`floor_height` reads every frame a foot point was seen in: a toe marker missing for the whole take (or a while)
    leaves the other foot points' floor, not NaN (which left the output ungrounded)."""
    from dlord.formats.body.contacts import floor_height

    clip = np.zeros((100, 3, 3), np.float32)
    clip[:, 0, 2] = 2.0  # an ankle 2 above the floor
    clip[:, 1, 2] = np.nan  # its toe never recorded
    clip[:30, 2, 2] = np.nan  # the other ankle missing for 30 frames, else on the floor's 0
    assert floor_height(clip, [0, 1, 2], 2) == pytest.approx(0.0)
    clip[:, 2, 2] = np.nan
    assert floor_height(clip, [0, 1, 2], 2) == pytest.approx(2.0)
    assert np.isnan(floor_height(clip, [1, 2], 2))


@pytest.mark.parametrize("stored", ["csv", "c3d", "trc"])
def test_a_rig_stored_as_positions_keeps_every_point_in_a_position_output(tmp_path, stored):
    """A Mixamo rig as a CSV of joints or a C3D / TRC with its tree (no channels to solve onto) is content: the
    output carries all 70 points (fingers, clavicles, toe ends), names, order and tree, none missing; its bones keep
    their lengths (each one exactly: the test below). It carried the 19
    canonical joints only. Every bone to a point that is no canonical joint is the content's own length: fingers
    were 2.6 % short (their mean place in the forearm's frames is pulled towards the wrist they swing about)."""
    rig = tmp_path / f"mixamo.{stored}"
    assert run("convert", FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh", "-o", rig, "-q").exit_code == 0
    out = tmp_path / f"out.{stored}"
    result = run("stylize", "--style", "proud", "--content", rig, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    content, written = formats.read(rig), formats.read(out)
    assert written.joint_names == content.joint_names and len(written.joint_names) == 70
    np.testing.assert_array_equal(written.parents, content.parents)
    assert np.isfinite(written.positions).all()
    bone = lambda m: np.linalg.norm(m.positions[:, 1:] - m.positions[:, m.parents[1:]], axis=-1)  # noqa: E731
    real = bone(content).mean(0) > 0.5  # cm (the rig has a bone of no length)
    out_bones, content_bones = bone(written)[:, real], bone(content)[:, real]
    assert (out_bones.std(0) / out_bones.mean(0)).max() < 0.05
    assert np.median(np.abs(out_bones.mean(0) / content_bones.mean(0) - 1)) < 0.01
    from dlord.formats.body.humanoid import map_joints

    attached = real & ~np.isin(np.arange(1, 70), list(map_joints(content).indices.values()))
    assert attached.sum() > 40  # fingers, eyes, head top, clavicles, toe ends
    np.testing.assert_allclose(bone(written)[:, attached], np.broadcast_to(bone(content)[:1, attached],
                                                                           (written.n_frames, attached.sum())),
                               rtol=1e-4)


@pytest.mark.parametrize("rig,stored", [("bvhpython_test_freebvh.bvh", "csv"), ("pybvh_test1.bvh", "trc")])
def test_a_rig_stored_as_positions_keeps_every_bone_between_its_joints(tmp_path, rig, stored):
    """A point between two placed ones, whose child is a canonical joint (Mixamo's clavicle before the arm, the
    HumanIK Spine the body skips between Hips and Spine1, its Neck1), keeps both bones at the rig's lengths: placed
    from its parent alone, the bone to its child took the body's pose (HumanIK TRC Spine -> Spine1: 4.45 in, written
    2.6 to 13.3 in; Mixamo's clavicle -> arm 12.9 cm, written up to 13.9)."""
    path = tmp_path / f"rig.{stored}"
    assert run("convert", FIXTURES / "rigs" / rig, "-o", path, "-q").exit_code == 0
    out = tmp_path / f"out.{stored}"
    result = run("stylize", "--style", "elderly", "--content", path, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    content, written = formats.read(path), formats.read(out)
    np.testing.assert_array_equal(written.parents, content.parents)
    bones = lambda m: np.linalg.norm(m.positions[:, 1:] - m.positions[:, m.parents[1:]], axis=-1)  # noqa: E731
    np.testing.assert_allclose(bones(written), np.broadcast_to(bones(content)[:1], (written.n_frames,
                                                                                     len(content.parents) - 1)),
                               rtol=1e-4, atol=1e-4)


def test_a_rig_stored_as_positions_with_gaps_is_content(tmp_path):
    """A CSV of a rig's joints with a gap in a mapped joint (the left knee, 10 frames) is filled as a marker file's
    joint centres are: it stopped stylize ('positions contain NaN or infinite values (fill gaps first)', an option
    stylize does not have). A point missing in every frame (a finger) stays missing in the output, and numpy's
    'All-NaN slice' / 'Mean of empty slice' warnings no longer print source lines on stderr."""
    rig = formats.read(FIXTURES / "rigs" / "bvhpython_test_freebvh.bvh")
    positions = rig.positions.copy()
    knee, finger = (rig.joint_names.index(n) for n in ("mixamorig:LeftLeg", "mixamorig:RightHandIndex2"))
    positions[10:20, knee] = np.nan
    positions[:, finger] = np.nan
    gappy = tmp_path / "gappy.csv"
    formats.write(Motion(positions, rig.joint_names, rig.parents, rig.fps, rig.units, rig.up_axis), gappy)
    out = tmp_path / "out.csv"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run("stylize", "--style", "elderly", "--content", gappy, "-o", out, "-q")
        info = run("info", gappy)
    assert result.exit_code == 0, result.output
    assert info.exit_code == 0, info.output
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    written = formats.read(out)
    missing = np.isnan(written.positions).any(-1)
    assert missing[:, finger].all() and not np.delete(missing, finger, axis=1).any()
    positions[:, knee] = np.nan  # a joint the body needs, never seen: named, not 'positions contain NaN'
    formats.write(Motion(positions, rig.joint_names, rig.parents, rig.fps, rig.units, rig.up_axis), gappy)
    result = run("stylize", "--style", "elderly", "--content", gappy, "-o", out, "-q", "--force")
    assert result.exit_code == 1
    assert result.stderr.strip() == f"dlord: error: {gappy}: mixamorig:LeftLeg (left_knee) has no position in any " \
                                    "frame", result.stderr


def test_model_selection_and_bad_models(tmp_path, monkeypatch):
    fake = tmp_path / "evil.dlord"
    import pickle

    class Payload:
        def __reduce__(self):
            return (print, ("pwned",))

    fake.write_bytes(pickle.dumps(Payload()))
    result = run("stylize", "--style", STYLE, "--content", CONTENT, "--model", fake, "-o", tmp_path / "x.csv")
    assert result.exit_code == 1 and "evil.dlord" in result.output
    monkeypatch.setenv("DLORD_MODEL", str(tmp_path / "missing.dlord"))
    result = run("encode", STYLE)
    assert result.exit_code == 1 and "missing.dlord" in result.output and "DLORD_MODEL" in result.output
    monkeypatch.setenv("DLORD_MODEL", str(DEFAULT_MODEL))
    shutil.copy(DEFAULT_MODEL, tmp_path / "copy.dlord")
    assert run("encode", STYLE, "--model", tmp_path / "copy.dlord").exit_code == 0


def test_encode_names_labels_and_writes_codes(tmp_path):
    result = run("encode", *sorted(EXAMPLES.glob("*.bvh")), "--json", "-o", tmp_path / "codes.h5")
    assert result.exit_code == 0, result.output
    clips = json.loads(result.stdout)["clips"]
    assert len(clips) == 6
    for clip in clips:
        assert 0 < clip["class_confidence"] <= 1 and 0 < clip["content_confidence"] <= 1
        assert len(clip["class_code"]) > 0
    # the action, one of 25, on two rigs (the built-in model finds the walks, the run and the jump; the 0.7-s Xia
    # punch and kick read as other actions)
    actions = [Path(c["file"]).stem.split("_")[1] for c in clips]
    assert sum(c["content"] == a for c, a in zip(clips, actions)) >= 4
    import h5py

    with h5py.File(tmp_path / "codes.h5") as f:
        assert f["class"].shape[0] == 6 and f["nearest_class"].shape == (6,)


def test_encode_names_clips_of_one_name_by_their_paths(tmp_path):
    """A user's layout angry/walk/take1.bvh, old/walk/take1.bvh: each row says which clip it is (all read
    'take1.bvh' before)."""
    for style in ("angry", "old"):
        (tmp_path / style / "walk").mkdir(parents=True)
        shutil.copy(CONTENT, tmp_path / style / "walk" / "take1.bvh")
    clips = [tmp_path / "angry" / "walk" / "take1.bvh", tmp_path / "old" / "walk" / "take1.bvh"]
    result = run("encode", *clips, "--threads", 1)
    assert result.exit_code == 0, result.output
    assert [line.split()[0] for line in result.stdout.splitlines()] == [str(c) for c in clips]
    alone = run("encode", clips[0], STYLE, "--threads", 1)
    assert [line.split()[0] for line in alone.stdout.splitlines()] == ["take1.bvh", STYLE.name]


def test_sample_from_labels_and_files(tmp_path):
    listing = run("sample", "--list-labels", "--json")
    labels = json.loads(listing.stdout)
    assert "elderly" in labels["classes"] and "walk" in labels["contents"]
    result = run("sample", "--class", "elderly", "--content", "walk", "-n", "2", "-o", tmp_path, "--seed", "4",
                 "--format", "bvh")
    assert result.exit_code == 0, result.output
    a, b = (formats.read(tmp_path / f"elderly_walk_00{k}.bvh") for k in range(2))
    assert a.n_joints == 19 and not np.allclose(a.positions, b.positions)  # on the canonical body, in metres
    assert a.units == "m" and 1.0 < np.ptp(a.positions[0, :, 2]) < 2.1  # floor to head joint
    result = run("sample", "--class", EXAMPLES / "old_kick.bvh", "--content", "walk", "-n", "1", "-o", tmp_path,
                 "--format", "csv")
    assert result.exit_code == 0 and (tmp_path / "old-kick_walk_000.csv").exists()
    bad = run("sample", "--class", "elvish", "--content", "walk")
    assert bad.exit_code == 1 and "elvish" in bad.output and "elderly" in bad.output


def test_label_samples_stand_on_the_ground_plane(tmp_path):
    """A sample from labels has no content clip's floor: it stands on its own frame's, height 0 (its root had been
    put at the origin: the feet 0.86 m under the floor, the hips on it)."""
    from dlord.formats.body.contacts import floor_height

    result = run("sample", "--class", "elderly", "--content", "walk", "-n", "1", "-o", tmp_path, "--format", "csv")
    assert result.exit_code == 0, result.output
    motion = formats.read(tmp_path / "elderly_walk_000.csv")
    feet = [motion.joint_names.index(n) for n in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
    assert motion.units == "m" and motion.up_axis == "z"
    assert abs(floor_height(motion.positions, feet, 2)) < 0.01
    assert 0.6 < np.median(motion.positions[:, motion.joint_names.index("pelvis"), 2]) < 1.2


def test_a_label_sample_of_a_walk_stands_on_its_feet(tmp_path):
    """A label sample has no content clip to say how often its feet touch the floor: without it (`Gait()`) none was
    put on its feet, and the styles learnt from a few short Xia takes floated (a proud walk had a foot within 3 cm
    of the floor on 29-53 % of frames, real walks on all). Its content label's takes, as the model reconstructs
    them, say it (`Stylizer.label_gait`), and the sample goes through stylize's floor and feet as an output of a
    real walk does."""
    from dlord.formats.body.contacts import floor_height
    from dlord.models.output import Gait
    from dlord.models.stylizer import STANDING, Stylizer

    stylizer = Stylizer(Engine.load(None), skeleton="generated")
    assert stylizer.label_gait("walk").grounded > STANDING and stylizer.label_gait("jump") == Gait()
    result = run("sample", "--class", "proud", "--content", "walk", "-n", "3", "-o", tmp_path, "--format", "npz")
    assert result.exit_code == 0, result.output
    shares = []
    for k in range(3):
        motion = formats.read(tmp_path / f"proud_walk_{k:03d}.npz")
        feet = [motion.joint_names.index(n) for n in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
        lowest = motion.positions[:, feet, 2].min(axis=1) - floor_height(motion.positions,
                                                                         list(range(len(motion.joint_names))), 2)
        shares.append(float((lowest <= 0.03).mean()))
    assert min(shares) > 0.6 and np.mean(shares) > 0.7, shares


def test_a_label_sample_of_a_jump_keeps_its_flight(tmp_path, monkeypatch):
    """A jump's takes leave the floor (`Stylizer.label_gait`: under `STANDING`, `Gait()`): a jump sampled from labels
    is not put on its feet (`on_the_ground` would pull its flight down); its heights are the generated ones."""
    import dlord.models.output as output

    heights = []
    for hovering in (output.HOVERING, np.inf):
        monkeypatch.setattr(output, "HOVERING", hovering)
        out = tmp_path / str(hovering)
        assert run("sample", "--class", "elderly", "--content", "jump", "-n", "1", "-o", out,
                   "--format", "npz").exit_code == 0
        heights.append(formats.read(out / "elderly_jump_000.npz").positions[..., 2])
    np.testing.assert_array_equal(heights[0], heights[1])
    assert heights[0].min(axis=1).max() - np.percentile(heights[0].min(axis=1), 10) > 0.1  # (it leaves the floor)


def test_stylize_runs_from_a_fresh_process(tmp_path):
    """The console script end to end, as the README's main job runs it."""
    out = tmp_path / "o.bvh"
    proc = subprocess.run([sys.executable, "-m", "dlord.cli.main", "stylize", "--style", str(STYLE), "--content",
                           str(CONTENT), "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and out.exists()


def test_default_smoothing_removes_the_generator_jitter(tmp_path):
    """Raw generator output jitters (DESIGN.md §10); the default --smooth brings the plain command's walk to the
    content clip's acceleration (measured: 1.66x raw, 0.97x smoothed)."""
    real = formats.read(CONTENT)

    def acceleration(motion):
        return np.linalg.norm(np.diff(motion.positions, 2, axis=0), axis=-1).mean()

    ratios = {}
    for sigma in ("0", "auto"):
        out = tmp_path / f"s{sigma}.npz"
        assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", out, "--smooth", sigma,
                   "--au", "zero").exit_code == 0
        ratios[sigma] = acceleration(formats.read(out)) / acceleration(real.subset(formats.read(out).joint_names))
    assert ratios["auto"] < 1.2 and ratios["0"] > 1.4 * ratios["auto"], ratios


@pytest.fixture
def tall_style(tmp_path):
    """The neutral jump on a body 1.2x as large (every offset and the root path scaled)."""
    motion = formats.read(STYLE)
    motion.skeleton.offsets = motion.skeleton.offsets * 1.2
    motion.translations = motion.translations * 1.2
    path = tmp_path / "tall_jump.bvh"
    formats.write(motion, path)
    return path


def test_skeleton_choice_sets_the_written_body(tmp_path, tall_style):
    from dlord.formats.body.geometry import body_lengths

    content = formats.read(CONTENT)
    tall = formats.read(tall_style)
    written = {}
    for choice in ("generated", "style", "content"):
        out = tmp_path / f"{choice}.bvh"
        result = run("stylize", "--style", tall_style, "--content", CONTENT, "-o", out, "--skeleton", choice,
                     "--duration", "content")
        assert result.exit_code == 0, result.output
        written[choice] = formats.read(out)
    np.testing.assert_allclose(written["content"].skeleton.offsets, content.skeleton.offsets, atol=1e-5)
    np.testing.assert_allclose(written["style"].skeleton.offsets, tall.skeleton.offsets, atol=1e-5)
    assert not np.allclose(written["generated"].skeleton.offsets, content.skeleton.offsets, atol=1e-3)
    for choice, motion in written.items():  # every choice keeps B's topology and timing
        assert motion.joint_names == content.joint_names and motion.n_frames == content.n_frames
    # position outputs: the chosen body's bone lengths (on the rig's joints: solved onto the BVH rig)
    for choice, source in (("style", tall), ("content", content)):
        out = tmp_path / f"{choice}.npz"
        assert run("stylize", "--style", tall_style, "--content", CONTENT, "-o", out, "--skeleton",
                   choice).exit_code == 0
        got = body_lengths(formats.read(out).positions, content.parents)
        want = body_lengths(source.positions, source.parents)
        np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)


def test_skeleton_style_of_a_marker_clip_is_the_content_rig_on_its_bones(tmp_path):
    """A style clip of markers (the style BVH written as CSV) has no skeleton to write: the BVH is the content
    clip's rig with the style's measured bones, as the style BVH itself gives them."""
    from dlord.formats.body.geometry import body_lengths

    csv_style = tmp_path / "jump.csv"
    formats.write(formats.read(STYLE), csv_style)
    for style, out in ((csv_style, tmp_path / "from_csv.bvh"), (STYLE, tmp_path / "from_bvh.bvh")):
        assert run("stylize", "--style", style, "--content", CONTENT, "-o", out, "--skeleton", "style",
                   "--au", "zero").exit_code == 0
    from_csv, from_bvh, content = (formats.read(p) for p in (tmp_path / "from_csv.bvh", tmp_path / "from_bvh.bvh",
                                                             CONTENT))
    assert from_csv.joint_names == content.joint_names
    np.testing.assert_allclose(body_lengths(from_csv.positions, content.parents),
                               body_lengths(from_bvh.positions, from_bvh.parents), rtol=0.02, atol=0.02)


def test_skeleton_style_of_joint_positions_fits_another_rig(tmp_path):
    """A style clip of joint positions (a Xia BVH written as CSV) has no rig: the content's HumanIK rig carries its
    bones, on the content rig's own shape (where it puts its chest and neck). On the style's shape it was solved
    6.2 cm off on average, 19.6 cm at most (0.2 / 2.5 cm on its own shape)."""
    from dlord.formats.body.humanoid import map_joints

    style, rig, out = tmp_path / "punch.csv", FIXTURES / "rigs" / "pybvh_test1.bvh", tmp_path / "out.bvh"
    formats.write(formats.read(EXAMPLES / "angry_punch.bvh"), style)
    result = run("stylize", "--style", style, "--content", rig, "-o", out, "--skeleton", "style", "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    assert info["ik_error_mean_cm"] < 0.5 and info["ik_error_max_cm"] < 4, info

    def limbs(path):
        motion = formats.read(path)
        at, p = map_joints(motion).indices, motion.positions * motion.metres_per_unit()
        return np.array([np.median(np.linalg.norm(p[:, at[a]] - p[:, at[b]], axis=-1)) for a, b in (
            ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_shoulder", "right_elbow"))])

    np.testing.assert_allclose(limbs(out), limbs(style), rtol=0.02)  # the style's bones


def test_skeleton_style_of_several_style_clips_is_the_first_ones_rig_and_body(tmp_path):
    """--skeleton style with a Xia and a Bandai-Namco style clip: the output is written on the first clip's rig at
    its offsets, and so on its body; the two bodies' weighted mean had been solved onto that rig 5 cm off on average,
    15 cm at most."""
    first, out = EXAMPLES / "neutral_jump.bvh", tmp_path / "out.bvh"
    result = run("stylize", "--style", first, "--style", EXAMPLES / "elderly_walk.bvh", "--content", CONTENT,
                 "-o", out, "--skeleton", "style", "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    assert info["ik_error_mean_cm"] < 0.1 and info["ik_error_max_cm"] < 0.5, info
    written, rig = formats.read(out), formats.read(first)
    assert written.joint_names == rig.joint_names
    np.testing.assert_allclose(written.skeleton.offsets, rig.skeleton.offsets, atol=1e-5)


def test_marker_model_writes_bvh_on_a_skeleton_built_from_the_pose(tmp_path):
    """A model trained on joint positions with bones but no BVH (MHAD skeletal CSV) still writes BVH: the rest
    pose comes from the body --skeleton names, and the file re-reads with the model's joints and timing."""
    from dlord.formats.datasets.cache import load_cache
    from dlord.models.train import train

    clip = FIXTURES / "markers" / "skl_s01_a01_r01_pos_head150.csv"
    (tmp_path / "mhad").mkdir()
    for k in (1, 2):  # two MHAD-named copies: the mhad layout labels them s01 / a01
        shutil.copy(clip, tmp_path / "mhad" / f"skl_s01_a01_r0{k}_pos.csv")
    assert run("preprocess", tmp_path / "mhad", "-o", tmp_path / "m.h5", "--frames", 64, "--workers", 1,
               "--quiet").exit_code == 0
    small = {"class_dim": 8, "content_dim": 8, "au_dim": 4, "mlp_hidden": 16, "fc_mult": 2,
             "encoder_channels": (8, 8, 16, 16, 16, 16), "encoder_fc": 16}
    bundle = train(load_cache(tmp_path / "m.h5"), tmp_path / "run", preset="quick", epochs={"1": 3, "2a": 2, "2b": 2},
                   model_overrides=small, device="cpu")
    source = formats.read(clip)
    joint_map = tmp_path / "map.csv"  # (a model of one rig's joints reads clips by name: said, not ignored)
    joint_map.write_text("head,Head\n")
    for choice in ("generated", "content"):
        out = tmp_path / f"{choice}.bvh"
        result = run("stylize", "--model", bundle, "--style", clip, "--content", clip, "-o", out,
                     "--skeleton", choice, "--json", "--joint-map", joint_map)
        assert result.exit_code == 0, result.output
        assert f"--joint-map {joint_map}: not used: this model reads clips by its training rig's joint names" \
            in result.stderr
        motion = formats.read(out)
        assert motion.joint_names == source.joint_names and motion.n_frames == source.n_frames
        assert motion.skeleton.channels[0][:3] == ["Xposition", "Yposition", "Zposition"]
    result = run("encode", "--model", bundle, clip, "--joint-map", joint_map)  # encode says it as stylize does
    assert result.exit_code == 0 and f"--joint-map {joint_map}: not used: this model reads" in result.stderr
    # --skeleton content: the rest pose is the content clip's first frame, so the offsets are its bone vectors
    written = formats.read(tmp_path / "content.bvh").skeleton.offsets
    first = source.positions[0].astype(np.float64)
    has_parent = source.parents >= 0
    expected = np.where(has_parent[:, None], first - first[np.maximum(source.parents, 0)], 0.0)
    np.testing.assert_allclose(written[has_parent], expected[has_parent], atol=1e-3)


def test_render_draws_style_content_and_output(tmp_path):
    from PIL import Image

    gif = tmp_path / "cmp.gif"
    result = run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "o.bvh", "--render", gif)
    assert result.exit_code == 0, result.output
    with Image.open(gif) as im:
        width, height = im.size
        assert width == 3 * height  # three panels side by side: style | content | output
        assert im.n_frames >= 30
    bad = run("stylize", "--pairs", "-", "--render", gif, input=f"{STYLE},{CONTENT}\n")
    assert bad.exit_code != 0 and "--render" in bad.output


def test_the_library_stylizes_without_the_command_line(engine, tmp_path):
    """`Stylizer` is the whole pipeline: the library alone writes what `dlord stylize` writes."""
    from dlord.models.stylizer import Stylizer

    assert run("stylize", "--style", STYLE, "--content", CONTENT, "-o", tmp_path / "cli.bvh").exit_code == 0
    stylizer = Stylizer(engine)
    style, content = engine.prepare(formats.read(STYLE)), engine.prepare(formats.read(CONTENT))
    [[out]] = stylizer.stylize([([style], None, content)])
    info, written = stylizer.write(out, str(tmp_path / "lib.bvh"))
    assert (tmp_path / "lib.bvh").read_bytes() == (tmp_path / "cli.bvh").read_bytes()
    assert info["frames"] == written.n_frames and written.skeleton.names == formats.read(CONTENT).skeleton.names


def test_encode_json_lists_skipped_files_and_warns_on_poses(tmp_path):
    """A file that cannot be read is listed under "skipped" with its reason; a 1-frame pose gets a warning."""
    from dataclasses import replace

    pose = replace(formats.read(CONTENT), source="")
    pose = replace(pose, positions=pose.positions[:1], rotations=pose.rotations[:1],
                   translations=pose.translations[:1])
    formats.write(pose, tmp_path / "tpose.bvh")
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    result = run("encode", STYLE, tmp_path / "tpose.bvh", tmp_path / "broken.bvh", "--json")
    assert result.exit_code == 1  # one file failed
    report = json.loads(result.stdout)
    assert [s["file"] for s in report["skipped"]] == [str(tmp_path / "broken.bvh")]
    assert report["skipped"][0]["reason"]
    by_file = {Path(c["file"]).name: c for c in report["clips"]}
    assert "warning" in by_file["tpose.bvh"] and "1 frame" in by_file["tpose.bvh"]["warning"]
    assert "warning" not in by_file[STYLE.name]


def test_a_take_of_any_length_is_restyled_in_pieces(tmp_path):
    """A take of more than 30,000 frames was restyled whole, as one ~12-s clip (its output was held whole through the
    inverse kinematics: a 212,880-frame BVH peaked at 2.4 GB in pieces), with a warning: a 248-s take at 120 fps kept
    its length, a 253-s one lost 95 % of its route. Every long take is restyled in pieces now, its output's inverse
    kinematics onto its rig walked a window of frames at a time (`ik.WINDOW`)."""
    from dlord.formats.body.ik import WINDOW
    from dlord.models.stylizer import Stylizer

    head, body = (FIXTURES / "bvh" / "angry_18_000.bvh").read_text().split("MOTION", 1)
    lines = [line for line in body.splitlines()[3:] if line.strip()]
    repeats = 30_001 // len(lines) + 1
    path = tmp_path / "long.bvh"
    path.write_text(f"{head}MOTION\nFrames: {repeats * len(lines)}\nFrame Time: 0.008333\n"
                    + "\n".join(lines * repeats) + "\n")
    engine = Engine.load(None)
    clip = engine.prepare(formats.read(path))
    assert clip.motion.n_frames > 30_000 and engine.input_warning(clip.motion, "content") is None
    (out,), = Stylizer(engine).stylize([(["elderly"], None, clip)])
    info, written = Stylizer(engine).write(out, str(tmp_path / "out.bvh"))
    assert info["pieces"] > 1 and written.n_frames > max(WINDOW, clip.motion.n_frames // 2), (info, written.n_frames)
    assert formats.read(tmp_path / "out.bvh").n_frames == written.n_frames


def test_a_xia_takes_arms_do_not_spin_on_its_own_rig(tmp_path):
    """The built-in model restyling a Xia take onto its CMU rig (120 fps; its forearms pass their Euler lock, where
    the file's angles jump from one triple of a pose to the other): the written arms turn, frame to frame, about as
    fast as the content's own (with the prior's Euler angles blended a forearm spun 103 degrees in one frame)."""
    from dlord.formats.body.rotations import local_rotation_matrices

    content, out = FIXTURES / "bvh" / "angry_18_000.bvh", tmp_path / "out.bvh"
    run("stylize", "--style", "proud", "--content", content, "-o", out, "--quiet")

    def fastest_arm_turn(path) -> float:
        motion = formats.read(path)
        local = local_rotation_matrices(motion.skeleton, motion.rotations)
        step = np.degrees(np.arccos(np.clip((np.einsum("tjab,tjab->tj", local[1:], local[:-1]) - 1) / 2, -1, 1)))
        return max(step[:, motion.joint_names.index(name)].max()
                   for name in ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm"))

    assert formats.read(out).n_frames > 2 * formats.read(content).n_frames  # (slowed: the prior resampled)
    assert fastest_arm_turn(out) < 2 * fastest_arm_turn(content)


def test_a_mocapbank_takes_knees_and_elbows_do_not_bend_backwards_on_its_own_rig(tmp_path):
    """The built-in model restyling MotionBuilder's mocapbank take onto its rig (strutting: the generated knees a
    few degrees behind their hip-ankle line, which the feet's locks bent further, up to 50 degrees; youthful: a
    nearly straight elbow the IK's carried turn bent 20 degrees backwards): every knee bent more than 15 degrees
    bends forwards (its axis along the pelvis's left-right axis, as every real take's), and no elbow bends more
    than 10 degrees backwards past the content's least bend about the content's own axis."""
    from dlord.formats.body.humanoid import map_joints
    from dlord.formats.body.rotations import local_rotation_matrices

    content = FIXTURES / "rigs" / "bvhpython_test_mocapbank.bvh"
    source = formats.read(content)
    joints = map_joints(source).indices

    def elbow_bends(motion, elbow, axis=None):
        child = int(np.flatnonzero(motion.skeleton.parents == elbow)[0])
        rest = motion.skeleton.offsets[child] / np.linalg.norm(motion.skeleton.offsets[child])
        way = local_rotation_matrices(motion.skeleton, motion.rotations)[:, elbow] @ rest
        if axis is None:
            axis = np.cross(rest, way).sum(0)
            axis /= np.linalg.norm(axis)
        return axis, np.degrees(np.arctan2(way @ np.cross(axis, rest), way @ rest))

    for style in ("strutting", "youthful"):
        out = tmp_path / f"{style}.bvh"
        run("stylize", "--style", style, "--content", content, "-o", out, "--quiet")
        motion = formats.read(out)
        p = motion.positions
        across = p[:, joints["left_hip"]] - p[:, joints["right_hip"]]
        for side in ("left", "right"):
            hip, knee, ankle = (p[:, joints[f"{side}_{part}"]] for part in ("hip", "knee", "ankle"))
            axis = np.cross(knee - hip, ankle - knee)
            sine = (np.linalg.norm(axis, axis=1) / np.linalg.norm(knee - hip, axis=1)
                    / np.linalg.norm(ankle - knee, axis=1))
            bent = sine > np.sin(np.radians(15))
            assert bent.sum() > 50
            assert (np.sum(axis * across, 1)[bent] > 0).all(), (style, side)
            elbow = joints[f"{side}_elbow"]
            hinge, own = elbow_bends(source, elbow)
            assert elbow_bends(motion, elbow, hinge)[1].min() > min(own.min(), 0.0) - 10.0, (style, side)


def test_a_walk_in_place_is_restyled_in_place(tmp_path):
    """A game's locomotion clip exported in place (Mixamo's "In Place": the hips never leave the spot, the feet
    slide back under them), or a treadmill trial: its output walked away, 10 m from the Xia walk made in place,
    warned of as an action the model does not know. It steps where it starts, as its content does."""
    lines = CONTENT.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    start = lines[first].split()
    for i in range(first, len(lines)):  # the root's X and Z position channels held at the first frame's
        values = lines[i].split()
        lines[i] = " ".join([start[0], values[1], start[2], *values[3:]])
    in_place = tmp_path / "in_place.bvh"
    in_place.write_text("\n".join(lines) + "\n")
    result = run("stylize", "--style", "elderly", "--content", in_place, "-o", tmp_path / "out.bvh", "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    assert info["content_stance_slide"] > 0.5 and info["reach_m"] < 0.01 and not info["leaves_the_spot"], info
    assert info["stance_slide"] > 0.3, info  # (its feet slide back under it, as the content's do)
    assert "stays within" not in result.stderr
    content, out = formats.read(in_place), formats.read(tmp_path / "out.bvh")
    away = np.abs(out.positions[:, 0, [0, 2]] - content.positions[:1, 0, [0, 2]]).max()
    assert away < 1.0, away  # Xia units (7 cm): its hips where the content's are, every frame
    # --duration content: the style's steps at their tempo, cut to the clip's length, as a walk that travels (played
    # in the clip's length its feet slid back 1.9 m/s, its content's 1.0)
    result = run("stylize", "--style", "elderly", "--content", in_place, "-o", tmp_path / "cut.bvh", "--json",
                 "--duration", "content")
    (info,) = json.loads(result.stdout)
    assert info["seconds"] == pytest.approx(info["content_seconds"])
    assert info["stance_slide"] < info["content_stance_slide"], info


def test_a_straight_walk_restyled_goes_the_way_its_content_goes(tmp_path):
    """The generated walk drifts off its content's way (the Xia proud walk restyled normal went 6.4 degrees off,
    elderly 4.8): an output of one piece is turned little by little, after its feet are locked, to set off and end
    the way its content does (`Stylizer.on_its_way`), slowly enough that its planted feet stay planted."""
    content = formats.read(CONTENT)

    def heading(motion) -> float:
        travel = motion.positions[-1, 0, [0, 2]] - motion.positions[0, 0, [0, 2]]
        return float(np.degrees(np.arctan2(travel[1], travel[0])))

    for style in ("normal", "elderly"):
        out = tmp_path / f"{style}.bvh"
        (info,) = json.loads(run("stylize", "--style", style, "--content", CONTENT, "-o", out, "--json").stdout)
        off = (heading(formats.read(out)) - heading(content) + 180) % 360 - 180
        assert abs(off) < 2.5, (style, off)
        assert info["stance_slide"] < 0.05, info


def test_a_bind_pose_the_take_opens_with_is_held_at_its_first_pose(engine):
    """CMU's BVH conversions and MotionBuilder exports open with a frame of the rig's rest pose (a T-pose facing the
    rig's rest way) at the take's place, which the take jumps from: read as the take's start it set the output's
    heading (90 degrees off for a take that walks another way) and timing; it is held at the take's first pose."""
    from dlord.formats.body.rotations import local_rotation_matrices
    from dlord.formats.body.skeleton import forward_kinematics
    walk = formats.read(CONTENT)
    rest = np.zeros((1, walk.n_joints, 3))
    rest_pose = forward_kinematics(walk.parents, walk.skeleton.offsets, local_rotation_matrices(walk.skeleton, rest))[0]
    rest_pose += walk.positions[0, 0] - rest_pose[0, 0]
    take = replace(walk, positions=np.concatenate([rest_pose.astype(np.float32), walk.positions]),
                   rotations=np.concatenate([rest, walk.rotations]),
                   translations=np.concatenate([walk.translations[:1], walk.translations]))
    held = replace(walk, positions=np.concatenate([walk.positions[:1], walk.positions]),
                   rotations=np.concatenate([walk.rotations[:1], walk.rotations]),
                   translations=np.concatenate([walk.translations[:1], walk.translations]))
    clip, first = engine.prepare(take), engine.prepare(held)
    np.testing.assert_array_equal(clip.motion.positions, held.positions)
    np.testing.assert_array_equal(clip.motion.rotations, held.rotations)
    np.testing.assert_allclose(clip.normalized, first.normalized, atol=1e-6)
    assert clip.transform.yaw == pytest.approx(first.transform.yaw, abs=1e-6)
    assert engine.prepare(walk).motion is walk  # a take that opens with its own motion is as it was read


BANDAI_TURN = BANDAI_WALK.with_name("dataset-2_walk-turn-right_normal_003.bvh")


@pytest.mark.skipif(not BANDAI_TURN.exists(), reason="needs ../shared/data (a Bandai-Namco test walk-turn)")
def test_a_walk_turn_restyled_by_a_style_learnt_on_straight_walks_turns_as_its_content(tmp_path):
    """Styles the model learnt only on straight walks (Xia's) dropped a walk-turn's turn: the Bandai take turns its
    hips 100 degrees, restyled proud 12. An output of a take that turns is turned as its take turns
    (`Stylizer.its_turns`), on its planted feet."""
    def turn(motion) -> float:  # the hips' facing over the last second less over the first, degrees
        mapping = map_joints(motion).indices
        line = motion.positions[:, mapping["left_hip"]] - motion.positions[:, mapping["right_hip"]]
        angle = np.degrees(np.unwrap(np.arctan2(line[:, 0], line[:, 2])))
        second = int(motion.fps)
        return float(angle[-second:].mean() - angle[:second].mean())

    content = turn(formats.read(BANDAI_TURN))
    out = tmp_path / "proud.bvh"
    (info,) = json.loads(run("stylize", "--style", "proud", "--content", BANDAI_TURN, "-o", out, "--json").stdout)
    assert abs(turn(formats.read(out)) - content) < 15, (turn(formats.read(out)), content)
    assert info["stance_slide"] < 0.05, info


def test_an_output_standing_while_its_take_turns_round_turns_gradually():
    """An output in double support on every frame (a stand) whose take walks 3 s, turns round and walks back:
    the turn it was held for was made in its first free frame, all at once (CMU 01_01's jumps restyled: up to 177
    degrees in one frame, the pelvis 0.3-1.2 m); now it turns at most `FASTEST_TURN` a second, on both feet while
    it is more than `BEHIND` from its take's way (the rest waits for a foot that is free to pivot)."""
    from dlord.formats.body.humanoid import to_canonical
    from dlord.models import stylizer as S

    stylizer = S.Stylizer(Engine.load(None, runtime="numpy"))
    standing, _ = to_canonical(formats.read(FIXTURES / "bvh" / "dataset-1_dash_normal_001.bvh"))
    fps, metres = 30.0, 1.0
    output = np.repeat(standing.positions[:1].astype(np.float64), int(9 * fps), axis=0)
    t = np.arange(len(output)) / fps
    way = np.where(t < 3, t, np.where(t < 4, 3 + 0.5 * np.sin(np.pi * (t - 3)) / np.pi, 3 - (t - 4)))
    path = np.stack([1.2 * way, 0.3 * np.clip(t - 3, 0, 1)], 1)  # (a walk out, round in a second, and back)
    follow = stylizer.its_turns(output, path, fps, fps, "z", metres)
    assert follow is not None
    fastest = 360 / fps  # degrees a frame: a whole turn a second at most
    assert np.degrees(np.abs(np.diff(follow))).max() <= fastest + 1e-6
    assert 180 - S.BEHIND - 5 < abs(np.degrees(follow[-1])) <= 180, np.degrees(follow[-1])
    # a 40-degree bend of the take's way while the output stands, then a foot free from 6 s: turned at the bound
    bend = np.radians(40) * np.clip(t - 3, 0, 1)
    path = np.cumsum(1.2 / fps * np.stack([np.cos(bend), np.sin(bend)], 1), axis=0)
    names = stylizer.engine.bundle.joint_names
    lifted = [names.index(j) for j in ("left_ankle", "left_toe")]
    output[int(6 * fps):, lifted, 2] += 0.3
    follow = stylizer.its_turns(output, path, fps, fps, "z", metres)
    steps = np.degrees(np.abs(np.diff(follow)))
    assert steps[:int(6 * fps) - 1].max() < 1e-9 and steps.max() <= fastest + 1e-6, steps.max()
    assert 35 < abs(np.degrees(follow[-1])) <= 40.5, np.degrees(follow[-1])


CMU_THERE_AND_BACK = SHARED_DATA / "external_bvh" / "assimp_01_01.bvh"


@pytest.mark.skipif(not CMU_THERE_AND_BACK.exists(), reason="needs ../shared/data (assimp's CMU 01_01 take)")
def test_a_take_there_and_back_is_restyled_there_and_back(tmp_path):
    """CMU 01_01 goes 4.5 m along a line, turns round, comes back and turns round again (23 s: a long take, in
    pieces). Its turns come back to its first heading, and the output went off the line (1.6-2.2 m across it,
    restyled proud or elderly): a long take's output is turned as the take turns too, the nearer way round, and
    never in one frame (a turn held over a stand was: 101 degrees, the pelvis 0.3-0.75 m in a frame)."""
    def pelvis(motion) -> np.ndarray:  # its path on the floor, metres
        return motion.positions[:, map_joints(motion).indices["pelvis"]][:, [0, 2]] * motion.metres_per_unit()

    def across(motion) -> float:  # rms distance of the pelvis path from its own main line, metres
        path = pelvis(motion).astype(np.float64)
        path = path - path.mean(0)
        return float(np.linalg.svd(path, compute_uv=False)[1] / np.sqrt(len(path)))

    assert across(formats.read(CMU_THERE_AND_BACK)) < 0.05
    for style in ("proud", "elderly"):
        out = tmp_path / f"{style}.bvh"
        (info,) = json.loads(run("stylize", "--style", style, "--content", CMU_THERE_AND_BACK, "-o", out,
                                 "--json").stdout)
        written = formats.read(out)
        assert across(written) < 0.5, style
        assert np.linalg.norm(np.diff(pelvis(written), axis=0), axis=-1).max() < 0.05, style  # (4 cm: 3 deg a frame)
        assert info["stance_slide"] <= info["content_stance_slide"], info


def test_a_walk_under_a_second_is_no_content_on_the_spot(tmp_path):
    """A trial of a walk under a second goes less than a metre, at a walk's speed: restyled, its output walks on
    and was warned of as an action the model does not know that travels (a 0.8-s Plug-in Gait walk: 0.9 m)."""
    walk = formats.read(CONTENT)
    short = replace(walk, positions=walk.positions[:int(0.8 * walk.fps)], skeleton=None, rotations=None)
    formats.write(short, tmp_path / "short.csv")
    result = run("stylize", "--style", "proud", "--content", tmp_path / "short.csv", "-o", tmp_path / "out.csv",
                 "--json")
    assert result.exit_code == 0, result.output
    (info,) = json.loads(result.stdout)
    assert info["content_reach_m"] < 1.0 and info["reach_m"] > 2.0 and not info["leaves_the_spot"], info
    assert "stays within" not in result.stderr
