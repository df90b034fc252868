"""What `stylize` is asked to do, read from its options (the pairs, the output names, the style weights), and the
line it prints for each file it wrote."""
from __future__ import annotations

import os
import re
import stat
import sys
from pathlib import Path
from typing import NamedTuple

from dlord.formats.errors import refuse_unless_regular, unreadable
from dlord.formats.motion import MIN_SECONDS_TO_LABEL

from .ui import UserError, finite_floats

# Content formats whose output keeps the content's format (a BVH or FBX: on the content's own rig, every joint,
# fingers included); points-only formats dlord reads but does not write (MHAD text, HumanML3D .npy) default to CSV.
OUTPUT_EXTENSIONS = ("bvh", "c3d", "csv", "fbx", "npz", "trc")


def default_output(styles: list[str], content: str) -> str:
    """'<content>_as_<style>[+<style>...].<ext>': B's action performed in A's class (a mix names every style, so
    that it does not take the file of its first style alone); the extension follows B's format (.csv where dlord
    does not write it)."""
    content_ext = Path(content).suffix.lower().lstrip(".")
    ext = content_ext if content_ext in OUTPUT_EXTENSIONS else "csv"
    return f"{Path(content).stem}_as_{'+'.join(Path(style).stem for style in styles)}.{ext}"


def sample_path(path: str, k: int, samples: int) -> str:
    """OUT for one sample, OUT_s0, OUT_s1, ... for several ('-' stays the stream)."""
    if samples == 1 or path == "-":
        return path
    p = Path(path)
    return str(p.with_name(f"{p.stem}_s{k}{p.suffix}"))


class Pair(NamedTuple):
    """One line of a pairs file; `line` is its number, so a message about the pair names where it was written."""

    style: str
    content: str
    out: str | None
    line: int


