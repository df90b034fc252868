"""The versioned HDF5 cache that every command after `preprocess` shares.

(Contract fixed; `write_cache` / `load_cache` are being written.)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
    schema_version: int = SCHEMA_VERSION

    @property
    def n_clips(self) -> int:
        return self.positions.shape[0]

    def indices(self, split: str) -> np.ndarray:
        return np.array([i for i, s in enumerate(self.split) if s == split], dtype=np.int64)
