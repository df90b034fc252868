"""Retargeting (paper §IV, MHAD / RRIS): the class is a body, so `stylize --style A --content B` must move with A's
bone lengths and A's gait length. Metrics, their report section, and the T-pose class input of
the LORD baseline. (The left-foot figure, paper Fig. 10, is evaluate's gait.png: models/evaluate/plots.plot_gait.)

Every metric takes clips [N, T, J, 3] in ONE linear space shared by outputs and real clips (canonical source units
or the cache's normalized units: the errors are ratios, so a common scale and offset cancel), Z up. numpy only.

- bone-length error: per bone, |median length in the output - median length in the class body's real clip| /
  the real one, averaged over bones (bones shorter than 1 % of the body's mean bone are skipped: markers that
  coincide, e.g. CMU Hips / LHipJoint).
- stride: root travel in the ground plane from the first to the last frame of a clip. Outputs keep the content
  clip's timing (T frames, the same number of gait cycles), so travel per clip compares like travel per gait
  cycle. Counted only where the reference travels at least `min_travel` of the body's standing height
  (walk, run, jump; punches and kicks stay in place and would divide by ~0).
- body / stride transfer: `transfer_slope`, 1 = the class body's proportions (or travel), 0 = the content's.
- the reference: the class body's real clip of the content clip's task, the same take (trial) when it exists,
  else the first such clip.
- MPJPE vs the reference: mean joint distance to it, frame for frame (clips share T frames, their frame-0 root at
  the origin facing +x); where the reference is A's own take of B's trial, it is the ground truth.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from dlord.formats.body.geometry import body_hierarchy, median_bone_lengths, topological_order
from dlord.formats.body.joints import bare_name, side_sign

# T-pose direction of a joint from its parent, by name (canonical frame: +x forward, +y left, +z up); `s` is the
# side (+1 left, -1 right). First match wins, so "upleg" precedes "leg" and "thumb" precedes "hand".
_DIRECTIONS = (
    ("hipjoint", lambda s: (0.0, s, 0.0)),
    ("upleg", lambda s: (0.0, 0.5 * s, -0.866)),          # hip to thigh top: down and out
    ("toe", lambda s: (1.0, 0.0, 0.0)),                   # feet point forward
    ("leg", lambda s: (0.0, 0.0, -1.0)), ("knee", lambda s: (0.0, 0.0, -1.0)),
    ("foot", lambda s: (0.0, 0.0, -1.0)), ("ankle", lambda s: (0.0, 0.0, -1.0)),
    ("thumb", lambda s: (0.707, 0.707 * s, 0.0)),
    ("shoulder", lambda s: (0.0, s, 0.0)), ("arm", lambda s: (0.0, s, 0.0)), ("elbow", lambda s: (0.0, s, 0.0)),
    ("hand", lambda s: (0.0, s, 0.0)), ("wrist", lambda s: (0.0, s, 0.0)), ("finger", lambda s: (0.0, s, 0.0)),
    ("spine", lambda s: (0.0, 0.0, 1.0)), ("back", lambda s: (0.0, 0.0, 1.0)), ("chest", lambda s: (0.0, 0.0, 1.0)),
    ("neck", lambda s: (0.0, 0.0, 1.0)), ("head", lambda s: (0.0, 0.0, 1.0)),
)


def bone_length_error(outputs: np.ndarray, references: np.ndarray, bones: np.ndarray,
                      min_fraction: float = 0.01) -> np.ndarray:
    """Mean relative bone-length error of each output against its reference clip's body, [N]."""
    out, ref = median_bone_lengths(outputs, bones), median_bone_lengths(references, bones)
    keep = ref > min_fraction * ref.mean(axis=1, keepdims=True)
    rel = np.abs(out - ref) / np.where(keep, ref, 1.0)
    return (rel * keep).sum(axis=1) / np.maximum(keep.sum(axis=1), 1)


