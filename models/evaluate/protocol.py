"""`dlord evaluate`: the paper's measurements (§IV-B, Table II, Tables III-VI) on a cache, with baselines.

    report = evaluate("xia.h5", "model.dlord", "report/", split="test", pairs=None, seed=0)

The protocol: which clips are paired, generated, judged and measured, and in which order. Clips are compared in the
canonical frame (model.py); the numbers come from metrics.py, the judges from judges.py, the files from report.py
and plots.py.

Generation is `dlord stylize`'s path minus reading files, through the same `Stylizer`: clips are encoded with the
stage-2 encoders (`Bundle.encode`, per clip, so batching does not change a code), the class code comes from style
clip A, the content code from content clip B, K AU codes from `Engine.au_codes("sample", K, seed_p)` (or B's own
/ zero codes: `--au`, as `dlord stylize --au`); the generator's
clips are smoothed over time and their bones held at the lengths `dlord stylize` writes by default (`--smooth auto`,
`--skeleton auto`: B's bones for a style model, A's for an identity model; `--skeleton generated` models: the body
the class code stands for). Output k of pair p therefore equals `Stylizer.shape(Stylizer.generate(...)[k], body)`
for the job (A, B) with K samples at seed_p = seed + p (output 0 is the plain command's at --seed seed_p: sample k
of a seed does not depend on K, `engine.sample_seed`). The headline scores output 0; the conv judges' figures and
the FIDs are also read on each of the other K - 1 draws (`au_draws`), since one draw's figures move with the AU code.

Disentanglement uses the encoder codes: centroid tables put the evaluated split's codes against the TRAIN split's
per-label centroids (so a label with one test clip still has a meaningful own-centroid distance); leakage probes
(shrinkage LDA, stratified k-fold) and the code scatter plots use every clip of the cache.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from dlord.formats.datasets.cache import Cache, load_cache
from dlord.formats.errors import FormatError
from dlord.formats.body.joints import LEFT_FOOT
from dlord.models.codes import Codes
from dlord.models.evaluate.judges import PROPORTIONS, ClassifierConfig, Judge, get_judges, reproportion
from dlord.models.evaluate.metrics import (bone_variance, centroid_table, chance_level, clip_seconds, cosine_rows,
                                           duration_scores, duration_targets, factor_effects, mean_pairwise_distance,
                                           member_frechet, motion_quality, mpjpe, output_seconds, probe_accuracy)
from dlord.models.evaluate.model import ModelUnderTest, canonical, to_source
from dlord.models.evaluate.neighbours import NearestJudge
from dlord.models.evaluate.report import METHODS, write_report
from dlord.formats.body.geometry import body_hierarchy, body_lengths
from dlord.formats.body.joints import foot_indices
from dlord.models.output import body_parents

DIVERSITY_PAIRS = 100   # pairs whose K samples are all decoded for the diversity measure
FIDS = ("content_fid", "class_fid")
DRAWN = ("content_acc", "class_acc", "joint_acc", *FIDS)  # the figures read on every AU draw (`au_draws`)


def make_pairs(cache: Cache, idx: np.ndarray, limit: int | None, seed: int) -> np.ndarray:
    """[P, 2] (style clip A, content clip B) over the split that differ in both labels (class and content; class
    only where the split has a single content label): all, or `limit` drawn without replacement (seeded), kept in
    the enumeration order. Where A and B share the content, copying A would pass for a transfer."""
    cls, con = cache.class_labels, cache.content_labels
    both = len(set(con[idx].tolist())) > 1
    pairs = np.array([(a, b) for a in idx for b in idx if cls[a] != cls[b] and (not both or con[a] != con[b])],
                     dtype=np.int64).reshape(-1, 2)
    if limit is not None and limit < len(pairs):
        pick = np.sort(np.random.default_rng(seed).choice(len(pairs), size=limit, replace=False))
        pairs = pairs[pick]
    return pairs


# --------------------------------------------------------------------------------------------- transfer
Judges = dict[str, dict[str, Judge]]  # {kind: {"content": Judge, "class": Judge}} (judges.get_judges)


def verdicts(clips: np.ndarray, judges: Judges, nearest: NearestJudge, content: np.ndarray,
             exclude: np.ndarray | None = None, conv: tuple | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{judge: (content verdict [N], class verdict [N])} of every judge on canonical clips: the learned kinds and
    the nearest-neighbour judge (which looks for the class among real clips of `content`, skipping `exclude`).
    `conv`: the conv judges' verdicts where they are already known."""
    out = {kind: conv if kind == "conv" and conv is not None else
           (tasks["content"].run(clips)[0], tasks["class"].run(clips)[0]) for kind, tasks in judges.items()}
    out["nearest"] = nearest.judge(clips, content, exclude)
    return out


