"""Writing BVH: a Motion with a BVH skeleton (read from a file, or solved onto one by IK) back to BVH text."""
from __future__ import annotations

import os
import sys
from dataclasses import replace

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.body.rotations import (POSITION_CHANNELS, ROTATION_CHANNELS, continuous_euler_in_blocks,
                                         full_rotation_order)
from dlord.formats.body.skeleton import depth_first
from dlord.formats.errors import FormatError
from dlord.formats.files.bvh_frames import channel_columns, rig_to_write
from dlord.formats.motion import BvhSkeleton, Motion


# The writer indents one tab per level up to this depth, so a deep (valid) chain does not grow quadratically.
_MAX_INDENT = 32


def write_bvh(motion: Motion, path: str | os.PathLike, precision: int = 6) -> None:
    """Write `motion` on its own skeleton: same joints, offsets, channel layout and End Sites.

    Needs motion.skeleton and motion.rotations ([T, J, 3] Euler degrees in each joint's channel order, or
    [T, J, 3, 3] rotation matrices, written as `continuous_euler` angles), plus motion.translations where the
    skeleton has position channels. `path` "-" writes to stdout.
    """
    skeleton = rig_to_write(path, motion, "a BVH")
    unknown = {c for names in skeleton.channels for c in names} - set(POSITION_CHANNELS + ROTATION_CHANNELS)
    if unknown:
        raise FormatError(path, f"bad skeleton: unknown channel {', '.join(sorted(unknown))}")
    if np.ndim(motion.rotations) == 4 and np.shape(motion.rotations)[1:] == (len(skeleton.names), 3, 3):
        motion = replace(motion, rotations=_euler_channels(np.asarray(motion.rotations), skeleton))
    n_frames, first_block = _check_frames(path, motion, skeleton)  # every frame checked before a byte is written
    # a block at a time: a long clip needs no [T, C] copy of its channels
    blocks = (first_block if start == 0 else
              _frame_values(path, motion, skeleton, slice(start, start + _WRITE_FRAMES))
              for start in range(0, n_frames, _WRITE_FRAMES))
    write_frames(path, skeleton, 1.0 / motion.fps, n_frames, blocks, precision)


def write_frames(path: str | os.PathLike, skeleton: BvhSkeleton, frame_time: float, n_frames: int, blocks,
                 precision: int = 6) -> None:
    """The BVH text of `skeleton` and its `n_frames` frames, given as blocks of channel values [n, C] in the
    skeleton's column order (finite; an iterable, formatted as it comes), to `path` atomically ("-": stdout).
    An exception from `blocks` leaves no file (and an existing `path` as it was)."""
    order = depth_first(skeleton.parents)
    columns = _column_order(skeleton, order)
    text_head = (_hierarchy_text(skeleton, order, precision)
                 + f"MOTION\nFrames: {n_frames}\nFrame Time: {frame_time:.10g}\n")

    def frames_text(out) -> None:
        for block in blocks:
            out.write(fixed_point_text(block[:, columns], precision))

    if str(path) == "-":
        sys.stdout.write(text_head)
        frames_text(sys.stdout)
        return
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as out:
        out.write(text_head)
        frames_text(out)


_WRITE_FRAMES = 8192  # frames formatted per block


def fixed_point_text(values: np.ndarray, precision: int) -> str:
    """Rows of `values` [T, C] (finite) as np.savetxt(fmt=f"%.{precision}f", delimiter=" ") writes them, character
    for character, with the digits made by numpy: Python formats ~2.5 million numbers a second, which was most of
    a BVH write. A number is rounded to `precision` decimals by np.rint (half to even, as Python rounds the exact
    value); the few whose scaled value lies within float error of a tie, or is too large to be exact in float64,
    take their digits from Python itself."""
    values = np.asarray(values, np.float64)
    scale = 10 ** precision
    scaled = np.abs(values) * scale
    if not len(values) or scaled.max() >= 2.0 ** 62:  # (digits beyond int64: leave them all to Python)
        return "".join(" ".join(f"{v:.{precision}f}" for v in row) + "\n" for row in values.tolist())
    units = np.rint(scaled)
    unsure = (np.abs(np.abs(scaled - units) - 0.5) <= scaled * 2.0 ** -50) | (scaled >= 2.0 ** 52)
    units = units.astype(np.int64)
    units[unsure] = [int(f"{v:.{precision}f}".replace(".", "")) for v in np.abs(values[unsure]).tolist()]
    whole, fraction = np.divmod(units.reshape(-1), scale)
    width = len(str(int(whole.max())))
    # one row of characters per number (sign, whole digits, point, decimals, separator), 0 where a number has
    # no character; the text is the rest, number by number
    chars = np.zeros((1 + width + (precision > 0) + precision + 1, len(whole)), np.uint8)
    chars[0] = np.signbit(values.reshape(-1)) * ord("-")
    chars[1:1 + width] = _digits(whole, width)
    for k in range(1, width):  # no leading zeros
        chars[width - k] *= whole >= 10 ** k
    if precision:
        chars[width + 1] = ord(".")
        chars[width + 2:-1] = _digits(fraction, precision)
    chars[-1] = ord(" ")
    chars[-1, values.shape[1] - 1::values.shape[1]] = ord("\n")
    chars = np.ascontiguousarray(chars.T).reshape(-1)
    return chars[chars != 0].tobytes().decode("ascii")


