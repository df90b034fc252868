"""Marker / joint positions as CSV: one reader for three variants, one writer.

Variants, told apart by the first lines:
  vicon   Vicon Nexus export, its "Trajectories" section (earlier sections such as Devices are skipped): the
          rate, "Subject:Marker" names every 3rd column, "Frame,Sub Frame,X,Y,Z,...", a units row, then rows
          (empty cells = gaps). Labels are kept whole ("Subject:Marker"), as in the paired C3D. Up axis "z"
          (Vicon lab convention) unless `up_axis=` is given.
  table   a header row of optional index columns (time, frame, sub frame) followed by coordinate columns named
          NAME<sep>x, NAME<sep>y, NAME<sep>z with <sep> one of . _ : or a space - e.g. the Berkeley MHAD skeletal
          CSV "time,Hips.x,Hips.y,Hips.z,...". fps comes from the time column ((n-1) / duration); units and up
          axis, which the table does not say, from the body where it maps (`body_space`; meta["units_guessed"],
          ["up_guessed"]), else unknown and "y".
  dlord   what `write_csv_markers` writes: the table variant ("frame,NAME_x,NAME_y,NAME_z,...") after comment
          lines "# key: value" holding fps, units, up_axis and parents, so a written file re-reads the same.
Options (all variants): fps=, units=, up_axis= override what the file says.

Skeletons: a table whose joint-name set is one of KNOWN_SKELETONS gets that hierarchy, units and up axis
(the MHAD skeletal CSV: 30 joints, cm, Y-up). Other CSVs are unconnected markers (parents = []).
"""
from __future__ import annotations

import csv
import io
import re
import sys
from pathlib import Path

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError
from dlord.formats.files.marker_text import numeric_block, read_text
from dlord.formats.motion import Motion
from dlord.formats.registry import FormatSpec

CSV_VERSION = 1
_INDEX_COLUMNS = {"time", "t", "frame", "frame#", "sub frame", "subframe", "sub_frame"}
_COORDINATE = re.compile(r"^(?P<name>.+?)[._: ](?P<axis>[xyzXYZ])$")

# The Berkeley MHAD skeletal hierarchy (skl_*.bvh, exported as joint positions). Not in the CSV; derived from the
# sample clips: every parent->child distance below is constant to < 0.001 cm over the clip, and the alternatives
# are not (Head-RightShoulder varies by 0.17 cm, so the shoulders hang off spine2, not Neck; spine1-RightUpLeg
# varies, so the legs hang off Hips, not spine). Roll joints sit on the segment between their neighbours.
MHAD_PARENTS = {
    "Hips": None, "spine": "Hips", "spine1": "spine", "spine2": "spine1", "Neck": "spine2", "Head": "Neck",
    **{f"{side}{joint}": parent for side in ("Right", "Left") for joint, parent in (
        ("Shoulder", "spine2"), ("Arm", f"{side}Shoulder"), ("ArmRoll", f"{side}Arm"),
        ("ForeArm", f"{side}ArmRoll"), ("ForeArmRoll", f"{side}ForeArm"), ("Hand", f"{side}ForeArmRoll"),
        ("UpLeg", "Hips"), ("UpLegRoll", f"{side}UpLeg"), ("Leg", f"{side}UpLegRoll"), ("LegRoll", f"{side}Leg"),
        ("Foot", f"{side}LegRoll"), ("ToeBase", f"{side}Foot"))},
}
# frozenset of joint names -> (parent name by joint, units, up axis)
KNOWN_SKELETONS = {frozenset(MHAD_PARENTS): (MHAD_PARENTS, "cm", "y")}


# ------------------------------------------------------------------------------------------------------ reading
def _split_header(line: str, delimiter: str) -> list[str]:
    return [cell.strip() for cell in next(csv.reader([line], delimiter=delimiter))]


def _delimiter(line: str) -> str:
    return "\t" if line.count("\t") > line.count(",") else ","


def _comments(lines: list[str]) -> tuple[dict[str, str], int]:
    """Leading '# key: value' lines -> ({key: value}, index of the first other line)."""
    found, index = {}, 0
    while index < len(lines) and (lines[index].startswith("#") or not lines[index].strip()):
        key, sep, value = lines[index].lstrip("#").partition(":")
        if sep:
            found[key.strip().lower()] = value.strip()
        index += 1
    return found, index


