"""`dlord` entry point. Subcommands are imported only when run, so `dlord --help` starts fast."""
from __future__ import annotations

import importlib
import os
import sys

import click

from . import __version__

# name -> (module, one-line help). The help is here so listing commands imports nothing.
COMMANDS = {
    "preprocess": ("dlord.cli.preprocess", "Read clips, normalize them, write the shared HDF5 cache."),
    "info": ("dlord.cli.info", "Summarise a cache, a model (its card) or a motion file."),
    "convert": ("dlord.cli.convert", "Convert motion files between formats (batch, pipe-friendly)."),
    "train": ("dlord.cli.train", "Train D-LORD (stages 1, 2a, 2b) or the LORD baseline on a cache."),
    "encode": ("dlord.cli.encode", "Class, content and AU codes of clips, with the nearest labels."),
    "stylize": ("dlord.cli.stylize", "Class (style/identity) from one clip, content (action) from another."),
    "sample": ("dlord.cli.sample", "Diverse clips from class and content labels."),
    "evaluate": ("dlord.cli.evaluate", "The paper's measurements on a cache, with baselines."),
    "render": ("dlord.cli.render", "Stick-figure video (GIF/MP4) or key-frame sheet (PNG) of motion files."),
    "export": ("dlord.cli.export", "Animated glTF binary (.glb) of a motion file, for viewers and Blender."),
    "view": ("dlord.cli.view", "Interactive viewer: one self-contained HTML page playing clips side by side."),
}

# Commands whose networks run on the numpy runtime in chunks on one BLAS thread (dlord.models.runtime): numpy is
# imported with one OpenBLAS thread for them unless the user says otherwise, which saves ~0.1-0.2 s of start-up
# (OpenBLAS starting its thread pool) and keeps small products off thread hand-offs.
ONE_BLAS_THREAD = ("encode", "stylize", "sample")


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        if name in ONE_BLAS_THREAD:
            os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        return importlib.import_module(COMMANDS[name][0]).command

    def resolve_command(self, ctx, args):
        name, command, rest = super().resolve_command(ctx, args)
        if command is not None and not ctx.resilient_parsing:
            _refuse_repeated_options(command, name, rest, ctx)
        return name, command, rest

    def invoke(self, ctx):
        """The subcommand, imported, parsed and run; a Ctrl-C before its own handler (`ui.user_errors`) takes
        over (while its modules import) exits 130 with the same one line, not click's "Aborted!" and 1."""
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            click.echo("dlord: interrupted", err=True)
            sys.exit(130)

    def format_commands(self, ctx, formatter):
        rows = [(name, help_) for name, (_, help_) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _refuse_repeated_options(command: click.Command, name: str, args: list[str], parent: click.Context) -> None:
    """An option of one value given twice is a usage error: click keeps the last one without a word, so `stylize
    --content a.bvh --content b.bvh` restyled b alone and `convert -o a.csv -o b.csv` wrote b.csv only."""
    ctx = click.Context(command, info_name=name, parent=parent, resilient_parsing=True)
    _, _, order = command.make_parser(ctx).parse_args(list(args))  # (every occurrence, in order)
    for option in dict.fromkeys(order):
        count = order.count(option)
        if isinstance(option, click.Option) and count > 1 and not (option.multiple or option.count
                                                                   or option.is_flag):
            raise click.UsageError(f"{' / '.join(option.opts)} given {count} times: it takes one value",
                                   ctx=click.Context(command, info_name=name, parent=parent))


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dlord")
def cli():
    """dlord: motion stylization with D-LORD (class / content / aleatoric-uncertainty disentanglement).

    \b
    Tab completion of commands and options: add to ~/.bashrc
      eval "$(_DLORD_COMPLETE=bash_source dlord)"
    (zsh: the same with zsh_source, in ~/.zshrc; fish: _DLORD_COMPLETE=fish_source dlord | source)
    """


def main():
    try:
        cli(prog_name="dlord")
    except SystemExit as done:
        if done.code in (130, 143):  # interrupted: everything was cleaned up while unwinding; leave at once, so
            for stream in (sys.stdout, sys.stderr):  # no thread of a stopped worker pool complains at shutdown
                try:
                    stream.flush()
                except (OSError, ValueError):
                    pass
            os._exit(done.code)
        raise


if __name__ == "__main__":
    main()
