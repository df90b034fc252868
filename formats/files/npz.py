"""A Motion as a NumPy archive: exact float32 positions and their metadata, loadable without pickle.

Arrays: positions float32 [T, J, 3], joint_names <U [J], parents int64 [J] (or [0]), fps float64 (),
units / up_axis / source <U (), npz_version int64 (). Strings are unicode arrays, so `np.load(...,
allow_pickle=False)` reads everything. The BVH skeleton and `meta` are not stored (write BVH for those).
A read archive's `source` is the .npz file itself (what `info` and errors name); the source it records (the clip it
was written from, or the command that made it) is meta["original_source"].
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion
from dlord.formats.registry import FormatSpec

NPZ_VERSION = 1
_REQUIRED = ("positions", "joint_names", "parents", "fps")


def read_npz(path: Path) -> Motion:
    with open(path, "rb") as handle:
        if handle.read(4) != b"PK\x03\x04":  # np.load would try anything else as a pickle
            raise FormatError(path, "not a NumPy .npz archive (no zip signature)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except (zipfile.BadZipFile, EOFError) as exc:
        raise FormatError(path, f"not a NumPy .npz archive ({exc})") from None
    except ValueError as exc:  # object arrays need pickle, which is refused on purpose
        raise FormatError(path, f"archive holds pickled objects, refused ({exc})") from None
    absent = [key for key in _REQUIRED if key not in arrays]
    if absent:
        raise FormatError(path, f"not a dlord motion archive: missing array(s) {', '.join(absent)}")
    stored = arrays.get("npz_version", np.int64(NPZ_VERSION))
    if stored.ndim or not np.issubdtype(stored.dtype, np.integer):  # (as written: one int64)
        raise FormatError(path, f"inconsistent motion archive (npz_version is {np.array2string(stored, threshold=4)}, "
                                "not one integer)")
    version = int(stored)
    if version > NPZ_VERSION:
        raise FormatError(path, f"npz_version {version} is newer than this dlord reads ({NPZ_VERSION})")

    def text(key: str, default: str) -> str:
        return str(arrays[key]) if key in arrays else default

    meta = {"npz_version": version}
    if text("source", ""):
        meta["original_source"] = text("source", "")
    try:
        return Motion(
            positions=arrays["positions"], joint_names=[str(n) for n in arrays["joint_names"].reshape(-1)],
            parents=arrays["parents"], fps=float(arrays["fps"]), units=text("units", "unknown"),
            up_axis=text("up_axis", "y"), source=str(path), meta=meta,
        )
    except (ValueError, TypeError) as exc:
        raise FormatError(path, f"inconsistent motion archive ({exc})") from None


def write_npz(motion: Motion, path) -> None:
    arrays = dict(
        positions=np.asarray(motion.positions, np.float32),
        joint_names=np.array(motion.joint_names, dtype=np.str_),
        parents=np.asarray(motion.parents, np.int64),
        fps=np.float64(motion.fps),
        units=np.str_(motion.units),
        up_axis=np.str_(motion.up_axis),
        source=np.str_(motion.source),
        npz_version=np.int64(NPZ_VERSION),
    )
    if str(path) == "-":
        raise FormatError(path, "npz cannot be written to stdout (binary archive); give a file name")
    # Stored, not deflated: float32 positions deflate to only ~0.63 of their size, and deflating took ~8x the
    # rest of the write (20 ms against 1-2 ms for a 925-frame, 31-joint clip); np.load reads both alike.
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:  # a file object: np.savez adds no suffix
        np.savez(handle, **arrays)


FORMATS = [FormatSpec("npz", ("npz",), reader=read_npz, writer=write_npz,
                      description="NumPy archive of positions + names, parents, fps, units, up axis")]
