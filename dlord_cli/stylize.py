"""`dlord stylize`: class (style / identity) from one clip, content (action) from another."""
from __future__ import annotations

import json
from pathlib import Path

import click

from dlord.formats.motion import MAX_FPS, MIN_FPS

from .jobs import (default_output, mesh_warning, parse_weights, read_pairs, sample_path, spot_warning,
                   written_line)
from .ui import (MAX_FRAMES, MAX_SAMPLES, SMOOTH, WORKERS, FiniteFloatRange, JointMapUse, UserError, check_outputs,
                 engine_options, force_option, joint_map_option, progress, reading_options, user_errors, warn)


@click.command()
@click.option("--style", "styles", multiple=True, metavar="FILE|NAME",
              help="Clip giving the class (style / identity), or the name of one of the model's styles (`dlord "
                   "sample --list-labels`). Repeat with --weights to mix styles.")
@click.option("--content", metavar="FILE", help="Clip giving the content (action), place, heading and timing.")
@click.option("-o", "--output", metavar="OUT",
              help="Output file (.bvh .c3d .csv .fbx .glb .npz .trc); '-' streams CSV to stdout. "
                   "Default: <content>_as_<style>.<content's extension> (a BVH or FBX on the content's rig), "
                   ".csv for formats dlord does not write.")
@click.option("--model", metavar="FILE", help="Model bundle (.dlord). Default: $DLORD_MODEL or the built-in model.")
@click.option("--samples", type=click.IntRange(1, MAX_SAMPLES), default=1, show_default=True,
              help=f"Write K (at most {MAX_SAMPLES}) diverse outputs (distinct AU samples), named OUT_s0, OUT_s1, ...")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the AU samples (sample k of a seed is the same whatever their count).")
@click.option("--au", type=click.Choice(["auto", "sample", "content", "zero"]), default="auto", show_default=True,
              help="AU code: sampled from the VAE (a new take), the content clip's own (AU encoder: B's own "
                   "performance), or zero; auto = content for a model whose class is a person (retargeting B's "
                   "exact motion), sample for a style model or when --samples asks for several.")
@click.option("--weights", metavar="W1,W2,..", help="Weights of the --style clips' class codes (mixing).")
@click.option("--duration", type=click.Choice(["auto", "predicted", "content"]), default="auto", show_default=True,
              help="Output length: predicted = the model's duration for this style and action (style changes "
                   "tempo; a much longer take keeps its own length at the style's tempo; models without a "
                   "duration model use the content clip's), content = the content clip's (a walk or run the style "
                   "makes much longer: the style's tempo, cut to it); auto = content for a model whose class is a "
                   "person (B's timing), else predicted.")
@click.option("--frames", type=click.IntRange(2, MAX_FRAMES),
              help=f"Output frame count N, at most {MAX_FRAMES}: N frames at --fps or the content's rate, lasting "
                   "N / rate seconds (overrides --duration).")
@click.option("--fps", type=FiniteFloatRange(MIN_FPS, MAX_FPS),
              help="Output frame rate (default: the content's); without --frames the output keeps its length in "
                   "seconds.")
@click.option("--smooth", type=SMOOTH, default="auto", show_default=True,
              help="Gaussian smoothing of the generated motion over time, sigma in generator frames (of 256): auto = "
                   "the least the model measured to bring its jitter within 1.2x real clips (4 for older models), "
                   "as a width in seconds (that sigma at its training clips' typical length); 0 = raw network output.")
@click.option("--skeleton", type=click.Choice(["auto", "generated", "style", "content"]), default="auto",
              show_default=True,
              help="Body the output carries: content = the content clip's rig exactly (BVH: its HIERARCHY, joints "
                   "outside the model keep their rotations); style = the style clip's (its file skeleton for BVH, "
                   "the first --style clip's of several; a person the model never saw); generated = the body the "
                   "class code stands for (the model's body read-out); auto = style for a model whose class is a "
                   "person (MHAD / RRIS), else content. "
                   "The root steps in proportion to the legs.")
@click.option("--transfer", type=click.Choice(["auto", "decode", "residual"]), default="auto", show_default=True,
              help="residual = the content clip plus what the style changes, B + G(A's class, B) - G(B's own codes): "
                   "B's detail and path stay B's; decode = the generator's output as it is; auto = residual for a "
                   "model whose class is a person, decode for a style model (measured: docs/RESULTS*.md).")
@click.option("--strength", type=FiniteFloatRange(0, 10), default=1.0, show_default=True,
              help="Style strength: the output is the content plus STRENGTH x what the style changes (0 = the "
                   "content as the transfer makes it, 1 = the model's transfer, above 1 = exaggerated).")
@click.option("--guidance", type=FiniteFloatRange(0, 10), default=1.0, show_default=True,
              help="Class guidance: the generator is given the content clip's own class code plus GUIDANCE x (the "
                   "style's - its own): 1 = the style's code as it is (the paper's), 0 = the content's own, above 1 "
                   "a step past the style, away from the content's (1.2-1.3: outputs nearer real takes and a little "
                   "more style on Bandai-Namco's test pairs, less of a walk's content by one judge on other rigs; "
                   "docs/RESULTS.md (ad)).")
