"""Dynamic time warping of clips: which moment of one clip each frame of another matches. The residual transfer of a
style model uses it to carry the content clip's own detail on the timing the style gives the generated clip (an
elderly walk's slower steps), instead of adding a difference of two clips whose steps fall at different frames.

Measured on the Bandai-Namco test pairs (docs/RESULTS.md (f)): content FID 17.9 -> 13.0 with the judges' style and
content scores kept; without the smoothing of the frame map the warped clip stutters (acceleration 3.5x real);
matched on every 4th frame, within 0.004 of matching every frame at a 16th of the work.
"""
from __future__ import annotations

import numpy as np

from dlord.formats.body.geometry import gaussian_kernel

BAND = 48  # frames (of the generator's 256) a match may lie from the same frame: a step's length, not a whole clip
MAP_SMOOTH = 8.0  # sigma in frames of the Gaussian that smooths the frame map (a DTW path steps in whole frames)
STRIDE = 4  # frames between the frames matched: the map is smoothed over 8 frames anyway, and 16x less work
CHUNK = 128  # clips per cost matrix: 128 x 64 x 64 floats


def pose_features(clips: np.ndarray, root: int) -> np.ndarray:
    """[N, T, J, 3] -> [N, T, 3J]: each frame's pose about its root (where the body is does not decide the match)."""
    return (clips - clips[:, :, root:root + 1]).reshape(clips.shape[0], clips.shape[1], -1).astype(np.float32)


def match_frames(reference: np.ndarray, moving: np.ndarray, band: int = BAND) -> np.ndarray:
    """For features [N, T, F] of two clips a row, the moment of `moving` that each frame of `reference` is matched
    with by dynamic time warping (squared distance, steps (1,1), (1,0), (0,1), within `band` frames of the
    diagonal; a frame matched with several, their middle; then `_between_frames`): [N, T] float."""
    n, t, _ = reference.shape
    cost = ((reference ** 2).sum(-1)[:, :, None] + (moving ** 2).sum(-1)[:, None, :]
            - 2 * np.einsum("nif,njf->nij", reference, moving))
    i, j = np.indices((t, t))
    cost[:, np.abs(i - j) > band] = np.inf
    total = np.full((n, t + 1, t + 1), np.inf, np.float32)  # total[:, i, j]: best path to frames (i - 1, j - 1)
    total[:, 0, 0] = 0
    for k in range(2, 2 * t + 1):  # one anti-diagonal i + j = k at a time: each cell needs only the two before
        i = np.arange(max(1, k - t), min(t, k - 1) + 1)
        j = k - i
        before = np.minimum(np.minimum(total[:, i - 1, j - 1], total[:, i - 1, j]), total[:, i, j - 1])
        total[:, i, j] = cost[:, i - 1, j - 1] + before
    rows = np.arange(n)
    sums, counts = np.zeros((n, t)), np.zeros((n, t))
    i, j = np.full(n, t), np.full(n, t)
    walking = np.ones(n, bool)
    while walking.any():  # back from the last frames, every clip at once
        sums[rows[walking], i[walking] - 1] += j[walking] - 1
        counts[rows[walking], i[walking] - 1] += 1
        step = np.stack([total[rows, i - 1, j - 1], total[rows, i - 1, j], total[rows, i, j - 1]]).argmin(0)
        walking &= (i > 1) | (j > 1)
        i = np.where(walking & (step != 2), i - 1, i)
        j = np.where(walking & (step != 1), j - 1, j)
        i, j = np.maximum(i, 1), np.maximum(j, 1)
    return _between_frames(reference, moving, np.rint(sums / np.maximum(counts, 1)).astype(int))


def _between_frames(reference: np.ndarray, moving: np.ndarray, matched: np.ndarray) -> np.ndarray:
    """Each frame's match [N, T] moved to the nearest point of `moving`'s path between the matched frame and the
    nearer of its neighbours (features [N, T, F]): a match between frames, so a clip matched on every STRIDE-th
    frame is not off by up to half a stride, and a frame that matches exactly stays where it is."""
    n, t = matched.shape
    rows = np.arange(n)[:, None]
    here = reference - moving[rows, matched]
    best = np.zeros((n, t))
    best_miss = (here ** 2).sum(-1)
    for side in (-1, 1):
        other = np.clip(matched + side, 0, moving.shape[1] - 1)
        step = moving[rows, other] - moving[rows, matched]
        length = (step ** 2).sum(-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            along = np.clip(np.where(length > 0, (here * step).sum(-1) / length, 0.0), 0.0, 1.0)
        miss = ((here - along[..., None] * step) ** 2).sum(-1)
        better = miss < best_miss
        best = np.where(better, side * along, best)
        best_miss = np.where(better, miss, best_miss)
    return matched + best


def smooth_frame_map(frames: np.ndarray, sigma: float = MAP_SMOOTH) -> np.ndarray:
    """A frame map [N, T] smoothed (the ends extended as straight lines, so an even map stays as it is) and kept
    non-decreasing within [0, T - 1]: time that moves evenly."""
    t = frames.shape[1]
    if sigma > 0 and t > 1:
        radius = min(int(np.ceil(3 * sigma)), t - 1)  # reflecting needs fewer than t frames each side
        kernel = gaussian_kernel(sigma, radius)
        padded = np.pad(frames, ((0, 0), (radius, radius)), mode="reflect", reflect_type="odd")
        frames = np.stack([np.convolve(row, kernel, mode="valid") for row in padded])
    return np.clip(np.maximum.accumulate(frames, axis=1), 0, t - 1)


def warp(clips: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Clips [N, T, J, 3] read at fractional frames [N, T'] (linear between frames): [N, T', J, 3]."""
    low = np.floor(frames).astype(int)
    high = np.minimum(low + 1, clips.shape[1] - 1)
    frac = (frames - low)[..., None, None]
    rows = np.arange(clips.shape[0])[:, None]
    return (clips[rows, low] * (1 - frac) + clips[rows, high] * frac).astype(np.float32)


def timing_of(target: np.ndarray, source: np.ndarray, root: int, amount: float = 1.0) -> np.ndarray:
    """For clips [N, T, J, 3] a row, the frames of `source` that put it on `target`'s timing (`warp(source, ...)`
    moves like `target`): the DTW frame map on every STRIDE-th frame, drawn out to every frame and smoothed, CHUNK
    clips at a time. `amount` scales how far the map moves from the source's own timing (0: unchanged, 1: the
    target's, 2: twice the change)."""
    t = target.shape[1]
    if len(target) == 0:
        return np.zeros(target.shape[:2])
    coarse = np.unique(np.append(np.arange(0, t, STRIDE), t - 1))  # the last frame too: the map ends where it should
    maps = np.concatenate([match_frames(pose_features(target[s:s + CHUNK, coarse], root),
                                        pose_features(source[s:s + CHUNK, coarse], root), BAND // STRIDE)
                           for s in range(0, len(target), CHUNK)])
    own = np.arange(t, dtype=np.float64)
    frames = np.stack([np.interp(own, coarse, np.interp(row, np.arange(len(coarse)), coarse)) for row in maps])
    return smooth_frame_map(own + amount * (frames - own), sigma=MAP_SMOOTH)