def _parents_from_comment(path: Path, text: str, n_joints: int) -> np.ndarray:
    try:
        parents = np.array([int(v) for v in text.replace(",", " ").split()], dtype=np.int64)
    except ValueError:
        raise FormatError(path, f"'# parents:' holds non-integers: {text[:60]!r}") from None
    if len(parents) != n_joints or np.any((parents < -1) | (parents >= n_joints) | (parents == np.arange(n_joints))):
        raise FormatError(path, f"'# parents:' must list {n_joints} indices in -1..{n_joints - 1}, none its own "
                                f"joint; got {len(parents)}")
    return parents


def _fps_from_time(path: Path, time: np.ndarray) -> float:
    if len(time) < 2:
        raise FormatError(path, "one frame and no '# fps:' line: cannot tell the frame rate (give fps=)")
    steps = np.diff(time)
    if np.any(~np.isfinite(steps)) or np.any(steps <= 0):
        bad = int(np.flatnonzero(~(steps > 0))[0]) + 1
        raise FormatError(path, f"time column does not increase at data row {bad + 1}")
    return float((len(time) - 1) / (time[-1] - time[0]))


def _read_table(path: Path, lines: list[str], fps, units, up_axis) -> Motion:
    comments, start = _comments(lines)
    if start >= len(lines):
        raise FormatError(path, "only comment lines, no header row")
    delimiter = _delimiter(lines[start])
    header = _split_header(lines[start], delimiter)
    while header and not header[-1]:
        header.pop()
    n_index = 0
    while n_index < len(header) and header[n_index].lower() in _INDEX_COLUMNS:
        n_index += 1
    names = []
    for column in range(n_index, len(header), 3):
        triple = [_COORDINATE.match(h) for h in header[column:column + 3]]
        is_triple = len(triple) == 3 and all(triple) and len({m["name"] for m in triple}) == 1
        if not is_triple or [m["axis"].lower() for m in triple] != ["x", "y", "z"]:
            bad = header[column:column + 3]
            raise FormatError(path, f"line {start + 1}: columns {column + 1}-{column + len(bad)} {bad} are not an "
                                    "x, y, z triple named NAME.x / NAME_x (no coordinate columns?)")
        names.append(triple[0]["name"])
    if not names:
        raise FormatError(path, f"line {start + 1}: no coordinate columns (expected NAME.x, NAME.y, NAME.z ...)")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise FormatError(path, f"line {start + 1}: duplicate marker names {', '.join(duplicates)}")
    body = lines[start + 1:]
    while body and not body[-1].strip():
        body.pop()
    if not body:
        raise FormatError(path, "header but no data rows")
    data = numeric_block(path, body, start + 2, len(header), delimiter)
    positions = data[:, n_index:].reshape(len(data), len(names), 3)

    known = KNOWN_SKELETONS.get(frozenset(names))
    parents = np.zeros(0, np.int64)
    meta = {"variant": "dlord" if lines[0].startswith("# dlord markers csv") else "table"}
    if "parents" in comments:
        parents = _parents_from_comment(path, comments["parents"], len(names))
    elif known is not None:
        parent_of, units_known, up_known = known
        parents = np.array([names.index(parent_of[n]) if parent_of[n] else -1 for n in names], np.int64)
        units, up_axis = units or units_known, up_axis or up_known
        meta["skeleton"] = "mhad"
    if fps is None and "fps" in comments:
        try:
            fps = float(comments["fps"])
        except ValueError:
            raise FormatError(path, f"'# fps:' is not a number: {comments['fps']!r}") from None
    lowered = [h.lower() for h in header[:n_index]]
    if fps is None and ("time" in lowered or "t" in lowered):
        fps = _fps_from_time(path, data[:, lowered.index("time" if "time" in lowered else "t")])
    if fps is None:
        raise FormatError(path, "no frame rate: add a '# fps: N' line or a time column, or give fps=")
    units = units or comments.get("units")
    up_axis = up_axis or comments.get("up_axis")
    motion = Motion(positions=positions, joint_names=names, parents=parents, fps=fps, units=units or "unknown",
                    up_axis=_axis(path, up_axis or "y"), source=str(path), meta=meta)
    if units is None or up_axis is None:  # a plain table: what its body says (a Z-up lab's was read Y-up, lying)
        from dlord.formats.body.humanoid import read_body_space

        read_body_space(motion, units=units is None, up=up_axis is None)
    return motion


