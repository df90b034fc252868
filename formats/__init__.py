"""Motion data on disk: readers, writers, dataset layouts, skeleton maths, normalization, the cache.

    motion = formats.read("walk.bvh")          # -> Motion
    formats.write(motion, "walk.csv")          # by extension, or format="csv"
"""
from __future__ import annotations

import os
from pathlib import Path

from dlord.formats.errors import FormatError, warn_duplicate_names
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
    spec = registry.for_path(path, want="reader", format=format)
    try:
        motion = spec.reader(path, **opts)
    except FormatError:
        raise
    except (UnicodeDecodeError, ValueError, IndexError, KeyError, OSError, EOFError) as exc:
        raise FormatError(path, f"not a valid {spec.name} file ({exc})") from exc
    if not motion.source:
        motion.source = str(path)
    warn_duplicate_names(path, motion.joint_names)
    return motion


def write(motion: Motion, path: str | os.PathLike, format: str | None = None, **opts) -> None:
    """Write `motion` atomically (temp file + rename); `path` '-' means stdout where the format allows."""
    from dlord.formats import registry

    spec = registry.for_path(path if str(path) != "-" else "stdout.csv", want="writer", format=format)
    spec.writer(motion, path, **opts)
