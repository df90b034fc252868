"""Read-outs fitted after training, from the encoders' codes of the training clips, stored in the bundle.

    read_outs = calibrate(trainer, cache)   # {"smoothing", "duration", "body"}, after stage 2a

- `choose_smoothing`: how much `stylize --smooth auto` filters the generator's outputs;
- `fit_duration`: an output's length in seconds from its class and content codes (`Bundle.predict_seconds`);
- `fit_body`: the bone lengths a class code stands for (`Bundle.predict_body`).

The codes are computed once (`encoder_codes`, a `Codes` record) and shared by the three.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from dlord.formats.datasets.cache import Cache

from .codes import KINDS, Codes
from .networks import from_channels

if TYPE_CHECKING:
    from .train import Trainer

SMOOTH_GRID = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)  # sigmas tried, generator frames
SMOOTH_TARGET = 1.2   # outputs may jitter up to this x the real clips' frame-to-frame acceleration
DURATION_RIDGE = 0.1  # ridge penalty per training clip, on standardized features (`bundle.duration_features`):
# Bandai-2 test pairs' error 0.087 / 0.091 at 0.03-0.1 for the Bandai-only / built-in model (0.094 / 0.113 at
# 0.003, 0.099 / 0.097 at 1; docs/RESULTS.md (h))
BODY_RIDGE = 1e-3     # the body read-out: bodies are few and sharply apart in the class space, so barely shrunk


def calibrate(trainer: "Trainer", cache: Cache) -> dict:
    """{"smoothing", "duration" (None in LORD mode: no content labels to read a length from), "body"} of a
    trainer whose stage 2a is done."""
    codes = encoder_codes(trainer)
    return {"smoothing": choose_smoothing(trainer, codes),
            "duration": None if trainer.lord else fit_duration(trainer, cache, codes),
            "body": fit_body(trainer, cache, codes)}


@torch.no_grad()
def encoder_codes(trainer: "Trainer") -> Codes:
    """The encoders' codes of every training clip, as `Bundle.encode` makes them: the class code from the class
    input (the clip, or its T-pose for `--class-input tpose`)."""
    enc = trainer.model.encoders
    enc.eval()
    parts = []
    for start in range(0, trainer.data.n_clips, 256):
        rows = slice(start, start + 256)
        _, e, a = enc(trainer.targets[rows])
        c = enc.class_enc(enc.standardize(trainer.class_inputs[rows]))
        parts.append(Codes(*(code.cpu().numpy() for code in (c, e, a))))
    enc.train()
    return Codes.concat(parts)


@torch.no_grad()
def choose_smoothing(trainer: "Trainer", codes: Codes, clips: int = 256) -> dict:
    """The least temporal smoothing that brings reconstructions of training clips (`encoder_codes` -> generator)
    within SMOOTH_TARGET of the real clips' mean acceleration. How much a generator jitters depends on the model
    (raw outputs 2x real for the trajectory representation, ~60x for the paper's positions), so the bundle says how
    much `stylize --smooth auto` filters."""
    from dlord.models.stylizer import mean_acceleration as accel, smooth

    model, d = trainer.model, trainer.data
    pick = torch.linspace(0, d.n_clips - 1, min(clips, d.n_clips)).long()
    rows = codes[pick.numpy()]
    model.eval()
    out = model.coder.decode(model.generator(*(torch.from_numpy(rows.of(k)).to(trainer.device) for k in KINDS)))
    model.train()
    fake = from_channels(out, d.n_joints).cpu().numpy()
    real = accel(from_channels(d.positions[pick.to(trainer.device)], d.n_joints).cpu().numpy())
    ratios = {sigma: accel(smooth(fake, sigma)) / max(real, 1e-12) for sigma in SMOOTH_GRID}
    sigma = next((s for s in SMOOTH_GRID if ratios[s] <= SMOOTH_TARGET), SMOOTH_GRID[-1])
    return {"sigma": sigma, "accel_ratio": ratios[sigma], "raw_accel_ratio": ratios[0.0],
            "how": f"least sigma of {list(SMOOTH_GRID)} with training reconstructions' acceleration <= "
                   f"{SMOOTH_TARGET} x the real clips'"}


def ridge(x: torch.Tensor, y: torch.Tensor, penalty: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ridge regression of y [N, K] (or [N]) on x [N, D] with `penalty` per sample on standardized x: (weights
    [D, K], bias [K], fitted [N, K]) in x's own units."""
    mean, std = x.mean(0), x.std(0).clamp_min(1e-8)
    z = (x - mean) / std
    gram = z.T @ z + penalty * len(z) * torch.eye(z.shape[1], dtype=x.dtype)
    w = torch.linalg.solve(gram, z.T @ (y - y.mean(0)))
    weights = w / (std[:, None] if w.ndim == 2 else std)
    bias = y.mean(0) - mean @ weights
    return weights, bias, x @ weights + bias


def fit_duration(trainer: "Trainer", cache: Cache, codes: Codes) -> dict:
    """Log-duration (seconds) as a ridge regression on the encoders' class and content codes of the training clips
    (`encoder_codes`) and their products (`bundle.duration_features`), clamped to the training clips' range.

    Resampling to T frames throws duration away, and elderly clips last 2-3x as long as active ones (DESIGN.md
    §10), so the output's length is predicted from the codes that choose its style and action. Linear in log time
    means style and action scale the duration by factors that multiply; the products let that factor be the
    style's own for each action. Bandai-2 test pairs (style and action of other clips, 2000): mean error against
    the target cell's real takes 0.21 with the two codes alone, 0.087 with their products (the training cells'
    own mean lengths would give 0.071; a real take is 0.028 from its cell's mean). A cache of several datasets
    (`Cache.datasets`) cuts its takes to lengths of its own, so each dataset gets a term too (`duration_regression`).
    The products are fitted only on the (style, action) cells the training clips had: `Engine.grounded_seconds`
    holds the lengths they give the others."""
    from .bundle import duration_features

    x = torch.from_numpy(duration_features(codes.class_, codes.content))
    index = trainer.data.clip_index
    seconds = (torch.as_tensor(cache.n_frames[index], dtype=torch.float64) - 1).clamp_min(1) / \
        torch.as_tensor(cache.fps[index], dtype=torch.float64)
    return duration_regression(x, seconds, [cache.datasets[i] for i in index] if cache.datasets else [])


def duration_regression(x: torch.Tensor, seconds: torch.Tensor, datasets: list[str]) -> dict:
    """The duration model of `fit_duration`: log `seconds` [N] as a ridge regression on features `x` [N, D], with a
    term for each dataset of `datasets` (one per clip; none given or one dataset: no terms) that the model then
    reads at its largest dataset's.

    Datasets cut their takes to lengths of their own (Xia's walks last 2-3 s, Bandai-2's 7-13 s), and a style that
    only one of them has (Xia's sexy, strutting, depressed) otherwise took that dataset's length as the style's
    tempo: a Bandai walk restyled sexy lasted 2.0 s. But the generator makes the step count of the usual take it
    learnt, the largest dataset's, whatever the content clip (built-in model, a walk of Bandai-2 or of Xia: 14
    crossings of the feet as normal, 27 as elderly, 9 as sexy), so its length is read at that dataset's term: the
    sexy walk's 9 crossings in 2.0 s were 4.4 a second, where Xia's real takes make 1.4."""
    y = seconds.log()
    names = sorted(set(datasets))
    terms: dict = {}
    if len(names) > 1:
        which = torch.as_tensor([names.index(d) for d in datasets])
        weights, bias, fitted = ridge(torch.cat([x, torch.nn.functional.one_hot(which, len(names)).to(x.dtype)], 1),
                                      y, DURATION_RIDGE)
        largest = int(torch.bincount(which, minlength=len(names)).argmax())
        offsets = weights[x.shape[1]:] - weights[x.shape[1] + largest]
        weights, bias = weights[:x.shape[1]], bias + weights[x.shape[1] + largest]
        terms = {"datasets": {n: float(offsets[k]) for k, n in enumerate(names)}, "read_at": names[largest]}
    else:
        weights, bias, fitted = ridge(x, y, DURATION_RIDGE)
    r2 = 1.0 - float(((y - fitted) ** 2).sum() / ((y - y.mean()) ** 2).sum().clamp_min(1e-12))
    return {"weights": weights.tolist(), "bias": float(bias), "interactions": True,
            "low": float(y.min()), "high": float(y.max()), "train_r2": r2,
            "train_rel_error": float(((fitted.exp() - seconds).abs() / seconds).mean()), **terms,
            "how": "log seconds = features . weights + bias, clamped to [low, high]; features = class ++ content "
                   "code from the encoders ++ their products class_i x content_j (row-major)"
                   + ("; fitted with a term per dataset (`datasets`, log seconds against the largest's), read at "
                      "the largest's (`read_at`)" if terms else "")}


def fit_body(trainer: "Trainer", cache: Cache, codes: Codes) -> dict:
    """The body a class code stands for: each bone's log length (time-median, canonical units) as a ridge
    regression on the encoders' class code of the training clips (`encoder_codes`).

    When the class is a person (retargeting) the body is the class's, whatever the action; the generator's own
    bones miss it by a few percent and vary with the content, so outputs are held at this read-out instead
    (`--skeleton generated`). `floor` keeps coincident markers (zero-length links) finite in log space; a code
    far from the training ones cannot read out a body beyond the training bodies' range."""
    from dlord.formats.body.normalize import SCALINGS, NormStats

    from dlord.formats.body.geometry import body_lengths
    from dlord.formats.body.geometry import body_hierarchy

    hierarchy = body_hierarchy(cache.joint_names, cache.parents, cache.bones)
    stats = NormStats.from_dict(cache.norm)
    clips = SCALINGS[stats.method].invert(cache.positions[trainer.data.clip_index], stats)
    lengths = torch.as_tensor(np.stack([body_lengths(clip, hierarchy) for clip in clips]), dtype=torch.float64)
    floor = 1e-3 * float(lengths[:, hierarchy >= 0].median())
    y = (lengths + floor).log()
    class_codes = torch.from_numpy(codes.class_).double()
    # the label codes (`sample --class LABEL`) stand for their class's mean body, so they are fitted too
    labels = trainer.data.class_labels.cpu()
    table = trainer.model.tables.class_codes.detach().double().cpu()
    present = labels.unique()
    class_y = torch.stack([y[labels == c].mean(0) for c in present])
    weights, bias, _ = ridge(torch.cat([class_codes, table[present]]), torch.cat([y, class_y]), BODY_RIDGE)
    fitted_lengths = ((class_codes @ weights + bias).exp() - floor).clamp_min(0)
    has_bone = torch.as_tensor(hierarchy >= 0) & (lengths.median(0).values > 10 * floor)
    rel = ((fitted_lengths - lengths).abs() / lengths.clamp_min(floor))[:, has_bone]
    return {"weights": weights.tolist(), "bias": bias.tolist(), "floor": floor, "hierarchy": hierarchy.tolist(),
            "low": y.min(0).values.tolist(), "high": y.max(0).values.tolist(),
            "units": cache.units, "train_rel_error": float(rel.mean()),
            "how": "log(length + floor) per joint (to its parent in `hierarchy`) = class code . weights + bias, "
                   "fitted on the encoders' codes of the training clips and the class table, clamped to the "
                   "training bodies' range [low, high]"}
