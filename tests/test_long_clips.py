"""A long clip's maths a block of frames at a time (issue #14): the canonical body of a clip (`Engine.prepare`)
and the inverse kinematics prior read again from the content file (`dlord stylize`) give the numbers of the
whole-clip maths."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dlord.formats.body import geometry, humanoid
from dlord.formats.files.bvh import read_bvh

pytest.importorskip("torch")
from dlord.models.engine import DEFAULT_MODEL, Engine  # noqa: E402

FIXTURES = Path(__file__).resolve().parent / "fixtures"
XIA = FIXTURES / "bvh" / "angry_18_000.bvh"
RIG = FIXTURES / "rigs" / "lafan1_gmr_walk1_subject1_cut8.bvh"

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="the default model file is not built")


@pytest.fixture(scope="module")
def engine():
    return Engine.load()


def small_blocks(monkeypatch, size: int = 7):
    """Frame blocks of `size` frames wherever the body maths cuts a long clip into them."""
    def blocks(n_frames, _size=None):
        return [slice(start, start + size) for start in range(0, n_frames, size)] or [slice(0, 0)]

    for module in (geometry, humanoid):
        monkeypatch.setattr(module, "frame_blocks", blocks)


@pytest.mark.parametrize("path", [XIA, RIG], ids=lambda p: p.name)
def test_prepare_in_frame_blocks_equals_one_block(monkeypatch, engine, path):
    motion = read_bvh(path, channels=False)
    whole = engine.prepare(motion)
    with monkeypatch.context() as patch:
        small_blocks(patch)
        blocks = engine.prepare(motion)
    np.testing.assert_array_equal(blocks.normalized, whole.normalized)
    np.testing.assert_array_equal(blocks.body, whole.body)
    np.testing.assert_array_equal(blocks.frame.torso, whole.frame.torso)
    assert (blocks.transform.yaw, blocks.transform.n_frames) == (whole.transform.yaw, whole.transform.n_frames)


def test_the_canonical_body_in_place_equals_a_copy(engine):
    body, _ = humanoid.canonical_body(read_bvh(XIA, channels=False))
    norm = engine.bundle.norm
    before = body.positions.copy()
    copied = humanoid.on_training_body(body.positions, norm["torso"], norm["body_lengths"])
    np.testing.assert_array_equal(body.positions, before)  # (a copy leaves its input alone)
    in_place = humanoid.on_training_body(body.positions, norm["torso"], norm["body_lengths"], in_place=True)
    assert in_place is body.positions
    np.testing.assert_array_equal(in_place, copied)
