"""Every judge of `dlord evaluate` on a cache's real clips, with and without body-proportion augmentation, and on
the copy baselines; no model needed (e.g. a cache no model was trained on).

    python benchmarks/bench_judges.py CACHE [--split test] [--pairs N] [--seed 0] [--folder DIR]
    python benchmarks/bench_judges.py CACHE --seeds 0,1,2,3,4 [--folder DIR]

Prints, per augmentation setting, content / class accuracy of every judge on the real clips of the split, on the
same clips put on random proportions (± judges.PROPORTIONS, seeded) and for copy_content / copy_style over the
evaluate pairs, with the seconds the judges took to train. --folder keeps the trained judges (classifiers.pt) per
setting, so a second run only judges.

--seeds: what one judge's seed does. The learned judges trained as single nets (members=1) at each seed, then as
ensembles of the first 3 and of all (evaluate's judges are the ensemble of seeds 0, 1, 2): each one's accuracy on
the real clips of the split and on them re-proportioned.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dlord.formats.body.geometry import body_hierarchy
from dlord.formats.body.joints import foot_indices
from dlord.formats.datasets.cache import load_cache
from dlord.models.evaluate import protocol
from dlord.models.evaluate.judges import TASKS, ClassifierConfig, Judge, get_judges
from dlord.models.evaluate.model import canonical
from dlord.models.evaluate.neighbours import NearestJudge


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache")
    ap.add_argument("--split", default="test")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--folder", type=Path, default=None)
    ap.add_argument("--seeds", default=None, help="comma-separated judge seeds: each one alone, and ensembles")
    args = ap.parse_args()
    cache = load_cache(args.cache)
    canon = canonical(cache.positions, cache.norm)
    idx, train = cache.indices(args.split), cache.indices("train")
    parents, feet = body_hierarchy(cache.joint_names, cache.parents, cache.bones), foot_indices(cache.joint_names)
    reference = np.union1d(train, idx)
    nearest = NearestJudge.fit(canon[reference], cache.class_labels[reference], cache.content_labels[reference],
                               reference, parents, feet)
    if args.seeds:
        return seeds(args, cache, canon, idx, train, parents, feet, nearest)
    pairs = protocol.make_pairs(cache, idx, args.pairs, args.seed)
    results = {"cache": args.cache, "split": args.split, "pairs": int(len(pairs))}
    with tempfile.TemporaryDirectory() as scratch:
        settings = (("augmented", ClassifierConfig()), ("real bodies", replace(ClassifierConfig(), proportions=0)))
        for name, cfg in settings:
            folder = (args.folder or Path(scratch)) / name.replace(" ", "_")
            folder.mkdir(parents=True, exist_ok=True)
            started = time.process_time()
            judges, reused = get_judges(folder, canon[train], cache.content_labels[train], cache.class_labels[train],
                                        cache.content_names, cache.class_names, parents, feet, cfg)
            seconds = time.process_time() - started
            real = protocol.real_reference(cache, idx, canon, judges)
            panel = protocol.real_panel(cache, idx, canon, judges, nearest, real, parents, feet, args.seed)
            for method, clips in (("copy_content", canon[pairs[:, 1]]), ("copy_style", canon[pairs[:, 0]])):
                panel[method] = protocol.transfer_scores(clips, pairs, cache, judges, real, 0.0, nearest)
            results[name] = {"train_cpu_s": round(seconds, 1), "reused": reused,
                             **{k: {"judges": v["judges"], "agreed": v["agreed"]} for k, v in panel.items()}}
            print(f"## {name} (judges {'reused' if reused else f'trained in {seconds:.1f} CPU s'})")
            print("| clips | " + " | ".join(f"{j} content | {j} class" for j in ("conv", "stats", "nearest", "agreed"))
                  + " |")
            for clips, scores in panel.items():
                cells = [scores["judges"][j] for j in ("conv", "stats", "nearest")] + [scores["agreed"]]
                print(f"| {clips} | " + " | ".join(f"{c['content_acc']:.3f} | {c['class_acc']:.3f}" for c in cells)
                      + " |")
    print(json.dumps(results))


def ensemble(judges: list[dict]) -> dict:
    """Single-net judges of several seeds as one ensemble judge per kind and task."""
    return {kind: {task: Judge([n for j in judges for n in j[kind][task].nets],
                               [m for j in judges for m in j[kind][task].means],
                               [s for j in judges for s in j[kind][task].stds],
                               judges[0][kind][task].names, kind) for task in TASKS} for kind in judges[0]}


def seeds(args, cache, canon, idx, train, parents, feet, nearest) -> None:
    single = []
    rows = {}
    with tempfile.TemporaryDirectory() as scratch:
        for seed in [int(s) for s in args.seeds.split(",")]:
            folder = (args.folder or Path(scratch)) / f"seed_{seed}"
            folder.mkdir(parents=True, exist_ok=True)
            cfg = replace(ClassifierConfig(), seed=seed, members=1)
            judges, _ = get_judges(folder, canon[train], cache.content_labels[train], cache.class_labels[train],
                                   cache.content_names, cache.class_names, parents, feet, cfg)
            single.append(judges)
            rows[f"seed {seed}"] = judges
    for k in sorted({min(3, len(single)), len(single)}):
        if k > 1:
            rows[f"ensemble of seeds {','.join(args.seeds.split(',')[:k])}"] = ensemble(single[:k])
    results = {"cache": args.cache, "split": args.split}
    print("| judges | " + " | ".join(f"{j} {c} content | {j} {c} class" for j in ("conv", "stats")
                                     for c in ("real", "re-proportioned")) + " |")
    for name, judges in rows.items():
        real = protocol.real_reference(cache, idx, canon, judges)
        panel = protocol.real_panel(cache, idx, canon, judges, nearest, real, parents, feet, args.seed)
        results[name] = {c: panel[c]["judges"] for c in ("real", "reproportioned")}
        cells = [panel[c]["judges"][j] for j in ("conv", "stats") for c in ("real", "reproportioned")]
        print(f"| {name} | " + " | ".join(f"{c['content_acc']:.3f} | {c['class_acc']:.3f}" for c in cells) + " |")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
