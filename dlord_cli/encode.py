"""`dlord encode` (not available yet)."""
import click

from .ui import UserError


@click.command(context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Not available yet in this version of dlord."""
    raise UserError("'dlord encode' is not available yet in this version")
