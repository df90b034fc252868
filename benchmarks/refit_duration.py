"""A model bundle's duration model fitted again on its training cache, as `dlord train` fits it now (the takes cut
short left out: `calibrate.cut_takes`), its networks and everything else untouched.

    python benchmarks/refit_duration.py CACHE BUNDLE -o OUT

CACHE is the cache the bundle was trained on. The train clips are encoded by the bundle's own encoders (numpy, as
stylize runs them); the fit with no take left out is printed against the bundle's own duration model first (the
log seconds of the train clips: how near this path is to the training's), then the refit's, per cut take and on
the cells of the actions they belong to.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from dlord.formats.datasets.cache import load_cache


def main() -> None:
    import torch

    from dlord.models import calibrate
    from dlord.models.bundle import duration_features
    from dlord.models.codes import Codes
    from dlord.models.engine import Engine

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cache", type=Path)
    parser.add_argument("bundle", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args()
    cache, engine = load_cache(args.cache), Engine.load(args.bundle)
    index = cache.indices("train")
    if len(index) != len(engine.bundle.train_class_labels):
        raise SystemExit(f"{args.cache}: {len(index)} train clips, the bundle was trained on "
                         f"{len(engine.bundle.train_class_labels)}")
    codes = Codes(*engine.backend.encode(cache.positions[index].astype(np.float32)))
    features = duration_features(codes.class_, codes.content)
    seconds = (cache.n_frames[index] - 1) / cache.fps[index]
    shipped = np.log(engine.predict_duration(codes.class_, codes.content))

    def predicted(fit: dict) -> np.ndarray:  # (an engine of its own: its tempo is read off the duration model)
        refitted = replace(engine.bundle, duration={**fit, "weights": np.asarray(fit["weights"], np.float64)})
        return np.log(Engine(refitted).predict_duration(codes.class_, codes.content))

    keep_all = calibrate.CUT_TAKE
    calibrate.CUT_TAKE = 0.0  # (no take left out: the fit as trained)
    as_trained = predicted(calibrate.duration_of_clips(features, cache, index))
    calibrate.CUT_TAKE = keep_all
    print(f"{len(index)} train clips: refit with none left out against the bundle's own, log seconds: max "
          f"{np.abs(as_trained - shipped).max():.4f}, mean {np.abs(as_trained - shipped).mean():.4f}")
    fit = calibrate.duration_of_clips(features, cache, index)
    refit = predicted(fit)
    datasets = [cache.datasets[i] for i in index] if cache.datasets else [""] * len(index)
    cut = calibrate.cut_takes(seconds, cache.content_labels[index], datasets)
    for k in np.flatnonzero(cut):
        i = index[k]
        print(f"  cut take {Path(cache.sources[i]).name}: {seconds[k]:.2f} s; the model's duration for it "
              f"{np.exp(shipped[k]):.2f} -> {np.exp(refit[k]):.2f} s")
    kept = ~cut
    for name, values in (("bundle", shipped), ("refit", refit)):
        error = np.abs(np.exp(values[kept]) - seconds[kept]) / seconds[kept]
        print(f"  {name}: mean relative error on the {int(kept.sum())} kept train clips {error.mean():.3f}")
    payload = torch.load(args.bundle, map_location="cpu", weights_only=True)
    meta = json.loads(payload["meta_json"])
    meta["duration"] = fit
    payload["meta_json"] = json.dumps(meta)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, args.output)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
