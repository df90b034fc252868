"""What makes `stylize` fast gives what the slower way gave: the body shaped once, per-content-clip work reused in a
batch (the built-in canonical-body model), outputs onto one rig solved together, numpy's median / percentile without
numpy.ma, a silent progress bar."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dlord import formats
from dlord.formats.errors import FormatError
from dlord.formats.body.geometry import bone_lengths
from dlord.models.engine import Engine
from dlord.models.output import OutputFile, body_parents, write_outputs
from dlord.models.stylizer import Stylizer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "data"
RIGS = Path(__file__).resolve().parent / "fixtures" / "rigs"


@pytest.fixture(scope="module")
def stylizer():
    return Stylizer(Engine.load(None, runtime="numpy"))


def _prepared(stylizer, path):
    return stylizer.engine.prepare(formats.read(path))


def _height(positions):
    return float(np.ptp(positions[0], axis=0).max())


def test_locked_feet_keep_every_bone_so_the_body_is_shaped_once(stylizer, tmp_path):
    style = _prepared(stylizer, EXAMPLES / "elderly_walk.bvh")
    content = _prepared(stylizer, EXAMPLES / "proud_walk.bvh")
    out = stylizer.stylize([([style], None, content)])[0][0]
    assert out.shaped and out.feet and out.body is not None
    lengths = bone_lengths(out.positions, body_parents(stylizer.engine))
    float32 = 4 * np.finfo(np.float32).eps * np.abs(out.positions).max()  # the body is shaped in float32
    assert np.abs(lengths - out.body).max() < float32  # every bone of every frame on the output's body
    for ext in ("bvh", "npz"):  # written as it is, and as it was when write shaped the body a second time
        (once, _), (twice, _) = write_outputs(stylizer.engine, [
            OutputFile(out.positions, str(tmp_path / f"{name}.{ext}"), out.fps, out.units, out.up_axis, out.content,
                       body=out.body, content_joints=out.content_joints, shaped=shaped)
            for name, shaped in (("once", True), ("twice", False))], stylizer.skeleton)
        a, b = (formats.read(tmp_path / f"{n}.{ext}").positions for n in ("once", "twice"))
        assert a.shape == b.shape and np.abs(a - b).max() < 1e-5 * _height(b)
        # no worse fit, up to the positions' float32 rounding (a rig whose every target is reachable fits to ~1e-7)
        assert once["ik_error_mean"] <= twice["ik_error_mean"] * 1.01 + float32


@pytest.mark.parametrize("max_bytes", [64 << 20, 8 << 20, 0])  # the default; one that evicts; one that keeps none
def test_a_batch_over_two_content_rigs_writes_what_each_pair_writes_alone(stylizer, tmp_path, max_bytes):
    from dlord.models.output import PriorCache

    styles = [_prepared(stylizer, EXAMPLES / n) for n in ("elderly_walk.bvh", "angry_punch.bvh")]
    # two rigs (Bandai-Namco, Mixamo), two clips of the first
    contents = [_prepared(stylizer, p) for p in (EXAMPLES / "proud_walk.bvh", RIGS / "bvhpython_test_freebvh.bvh",
                                                 EXAMPLES / "childlike_run.bvh")]
    jobs = [(s, c) for c in contents for s in styles] + [(styles[0], contents[0]), (styles[1], contents[1])]
    batch = Stylizer(stylizer.engine)
    batch.priors = PriorCache(max_bytes)
    results = batch.stylize([([s], None, c) for s, c in jobs])
    for k, ((style, content), (out,)) in enumerate(zip(jobs, results)):
        single = Stylizer(stylizer.engine).stylize([([style], None, content)])[0][0]
        for ext in ("bvh", "npz"):
            info, written = batch.write(out, str(tmp_path / f"batch{k}.{ext}"))
            # the same output written with nothing reused: byte for byte the same file
            info_alone, written_alone = Stylizer(stylizer.engine).write(out, str(tmp_path / f"alone{k}.{ext}"))
            assert written.joint_names == written_alone.joint_names == content.motion.joint_names
            np.testing.assert_array_equal(written.positions, written_alone.positions)
            assert info["ik_error_mean"] == info_alone["ik_error_mean"]
            assert (tmp_path / f"batch{k}.{ext}").read_bytes() == (tmp_path / f"alone{k}.{ext}").read_bytes()
            # and the pair stylized alone (its own generator pass, whose float rounding differs by ~1e-5) writes
            # the same motion, but where that rounding tips a foot-contact decision: a lock a few frames long
            # (measured: 18 of 610 frames of one output, 0.45 % of the height at the toe; 4e-5 without locking)
            _, written_single = Stylizer(stylizer.engine).write(single, str(tmp_path / f"single{k}.{ext}"))
            gap = np.abs(written_single.positions - written.positions).max(axis=(1, 2))
            height = _height(written.positions)
            assert gap.max() < 0.01 * height and (gap > 1e-4 * height).mean() < 0.05


def test_outputs_placed_together_are_each_placed_alone(stylizer, monkeypatch):
    """`place` puts a batch's outputs in their frames and locks their feet together: each must be what it is
    placed alone, on rigs of two up axes, units and frame rates, with --samples (the same generated clips)."""
    clips = [_prepared(stylizer, p) for p in (EXAMPLES / "proud_walk.bvh", EXAMPLES / "elderly_walk.bvh",
                                              RIGS / "pybvh_test1.bvh", RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")]
    assert len({(c.motion.up_axis, c.motion.units, c.motion.fps) for c in clips}) == 4
    jobs = [([a], None, b) for a in clips[:2] for b in clips]
    together = stylizer.stylize(jobs, samples=2)
    place = Stylizer.place

    def one_by_one(self, normalized, where, timings, body, style, joined=None):
        assert joined is None or all(len(parts) == 1 for parts in joined[0])  # (no long take here: no pieces)
        return [place(self, normalized[n:n + 1], where[n:n + 1], timings[n:n + 1], body[n:n + 1], style[n:n + 1])[0]
                for n in range(len(where))]

    monkeypatch.setattr(Stylizer, "place", one_by_one)
    alone = stylizer.stylize(jobs, samples=2)
    for outputs, singles in zip(together, alone):
        for out, single in zip(outputs, singles, strict=True):
            np.testing.assert_array_equal(out.positions, single.positions)
            assert (out.fps, out.units, out.up_axis, out.feet) == (single.fps, single.units, single.up_axis,
                                                                  single.feet)
    assert sum(out.feet["contact_frames"] > 0 for outputs in together for out in outputs) >= 4


def test_bodies_shaped_together_are_each_shaped_alone(stylizer):
    from dlord.models.output import shape_body

    walk, run = (_prepared(stylizer, EXAMPLES / n) for n in ("proud_walk.bvh", "childlike_run.bvh"))
    clips = [walk.normalized[:200], run.normalized[5:], walk.normalized[:1], run.normalized[::3] * 2.0]
    bodies = [None, 1.2 * walk.body, run.body, None]
    up_axes = ["z", "y", "z", "x"]
    together = shape_body(stylizer.engine, clips, bodies, up_axes)
    for clip, body, up, shaped in zip(clips, bodies, up_axes, together, strict=True):
        np.testing.assert_array_equal(shaped, shape_body(stylizer.engine, [clip], [body], [up])[0])
        if body is not None:  # on its body
            assert np.abs(bone_lengths(shaped, body_parents(stylizer.engine))[:, 1:] - body[1:]).max() < 1e-5
    assert not np.array_equal(together[1][:, 0], clips[1][:, 0])  # longer legs: the root went farther


@pytest.mark.parametrize("keep_sizes", [False, True])
def test_clips_placed_together_are_each_placed_alone(stylizer, keep_sizes):
    from dlord.formats.body.humanoid import onto_body

    rigs = [_prepared(stylizer, p) for p in (EXAMPLES / "proud_walk.bvh", RIGS / "pybvh_test1.bvh",
                                             RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")]
    shapes = [rig.frame.body_shape for rig in rigs]
    assert all(t is not None for t in shapes) and not np.array_equal(shapes[0], shapes[1])
    clips = [rigs[0].normalized[:120], rigs[1].normalized[3:], rigs[2].normalized[:1]]
    together = onto_body(np.concatenate(clips), np.stack(shapes), lengths=[len(c) for c in clips],
                         keep_sizes=keep_sizes)
    alone = [onto_body(c, t, keep_sizes=keep_sizes) for c, t in zip(clips, shapes)]
    np.testing.assert_array_equal(together, np.concatenate(alone))
@pytest.mark.parametrize("block", [8192, 7])  # one block of frames; several
def test_bones_put_at_their_lengths_keep_directions_and_root(monkeypatch, block):
    from dlord.formats.body import geometry

    monkeypatch.setattr(geometry, "FRAME_BLOCK", block)
    rng = np.random.default_rng(2)
    parents = np.array([3, 0, -1, 2, 2, 4])  # a derived tree: parents after some of their children
    clips = rng.normal(size=(2, 30, 6, 3)).astype(np.float32)
    for lengths in (rng.uniform(0.5, 2, 6), rng.uniform(0.5, 2, (2, 1, 6)), rng.uniform(0.5, 2, (2, 30, 6))):
        out = geometry.with_bone_lengths(clips, parents, lengths)
        want = np.broadcast_to(lengths, clips.shape[:-1])[..., parents >= 0]
        np.testing.assert_allclose(bone_lengths(out, parents)[..., parents >= 0], want, rtol=1e-5)
        child = np.nonzero(parents >= 0)[0]
        directions = [p[..., child, :] - p[..., parents[child], :] for p in (out, clips)]
        cos = (directions[0] * directions[1]).sum(-1) / np.prod([np.linalg.norm(d, axis=-1) for d in directions], 0)
        assert cos.min() > 1 - 1e-5
        np.testing.assert_array_equal(out[..., 2, :], clips[..., 2, :])  # the root
        in_place = clips.copy()
        geometry.with_bone_lengths(in_place, parents, lengths, in_place=True)
        np.testing.assert_array_equal(in_place, out)
    np.testing.assert_array_equal(geometry.with_bone_lengths(clips[0, 0], parents, lengths[0, 0]), out[0, 0])


def test_median_and_percentile_are_numpys_value_for_value():
    from dlord.formats.body.geometry import median, nanmedian, percentile

    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 10, 925):
        for dtype in (np.float32, np.float64):
            a = rng.normal(size=(n, 4, 3)).astype(dtype)
            for axis in (None, 0, 1, -1):
                np.testing.assert_array_equal(median(a, axis=axis), np.median(a, axis=axis))
            for q in (0.0, 2.0, 50.0, 97.5, 100.0):
                x, y = percentile(a, q, axis=0), np.percentile(a, q, axis=0)
                assert x.dtype == y.dtype
                np.testing.assert_array_equal(x, y)
            a[0, 1, 2] = np.nan  # one NaN (the only value of its slice where n = 1)
            np.testing.assert_array_equal(median(a, axis=0), np.median(a, axis=0))
            np.testing.assert_array_equal(percentile(a, 2.0, axis=0), np.percentile(a, 2.0, axis=0))
            if n > 1:  # (an all-NaN slice only warns)
                np.testing.assert_array_equal(nanmedian(a, axis=0), np.nanmedian(a, axis=0))


@pytest.mark.parametrize("block", [8192, 40, 1])  # all bones at once; a few at a time; one at a time
def test_body_lengths_are_each_bones_median_however_many_are_taken_at_once(monkeypatch, block):
    from dlord.formats.body import geometry

    monkeypatch.setattr(geometry, "FRAME_BLOCK", block)
    rng = np.random.default_rng(1)
    parents = np.array([-1, 0, 1, 2, 1, 4, 0])
    for shape in ((101, 7, 3), (3, 50, 7, 3)):  # a clip, clips
        clips = rng.normal(size=shape)
        bones = bone_lengths(clips, parents)  # [..., T, J]
        want = np.stack([np.median(bones[..., j], axis=-1) if p >= 0 else np.zeros(bones.shape[:-2])
                         for j, p in enumerate(parents)], axis=-1)
        np.testing.assert_array_equal(geometry.body_lengths(clips, parents), want)


def test_a_quiet_progress_bar_takes_the_calls_of_a_rich_one():
    from dlord.cli.ui import progress

    with progress(quiet=True) as bar:
        task = bar.add_task("stylize", total=3, info="")
        bar.update(task, advance=1, info="x")
        bar.advance(task)
    assert hasattr(bar.console, "print")


def test_outputs_written_together_are_the_files_each_writes_alone(stylizer, tmp_path):
    """write_many solves the outputs onto one rig in one inverse-kinematics pass: every file must be the one that
    output writes by itself, on two rigs with repeated content clips (a mix-up of outputs, frames or priors
    between them would change some file), and a bad output fails alone."""
    clips = {name: _prepared(stylizer, path) for name, path in [
        ("jump", EXAMPLES / "neutral_jump.bvh"), ("walk", EXAMPLES / "proud_walk.bvh"),  # Xia's rig
        ("run", EXAMPLES / "childlike_run.bvh"), ("elderly", EXAMPLES / "elderly_walk.bvh"),  # a CMU rig, cm
        ("lafan", RIGS / "lafan1_gmr_walk1_subject1_cut8.bvh")]}  # LAFAN1's rig
    jobs = [("jump", "walk"), ("elderly", "walk"), ("run", "elderly"), ("jump", "elderly"), ("walk", "run"),
            ("lafan", "walk"), ("run", "lafan"), ("elderly", "lafan"), ("walk", "elderly")]
    outputs = [out for (out,) in stylizer.stylize([([clips[s]], None, clips[c]) for s, c in jobs])]
    for ext in ("bvh", "npz"):
        paths = [str(tmp_path / f"together{k}.{ext}") for k in range(len(jobs))]
        together = Stylizer(stylizer.engine).write_many(outputs, paths)
        for k, (out, (info, motion)) in enumerate(zip(outputs, together)):
            alone_info, alone = Stylizer(stylizer.engine).write(out, str(tmp_path / f"alone{k}.{ext}"))
            assert {**info, "path": None} == {**alone_info, "path": None}
            assert (tmp_path / f"together{k}.{ext}").read_bytes() == (tmp_path / f"alone{k}.{ext}").read_bytes()
            assert motion.joint_names == clips[jobs[k][1]].motion.joint_names
        files = {(tmp_path / f"together{k}.{ext}").read_bytes() for k in range(len(jobs))}
        assert len(files) == len(jobs)  # every output its own: a mix-up could not pass unseen
    # one output that cannot be written is its own FormatError; the others are written
    bad = Stylizer(stylizer.engine).write_many(outputs[:3], [str(tmp_path / "a.bvh"), str(tmp_path / "b.xyz"),
                                                              str(tmp_path / "alone0.bvh" / "c.bvh")])
    assert isinstance(bad[0], tuple) and (tmp_path / "a.bvh").read_bytes() == (tmp_path / "alone0.bvh").read_bytes()
    assert all(isinstance(b, FormatError) for b in bad[1:])
    assert "b.xyz" in str(bad[1]) and "c.bvh" in str(bad[2])