def root_travel(clips: np.ndarray, root: int = 0) -> np.ndarray:
    """Ground-plane distance the root moves from the first to the last frame, [N]."""
    x = np.asarray(clips, np.float64)
    x = x[None] if x.ndim == 3 else x
    return np.linalg.norm(x[:, -1, root, :2] - x[:, 0, root, :2], axis=-1)


def standing_height(clips: np.ndarray) -> np.ndarray:
    """Vertical extent of the first frame, [N] (the scale `min_travel` is measured in)."""
    x = np.asarray(clips, np.float64)
    x = x[None] if x.ndim == 3 else x
    return x[:, 0, :, 2].max(axis=1) - x[:, 0, :, 2].min(axis=1)


def reference_clips(pairs: np.ndarray, class_labels, content_labels, takes: Sequence[str] | None = None,
                    pool: np.ndarray | None = None) -> np.ndarray:
    """For each (style clip a, content clip b): the index of the real clip of a's class doing b's content, or -1
    when the class body has no clip of that content. It is the clip of b's take when one exists; else the first
    clip of the cell in `pool` (default: every clip)."""
    class_labels, content_labels = np.asarray(class_labels), np.asarray(content_labels)
    first, same_take = {}, {}
    for i in (np.arange(len(class_labels)) if pool is None else np.asarray(pool))[::-1]:  # the first one wins
        first[(int(class_labels[i]), int(content_labels[i]))] = int(i)
    if takes is not None:
        for i in range(len(class_labels) - 1, -1, -1):
            same_take[(int(class_labels[i]), int(content_labels[i]), str(takes[i]))] = i
    refs = np.full(len(pairs), -1, np.int64)
    for p, (a, b) in enumerate(np.asarray(pairs, np.int64).reshape(-1, 2)):
        cell = (int(class_labels[a]), int(content_labels[b]))
        take = same_take.get(cell + (str(takes[b]),)) if takes is not None else None
        refs[p] = take if take is not None else first.get(cell, -1)
    return refs


def retarget_pairs(class_labels, content_labels, split: Sequence[str], *, takes: Sequence[str] | None = None,
                   style_split: str = "test", limit: int | None = None, seed: int = 0) -> np.ndarray:
    """(style clip a, content clip b) pairs [P, 2] across bodies whose reference, the real clip of a's body doing
    b's content and take (`reference_clips`), is in `style_split` too: the model never saw that body perform
    that motion. a is from `style_split`; b is any clip of another class, in any split (for a left-out body, or
    trials held out per body, the content clip is usually a training clip of its own body). `limit` draws that
    many pairs (seeded)."""
    class_labels, split = np.asarray(class_labels), np.asarray(split)
    styles = np.nonzero(split == style_split)[0]
    candidates = np.array([(a, b) for a in styles for b in range(len(class_labels))
                           if class_labels[a] != class_labels[b]], np.int64).reshape(-1, 2)
    refs = reference_clips(candidates, class_labels, content_labels, takes, pool=styles)
    pairs = candidates[np.isin(refs, styles)]  # -1 (no reference) is never a clip index
    if limit is not None and len(pairs) > limit:
        pairs = pairs[np.sort(np.random.default_rng(seed).choice(len(pairs), limit, replace=False))]
    return pairs


def transfer_slope(outputs: np.ndarray, targets: np.ndarray, sources: np.ndarray) -> float | None:
    """How far outputs moved from the source body to the target body, in log ratios over all pairs and bones
    ([P, B] lengths): the least-squares slope of log(out / source) on log(target / source). 1 = the target's
    proportions, 0 = the source's (copy-content); noise does not bias it, unlike the mean error."""
    valid = (outputs > 0) & (targets > 0) & (sources > 0)
    if not valid.any():
        return None
    want = np.log(targets[valid] / sources[valid])
    got = np.log(outputs[valid] / sources[valid])
    denominator = float((want * want).sum())
    return float((want * got).sum() / denominator) if denominator > 0 else None