@joint_map_option
@click.option("--fix-feet/--no-fix-feet", default=None,
              help="Detect foot contacts and lock the feet so they do not skate, and where a generated path runs "
                   "ahead of its steps, go as far as the steps carry the body (default: on when the model knows "
                   "the feet).")
@click.option("--render", "render_path", metavar="OUT.(gif|mp4|png)",
              help="Also render style | content | output side by side (one pair only).")
@click.option("--view", "view_path", metavar="OUT.html",
              help="Also write style | content | output as an interactive page (`dlord view`; one pair only).")
@click.option("--pairs", metavar="FILE",
              help="Batch: lines 'style,content[,out]' from FILE (paths relative to FILE's folder) or '-' (stdin; "
                   "relative to the working folder, as a pipe's: `--pairs <(...)`).")
@click.option("--workers", type=WORKERS, default="auto", show_default=True,
              help="Processes writing --pairs: auto = the cores the load average leaves free (1 on the torch "
                   "runtime).")
@engine_options
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
@force_option
@reading_options
@user_errors
def command(styles, content, output, model, samples, seed, au, weights, duration, frames, fps, smooth, skeleton,
            transfer, strength, guidance, joint_map, fix_feet, render_path, view_path, pairs, workers, device, threads,
            runtime, as_json, quiet, force, read_options):
    """Take the class from --style and the content from --content and write the result.

    \b
      dlord stylize --style neutral_jump.bvh --content proud_walk.bvh -o out.bvh
      dlord stylize --style old_kick.bvh --style angry_punch.bvh --weights 0.7,0.3 --content proud_walk.bvh
      printf 'a.bvh,b.bvh,out1.csv\\n' | dlord stylize --pairs -
    """
    if pairs:
        if styles or content or output:
            raise UserError("--pairs replaces --style / --content / -o; give one or the other")
        if render_path or view_path:
            raise UserError("--render / --view draw one pair; they cannot be combined with --pairs")
        listed = read_pairs(pairs)
        jobs = [([pair.style], pair.content, pair.out) for pair in listed]
        where = [f"{'stdin' if pairs == '-' else pairs}: line {pair.line}" for pair in listed]
    else:
        if not styles or not content:
            raise UserError("give --style FILE and --content FILE (or --pairs FILE)")
        jobs = [(list(styles), content, output)]
        where = ["the output"]
    weight_list = parse_weights(weights, len(styles)) if weights else None
    if samples > 1 and au in ("content", "zero"):
        raise UserError(f"--samples {samples} with --au {au}: every sample would take one AU code, so the outputs "
                        "would be one clip (--au sample, or auto, gives diverse ones)")
    if any(out == "-" for _, _, out in jobs) and (samples > 1 or len(jobs) > 1):
        raise UserError("'-o -' streams one clip; use files for --samples > 1 or --pairs")
    if as_json and any(out == "-" for _, _, out in jobs):
        raise UserError("--json and '-o -' both write to stdout; write the clip to a file for --json")
    ffmpeg = check_drawings(render_path, view_path)
    jobs = [(s, c, out or default_output(s, c)) for s, c, out in jobs]
    inputs = [p for s, c, _ in jobs for p in (*s, c) if Path(p).exists()]  # not the style names
    inputs += [path for path in (pairs, joint_map) if path]  # read too: never overwritten, --force or not
    drawings = [(path, option) for path, option in ((render_path, "--render"), (view_path, "--view")) if path]
    check_outputs(inputs, [sample_path(o, k, samples) for *_, o in jobs for k in range(samples)]
                  + [path for path, _ in drawings],
                  made_from=[name for name in where for _ in range(samples)] + [option for _, option in drawings],
                  force=force)

    from dlord.formats.errors import FormatError
    from dlord.models.batch import PairJobs, pair_workers, write_pairs
    from dlord.models.engine import Engine
    from dlord.models.stylizer import Stylizer, resolve_au

    joint_map_use = JointMapUse(joint_map)  # a bad map stops the run before any work
    engine = Engine.load(model, device, runtime, threads)
    stylizer = Stylizer(engine, smooth=smooth, skeleton=skeleton, duration=duration, frames=frames, fps=fps,
                        fix_feet=fix_feet, max_frames=MAX_FRAMES, transfer=transfer,
                        strength=strength, guidance=guidance)
    au, au_why = resolve_au(engine, au, samples)
    joint_map_use.for_model(engine)
    clips: dict[str, object] = {}

    def clip(path: str):
        if path not in clips:
            # positions only: a BVH's channels are the inverse kinematics' prior, read again from the file a block
            # at a time when an output is written (`prior_channels`), so a long clip is held once
            clips[path] = joint_map_use.prepare(engine, read_options.read(path, channels=False))
        return clips[path]

    warned = set()

    def posed(path: str, role: str):
        """The clip of `path`, with a warning (once per file and role) where it is a pose, not a motion
        (`Engine.input_warning`)."""
        prepared = clip(path)
        if (path, role) not in warned and (warning := engine.input_warning(prepared.motion, role)):
            warn(warning)
            warned.add((path, role))
        return prepared

    def style(value: str):
        """A style clip, or a style the model knows by name (its class code)."""
        if Path(value).exists() and not Path(value).is_dir():  # (a folder of a style's name, e.g. an earlier -o,
            # is no style clip; a pipe is refused by the reader)
            return posed(value, "style")
        known = engine.label(value, "class")  # (any case; spaces, hyphens, underscores alike; a synonym)
        if known is not None:
            return known
        what = "is a folder, not a motion file" if Path(value).is_dir() else "no such file"
        raise FormatError(value, f"{what}, and not a style of the model ({engine.label_choices(value, 'class')})")

    ready, failed, skins = [], 0, set()  # (style paths, content path, out, (style clips, weights, content clip))
    for number, (style_paths, content_path, out) in enumerate(jobs, 1):
        try:
            ready.append((style_paths, content_path, out,
                          ([style(s) for s in style_paths], weight_list,
                           posed(content_path, "content"))))
            if content_path not in skins and (skin := mesh_warning(out, ready[-1][3][2].motion)):
                warn(skin)
                skins.add(content_path)
        except FormatError as exc:
            if len(jobs) == 1:
                raise UserError(f"{where[0]}: {exc}") if pairs else exc from None
            warn(f"{where[number - 1]}: skipped: {exc}")
            failed += 1
    joint_map_use.say_if_unused()
    work = PairJobs([job for *_, job in ready], [[sample_path(out, k, samples) for k in range(samples)]
                                                  for _, _, out, _ in ready],
                    [f"dlord stylize: style {', '.join(style_paths)}; content {content_path}"
                     for style_paths, content_path, _, _ in ready], au, samples, seed)
    batches = write_pairs(stylizer, work, pair_workers(workers, stylizer, len(ready)))  # forks before the bar
    written, rendered, done = [], [], 0
    with progress(quiet or len(jobs) == 1) as bar:
        task = bar.add_task("stylize", total=len(ready), info="", unit="pairs")
        for count, files in batches:
            outputs = [(style_paths, content_path, k) for style_paths, content_path, _, _ in ready[done:done + count]
                       for k in range(samples)]
            for (style_paths, content_path, k), file in zip(outputs, files):
                if isinstance(file, FormatError):
                    if len(jobs) == 1:
                        raise file
                    warn(f"not written: {file}")
                    failed += 1
                    continue
                info, motion = file
                rendered.append(motion)
                written.append({**info, "style": style_paths, "content": content_path, "sample": k, "au": au,
                                "au_why": au_why, "seed": seed})
                if spot := spot_warning(info, content_path):
                    warn(spot)
            done += count
            bar.update(task, advance=count, info=Path(ready[done - 1][2]).name)
    lines = [json.dumps(written, indent=1)] if as_json else \
        [written_line(i, duration_option=True) for i in written if i["path"] != "-"]
    for line in lines:
        click.echo(line)
    if not quiet and not as_json:  # a clip streamed to stdout: what was written goes to stderr (its length, feet)
        for info in written:
            if info["path"] == "-":
                warn(written_line({**info, "path": "stdout"}, duration_option=True))
    if render_path or view_path:
        _draw(render_path, view_path, [clips[s].motion for s in jobs[0][0] if s in clips], clips[jobs[0][1]].motion,
              rendered, quiet, streaming=jobs[0][2] == "-", ffmpeg=ffmpeg)
    if failed:
        raise UserError(f"{failed} of {len(jobs)} pairs failed (named above)")