def read_pairs(source: str) -> list[Pair]:
    """Lines 'style,content[,out]' from a file or '-' (stdin), read as CSV (a cell in double quotes may hold commas
    and spaces, "" is a quote, as a spreadsheet writes them; spaces around a cell, quoted or not, are not part of
    it, as a person writing the file by hand puts them: `"a b.bvh" , c.bvh`); blank lines, '#' comments, a UTF-8
    byte-order mark (a spreadsheet's export), a first line that names the columns ('style,content,out', in any
    order: the lines below are read in it) and an
    empty output cell (the default output name, in the working folder) are taken as they are. A relative path in a
    file is relative to that file's folder, as in a dataset manifest (stdin's and a pipe's, `--pairs <(...)`: to
    the working folder, as the shell that wrote them)."""
    base, name = Path("."), "stdin" if source == "-" else source  # (as the pairs' own messages name it)
    pipe = source != "-" and os.path.exists(source) and stat.S_ISFIFO(os.stat(source).st_mode)
    if source == "-":
        text = sys.stdin.read()
    else:
        if not pipe:
            refuse_unless_regular(source, "a pairs file")  # (a device)
            base = Path(source).parent
        try:
            text = _read_pipe(source) if pipe else Path(source).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"{source}: cannot read the pairs file: {unreadable(exc)}") from None
    pairs, columns = [], None  # (the columns' order: the first line's names, else `_COLUMNS`)
    for number, line in enumerate(text.removeprefix("\ufeff").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:  # (one line at a time: a file name holds no line break, and an error names its line)
            cells = csv_cells(line)
        except ValueError as exc:
            raise UserError(f"{name}: line {number}: {exc} in '{line}'") from None
        if columns is None:
            columns = _columns(cells)
            if columns is not None:
                continue  # the columns' names
            columns = list(_COLUMNS)
        if len(cells) == len(columns) + 1 and not cells[-1]:
            cells = cells[:-1]  # a spreadsheet's empty last cell
        named = dict(zip(columns, cells))  # (in the order the first line gave)
        if named.get("out") == "":
            del named["out"]  # an empty output cell: the default output
        if len(cells) > len(columns) or not {"style", "content"} <= set(named) or not all(named.values()):
            raise UserError(f"{name}: line {number}: expected '{','.join(columns)}', got '{line}'")
        out = named.get("out")
        pairs.append(Pair(_style_beside(base, named["style"]), _beside(base, named["content"]),
                          _beside(base, out) if out else None, number))
    if not pairs:
        raise UserError(f"{name}: no pairs{' (a pipe that nothing was writing to)' if pipe else ''}")
    return pairs


def _read_pipe(path: str) -> str:
    """A pipe's text to its end, opened without waiting for a writer: a named pipe that nothing writes to reads as
    empty (its open() waited for ever), a pipe being written (`<(printf ...)`) as all that is written."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    os.set_blocking(fd, True)  # (a read waits for the writer's lines, and ends when no writer is left)
    with open(fd) as pipe:
        return pipe.read()


_COLUMNS = ("style", "content", "out")  # a pairs file's, unless its first line names them in another order


def _columns(cells: list[str]) -> list[str] | None:
    """A pairs file's first line as the names of its columns, in any order ('content,style,output'), or None."""
    names = [{"output": "out"}.get(cell.lower(), cell.lower()) for cell in cells]
    if len(names) > 2 and not names[-1]:  # (a spreadsheet's empty last cell)
        names = names[:-1]
    if any(n not in _COLUMNS for n in names) or len(set(names)) < len(names) or not {"style", "content"} <= set(names):
        return None
    return names


def _beside(base: Path, cell: str) -> str:
    """A pairs file's path `cell` as the command opens it (relative to the file's folder `base`; '-' the stream)."""
    return cell if cell == "-" or base == Path(".") or Path(cell).is_absolute() else str(base / cell)


def _style_beside(base: Path, cell: str) -> str:
    """A style cell: a clip beside the pairs file, or a style name (no folder, no extension) kept as it is."""
    path = _beside(base, cell)
    is_name = Path(cell).name == cell and not Path(cell).suffix
    return cell if is_name and not Path(path).is_file() else path


_CELL = re.compile(r'\s*(?:"((?:[^"]|"")*)"|([^,"][^,]*|))\s*(,|$)')


def csv_cells(line: str) -> list[str]:
    """One CSV line's cells, each without the spaces around it: a quoted cell holds commas and spaces ("" is a
    quote; a quote inside a cell that does not start with one is itself); ValueError for an unclosed quote or text
    after a closing one (`"a"b`), so that neither is taken for a file name. (The csv module refuses a space between
    a closing quote and its comma.)"""
    cells, at = [], 0
    while True:
        match = _CELL.match(line, at)
        if match is None:
            rest = line[at:].lstrip()
            raise ValueError("unclosed quote" if rest[1:].count('"') % 2 == 0 else "text after a closing quote")
        quoted, plain, end = match.groups()
        cells.append(quoted.replace('""', '"') if quoted is not None else plain.strip())
        if not end:
            return cells
        at = match.end()


def parse_weights(text: str, n: int) -> list[float]:
    """--weights 'W1,W2,..': one finite, non-negative number per --style clip, with a positive sum; returned as the
    shares of that sum (weights are relative: 1e308,1e308 is 1,1, whose sum of the given values overflows)."""
    values = finite_floats(text, "--weights")
    if len(values) != n:
        raise UserError(f"--weights: {len(values)} weights for {n} --style clips")
    if any(v < 0 for v in values) or max(values) == 0:
        raise UserError("--weights: weights must be non-negative with a positive sum")
    relative = [v / max(values) for v in values]
    return [r / sum(relative) for r in relative]


def mesh_warning(out: str, content) -> str | None:
    """The line a user is warned with where an FBX is written from an FBX holding meshes (a character's skin), which
    dlord's FBX does not carry, else None."""
    meshes = (content.meta or {}).get("meshes", 0)
    if not meshes or Path(str(out)).suffix.lower() != ".fbx":
        return None
    return (f"{out}: the skeleton and its animation only: " + ("the mesh" if meshes == 1 else f"the {meshes} meshes")
            + f" of {content.source} (its skin) {'is' if meshes == 1 else 'are'} not written; import the take onto "
            "your character")


def spot_warning(info: dict, content: str) -> str | None:
    """The line a user is warned with where an output leaves its content's spot (`leaves_the_spot`), else None."""
    if not info.get("leaves_the_spot"):
        return None
    return (f"{info['path']}: its content stays within {info['content_reach_m']:.1f} m of where it starts, the "
            f"output goes {info['reach_m']:.1f} m from it: an action the model does not know reads as one that travels "
            f"('dlord encode {content}' shows the action it reads)")


def written_line(info: dict, duration_option: bool = False) -> str:
    """'wrote OUT: frames, rate, joints[, IK fit error][, the stance foot's slide]' for one written output;
    `duration_option`: the command takes --duration, which an output far longer or shorter than its content clip
    is pointed to (a 2.4-s lab walk restyled elderly lasts the style's 11.1 s)."""
    line = f"wrote {info['path']}: {info['frames']} frames at {info['fps']:g} fps, {info['joints']} joints"
    seconds, content = info.get("seconds"), info.get("content_seconds")
    if info.get("duration") == "predicted" and content and content >= MIN_SECONDS_TO_LABEL and \
            not 2 / 3 <= seconds / content <= 3 / 2:  # (a pose has no length to compare with: it was warned of)
        line += f" ({seconds:.1f} s from a {content:.1f}-s content clip: " + (
            f"its {info['repetitions']} repetitions, each at the style's duration for the action)"
            if "repetitions" in info else
            f"restyled in {info['pieces']} pieces, at the style's tempo)" if info.get("pieces", 1) > 1 else
            "the style's duration for the action" +
            (f"; --duration content keeps its {content:.1f} s)" if duration_option else ")"))
    if "ik_error_mean_cm" in info:
        line += f", IK fit error mean {info['ik_error_mean_cm']:.2g} cm, max {info['ik_error_max_cm']:.2g} cm"
    elif "ik_error_mean" in info:
        line += f", IK fit error mean {info['ik_error_mean']:.3g}, max {info['ik_error_max']:.3g} (file units)"
    if "skeleton_why" in info:
        line += f", body: {info['skeleton']}" + (" (auto)" if info["skeleton_why"].startswith("auto") else "")
    if "au_why" in info:
        line += f", AU: {info['au']}" + (" (auto)" if info["au_why"].startswith("auto") else "")
    if "transfer_why" in info:
        line += f", transfer: {info['transfer']}" + (" (auto)" if info["transfer_why"].startswith("auto") else "")
    if info.get("contact_frames") == 0:  # (not '0 -> 0 per contact frame': feet that never stop are not locked)
        line += ", feet: no contact found, none locked"
    if "stance_slide" in info:  # (what a viewer sees; the skate per contact frame cannot see a foot never found)
        content = info.get("content_stance_slide")
        line += f", stance foot slides {info['stance_slide']:.2f} m/s" + (
            f" (content {content:.2f})" if content is not None else "")
    elif "skate_before" in info and info.get("contact_frames") != 0:
        line += f", foot skate {info['skate_before']:.3g} -> {info['skate_after']:.3g} per contact frame"
    return line
