"""`dlord render FILE... -o OUT.(gif|mp4|png)`: stick figures side by side, or a contact sheet of key frames."""
from __future__ import annotations

import click

from .ui import (MAX_SIDE, FiniteFloatRange, UserError, check_outputs, force_option, progress, reading_options,
                 user_errors)


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size takes WIDTHxHEIGHT in pixels (e.g. 720x360), got '{text}'") from None
    if not (16 <= width <= MAX_SIDE and 16 <= height <= MAX_SIDE):
        raise UserError(f"--size: each side must be 16 to {MAX_SIDE} pixels, got '{text}'")
    return width, height


@click.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output", required=True, metavar="OUT",
              help="OUT.gif or OUT.mp4 (video, panels side by side) or OUT.png (key-frame sheet).")
@click.option("--labels", metavar="'A | B | ...'",
              help="One caption per input, separated by '|' (default: file names).")
@click.option("--fps", type=FiniteFloatRange(0, 240, min_open=True),
              help="Output frame rate, at most 240, a GIF's at most 50 (default: the fastest input's, at most 30).")
@click.option("--size", metavar="WxH", help=f"Picture size in pixels, 16 to {MAX_SIDE} a side (default: 360x360 per panel).")
@click.option("--trail", metavar="JOINT",
              help="Draw this joint's path (the gait figure): a joint of each input, or a canonical joint such as "
                   "left_ankle, found in each input's rig.")
@click.option("--keyframes", type=click.IntRange(1, 100), metavar="N",
              help="PNG only: poses per input, at most 100 (default 6).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
@force_option
@reading_options
@user_errors
def command(inputs, output, labels, fps, size, trail, keyframes, quiet, force, read_options):
    """Render motion files (any format dlord reads, model outputs included) to a video or a PNG sheet.

    \b
      dlord render neutral_jump.bvh proud_walk.bvh out.bvh -o out.gif \\
          --labels "style: neutral jump | content: proud walk | output" --trail left_ankle
    """
    from dlord.formats.draw.render import render

    captions = [part.strip() for part in labels.split("|")] if labels is not None else None
    if captions is not None and len(captions) != len(inputs):
        raise UserError(f"--labels has {len(captions)} captions for {len(inputs)} inputs (separate them with '|')")
    check_outputs(inputs, [output], force=force)
    picture_size = _size(size)
    motions = [read_options.read(path) for path in inputs]
    bar = progress(quiet, transient=True)
    task = None

    def on_frame(done: int, total: int) -> None:
        nonlocal task
        if task is None:  # started on the first frame: inputs and options are checked by then
            bar.start()
            task = bar.add_task("render", total=total, info=output, unit="frames")
        bar.update(task, completed=done)

    try:
        render(motions, output, labels=captions, fps=fps, size=picture_size, trail=trail, keyframes=keyframes,
               on_frame=on_frame)
    finally:
        if task is not None:
            bar.stop()
    click.echo(output)
