"""`dlord preprocess SRC... -o CACHE`: read clips, normalize them (paper §III-A), write the shared HDF5 cache."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import click

from .ui import (UserError, check_outputs, force_option, joint_map_option, progress, reading_options, split_counts,
                 stdin_paths, user_errors, warn)


def _names(text: str | None) -> list[str] | None:
    return [n.strip() for n in text.split(",") if n.strip()] if text else None


@click.command()
@click.argument("sources", nargs=-1, required=True)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Cache file to write (.h5).")
@click.option("--layout", default="auto", show_default=True,
              type=click.Choice(["auto", "xia", "mhad", "rris", "bandai", "folder"]),
              help="Where labels come from; auto detects it from the file names.")
@click.option("--body", default="auto", show_default=True, type=click.Choice(["auto", "rig", "canonical"]),
              help="canonical: every clip on dlord's humanoid body (19 joints in leg lengths; any rig, several "
                   "datasets in one cache); rig: the files' own joints; auto: canonical when the SRC folders are "
                   "different datasets (Xia + Bandai-Namco ...) or the clips are of several rigs, units or up axes "
                   "(a Mixamo BVH beside CMU ones, a take in m beside cm ones; said on stderr), else rig.")
@click.option("--frames", default=256, show_default=True, type=click.IntRange(2), help="Frames per clip (T).")
@click.option("--joints", help="Comma-separated joint / marker subset, or 'all' (default: the layout's, e.g. Xia's 21; "
                               "folder: every joint but a root that marks a place, Bandai-Namco's joint_Root).")
@click.option("--hips", help="LEFT,RIGHT hip joint / marker names for the facing direction.")
@click.option("--root", help="Joint whose frame-0 position becomes the origin (default Hips / skeleton root).")
@click.option("--source", default="skeletal", show_default=True, type=click.Choice(["skeletal", "optical"]),
              help="MHAD: SkeletalData or OpticalData files (never mixed in one cache).")
@click.option("--max-gap", default=30, show_default=True, type=click.IntRange(0),
              help="Longest marker gap (frames) that is filled by interpolation; longer gaps skip the clip.")
@click.option("--workers", type=click.IntRange(1), help="Reader processes (default: all cores).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the train / test split.")
@click.option("--test-subjects", help="MHAD / RRIS: comma-separated test subjects (MHAD default s11,s12; RRIS "
                                     "default: a 150/30/20 split by subject, at least one test subject of two or "
                                     "more), e.g. S04 to leave one body out.")
@click.option("--test-trials", help="RRIS: comma-separated trials held out of EVERY subject, e.g. 07,08 (seen bodies, "
                                    "unseen trials); SUBJECT:TRIAL holds out one subject's trial only, e.g. "
                                    "S01:01,S01:02,S02:03,S02:04 (each motion stays in training on other bodies).")
@click.option("--test-takes", help="Bandai-Namco: comma-separated test takes, e.g. 003,004 (default: 80/20 per cell).")
@click.option("--pattern", help="folder layout: file-name regex with (?P<class>..)(?P<content>..)[(?P<take>..)]; "
                               "one with a '/' is matched against the path below SRC, e.g. "
                               "'(?P<class>[^/]+)/(?P<content>[a-z]+)_\\d+'.")
@click.option("--manifest", type=click.Path(dir_okay=False),
              help="folder layout: CSV path,class,content[,take,split].")
@click.option("--class-level", default=0, show_default=True, type=click.IntRange(0),
              help="folder layout: folder level (below SRC) naming the class.")
@click.option("--content-level", default=1, show_default=True, type=click.IntRange(0),
              help="folder layout: folder level (below SRC) naming the content.")
@click.option("--strict", is_flag=True, help="Any bad file is fatal: exit non-zero and write nothing.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@joint_map_option
@force_option
@reading_options
@user_errors
def command(sources, output, layout, body, frames, joints, hips, root, source, max_gap, workers, seed, test_subjects,
            test_trials, test_takes, pattern, manifest, class_level, content_level, strict, quiet, as_json,
            joint_map, force, read_options):
    """Read SRC (folders, files, or '-' for a list of paths on stdin) and write the normalized cache.

    Bad files are skipped and named on stderr with a reason; they are also recorded in the cache.
    """
    from dlord.formats.body.humanoid import read_joint_map
    from dlord.formats.datasets.cache import write_cache
    from dlord.formats.datasets.preprocess import PreprocessOptions, collect_paths, preprocess

    hip_pair = _names(hips)
    if hip_pair is not None and len(hip_pair) != 2:
        raise UserError("--hips needs exactly two names: LEFT,RIGHT")
    layout_options = {"test_subjects": _names(test_subjects), "test_trials": _names(test_trials),
                      "test_takes": _names(test_takes), "pattern": pattern,
                      "manifest": manifest, "class_level": class_level, "content_level": content_level}
    options = PreprocessOptions(layout=layout, frames=frames, joints=[] if joints == "all" else _names(joints),
                                hips=tuple(hip_pair) if hip_pair else None, root=root, source=source,
                                max_gap=max_gap, workers=workers, seed=seed, read_options=read_options, body=body,
                                joint_map=read_joint_map(joint_map) if joint_map else None,
                                layout_options={k: v for k, v in layout_options.items() if v is not None})
    stdin_lines = stdin_paths() if "-" in sources else None
    files = collect_paths(sources, stdin_lines)
    check_outputs([path for path, _, _ in files] + [m for m in (manifest, joint_map) if m], [output], force=force)
    if Path(output).suffix.lower() not in (".h5", ".hdf5"):  # (an HDF5 file was written as x.csv when asked)
        raise UserError(f"{output}: a cache is an HDF5 file; name it .h5")
    with progress(quiet=quiet, transient=True) as bar:
        task = bar.add_task("reading", total=None, info="", unit="files")

        def started(total):  # (again for a second read, --body auto's onto the canonical body)
            bar.update(task, total=total, completed=0)

        def advanced(result):
            bar.update(task, advance=1, info=result.path.rsplit("/", 1)[-1])

        result = preprocess(files, options, on_progress=advanced, on_start=started)
    cache = result.cache
    held_out = {"--test-takes": (test_takes, cache.takes), "--test-trials": (test_trials, cache.takes),
                "--test-subjects": (test_subjects, cache.class_names)}
    for option, (asked, present) in held_out.items():  # a typo would leave the cache without a test split
        if asked and not result.layout.uses(option.lstrip("-").replace("-", "_")):
            warn(f"{option}: the {result.layout.name} layout does not hold out by it; its own split is used")
        elif asked and "test" not in cache.split:
            raise UserError(f"{option} {asked}: no clip is held out by it, so the cache would have no test split "
                            f"(present: {', '.join(sorted(set(present))[:12]) or 'none'})")
    for option, asked in (("--pattern", pattern), ("--manifest", manifest)):  # (auto found a layout of names)
        if asked and not result.layout.uses(option.lstrip("-")):
            warn(f"{option}: the {result.layout.name} layout does not label by it; its own labels are used (give "
                 "--layout folder to label by it)")
    if result.styles_merged:  # (a user looking for the old clips finds them under elderly)
        warn("style synonyms are one label (STYLE_SYNONYMS): "
             + ", ".join(f"{name} -> {to}" for name, to in sorted(result.styles_merged.items())))
    if result.body_note:
        warn(result.body_note)
    for path, reason in cache.skipped:
        warn(f"skipped {path}: {reason}")
    if result.ignored:  # (a file left out of a manifest is no clip of the cache: named, not only counted)
        named = "; ".join(f"{path} ({reason})" for path, reason in result.ignored[:3])
        more = f"; +{len(result.ignored) - 3} more (--json: ignored_files)" if len(result.ignored) > 3 else ""
        warn(f"ignored {len(result.ignored)} file(s) the {result.layout.name} layout does not label: {named}{more}")
    if strict and cache.skipped:
        raise UserError(f"{len(cache.skipped)} bad file(s) and --strict: no cache written")
    write_cache(output, cache)
    summary = {
        "output": output, "layout": cache.layout, "layout_reason": result.layout_reason, "clips": cache.n_clips,
        "frames": int(cache.positions.shape[1]), "joints": len(cache.joint_names),
        "classes": dict(Counter(cache.class_names[i] for i in cache.class_labels)),
        "contents": dict(Counter(cache.content_names[i] for i in cache.content_labels)),
        "splits": split_counts(cache.split), "units": cache.units, "body": cache.norm.get("body", "rig"),
        "skipped": [{"path": p, "reason": r} for p, r in cache.skipped],
        "ignored": len(result.ignored), "ignored_files": [{"path": p, "reason": r} for p, r in result.ignored],
        "gaps_filled": result.gaps_filled, "styles_merged": result.styles_merged,
    }
    if as_json:
        click.echo(json.dumps(summary))
    else:
        splits = ", ".join(f"{n} {k}" for k, n in summary["splits"].items())
        click.echo(f"{output}: {cache.n_clips} clips ({splits}), {summary['joints']} joints x {summary['frames']} "
                   f"frames, {len(cache.class_names)} classes x {len(cache.content_names)} contents; "
                   f"layout {result.layout_reason}; {len(cache.skipped)} skipped, {len(result.ignored)} ignored")
