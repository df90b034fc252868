"""report.md and report.json of `dlord evaluate`: the Table II-style headline, motion quality, reconstruction,
disentanglement and (for identity layouts) retargeting sections, from the report dict `protocol.evaluate` builds."""
from __future__ import annotations

import json
import math
from pathlib import Path

from dlord.formats.atomic import atomic_path
from dlord.models.evaluate.metrics import NOT_MEASURED, RIGID_CV

METHODS = ("dlord", "copy_content", "copy_style")  # then every --compare model, under its name

HEADLINE = (("content_acc", "content acc"), ("class_acc", "class acc"), ("joint_acc", "both"),
            ("content_csdf", "content CSDF"), ("class_csdf", "class CSDF"), ("content_fid", "content FID"),
            ("class_fid", "class FID"), ("diversity", "diversity"))


def _fmt(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}" if abs(value) < 1000 else f"{value:.4g}"
    return str(value)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"] + \
        ["| " + " | ".join(r) + " |" for r in rows]


def real_target_line(fid: dict) -> str:
    """The FID yardstick of real motion: a real train take of each pair's target cell (`real_target_fid`)."""
    if fid["content_fid"] is None:
        return "No train take of the target cells to measure a real take's FID on."
    drawn = fid.get("draws", {"draws": 1})
    ranges = "" if drawn["draws"] < 2 else (
        f" ({drawn['draws']} draws of takes: content {_fmt(drawn['content_fid']['min'])}-"
        f"{_fmt(drawn['content_fid']['max'])}, class {_fmt(drawn['class_fid']['min'])}-"
        f"{_fmt(drawn['class_fid']['max'])})")
    return (f"A real take of the target cell (from the train split, {fid['pairs']} pairs): content FID "
            f"{_fmt(fid['content_fid'])}, class FID {_fmt(fid['class_fid'])}{ranges} — the copies compare the "
            "evaluated clips with themselves.")


def member_line(report: dict) -> str:
    """Content FID in each judge member's feature space, per method and for the real take (the headline's mean)."""
    rows = {m: v["fid_members"]["content"] for m, v in report["transfer"].items() if "fid_members" in v}
    if "fid_members" in report["real_target_fid"]:
        rows["real take of the cell"] = report["real_target_fid"]["fid_members"]["content"]
    if not rows:
        return ""
    return ("- Content FID in each member's feature space: "
            + "; ".join(f"{m} " + " / ".join(_fmt(f, 1) for f in fids) for m, fids in rows.items()) + ".")


def headline(report: dict) -> list[str]:
    """The Table II-style rows (markdown), with the judges' accuracy on real clips first."""
    c = report["classifiers"]
    rows = [["real test clips", _fmt(c["content_real_acc"]), _fmt(c["class_real_acc"])] + ["-"] * 6]
    for method, scores in report["transfer"].items():
        rows.append([method] + [_fmt(scores[k]) for k, _ in HEADLINE])
    rows.append(["chance", _fmt(c["chance_content"]), _fmt(c["chance_class"])] + ["-"] * 6)
    return _table(["method"] + [label for _, label in HEADLINE], rows)


def draw_lines(report: dict) -> list[str]:
    """The headline figures of each generated method over its K AU draws: mean [min, max] (`protocol.au_draws`)."""
    drawn = {m: v["au_draws"] for m, v in report["transfer"].items() if "au_draws" in v}
    if not drawn or max(d["draws"] for d in drawn.values()) < 2:
        return []
    keys = [(k, label) for k, label in HEADLINE if k in next(iter(drawn.values()))]
    cell = lambda f: f"{_fmt(f['mean'])} [{_fmt(f['min'])}, {_fmt(f['max'])}]"
    return ["", "### Over the AU draws", "", f"Each pair decoded with each of its {report['samples']} AU samples, every "
            "draw scored on every pair by the 1D-conv judges: mean [min, max] over the draws (the table above is draw "
            "0). A difference between models smaller than these ranges is the AU draw's, not the model's.", ""] + \
        _table(["method", "draws"] + [label for _, label in keys],
               [[m, str(d["draws"])] + [cell(d[k]) for k, _ in keys] for m, d in drawn.items()])


