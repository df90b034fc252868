"""Cache -> the tensors training needs (train split only)."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import torch

from dlord.formats.datasets.cache import Cache
from dlord.formats.errors import FormatError
from dlord.formats.motion import metres_per_unit

from .networks import to_channels


@dataclass
class TrainingData:
    """The training split of a cache as tensors.

    positions       float32 [n, J*3, T] channels-first, normalized
    class_labels, content_labels  int64 [n] into the cache's full vocabularies (tables have one row per name)
    domain_labels   int64 [n]: the dataset each clip came from (the cache's `datasets`; all 0 for one dataset)
    content_rows    int64 [n_contents]: the cache's content label each row of the content table reads (the
                    identity, unless `by_dataset_content` gave a shared name extra rows, one per further dataset)
    clip_index      int64 [n]: rows of the cache these clips came from
    bones           int64 [B, 2]
    metres_per_unit normalized unit -> metres (cache scale x source unit), so the skeleton loss is in m^2
    partners        per clip, the clips with the same class and dataset and a different content (cross-construction,
                    Eq. 5: the partner's class code must be the clip's own)
    """

    positions: torch.Tensor
    class_labels: torch.Tensor
    content_labels: torch.Tensor
    domain_labels: torch.Tensor
    clip_index: np.ndarray
    bones: torch.Tensor
    metres_per_unit: float
    partners: list[np.ndarray]
    n_classes: int
    content_rows: np.ndarray
    domain_names: list[str]
    n_joints: int
    frames: int

    @property
    def n_clips(self) -> int:
        return self.positions.shape[0]

    @property
    def n_contents(self) -> int:
        return len(self.content_rows)

    def content_names_labels(self) -> torch.Tensor:
        """Each clip's label in the cache's content vocabulary (its row's name)."""
        return torch.from_numpy(self.content_rows)[self.content_labels.cpu()]

    @property
    def n_domains(self) -> int:
        return len(self.domain_names)

    def home_domains(self) -> torch.Tensor:
        """Per class, the dataset most of its training clips came from (0 for a class without any)."""
        counts = torch.zeros(self.n_classes, self.n_domains, dtype=torch.int64)
        counts.index_put_((self.class_labels.cpu(), self.domain_labels.cpu()),
                          torch.ones(self.n_clips, dtype=torch.int64), accumulate=True)
        return counts.argmax(1)

    @property
    def has_pairs(self) -> bool:
        return any(len(p) for p in self.partners)

    def to(self, device) -> "TrainingData":
        self.positions = self.positions.to(device)
        self.class_labels = self.class_labels.to(device)
        self.content_labels = self.content_labels.to(device)
        self.domain_labels = self.domain_labels.to(device)
        self.bones = self.bones.to(device)
        return self


def metres_per_normalized_unit(cache: Cache) -> float:
    """Metres per normalized unit: normalized = (x - offset) / scale in source units; metres per source unit from
    the cache's norm (a layout may give it, e.g. Xia's CMU units) or its unit name; unknown units count as metres."""
    source = metres_per_unit(cache.units, cache.norm) or 1.0
    return float(cache.norm.get("scale", 1.0)) * float(source)


def rows_by_dataset(contents: np.ndarray, datasets: list[str], n_names: int) -> tuple[np.ndarray, np.ndarray]:
    """Content labels -> rows of a content table with one row per (dataset, name): a name keeps its own row in its
    home dataset (the one with most of its clips; the first by name on a tie), and each further dataset with clips
    of it gets a row after the names, in (name, dataset) order. Returns (row per clip, name per row)."""
    counts = Counter(zip(contents.tolist(), datasets))
    home: dict[int, str] = {}
    for name, dataset in sorted(counts):
        if name not in home or counts[name, dataset] > counts[name, home[name]]:
            home[name] = dataset
    row = {(name, dataset): name for name, dataset in home.items()}
    names = list(range(n_names))
    for name, dataset in sorted(counts):
        if (name, dataset) not in row:
            row[name, dataset] = len(names)
            names.append(name)
    return (np.array([row[pair] for pair in zip(contents.tolist(), datasets)], np.int64),
            np.array(names, np.int64))


# The paper's scaling puts the train split's positions in [0, 1] (one scale, the widest axis); beyond by more, the
# cache's bytes were damaged (a flipped byte trained without a word on values of -55).
NORMALIZED_SLACK = 1e-3


def training_data(cache: Cache, path=None, by_dataset: bool = False,
                  by_dataset_content: bool = False) -> TrainingData:
    """`by_dataset`: label each clip with its dataset (the cache's `datasets`) instead of one for all;
    `by_dataset_content`: content rows per (dataset, name) (`rows_by_dataset`)."""
    index = cache.indices("train")
    if len(index) == 0:
        raise FormatError(path, "the cache has no clips in the train split")
    positions = np.asarray(cache.positions[index], dtype=np.float32)
    n, frames, joints, _ = positions.shape
    if frames % 32:
        raise FormatError(path, f"clips have {frames} frames; the networks need a multiple of 32 (the paper uses 256)")
    if not np.isfinite(positions).all():
        raise FormatError(path, "positions contain NaN or inf; fill gaps before training")
    low, high = float(positions.min()), float(positions.max())
    if cache.norm.get("method") == "paper" and (low < -NORMALIZED_SLACK or high > 1 + NORMALIZED_SLACK):
        raise FormatError(path, f"train positions span {low:.3g} to {high:.3g}, where the normalization puts them in "
                                "0..1: a damaged cache (make it again with `dlord preprocess`)")
    classes = np.asarray(cache.class_labels[index], dtype=np.int64)
    contents = np.asarray(cache.content_labels[index], dtype=np.int64)
    by_dataset = by_dataset and bool(cache.datasets)
    names = sorted({cache.datasets[i] for i in index}) if by_dataset else [""]
    domains = np.array([names.index(cache.datasets[i]) for i in index] if by_dataset else [0] * n, np.int64)
    partners = [np.nonzero((classes == classes[k]) & (domains == domains[k]) & (contents != contents[k]))[0]
                for k in range(n)]
    rows = np.arange(len(cache.content_names), dtype=np.int64)
    if by_dataset_content and cache.datasets:
        contents, rows = rows_by_dataset(contents, [cache.datasets[i] for i in index], len(rows))
    bones = np.asarray(cache.bones, dtype=np.int64).reshape(-1, 2)
    return TrainingData(
        positions=to_channels(torch.from_numpy(positions)),
        class_labels=torch.from_numpy(classes), content_labels=torch.from_numpy(contents),
        domain_labels=torch.from_numpy(domains),
        clip_index=index, bones=torch.from_numpy(bones), metres_per_unit=metres_per_normalized_unit(cache),
        partners=partners, n_classes=len(cache.class_names), content_rows=rows, domain_names=names,
        n_joints=joints, frames=frames,
    )
