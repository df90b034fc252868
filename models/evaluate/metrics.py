"""The numbers of `dlord evaluate`, measured with numpy: errors between clips, code centroid tables and leakage
probes, the judges' feature distances (cosine, FID), diversity and factor effects, bone rigidity and jitter,
durations."""
from __future__ import annotations

import warnings

import numpy as np

from dlord.formats.datasets.cache import Cache
from dlord.models.stylizer import mean_acceleration


def bone_variance(clip: np.ndarray, bones: np.ndarray) -> float:
    """Eq. 2 for one clip [T, J, 3]: temporal variance (1/(T-1)) of each bone length, mean over bones."""
    bones = np.asarray(bones).reshape(-1, 2)
    if len(bones) == 0 or len(clip) < 2:
        return 0.0
    lengths = np.linalg.norm(clip[:, bones[:, 1]] - clip[:, bones[:, 0]], axis=-1)
    return float(lengths.var(axis=0, ddof=1).mean())


def mpjpe(a: np.ndarray, b: np.ndarray) -> float:
    """Mean per-joint position error between clips of equal shape [..., J, 3]."""
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1).mean())


def centroid_table(codes: np.ndarray, labels: np.ndarray, ref_codes: np.ndarray, ref_labels: np.ndarray,
                   n_labels: int) -> tuple[np.ndarray, float | None]:
    """[L, L] mean distance from the codes of label r (rows) to the reference centroid of label c (columns),
    NaN where a label has no code or no reference; and the mean over rows of own / mean-other distance."""
    table = np.full((n_labels, n_labels), np.nan)
    centroids = {c: ref_codes[ref_labels == c].mean(0) for c in range(n_labels) if (ref_labels == c).any()}
    for r in range(n_labels):
        rows = codes[labels == r]
        if len(rows) == 0:
            continue
        for c, centre in centroids.items():
            table[r, c] = float(np.linalg.norm(rows - centre, axis=1).mean())
    ratios = []
    for r in range(n_labels):
        own, others = table[r, r], np.delete(table[r], r)
        others = others[np.isfinite(others)]
        if np.isfinite(own) and len(others) and others.mean() > 0:
            ratios.append(own / others.mean())
    return table, float(np.mean(ratios)) if ratios else None


def chance_level(labels: np.ndarray) -> float:
    """Accuracy of always answering the most frequent label."""
    _, counts = np.unique(labels, return_counts=True)
    return float(counts.max() / counts.sum())


NOT_MEASURED = "not measured"  # a probe's figure where the clips cannot fit it (None in report.json)


def probe_accuracy(codes: np.ndarray, labels: np.ndarray, seed: int = 0) -> tuple[float | None, float, str]:
    """Cross-validated accuracy of a shrinkage LDA predicting `labels` from `codes`, the chance level, and how
    (or why not: None). Labels with a single clip are left out (a fold cannot hold them out and test them); a probe
    whose training folds hold no more clips than labels (two clips a label: one each) is not measured, LDA cannot
    fit it."""
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.model_selection import StratifiedKFold, cross_val_score

    values, counts = np.unique(labels, return_counts=True)
    keep = np.isin(labels, values[counts >= 2])
    x, y = codes[keep], labels[keep]
    n_labels = len(np.unique(y))
    if n_labels < 2:
        return None, chance_level(labels) if len(labels) else 0.0, f"{NOT_MEASURED}: fewer than 2 labels with 2+ clips"
    folds = int(min(5, np.unique(y, return_counts=True)[1].min()))
    cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    fewest = min(len(train) for train, _ in cv.split(x, y))
    if fewest <= n_labels:
        return None, chance_level(y), (f"{NOT_MEASURED}: {folds}-fold stratified CV trains on {fewest} clips for "
                                       f"{n_labels} labels; LDA needs more clips than labels")
    lda = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto")
    with warnings.catch_warnings():  # (a label with one clip in a training fold: sklearn's "Only one sample
        warnings.simplefilter("ignore", UserWarning)  # available" per fold, the figure still its own)
        scores = cross_val_score(lda, x, y, cv=cv)
    return float(scores.mean()), chance_level(y), f"shrinkage LDA, {folds}-fold stratified CV, {len(y)} clips"


