"""`dlord sample` (not available yet)."""
import click

from .ui import UserError


@click.command(context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Not available yet in this version of dlord."""
    raise UserError("'dlord sample' is not available yet in this version")
