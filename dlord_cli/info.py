"""`dlord info CACHE|MODEL|MOTION_FILE [--json]`: what a cache, a model bundle (its card) or a motion file holds."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import click

from dlord.formats.errors import refuse_unless_regular

from .ui import UserError, reading_options, split_counts, user_errors


def cache_summary(cache) -> dict:
    train = cache.indices("train")
    values = cache.positions[train] if len(train) else cache.positions
    return {
        "kind": "cache", "schema_version": cache.schema_version, "layout": cache.layout, "clips": cache.n_clips,
        "frames": int(cache.positions.shape[1]), "joints": list(cache.joint_names), "bones": len(cache.bones),
        "classes": dict(Counter(cache.class_names[i] for i in cache.class_labels)),
        "contents": dict(Counter(cache.content_names[i] for i in cache.content_labels)),
        "splits": split_counts(cache.split),
        "value_range": [float(values.min()), float(values.max())] if values.size else None,
        "norm": cache.norm, "units": cache.units, "up_axis": cache.up_axis,
        "source_frames": [int(cache.n_frames.min()), int(cache.n_frames.max())] if cache.n_clips else None,
        "source_fps": sorted({round(float(f), 3) for f in cache.fps}),
        "bvh_template": cache.bvh_template is not None,
        "skipped": [{"path": p, "reason": r} for p, r in cache.skipped],
    }


CLIP_COLUMNS = ("source", "class", "content", "take", "split", "frames", "fps")


def cache_clips(cache) -> list[dict]:
    """Each clip of a cache as preprocess labelled it: the file, its labels and split, its frames and rate as read
    (a user checks a layout's labels file by file; `datasets` adds the SRC folder in a cache of several)."""
    rows = []
    for i in range(cache.n_clips):
        row = dict(zip(CLIP_COLUMNS, (cache.sources[i], cache.class_names[cache.class_labels[i]],
                                      cache.content_names[cache.content_labels[i]], cache.takes[i], cache.split[i],
                                      int(cache.n_frames[i]), round(float(cache.fps[i]), 3))))
        if cache.datasets:
            row["dataset"] = cache.datasets[i]
        rows.append(row)
    return rows


def motion_summary(motion) -> dict:
    import numpy as np

    summary = {
        "kind": "motion", "source": motion.source, "frames": motion.n_frames, "fps": motion.fps,
        "duration": motion.duration, "joints": list(motion.joint_names), "units": motion.units,
        "up_axis": motion.up_axis, "hierarchy": bool(len(motion.parents)), "skeleton": motion.skeleton is not None,
        "missing_samples": int(np.isnan(motion.positions).any(axis=2).sum()),
    }
    if motion.meta.get("original_source"):  # an .npz: what it was written from (`source` is the file itself)
        summary["original_source"] = motion.meta["original_source"]
    return summary


def model_card(path: Path) -> dict:
    """What a `.dlord` bundle was trained on and how, read with the safe loader (torch imported here only)."""
    import hashlib

    from dlord.models.bundle import load_bundle

    bundle = load_bundle(path)
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    summary = bundle.summary
    return {
        "kind": "model", "path": str(path), "sha256": digest.hexdigest(), "mode": bundle.mode,
        "class_is": bundle.class_kind,
        "classes": list(bundle.class_names), "contents": list(bundle.content_names),
        "joints": list(bundle.joint_names), "layout": bundle.layout, "units": bundle.units, "up_axis": bundle.up_axis,
        "training": {"clips": len(bundle.train_class_labels), "sources": list(bundle.train_sources),
                     "preset": summary.get("preset"), "seed": summary.get("seed"),
                     "stages": summary.get("completed"), "epochs": summary.get("epochs"),
                     "seconds": summary.get("seconds"), "devices": summary.get("world_size")},
        "scores": summary.get("scores"),  # None: `dlord evaluate` stored no measurements in the bundle
    }


def _print_card(card: dict) -> None:
    t = card["training"]
    where = sorted({str(Path(s).parent) for s in t["sources"]})
    minutes = f"{t['seconds'] / 60:.1f} min" if t["seconds"] is not None else "unknown"
    stages = t["stages"] or []
    epochs = ", ".join(f"{stage} ({n} epochs)" for stage, n in (t["epochs"] or {}).items() if stage in stages)
    lines = [
        f"{card['path']}: dlord model ({card['mode']}, class = {card['class_is']}), layout {card['layout']}, "
        f"units {card['units']}, up {card['up_axis']}",
        f"classes ({len(card['classes'])}): " + ", ".join(card["classes"]),
        f"contents ({len(card['contents'])}): " + ", ".join(card["contents"][:40])
        + (" ..." if len(card["contents"]) > 40 else ""),
        f"joints ({len(card['joints'])}): " + ", ".join(card["joints"]),
        f"trained on {t['clips']} clips from {', '.join(where) or 'unrecorded files'}; preset {t['preset']}, "
        f"seed {t['seed']}, stages {epochs or 'none'}, {minutes} "
        f"on {t['devices'] or 1} device(s)",
    ]
    if card["scores"]:
        lines += [f"score {name}: {value}" for name, value in card["scores"].items()]
    else:
        lines.append("scores: none in the bundle (`dlord evaluate CACHE --model MODEL` measures them)")
    lines.append(f"sha256 {card['sha256']}")
    click.echo("\n".join(lines))


def _codes(path: Path) -> dict | None:
    """`encode.read_codes` of an HDF5 / NPZ file, None where it is no codes file (or not readable as one: the cache
    or motion reader then says what is wrong with it)."""
    import zipfile

    from .encode import read_codes

    try:
        return read_codes(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _magic(path: Path) -> bytes:
    with open(path, "rb") as f:
        return f.read(8)


def _print_cache(s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"dlord cache (schema {s['schema_version']}, layout {s['layout']})", show_header=False)
    table.add_row("clips", f"{s['clips']}  ({', '.join(f'{k} {v}' for k, v in s['splits'].items())})")
    table.add_row("clip shape", f"{s['frames']} frames x {len(s['joints'])} joints x 3, {s['bones']} bones")
    table.add_row("joints", ", ".join(s["joints"]))
    table.add_row("classes", ", ".join(f"{k} ({v})" for k, v in sorted(s["classes"].items())))
    table.add_row("contents", ", ".join(f"{k} ({v})" for k, v in sorted(s["contents"].items())))
    if s["value_range"]:
        table.add_row("train values", f"{s['value_range'][0]:.4f} .. {s['value_range'][1]:.4f}")
    table.add_row("normalization", ", ".join(f"{k}={_short(v)}" for k, v in s["norm"].items()))
    table.add_row("sources", f"units {s['units']}, up {s['up_axis']}, frames {s['source_frames']}, "
                             f"fps {s['source_fps']}, BVH template {'yes' if s['bvh_template'] else 'no'}")
    table.add_row("skipped", str(len(s["skipped"])))
    console.print(table)
    for item in s["skipped"]:
        console.print(f"  skipped {item['path']}: {item['reason']}", markup=False, highlight=False)


@click.command()
@click.argument("path")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--clips", "list_clips", is_flag=True,
              help="A cache: one tab-separated line per clip (source, class, content, take, split, frames, fps[, "
                   "dataset]) after a header line; with --json a 'clip_list' of objects.")
@click.option("--joint-map", metavar="FILE",
              help="JSON or CSV 'canonical,source' naming the rig's joints the mapping cannot find.")
@reading_options
@user_errors
def command(path, as_json, list_clips, joint_map, read_options):
    """Summarise a cache written by `dlord preprocess`, a model (`.dlord`: its card), or a motion file (with how
    its rig maps onto the canonical humanoid body)."""
    path = Path(path)
    if path.is_dir():  # a run folder of `dlord train` stands for its model, as --model takes it
        from dlord.models.bundle import BUNDLE

        if not (path / BUNDLE).is_file():
            raise UserError(f"{path}: is a folder without a {BUNDLE}; give a cache, a model, a run folder or a "
                            "motion file")
        path = path / BUNDLE
    refuse_unless_regular(path, "a cache, a model or a motion file")
    magic = _magic(path)
    hdf5 = magic == b"\x89HDF\r\n\x1a\n" or path.suffix.lower() in (".h5", ".hdf5")
    # bundles are torch zip archives; an .npz (dlord's own motion archive, or encode's codes) is a zip too
    if path.suffix.lower() == ".dlord" or (magic.startswith(b"PK\x03\x04") and path.suffix.lower() != ".npz"):
        summary = model_card(path)
    elif (hdf5 or path.suffix.lower() == ".npz") and (summary := _codes(path)) is not None:
        pass
    elif hdf5:
        from dlord.formats.datasets.cache import load_cache

        cache = load_cache(path)
        summary = cache_summary(cache)
        if list_clips:
            summary["clip_list"] = cache_clips(cache)
    else:
        from dlord.formats.body.humanoid import mapping_summary

        motion = read_options.read(path, channels=False)  # what info prints needs positions only
        summary = motion_summary(motion)
        summary["humanoid"] = mapping_summary(motion, joint_map)
    if joint_map and summary["kind"] != "motion":  # (it was ignored without a word)
        raise UserError(f"--joint-map {joint_map}: {path} is a {summary['kind']} file, not a motion file whose rig "
                        "a joint map names")
    if list_clips and summary["kind"] != "cache":
        raise UserError(f"--clips: {path} is a {summary['kind']} file; a cache written by `dlord preprocess` lists "
                        "its clips")
    if as_json:
        click.echo(json.dumps(summary))
    elif list_clips:  # (data on stdout, for a pipeline: grep, cut, a spreadsheet)
        columns = list(summary["clip_list"][0]) if summary["clip_list"] else list(CLIP_COLUMNS)
        click.echo("\t".join(columns))
        for row in summary["clip_list"]:
            click.echo("\t".join(str(row[c]) for c in columns))
    elif summary["kind"] == "cache":
        _print_cache(summary)
    elif summary["kind"] == "model":
        _print_card(summary)
    elif summary["kind"] == "codes":
        from .encode import row_lines

        sizes = summary["code_sizes"]
        click.echo(f"{path}: dlord encode codes of {summary['clips']} clip(s): class {sizes['class']}, content "
                   f"{sizes['content']}, AU {sizes['au']} values each")
        click.echo("\n".join(row_lines(summary["rows"])))
    else:
        from dlord.formats.body.humanoid import mapping_lines

        click.echo(f"{summary['source']}: {summary['frames']} frames at {summary['fps']:g} fps "
                   f"({summary['duration']:.2f} s), {len(summary['joints'])} joints, units {summary['units']}, "
                   f"up {summary['up_axis']}, {summary['missing_samples']} missing samples")
        if "original_source" in summary:
            click.echo(f"written from: {summary['original_source']}")
        click.echo("joints: " + ", ".join(summary["joints"]))
        click.echo("\n".join(mapping_lines(summary["humanoid"])))


def _short(value) -> str:
    """A normalization value as a person reads it: numbers to 4 significant digits, a long list (the training
    body's 25 shape values) as its length and first values; `--json` keeps every digit."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, (int, float)) for v in value):
        shown = ", ".join(f"{v:.4g}" for v in value[:3])
        return f"[{shown}{f', ... ({len(value)} values)' if len(value) > 3 else ''}]"
    return str(value)