JUDGES = (("conv", "1D-conv"), ("stats", "stats MLP"), ("nearest", "nearest real"), ("agreed", "all agree"))


def judge_lines(report: dict) -> list[str]:
    """One table of every judge (content / class / both per judge, and where all agree) on the real clips, the
    real clips on other proportions and every method; then how often each pair of judges agrees."""
    c, split = report["classifiers"], report["split"]

    def row(label: str, scores: dict) -> list[str]:
        cells = [label]
        for name, _ in JUDGES:
            s = scores["agreed"] if name == "agreed" else scores["judges"].get(name, {})
            cells += [_fmt(s.get(k)) for k in ("content_acc", "class_acc", "joint_acc")]
        return cells

    header = ["clips"] + [f"{label} {k}" for _, label in JUDGES for k in ("content", "class", "both")]
    rows = [row(f"real {split} clips", c["real"]), row(f"real {split} clips, re-proportioned", c["reproportioned"])]
    rows += [row(method, scores) for method, scores in report["transfer"].items()]
    pairs = list(next(iter(report["transfer"].values()))["agreement"]["class"])
    agree = [[method] + [_fmt(scores["agreement"][task].get(p)) for task in ("class", "content") for p in pairs]
             for method, scores in report["transfer"].items()]
    return ["## Every judge", ""] + _table(header, rows) + [
        "", f"- 1D-conv: the judges above; stats MLP: an MLP on per-clip pose / speed statistics; both trained on the "
        f"real train clips{' put on random proportions' if c['augmented'] else ''} (bone lengths and height within "
        f"±{c['proportions']:.0%}). Nearest real: the class of the nearest of the {c['reference_clips']} real "
        "(train + evaluated split) clips of B's content, the content of the nearest real clip, with every clip put on "
        "one body; real clips leave-one-out.",
        f"- Re-proportioned: the real {split} clips on random bodies (bone lengths and height within "
        f"±{c['proportions']:.0%}, seed {report['seed']}). All agree: a clip counts only where every judge says so.",
        "", "### Agreement between judges (fraction of pairs with the same verdict)", ""] + _table(
        ["method"] + [f"{task} {p}" for task in ("class", "content") for p in pairs], agree) + [""]


def quality_lines(report: dict) -> list[str]:
    """Bone rigidity, jitter and duration per method next to the real clips, and the durations per style."""
    q, split = report["quality"], report["split"]
    rows = [[f"real {split} clips" if m == "real" else m, _fmt(v["bone_cv_mean"], 4), _fmt(v["bone_cv_max"], 4),
             _fmt(v["bones_rigid_frac"]), _fmt(v["accel_ratio"]), _fmt(v.get("duration_rel_error"))]
            for m, v in q.items()]
    lines = ["## Motion quality", ""] + _table(
        ["", "bone std/mean (mean)", "bone std/mean (max)", f"rigid bones (< {RIGID_CV:.0%})", "accel ratio (out/real)",
         "duration rel. error"], rows)
    shown = ["dlord", "copy_content"] + [m for m in q if m not in (*METHODS, "real")]
    lines += ["", "### Duration per style (seconds)", ""] + _table(
        ["style", "real s"] + [f"{m} s" for m in shown],
        [[style, _fmt(v["real_s"], 2)] + [_fmt(q[m]["duration"][style]["output_s"], 2) for m in shown]
         for style, v in q["dlord"]["duration"].items()])
    return lines + [
        "", "- Bone std/mean: per bone, std / mean of its length over a clip's frames, averaged over clips; the goal is "
        f"under {RIGID_CV:.0%} for every bone.",
        f"- Accel ratio: mean |x[t+1] - 2 x[t] + x[t-1]| per joint over the model's frames, outputs / real {split} "
        f"clips ({_fmt(q['real']['accel'], 4)} {report['units']} per frame squared); the goal is at most 1.5.",
        f"- Duration: dlord's from {q['dlord']['duration_from']}; real = mean duration of the {split} clips of the "
        "target cell (class of A, content of B), of A's class where the cell has none; error = mean "
        "|output - real| / real over pairs.", ""]


