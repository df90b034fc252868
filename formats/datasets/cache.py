"""The versioned HDF5 cache that every command after `preprocess` shares.

Layout (docs/ARCHITECTURE.md, "The cache"): root attrs schema_version, layout, frames, created_by; datasets
positions, labels/{class,content,take}, vocab/{class,content}, split, skeleton/{joint_names,parents,bones,
bvh_template}, norm (attrs), inverse/{root_offset,yaw,n_frames,fps} (+ attrs units, up_axis),
clips/{source,size,sha256}, skipped/{path,reason}. Strings use h5py's UTF-8 string dtype.
Writes are atomic (temp file beside the target, fsync, rename): a crash mid-write leaves the old cache intact.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError, refuse_unless_regular

SCHEMA_VERSION = 1


@dataclass
class Cache:
    """Everything a cache file holds, in memory. N clips, T frames, J joints.

    positions      float32 [N, T, J, 3], normalized (train split inside [0, 1])
    class_labels   int64 [N] into class_names;  content_labels int64 [N] into content_names
    takes          list[str] [N] (take / repetition id, "" when unknown)
    split          list[str] [N], each "train", "val" or "test"
    joint_names, parents (int [J], -1 root), bones int [B, 2] (parent, child) for the skeleton loss
    norm           dict: {"method": "paper", "offset": [3 floats], "scale": float, "frames": T}
    root_offset    float64 [N, 3], yaw float64 [N] (radians), n_frames int [N], fps float [N]: per-clip inverse
    units, up_axis str: of the sources (one cache never mixes units)
    sources        list[str] [N]; sizes int [N]; sha256 list[str] [N]
    skipped        list[(path, reason)]
    layout         str ("xia", "mhad", "rris", "bandai", "folder")
    bvh_template   dict | None: a BvhSkeleton as JSON-able dict when the sources were BVH
    datasets       list[str] [N]: the SRC folder each clip came from in a cache of several datasets (a mixed
                   layout), so training can tell a dataset's own take on a shared style name; [] = one dataset
    """

    positions: np.ndarray
    class_labels: np.ndarray
    content_labels: np.ndarray
    class_names: list[str]
    content_names: list[str]
    takes: list[str]
    split: list[str]
    joint_names: list[str]
    parents: np.ndarray
    bones: np.ndarray
    norm: dict
    root_offset: np.ndarray
    yaw: np.ndarray
    n_frames: np.ndarray
    fps: np.ndarray
    units: str
    up_axis: str
    sources: list[str]
    sizes: np.ndarray
    sha256: list[str]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    layout: str = "folder"
    bvh_template: dict | None = None
    datasets: list[str] = field(default_factory=list)
    schema_version: int = SCHEMA_VERSION

    @property
    def n_clips(self) -> int:
        return self.positions.shape[0]

    def indices(self, split: str) -> np.ndarray:
        return np.array([i for i, s in enumerate(self.split) if s == split], dtype=np.int64)


def _strings(values) -> np.ndarray:
    import h5py

    return np.array([str(v) for v in values], dtype=h5py.string_dtype())


def _plain(value):
    """numpy scalars / arrays from h5py attrs -> JSON-able Python values."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_cache(path: str | os.PathLike, cache: Cache, created_by: str = "dlord") -> None:
    """Write `cache` to `path` atomically."""
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["layout"] = cache.layout
            f.attrs["frames"] = int(cache.positions.shape[1]) if cache.positions.ndim == 4 else 0
            f.attrs["created_by"] = created_by
            f.create_dataset("positions", data=np.asarray(cache.positions, np.float32))
            f["labels/class"] = np.asarray(cache.class_labels, np.int64)
            f["labels/content"] = np.asarray(cache.content_labels, np.int64)
            f["labels/take"] = _strings(cache.takes)
            f["vocab/class"] = _strings(cache.class_names)
            f["vocab/content"] = _strings(cache.content_names)
            f["split"] = _strings(cache.split)
            f["skeleton/joint_names"] = _strings(cache.joint_names)
            f["skeleton/parents"] = np.asarray(cache.parents, np.int64).reshape(-1)
            f["skeleton/bones"] = np.asarray(cache.bones, np.int64).reshape(-1, 2)
            if cache.bvh_template is not None:
                f["skeleton/bvh_template"] = json.dumps(cache.bvh_template)
            norm = f.create_group("norm")
            for key, value in cache.norm.items():
                if value is not None:
                    norm.attrs[key] = value
            inverse = f.create_group("inverse")
            inverse["root_offset"] = np.asarray(cache.root_offset, np.float64).reshape(-1, 3)
            inverse["yaw"] = np.asarray(cache.yaw, np.float64)
            inverse["n_frames"] = np.asarray(cache.n_frames, np.int64)
            inverse["fps"] = np.asarray(cache.fps, np.float64)
            inverse.attrs["units"] = cache.units
            inverse.attrs["up_axis"] = cache.up_axis
            f["clips/source"] = _strings(cache.sources)
            f["clips/size"] = np.asarray(cache.sizes, np.int64)
            f["clips/sha256"] = _strings(cache.sha256)
            if cache.datasets:
                f["clips/dataset"] = _strings(cache.datasets)
            f["skipped/path"] = _strings([p for p, _ in cache.skipped])
            f["skipped/reason"] = _strings([r for _, r in cache.skipped])
            f.flush()


