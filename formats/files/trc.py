"""TRC marker files (Motion Analysis / OpenSim): tab- or comma-separated, LF or CRLF.

Layout: "PathFileType ...", a key row (DataRate, CameraRate, NumFrames, NumMarkers, Units, ...), its value row,
the names row ("Frame#, Time, name, , , name, ...") and the axis row ("X1, Y1, Z1, ..."), then data rows (blank
rows skipped). Empty cells, and cells a short row leaves out, are missing samples (NaN).

Rules, because real files disagree with their own headers:
- NumFrames is not trusted: the rows present are read, and fewer rows than promised is "truncated" - a
  FormatError unless `allow_truncated=True`, which returns the rows and sets meta["truncated"] = (promised,
  found) (the same rule as C3D).
- NumMarkers (or the names row, where that is longer) sets the column layout; markers without a name in the
  names row are called "Marker<k>" (1-based). Cells past the layout (trajectories some writers append unlabelled) are dropped and the number of rows that
  had any is kept in meta["undeclared_rows"].
- fps from DataRate; up axis: `up_axis=` when given, else an `UpAxis` header cell (x, y or z: what `write_trc`
  records), else the axis a humanoid's head (a lower-body marker set: its pelvis) stands above its feet along
  where the markers map (`body_space`: OpenSim-prepared TRCs are Y-up), else "z" (the lab frame of the C3D the
  TRC came from); meta["up_guessed"] when it was detected.
- the joint tree from a `Parents` header cell (each marker's parent index, comma-separated, -1 for a root), which
  `write_trc` adds for a rig (a BVH's joints and End Sites) after the standard cells; without a valid one the
  markers are unconnected (parents = []).
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError
from dlord.formats.files.marker_text import numeric_block, read_text
from dlord.formats.files.read_options import truncated
from dlord.formats.motion import Motion, in_lab_units, recorded_tree
from dlord.formats.registry import FormatSpec


MAX_MARKERS = 10_000  # a sanity bound: a corrupt NumMarkers must not allocate gigabytes


def _cells(line: str, delimiter: str) -> list[str]:
    return [cell.strip() for cell in line.split(delimiter)]


def read_trc(path: Path, *, allow_truncated: bool = False, up_axis: str | None = None,
             units: str | None = None) -> Motion:
    path = Path(path)
    lines = read_text(path).splitlines()
    if not lines[0].startswith("PathFileType"):
        raise FormatError(path, "not a TRC file: line 1 does not start with 'PathFileType'")
    if len(lines) < 5:
        raise FormatError(path, f"TRC header needs 5 lines, the file has {len(lines)}")
    delimiter = "\t" if "\t" in lines[0] else ","
    keys, values = _cells(lines[1], delimiter), _cells(lines[2], delimiter)
    if len(values) != len(keys):  # doubled tabs between values (OpenSim's Rajagopal walk): pair the filled cells
        keys, values = [k for k in keys if k], [v for v in values if v]
    header = {k: v for k, v in zip(keys, values) if k}

    def number(key: str, kind=float):
        try:
            return kind(float(header[key]))
        except KeyError:
            raise FormatError(path, f"line 2: TRC header has no {key}") from None
        except (ValueError, OverflowError):
            raise FormatError(path, f"line 3: {key} {header[key]!r} is not a number") from None

    fps, promised, n_markers = number("DataRate"), number("NumFrames", int), number("NumMarkers", int)
    named = _cells(lines[3], delimiter)[2::3]
    while named and not named[-1]:
        named.pop()
    n_markers = max(n_markers, len(named))  # a names row longer than NumMarkers wins
    if not 0 < fps < 1e6 or not 0 < n_markers <= MAX_MARKERS:
        raise FormatError(path, f"line 3: DataRate {fps:g} or NumMarkers {n_markers} out of range")
    names = [(named[k] if k < len(named) else "") or f"Marker{k + 1}" for k in range(n_markers)]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise FormatError(path, f"line 4: duplicate marker names {', '.join(duplicates)}")

    width = 2 + 3 * n_markers
    body, first = lines[5:], 6
    while body and not body[0].strip(delimiter + " "):  # the blank separator row(s) after the header
        body, first = body[1:], first + 1
    while body and not body[-1].strip(delimiter + " "):
        body = body[:-1]
    undeclared = sum(1 for line in body if any(c.strip() for c in line.split(delimiter)[width:]))
    data = numeric_block(path, body, first, width, delimiter, pad_short=True, drop_long=True)
    meta = {"undeclared_rows": undeclared} if undeclared else {}
    if len(data) < promised:
        if not allow_truncated or not len(data):
            raise FormatError(path, truncated(promised, len(data)))
        meta["truncated"] = (promised, len(data))
    if not len(data):
        raise FormatError(path, "no data rows")
    if up_axis not in ("x", "y", "z", None):
        raise FormatError(path, f"up_axis must be x, y or z, got {up_axis!r}")
    tree = recorded_tree(header["Parents"].split(","), n_markers) if header.get("Parents") else None
    recorded_up = header.get("UpAxis", "").lower()
    up_axis = up_axis or (recorded_up if recorded_up in ("x", "y", "z") else None)
    motion = Motion(positions=data[:, 2:].reshape(len(data), n_markers, 3), joint_names=names,
                    parents=tree if tree is not None else np.zeros(0, np.int64), fps=fps,
                    units=units or header.get("Units", "unknown") or "unknown",
                    up_axis=up_axis or "z", source=str(path), meta=meta)
    if up_axis is None:
        from dlord.formats.body.humanoid import read_body_space

        read_body_space(motion, units=False, up=True)
    return motion


def write_trc(motion: Motion, path) -> None:
    """Tab-separated TRC, missing samples as empty cells; positions as '%.6f'; BVH End Sites as points. After the
    standard header cells an `UpAxis` cell (TRC has no field for it: a Y-up clip no humanoid rule maps re-read
    Z-up, lying down) and a rig's joint tree in a `Parents` cell (comma-separated, no spaces: OpenSim splits cells
    at spaces and tabs), so a rig re-reads connected and standing. The rates carry the digits the Time column is
    computed with (a BVH's 120.00048 fps written as '120' re-read at another rate than its times). Positions in a
    unit other tools do not know (a dataset's own, "xia") in mm (`in_lab_units`)."""
    from dlord.formats.files.bvh import with_end_sites

    if str(path) == "-":
        raise FormatError(path, "TRC is written to files only; use csv for stdout")
    motion = in_lab_units(with_end_sites(motion))  # a Units cell other tools read ("xia" in mm)
    for name in motion.joint_names:
        if any(ch in name for ch in "\t\r\n"):
            raise FormatError(path, f"marker name {name!r} cannot be a TRC column name")
    n_frames, n_markers = motion.n_frames, motion.n_joints
    tree = recorded_tree(motion.parents, n_markers)
    extra_keys, extra_values = ["UpAxis"], [motion.up_axis]
    if tree is not None:
        extra_keys, extra_values = extra_keys + ["Parents"], extra_values + [",".join(str(int(p)) for p in tree)]
    rate = f"{motion.fps:.12g}"
    head = [
        "\t".join(["PathFileType", "4", "(X/Y/Z)", os.path.basename(str(path))]),
        "\t".join(["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                   "OrigDataStartFrame", "OrigNumFrames"] + extra_keys),
        "\t".join([rate, rate, str(n_frames), str(n_markers), motion.units, rate, "1", str(n_frames)] + extra_values),
        "\t".join(["Frame#", "Time"] + [cell for name in motion.joint_names for cell in (name, "", "")]),
        "\t".join(["", ""] + [f"{axis}{k + 1}" for k in range(n_markers) for axis in "XYZ"]),
        "",
    ]
    frames = np.arange(n_frames)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as handle:
        handle.write("\n".join(head) + "\n")
        flat = np.asarray(motion.positions, np.float64).reshape(n_frames, -1)
        table = np.hstack([frames[:, None] + 1, frames[:, None] / float(rate), flat])
        buffer = io.StringIO()
        np.savetxt(buffer, table, fmt=["%d", "%.6f"] + ["%.6f"] * flat.shape[1], delimiter="\t")
        handle.write(buffer.getvalue().replace("nan", ""))


def sniff_trc(path: Path) -> bool:
    try:
        with open(path, "rb") as handle:
            return handle.read(12) == b"PathFileType"
    except OSError:
        return False


FORMATS = [FormatSpec("trc", ("trc",), reader=read_trc, writer=write_trc, sniff=sniff_trc,
                      description="TRC marker trajectories (Motion Analysis / OpenSim)")]