def panel_scores(verdict: dict[str, tuple[np.ndarray, np.ndarray]], want_content: np.ndarray,
                 want_class: np.ndarray) -> dict:
    """Every judge's content / class / both accuracy; `agreed`: the same where a clip counts only when ALL judges
    say so; `agreement`: per pair of judges, the fraction of clips on which their verdicts (target or not) agree."""
    if not len(want_class):
        return {"judges": {}, "agreed": {}, "agreement": {"content": {}, "class": {}}}
    ok = {name: (content == want_content, cls == want_class) for name, (content, cls) in verdict.items()}

    def accuracy(content_ok: np.ndarray, class_ok: np.ndarray) -> dict:
        return {"content_acc": float(content_ok.mean()), "class_acc": float(class_ok.mean()),
                "joint_acc": float((content_ok & class_ok).mean())}

    names = list(ok)
    every = [np.all([ok[n][t] for n in names], axis=0) for t in (0, 1)]
    return {"judges": {name: accuracy(*v) for name, v in ok.items()}, "agreed": accuracy(*every),
            "agreement": {task: {f"{a}~{b}": float((ok[a][t] == ok[b][t]).mean())
                                 for i, a in enumerate(names) for b in names[i + 1:]}
                          for t, task in enumerate(("content", "class"))}}


def transfer_scores(outputs: np.ndarray, pairs: np.ndarray, cache: Cache, judges: Judges, real: dict,
                    diversity: float | None, nearest: NearestJudge) -> dict:
    """Recognition (by the conv judges, and by every judge in `judges` / `agreed` / `agreement`), CSDF and FID of
    one method's outputs (canonical clips, one per pair)."""
    drawn, (content_pred, class_pred), (content_feat, class_feat) = conv_scores(outputs, pairs, cache, judges, real)
    want_content = cache.content_labels[pairs[:, 1]]
    want_class = cache.class_labels[pairs[:, 0]]
    csdf = {"content": [], "class": []}
    fallback = 0
    for p, (a, b) in enumerate(pairs):
        cell = real["cells"].get((int(cache.class_labels[a]), int(cache.content_labels[b])))
        if cell is None:  # no real clip of the target cell: each judge against its own label's real clips
            fallback += 1
            refs = {"content": real["by_content"].get(int(cache.content_labels[b])),
                    "class": real["by_class"].get(int(cache.class_labels[a]))}
        else:
            refs = {"content": cell, "class": cell}
        for kind, feat in (("content", content_feat), ("class", class_feat)):
            if refs[kind] is not None and len(refs[kind]):
                csdf[kind].append(float(cosine_rows(feat[0, p:p + 1], real[kind + "_feat"][0, refs[kind]]).mean()))
    return {
        **drawn,
        "content_csdf": float(np.mean(csdf["content"])) if csdf["content"] else None,
        "class_csdf": float(np.mean(csdf["class"])) if csdf["class"] else None,
        "diversity": diversity,
        "csdf_fallback_pairs": fallback,
        **factor_effects(outputs, pairs),
        **panel_scores(verdicts(outputs, judges, nearest, want_content, conv=(content_pred, class_pred)),
                       want_content, want_class),
    }


def cells_of(cache: Cache, indices) -> dict[tuple[int, int], list[int]]:
    """The clips `indices` (cache indices) grouped by (class, content) cell."""
    cells: dict[tuple[int, int], list[int]] = {}
    for i in indices:
        cells.setdefault((int(cache.class_labels[i]), int(cache.content_labels[i])), []).append(int(i))
    return cells


def real_target_takes(cache: Cache, train_idx: np.ndarray, pairs: np.ndarray, seed: int) -> np.ndarray:
    """Per pair, a real train take of its target cell (class of A, content of B), drawn with `seed`; -1 where the
    cell has no train take."""
    rng = np.random.default_rng(seed)
    cells = cells_of(cache, train_idx)
    keys = ((int(cache.class_labels[a]), int(cache.content_labels[b])) for a, b in pairs)
    return np.array([rng.choice(cells[key]) if key in cells else -1 for key in keys], int)