def _text(dataset) -> list[str]:
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in dataset[()]]


def load_cache(path: str | os.PathLike) -> Cache:
    """Read a cache; a missing, non-HDF5, truncated or other-version file is a FormatError naming it."""
    import h5py

    if not os.path.exists(path):
        raise FormatError(path, "no such cache file")
    refuse_unless_regular(path, "a cache file (.h5)")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(path, f"not a dlord cache (not a readable HDF5 file: {exc})") from None
    with f:
        version = f.attrs.get("schema_version")
        if version is None:
            raise FormatError(path, "not a dlord cache (HDF5 file without a schema_version attribute)")
        if int(version) != SCHEMA_VERSION:
            newer = " (written by a newer dlord)" if int(version) > SCHEMA_VERSION else ""
            raise FormatError(path, f"cache schema version {int(version)}{newer}; this dlord reads version "
                                    f"{SCHEMA_VERSION} - rerun `dlord preprocess`")
        try:
            template = f["skeleton/bvh_template"][()] if "skeleton/bvh_template" in f else None
            inverse = f["inverse"]
            cache = Cache(
                positions=f["positions"][()],
                class_labels=f["labels/class"][()],
                content_labels=f["labels/content"][()],
                class_names=_text(f["vocab/class"]),
                content_names=_text(f["vocab/content"]),
                takes=_text(f["labels/take"]),
                split=_text(f["split"]),
                joint_names=_text(f["skeleton/joint_names"]),
                parents=f["skeleton/parents"][()],
                bones=f["skeleton/bones"][()],
                norm={k: _plain(v) for k, v in f["norm"].attrs.items()},
                root_offset=inverse["root_offset"][()],
                yaw=inverse["yaw"][()],
                n_frames=inverse["n_frames"][()],
                fps=inverse["fps"][()],
                units=_plain(inverse.attrs["units"]),
                up_axis=_plain(inverse.attrs["up_axis"]),
                sources=_text(f["clips/source"]),
                sizes=f["clips/size"][()],
                sha256=_text(f["clips/sha256"]),
                skipped=list(zip(_text(f["skipped/path"]), _text(f["skipped/reason"]))),
                layout=_plain(f.attrs.get("layout", "folder")),
                bvh_template=json.loads(_plain(template)) if template is not None else None,
                datasets=_text(f["clips/dataset"]) if "clips/dataset" in f else [],
                schema_version=int(version),
            )
        except (KeyError, OSError, ValueError) as exc:
            raise FormatError(path, f"damaged or incomplete dlord cache ({exc})") from None
    problem = inconsistency(cache)
    if problem:
        raise FormatError(path, f"damaged dlord cache: {problem}")
    return cache


def inconsistency(cache: Cache) -> str | None:
    """What in a cache contradicts the rest (labels outside the vocabularies, a joint-count mismatch, a parent
    after its child or a cycle), or None: training and inference index tables with these numbers."""
    from dlord.formats.body.skeleton import check_parents

    positions = cache.positions
    if positions.ndim != 4 or positions.shape[3] != 3:
        return f"positions must be [clips, frames, joints, 3], got {list(positions.shape)}"
    n, _, joints, _ = positions.shape
    for name, labels, vocabulary in (("class", cache.class_labels, cache.class_names),
                                     ("content", cache.content_labels, cache.content_names)):
        labels = np.asarray(labels)
        if labels.shape != (n,):
            return f"{len(labels)} {name} labels for {n} clips"
        outside = np.flatnonzero((labels < 0) | (labels >= len(vocabulary)))
        if len(outside):
            return (f"clip {int(outside[0])} has {name} label {int(labels[outside[0]])}, outside the "
                    f"{len(vocabulary)} {name} names")
    if len(cache.split) != n:
        return f"{len(cache.split)} split entries for {n} clips"
    if cache.datasets and len(cache.datasets) != n:
        return f"{len(cache.datasets)} dataset entries for {n} clips"
    if len(cache.joint_names) != joints:
        return f"{len(cache.joint_names)} joint names for clips of {joints} joints"
    if len(set(cache.joint_names)) != joints:
        return "duplicate joint names"
    parents = np.asarray(cache.parents).reshape(-1)
    if len(parents) not in (0, joints):
        return f"{len(parents)} parents for {joints} joints"
    try:
        check_parents(parents)
    except ValueError as exc:
        return str(exc)
    bones = np.asarray(cache.bones).reshape(-1, 2) if np.size(cache.bones) else np.zeros((0, 2), np.int64)
    if len(bones) and (bones.min() < 0 or bones.max() >= joints):
        return f"a bone names joint {int(bones.max() if bones.max() >= joints else bones.min())} of {joints}"
    return None
