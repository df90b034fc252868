"""`dlord sample`: diverse clips from class and content labels (or from the codes of example files)."""
from __future__ import annotations

import json
from pathlib import Path

import click

from .jobs import mesh_warning, spot_warning, written_line
from .ui import (MAX_SAMPLES, SMOOTH, JointMapUse, UserError, check_outputs, engine_options, folder_not_stdout,
                 force_option, joint_map_option, reading_options, user_errors, warn)


@click.command()
@click.option("--class", "class_", metavar="LABEL|FILE", help="Class label of the model, or a clip to encode.")
@click.option("--content", metavar="LABEL|FILE", help="Content label of the model, or a clip to encode.")
@click.option("-n", "count", type=click.IntRange(1, MAX_SAMPLES), default=4, show_default=True,
              help=f"Clips (AU samples), at most {MAX_SAMPLES}.")
@click.option("-o", "--out-dir", type=click.Path(file_okay=False), default="samples", show_default=True,
              callback=folder_not_stdout,
              help="Folder of the clips, named CLASS_CONTENT_000.EXT, CLASS_CONTENT_001.EXT, ... (made if missing).")
@click.option("--format", "ext", type=click.Choice(["bvh", "csv", "c3d", "fbx", "glb", "npz", "trc"]), default=None,
              help="Output format (default: fbx for an FBX --content file, on its rig; bvh when the model has a "
                   "BVH template or the --content file is a BVH; else csv).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the AU samples (sample k of a seed is the same whatever their count).")
@click.option("--smooth", type=SMOOTH, default="auto", show_default=True,
              help="Gaussian smoothing over time, sigma in generator frames (of 256); auto = the model's own "
                   "measured sigma, as a width in seconds (at its training clips' typical length); 0 = raw network "
                   "output.")
@click.option("--skeleton", type=click.Choice(["auto", "generated", "style", "content"]), default="auto",
              show_default=True, help="Bone lengths written: the body the class code stands for (the model's "
                                      "body read-out), or those of the --class / --content example file "
                                      "(style = the --class file); auto = stylize's: a --content file's rig "
                                      "for a style model, else generated.")
@click.option("--model", metavar="FILE", help="Model bundle (.dlord). Default: $DLORD_MODEL or the built-in model.")
@click.option("--list-labels", is_flag=True, help="Print the model's class and content vocabularies and exit.")
@joint_map_option
@engine_options
@click.option("--json", "as_json", is_flag=True, help="Print what was written (or the labels) as JSON.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar (sample draws none: taken, as every command "
                                                   "that writes files takes it; what was written stays on stdout).")
@force_option
@reading_options
@user_errors
def command(class_, content, count, out_dir, ext, seed, smooth, skeleton, model, list_labels, joint_map, device,
            threads, runtime, as_json, quiet, force, read_options):
    """Generate N clips of one class and one content with distinct AU samples.

    \b
      dlord sample --list-labels
      dlord sample --class old --content walk -n 4 -o samples/
      dlord sample --class examples/data/old_kick.bvh --content walk -n 2
    """
    from dlord.formats.errors import FormatError
    from dlord.models.engine import Engine
    from dlord.models.stylizer import Stylizer

    joint_map_use = JointMapUse(joint_map)  # a bad map stops the run before the model loads
    engine = Engine.load(model, device, runtime, threads)
    joint_map_use.for_model(engine)
    bundle = engine.bundle
    if list_labels:
        if as_json:
            click.echo(json.dumps({"classes": bundle.class_names, "contents": bundle.content_names}))
        else:
            click.echo("classes:  " + ", ".join(bundle.class_names))
            click.echo("contents: " + ", ".join(bundle.content_names))
        return
    if not class_ or not content:
        raise UserError("give --class and --content (labels from --list-labels, or clip files)")
    class_name, class_clip = _label_or_clip(engine, class_, "class", read_options, joint_map_use)
    content_name, content_clip = _label_or_clip(engine, content, "content", read_options, joint_map_use)
    joint_map_use.say_if_unused()
    chosen = {"style": class_clip, "content": content_clip}.get(skeleton)
    if skeleton in ("style", "content") and chosen is None:
        raise UserError(f"--skeleton {skeleton}: give the --{'class' if skeleton == 'style' else 'content'} "
                        "as an example file to take its body")
    rig = content_clip is not None and content_clip.motion.skeleton is not None
    ext = ext or ("fbx" if rig and Path(content).suffix.lower() == ".fbx" else
                  "bvh" if bundle.bvh_template or rig else "csv")  # (stylize's default: the content's own format)
    paths = [str(Path(out_dir) / f"{_slug(class_name)}_{_slug(content_name)}_{k:03d}.{ext}") for k in range(count)]
    check_outputs([value for value, clip in ((class_, class_clip), (content, content_clip)) if clip] +
                  ([joint_map] if joint_map else []), paths, force=force)  # (the map too: never overwritten)
    given = tuple(role for role, clip in (("style", class_clip), ("content", content_clip)) if clip)
    stylizer = Stylizer(engine, smooth=smooth, skeleton=skeleton, examples=given)
    for role, example in (("style", class_clip), ("content", content_clip)):  # (as stylize warns of them)
        if example is not None and (warning := engine.input_warning(example.motion, role)):
            warn(warning)
    if content_clip is not None and (skin := mesh_warning(paths[0], content_clip.motion)):
        warn(skin)
    if content_clip is None:  # at the origin, with the label's training timing
        outputs = stylizer.sample(_class_code(engine, class_name, class_clip), content_name, count, seed, class_clip)
    else:  # placed and timed like the example content clip, as stylize restyles it (a long take in pieces)
        (outputs,) = stylizer.stylize([([class_clip or class_name], None, content_clip)], "sample", count, seed)
    files = stylizer.write_many(outputs, paths, [f"dlord sample: class {class_name}, content {content_name}, "
                                                 f"sample {k}" for k in range(count)])  # one IK walk for all
    failed = next((file for file in files if isinstance(file, FormatError)), None)
    if failed is not None:
        raise failed
    written = [{**info, "class": class_name, "content": content_name, "sample": k, "seed": seed}
               for k, (info, _) in enumerate(files)]
    for info in written:
        if spot := spot_warning(info, content):
            warn(spot)
    if as_json:
        click.echo(json.dumps(written, indent=1))
    else:
        for info in written:
            click.echo(written_line(info))


def _label_or_clip(engine, value: str, kind: str, read_options, joint_map_use: JointMapUse):
    """(display name, prepared clip or None) for a label or a clip file (read with --joint-map)."""
    if Path(value).exists() and not Path(value).is_dir():  # (a folder of a label's name, e.g. an earlier -o,
        # is no clip; a pipe is refused by the reader)
        return Path(value).stem, joint_map_use.prepare(engine, read_options.read(value, channels=False))  # (channels:
        # the IK prior)
    known = engine.label(value, kind)  # (any case; spaces, hyphens, underscores alike; a style's synonym)
    if known is not None:
        return known, None
    raise UserError(f"--{kind}: '{value}' is neither a {kind} label of the model nor a file "
                    f"({engine.label_choices(value, kind)})")


def _class_code(engine, name: str, clip):
    """The class code of a label (its table's row) or of a clip (encoded)."""
    return engine.label_code(name, "class") if clip is None else engine.encode([clip]).class_[0]


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-." else "-" for ch in text)
