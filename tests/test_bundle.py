"""The model bundle: everything inference needs in one file, loaded without executing code from it."""
from __future__ import annotations

import os
import pickle
import shutil

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats.datasets.cache import load_cache
from dlord.formats.errors import FormatError
from dlord.models.bundle import load_bundle
from dlord.models.train import train

TINY = {"class_dim": 8, "content_dim": 8, "au_dim": 4, "mlp_hidden": 16, "fc_mult": 2,
        "encoder_channels": (8, 8, 8, 8, 8, 8), "encoder_fc": 16}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 2-clip Xia cache (real fixture BVH, 64 frames) and a run trained for a few epochs on it."""
    from conftest import FIXTURES

    root = tmp_path_factory.mktemp("bundle")
    (root / "bvh").mkdir()
    for name in ("angry_18_000.bvh", "neutral_18_000.bvh"):
        shutil.copy(FIXTURES / "bvh" / name, root / "bvh" / name)
    result = CliRunner().invoke(cli, ["preprocess", str(root / "bvh"), "-o", str(root / "c.h5"), "--frames", "64",
                                      "--workers", "1", "--quiet"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    cache = load_cache(root / "c.h5")
    path = train(cache, root / "run", preset="quick", epochs={"1": 3, "2a": 2, "2b": 3}, model_overrides=TINY,
                 device="cpu")
    return cache, path


def test_bundle_holds_everything_inference_needs(trained):
    cache, path = trained
    b = load_bundle(path)
    assert b.mode == "dlord" and b.class_names == cache.class_names and b.content_names == cache.content_names
    assert b.joint_names == cache.joint_names and np.array_equal(b.parents, cache.parents)
    assert np.array_equal(b.bones, cache.bones) and b.norm == cache.norm
    assert b.bvh_template is not None and b.bvh_template == cache.bvh_template
    assert b.class_table.shape == (2, 8) and b.content_table.shape == (1, 8) and b.au_table.shape == (2, 4)
    assert b.summary["completed"] == ["1", "2a", "2b"] and b.config.frames == 64
    clips = cache.positions[:2]
    c, e, a = b.encode(clips)
    assert c.shape == (2, 8) and e.shape == (2, 8) and a.shape == (2, 4)
    out = b.decode(b.class_table[[0, 1]], b.content_table[[0, 0]], b.au_table)
    assert out.shape == (2, 64, 21, 3)
    assert b.sample_au(5, torch.Generator().manual_seed(1)).shape == (5, 4)
    # the same codes through the same weights: loading twice gives identical motion
    again = load_bundle(path)
    assert torch.equal(again.decode(b.class_table[[0, 1]], b.content_table[[0, 0]], b.au_table), out)


def test_half_bundle_is_smaller_and_close(trained, tmp_path):
    cache, _ = trained
    options = dict(preset="quick", stages=["1"], epochs={"1": 1}, model_overrides=TINY, device="cpu")
    full = train(cache, tmp_path / "full", **options)
    half = train(cache, tmp_path / "half", half=True, **options)
    assert os.path.getsize(half) < 0.7 * os.path.getsize(full)
    raw = torch.load(half, weights_only=True)["tensors"]
    assert {v.dtype for v in raw.values() if v.is_floating_point()} == {torch.float16}
    b = load_bundle(half)
    assert b.class_table.dtype == torch.float32
    assert not b.has_encoders
    with pytest.raises(ValueError, match="stage 2a"):
        b.encode(cache.positions[:1])


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_crafted_pickle_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "pwned"
    payload = _Payload()
    payload.marker = marker
    evil = tmp_path / "evil.dlord"
    torch.save({"format": "dlord-bundle", "version": 1, "x": payload}, evil)
    with pytest.raises(FormatError, match="refused"):
        load_bundle(evil)
    plain = tmp_path / "plain.dlord"
    plain.write_bytes(pickle.dumps(payload))
    with pytest.raises(FormatError):
        load_bundle(plain)
    assert not marker.exists()


def test_not_a_bundle(tmp_path):
    junk = tmp_path / "junk.dlord"
    junk.write_bytes(b"\x00not a bundle at all")
    with pytest.raises(FormatError, match="junk.dlord"):
        load_bundle(junk)
    other = tmp_path / "other.dlord"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(FormatError, match="not a dlord model bundle"):
        load_bundle(other)
    with pytest.raises(FormatError, match="no such file"):
        load_bundle(tmp_path / "missing.dlord")


def test_a_model_of_one_rigs_joints_refuses_another_rig_and_says_what_takes_any(trained):
    """A model trained on the Xia rig's own joints cannot read a Bandai-Namco clip: the one-line refusal names
    what is missing and how a model that takes any humanoid rig is made (`preprocess --body canonical`)."""
    from conftest import FIXTURES

    from dlord import formats
    from dlord.formats.errors import FormatError
    from dlord.models.engine import Engine

    _, path = trained
    clip = formats.read(FIXTURES / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh")
    with pytest.raises(FormatError, match=r"missing .*; it was trained on one rig's own joints: .*--body canonical"):
        Engine.load(path).prepare(clip)