def write_report(report: dict, tables: dict, folder: Path) -> None:
    r, d, c = report["reconstruction"], report["disentanglement"], report["classifiers"]
    lines = [f"# dlord evaluate: {Path(report['model']).name} on {Path(report['cache']).name} ({report['split']})", "",
             f"{report['pairs']} of {report['pairs_total']} (style A, content B) pairs with different classes, "
             f"seed {report['seed']}, {report['samples']} AU samples per pair for diversity, the outputs' AU code: "
             f"{report['au']}. Units: {report['units']}.",
             "", "## Transfer (paper Table II)", ""] + headline(report) + draw_lines(report) + [
        "", f"- CSDF: {report['csdf_how']}.", f"- FID: {report['fid_how']}. {real_target_line(report['real_target_fid'])}",
        *filter(None, [member_line(report)]),
        f"- Diversity: {report['diversity_how']}. Real-clip spread: "
        f"{_fmt(report['diversity_reference']['real_spread'])} over {report['diversity_reference']['cells']} cells "
        f"with several takes.",
        "- Effects (" + ", ".join(f"{m}: class {_fmt(v['class_effect'])} / content {_fmt(v['content_effect'])}"
                                  for m, v in report["transfer"].items())
        + f"): mean distance ({report['units']}) between outputs that share B (class effect) or A (content effect).",
        f"- Judges: 1D-conv classifiers trained on {c['train_clips']} real train clips "
        f"({'reused from classifiers.pt' if c['reused'] else 'trained in this run'}); 'both' = content AND class "
        "recognised.", ""] + judge_lines(report) + quality_lines(report) + ["## Reconstruction (stage-2 encoders -> decoder)", ""]
    recon = [["model", _fmt(r["mpjpe"]), _fmt(r["bone_var_ratio"]), _fmt(r["bone_std_output"]), _fmt(r["bone_std_real"])]]
    for name, q in report.get("compare_reconstruction", {}).items():
        recon.append([name, _fmt(q["mpjpe"]), _fmt(q["bone_var_ratio"]), _fmt(q["bone_std_output"]),
                      _fmt(q["bone_std_real"])])
    lines += _table(["", f"MPJPE ({r['units']})", "bone var ratio (out/real)", "bone std out", "bone std real"], recon)
    lines += ["", "## Disentanglement (encoder codes)", "",
              f"Centroid ratio (own / other centroid distance, lower = better): class {_fmt(d['class_ratio'])}, "
              f"content {_fmt(d['content_ratio'])} ({d['tables']}).", ""]
    probe = lambda name: NOT_MEASURED if d[name] is None else _fmt(d[name])
    lines += _table(["probe", "accuracy", "chance"], [
        ["class codes -> content labels (leak)", probe("leak_class_to_content"), _fmt(d["chance_content"])],
        ["content codes -> class labels (leak)", probe("leak_content_to_class"), _fmt(d["chance_class"])],
        ["class codes -> class labels", probe("class_to_class"), _fmt(d["chance_class"])],
        ["content codes -> content labels", probe("content_to_content"), _fmt(d["chance_content"])]])
    lines += [""] + [f"- {name}: {how}" for name, how in d["probes"].items()] + [
        f"- encoded codes of the {report['split']} clips nearest to their own label's table code: class "
        f"{_fmt(d['class_encoder_acc'])}, content {_fmt(d['content_encoder_acc'])}", ""]
    for kind, names in (("class", report["class_names"]), ("content", report["content_names"])):
        lines += [f"### Mean distance of {kind} codes (rows: label) to {kind} centroids (columns)", ""]
        lines += _table([""] + names, [[names[i]] + [_fmt(v, 2) for v in row] for i, row in enumerate(tables[kind])])
        lines.append("")
    if "retargeting" in report:
        from dlord.models.retarget import report_lines

        lines += report_lines(report["retargeting"], report["units"])
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in report["figures"]] + [""]
    payload = dict(report, centroid_tables=tables)
    with atomic_path(folder / "report.json") as tmp:
        Path(tmp).write_text(json.dumps(payload, indent=2) + "\n")
    with atomic_path(folder / "report.md") as tmp:
        Path(tmp).write_text("\n".join(lines))