def retarget_scores(outputs: dict[str, np.ndarray], pairs: np.ndarray, clips: np.ndarray, class_labels,
                    content_labels, bones: np.ndarray, *, takes: Sequence[str] | None = None, root: int = 0,
                    min_travel: float = 0.25, predict_content: Callable[[np.ndarray], np.ndarray] | None = None,
                    pool: np.ndarray | None = None) -> dict:
    """Retargeting numbers for each method's outputs (name -> [P, T, J, 3]) of pairs [P, 2] (style clip a,
    content clip b) of `clips`, and the same numbers for copy-content (the content clip B itself as the output);
    `result["methods"]` lists them in that order. The reference is `reference_clips(..., pool)`.

    `predict_content` (clips -> content label ids) gives content accuracy of outputs, of copy-content and of the
    real reference clips. Pairs whose class body has no real clip of the content are left out (counted)."""
    pairs = np.asarray(pairs, np.int64)
    class_labels = np.asarray(class_labels)
    refs = reference_clips(pairs, class_labels, content_labels, takes, pool)
    have = refs >= 0
    result = {"pairs": int(len(pairs)), "pairs_with_reference": int(have.sum()),
              "cross_body_pairs": int((class_labels[pairs[:, 0]] != class_labels[pairs[:, 1]]).sum()),
              "min_travel_of_height": float(min_travel)}
    if not have.any():
        return result
    ref = clips[refs[have]]
    candidates = {**{name: np.asarray(out)[have] for name, out in outputs.items()},
                  "copy_content": clips[pairs[have, 1]]}
    result["methods"] = list(candidates)
    ref_travel = root_travel(ref, root)
    moving = ref_travel >= min_travel * standing_height(ref)
    result["stride_pairs"] = int(moving.sum())
    content_truth = np.asarray(content_labels)[pairs[have, 1]]
    ref_body, source_body = median_bone_lengths(ref, bones), median_bone_lengths(candidates["copy_content"], bones)
    source_travel = root_travel(candidates["copy_content"], root)
    for name, clip_set in candidates.items():
        bone = bone_length_error(clip_set, ref, bones)
        travel = root_travel(clip_set, root)
        stride = np.abs(travel - ref_travel) / np.maximum(ref_travel, 1e-12)
        scores = {"bone_length_error": float(bone.mean()), "bone_length_error_max": float(bone.max()),
                  "mpjpe": float(np.linalg.norm(np.asarray(clip_set, np.float64) - ref, axis=-1).mean()),
                  "stride_error": float(stride[moving].mean()) if moving.any() else None,
                  "stride_ratio": float((travel[moving] / ref_travel[moving]).mean()) if moving.any() else None,
                  "body_transfer": transfer_slope(median_bone_lengths(clip_set, bones), ref_body, source_body),
                  "stride_transfer": transfer_slope(travel[moving, None], ref_travel[moving, None],
                                                    source_travel[moving, None])
                  if moving.any() else None}
        if predict_content is not None:
            scores["content_acc"] = float((np.asarray(predict_content(clip_set)) == content_truth).mean())
        result[name] = scores
    if predict_content is not None:
        result["real_content_acc"] = float((np.asarray(predict_content(ref)) == content_truth).mean())
    return result


