"""The learned judges of `dlord evaluate` (paper §IV-B, Table II): classifiers trained on REAL clips.

Two kinds, each with a content (action) and a class (style / identity) head, so that a verdict does not hang on one
architecture's blind spots: `conv`, the paper's 1D convolutions over canonical positions in time, whose 256-d
penultimate layers are the feature spaces of CSDF and FID; and `stats`, an MLP on per-clip statistics that ignore time
order (`clip_statistics`). Both see canonical clips in the source's units (root of frame 0 at the origin, facing +x,
Z-up; scaling undone), standardized with statistics of their training clips, so they judge real clips and any
model's outputs in one representation, whatever normalization a model was trained with. Each judge is an ensemble
of `ClassifierConfig.members` nets of consecutive seeds: one net's verdicts move with its seed by as much as the
differences between models that evaluate is asked to tell apart.

A judge trained on one actor's body learns that body: every learned judge is trained on its clips put on random
bodies (`reproportion`: each bone's length and the height scaled within ±`proportions`), so outputs on another
body's proportions are judged by their motion. The non-learned nearest-neighbour judge is in neighbours.py.

The trained judges are cached in the report folder (`classifiers.pt`), keyed by a hash of the clips, labels and
hierarchy they were trained on and of their configuration; reused only on an exact match and loaded with
`weights_only=True`.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from dlord.formats.atomic import atomic_path
from dlord.formats.body.geometry import body_lengths, leg_ratio, scale_root_path, with_bone_lengths

FORMAT = "dlord-classifiers"
VERSION = 3  # 3: each judge an ensemble of `members` nets
FEATURES = 256
PROPORTIONS = 0.15  # the bodies judges are trained and tested on: bone lengths and height within 1 +- this
KINDS = ("conv", "stats")
TASKS = ("content", "class")


@dataclass(frozen=True)
class ClassifierConfig:
    channels: tuple[int, ...] = (32, 64, 128, 256)
    features: int = FEATURES
    epochs: int = 60
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    dropout: float = 0.3
    seed: int = 0
    proportions: float = PROPORTIONS  # training bodies: bone lengths and height within 1 +- this (0: the real ones)
    bodies: int = 8  # bodies per training clip (the real one and bodies - 1 random), one drawn per epoch
    stats_hidden: int = 256
    members: int = 3  # nets per judge, seeds seed, seed + 1, ...: one 1D-conv style judge scored 0.886-0.950 on the
    #                   Bandai-2 test clips over five seeds (0.821-0.943 re-proportioned), three together 0.950 / 0.943


class MotionClassifier(nn.Module):
    """Conv1d k7/s2 -> k4/s2 convolutions (LReLU; 256 -> 16 frames) -> mean over time -> FC 256 (the features)
    -> FC n_labels."""

    def __init__(self, in_channels: int, n_labels: int, cfg: ClassifierConfig):
        super().__init__()
        layers, width = [], in_channels
        for k, out in enumerate(cfg.channels):
            layers += [nn.Conv1d(width, out, 7 if k == 0 else 4, 2, 3 if k == 0 else 1),
                       nn.LeakyReLU(0.2)]
            width = out
        self.body = nn.Sequential(*layers)
        self.penultimate = nn.Sequential(nn.Linear(width, cfg.features), nn.LeakyReLU(0.2))
        self.head = nn.Sequential(nn.Dropout(cfg.dropout), nn.Linear(cfg.features, n_labels))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """x [N, C, T] -> [N, 256]."""
        return self.penultimate(self.body(x).mean(dim=2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


class StatsClassifier(nn.Module):
    """MLP on `clip_statistics`: FC hidden -> FC 256 (the features) -> FC n_labels, LReLU, dropout."""

    def __init__(self, in_features: int, n_labels: int, cfg: ClassifierConfig):
        super().__init__()
        self.penultimate = nn.Sequential(nn.Linear(in_features, cfg.stats_hidden), nn.LeakyReLU(0.2),
                                         nn.Dropout(cfg.dropout), nn.Linear(cfg.stats_hidden, cfg.features),
                                         nn.LeakyReLU(0.2))
        self.head = nn.Sequential(nn.Dropout(cfg.dropout), nn.Linear(cfg.features, n_labels))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return self.penultimate(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


NETS = {"conv": MotionClassifier, "stats": StatsClassifier}


def clip_statistics(clips: np.ndarray) -> np.ndarray:
    """Canonical clips [N, T, J, 3] -> [N, 6J + 6]: the pose around the joints' centroid (mean and std over time of
    every coordinate), each joint's speed and acceleration magnitude (mean; speed also std) and the centroid's
    velocity (mean and std). What a style changes (posture, amplitude, pace, travel) without the time order a
    convolution reads, so the two kinds of judge err on different things."""
    x = np.asarray(clips, np.float32)
    centre = x.mean(axis=2, keepdims=True)
    pose, velocity = x - centre, np.diff(x, axis=1)
    speed, accel = np.linalg.norm(velocity, axis=-1), np.linalg.norm(np.diff(velocity, axis=1), axis=-1)
    travel = np.diff(centre[:, :, 0], axis=1)
    n = len(x)
    return np.concatenate([pose.mean(1).reshape(n, -1), pose.std(1).reshape(n, -1), speed.mean(1), speed.std(1),
                           accel.mean(1), travel.mean(1), travel.std(1)], axis=1).astype(np.float32)


@dataclass
class Judge:
    """A trained classifier of one kind (`KINDS`): an ensemble of nets (seeds seed, seed + 1, ...), each with the
    standardization of its own training inputs. The verdict is the label of the members' mean probability; `run`
    gives every member's features, since one net's feature space moves with its seed as its verdicts do (CSDF reads
    the first member's, FID is the mean over the members' spaces: `metrics.member_frechet`)."""

    nets: list[nn.Module]
    means: list[np.ndarray]   # per member: [C] per channel (conv) or per statistic (stats)
    stds: list[np.ndarray]
    names: list[str]
    kind: str

    @torch.no_grad()
    def run(self, clips: np.ndarray, batch: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """Canonical clips [N, T, J, 3] -> (predicted labels [N], each member's 256-d features [M, N, 256])."""
        preds, feats = [], []
        for net in self.nets:
            net.eval()
        for start in range(0, len(clips), batch):
            rows = judge_input(self.kind, clips[start:start + batch])
            probs, members = 0, []
            for net, mean, std in zip(self.nets, self.means, self.stds):
                f = net.features(standardized(rows, mean, std))
                probs = probs + torch.softmax(net.head(f), 1)
                members.append(f.numpy())
            preds.append(probs.argmax(1).numpy())
            feats.append(np.stack(members))
        if not preds:
            return (np.zeros(0, np.int64),
                    np.zeros((len(self.nets), 0, self.nets[0].head[-1].in_features), np.float32))
        return np.concatenate(preds), np.concatenate(feats, axis=1)


def judge_input(kind: str, clips: np.ndarray) -> np.ndarray:
    """What a judge of `kind` reads from canonical clips [N, T, J, 3]: channels [N, 3J, T] or statistics [N, F]."""
    clips = np.asarray(clips, np.float32)
    if kind == "stats":
        return clip_statistics(clips)
    return clips.reshape(len(clips), clips.shape[1], -1).transpose(0, 2, 1)


def standardized(x: np.ndarray, mean: np.ndarray, std: np.ndarray) -> torch.Tensor:
    shape = (1, -1) + (1,) * (x.ndim - 2)
    return torch.from_numpy((x - mean.reshape(shape)) / std.reshape(shape)).float()


def channel_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of each channel (axis 1) of `judge_input` rows, the std floored so constant channels stay 0."""
    axes = (0,) + tuple(range(2, x.ndim))
    mean, std = x.mean(axis=axes).astype(np.float32), x.std(axis=axes).astype(np.float32)
    return mean, np.maximum(std, 1e-6 * max(float(std.max()), 1e-12) + 1e-8).astype(np.float32)


# ------------------------------------------------------------------------------------- bodies
def on_bodies(clips: np.ndarray, parents: np.ndarray, feet: list[int], bodies: np.ndarray,
              own: np.ndarray | None = None) -> np.ndarray:
    """Canonical clips [N, T, J, 3] put on `bodies` [N, J] (bone lengths): bone directions kept, the root's path over
    the ground and height above the floor scaled with the leg length (steps follow legs, feet stay on the floor);
    `stylize`'s rule for writing an output on another body (`output.shape_body`). `own`: the clips' bodies
    (`body_lengths`), where already known."""
    clips = np.asarray(clips, np.float32)
    if not len(clips):
        return clips
    old = body_lengths(clips, parents) if own is None else own
    moved = with_bone_lengths(clips, parents, np.asarray(bodies)[:, None])
    return np.stack([scale_root_path(clip, leg_ratio(o, b, parents, feet), parents, float(real[..., 2].min()))
                     for clip, real, o, b in zip(moved, clips, old, bodies)])


def reproportion(clips: np.ndarray, parents: np.ndarray, feet: list[int], spread: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Clips on random proportions: each bone's length times an independent factor in 1 ± spread and the whole
    body times one more (the height) in 1 ± spread (`on_bodies`)."""
    clips = np.asarray(clips, np.float32)
    n, joints = len(clips), clips.shape[2]
    factors = rng.uniform(1 - spread, 1 + spread, (n, joints)) * rng.uniform(1 - spread, 1 + spread, (n, 1))
    own = body_lengths(clips, parents)
    return on_bodies(clips, parents, feet, own * factors, own)


def training_bodies(clips: np.ndarray, parents: np.ndarray, feet: list[int], cfg: ClassifierConfig) -> np.ndarray:
    """[K, N, T, J, 3]: the clips on their own bodies, then on K - 1 random ones (`reproportion`, seeded); K = 1
    without augmentation."""
    if cfg.proportions <= 0 or cfg.bodies <= 1:
        return np.asarray(clips, np.float32)[None]
    rng = np.random.default_rng(cfg.seed)
    return np.stack([np.asarray(clips, np.float32)] +
                    [reproportion(clips, parents, feet, cfg.proportions, rng) for _ in range(cfg.bodies - 1)])


# ------------------------------------------------------------------------------------- training
def train_judges(clips: np.ndarray, labels: dict[str, np.ndarray], names: dict[str, list[str]], parents: np.ndarray,
                 feet: list[int], cfg: ClassifierConfig,
                 tick: Callable[[int, int], None] = lambda done, total: None) -> dict[str, dict[str, Judge]]:
    """{kind: {task: Judge}} for every kind and task (`labels` / `names` per task), fitted on canonical clips
    [N, T, J, 3] put on `training_bodies`: `cfg.members` nets each, member m with seed cfg.seed + m for its
    bodies, initialization and order (seeded, CPU-deterministic). `tick(done, total)`: the epochs of every net, at
    the start and after each (the longest step of an evaluate run: a caller shows where it is).

    Runs on one thread: these nets are small enough that intra-op threading costs more than it gives (measured
    2x slower with 2 threads on a loaded 2-core machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        members = {kind: {task: [] for task in TASKS} for kind in KINDS}
        total, done = max(cfg.members, 1) * len(KINDS) * len(TASKS) * cfg.epochs, 0
        tick(done, total)

        def epoch() -> None:
            nonlocal done
            done += 1
            tick(done, total)

        for m in range(max(cfg.members, 1)):
            member = replace(cfg, seed=cfg.seed + m)
            pool = training_bodies(clips, parents, feet, member)
            for kind in KINDS:
                x = np.stack([judge_input(kind, variant) for variant in pool])
                mean, std = channel_stats(x[0])
                x = standardized(x.reshape(-1, *x.shape[2:]), mean, std).reshape(*x.shape)
                for task in TASKS:
                    members[kind][task].append((_fit(kind, x, labels[task], len(names[task]), member, epoch),
                                                mean, std))
        return {kind: {task: Judge([n for n, _, _ in fitted], [m for _, m, _ in fitted], [s for _, _, s in fitted],
                                   list(names[task]), kind) for task, fitted in tasks.items()}
                for kind, tasks in members.items()}
    finally:
        torch.set_num_threads(threads)


def _fit(kind: str, x: torch.Tensor, labels: np.ndarray, n_labels: int, cfg: ClassifierConfig,
         epoch: Callable[[], None]) -> nn.Module:
    """One net on x, the standardized inputs of every training body [K, N, ...]; each epoch takes each clip on one
    of them, then calls `epoch`."""
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = NETS[kind](x.shape[2], n_labels, cfg)
    y = torch.as_tensor(np.asarray(labels), dtype=torch.long)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    n = x.shape[1]
    net.train()
    for _ in range(cfg.epochs):
        order = torch.randperm(n, generator=gen)
        body = torch.randint(len(x), (n,), generator=gen)
        for start in range(0, n, cfg.batch_size):
            idx = order[start:start + cfg.batch_size]
            loss = nn.functional.cross_entropy(net(x[body[idx], idx]), y[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        epoch()
    net.eval()
    return net


# ------------------------------------------------------------------------------------- the cache
def training_key(clips: np.ndarray, content: np.ndarray, classes: np.ndarray, content_names, class_names,
                 cfg: ClassifierConfig, parents: np.ndarray, feet: list[int]) -> str:
    """sha256 of exactly what the judges learn from: the training clips, both label sets, the hierarchy and feet
    their bodies are changed on, and the config."""
    h = hashlib.sha256()
    h.update(f"{FORMAT}:{VERSION}:{list(clips.shape)}".encode())
    h.update(np.ascontiguousarray(clips, np.float32).tobytes())
    h.update(np.ascontiguousarray(content, np.int64).tobytes())
    h.update(np.ascontiguousarray(classes, np.int64).tobytes())
    h.update(json.dumps([list(content_names), list(class_names), asdict(cfg), np.asarray(parents).tolist(),
                         [int(f) for f in feet]], sort_keys=True).encode())
    return h.hexdigest()


def save_judges(path: Path, key: str, judges: dict[str, dict[str, Judge]], cfg: ClassifierConfig) -> None:
    tensors, meta = {}, {"config": asdict(cfg), "judges": {}}
    for kind, tasks in judges.items():
        for task, judge in tasks.items():
            name = f"{kind}/{task}"
            for m, (net, mean, std) in enumerate(zip(judge.nets, judge.means, judge.stds)):
                for k, v in net.state_dict().items():
                    tensors[f"{name}/{m}/{k}"] = v.detach().clone()
                tensors[f"{name}/{m}/_mean"] = torch.from_numpy(mean)
                tensors[f"{name}/{m}/_std"] = torch.from_numpy(std)
            meta["judges"][name] = {"names": judge.names, "in_channels": int(judge.means[0].shape[0]),
                                    "members": len(judge.nets)}
    payload = {"format": FORMAT, "version": VERSION, "key": key, "meta_json": json.dumps(meta), "tensors": tensors}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_judges(path: Path, key: str) -> dict[str, dict[str, Judge]] | None:
    """The cached judges when `path` holds exactly `key`'s; None for anything else (missing, stale, foreign)."""
    if not path.exists():
        return None
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if payload.get("format") != FORMAT or payload.get("version") != VERSION or payload.get("key") != key:
            return None
        meta = json.loads(payload["meta_json"])
        cfg = ClassifierConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()})
        judges = {}
        for name, info in meta["judges"].items():
            kind, task = name.split("/")
            nets, means, stds = [], [], []
            for m in range(info["members"]):
                prefix = f"{name}/{m}/"
                state = {k[len(prefix):]: v for k, v in payload["tensors"].items()
                         if k.startswith(prefix) and not k[len(prefix):].startswith("_")}
                net = NETS[kind](info["in_channels"], len(info["names"]), cfg)
                net.load_state_dict(state)
                net.eval()
                nets.append(net)
                means.append(payload["tensors"][prefix + "_mean"].numpy())
                stds.append(payload["tensors"][prefix + "_std"].numpy())
            judges.setdefault(kind, {})[task] = Judge(nets, means, stds, info["names"], kind)
        return judges if all(set(judges.get(kind, {})) == set(TASKS) for kind in KINDS) else None
    except Exception:  # unreadable or refused by weights_only: retrain rather than trust it
        return None


def get_judges(folder: Path, clips: np.ndarray, content: np.ndarray, classes: np.ndarray, content_names,
               class_names, parents: np.ndarray, feet: list[int], cfg: ClassifierConfig = ClassifierConfig(),
               tick: Callable[[int, int], None] = lambda done, total: None) -> tuple[dict[str, dict[str, Judge]], bool]:
    """({kind: {"content": Judge, "class": Judge}}, reused?) trained on `clips` or read from
    folder/classifiers.pt; `parents` / `feet` are the hierarchy and foot joints the training bodies are made on;
    `tick` as `train_judges` takes it."""
    path = Path(folder) / "classifiers.pt"
    key = training_key(clips, content, classes, content_names, class_names, cfg, parents, feet)
    cached = load_judges(path, key)
    if cached is not None:
        return cached, True
    judges = train_judges(clips, {"content": content, "class": classes},
                          {"content": list(content_names), "class": list(class_names)}, parents, feet, cfg, tick)
    save_judges(path, key, judges, cfg)
    return judges, False