def check_drawings(render_path: str | None, view_path: str | None) -> str | None:
    """--render / --view paths checked before any work (a picture is drawn last: a bad one must not fail the command
    after its clips are written); the ffmpeg an MP4 --render is encoded with (looked up once, given to `render`)."""
    ffmpeg = None
    if render_path:
        from dlord.formats.draw.render import picture_output

        _, ffmpeg = picture_output(render_path)
    if view_path and not view_path.lower().endswith((".html", ".htm")):
        raise UserError(f"{view_path}: --view writes an .html page")
    return ffmpeg


def _draw(render_path, view_path, styles, content, outputs, quiet: bool, streaming: bool,
          ffmpeg: str | None = None) -> None:
    """style | content | output(s) as a video / sheet (--render) and as a page (--view)."""
    motions = [*styles, content, *outputs]
    labels = ([f"style: {Path(m.source).stem}" for m in styles] + [f"content: {Path(content.source).stem}"]
              + [f"output {k}" if len(outputs) > 1 else "output" for k in range(len(outputs))])
    if render_path:
        from dlord.formats.draw.render import render

        with progress(quiet) as bar:
            task = bar.add_task("render", total=None, info=Path(render_path).name, unit="frames")
            render(motions, render_path, labels=labels, trail=None, ffmpeg=ffmpeg,
                   on_frame=lambda done, total: bar.update(task, completed=done, total=total))
        click.echo(f"rendered {render_path}", err=streaming)  # keep a CSV stream on stdout clean
    if view_path:
        from dlord.formats.draw.viewer import write_view

        write_view(motions, view_path, labels=labels)
        click.echo(f"wrote view {view_path}", err=streaming)
