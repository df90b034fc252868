"""Dynamic time warping of clips (models/timewarp.py): the residual transfer's way onto the style's timing."""
from __future__ import annotations

import numpy as np

from dlord.models.timewarp import match_frames, smooth_frame_map, timing_of, warp


def stepping(shift: float = 0.0, frames: int = 128) -> np.ndarray:
    """[1, T, 2, 3]: a root that stays and a 'foot' swinging three times, `shift` frames late."""
    t = np.arange(frames) - shift
    clip = np.zeros((1, frames, 2, 3), np.float32)
    clip[0, :, 1, 0] = np.sin(2 * np.pi * 3 * t / frames)
    clip[0, :, 1, 2] = np.cos(2 * np.pi * 3 * t / frames)
    return clip


def test_a_late_clip_is_matched_frame_for_frame_later():
    early, late = stepping(0.0), stepping(6.0)
    frames = match_frames(early.reshape(1, 128, -1), late.reshape(1, 128, -1), band=16)
    np.testing.assert_allclose(frames[0, 20:100], np.arange(20, 100) + 6, atol=0.5)
    same = match_frames(early.reshape(1, 128, -1), early.reshape(1, 128, -1))
    np.testing.assert_allclose(same[0], np.arange(128), atol=1e-3)


def test_the_band_keeps_matches_near_the_diagonal():
    frames = match_frames(stepping(0.0).reshape(1, 128, -1), stepping(30.0).reshape(1, 128, -1), band=8)
    assert np.abs(frames[0] - np.arange(128)).max() <= 9  # the band, and a step between frames


def test_smoothing_keeps_an_even_map_and_makes_any_map_move_forward():
    even = np.arange(64, dtype=np.float64)[None] * 0.5 + 3
    np.testing.assert_allclose(smooth_frame_map(even, 4.0), even, atol=1e-9)  # straight lines stay straight
    rough = np.repeat(np.arange(0, 64, 4, dtype=np.float64), 4)[None]  # a DTW path's stairs
    smooth = smooth_frame_map(rough, 4.0)
    assert (np.diff(smooth[0]) >= 0).all() and smooth.min() >= 0 and smooth.max() <= 63
    assert np.abs(np.diff(smooth[0], 2)).max() < np.abs(np.diff(rough[0], 2)).max() / 4


def test_warp_reads_clips_between_frames():
    clip = np.arange(10, dtype=np.float32)[None, :, None, None] * np.ones((1, 10, 2, 3), np.float32)
    at = np.array([[0.0, 2.5, 9.0]])
    np.testing.assert_allclose(warp(clip, at)[0, :, 0, 0], [0.0, 2.5, 9.0])


def test_timing_of_puts_a_clip_on_anothers_steps_and_amount_scales_the_change():
    """On the generator's 256 frames, three steps a clip: matched on every STRIDE-th frame, drawn out and smoothed."""
    target, source = stepping(0.0, 256), stepping(10.0, 256)
    frames = timing_of(target, source, root=0)
    moved = warp(source, frames)
    assert np.abs(moved - target)[:, 30:220].max() < 0.1 < np.abs(source - target)[:, 30:220].max()
    np.testing.assert_allclose(timing_of(target, source, root=0, amount=0.0)[0], np.arange(256), atol=1e-9)
    half = timing_of(target, source, root=0, amount=0.5)[0, 30:220] - np.arange(30, 220)
    np.testing.assert_allclose(half, 5.0, atol=0.75)
