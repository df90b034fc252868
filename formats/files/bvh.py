"""BVH: own hierarchy parser, one-step numpy frame parsing, vectorized forward kinematics, and a writer.

Every malformed input becomes a FormatError naming the file and the reason; the parser walks its token list
with an index that only moves forward, so no input can make it loop.
"""
from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from dlord.formats.errors import FormatError, FormatWarning, warn_duplicate_names
from dlord.formats.files.bvh_frames import MAX_VALUE, is_number, parse_frames, split_channels
from dlord.formats.files.bvh_writer import write_bvh, write_frames
from dlord.formats.motion import BvhSkeleton, Motion
from dlord.formats.registry import FormatSpec
from dlord.formats.body.geometry import frame_blocks
from dlord.formats.body.humanoid import body_space
from dlord.formats.body.rotations import POSITION_CHANNELS, ROTATION_CHANNELS, local_rotation_matrices
from dlord.formats.body.skeleton import forward_kinematics, longest_chain
from dlord.formats.body.units import guess_units


# Position channels whose values stay within this fraction of their length are a fixed bone.
_FIXED_BONE_TOLERANCE = 1e-4

_MOTION_LINE = re.compile(r"^[ \t]*MOTION[ \t]*\r?$", re.M)
_FRAMES_LINE = re.compile(r"Frames:\s*(\S*)\s*$")
_FRAME_TIME_LINE = re.compile(r"Frame\s+Time:\s*(\S*)\s*$")
# Frame rates a motion file can mean: up to 10 kHz (mocap runs at 30 to 2000 Hz), at least one frame an hour.
_FRAME_TIME_RANGE = (1e-4, 3600.0)


# ---------------------------------------------------------------------------------------------- reading

def read_bvh(path: str | os.PathLike, end_sites: bool = False, units: str | None = None,
             up: str | None = None, channels: bool | str = True) -> Motion:
    """Read a BVH file into a Motion with world joint positions, the skeleton and the local channels.

    end_sites: also return End Site positions, as extra joints named "<parent>_End" after the real ones.
    units / up: the unit of the file's numbers and its up axis; when None they are detected from the body
    (`body_space`: leg length, head above the feet; for a rig that is no humanoid the units from the skeleton's
    height, `skeleton_height`, and up "y"), and the guesses kept in motion.meta["units_guessed"] / ["up_guessed"].
    channels: True (or "float64") keeps the local channels exactly (motion.rotations / translations, float64
    [T, J, 3] each: together four times the float32 positions); "float32" keeps them in half that, for a user of
    the channels as a prior, not to write them back (stylize's inverse kinematics onto the content rig); False
    for a reader of positions only (`dlord info`, conversion to NPZ), whose motion keeps the skeleton but no
    channels, so a large file costs little more than its positions.
    motion.meta always holds "frame_time" (as written in the file) and "height" (in file units).
    """
    path = Path(path)
    dtype = _channel_dtype(channels)
    streamed = None if end_sites else _read_streaming(path, dtype)
    if streamed is not None:  # the usual, well-formed file: read in chunks, memory grows with the frames read
        skeleton, frame_time, translations, rotations, world_pos, height = streamed
    else:  # anything unusual: the whole text at once, which names what is wrong and where
        skeleton, frame_time, translations, rotations, world_pos, world_rot = _read_whole(path)
        height = skeleton_height(skeleton, translations)
        translations, rotations = ((None, None) if dtype is None else
                                   (translations.astype(dtype, copy=False), rotations.astype(dtype, copy=False)))
    names, parents = list(skeleton.names), skeleton.parents
    if end_sites:
        world_pos, names, parents = _append_end_sites(skeleton, world_pos, world_rot)

    meta = {"frame_time": frame_time, "height": height}
    motion = Motion(positions=world_pos, joint_names=names, parents=parents, fps=1.0 / frame_time,
                    units=units or "unknown", up_axis=up or "y", source=str(path), skeleton=skeleton,
                    rotations=rotations, translations=translations, meta=meta)
    if units is None or up is None:
        space = body_space(motion)
        if units is None:
            found = space[0] if space and space[0] != "unknown" else guess_units(height, "skeleton")
            motion.units = meta["units_guessed"] = found
        if up is None:
            motion.up_axis = meta["up_guessed"] = space[1] if space else "y"
    return motion