def _read_vicon(path: Path, lines: list[str], fps, units, up_axis) -> Motion:
    top = next((i for i, line in enumerate(lines) if line.split(",")[0].strip() == "Trajectories"), None)
    if top is None:
        raise FormatError(path, "Vicon export without a 'Trajectories' section (no marker data)")
    if len(lines) < top + 6:
        raise FormatError(path, f"line {top + 1}: Vicon 'Trajectories' section is shorter than its 5 header lines")
    rate_cell = lines[top + 1].split(",")[0].strip()
    try:
        rate = float(rate_cell)
    except ValueError:
        raise FormatError(path, f"line {top + 2}: Vicon rate {rate_cell!r} is not a number") from None
    name_row = _split_header(lines[top + 2], ",")
    axes_row = _split_header(lines[top + 3], ",")
    width = len(axes_row)
    while width and not axes_row[width - 1]:
        width -= 1
    if width < 5 or (width - 2) % 3 or [a.lower() for a in axes_row[:2]] != ["frame", "sub frame"]:
        raise FormatError(path, f"line {top + 4}: expected 'Frame,Sub Frame,X,Y,Z,...', got {axes_row[:5]}")
    names = [name_row[c] if c < len(name_row) else "" for c in range(2, width, 3)]
    if not all(names):
        raise FormatError(path, f"line {top + 3}: marker name missing above column {2 + 3 * names.index('') + 1}")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise FormatError(path, f"line {top + 3}: duplicate marker names {', '.join(duplicates)}")
    unit_cells = [u for u in _split_header(lines[top + 4], ",")[2:width] if u]
    end = top + 5
    while end < len(lines) and lines[end].strip(", \t"):
        end += 1  # a blank line closes the section (Nexus may append more sections)
    if end == top + 5:
        raise FormatError(path, f"line {top + 6}: Vicon 'Trajectories' section has no data rows")
    data = numeric_block(path, lines[top + 5:end], top + 6, width, ",")
    units = units or (unit_cells[0] if unit_cells else "unknown")
    return Motion(positions=data[:, 2:].reshape(len(data), len(names), 3), joint_names=names,
                  parents=np.zeros(0, np.int64), fps=fps or rate, units=units, up_axis=_axis(path, up_axis or "z"),
                  source=str(path), meta={"variant": "vicon", "first_frame": int(np.nan_to_num(data[0, 0]))})


def _axis(path: Path, axis: str) -> str:
    axis = str(axis).strip().lower()
    if axis not in ("x", "y", "z"):
        raise FormatError(path, f"up axis must be x, y or z, got {axis!r}")
    return axis


_VICON_SECTIONS = {"Trajectories", "Devices", "Model Outputs", "Joints", "Segments"}


def _is_vicon(lines: list[str]) -> bool:
    """Nexus exports start with a section name; "Trajectories" may follow other sections."""
    return bool(lines) and lines[0].split(",")[0].strip() in _VICON_SECTIONS


def read_csv_markers(path: Path, *, fps: float | None = None, units: str | None = None,
                     up_axis: str | None = None) -> Motion:
    lines = read_text(path).splitlines()
    read = _read_vicon if _is_vicon(lines) else _read_table
    return read(Path(path), lines, fps, units, up_axis)