def _digits(numbers: np.ndarray, count: int) -> np.ndarray:
    """[count, N] ASCII digits of whole numbers [N] >= 0 below 10 ** count, leading zeros included."""
    out = np.empty((count, len(numbers)), np.uint8)
    rest = numbers.astype(np.int32) if count <= 9 else numbers  # (int32 divides faster)
    for k in range(count - 1, -1, -1):
        above = rest // 10
        out[k] = rest - 10 * above + ord("0")
        rest = above
    return out


def _euler_channels(matrices: np.ndarray, skeleton: BvhSkeleton) -> np.ndarray:
    """`continuous_euler` degrees [T, J, 3] of local rotations [T, J, 3, 3] in each joint's channel order, a block
    of frames at a time (`continuous_euler_in_blocks`)."""
    return continuous_euler_in_blocks(len(matrices), lambda rows: matrices[rows].astype(np.float64),
                                      [full_rotation_order(c) for c in skeleton.channels], _WRITE_FRAMES)


def _check_frames(path, motion: Motion, skeleton: BvhSkeleton) -> tuple[int, np.ndarray]:
    """The number of frames and the first block's channel values, once every block of channel values is known to
    be writable (else FormatError)."""
    rotations = np.asarray(motion.rotations)
    n_frames = len(rotations) if rotations.ndim >= 3 else 0
    first = _frame_values(path, motion, skeleton, slice(0, _WRITE_FRAMES))
    for start in range(_WRITE_FRAMES, n_frames, _WRITE_FRAMES):
        _frame_values(path, motion, skeleton, slice(start, start + _WRITE_FRAMES))
    return n_frames, first


def _frame_values(path, motion: Motion, skeleton: BvhSkeleton, frames: slice = slice(None)) -> np.ndarray:
    """The channel values [T, C] of `frames` in the skeleton's (file) column order."""
    n_joints = len(skeleton.names)
    rotations = np.asarray(motion.rotations)
    if rotations.ndim >= 3:
        rotations = rotations[frames]
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (n_joints, 3) or len(rotations) == 0:
        shape = [len(motion.rotations), *rotations.shape[1:]] if rotations.ndim else []  # the clip's, not a block's
        raise FormatError(path, f"rotations must be [T, {n_joints}, 3] for this {n_joints}-joint skeleton, "
                                f"got {shape}")
    if not np.isfinite(motion.fps) or motion.fps <= 0:
        raise FormatError(path, f"fps must be positive, got {motion.fps}")
    positions, rotation_slots = channel_columns(skeleton)
    values = np.empty((len(rotations), skeleton.n_channels))
    if positions:
        translations = motion.translations
        if translations is None or np.shape(translations) != (len(motion.rotations), n_joints, 3):
            raise FormatError(path, f"the skeleton has position channels, so translations [T, {n_joints}, 3] "
                                    "are needed")
        translations = np.asarray(translations[frames], np.float64)
        column, joint, axis = np.array(positions).T
        values[:, column] = translations[:, joint, axis]
    if rotation_slots:
        column, joint, slot = np.array(rotation_slots).T
        values[:, column] = rotations[:, joint, slot]
    if not np.isfinite(values).all():
        raise FormatError(path, "the channel values contain NaN or inf")
    return values


def _column_order(skeleton: BvhSkeleton, order: list[int]) -> np.ndarray:
    starts = np.concatenate([[0], np.cumsum([len(c) for c in skeleton.channels])])
    return np.concatenate([np.arange(starts[j], starts[j + 1]) for j in order]).astype(np.int64)


def _hierarchy_text(skeleton: BvhSkeleton, order: list[int], precision: int) -> str:
    def vec(v) -> str:
        return " ".join(f"{x:.{precision}f}" for x in v)

    depth = {-1: -1}
    lines = ["HIERARCHY"]
    open_blocks: list[int] = []  # joints whose "}" is still to come

    def close_until(parent: int) -> None:
        while open_blocks and open_blocks[-1] != parent:
            j = open_blocks.pop()
            lines.append("\t" * min(depth[j], _MAX_INDENT) + "}")

    for j in order:
        parent = int(skeleton.parents[j])
        close_until(parent)
        depth[j] = depth[parent] + 1
        pad = "\t" * min(depth[j], _MAX_INDENT)
        lines.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {skeleton.names[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {vec(skeleton.offsets[j])}")
        channels = skeleton.channels[j]
        lines.append(f"{pad}\tCHANNELS {len(channels)}" + "".join(f" {c}" for c in channels))
        if skeleton.end_sites[j] is not None:
            lines += [f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {vec(skeleton.end_sites[j])}", f"{pad}\t}}"]
        open_blocks.append(j)
    close_until(-2)
    return "\n".join(lines) + "\n"