def _read_whole(path: Path):
    text = _decode(path)
    motion_match = _MOTION_LINE.search(text)
    hierarchy_end = motion_match.start() if motion_match else len(text)
    skeleton = _parse_hierarchy(path, text[:hierarchy_end])
    if motion_match is None:
        raise FormatError(path, "no MOTION section after the hierarchy")
    line_no = text.count("\n", 0, motion_match.start()) + 1
    after_motion = motion_match.end() + 1  # past the MOTION line's "\n" (or the end of the text)
    n_frames, frame_time, data_start, data_line = _parse_motion_header(path, text, after_motion, line_no)
    values = parse_frames(path, text[data_start:], n_frames, skeleton.n_channels, data_line)
    warn_rows_after(path, n_frames, len(_TEXT_ROW.findall(text, data_start)) - n_frames)

    translations, rotations = split_channels(skeleton, values)
    world_pos, world_rot = forward_kinematics(skeleton.parents, translations,
                                              local_rotation_matrices(skeleton, rotations))
    return skeleton, frame_time, translations, rotations, world_pos, world_rot


_CHUNK_BYTES = 1 << 22  # header text read per step while looking for the MOTION section
_FRAME_BYTES = 1 << 20  # frame text parsed (and turned into positions) per step: ~10 MB of float64 working arrays


def _channel_dtype(channels: bool | str):
    """The dtype `read_bvh(channels=...)` keeps the channels in (None: not kept)."""
    if channels is False or channels == "none":
        return None
    if channels is True or channels in ("float64", "float32"):
        return np.float32 if channels == "float32" else np.float64
    raise ValueError(f"channels must be True, False, 'float64', 'float32' or 'none', got {channels!r}")


