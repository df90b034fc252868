"""Motion data on disk: readers, writers, dataset layouts, skeleton maths, normalization, the cache.

    motion = formats.read("walk.bvh")          # -> Motion
    formats.write(motion, "walk.csv")          # by extension, or format="csv"
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dlord.formats.errors import FormatError, refuse_unless_regular, warn_duplicate_names
from dlord.formats.motion import BvhSkeleton, Motion
from dlord.formats.registry import FormatSpec, register

__all__ = ["BvhSkeleton", "FormatError", "FormatSpec", "Motion", "read", "write", "register"]


def read(path: str | os.PathLike, format: str | None = None, **opts) -> Motion:
    """Read one motion file; `format` overrides the extension; `opts` go to the reader."""
    from dlord.formats import registry

    if str(path) == "-":  # (stdin: convert, encode and preprocess take '-' as a list of paths, not as a clip)
        raise FormatError(path, "a clip is read from a file, not from stdin; give its file name")
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such file")
    if path.is_dir():
        raise FormatError(path, "is a folder, not a motion file")
    refuse_unless_regular(path, "a motion file")
    spec = registry.for_path(path, want="reader", format=format)
    try:
        motion = spec.reader(path, **opts)
    except FormatError:
        raise
    except (UnicodeDecodeError, ValueError, IndexError, KeyError, OSError, EOFError) as exc:
        raise FormatError(path, f"not a valid {spec.name} file ({exc})") from exc
    if not motion.source:
        motion.source = str(path)
    _check_read(path, motion)
    warn_duplicate_names(path, motion.joint_names)
    return motion


def _check_read(path: Path, motion: Motion) -> None:
    """What every reader's clip must be, whatever its format: a frame at least, a joint tree with no cycle (a CSV's
    '# parents:' line of 3 0 1 2 ... hung every command that walks the tree), a positive frame rate, no infinite
    position (a text cell of 1e300 is inf in float32)."""
    from dlord.formats.motion import in_a_cycle

    parents = motion.parents
    if len(parents):
        if np.any((parents < -1) | (parents >= len(parents))):
            raise FormatError(path, f"joint tree: parent indices must be -1..{len(parents) - 1}")
        joint = in_a_cycle(parents)
        if joint is not None:
            raise FormatError(path, f"joint tree: '{motion.joint_names[joint]}' is its own ancestor (a cycle)")
    if not motion.n_frames:  # (a zero-frame NPZ or CSV failed in a traceback wherever a body was read from it)
        raise FormatError(path, "the file has 0 frames")
    if not (np.isfinite(motion.fps) and motion.fps > 0):
        raise FormatError(path, f"frame rate {motion.fps:g} is not positive")
    values = motion.positions.reshape(-1)
    if values.size and np.isinf([np.fmax.reduce(values), np.fmin.reduce(values)]).any():  # (no copy of a long take;
        frame, joint, _ = np.argwhere(np.isinf(motion.positions))[0]  # NaN, a gap, passes)
        raise FormatError(path, f"'{motion.joint_names[joint]}' is infinite at frame {frame} (a value beyond "
                                "float32's range)")


def write(motion: Motion, path: str | os.PathLike, format: str | None = None, **opts) -> None:
    """Write `motion` atomically (temp file + rename); `path` '-' means stdout where the format allows."""
    from dlord.formats import registry

    spec = registry.for_path(path if str(path) != "-" else "stdout.csv", want="writer", format=format)
    if not motion.n_frames:  # (every format's file holds a frame at least; the C3D and CSV writers failed)
        raise FormatError(path, "nothing to write: the motion has 0 frames")
    spec.writer(motion, path, **opts)
