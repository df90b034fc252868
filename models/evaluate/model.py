"""The model under test and the spaces it is measured in.

Every clip is compared in the *canonical* frame in the source's units: the cache's (or a model's) scaling undone,
root of frame 0 at the origin, facing +x, Z-up. Rotation and translation do not change distances, so distances
there equal distances in the source files. Reconstruction MPJPE and bone lengths go one step further and undo the
per-clip root offset, yaw, length and frame rate too (`to_source`, `Normalizer.invert`), i.e. the clips as written.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dlord.formats.body.normalize import SCALINGS, ClipTransform, Normalizer, NormStats
from dlord.formats.datasets.cache import Cache
from dlord.formats.errors import FormatError, joint_mismatch
from dlord.models.codes import Codes
from dlord.models.engine import Engine
from dlord.models.evaluate.metrics import output_seconds
from dlord.models.output import body_parents
from dlord.models.stylizer import Stylizer
from dlord.formats.body.geometry import body_lengths, root_joint


def canonical(positions: np.ndarray, norm: dict) -> np.ndarray:
    """Normalized clips -> canonical clips in the source's units (the scaling undone)."""
    stats = NormStats.from_dict(norm)
    return SCALINGS[stats.method].invert(positions, stats).astype(np.float32)


@dataclass
class ModelUnderTest:
    """A model bundle with the conversions between the cache's canonical clips and the model's input space; its
    outputs come from the same pipeline as `dlord stylize`'s (`Stylizer`: smoothing, the body written)."""

    engine: Engine
    path: Path
    stylizer: Stylizer

    @property
    def smooth(self) -> float:
        """The sigma of the temporal smoothing applied, as `dlord stylize --smooth` (auto: the bundle's own)."""
        return self.stylizer.sigma

    @classmethod
    def load(cls, path, cache: Cache, smooth: float | None = None, device: str = "cpu",
             transfer: str = "auto", strength: float = 1.0, guidance: float = 1.0) -> "ModelUnderTest":
        engine = Engine.load(path, device, runtime="torch")  # evaluate runs torch anyway (the judges): one backend
        b = engine.bundle
        if problem := joint_mismatch(b.joint_names, cache.joint_names):
            raise FormatError(path, f"{problem}; evaluate a model on a cache of its skeleton")
        if b.units != cache.units:
            raise FormatError(path, f"the model is in '{b.units}' units, the cache in '{cache.units}'")
        if b.config.frames != cache.positions.shape[1]:
            raise FormatError(path, f"the model makes {b.config.frames} frames, the cache has "
                                    f"{cache.positions.shape[1]}")
        if not b.has_encoders:
            raise FormatError(path, "the model has no trained encoders (stage 2a); train it with --stages 1,2a,2b")
        return cls(engine, Path(path), Stylizer(engine, smooth="auto" if smooth is None else smooth,
                                                transfer=transfer, strength=strength, guidance=guidance))

    def with_transfer(self, transfer: str) -> "ModelUnderTest":
        """The same model, its outputs made by `stylize --transfer TRANSFER`."""
        return ModelUnderTest(self.engine, self.path, Stylizer(self.engine, smooth=self.stylizer.smooth_asked,
                                                               transfer=transfer, strength=self.stylizer.strength,
                                                               guidance=self.stylizer.guidance))

    @property
    def bundle(self):
        return self.engine.bundle

    def read(self, canon: np.ndarray) -> np.ndarray:
        """Canonical clips [N, T, J, 3] as the model reads any input (`Engine.onto_training_body`)."""
        n, t = canon.shape[:2]
        return self.engine.onto_training_body(canon.reshape(n * t, *canon.shape[2:]),
                                              lengths=[t] * n).reshape(canon.shape)

    def to_model(self, canon: np.ndarray) -> np.ndarray:
        return Normalizer.apply(self.read(canon), self.engine.stats)

    def to_canonical(self, normalized: np.ndarray) -> np.ndarray:
        return SCALINGS[self.engine.stats.method].invert(normalized, self.engine.stats).astype(np.float32)

    def encode(self, canon: np.ndarray, batch: int = 64) -> Codes:
        """The encoders' codes of canonical clips, `batch` at a time, on the engine's backend."""
        return Codes.concat([Codes(*self.engine.backend.encode(self.to_model(canon[s:s + batch])))
                             for s in range(0, len(canon), batch)])

    def decode(self, class_codes, content_codes, au_codes, bodies: np.ndarray | None = None,
               sources: tuple[np.ndarray, Codes] | None = None, seconds: np.ndarray | None = None) -> np.ndarray:
        """Codes -> canonical clips as `dlord stylize` writes them: on `bodies` [N, J] (the bone lengths of the
        clips --skeleton takes them from, `bodies_for`), else on the body the class codes stand for. `sources`:
        the content clips (canonical) and their own codes, row for row, for --transfer residual; `seconds`: each
        output's length (`output_seconds`)."""
        clips = self.smoothed(class_codes, content_codes, au_codes, sources=sources, seconds=seconds)
        if bodies is None:
            return self.written(clips, class_codes)
        return np.stack([self.on_body(clip, body) for clip, body in zip(clips, bodies)]) if len(clips) else clips

    def bodies_for(self, canon: np.ndarray, pairs: np.ndarray) -> np.ndarray | None:
        """The bone lengths [P, J] of each pair's output as `stylize` chooses them (`--skeleton auto`): the content
        clip's for a style model, the style clip's for an identity model; None for `generated`."""
        column = {"content": 1, "style": 0}.get(self.stylizer.skeleton)
        if column is None:
            return None
        parents = body_parents(self.engine)
        return np.stack([body_lengths(canon[i], parents) for i in pairs[:, column]]) if len(pairs) else None

    def smoothed(self, class_codes, content_codes, au_codes, batch: int = 64,
                 sources: tuple[np.ndarray, Codes] | None = None, seconds: np.ndarray | None = None) -> np.ndarray:
        """Codes -> the generator's canonical clips, smoothed over time as `stylize` smooths them (`seconds`: each
        output's length, as `output_seconds`) (and, with `sources` and --transfer residual, onto the content clips
        as `stylize` puts them)."""
        model_sources = None if sources is None else (self.to_model(sources[0]), sources[1])
        return self.to_canonical(self.stylizer.generate(Codes(class_codes, content_codes, au_codes), chunk=batch,
                                                        sources=model_sources, seconds=seconds))

    def output_seconds(self, codes: Codes, pairs: np.ndarray, seconds: np.ndarray) -> np.ndarray:
        """[P] the length `stylize` writes each pair's output at (`metrics.output_seconds`: --duration as this
        model's stylizer has it), from every clip's codes and length `seconds` [N]."""
        a, b = pairs[:, 0], pairs[:, 1]
        return output_seconds(self.engine, codes.class_[a], codes.content[b], codes.class_[b], seconds[b],
                              self.stylizer.duration)[0]

    def written(self, clips: np.ndarray, class_codes=None) -> np.ndarray:
        """Smoothed clips with their bones as written: at the lengths `class_codes` stand for (the body read-out),
        or, without codes or for bundles without a read-out, at the generated bones' time-median lengths; each
        starting at the origin (`at_origin`)."""
        bodies = self.bundle.predict_body(class_codes) if class_codes is not None else None  # the cache's units
        if bodies is None:
            return np.stack([self.at_origin(self.stylizer.shape(clip, None)) for clip in clips]) if len(clips) \
                else clips
        return np.stack([self.on_body(clip, body) for clip, body in zip(clips, bodies)])

    def on_body(self, clip: np.ndarray, body: np.ndarray) -> np.ndarray:
        """A canonical clip put on `body` as `stylize` writes it, starting at the origin (`at_origin`)."""
        return self.at_origin(self.stylizer.shape(clip, body))

    def at_origin(self, clip: np.ndarray) -> np.ndarray:
        """A clip [T, J, 3] moved so that its frame-0 root is at the origin, as the cache holds every real clip
        (a written file preprocessed again would be): where it stands in the world — the floor under the residual
        transfer, the leg-ratio lift of the root — is a matter of the written file (benchmarks/bench_retarget.py
        measures that), not of the judges or the distances here."""
        return clip - clip[:1, root_joint(body_parents(self.engine))]


def clip_transform(cache: Cache, i: int) -> ClipTransform:
    return ClipTransform(np.asarray(cache.root_offset[i], np.float64), float(cache.yaw[i]), int(cache.n_frames[i]),
                         float(cache.fps[i]), cache.units, cache.up_axis)


def to_source(cache: Cache, canon: np.ndarray, i: int) -> np.ndarray:
    """A canonical clip placed back where clip i of the cache came from, at its length and rate, in its axes."""
    stats = NormStats.from_dict(cache.norm)
    return Normalizer.invert(Normalizer.apply(canon, stats), stats, clip_transform(cache, i))
