"""One `.dlord` file holds everything inference needs, without the cache.

Layout: a torch zip archive holding a dict of plain data only,
    {"format": "dlord-bundle", "version": 1, "meta_json": str, "tensors": {name: tensor}}
`tensors` is the DLordModel state dict (generator = class MLP + decoder, latent tables, encoders, AU-VAE) plus the
training clips' labels; `meta_json` holds the configs, label names, normalization statistics, skeleton, BVH template
skeleton, mode and training summary. It is read without torch by `dlord.models.bundle_file` (an allow-list
unpickler of torch's zip layout that builds numpy arrays), which refuses anything that would run code while
unpickling; such a file is reported as a FormatError and nothing from it is used. Files in torch's pre-zip format
are read with `torch.load(weights_only=True)`. The torch modules are built from the arrays on first use
(`Bundle.model`); inference on CPU does not need them (`dlord.models.runtime`).

`save_bundle(..., half=True)` stores floating-point weights as float16 (half the size; they are converted back to
float32 on load, a relative rounding of ~5e-4 that does not change generated motion visibly).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.body.geometry import root_joint
from dlord.formats.errors import FormatError, refuse_unless_regular

from .bundle_file import is_torch_zip, read_torch_zip, refused
from .config import IDENTITY_LAYOUTS, ModelConfig, TrainConfig, from_dict, to_dict

if TYPE_CHECKING:  # torch and the modules are imported where they are used: CPU inference runs without them
    import torch

    from dlord.formats.datasets.cache import Cache

    from .data import TrainingData
    from .networks import DLordModel

FORMAT = "dlord-bundle"
BUNDLE = "model.dlord"  # the file a run folder of `dlord train` writes its model to
VERSION = 1


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot store {type(value).__name__} in a bundle")


def save_bundle(path, model: "DLordModel", model_cfg: ModelConfig, cache: "Cache", data: "TrainingData", *,
                mode: str, train_cfg: TrainConfig, summary: dict, half: bool = False,
                duration: dict | None = None, body: dict | None = None) -> Path:
    """Write the bundle atomically; returns its path."""
    import torch

    path = Path(path)
    train_sources = [cache.sources[i] for i in data.clip_index] if cache.sources else []
    if mode == "lord":  # the content table has one row per training clip
        content_names = [Path(s).stem if s else f"clip{k}" for k, s in enumerate(train_sources)] or \
            [f"clip{k}" for k in range(data.n_clips)]
    else:
        content_names = list(cache.content_names)
    meta = {
        "mode": mode, "model_cfg": to_dict(model_cfg), "train_cfg": to_dict(train_cfg),
        "n_joints": data.n_joints, "n_clips": data.n_clips, "class_names": list(cache.class_names),
        "content_names": content_names, "norm": cache.norm, "joint_names": list(cache.joint_names),
        "parents": np.asarray(cache.parents).tolist(), "bones": np.asarray(cache.bones).reshape(-1, 2).tolist(),
        "bvh_template": cache.bvh_template, "units": cache.units, "up_axis": cache.up_axis, "layout": cache.layout,
        "train_sources": train_sources,
        "train_n_frames": np.asarray(cache.n_frames)[data.clip_index].tolist(),
        "train_fps": np.asarray(cache.fps)[data.clip_index].tolist(),
        "summary": summary, "dtype": "float16" if half else "float32", "duration": duration,
        "body": body,
    }
    tensors = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    if half:
        tensors = {k: v.half() if v.is_floating_point() else v for k, v in tensors.items()}
    tensors["train/class_labels"] = data.class_labels.cpu().clone()
    tensors["train/content_labels"] = data.content_names_labels()
    payload = {"format": FORMAT, "version": VERSION, "meta_json": json.dumps(meta, default=_jsonable),
               "tensors": tensors}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def duration_features(class_codes, content_codes, interactions: bool = True) -> np.ndarray:
    """[N, D] what the duration model reads: class ++ content codes, and with interactions their products
    (class_i x content_j): a style changes the length of each action by its own factor (Bandai-2's training
    takes: elderly runs last 2.6x the normal ones, elderly walks 1.5x, elderly waves 1.1x), which a model linear
    in the two codes cannot say (`calibrate.fit_duration`)."""
    c, e = np.asarray(class_codes, np.float64), np.asarray(content_codes, np.float64)
    parts = [c, e] + ([(c[:, :, None] * e[:, None, :]).reshape(len(c), -1)] if interactions else [])
    return np.concatenate(parts, axis=1)


@dataclass
class Bundle:
    """A loaded model. `weights` are the state dict as float32 numpy arrays; `model` (torch) is built from them
    on first use, on CPU until `model.to(device)`, in eval mode. `encode` / `decode` / `sample_au` (torch) take
    arrays or tensors and return tensors on the modules' device.

    class_table [N_c, class_dim], content_table [N_e, content_dim] (one row per training clip in LORD mode),
    au_table [n, au_dim] (the training clips' stage-1 AU codes; [n, 0] in LORD mode), rows in label-name order.
    """

    config: ModelConfig
    train_config: dict
    mode: str
    weights: dict[str, np.ndarray]
    class_names: list[str]
    content_names: list[str]
    norm: dict
    joint_names: list[str]
    parents: np.ndarray
    bones: np.ndarray
    bvh_template: dict | None
    units: str
    up_axis: str
    layout: str
    train_sources: list[str]
    train_n_frames: np.ndarray  # original length of each training clip (frames), for label-only sampling
    train_fps: np.ndarray
    train_class_labels: np.ndarray
    train_content_labels: np.ndarray
    summary: dict
    duration: dict | None = None  # log-duration regression (`dlord.models.calibrate.fit_duration`); None: none fitted
    body: dict | None = None  # bone-length read-out (`dlord.models.calibrate.fit_body`); None: none fitted
    path: Path | None = None  # where it was read from (for error messages)

    @property
    def class_kind(self) -> str:
        """What a class label is, "person" or "style": as trained (`dlord train --class-is`), else (bundles that
        did not say) by the cache's layout (MHAD / RRIS: person)."""
        kind = self.train_config.get("class_kind", "auto")
        return kind if kind != "auto" else ("person" if self.layout in IDENTITY_LAYOUTS else "style")

    @cached_property
    def model(self) -> "DLordModel":
        """The torch modules with these weights (imports torch; built once)."""
        import torch

        from .networks import DLordModel

        model = DLordModel(self.config, len(self.joint_names), len(self.class_names), len(self.content_names),
                           self.n_clips, root=root_joint(self.parents))
        try:
            model.load_state_dict({k: torch.from_numpy(v) for k, v in self.weights.items()})
        except RuntimeError as exc:
            raise FormatError(self.path, f"damaged dlord model bundle (RuntimeError: {exc})") from None
        return model.eval()

    @property
    def n_clips(self) -> int:
        return len(self.train_class_labels)

    def label_names(self, kind: str) -> list[str]:
        """The "class" or "content" vocabulary, in table order."""
        return self.class_names if kind == "class" else self.content_names

    def table(self, kind: str) -> np.ndarray:
        """The stage-1 codes of "class", "content" or "au" (numpy; see `class_table`)."""
        key = {"class": "tables.class_codes", "content": "tables.content_codes", "au": "tables.au_codes"}[kind]
        if key not in self.weights:  # LORD mode: no AU codes
            return np.zeros((self.n_clips, 0), np.float32)
        return self.weights[key]

    def predict_body(self, class_codes) -> np.ndarray | None:
        """[N, J] bone lengths (joint to its parent in `body["hierarchy"]`, 0 for roots; units `body["units"]`)
        the class codes stand for, or None when the bundle has no body read-out (bundles before it)."""
        if not self.body:
            return None
        x = np.asarray(class_codes, np.float64)
        log_lengths = x @ np.asarray(self.body["weights"], np.float64) + np.asarray(self.body["bias"], np.float64)
        log_lengths = np.clip(log_lengths, self.body["low"], self.body["high"])
        lengths = np.maximum(np.exp(log_lengths) - float(self.body["floor"]), 0.0)
        return np.where(np.asarray(self.body["hierarchy"]) >= 0, lengths, 0.0)

    def predict_seconds(self, class_codes, content_codes) -> np.ndarray | None:
        """[N] output durations in seconds from class and content codes, or None when the bundle has no duration
        model (bundles before it, LORD mode)."""
        if not self.duration:
            return None
        x = duration_features(class_codes, content_codes, self.duration.get("interactions", False))
        log_seconds = x @ np.asarray(self.duration["weights"], np.float64) + float(self.duration["bias"])
        if "low" in self.duration:  # a code unlike the training ones reads out no length beyond theirs
            log_seconds = np.clip(log_seconds, self.duration["low"], self.duration["high"])
        return np.exp(log_seconds)

    def duration_in_class(self, content_codes) -> tuple[np.ndarray, np.ndarray] | None:
        """The duration model at fixed content codes, as the affine function of the class code it is: (slope
        [N, D_c], offset [N]) with log seconds = class code . slope + offset (before `predict_seconds`' clamp), so
        every class label's length for each content code is one product with the class table; None without a
        duration model."""
        if not self.duration:
            return None
        e = np.asarray(content_codes, np.float64)
        weights = np.asarray(self.duration["weights"], np.float64)
        dc, de = self.table("class").shape[1], e.shape[1]
        slope = np.broadcast_to(weights[:dc], (len(e), dc))
        if self.duration.get("interactions", False):  # products class_i x content_j, row-major
            slope = slope + e @ weights[dc + de:].reshape(dc, de).T
        return slope, e @ weights[dc:dc + de] + float(self.duration["bias"])

    def train_timing(self, content: str | None = None) -> tuple[int, float]:
        """(frames, fps): the median original length and rate of the training clips with this content label
        (all training clips when it is None or unknown)."""
        if len(self.train_n_frames) == 0:
            return self.config.frames, 30.0
        keep = np.ones(len(self.train_n_frames), bool)
        if content in self.content_names and self.mode != "lord":
            keep = self.train_content_labels == self.content_names.index(content)
        return int(np.median(self.train_n_frames[keep])), float(np.median(self.train_fps[keep]))

    def train_seconds(self) -> np.ndarray:
        """[N] the training clips' lengths in seconds (none when the bundle does not list them)."""
        return (self.train_n_frames - 1) / np.maximum(self.train_fps, 1e-9)

    @property
    def generator(self):
        return self.model.generator

    @property
    def encoders(self):
        return self.model.encoders

    @property
    def vae(self):
        return self.model.vae

    @property
    def class_table(self) -> "torch.Tensor":
        return self.model.tables.class_codes.detach()

    @property
    def content_table(self) -> "torch.Tensor":
        return self.model.tables.content_codes.detach()

    @property
    def au_table(self) -> "torch.Tensor":
        import torch

        return torch.from_numpy(self.table("au")).to(self.device)

    @property
    def has_encoders(self) -> bool:
        return "2a" in self.summary.get("completed", [])

    @property
    def has_vae(self) -> bool:
        return self.config.au_dim > 0 and "2b" in self.summary.get("completed", [])

    @property
    def device(self) -> "torch.device":
        """Where the modules are (CPU after loading; `bundle.model.to(...)` moves them)."""
        return self.model.tables.class_codes.device

    def _tensor(self, values) -> "torch.Tensor":
        """Arrays or tensors -> float32 tensors on the modules' device."""
        import torch

        return torch.as_tensor(np.asarray(values, np.float32) if not torch.is_tensor(values) else values,
                               dtype=torch.float32, device=self.device)

    def check_clips(self, shape: tuple) -> None:
        """Raise unless the model can encode clips of this shape."""
        if not self.has_encoders:
            raise ValueError("this bundle was trained without stage 2a, so it has no trained encoders")
        if len(shape) != 4 or tuple(shape[1:]) != (self.config.frames, len(self.joint_names), 3):
            raise ValueError(f"expected clips [N, {self.config.frames}, {len(self.joint_names)}, 3], "
                             f"got {list(shape)}")

    def encode(self, positions) -> "tuple[torch.Tensor, torch.Tensor, torch.Tensor]":
        """Normalized clips [N, T, J, 3] -> (class [N, class_dim], content [N, content_dim], AU [N, au_dim])."""
        import torch

        from .networks import to_channels

        self.check_clips(tuple(positions.shape))
        x, coder, enc = self._tensor(positions), self.model.coder, self.encoders
        with torch.no_grad():
            c, e, a = enc(coder.encode(to_channels(x)))
            if self.class_from_tpose:  # the class code comes from the body's T-pose clip
                poses = self.tpose_clips(x.cpu().numpy())
                c = enc.class_enc(enc.standardize(coder.encode(to_channels(self._tensor(poses)))))
        return c, e, a

    @property
    def class_from_tpose(self) -> bool:
        return self.train_config.get("class_input") == "tpose"

    def tpose_clips(self, normalized: np.ndarray) -> np.ndarray:
        """The T-pose clip of each clip's body, which --class-input tpose bundles encode for the class code."""
        from .retarget import tpose_clips

        return tpose_clips(normalized, self.joint_names, self.parents, self.bones, self.norm)

    def decode(self, class_codes, content_codes, au_codes=None) -> "torch.Tensor":
        """Codes -> normalized clips [N, T, J, 3]. `au_codes` None means zeros (the AU prior's centre)."""
        import torch

        from .networks import from_channels

        c, e = self._tensor(class_codes), self._tensor(content_codes)
        a = torch.zeros(len(e), self.config.au_dim, device=e.device) if au_codes is None else self._tensor(au_codes)
        with torch.no_grad():
            return from_channels(self.model.coder.decode(self.generator(c, e, a)), len(self.joint_names))

    def sample_au(self, n: int, generator: "torch.Generator | None" = None,
                  decoder_noise: bool = True) -> "torch.Tensor":
        """n AU codes [n, au_dim]: z ~ N(0, I) through the VAE decoder (Eq. 8's D(z)).

        With `decoder_noise` (default) each code is drawn from p(a | z), the decoder's Gaussian with its learned
        variance, so samples have the spread of the training AU codes even where the 2-D latent explains little
        of it (a collapsed posterior would otherwise decode every z to the mean code, DESIGN.md §10).
        Without it, the decoder mean D(z) alone.
        """
        import torch

        if not self.has_vae:
            raise ValueError("this bundle has no trained AU-VAE (stage 2b; LORD mode has none)")
        device = self.device
        with torch.no_grad():
            z = torch.randn(n, self.config.vae_latent, generator=generator).to(device)
            if not decoder_noise:
                return self.vae.decode(z)
            return self.vae.decode(z, noise=torch.randn(n, self.config.au_dim, generator=generator).to(device))


def _not_a_bundle_archive(path: Path, zipped: bool) -> str | None:
    """Why the file cannot be a bundle (torch.save's zip archive, `zipped`), before unpickling anything; None if it
    may be."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        return f"cannot read it: {exc.strerror or exc}"
    if head == b"\x89HDF\r\n\x1a\n":
        return "it is an HDF5 file, e.g. a cache from `dlord preprocess`; a model comes from `dlord train`"
    if not zipped and not head.startswith(b"\x80\x02"):  # nor torch's older pickle layout
        return "not a PyTorch zip archive; a model comes from `dlord train`"
    return None


def load_bundle(path) -> Bundle:
    """Read a bundle without executing anything from the file (and without torch for torch's zip layout)."""
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such file")
    refuse_unless_regular(path, "a model file (.dlord)")
    zipped = is_torch_zip(path)
    not_a_bundle = _not_a_bundle_archive(path, zipped)
    if not_a_bundle:
        raise FormatError(path, f"not a dlord model bundle ({not_a_bundle})")
    payload = read_torch_zip(path) if zipped else _legacy_payload(path)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise FormatError(path, "not a dlord model bundle")
    if payload.get("version") != VERSION:
        raise FormatError(path, f"bundle version {payload.get('version')} is not supported (this dlord reads "
                                f"{VERSION})")
    try:
        meta = json.loads(payload["meta_json"])
        tensors = {k: np.asarray(v) for k, v in dict(payload["tensors"]).items()}
        cfg = from_dict(ModelConfig, meta["model_cfg"])
        class_labels = tensors.pop("train/class_labels")
        content_labels = tensors.pop("train/content_labels")
        # copy=False: the reader made every tensor a fresh array already (~50 ms of copies for the built-in model)
        weights = {k: v.astype(np.float32, copy=False) if v.dtype.kind == "f" else v for k, v in tensors.items()}
        return Bundle(
            config=cfg, train_config=meta["train_cfg"], mode=meta["mode"], weights=weights,
            class_names=meta["class_names"], content_names=meta["content_names"], norm=meta["norm"],
            joint_names=meta["joint_names"], parents=np.asarray(meta["parents"], dtype=np.int64),
            bones=np.asarray(meta["bones"], dtype=np.int64).reshape(-1, 2), bvh_template=meta["bvh_template"],
            units=meta["units"], up_axis=meta["up_axis"], layout=meta["layout"],
            train_sources=meta["train_sources"],
            train_n_frames=np.asarray(meta.get("train_n_frames", []), np.int64),
            train_fps=np.asarray(meta.get("train_fps", []), np.float64),
            train_class_labels=class_labels, train_content_labels=content_labels,
            summary=meta["summary"], duration=_duration_model(meta.get("duration")), body=meta.get("body"), path=path,
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise FormatError(path, f"damaged dlord model bundle ({type(exc).__name__}: {exc})") from None


def _duration_model(duration: dict | None) -> dict | None:
    """The bundle's duration model with its weights as an array, converted once: a list of ~4000 in the JSON,
    converted on every `predict_seconds` call it cost 2 % of a `--pairs` batch."""
    if duration is None:
        return None
    return {**duration, "weights": np.asarray(duration["weights"], np.float64)}


def _legacy_payload(path: Path):
    """A file in torch's pre-zip format: `torch.load(weights_only=True)`, tensors as numpy arrays."""
    import torch

    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        if "weights only" in str(exc).lower() or "weights_only" in str(exc).lower():
            raise refused(path) from None
        raise FormatError(path, f"not a dlord model bundle ({type(exc).__name__})") from None
    if isinstance(payload, dict) and isinstance(payload.get("tensors"), dict):
        payload["tensors"] = {k: v.numpy() if torch.is_tensor(v) else v for k, v in payload["tensors"].items()}
    return payload
