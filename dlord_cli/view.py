"""`dlord view FILE... -o view.html`: one self-contained page that plays the clips side by side in a browser."""
from __future__ import annotations

import click

from .ui import UserError, check_outputs, force_option, reading_options, user_errors, warn


@click.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output", required=True, metavar="OUT.html", help="The page to write (open it in any browser).")
@click.option("--labels", metavar="'A | B | ...'",
              help="One caption per input, separated by '|' (default: file names).")
@click.option("--trail", metavar="JOINT", help="Draw this joint's path: a joint of each input, or a canonical joint "
                                            "such as left_ankle (default: a left foot, where one is named).")
@click.option("-q", "--quiet", is_flag=True, help="No summary line on stderr.")
@force_option
@reading_options
@user_errors
def command(inputs, output, labels, trail, quiet, force, read_options):
    """Write an interactive viewer: orbit, zoom, play/pause, frame scrubber, speed, foot trail, floor grid.

    The page needs no network and no install: the clips are embedded in it.

    \b
      dlord view neutral_jump.bvh proud_walk.bvh -o view.html --labels "jump | walk"
    """
    from dlord.formats.draw.viewer import write_view

    if not output.lower().endswith((".html", ".htm")):
        raise UserError(f"{output}: the output must be an .html file")
    captions = [part.strip() for part in labels.split("|")] if labels is not None else None
    if captions is not None and len(captions) != len(inputs):
        raise UserError(f"--labels has {len(captions)} captions for {len(inputs)} inputs (separate them with '|')")
    check_outputs(inputs, [output], force=force)
    motions = [read_options.read(path) for path in inputs]
    info = write_view(motions, output, labels=captions, trail=trail)
    if not quiet:
        warn(f"{output}: {info['clips']} clips, {info['frames']} frames at {info['fps']:g} fps, "
             f"{info['bytes'] / 1e6:.2f} MB")
    click.echo(output)
