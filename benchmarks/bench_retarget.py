"""Retargeting numbers of a model on an identity cache (RRIS / MHAD layout): docs/RESULTS_RETARGETING.md.

    python benchmarks/bench_retarget.py CACHE MODEL [--au content|sample|zero] [--figure foot.png] [--json]

Pairs: a style clip A of the cache's test split with a content clip B of another body (models.retarget
.retarget_pairs). The output takes A's class code (its clip's, or its T-pose's for a --class-input tpose model)
and B's content (and AU) code, decoded raw (no smoothing). Copy-content (B itself) is measured on the same pairs.
Content accuracy: a content classifier (models.classifiers) trained on the cache's train-split real clips.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cache")
    parser.add_argument("model")
    parser.add_argument("--au", default="content", choices=("content", "sample", "zero"))
    parser.add_argument("--pairs", type=int, default=600, help="pairs drawn (seeded)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--figure", help="left-foot trajectory PNG of one walking pair")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    import torch

    from formats.cache import load_cache
    from formats.normalize import SCALINGS, NormStats
    from models.classifiers import ClassifierConfig, train_judge
    from models.inference import Engine
    from models.retarget import bone_length_error, retarget_pairs, retarget_scores

    torch.set_num_threads(1)
    started = time.perf_counter()
    cache = load_cache(args.cache)
    engine = Engine.load(args.model)
    stats = NormStats.from_dict(cache.norm)
    canon = SCALINGS[stats.method].invert(cache.positions, stats).astype(np.float32)  # mm, canonical frame
    model_in = SCALINGS[engine.stats.method].apply(canon, engine.stats)
    pairs = retarget_pairs(cache.class_labels, cache.split, limit=args.pairs, seed=args.seed)
    needed = np.unique(pairs)
    codes = {k: np.zeros((cache.n_clips, v), np.float32) for k, v in
             (("class", engine.bundle.config.class_dim), ("content", engine.bundle.config.content_dim),
              ("au", engine.bundle.config.au_dim))}
    for start in range(0, len(needed), 64):
        rows = needed[start:start + 64]
        c, e, a = engine.bundle.encode(model_in[rows])
        codes["class"][rows], codes["content"][rows], codes["au"][rows] = c.numpy(), e.numpy(), a.numpy()
    if args.au == "content":
        au = codes["au"][pairs[:, 1]]
    else:
        au = engine.au_codes(args.au, len(pairs), args.seed)
    outputs = np.concatenate([engine.decode(codes["class"][pairs[s:s + 64, 0]], codes["content"][pairs[s:s + 64, 1]],
                                            au[s:s + 64]) for s in range(0, len(pairs), 64)])
    outputs = SCALINGS[engine.stats.method].invert(outputs, engine.stats).astype(np.float32)
    test = cache.indices("test")  # self-reconstruction: A = B, how well the generator keeps a body at all
    own = np.stack([test, test], axis=1)
    own_au = codes["au"][test] if args.au == "content" else engine.au_codes(args.au, len(test), args.seed)
    own_out = SCALINGS[engine.stats.method].invert(engine.decode(codes["class"][test], codes["content"][test], own_au),
                                                   engine.stats)
    self_bone = float(bone_length_error(own_out, canon[test], cache.bones).mean()) if len(own) else None
    train = cache.indices("train")
    judge = train_judge(canon[train], cache.content_labels[train], list(cache.content_names), ClassifierConfig())
    scores = retarget_scores(outputs, pairs, canon, cache.class_labels, cache.content_labels, cache.bones,
                             takes=cache.takes, predict_content=lambda clips: judge.run(clips)[0])
    scores.update({"self_reconstruction_bone_error": self_bone, "cache": args.cache, "model": args.model, "au": args.au,
                   "class_input": engine.bundle.train_config.get("class_input", "clip"), "mode": engine.bundle.mode,
                   "style_bodies": sorted({cache.class_names[i] for i in cache.class_labels[pairs[:, 0]]}),
                   "seconds": round(time.perf_counter() - started, 1)})
    if args.figure:  # evaluate's gait figure (paper Fig. 10) for the first walking pair
        from models.eval_plots import plot_gait
        from models.evaluate import gait_example

        walking = [k for k, (_, b) in enumerate(pairs) if cache.content_names[cache.content_labels[b]] == "walk"]
        first = walking[:1] or [0]
        gait = gait_example(cache, pairs[first], canon, outputs[first])
        if gait is not None:
            plot_gait(*gait, args.figure)
            scores["figure"] = args.figure
    if args.json:
        print(json.dumps(scores))
        return
    print(f"{scores['pairs']} pairs, style bodies {', '.join(scores['style_bodies'])}, AU {args.au}, "
          f"class input {scores['class_input']}, {scores['seconds']} s")
    for name in ("output", "copy_content"):
        s = {k: (float("nan") if v is None else v) for k, v in scores.get(name, {}).items()}
        print(f"  {name:13s} bone error {s.get('bone_length_error', float('nan')):.2%}  stride error "
              f"{s.get('stride_error', float('nan')):.2%} (ratio {s.get('stride_ratio', float('nan')):.3f}, "
              f"{scores.get('stride_pairs', 0)} pairs)  content acc {s.get('content_acc', float('nan')):.1%}")
    print(f"  real reference content acc {scores.get('real_content_acc', float('nan')):.1%}; self-reconstruction "
          f"(A = B, test clips) bone error {self_bone:.2%}")


if __name__ == "__main__":
    main()