def sniff_csv_markers(path: Path) -> bool:
    """True for the three variants (a header with coordinate triples, or a Vicon Trajectories section)."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as handle:
            head = [handle.readline() for _ in range(8)]
    except OSError:
        return False
    if _is_vicon(head):
        return True
    _, start = _comments(head)
    return start < len(head) and any(_COORDINATE.match(h.strip()) for h in head[start].split(_delimiter(head[start])))


# ------------------------------------------------------------------------------------------------------ writing
def _header_lines(motion: Motion) -> str:
    for name in motion.joint_names:
        if "\n" in name or "\r" in name or not name.strip():
            raise FormatError(None, f"marker name {name!r} cannot be a CSV column name")
    out = io.StringIO()
    out.write(f"# dlord markers csv v{CSV_VERSION}\n# fps: {motion.fps!r}\n# units: {motion.units}\n"
              f"# up_axis: {motion.up_axis}\n")
    if len(motion.parents):
        out.write("# parents: " + " ".join(str(int(p)) for p in motion.parents) + "\n")
    csv.writer(out, lineterminator="\n").writerow(
        ["frame"] + [f"{name}_{axis}" for name in motion.joint_names for axis in "xyz"])
    return out.getvalue()


STDOUT_PIECE = 8192  # characters written to stdout at a time (see `_write_rows`)


def _write_rows(motion: Motion, handle, chunk: int = 4096, piece: int | None = None, vicon: bool = False) -> None:
    """Rows as '%.9g' (float32 round-trips exactly); NaN becomes an empty cell. `piece`: write the text at most
    this many characters at a time. On a pipe whose reader leaves (`| head`), one write larger than the pipe holds
    is cut short without an error by Python's buffered writer (measured: 44 of 300 runs exited 0 having written
    part), while writes of 8 KB each get the broken pipe every time. `vicon`: Nexus's frame (from 1) and sub frame
    (0) columns, not dlord's frame (from 0)."""
    flat = np.asarray(motion.positions, np.float32).reshape(motion.n_frames, -1)
    counters = 2 if vicon else 1
    for begin in range(0, motion.n_frames, chunk):
        block = flat[begin:begin + chunk]
        frames = np.arange(begin, begin + len(block))[:, None] + (1 if vicon else 0)
        columns = [frames, np.zeros_like(frames)][:counters]
        buffer = io.StringIO()
        np.savetxt(buffer, np.hstack([*columns, block.astype(np.float64)]),
                   fmt=["%d"] * counters + ["%.9g"] * flat.shape[1], delimiter=",")
        text = buffer.getvalue().replace("nan", "")
        step = piece or len(text) or 1
        for start in range(0, len(text), step):
            handle.write(text[start:start + step])


def _vicon_header(motion: Motion) -> str:
    """A Vicon Nexus "Trajectories" section's five header lines (rate, names, axes, units): what Nexus and Mokka
    read back, and `_read_vicon` too."""
    for name in motion.joint_names:
        if any(c in name for c in ",\n\r") or not name.strip():
            raise FormatError(None, f"marker name {name!r} cannot be a Vicon CSV column name")
    rows = [["Trajectories"], [f"{motion.fps:.10g}"],
            ["", ""] + [cell for name in motion.joint_names for cell in (name, "", "")],
            ["Frame", "Sub Frame"] + ["X", "Y", "Z"] * motion.n_joints,
            ["", ""] + [motion.units] * (3 * motion.n_joints)]
    return "".join(",".join(row) + "\n" for row in rows)


def write_csv_markers(motion: Motion, path) -> None:
    """The dlord variant, or a Vicon Nexus export's layout for a clip read from one (meta["variant"] "vicon":
    restyling a lab's Nexus CSV gives a file its own tools open); path '-' streams to stdout (for pipelines), any
    other path is written atomically. BVH End Sites are written as points "<joint>_End"."""
    from dlord.formats.files.bvh import with_end_sites

    motion = with_end_sites(motion)
    vicon = motion.meta.get("variant") == "vicon"
    header = _vicon_header(motion) if vicon else _header_lines(motion)
    if str(path) == "-":
        sys.stdout.write(header)
        _write_rows(motion, sys.stdout, piece=STDOUT_PIECE, vicon=vicon)
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(header)
        _write_rows(motion, handle, vicon=vicon)


FORMATS = [FormatSpec("csv", ("csv",), reader=read_csv_markers, writer=write_csv_markers, sniff=sniff_csv_markers,
                      description="marker CSV: Vicon Nexus export, NAME.x/NAME_x tables (MHAD skeletal), dlord")]