def real_target_fid(cache: Cache, train_idx: np.ndarray, canon: np.ndarray, pairs: np.ndarray, judges: Judges,
                    real: dict, seed: int, draws: int = 1) -> dict:
    """What real motion of the right cell scores on the FID: `real_target_takes` against the evaluated clips. The
    copies' FID compares those clips with themselves, a floor no new take reaches (on Bandai-Namco's test pairs a
    real take of the cell scores 51-67 over four draws of takes and copy-content 5.6, in the mean of three judge
    members' spaces). Pairs whose cell has no train take are left out. The
    headline is the takes drawn with `seed`; `draws` sets of takes (seed, seed + 1, ...) give its spread, as
    `au_draws` gives a model's."""
    rows = []
    for draw in range(draws):
        takes = real_target_takes(cache, train_idx, pairs, seed + draw)
        takes = takes[takes >= 0]
        if len(takes) < 2:
            return {"pairs": int(len(takes)), "content_fid": None, "class_fid": None}
        clips = canon[takes]
        rows.append(fids(judges["conv"]["content"].run(clips)[1], judges["conv"]["class"].run(clips)[1], real))
    return {"pairs": int(len(takes)), **rows[0], "draws": {"draws": len(rows), **spread(rows, FIDS)}}


def spread(rows: list[dict], keys) -> dict:
    """{key: {draws: every row's value, mean, min, max}} over rows (None / non-finite values left out)."""
    out = {}
    for key in keys:
        values = [row[key] for row in rows]
        finite = [v for v in values if v is not None and math.isfinite(v)]
        out[key] = {"draws": values, "mean": float(np.mean(finite)) if finite else None,
                    "min": min(finite) if finite else None, "max": max(finite) if finite else None}
    return out


def real_panel(cache: Cache, idx: np.ndarray, canon: np.ndarray, judges: Judges, nearest: NearestJudge,
               real: dict, parents: np.ndarray, feet: list[int], seed: int) -> dict:
    """Every judge on the split's real clips (the nearest-neighbour judge leave-one-out: each clip against the
    other reference clips), as they are and put on random proportions (`reproportion`, ± PROPORTIONS, seeded)."""
    content, classes = cache.content_labels[idx], cache.class_labels[idx]
    moved = reproportion(canon[idx], parents, feet, PROPORTIONS, np.random.default_rng(seed))
    return {"real": panel_scores(verdicts(canon[idx], judges, nearest, content, idx,
                                          conv=(real["content_pred"], real["class_pred"])), content, classes),
            "reproportioned": panel_scores(verdicts(moved, judges, nearest, content, idx), content, classes)}


def generate(model: ModelUnderTest, codes: Codes, pairs: np.ndarray, samples: int, seed: int, canon: np.ndarray,
             seconds: np.ndarray, tick: Callable[[int], None] = lambda n: None, draw: int = 0, au: str = "sample"
             ) -> tuple[np.ndarray, float | None]:
    """Sample `draw` (0 unless asked) of every pair (canonical clips [P, T, J, 3], on the body `stylize` would
    write) and the mean pairwise distance between the K samples of the first DIVERSITY_PAIRS pairs (draw 0 only;
    0 for an AU code that is not sampled). `seconds`: every clip's length (`clip_seconds`), which gives each output
    the length `stylize` writes it at (its smoothing is in seconds); `au`: the AU code, as `stylize --au`; `tick(n)`:
    after each chunk of n outputs."""
    engine = model.engine
    bodies = model.bodies_for(canon, pairs)
    lengths = model.output_seconds(codes, pairs, seconds)
    au_of = lambda p, b: engine.au_codes(au, samples, seed + p, codes.au[b])
    au_codes = np.stack([au_of(p, b)[draw] for p, (_, b) in enumerate(pairs)]) if len(pairs) \
        else np.zeros((0, model.bundle.config.au_dim), np.float32)
    outputs = []
    for start in range(0, len(pairs), 64):
        chunk = pairs[start:start + 64]
        outputs.append(model.decode(codes.class_[chunk[:, 0]], codes.content[chunk[:, 1]],
                                    au_codes[start:start + 64], None if bodies is None else bodies[start:start + 64],
                                    (canon[chunk[:, 1]], codes[chunk[:, 1]]), lengths[start:start + 64]))
        tick(len(chunk))
    spreads = []
    if samples > 1 and draw == 0:
        for p, (a, b) in enumerate(pairs[:DIVERSITY_PAIRS]):
            k_codes = au_of(p, b)
            clips = model.decode(np.repeat(codes.class_[a:a + 1], samples, 0),
                                 np.repeat(codes.content[b:b + 1], samples, 0), k_codes,
                                 None if bodies is None else np.repeat(bodies[p:p + 1], samples, 0),
                                 (np.repeat(canon[b:b + 1], samples, 0), codes[b].repeat(samples)),
                                 np.repeat(lengths[p:p + 1], samples))
            spreads.append(mean_pairwise_distance(clips))
    empty = np.zeros((0, model.bundle.config.frames, len(model.bundle.joint_names), 3), np.float32)
    return (np.concatenate(outputs) if outputs else empty,
            float(np.mean(spreads)) if spreads else None)


