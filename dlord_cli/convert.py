"""`dlord convert IN... (-o OUT | --to FORMAT [--out-dir DIR])`: batch conversion via formats.read / formats.write.

One line per file written on stdout (pipe-friendly); bad files are named on stderr and make the exit status 1.
"""
from __future__ import annotations

from pathlib import Path

import click

from .jobs import mesh_warning
from .ui import (UserError, check_outputs, folder_not_stdout, force_option, os_error_message, progress, reading_options,
                 stdin_paths, user_errors, warn)


def _output_for(path: Path, fmt: str, out_dir: Path | None) -> Path:
    from dlord.formats.registry import get

    ext = get(fmt).extensions[0]
    return (out_dir or path.parent) / f"{path.stem}.{ext}"


def _check_writable(fmt: str) -> None:
    """--to of an unknown format or of one dlord only reads (mhad-txt, npy-joints) is refused before any file, naming
    the formats it writes (it failed once a file, and offered formats it cannot write)."""
    from dlord.formats.registry import formats

    spec = formats().get(fmt.lower())
    if spec is None or spec.writer is None:
        writable = ", ".join(sorted(name for name, known in formats().items() if known.writer is not None))
        what = "unknown format" if spec is None else "a format dlord reads but does not write"
        raise UserError(f"--to {fmt}: {what} (--to takes {writable})")


def _convert_one(src: Path, dst: str | Path, fmt: str | None, read_options) -> None:
    from dlord import formats
    from dlord.formats.registry import for_path

    spec = for_path(dst if str(dst) != "-" else "stdout.csv", want="writer", format=fmt)
    if spec.name == "bvh" and str(dst) != "-" and src.is_file() and for_path(src, want="reader").name == "bvh":
        from dlord.formats.files.bvh import convert_bvh

        if convert_bvh(src, dst):  # BVH to BVH: the same text as reading and writing, streamed block by block
            return
    # NPZ holds positions only; the other writers use a BVH's channels (BVH, FBX, glTF) or its End Sites (point files)
    motion = read_options.read(src, channels=spec.name != "npz")
    if spec.name in ("bvh", "fbx") and motion.skeleton is None:
        raise formats.FormatError(src, f"cannot write {spec.name.upper()} from a marker / joint-position file: it "
                                       "holds no joint rotations (convert writes BVH and FBX from BVH or FBX)")
    formats.write(motion, dst, format=fmt if str(dst) != "-" else (fmt or "csv"))
    if spec.name == "fbx" and (skin := mesh_warning(dst, motion)):
        warn(skin)


@click.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output", help="Output file (one input only); '-' streams CSV to stdout.")
@click.option("--to", "fmt", help="Output format name (bvh, c3d, csv, fbx, glb, npz, trc), for batches.")
@click.option("--out-dir", type=click.Path(file_okay=False), callback=folder_not_stdout,
              help="Folder for --to outputs (default: beside each input).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar (shown on a terminal for 8 files or more).")
@force_option
@reading_options
@user_errors
def command(inputs, output, fmt, out_dir, quiet, force, read_options):
    """Convert motion files; IN may be '-' (one path per line on stdin)."""
    paths: list[Path] = []
    for item in inputs:
        if item == "-":
            paths += [Path(line) for line in stdin_paths()]
        else:
            paths.append(Path(item))
    if output is None and fmt is None:
        raise UserError("give -o OUT (one input) or --to FORMAT (any number of inputs)")
    if output is not None and len(paths) != 1:
        raise UserError(f"-o takes exactly one input, got {len(paths)}; use --to FORMAT [--out-dir DIR]")
    if out_dir and output:
        raise UserError("--out-dir goes with --to, not with -o")
    if fmt and output:  # (-o z.csv --to c3d wrote C3D data into z.csv)
        raise UserError("--to goes with batches; -o OUT takes its format from its extension ('-': CSV)")
    if fmt:
        _check_writable(fmt)
    if not paths:
        raise UserError("no input files")
    outputs = [output if output is not None else _output_for(src, fmt, Path(out_dir) if out_dir else None)
               for src in paths]
    check_outputs(paths, outputs, made_from=paths, force=force)
    failed = 0
    with progress(quiet or len(paths) < 8) as bar:
        task = bar.add_task("convert", total=len(paths), info="", unit="files")
        for src, dst in zip(paths, outputs):
            bar.update(task, advance=1, info=src.name)
            error = _convert_reporting(src, dst, fmt, read_options)
            if error and len(paths) == 1:  # (one file: its reason is the error, not a count of one)
                raise UserError(error)
            if error:
                warn(error)
                failed += 1
    if failed:
        raise UserError(f"{failed} of {len(paths)} file(s) failed")


def _convert_reporting(src: Path, dst, fmt: str | None, read_options) -> str | None:
    """Convert one file of a batch: None when written (its path on stdout), else the one line that says why not
    (one bad file never stops the batch)."""
    try:
        _convert_one(src, dst, fmt, read_options)
    except BrokenPipeError:
        raise
    except Exception as exc:  # FormatError is the usual one
        from dlord.formats.errors import FormatError

        if isinstance(exc, FormatError):
            text = str(exc)
        elif isinstance(exc, OSError):
            text = os_error_message(exc) if exc.filename else f"{dst}: {os_error_message(exc)}"
        else:
            text = f"{src}: {type(exc).__name__}: {exc}"
        return " ".join(text.split())
    if str(dst) != "-":
        click.echo(str(dst))
    return None
