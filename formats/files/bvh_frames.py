"""A BVH file's frame block as numbers: one numpy call, and, only when that fails, the examination that names
the line that is too short or too long, the token that is not a number, or where the file was cut; and which column
of a frame is which joint's channel (`channel_columns`, `split_channels`), for the reader and the writer alike."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from dlord.formats.body.rotations import POSITION_CHANNELS
from dlord.formats.errors import FormatError
from dlord.formats.motion import BvhSkeleton

_ASCII_WHITESPACE = np.zeros(256, dtype=bool)
_ASCII_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True  # what bytes.split() splits on


def parse_frames(path: Path, block: str, n_frames: int, n_channels: int, first_line: int) -> np.ndarray:
    """The frame block as float64 [n_frames, n_channels], parsed in one numpy call.

    Only when that fails is the block examined further (again without a Python loop over lines), to say
    which line is too short or too long, or where the file was cut.
    """
    # numpy sizes its buffer from max_rows: never from the header alone, which may promise any number of frames
    rows = min(n_frames, block.count("\n") + 1)
    try:  # numpy's C text parser: whitespace-separated, blank lines skipped, every row as wide as the first
        values = np.loadtxt(io.StringIO(block), dtype=np.float64, comments=None, max_rows=rows, ndmin=2)
    except ValueError:
        values = None
    if values is None or values.shape != (n_frames, n_channels):
        values = _examine_frames(path, block.encode("utf-8"), n_frames, n_channels, first_line)
    out_of_range = np.flatnonzero(~(np.abs(values.reshape(-1)) <= MAX_VALUE))  # (nan and inf too)
    if len(out_of_range):
        bad = int(out_of_range[0])
        token_line, _, _ = _line_layout(block.encode("utf-8"))
        raise FormatError(path, f"{values.flat[bad]} value on line {first_line + int(token_line[bad])} "
                                f"(frame values must be finite, at most {MAX_VALUE:g}: a damaged value?)")
    return values


MAX_VALUE = 1e15  # |channel value| at most: beyond it no rig moves (1e13 m in cm), and float32 positions overflow


def _line_layout(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(0-based line of every token, the non-blank lines, their token counts), with bytes.split()'s tokens."""
    raw = np.frombuffer(data, dtype=np.uint8)
    blank = _ASCII_WHITESPACE[raw]
    after_blank = np.ones_like(blank)
    after_blank[1:] = blank[:-1]
    token_starts = np.flatnonzero(~blank & after_blank)
    token_line = np.searchsorted(np.flatnonzero(raw == 10), token_starts)
    per_line = np.bincount(token_line, minlength=1)
    lines = np.flatnonzero(per_line)
    return token_line, lines, per_line[lines]


def _examine_frames(path: Path, data: bytes, n_frames: int, n_channels: int, first_line: int) -> np.ndarray:
    """Raise the FormatError that says what is wrong with a frame block numpy could not parse.

    Returns the values should the block be fine after all (numpy and bytes.split() disagreeing on whitespace).
    """
    token_line, lines, widths = _line_layout(data)
    promised = f"Frames: says {n_frames}"
    wrong = np.flatnonzero(widths[:n_frames] != n_channels)
    if len(wrong):
        k = int(wrong[0])
        where = f"line {first_line + int(lines[k])} has {int(widths[k])} values, expected {n_channels}"
        if k == len(lines) - 1 and widths[k] < n_channels:
            raise FormatError(path, f"frame data ends inside frame {k + 1} ({where}); {promised}: truncated?")
        raise FormatError(path, f"wrong number of values: {where} (one per channel)")
    if len(lines) < n_frames:
        raise FormatError(path, f"only {len(lines)} frames found, {promised}: truncated?")
    return _parse_tokens_slowly(path, data, n_frames * n_channels, token_line, first_line).reshape(n_frames,
                                                                                                   n_channels)


def _parse_tokens_slowly(path: Path, data: bytes, count: int, token_line: np.ndarray, first_line: int) -> np.ndarray:
    """The first `count` whitespace-separated values, naming the line of the first one that is not a number."""
    tokens = data.split()[:count]
    for index, token in enumerate(tokens):
        if not is_number(token):
            text = token[:40].decode("utf-8", "replace")
            raise FormatError(path, f"non-numeric value '{text}' on line {first_line + int(token_line[index])}")
    return np.array(tokens, dtype=np.float64)


def is_number(token: str | bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


_AXIS = {"X": 0, "Y": 1, "Z": 2}


def channel_columns(skeleton: BvhSkeleton) -> tuple[list[tuple[int, int, int]], list[tuple[int, int, int]]]:
    """(column, joint, axis) of every position channel and (column, joint, slot) of every rotation channel.

    The slot of a rotation channel is its place among the joint's rotation channels (the Euler order).
    """
    positions, rotations = [], []
    column = 0
    for joint, names in enumerate(skeleton.channels):
        slot = 0
        for name in names:
            if name in POSITION_CHANNELS:
                positions.append((column, joint, _AXIS[name[0]]))
            else:
                rotations.append((column, joint, slot))
                slot += 1
            column += 1
    return positions, rotations


def split_channels(skeleton: BvhSkeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame values [T, C] to local translations and Euler angles, both [T, J, 3]."""
    n_frames, n_joints = len(values), len(skeleton.names)
    translations = np.repeat(skeleton.offsets[None], n_frames, axis=0)
    rotations = np.zeros((n_frames, n_joints, 3))
    positions, rotation_slots = channel_columns(skeleton)
    if positions:
        column, joint, axis = np.array(positions).T
        translations[:, joint, axis] = values[:, column]
    if rotation_slots:
        column, joint, slot = np.array(rotation_slots).T
        rotations[:, joint, slot] = values[:, column]
    return translations, rotations


def rig_to_write(path, motion, what: str) -> BvhSkeleton:
    """The skeleton of a motion written as joint rotations (`what`: "a BVH", "an FBX"), checked: a one-line
    FormatError for a motion of positions only or a tree whose parents do not come first."""
    from dlord.formats.body.skeleton import check_parents

    skeleton = motion.skeleton
    if skeleton is None or motion.rotations is None:
        raise FormatError(path, f"{what} needs a skeleton with joint rotations (this motion has positions only; "
                                "read it from a BVH or FBX or fit it to a skeleton first)")
    try:
        check_parents(skeleton.parents)
    except ValueError as exc:
        raise FormatError(path, f"bad skeleton: {exc}") from None
    return skeleton
