"""What of a file is the take, for training (`dlord preprocess`) and use (`Engine.prepare`) alike: the frames in
view (`in_view`), past a bind pose it opens with (`past_the_bind_pose`), of its first subject (`first_subject`).
Read otherwise in training, a CMU conversion's T-pose frame was a training clip's start, its heading and place."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from dlord.formats.body.markersets import first_subject
from dlord.formats.motion import Motion


def the_take(motion: Motion) -> Motion:
    """`motion` as a take: its first subject's points, the frames in which something is seen, a bind pose it opens
    with held at its first pose."""
    return past_the_bind_pose(in_view(first_subject(motion)))


def in_view(motion: Motion) -> Motion:
    """`motion` from the first to the last frame in which any of its points is seen. A lab trial often starts before
    its subject walks into the capture volume and ends after they leave it; those frames, of no position, were held
    at the first and last pose seen (`fill_gaps`), a standing still no one did: BTK's Gait.c3d, a walk with 133 and
    160 of its 487 frames empty, read as a bow and was restyled proud as 7.1 s over 2.4 m (its 194 frames in view:
    a walk, 10.1 s over 8.6 m). The clip itself (no copy) when its first and last frames see something."""
    p = motion.positions
    if not len(p) or (~np.isnan(p[0])).any() and (~np.isnan(p[-1])).any():
        return motion
    seen = np.flatnonzero(~np.isnan(p).all(axis=(1, 2)))
    return frames_of(motion, int(seen[0]), int(seen[-1]) + 1)


# A take opens with a bind pose where its first step is at least BIND_JUMP[0] body sizes and BIND_JUMP[1] times any
# step of the BIND_JUMP[2] seconds after it
BIND_JUMP = (0.1, 3.0, 10.0)


def past_the_bind_pose(motion: Motion) -> Motion:
    """`motion` with the bind pose it opens with held at the take's first pose. CMU's BVH conversions (cgspeed's)
    and MotionBuilder exports begin with a frame of T-pose at the take's place, facing the rig's rest way, which the
    take jumps from: read as its start, it set the output's heading and timing (a CMU walk along +x behind such a
    frame facing +z, restyled elderly: along +z, in half the frames). The leading frames of one pose before a step
    that is `BIND_JUMP`; the clip itself (no copy) where it opens with none. Channels are held with the positions
    where they are kept (a clip read for its positions only reads them again from its file, frame for frame)."""
    p = motion.positions
    window = p[:min(len(p), int(BIND_JUMP[2] * motion.fps) + 2)]
    if len(window) < 4:
        return motion
    steps = np.fmax.reduce(np.linalg.norm(np.diff(window, axis=0), axis=-1), axis=1)  # (NaN: a frame unseen)
    extent = np.fmax.reduce(window, axis=(0, 1)) - np.fmin.reduce(window, axis=(0, 1))
    moved = np.flatnonzero(~(steps <= 1e-6 * np.nanmax(extent)))
    if not len(moved) or moved[0] + 3 > len(steps):
        return motion
    k = int(moved[0])
    first = p[k + 1]
    size = float(np.nanmax(np.fmax.reduce(first, axis=0) - np.fmin.reduce(first, axis=0)))
    after = np.fmax.reduce(steps[k + 1:])
    if not (steps[k] >= BIND_JUMP[0] * size and steps[k] > BIND_JUMP[1] * after):
        return motion
    def held(a):
        return None if a is None else np.concatenate([np.repeat(a[k + 1:k + 2], k + 1, axis=0), a[k + 1:]])
    return replace(motion, positions=held(p), rotations=held(motion.rotations),
                   translations=held(motion.translations))


def frames_of(motion: Motion, start: int, end: int) -> Motion:
    """Frames [start, end) of a clip, its channels with them."""
    cut = (lambda a: None if a is None else a[start:end])
    return replace(motion, positions=motion.positions[start:end], rotations=cut(motion.rotations),
                   translations=cut(motion.translations))