def conv_scores(outputs: np.ndarray, pairs: np.ndarray, cache: Cache, judges: Judges, real: dict
                ) -> tuple[dict, tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The DRAWN figures of outputs (the conv judges' accuracies, None without pairs, and the FIDs with each judge
    member's), with the conv judges' (content, class) verdicts and (content, class) features [M, N, F]."""
    content_pred, content_feat = judges["conv"]["content"].run(outputs)
    class_pred, class_feat = judges["conv"]["class"].run(outputs)
    content_ok = content_pred == cache.content_labels[pairs[:, 1]]
    class_ok = class_pred == cache.class_labels[pairs[:, 0]]
    accuracy = lambda ok: float(ok.mean()) if len(pairs) else None
    return ({"content_acc": accuracy(content_ok), "class_acc": accuracy(class_ok),
             "joint_acc": accuracy(content_ok & class_ok),
             **fids(content_feat, class_feat, real)},
            (content_pred, class_pred), (content_feat, class_feat))


def fids(content_feat: np.ndarray, class_feat: np.ndarray, real: dict) -> dict:
    """The FIDS of the conv judges' features [M, N, F] against the real clips': each the mean over the judges'
    member spaces (`member_frechet`), with every member's figure (`fid_members`)."""
    content = member_frechet(content_feat, real["content_feat"])
    klass = member_frechet(class_feat, real["class_feat"])
    return {"content_fid": content["fid"], "class_fid": klass["fid"],
            "fid_members": {"content": content["members"], "class": klass["members"]}}


def au_draws(first: dict, model: ModelUnderTest, codes: Codes, pairs: np.ndarray, samples: int, seed: int,
             canon: np.ndarray, seconds: np.ndarray, cache: Cache, judges: Judges, real: dict, au: str = "sample",
             tick: Callable[[int], None] = lambda n: None) -> dict:
    """How far one method's headline figures move with the AU draw: the DRAWN figures of each of the K sampled
    AU codes per pair (`first`: draw 0's scores, the headline), and their mean, min and max. The built-in model's
    content FID on Bandai-Namco's test pairs is 39-51 over four draws, as much as many changes to a model move it;
    a difference smaller than the range is not a difference. One draw where the AU code is not sampled (`au`:
    content, zero). `tick` as `generate` takes it."""
    rows = [{k: first[k] for k in DRAWN}]
    for draw in range(1, draw_count(pairs, samples, au)):
        rows.append(conv_scores(generate(model, codes, pairs, samples, seed, canon, seconds, tick, draw, au)[0],
                                pairs, cache, judges, real)[0])
    return {"draws": len(rows), **spread(rows, DRAWN)}


def draw_count(pairs: np.ndarray, samples: int, au: str) -> int:
    """The AU draws each method's outputs are scored on (`au_draws`): `samples` where the AU code is sampled."""
    return samples if len(pairs) and au == "sample" else 1


def quality_scores(cache: Cache, idx: np.ndarray, canon: np.ndarray, pairs: np.ndarray, generated: dict) -> dict:
    """Bone rigidity, jitter and durations of each method's outputs, with the split's real clips as the reference;
    `generated` maps a model's method name to (outputs, ModelUnderTest, codes)."""
    seconds, targets = clip_seconds(cache), duration_targets(pairs, cache, idx)
    a, b = pairs[:, 0], pairs[:, 1]
    methods = {name: (clips, output_seconds(m.engine, codes.class_[a], codes.content[b], codes.class_[b],
                                            seconds[b], m.stylizer.duration))
               for name, (clips, m, codes) in generated.items()}
    methods["copy_content"] = (canon[b], (seconds[b], "content clip"))
    methods["copy_style"] = (canon[a], (seconds[a], "style clip"))
    quality = {"real": motion_quality(canon[idx], cache.bones)}
    for name in [m for m in METHODS if m in methods] + [m for m in methods if m not in METHODS]:
        clips, (output_s, source) = methods[name]
        quality[name] = {**motion_quality(clips, cache.bones, quality["real"]["accel"]),
                         **duration_scores(output_s, targets, cache.class_labels[a], list(cache.class_names)),
                         "duration_from": source}
    return quality


def real_reference(cache: Cache, idx: np.ndarray, canon: np.ndarray, judges: Judges) -> dict:
    """The split's real clips as the judges see them, grouped by cell and by label (indices into `idx`)."""
    content_pred, content_feat = judges["conv"]["content"].run(canon[idx])
    class_pred, class_feat = judges["conv"]["class"].run(canon[idx])
    cells, by_content, by_class = {}, {}, {}
    for k, i in enumerate(idx):
        cls, con = int(cache.class_labels[i]), int(cache.content_labels[i])
        cells.setdefault((cls, con), []).append(k)
        by_content.setdefault(con, []).append(k)
        by_class.setdefault(cls, []).append(k)
    return {"content_pred": content_pred, "class_pred": class_pred, "content_feat": content_feat,
            "class_feat": class_feat, "cells": cells, "by_content": by_content, "by_class": by_class}


def real_spread(cache: Cache, canon: np.ndarray) -> dict:
    """Mean pairwise distance between real takes of one (class, content) cell, over every cell with 2+ clips."""
    cells = cells_of(cache, range(cache.n_clips))
    spreads = [mean_pairwise_distance(canon[m]) for m in cells.values() if len(m) >= 2]
    return {"real_spread": float(np.mean(spreads)) if spreads else None, "cells": len(spreads),
            "how": "mean MPJPE between takes of one (class, content) cell, every split, canonical frame"}


# ------------------------------------------------------------------------------------------------- main
def evaluate(cache_path, model_path, report_dir, *, split: str = "test", pairs: int | None = None, seed: int = 0,
             compare: dict | None = None, samples: int = 4, classifier_cfg: ClassifierConfig = ClassifierConfig(),
             smooth: float | None = None, transfer: str = "auto", strength: float = 1.0, au: str = "sample",
             guidance: float = 1.0, device: str = "cpu",
             log: Callable[[str], None] = lambda text: None,
             progress: Callable[[str, int, int], None] = lambda step, done, total: None) -> dict:
    """Run every measurement; write report.json, report.md and the PNGs to `report_dir`; return the report. `log`:
    each step's start; `progress(step, done, total)`: where the long ones are (the judges' epochs, the transfer's
    outputs), from 0 done, for a caller to show."""
    from dlord.models.evaluate import plots

    started = time.time()
    report_dir = Path(report_dir)
    cache = load_cache(cache_path)
    idx = cache.indices(split)
    train_idx = cache.indices("train")
    if len(idx) == 0:
        raise FormatError(cache_path, f"no clips in the '{split}' split (splits: {sorted(set(cache.split))})")
    if len(train_idx) == 0:
        raise FormatError(cache_path, "no train clips to train the judging classifiers on")
    every_pair = make_pairs(cache, idx, None, seed)
    if len(every_pair) == 0:
        raise FormatError(cache_path, f"no transfer pair in the '{split}' split: none of its {len(idx)} clips differs "
                                      "from another in class (and content); evaluate another --split")
    canon = canonical(cache.positions, cache.norm)
    model = ModelUnderTest.load(model_path, cache, smooth, device, transfer, strength, guidance)
    compared = {name: ModelUnderTest.load(path, cache, smooth, device, transfer, strength, guidance)
                for name, path in (compare or {}).items()}
    clash = set(compared) & {*METHODS, "real"}
    if clash:
        raise FormatError(None, f"--compare name {sorted(clash)[0]!r} is taken by a built-in method; choose another")
    report_dir.mkdir(parents=True, exist_ok=True)  # (after the checks: a refused run leaves no empty folder)
    report: dict = {"model": str(model_path), "cache": str(cache_path), "split": split, "seed": int(seed),
                    "smooth": model.smooth, "smooth_seconds": model.stylizer.sigma_seconds,
                    "transfer": model.stylizer.transfer,
                    "strength": model.stylizer.strength, "guidance": model.stylizer.guidance, "au": au,
                    "units": cache.units, "layout": cache.layout,
                    "class_names": list(cache.class_names), "content_names": list(cache.content_names)}

    log("encoding clips")
    codes = model.encode(canon)
    report["reconstruction"] = reconstruction(cache, idx, canon, model, codes)
    compare_codes = {name: other.encode(canon) for name, other in compared.items()}
    if compared:
        report["compare_models"] = {name: str(other.path) for name, other in compared.items()}
        report["compare_reconstruction"] = {name: reconstruction(cache, idx, canon, other, compare_codes[name])
                                            for name, other in compared.items()}

    log("disentanglement")
    report["disentanglement"], tables = disentanglement(cache, idx, train_idx, codes, seed, model)
    plots.plot_codes(codes.class_, cache.class_labels, cache.class_names, "class codes (by class)",
                          report_dir / "class_codes.png", seed)
    plots.plot_codes(codes.content, cache.content_labels, cache.content_names, "content codes (by content)",
                          report_dir / "content_codes.png", seed)

    log("judges on real train clips")
    parents, feet = body_hierarchy(cache.joint_names, cache.parents, cache.bones), foot_indices(cache.joint_names)
    judges, reused = get_judges(report_dir, canon[train_idx], cache.content_labels[train_idx],
                                cache.class_labels[train_idx], cache.content_names, cache.class_names, parents, feet,
                                classifier_cfg, lambda done, total: progress("judge epochs", done, total))
    real = real_reference(cache, idx, canon, judges)
    reference = np.union1d(train_idx, idx)  # the split alone often has one take per cell; train holds the others
    nearest = NearestJudge.fit(canon[reference], cache.class_labels[reference], cache.content_labels[reference],
                               reference, parents, feet)
    report["classifiers"] = {
        "content_real_acc": float((real["content_pred"] == cache.content_labels[idx]).mean()),
        "class_real_acc": float((real["class_pred"] == cache.class_labels[idx]).mean()),
        "chance_content": chance_level(cache.content_labels[idx]), "chance_class": chance_level(cache.class_labels[idx]),
        "reused": reused, "train_clips": int(len(train_idx)), "test_clips": int(len(idx)),
        "reference_clips": int(len(reference)), "proportions": PROPORTIONS,
        "augmented": classifier_cfg.proportions > 0 and classifier_cfg.bodies > 1,
        **real_panel(cache, idx, canon, judges, nearest, real, parents, feet, seed),
    }

    pair_list = make_pairs(cache, idx, pairs, seed)
    report["pairs"] = int(len(pair_list))
    report["pairs_total"] = int(len(every_pair))
    report["samples"] = int(samples)
    log(f"transfer on {len(pair_list)} pairs")
    scored, generated = {}, {}
    seconds = clip_seconds(cache)
    methods = [("dlord", model, codes)] + [(n, o, compare_codes[n]) for n, o in compared.items()]
    made, total = 0, len(methods) * draw_count(pair_list, samples, au) * len(pair_list)  # an output per pair and draw
    progress("transfer outputs", made, total)

    def tick(n: int) -> None:
        nonlocal made
        made += n
        progress("transfer outputs", made, total)

    for name, m, m_codes in methods:
        outputs, diversity = generate(m, m_codes, pair_list, samples, seed, canon, seconds, tick, au=au)
        scored[name] = transfer_scores(outputs, pair_list, cache, judges, real, diversity, nearest)
        scored[name]["au_draws"] = au_draws(scored[name], m, m_codes, pair_list, samples, seed, canon, seconds,
                                            cache, judges, real, au, tick)
        generated[name] = (outputs, m, m_codes)
    transfer = {"dlord": scored.pop("dlord"),  # then the copies, then the --compare models (the report's order)
                "copy_content": transfer_scores(canon[pair_list[:, 1]], pair_list, cache, judges, real, 0.0, nearest),
                "copy_style": transfer_scores(canon[pair_list[:, 0]], pair_list, cache, judges, real, 0.0, nearest),
                **scored}
    report["transfer"] = transfer
    report["quality"] = quality_scores(cache, idx, canon, pair_list, generated)
    report["diversity_reference"] = real_spread(cache, canon)
    report["diversity_how"] = (f"mean MPJPE ({cache.units}) between the {samples} AU samples of one pair, over the "
                               f"first {min(DIVERSITY_PAIRS, len(pair_list))} pairs; copies are deterministic (0)")
    report["csdf_how"] = ("mean cosine similarity of 256-d penultimate features (the conv judge's first member's) "
                          f"between the output and the real {split} clips of the target cell (class of A, content of "
                          "B); where that cell has no real clip, the content judge's features are compared with the "
                          "real clips of B's content and the class judge's with the real clips of A's class (counted "
                          "in csdf_fallback_pairs)")
    report["fid_how"] = (f"Frechet distance between the outputs' features and the real {split} clips' features, the "
                         f"mean over the conv judge's {len(judges['conv']['content'].nets)} members' feature spaces "
                         "(each member's in `fid_members`)")
    report["real_target_fid"] = real_target_fid(cache, train_idx, canon, pair_list, judges, real, seed, samples)

    figures = ["class_codes.png", "content_codes.png", "transfer.png"]
    plots.plot_transfer(transfer, report["classifiers"], report_dir / "transfer.png")
    if model.engine.class_is_identity:  # bone lengths and stride of the class body (models/retarget.py)
        log("retargeting")
        report["retargeting"], gait = retargeting(cache, split, canon, model, codes, compared, compare_codes,
                                                  judges, pairs, seed)
        if gait is not None:
            plots.plot_gait(*gait, report_dir / "gait.png")
            figures.append("gait.png")
    report["figures"] = figures
    report["seconds"] = round(time.time() - started, 1)
    write_report(report, tables, report_dir)
    return report


def retargeting(cache: Cache, split: str, canon: np.ndarray, model: ModelUnderTest, codes: Codes,
                compared: dict[str, ModelUnderTest], compare_codes: dict[str, Codes], judges: Judges,
                pairs: int | None, seed: int) -> tuple[dict, tuple]:
    """Bone lengths and stride of the class body (models/retarget.py) on pairs whose reference is held out, and
    the left-foot figure of one of them. Retargeting keeps B's own performance, so the outputs take B's AU code
    (`stylize --au content`); the sampled-AU row shows what a fresh variation costs."""
    from dlord.models.retarget import reference_clips, retarget_pairs, retarget_scores

    body_pairs = retarget_pairs(cache.class_labels, cache.content_labels, cache.split, takes=cache.takes,
                                style_split=split, limit=pairs, seed=seed)
    held_out = cache.indices(split)
    if not len(body_pairs):
        return retarget_scores({}, body_pairs, canon, cache.class_labels, cache.content_labels, cache.bones,
                               takes=cache.takes, pool=held_out), None
    a, b = body_pairs[:, 0], body_pairs[:, 1]
    parents = body_parents(model.engine)
    style_bodies = np.stack([body_lengths(canon[i], parents) for i in a])  # `--skeleton style`: A's measured body

    def au_of_b(m: ModelUnderTest, m_codes: Codes, transfer: str) -> tuple[np.ndarray, np.ndarray]:
        """One generator pass (B's AU code, `--transfer TRANSFER`), written on the read-out body and on the
        generator's own bones."""
        m = m.with_transfer(transfer)
        generated = m.smoothed(m_codes.class_[a], m_codes.content[b], m_codes.au[b],
                               sources=(canon[b], m_codes[b]),
                               seconds=m.output_seconds(m_codes, body_pairs, clip_seconds(cache)))
        return m.written(generated, m_codes.class_[a]), m.written(generated)

    def on_style_bodies(m: ModelUnderTest, clips: np.ndarray) -> np.ndarray:
        return np.stack([m.on_body(clip, body) for clip, body in zip(clips, style_bodies)])

    outputs = {}
    for transfer in ("decode", "residual"):
        read_out, own_bones = au_of_b(model, codes, transfer)
        outputs[f"dlord, AU of B, {transfer}"] = read_out
        if model.bundle.body and transfer == "decode":  # the generator's own bones, without the body read-out
            outputs["dlord, AU of B, decode, generator's bones"] = own_bones
        outputs[f"dlord, AU of B, {transfer}, --skeleton style"] = on_style_bodies(model, own_bones)
    if model.bundle.mode != "lord":  # LORD has no AU code
        outputs["dlord, AU sampled (as stylize --au sample)"] = generate(model, codes, body_pairs, 1, seed,
                                                                          canon, clip_seconds(cache))[0]
    # the method a user would otherwise use: B's motion on A's measured bones, the root stepping with the legs
    outputs["classical retargeting"] = on_style_bodies(model, canon[b])
    for name, other in compared.items():
        for transfer in ("decode", "residual"):
            outputs[f"{name}, AU of B, {transfer}"], other_own = au_of_b(other, compare_codes[name], transfer)
            if other.bundle.body and transfer == "decode":
                outputs[f"{name}, AU of B, decode, generator's bones"] = other_own
    scores = retarget_scores(outputs, body_pairs, canon, cache.class_labels, cache.content_labels, cache.bones,
                             takes=cache.takes, pool=held_out,
                             predict_content=lambda clips: judges["conv"]["content"].run(clips)[0])
    refs = reference_clips(body_pairs, cache.class_labels, cache.content_labels, cache.takes, pool=held_out)
    # the row `stylize` writes with this run's settings (evaluate's defaults: `stylize` with no flags)
    default = f"dlord, AU of B, {model.stylizer.transfer}" + (", --skeleton style" if model.stylizer.skeleton ==
                                                             "style" else "")
    scores["stylize_default"] = default
    return scores, gait_example(cache, body_pairs, refs, canon, outputs[default])


def reconstruction(cache: Cache, idx: np.ndarray, canon: np.ndarray, model: ModelUnderTest, codes: Codes) -> dict:
    """Encoders -> decoder on the split's clips, compared as written (every normalization step undone) with the
    clips as the model reads them (`ModelUnderTest.read`: a canonical-body model's on its training body)."""
    out = model.decode(codes.class_[idx], codes.content[idx], codes.au[idx])
    errors, var_out, var_real = [], [], []
    for k, i in enumerate(idx):
        real_src, out_src = to_source(cache, model.read(canon[i][None])[0], i), to_source(cache, out[k], i)
        errors.append(mpjpe(out_src, real_src))
        var_out.append(bone_variance(out_src, cache.bones))
        var_real.append(bone_variance(real_src, cache.bones))
    mean_real = float(np.mean(var_real))
    return {"mpjpe": float(np.mean(errors)), "bone_var_ratio": float(np.mean(var_out)) / mean_real if mean_real > 0
            else None, "bone_std_output": math.sqrt(float(np.mean(var_out))), "bone_std_real": math.sqrt(mean_real),
            "clips": int(len(idx)), "units": cache.units}


def encoder_recognition(model: ModelUnderTest, codes: Codes, cache: Cache, idx: np.ndarray) -> dict:
    """Fraction of the split's clips whose encoded class (content) code is nearest to their own label's stage-1
    table code; None where the model's labels are not the cache's (or LORD's per-clip content table)."""
    out = {}
    b = model.bundle
    for kind, names, labels, table in (("class", b.class_names, cache.class_labels, b.class_table),
                                       ("content", b.content_names, cache.content_labels, b.content_table)):
        key = f"{kind}_encoder_acc"
        cache_names = cache.class_names if kind == "class" else cache.content_names
        if list(names) != list(cache_names):
            out[key] = None
            continue
        table = table.cpu().numpy()
        nearest = ((codes.of(kind)[idx][:, None] - table[None]) ** 2).sum(-1).argmin(1)
        out[key] = float((nearest == labels[idx]).mean())
    return out


def disentanglement(cache: Cache, idx: np.ndarray, train_idx: np.ndarray, codes: Codes, seed: int,
                    model: ModelUnderTest) -> tuple[dict, dict]:
    cls, con = cache.class_labels, cache.content_labels
    class_table, class_ratio = centroid_table(codes.class_[idx], cls[idx], codes.class_[train_idx],
                                              cls[train_idx], len(cache.class_names))
    content_table, content_ratio = centroid_table(codes.content[idx], con[idx], codes.content[train_idx],
                                                  con[train_idx], len(cache.content_names))
    probes = {"leak_class_to_content": (codes.class_, con), "leak_content_to_class": (codes.content, cls),
              "class_to_class": (codes.class_, cls), "content_to_content": (codes.content, con)}
    result = {"class_ratio": class_ratio, "content_ratio": content_ratio, "probes": {},
              "chance_class": chance_level(cls), "chance_content": chance_level(con),
              "tables": "evaluated-split codes against train-split centroids"}
    for name, (x, y) in probes.items():
        result[name], _, result["probes"][name] = probe_accuracy(x, y, seed)
    result.update(encoder_recognition(model, codes, cache, idx))
    return result, {"class": class_table.tolist(), "content": content_table.tolist()}


def gait_example(cache: Cache, pairs: np.ndarray, refs: np.ndarray, canon: np.ndarray, outputs: np.ndarray):
    """(foot name, {label: left-foot trajectory [T, 3]}, units) of paper Fig. 10 for the first walking pair with
    a reference clip (refs: `dlord.models.retarget.reference_clips`), else the first pair with one; None without a
    left foot or pairs."""
    foot = next((cache.joint_names.index(n) for n in LEFT_FOOT if n in cache.joint_names), None)
    if foot is None or not len(pairs):
        return None
    walking = [p for p, (_, b) in enumerate(pairs) if "walk" in cache.content_names[cache.content_labels[b]].lower()]
    with_ref = [p for p in range(len(pairs)) if refs[p] >= 0]
    chosen = next((p for p in walking if refs[p] >= 0), with_ref[0] if with_ref else 0)
    b = pairs[chosen, 1]
    name = lambda i: " ".join(filter(None, (cache.class_names[cache.class_labels[i]], "/",
                                            cache.content_names[cache.content_labels[i]], cache.takes[i])))
    tracks = {f"content source ({name(b)})": canon[b, :, foot], "output": outputs[chosen, :, foot]}
    if refs[chosen] >= 0:
        tracks[f"real target ({name(refs[chosen])})"] = canon[refs[chosen], :, foot]
    return cache.joint_names[foot], tracks, cache.units