def _read_streaming(path: Path, dtype=np.float64):
    """(skeleton, frame time, translations, rotations, world positions, skeleton height) read chunk by chunk, or
    None when the file is anything but plain (then the whole-text reader runs and names the problem).
    translations / rotations are kept in `dtype`, None when it is None."""
    try:
        with open(path, "rb") as handle:
            skeleton, frame_time, n_frames, start, blocks = _streamed_blocks(path, handle)
            rest = os.fstat(handle.fileno()).st_size - start
            # at most one frame per 2 bytes a value: np.empty touches no memory until frames are written
            capacity = min(n_frames, rest // (2 * skeleton.n_channels) + 1)
            return (skeleton, frame_time, *_stream_frames(blocks, skeleton, capacity, dtype))
    except (FormatError, UnicodeDecodeError, ValueError, OSError):
        return None


class _NotPlain(ValueError):
    """A file the streaming reader leaves to the whole-text reader (which names what is wrong)."""


def _streamed_blocks(path: Path, handle, warn_after: bool = True):
    """(skeleton, frame time, frames, the frames' byte offset, their values' blocks) of an open BVH file: the header
    parsed, the frames an iterator of float64 [n, C] blocks read `_FRAME_BYTES` at a time, in the file's column
    order. Anything but a plain file raises _NotPlain (a ValueError), here or from the blocks, or the parser's
    FormatError. warn_after: warn where rows follow the promised frames (`warn_rows_after`), once the frames are
    read (not when the same file is read again)."""
    head = handle.read(_CHUNK_BYTES)
    while True:  # the header: up to the Frame Time line
        motion = re.search(rb"^[ \t]*MOTION[ \t]*\r?\n([^\n]*\n){2}", head, re.M)
        if motion or len(head) > 64 * _CHUNK_BYTES:
            break
        more = handle.read(_CHUNK_BYTES)
        if not more:
            break
        head += more
    if motion is None or head.startswith(b"\xef\xbb\xbf"):
        raise _NotPlain("no plain header")
    header = head[:motion.end()].decode("utf-8")
    skeleton = _parse_hierarchy(path, header[:header.rindex("MOTION")])
    n_frames, frame_time, _, _ = _parse_motion_header(path, header, header.rindex("MOTION") + 7, 1)
    return (skeleton, frame_time, n_frames, motion.end(),
            _value_blocks(handle, head[motion.end():], skeleton.n_channels, n_frames, path if warn_after else None))


def _value_blocks(handle, pending: bytes, n_channels: int, n_frames: int, warn_path: Path | None = None):
    """Frame text -> float64 values [n, n_channels], one block of whole lines at a time, `n_frames` rows in all.

    A block is the whole lines of up to `_FRAME_BYTES` (or one longer line), the header's read included; the part
    line after it waits for the next read. Rows after the last frame are not read, as by the whole-text reader
    (but counted and warned about, with `warn_path`)."""
    done, ended, rows_after = 0, False, 0
    while done < n_frames:
        try:
            if not ended and (len(pending) < _FRAME_BYTES or b"\n" not in pending):
                more = handle.read(_FRAME_BYTES)
                pending, ended = pending + more, not more
            cut = pending.rfind(b"\n", 0, _FRAME_BYTES) + 1 or pending.find(b"\n") + 1 or (len(pending) if ended else 0)
            block, pending = pending[:cut], pending[cut:]
            if not block.strip():
                if ended:
                    break
                continue
            values = np.loadtxt(block.decode("ascii").splitlines(), dtype=np.float64, comments=None, ndmin=2)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise _NotPlain(str(exc)) from None
        del block
        # (a value out of range, nan or inf: the slow path names it)
        if values.shape[1] != n_channels or not (np.abs(values) <= MAX_VALUE).all():
            raise _NotPlain("not a plain frame block")
        rows_after = len(values) - (n_frames - done)  # (a block's rows after the last frame, if it holds it)
        values = values[:n_frames - done]
        done += len(values)
        yield values
    if done != n_frames:
        raise _NotPlain("fewer frames than the header says")
    if warn_path is not None:
        rows = max(rows_after, 0)
        while True:  # whole lines at a time: a row cut by a read is counted once
            more = handle.read(_FRAME_BYTES)
            pending += more
            cut = pending.rfind(b"\n") + 1 if more else len(pending)
            rows += len(_ROW.findall(pending[:cut]))
            pending = pending[cut:]
            if not more:
                break
        warn_rows_after(warn_path, n_frames, rows)


_ROW = re.compile(rb"^[ \t]*\S", re.M)  # a line with text on it
_TEXT_ROW = re.compile(_ROW.pattern.decode(), re.M)


def warn_rows_after(path: Path, n_frames: int, rows: int) -> None:
    """Warn that `rows` lines of text follow the `n_frames` frames the header promised: a file whose 'Frames:' was
    not updated after an edit plays the promised frames only, as other BVH readers do."""
    if rows:
        warnings.warn(FormatWarning(f"{path}: {rows} more row{'s' if rows != 1 else ''} after the {n_frames} frames "
                                    f"'Frames:' promises; read {n_frames} (correct 'Frames:' to read them)"))


def _stream_frames(blocks, skeleton: BvhSkeleton, capacity: int, dtype):
    """Value blocks -> channels and forward kinematics, a block at a time.

    Only the float32 world positions (and the channels, in `dtype` unless None) are kept for the whole clip, every
    buffer sized by the file's bytes (`capacity` frames), never by the header alone. The translations' first frame
    and range, which `skeleton_height` needs, are gathered on the way."""
    n_joints = len(skeleton.names)
    channels = dtype is not None
    translations = np.empty((capacity, n_joints, 3), dtype) if channels else None
    rotations = np.empty((capacity, n_joints, 3), dtype) if channels else None
    world_pos = np.empty((capacity, n_joints, 3), np.float32)
    first = low = high = None
    done = 0
    for values in blocks:
        end = done + len(values)
        if end > capacity:
            raise _NotPlain("more frames than the file has room for")
        local_t, local_r = split_channels(skeleton, values)
        if channels:
            translations[done:end], rotations[done:end] = local_t, local_r
        world_pos[done:end] = forward_kinematics(skeleton.parents, local_t,
                                                 local_rotation_matrices(skeleton, local_r))[0]
        if first is None:
            first, low, high = local_t[0], local_t.min(axis=0), local_t.max(axis=0)
        else:
            low, high = np.minimum(low, local_t.min(axis=0)), np.maximum(high, local_t.max(axis=0))
        done = end
    return translations, rotations, world_pos, _height(skeleton, first, high - low)


def read_channel_blocks(path: str | os.PathLike, skeleton: BvhSkeleton, n_frames: int):
    """The local channels of BVH `path` read again, a block of frames at a time: (translations, rotations) float64
    [n, J, 3] each, the numbers `read_bvh` gives, for a user of a long clip's channels that read its positions only
    (`read_bvh(channels=False)`) and must not hold them all (`dlord stylize`'s inverse kinematics prior).
    FormatError when the file is no longer the one read (another skeleton or frame count)."""
    path = Path(path)
    handle = streamed = None
    try:
        handle = open(path, "rb")
        streamed = _streamed_blocks(path, handle, warn_after=False)
    except (FormatError, UnicodeDecodeError, ValueError, OSError):  # an unusual file: the whole text, as it was read
        if handle is not None:
            handle.close()
    if streamed is None:
        with warnings.catch_warnings():  # (read again: what is odd in it was said when it was first read)
            warnings.simplefilter("ignore", FormatWarning)
            motion = read_bvh(path)
        _check_same(path, motion.skeleton, motion.n_frames, skeleton, n_frames)
        yield motion.translations, motion.rotations
        return
    found, _, frames, _, blocks = streamed
    with handle:
        _check_same(path, found, frames, skeleton, n_frames)
        try:
            for values in blocks:
                yield split_channels(found, values)
        except _NotPlain as exc:
            raise FormatError(path, f"cannot read its channels again ({exc})") from None


def _check_same(path: Path, found: BvhSkeleton, frames: int, skeleton: BvhSkeleton, n_frames: int) -> None:
    if (frames != n_frames or found.names != skeleton.names or found.channels != skeleton.channels
            or not np.array_equal(found.offsets, skeleton.offsets)):
        raise FormatError(path, "the file changed since it was read (another skeleton or frame count)")


def convert_bvh(source: str | os.PathLike, path: str | os.PathLike, precision: int = 6) -> bool:
    """Write BVH `source` as `path` (atomically) a block of frames at a time, straight from the reader to the writer:
    the text `write_bvh(read_bvh(source), path)` writes, byte for byte, in memory that does not grow with the clip.
    False, writing nothing, for a file that is anything but plain (the caller reads and writes it whole, which
    names what is wrong)."""
    source = Path(source)
    try:
        handle = open(source, "rb")
    except OSError:
        return False
    with handle:
        try:
            skeleton, frame_time, n_frames, _, blocks = _streamed_blocks(source, handle)
        except (FormatError, UnicodeDecodeError, ValueError, OSError):
            return False
        try:  # the frame time as written from a Motion (fps = 1 / frame time), for the same digits
            write_frames(path, skeleton, 1.0 / (1.0 / frame_time), n_frames, blocks, precision)
        except _NotPlain:  # (the partial output is removed: an atomic write)
            return False
    warn_duplicate_names(source, skeleton.names)  # as `formats.read` does
    return True


def _decode(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read the file ({exc.strerror or exc})") from exc
    if not raw.strip():
        raise FormatError(path, "empty file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None
    text = text.removeprefix("\ufeff")
    if "\n" not in text and "\r" in text:  # classic Mac line ends
        text = text.replace("\r", "\n")
    return text


class _Tokens:
    """The hierarchy as (token, line number) pairs, consumed strictly forward."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.items = [(tok, n) for n, line in enumerate(text.split("\n"), 1) for tok in line.split()]
        self.i = 0

    def more(self) -> bool:
        return self.i < len(self.items)

    def _ends(self, what: str, inside: str) -> FormatError:
        last_line = self.items[-1][1] if self.items else 1
        return FormatError(self.path, f"file ends inside the hierarchy ({inside}) while expecting {what} "
                                      f"after line {last_line}: truncated?")

    def take(self, what: str, inside: str) -> tuple[str, int]:
        i = self.i
        if i >= len(self.items):
            raise self._ends(what, inside)
        self.i = i + 1
        return self.items[i]

    def expect(self, word: str, inside: str) -> int:
        tok, line = self.take(f"'{word}'", inside)
        if tok != word:
            raise FormatError(self.path, f"expected '{word}' {inside}, found '{tok}' (line {line})")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        """The remaining tokens on `line`, leaving a trailing '{' for the caller."""
        out = []
        while self.more() and self.items[self.i][1] == line and self.items[self.i][0] != "{":
            out.append(self.items[self.i][0])
            self.i += 1
        return out

    def numbers(self, count: int, what: str, inside: str) -> list[float]:
        chunk = self.items[self.i:self.i + count]
        if len(chunk) < count:
            raise self._ends(f"{what} values", inside)
        self.i += count
        try:
            values = [float(tok) for tok, _ in chunk]
        except ValueError:
            tok, line = next(item for item in chunk if not is_number(item[0]))
            raise FormatError(self.path, f"{what} {inside} is not a number: '{tok[:40]}' (line {line})") from None
        if not all(map(math.isfinite, values)):
            tok, line = next(item for item in chunk if not math.isfinite(float(item[0])))
            raise FormatError(self.path, f"{what} {inside} is not finite: '{tok}' (line {line})")
        if not all(abs(v) <= MAX_VALUE for v in values):
            tok, line = next(item for item in chunk if not abs(float(item[0])) <= MAX_VALUE)
            raise FormatError(self.path, f"{what} {inside} is out of range: '{tok}' (line {line}; a damaged value? "
                                         f"offsets and channels are at most {MAX_VALUE:g})")
        return values


def _parse_hierarchy(path: Path, text: str) -> BvhSkeleton:
    tokens = _Tokens(path, text)
    if not tokens.more():
        raise FormatError(path, "no HIERARCHY section")
    first, line = tokens.take("HIERARCHY", "at the start")
    if first != "HIERARCHY":
        raise FormatError(path, f"does not start with HIERARCHY (found '{first[:40]}' on line {line})")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float] | None] = []
    channels: list[list[str]] = []
    end_sites: list[np.ndarray | None] = []
    stack: list[int] = []  # the joints whose blocks are open

    def open_joint(keyword_line: int, parent: int) -> None:
        name = " ".join(tokens.rest_of_line(keyword_line))
        if not name:
            raise FormatError(path, f"joint without a name (line {keyword_line})")
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append([])
        end_sites.append(None)
        tokens.expect("{", f"after joint '{name}'")
        stack.append(len(names) - 1)

    while tokens.more():
        if not stack:
            tok, line = tokens.take("ROOT", "at the top level")
            if tok != "ROOT":
                raise FormatError(path, f"expected ROOT or MOTION, found '{tok[:40]}' (line {line})")
            open_joint(line, -1)
            continue
        joint = stack[-1]
        inside = f"in joint '{names[joint]}'"
        tok, line = tokens.take("a joint entry", inside)
        if tok == "OFFSET":
            offsets[joint] = tokens.numbers(3, "OFFSET", inside)
        elif tok == "CHANNELS":
            channels[joint] = _parse_channels(path, tokens, inside, line)
        elif tok == "JOINT":
            open_joint(line, joint)
        elif tok == "End":
            tokens.expect("Site", inside)
            if end_sites[joint] is not None:
                raise FormatError(path, f"second End Site {inside} (line {line})")
            tokens.expect("{", f"after End Site {inside}")
            tokens.expect("OFFSET", f"in the End Site {inside}")
            end_sites[joint] = np.array(tokens.numbers(3, "End Site OFFSET", inside))
            tokens.expect("}", f"closing the End Site {inside}")
        elif tok == "}":
            if offsets[joint] is None:
                raise FormatError(path, f"joint '{names[joint]}' has no OFFSET (block ends on line {line})")
            stack.pop()
        else:
            raise FormatError(path, f"unexpected '{tok[:40]}' {inside} (line {line})")
    if stack:
        raise FormatError(path, f"file ends inside the hierarchy (joint '{names[stack[-1]]}' is not closed): "
                                "truncated?")
    if not names:
        raise FormatError(path, "no ROOT joint in the hierarchy")
    skeleton = BvhSkeleton(names=names, parents=np.array(parents, dtype=np.int64),
                           offsets=np.array(offsets, dtype=np.float64), channels=channels, end_sites=end_sites)
    if skeleton.n_channels == 0:
        raise FormatError(path, "the hierarchy declares no channels")
    return skeleton


def _parse_channels(path: Path, tokens: _Tokens, inside: str, line: int) -> list[str]:
    count_tok, _ = tokens.take("the channel count", inside)
    if not count_tok.isdigit():
        raise FormatError(path, f"CHANNELS count {inside} is not a whole number: '{count_tok}' (line {line})")
    names = [tokens.take("a channel name", inside)[0] for _ in range(int(count_tok))]
    for name in names:
        if name not in POSITION_CHANNELS + ROTATION_CHANNELS:
            raise FormatError(path, f"unknown channel '{name[:40]}' {inside} (line {line}); "
                                    "expected X/Y/Z position or rotation")
    if len(set(names)) != len(names):
        raise FormatError(path, f"repeated channel {inside} (line {line}): {' '.join(names)}")
    return names


def _parse_motion_header(path: Path, text: str, pos: int, line_no: int) -> tuple[int, float, int, int]:
    """Frames and Frame Time after MOTION; returns (frames, frame time, data offset, data's first line number)."""

    def next_line(pos: int, line_no: int, what: str) -> tuple[str, int, int]:
        while pos < len(text):  # every pass moves pos forward by one line
            end = text.find("\n", pos)
            end = len(text) if end < 0 else end
            line, pos, line_no = text[pos:end].strip(), end + 1, line_no + 1
            if line:
                return line, pos, line_no
        raise FormatError(path, f"no '{what}' line after MOTION (file ends on line {line_no}): truncated?")

    line, pos, line_no = next_line(pos, line_no, "Frames:")
    match = _FRAMES_LINE.fullmatch(line)
    if not match:
        raise FormatError(path, f"expected 'Frames: N' after MOTION, found '{line[:40]}' (line {line_no})")
    if not match.group(1).isdigit():
        raise FormatError(path, f"Frames: '{match.group(1)[:40]}' is not a whole number (line {line_no})")
    n_frames = int(match.group(1))
    if n_frames == 0:
        raise FormatError(path, "the file has 0 frames")
    line, pos, line_no = next_line(pos, line_no, "Frame Time:")
    match = _FRAME_TIME_LINE.fullmatch(line)
    if not match:
        raise FormatError(path, f"expected 'Frame Time: SECONDS' after Frames, found '{line[:40]}' (line {line_no})")
    try:
        frame_time = float(match.group(1))
    except ValueError:
        raise FormatError(path, f"Frame Time '{match.group(1)[:40]}' is not a number (line {line_no})") from None
    low, high = _FRAME_TIME_RANGE
    if not low <= frame_time <= high:  # also refuses nan
        raise FormatError(path, f"Frame Time must be a positive number of seconds, {low:g} to {high:g} ({1 / high:g} to {1 / low:g} fps), "
                                f"got {match.group(1)[:40]} (line {line_no})")
    return n_frames, frame_time, pos, line_no + 1


def _append_end_sites(skeleton: BvhSkeleton, world_pos: np.ndarray,
                      world_rot: np.ndarray) -> tuple[np.ndarray, list[str], np.ndarray]:
    owners = [j for j, site in enumerate(skeleton.end_sites) if site is not None]
    if not owners:
        return world_pos, list(skeleton.names), skeleton.parents
    offsets = np.array([skeleton.end_sites[j] for j in owners])
    sites = world_pos[:, owners] + np.einsum("tjab,jb->tja", world_rot[:, owners], offsets)
    names = list(skeleton.names) + [skeleton.end_site_name(j) for j in owners]
    parents = np.concatenate([skeleton.parents, np.array(owners, dtype=np.int64)])
    return np.concatenate([world_pos, sites], axis=1), names, parents


def with_end_sites(motion: Motion) -> Motion:
    """`motion` with its BVH End Sites (head top, toe and finger tips) added as named points "<joint>_End"
    (`end_site_points`), for writers of point formats (CSV, C3D, TRC); motions without a skeleton, or that already
    hold them, unchanged."""
    skeleton = motion.skeleton
    if (skeleton is None or motion.rotations is None or motion.translations is None
            or len(motion.joint_names) != len(skeleton.names) or all(site is None for site in skeleton.end_sites)):
        return motion
    owners = [j for j, site in enumerate(skeleton.end_sites) if site is not None]
    positions = np.concatenate([np.asarray(motion.positions, np.float32), end_site_points(motion, owners)], axis=1)
    return replace(motion, positions=positions, joint_names=list(skeleton.names) +
                   [skeleton.end_site_name(j) for j in owners],
                   parents=np.concatenate([skeleton.parents, np.array(owners, dtype=np.int64)]), skeleton=None,
                   rotations=None, translations=None)


def channel_blocks(motion: Motion):
    """A BVH motion's local channels, (translations, rotations) [n, J, 3] a block of frames at a time: its own, or
    read again from its file (a clip read for its positions only, `read_bvh(channels=False)`)."""
    if motion.rotations is not None:
        return ((motion.translations[rows], motion.rotations[rows]) for rows in frame_blocks(motion.n_frames))
    return read_channel_blocks(motion.source, motion.skeleton, motion.n_frames)


def end_site_points(motion: Motion, owners: list[int]) -> np.ndarray:
    """Where the End Sites of joints `owners` of a BVH motion are in every frame, [T, len(owners), 3] float32: each
    owner's position (the motion's) plus its End Site offset turned by the owner's world rotation, composed down its
    chain of local rotations a block of frames at a time (`channel_blocks`): a clip read for its positions only has
    its End Sites without the whole clip's channels in memory."""
    skeleton = motion.skeleton
    chain = set()
    for j in owners:
        while j >= 0 and j not in chain:
            chain.add(j)
            j = int(skeleton.parents[j])
    chain = sorted(chain)  # (file order: a parent before its children)
    at = {j: k for k, j in enumerate(chain)}
    above = [at.get(int(skeleton.parents[j]), -1) for j in chain]
    sites = np.array([skeleton.end_sites[j] for j in owners], np.float64).reshape(-1, 3)
    out = np.empty((motion.n_frames, len(owners), 3), np.float32)
    start = 0
    for _, rotations in channel_blocks(motion):
        local = local_rotation_matrices(skeleton, np.asarray(rotations, np.float64)[:, chain], chain)
        world = np.empty_like(local)
        for k, p in enumerate(above):
            world[:, k] = local[:, k] if p < 0 else world[:, p] @ local[:, k]
        rows = slice(start, start + len(local))
        offsets = np.einsum("tsab,sb->tsa", world[:, [at[j] for j in owners]], sites)
        out[rows] = motion.positions[rows][:, owners] + offsets
        start += len(local)
    return out


def skeleton_height(skeleton: BvhSkeleton, translations: np.ndarray | None = None) -> float:
    """The skeleton's scale in file units: its longest chain of bones, End Sites included (about a body height).

    Where a joint has position channels its bone is the (constant) translation of the clip, not the OFFSET
    (Bandai-Namco rigs put every bone in position channels and leave odd OFFSETs); a translation that
    changes during the clip is a trajectory, not a bone, and counts as length 0.
    """
    if translations is None:
        return _height(skeleton, None, None)
    return _height(skeleton, translations[0], np.ptp(translations, axis=0))


def _height(skeleton: BvhSkeleton, first: np.ndarray | None, spread: np.ndarray | None) -> float:
    """`skeleton_height` from the translations' first frame [J, 3] and their range over the clip [J, 3]."""
    lengths = np.linalg.norm(skeleton.offsets, axis=1)
    moving = [j for j, names in enumerate(skeleton.channels) if any(c in POSITION_CHANNELS for c in names)]
    if first is not None and moving:
        bones = np.linalg.norm(first[moving], axis=1)
        fixed = spread[moving].max(axis=1) <= _FIXED_BONE_TOLERANCE * bones
        lengths[moving] = np.where(fixed, bones, 0.0)
    owners = [j for j, site in enumerate(skeleton.end_sites) if site is not None]
    parents = np.concatenate([skeleton.parents, np.array(owners, dtype=np.int64)])
    sites = np.reshape([skeleton.end_sites[j] for j in owners], (-1, 3))
    return longest_chain(parents, np.concatenate([lengths, np.linalg.norm(sites, axis=1)]))


# ---------------------------------------------------------------------------------------------- writing


FORMATS = [FormatSpec("bvh", ("bvh",), reader=read_bvh, writer=write_bvh,
                      description="Biovision hierarchy: skeleton + Euler channels (read and write)")]
