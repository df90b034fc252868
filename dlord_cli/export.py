"""`dlord export FILE -o OUT.glb`: an animated glTF 2.0 binary for any glTF viewer or Blender."""
from __future__ import annotations

import click

from .ui import UserError, check_outputs, force_option, reading_options, user_errors, warn


@click.command()
@click.argument("input_path", metavar="FILE")
@click.option("-o", "--output", required=True, metavar="OUT.glb", help="The glTF binary to write.")
@click.option("-q", "--quiet", is_flag=True, help="No summary line on stderr.")
@force_option
@reading_options
@user_errors
def command(input_path, output, quiet, force, read_options):
    """Export a motion file as an animated GLB: one node per joint, capsule bones, Y up, metres.

    Rotations come from the BVH channels when FILE has them; joint positions with bones get rotations that align
    each bone; markers without bones are animated by translation only.
    """
    from dlord.formats.files.gltf import write_glb

    if not output.lower().endswith(".glb"):
        raise UserError(f"{output}: the output must be a .glb file (glTF binary)")
    check_outputs([input_path], [output], force=force)
    motion = read_options.read(input_path)
    info = write_glb(motion, output)
    if not quiet:
        warn(f"{output}: {info['joints']} joints, {info['frames']} frames ({info['seconds']:.2f} s), {info['mode']}")
    if motion.metres_per_unit() is None:
        warn(f"{input_path}: units unknown, 1 unit written as 1 m (give --units)")
    click.echo(output)