# -------------------------------------------------------------------------------------------------- report
def report_lines(scores: dict, units: str = "") -> list[str]:
    """The retargeting section of `dlord evaluate`'s report.md (markdown lines) from `retarget_scores`."""
    def pct(value):
        return "-" if value is None else f"{100 * value:.1f} %"

    lines = ["## Retargeting (class = body)", "",
             f"{scores['pairs']} (style body A, content clip B) pairs across bodies, {scores['pairs_with_reference']} "
             f"with a real clip of A doing B's task (the reference: same trial when there is one, held out of "
             f"training); stride on the "
             f"{scores.get('stride_pairs', 0)} pairs whose reference root travels at least "
             f"{scores['min_travel_of_height']:g} x its standing height.", ""]
    if "methods" not in scores:
        return lines + ["No pair has a reference clip.", ""]
    def num(value):
        return "-" if value is None else f"{value:.3f}"

    header = ["method", "bone-length error", "max", "body transfer", "stride error", "stride ratio out/ref",
              "stride transfer", f"MPJPE vs reference{f' ({units})' if units else ''}", "content acc"]
    rows = []
    for name in scores["methods"]:
        s = scores[name]
        label = f"**{name}** (`stylize`, no flags)" if name == scores.get("stylize_default") else name
        rows.append([label, pct(s["bone_length_error"]), pct(s["bone_length_error_max"]), num(s["body_transfer"]),
                     pct(s["stride_error"]), num(s["stride_ratio"]), num(s["stride_transfer"]),
                     f"{s['mpjpe']:.4g}" if "mpjpe" in s else "-", pct(s.get("content_acc"))])
    rows.append(["real reference clips", "0", "0", "1", "0", "1", "1", "0", pct(scores.get("real_content_acc"))])
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines + ["", "- bone-length error: per bone |median length - reference body's| / reference, mean over "
                        "bones (models/retarget.py); stride: root travel over the clip (the content's timing, so "
                        "per gait cycle alike); transfer: 1 = the class body's proportions / travel, 0 = the "
                        "content clip's.",
                    "- rows: 'AU of B' = `stylize --au content` (B's own performance), 'AU sampled' = a new "
                    "variation (`--au sample`), 'decode' / 'residual' = `--transfer` (the generator's output, or B "
                    "plus what A's class changes), 'generator's bones' = without the body read-out, '--skeleton "
                    "style' = on the style clip's measured bones; all as written (smoothed, root stepping with "
                    "the legs). 'classical retargeting' = B's motion on A's measured bones, the root stepping "
                    "with the legs (no model).", ""]


def tpose_direction(name: str) -> np.ndarray | None:
    """Unit direction of joint `name` from its parent in the canonical T-pose (legs down, arms out sideways,
    spine up, toes forward), or None when the name says nothing."""
    low = bare_name(name).lower()
    for key, direction in _DIRECTIONS:
        if key in low:
            v = np.asarray(direction(side_sign(name)), np.float64)
            return v / np.linalg.norm(v)
    return None


def rest_pose(clip: np.ndarray, joint_names: Sequence[str], hierarchy: np.ndarray) -> np.ndarray:
    """The T-pose [J, 3] of the body performing `clip` [T, J, 3] (canonical frame: Z up, facing +x): every
    joint at its parent + the time-median parent distance along `tpose_direction` (a joint whose name says
    nothing keeps its first-frame direction), the root where the clip's root is at frame 0."""
    clip = np.asarray(clip, np.float64)
    pose = np.zeros(clip.shape[1:])
    order = topological_order(hierarchy)
    for j in order:
        p = hierarchy[j]
        if p < 0:
            pose[j] = clip[0, j]
            continue
        length = float(np.median(np.linalg.norm(clip[:, j] - clip[:, p], axis=-1)))
        direction = tpose_direction(joint_names[j])
        if direction is None:
            offset = clip[0, j] - clip[0, p]
            direction = offset / max(np.linalg.norm(offset), 1e-12)
        pose[j] = pose[p] + length * direction
    return pose


def tpose_clips(normalized: np.ndarray, joint_names: Sequence[str], parents, bones, norm: dict) -> np.ndarray:
    """The LORD baseline's class input: for each normalized clip [N, T, J, 3], a static clip of its body's T-pose
    (every frame the same rest pose), in the same normalization."""
    from dlord.formats.body.normalize import SCALINGS, NormStats

    stats = NormStats.from_dict(norm)
    scaling = SCALINGS[stats.method]
    hierarchy = body_hierarchy(joint_names, parents, bones)
    x = np.asarray(normalized)
    out = np.empty(x.shape, np.float32)
    for n in range(len(x)):
        pose = rest_pose(scaling.invert(x[n], stats), joint_names, hierarchy)
        out[n] = scaling.apply(np.broadcast_to(pose, x.shape[1:]), stats)
    return out