def cosine_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[len(a), len(b)] cosine similarities."""
    an = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    bn = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return an @ bn.T


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float | None:
    """FID between Gaussian fits of two feature sets; tr sqrt(S1 S2) from the eigenvalues of S1^1/2 S2 S1^1/2,
    which stays real and finite when the covariances are singular (fewer clips than feature dimensions)."""
    if len(a) < 2 or len(b) < 2:
        return None
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    s1, s2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    w, v = np.linalg.eigh(s1)
    root = (v * np.sqrt(np.clip(w, 0, None))) @ v.T
    m = root @ s2 @ root
    cross = np.sqrt(np.clip(np.linalg.eigvalsh((m + m.T) / 2), 0, None)).sum()
    return float(((a.mean(0) - b.mean(0)) ** 2).sum() + np.trace(s1) + np.trace(s2) - 2 * cross)


def member_frechet(a: np.ndarray, b: np.ndarray) -> dict:
    """FID in each judge member's feature space (`Judge.run`'s [M, N, F] against [M, N', F]) and their mean, the
    headline: one feature net's FID moves with its seed (the built-in model's outputs on Bandai-Namco's test pairs
    score 59, 45 and 36 in three members' spaces), so a single space would rank models by its own seed."""
    members = [frechet_distance(x, y) for x, y in zip(a, b)]
    return {"fid": None if None in members else float(np.mean(members)), "members": members}


def mean_pairwise_distance(clips: np.ndarray) -> float | None:
    """Mean MPJPE over all unordered pairs of clips [K, T, J, 3]."""
    if len(clips) < 2:
        return None
    return float(np.mean([mpjpe(clips[i], clips[j]) for i in range(len(clips)) for j in range(i + 1, len(clips))]))


RIGID_CV = 0.01  # a bone whose length varies by under 1 % of its mean counts as rigid


def bone_cv(clips: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """[B] std over time / mean over time of each bone's length, averaged over clips [N, T, J, 3]: a ratio, so
    long and short bones weigh alike. A bone of length 0 throughout counts as rigid (0)."""
    bones = np.asarray(bones).reshape(-1, 2)
    lengths = np.linalg.norm(clips[:, :, bones[:, 1]] - clips[:, :, bones[:, 0]], axis=-1).astype(np.float64)
    return (lengths.std(axis=1) / np.maximum(lengths.mean(axis=1), 1e-12)).mean(axis=0)


def motion_quality(clips: np.ndarray, bones: np.ndarray, real_accel: float | None = None) -> dict:
    """Bone rigidity and jitter of clips [N, T, J, 3]; accel_ratio is against the real clips' `real_accel`."""
    cv = bone_cv(clips, bones) if len(clips) and len(np.asarray(bones).reshape(-1, 2)) else np.zeros(0)
    accel = mean_acceleration(clips)
    return {"bone_cv_mean": float(cv.mean()) if len(cv) else None,
            "bone_cv_max": float(cv.max()) if len(cv) else None,
            "bones_rigid_frac": float((cv < RIGID_CV).mean()) if len(cv) else None,
            "accel": accel, "accel_ratio": accel / real_accel if accel is not None and real_accel else None}


def clip_seconds(cache: Cache) -> np.ndarray:
    """[N] each clip's real duration: the cache resamples clips to T frames, n_frames and fps keep the original."""
    return (np.asarray(cache.n_frames, np.float64) - 1) / np.asarray(cache.fps, np.float64)


def output_seconds(engine, class_codes: np.ndarray, content_codes: np.ndarray, own_class_codes: np.ndarray,
                   content_seconds: np.ndarray, duration: str = "predicted") -> tuple[np.ndarray, str]:
    """[P] output durations and where they come from, as `dlord stylize --duration DURATION` writes them: the
    engine's `output_seconds` (the duration model, given the content clips' own class codes and lengths) where it
    has one and it answers, else (or for "content") the content clip's."""
    predict = getattr(engine, "output_seconds", None) if duration == "predicted" else None
    predicted = predict(class_codes, content_codes, own_class_codes, content_seconds) if predict is not None else None
    if predicted is None:
        return np.asarray(content_seconds, np.float64), "content clip"
    return np.asarray(predicted, np.float64), "duration model"


def duration_targets(pairs: np.ndarray, cache: Cache, idx: np.ndarray) -> np.ndarray:
    """[P] mean real duration of the split's clips in the target cell (class of A, content of B); of every split clip
    of A's class where that cell has none."""
    seconds, cls, con = clip_seconds(cache)[idx], cache.class_labels[idx], cache.content_labels[idx]

    def cell_mean(c: int, e: int) -> float:
        cell = (cls == c) & (con == e)
        return float(seconds[cell if cell.any() else cls == c].mean())

    keys = [(int(cache.class_labels[a]), int(cache.content_labels[b])) for a, b in pairs]
    means = {k: cell_mean(*k) for k in set(keys)}
    return np.array([means[k] for k in keys], np.float64)


def duration_scores(output_s: np.ndarray, target_s: np.ndarray, style_labels: np.ndarray,
                    class_names: list[str]) -> dict:
    """Per style (class of A): mean output vs mean target duration over its pairs; and the mean relative error."""
    per_style = {class_names[c]: {"output_s": float(output_s[style_labels == c].mean()),
                                  "real_s": float(target_s[style_labels == c].mean())}
                 for c in np.unique(style_labels)}
    error = float(np.mean(np.abs(output_s - target_s) / target_s)) if len(target_s) else None
    return {"duration": per_style, "duration_rel_error": error}


def factor_effects(outputs: np.ndarray, pairs: np.ndarray, limit: int = 12) -> dict:
    """How far outputs move with each input: class_effect = mean distance between outputs that share the content
    clip B but have different style clips A; content_effect = the same with A shared and B varying (at most
    `limit` outputs per group). A method that ignores A has class_effect 0."""
    def effect(shared: int) -> float | None:
        groups = {}
        for p, key in enumerate(pairs[:, shared]):
            groups.setdefault(int(key), []).append(p)
        spreads = [mean_pairwise_distance(outputs[m[:limit]]) for m in groups.values() if len(m) >= 2]
        return float(np.mean(spreads)) if spreads else None

    return {"class_effect": effect(1), "content_effect": effect(0)}
