"""C3D marker files: ezc3d (py-c3d for SGI/MIPS files) in a child process, with truncation checks.

Why a child process: ezc3d can crash with SIGSEGV on a corrupt parameter section (measured: one flipped byte in a
valid file is enough), which would kill the whole batch. Each file is parsed in a child process
(`dlord.formats.files.isolated`: forked where possible, which also works inside daemonic pool workers) that sends
the arrays back through a pipe; a crash or a hang fails only that file with a FormatError.

What the reader returns:
- points whose residual is negative are missing (NaN). No sample file writes 0,0,0 for missing samples with a
  valid residual, so exact zeros are kept unless `zero_is_missing=True`.
- labels from POINT:LABELS, LABELS2, ... (the first POINT:USED of them); blank labels become "point<N>" and
  repeated labels get "_2", "_3" so names stay unique.
- by default only markers: points named in the model-output groups that POINT:TYPE_GROUPS lists (Plug-in-Gait
  ANGLES, FORCES, MOMENTS, POWERS, ...; the standard group names when TYPE_GROUPS is absent; Plug-in Gait's
  CentreOfMass and CentreOfMassFloor, in none) are dropped and
  listed in meta["excluded_points"]. `markers="all"` keeps every point, a list of labels keeps those, in order.
- fps from POINT:RATE, units from POINT:UNITS, up axis from POINT:Y_SCREEN where the file has it (what
  `write_c3d` writes), else the one its markers stand along where they map (`body_space`, as the TRC reader;
  meta["up_guessed"]), else "z" (the C3D lab convention), unless `up_axis=` is given.
- the joint tree from POINT:DLORD_PARENTS (DLORD_PARENTS2, ... past 255 points, as LABELS2), which `write_c3d`
  records for a rig (a BVH's joints and End Sites): each point's parent index, -1 for a root. A file without a
  valid one holds unconnected markers (parents = []).
- ezc3d parses first; on any ezc3d failure (an exception, a crash, or more than EZC3D_TIMEOUT_S) py-c3d reads
  the file and meta["fallback"] keeps ezc3d's reason.
- a file holding fewer frames than its header promises raises FormatError ("truncated: ..."), or with
  `allow_truncated=True` returns the frames present and meta["truncated"] = (promised, found). Past 65535 frames
  the count is TRIAL:ACTUAL_END_FIELD's (py-c3d reads those frames where ezc3d reads fewer or more).
"""
from __future__ import annotations

import functools
import os
import struct
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError
from dlord.formats.files.isolated import parse_isolated
from dlord.formats.files.read_options import truncated
from dlord.formats.motion import Motion, in_lab_units, recorded_tree
from dlord.formats.registry import FormatSpec

DEFAULT_TIMEOUT_S = 120.0
EZC3D_TIMEOUT_S = 5.0  # then py-c3d tries (BKINtechnologies.c3d: ~25 s in ezc3d before it fails, 1.4 s in py-c3d)
_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}
# Parameter names under POINT that list model outputs stored as points (used when TYPE_GROUPS is absent).
_STANDARD_TYPE_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
# model outputs a file lists in no group: Plug-in Gait's centre of mass and its floor projection, which a restyled
# body's markers carried on a segment (the floor point off the floor)
_UNGROUPED_OUTPUTS = ("centreofmass", "centreofmassfloor", "centerofmass", "centerofmassfloor")


# ---------------------------------------------------------------------------------------------- the child's work
def _processor(path: Path) -> str:
    """Processor type from the parameter section header; also the cheap 'is this a C3D at all' check."""
    with open(path, "rb") as handle:
        header = handle.read(512)
        if len(header) < 512:
            raise FormatError(path, f"not a C3D file: {len(header)} bytes, shorter than the 512-byte header")
        if header[1] != 0x50:
            raise FormatError(path, "not a C3D file: header byte 2 is not 0x50")
        handle.seek(512 * (max(header[0], 1) - 1))
        parameter_header = handle.read(4)
    if len(parameter_header) < 4:
        raise FormatError(path, f"truncated: parameter section (block {header[0]}) lies past the end of the file")
    code = parameter_header[3]
    if code not in _PROCESSORS:
        raise FormatError(path, f"not a C3D file: unknown processor type {code} in the parameter section")
    return _PROCESSORS[code]


def _continued(values_by_name: dict[str, list], name: str, used: int) -> list:
    """A POINT parameter continued past 255 values (LABELS, LABELS2, LABELS3, ...; DLORD_PARENTS, ...): its parts
    joined and cut to `used` entries."""
    values = list(values_by_name.get(name, []))
    k = 2
    while f"{name}{k}" in values_by_name:
        values += values_by_name[f"{name}{k}"]
        k += 1
    return values[:used]


def _type_groups(values_by_name: dict[str, list[str]]) -> dict[str, list[str]]:
    """{group parameter name: labels} for the model-output groups (TYPE_GROUPS pairs are (parameter, type))."""
    listed = [str(v).strip().upper() for v in values_by_name.get("TYPE_GROUPS", [])]
    names = listed[0::2] if listed else [g for g in _STANDARD_TYPE_GROUPS if g in values_by_name]
    return {g: [str(s).strip() for s in values_by_name.get(g, [])] for g in names}


def _parse_ezc3d(path: Path) -> dict:
    import ezc3d

    c3d = ezc3d.c3d(str(path))
    point = c3d["parameters"]["POINT"]
    used = int(np.asarray(point["USED"]["value"]).reshape(-1)[0])
    strings = {k: list(v["value"]) for k, v in point.items() if k != "__METADATA__" and isinstance(v, dict)
               and len(v.get("value", [])) and isinstance(v["value"][0], str)}
    tree = {k: np.asarray(v["value"], np.float64).reshape(-1).tolist() for k, v in point.items()
            if k.startswith("DLORD_PARENTS") and isinstance(v, dict) and len(v.get("value", []))
            and not isinstance(v["value"][0], str)}
    xyz = np.asarray(c3d["data"]["points"][:3], dtype=np.float64).transpose(2, 1, 0)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"][0], dtype=np.float64).T
    analog = c3d["parameters"].get("ANALOG", {})
    analog_used = int(np.asarray(analog.get("USED", {}).get("value", [0])).reshape(-1)[0]) if analog else 0
    rate = float(np.asarray(point["RATE"]["value"]).reshape(-1)[0])
    analog_rate = float(np.asarray(analog.get("RATE", {}).get("value", [0])).reshape(-1)[0]) if analog_used else 0
    return dict(
        xyz=xyz, residuals=residuals, used=used, strings=strings, tree=tree, rate=rate,
        scale=float(np.asarray(point["SCALE"]["value"]).reshape(-1)[0]),
        data_start=int(np.asarray(point["DATA_START"]["value"]).reshape(-1)[0]),
        analog_per_frame=analog_used * (int(round(analog_rate / rate)) if rate else 0),
        trial_fields=_trial_fields(c3d["parameters"].get("TRIAL", {})), parser="ezc3d",
    )


def _parse_pyc3d(path: Path) -> dict:
    import c3d as pyc3d

    with open(path, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # py-c3d warns (instead of failing) at an early end of file; checked below
        reader = pyc3d.Reader(handle)
        frames = [points[:, :4].astype(np.float64) for _, points, _ in reader.read_frames(copy=True)]
        group = reader.get("POINT")
        strings, tree = {}, {}
        for name, param in group.param_items() if group is not None else []:
            if param.bytes_per_element == -1:  # character parameters: one string, or a column of them
                values = [param.string_value] if len(param.dimensions) <= 1 else param.string_array
                strings[name.upper()] = [str(v) for v in np.asarray(values).reshape(-1)]
            elif name.upper().startswith("DLORD_PARENTS") and param.bytes_per_element in (1, 2, 4):
                values = getattr(param, {1: "int8_array", 2: "int16_array", 4: "float_array"}[param.bytes_per_element])
                tree[name.upper()] = np.asarray(values, np.float64).reshape(-1).tolist()
        data = np.stack(frames) if frames else np.zeros((0, reader.point_used, 4))
        return dict(
            xyz=data[:, :, :3], residuals=data[:, :, 3], used=int(reader.point_used), strings=strings, tree=tree,
            rate=float(reader.point_rate), scale=float(reader.point_scale), data_start=int(reader.header.data_block),
            analog_per_frame=int(reader.analog_used) * int(reader.analog_per_frame),
            trial_fields=_trial_fields({name: {"value": reader.get(f"TRIAL:{name}").uint16_array}
                                        for name in ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD")
                                        if reader.get(f"TRIAL:{name}") is not None}),
            parser="py-c3d",
        )


def _trial_fields(trial: dict) -> tuple[int, int] | None:
    """TRIAL:ACTUAL_START_FIELD / END_FIELD (two 16-bit words each): the frame range past 65535 frames."""
    try:
        start, end = (np.asarray(trial[name]["value"]).astype(np.int64) & 0xFFFF
                      for name in ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD"))
        return int(start[0] + 65536 * start[1]), int(end[0] + 65536 * end[1])
    except (KeyError, IndexError, TypeError):
        return None


def _header_frames(path: Path, processor: str, trial_fields: tuple[int, int] | None) -> tuple[int, int]:
    """(first frame, frames promised) from the file's own header: ezc3d rewrites its copy to what it read."""
    with open(path, "rb") as handle:
        header = handle.read(512)
    first, last = struct.unpack((">" if processor == "MIPS" else "<") + "HH", header[6:10])
    if trial_fields is not None and trial_fields[1] > last:  # the header's 16-bit words overflowed
        first, last = trial_fields
    return first, last - first + 1


def _parse(path: Path, parser: str | None = None) -> dict:
    """Everything the reader needs, as plain picklable data (runs in the child). `parser`: "ezc3d", "py-c3d", or
    None for the processor's default (py-c3d for SGI/MIPS files, which ezc3d refuses)."""
    processor = _processor(path)
    parser = parser or ("py-c3d" if processor == "MIPS" else "ezc3d")
    parsed = _parse_pyc3d(path) if parser == "py-c3d" else _parse_ezc3d(path)
    parsed["first_frame"], parsed["promised"] = _header_frames(path, processor, parsed.pop("trial_fields"))
    parsed["processor"] = processor
    parsed["file_size"] = os.path.getsize(path)
    parsed["xyz"] = parsed["xyz"].astype(np.float32)  # half the bytes through the pipe; Motion is float32 anyway
    parsed["invalid"] = parsed.pop("residuals") < 0
    return parsed


def _parse_with_fallback(path: Path, isolate: bool, timeout: float, ezc3d_timeout: float) -> dict:
    """ezc3d first (within `ezc3d_timeout`), then py-c3d on any ezc3d failure: real files that ezc3d refuses
    ("OFFSET parameter is not an INT") or takes tens of seconds over are read by py-c3d in about a second."""
    parsers = ["py-c3d"] if _processor(path) == "MIPS" else ["ezc3d", "py-c3d"]
    failures = []
    for parser in parsers:
        try:
            if isolate:
                limit = min(timeout, ezc3d_timeout) if parser == "ezc3d" else timeout
                parsed = parse_isolated(functools.partial(_parse, parser=parser), path, limit)
            else:
                parsed = _parse_in_process(path, parser)
        except FormatError as exc:
            failures.append(f"{parser}: {exc.reason}")
            continue
        read = len(parsed["xyz"])
        if parser == "ezc3d" and read < parsed["promised"] <= _frames_held(path, parsed, parsed["promised"]):
            failures.append(f"ezc3d: read {read} of the {parsed['promised']} frames the file holds")  # (past 65535)
            continue
        if failures:
            parsed["fallback"] = failures[0]
        return parsed
    raise FormatError(path, "; ".join(failures))


def _parse_in_process(path: Path, parser: str) -> dict:
    try:
        return _parse(path, parser)
    except FormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - ezc3d raises RuntimeError / IOError of its own
        raise FormatError(path, f"not a valid C3D file ({type(exc).__name__}: {exc})") from None


# --------------------------------------------------------------------------------------------------- the reader
def unique_labels(labels: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for i, label in enumerate(labels):
        label = label or f"point{i + 1}"
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label}_{seen[label]}")
    return out


def _units(strings: dict) -> str:
    raw = (strings.get("UNITS") or ["unknown"])[0].strip().lower()
    return {"millimeters": "mm", "millimetres": "mm", "meters": "m", "metres": "m", "centimeters": "cm"}.get(
        raw, raw or "unknown")


def _screen_up(strings: dict) -> str | None:
    """The up axis POINT:Y_SCREEN names ("+Y" -> "y"), None where it names none."""
    axis = (strings.get("Y_SCREEN") or [""])[0].strip().lstrip("+-").lower()
    return axis if axis in ("x", "y", "z") else None


def read_c3d(path: Path, *, markers: str | list[str] | None = None, up_axis: str | None = None,
             allow_truncated: bool = False, zero_is_missing: bool = False, isolate: bool = True,
             timeout: float = DEFAULT_TIMEOUT_S, ezc3d_timeout: float = EZC3D_TIMEOUT_S) -> Motion:
    """Read marker trajectories; see the module docstring for the rules. `isolate=False` parses in-process."""
    path = Path(path)
    if up_axis not in (None, "x", "y", "z"):
        raise FormatError(path, f"up_axis must be x, y or z, got {up_axis!r}")
    _processor(path)  # reject non-C3D files before starting a parser
    parsed = _parse_with_fallback(path, isolate, timeout, ezc3d_timeout)
    used = parsed["used"]
    if not np.isfinite(parsed["scale"]):
        raise FormatError(path, f"POINT:SCALE is {parsed['scale']}: it must be a finite number")
    if used == 0:
        raise FormatError(path, "no 3D points in this C3D file (POINT:USED is 0)")
    xyz, missing = parsed["xyz"], parsed["invalid"]
    if xyz.shape[1] != used:
        raise FormatError(path, f"POINT:USED is {used} but {xyz.shape[1]} points were read")
    missing |= ~np.isfinite(xyz).all(axis=2)  # gaps, as the writers and the other readers treat them
    if zero_is_missing:
        missing |= np.all(xyz == 0, axis=2)
    xyz[missing] = np.nan

    meta = {"parser": parsed["parser"], "processor": parsed["processor"],
            "storage": "float" if parsed["scale"] < 0 else "int", "first_frame": parsed["first_frame"]}
    if "fallback" in parsed:
        meta["fallback"] = parsed["fallback"]
    if len(xyz) > parsed["promised"] > 0xFFFF:  # ezc3d reads a long file (its count in TRIAL:ACTUAL_END_FIELD) to
        xyz = xyz[:parsed["promised"]]  # its end, the zeros that pad its last block too: frames at the origin
    found = _frames_held(path, parsed, len(xyz))
    if found < parsed["promised"]:
        if not allow_truncated or not found:
            raise FormatError(path, truncated(parsed["promised"], found))
        meta["truncated"] = (parsed["promised"], found)
        xyz = xyz[:found]

    labels = unique_labels([str(v).strip() for v in _continued(parsed["strings"], "LABELS", used)])
    labels += [f"point{i + 1}" for i in range(len(labels), used)]
    groups = _type_groups(parsed["strings"])
    model_outputs = {label for names in groups.values() for label in names} | {
        label for label in labels if label.rsplit(":", 1)[-1].lower() in _UNGROUPED_OUTPUTS}
    if markers is None:
        keep = [i for i, label in enumerate(labels) if label not in model_outputs]
        meta["excluded_points"] = [labels[i] for i in range(used) if labels[i] in model_outputs]
    elif markers == "all":
        keep = list(range(used))
    else:
        wanted = [markers] if isinstance(markers, str) else list(markers)
        absent = [m for m in wanted if m not in labels]
        if absent:
            raise FormatError(path, f"markers not in file: {', '.join(absent)}")
        keep = [labels.index(m) for m in wanted]
    if not keep:
        raise FormatError(path, "no marker points left after excluding model outputs (pass --markers all to keep "
                                "them)")
    tree = recorded_tree(_continued(parsed.get("tree", {}), "DLORD_PARENTS", used), used)
    up_axis = up_axis or _screen_up(parsed["strings"])
    motion = Motion(
        positions=xyz, joint_names=labels, parents=tree if tree is not None else np.zeros(0, np.int64),
        fps=parsed["rate"], units=_units(parsed["strings"]), up_axis=up_axis or "z", source=str(path), meta=meta,
    )
    if keep != list(range(used)):  # the points kept (a recorded tree: each hung from its nearest kept ancestor)
        motion = replace(motion.subset([labels[i] for i in keep]), meta=meta)
        if not (motion.parents >= 0).any():
            motion.parents = np.zeros(0, np.int64)
    if up_axis is None:  # (a Y-up file without Y_SCREEN was read Z-up: drawn lying, restyled off its start)
        from dlord.formats.body.humanoid import read_body_space

        read_body_space(motion, units=False, up=True)
    return motion


def _frames_held(path: Path, parsed: dict, frames_read: int) -> int:
    """Frames really present: the fewer of those parsed and those the file size has room for."""
    word = 4 if parsed["scale"] < 0 else 2
    bytes_per_frame = (4 * parsed["used"] + parsed["analog_per_frame"]) * word
    data_offset = 512 * (parsed["data_start"] - 1)
    by_size = max(parsed["file_size"] - data_offset, 0) // bytes_per_frame if bytes_per_frame else frames_read
    return int(min(frames_read, by_size))


# --------------------------------------------------------------------------------------------------- the writer
_SCREEN_AXES = {"x": ("+Y", "+X"), "y": ("+X", "+Y"), "z": ("+X", "+Z")}  # up axis -> (X_SCREEN, Y_SCREEN)


def write_c3d(motion: Motion, path) -> None:
    """Float storage; NaN samples become residual -1 with zero coordinates (the C3D way to say 'missing').

    POINT:X_SCREEN / Y_SCREEN record the up axis, so a Y-up source re-reads as Y-up; past 65535 frames the count is
    in TRIAL:ACTUAL_START_FIELD / END_FIELD and POINT:LONG_FRAMES (without them every reader, this one too, read
    the first 65535 frames of a longer clip and no more); BVH End Sites become points;
    a rig's joint tree is recorded in POINT:DLORD_PARENTS (255 a parameter: DLORD_PARENTS2, ...), so the rig
    re-reads connected and maps onto the humanoid body; positions in a unit other tools do not know (a dataset's
    own, "xia") are written in mm (`in_lab_units`)."""
    import ezc3d

    from dlord.formats.files.bvh import with_end_sites

    if str(path) == "-":
        raise FormatError(path, "C3D cannot be written to stdout (binary); give a file name")
    motion = in_lab_units(with_end_sites(motion))  # POINT:UNITS other tools read ("xia" in mm)
    positions = np.asarray(motion.positions, np.float64)
    n_frames, n_points, _ = positions.shape
    missing = ~np.isfinite(positions).all(axis=2).T  # [J, T]; inf is a gap too, as on reading
    points = np.ones((4, n_points, n_frames))
    points[:3] = np.nan_to_num(positions, nan=0.0).transpose(2, 1, 0)
    points[:3, missing] = 0.0
    residuals = np.where(missing, -1.0, 0.0)[None]
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(motion.fps)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(motion.joint_names)  # ezc3d adds LABELS2... past 255
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [motion.units if motion.units != "unknown" else ""]
    x_screen, y_screen = _SCREEN_AXES.get(motion.up_axis, _SCREEN_AXES["z"])
    c3d.add_parameter("POINT", "X_SCREEN", [x_screen])
    c3d.add_parameter("POINT", "Y_SCREEN", [y_screen])
    tree = recorded_tree(motion.parents, n_points)
    for k, start in enumerate(range(0, n_points, 255) if tree is not None else ()):  # a dimension is one byte
        c3d.add_parameter("POINT", f"DLORD_PARENTS{k + 1 if k else ''}", [float(p) for p in tree[start:start + 255]])
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, n_points, n_frames), bool)}
    if n_frames > 0xFFFF:  # the header's and POINT:FRAMES' 16-bit words hold no more: where the C3D spec says to look
        for name, frame in (("ACTUAL_START_FIELD", 1), ("ACTUAL_END_FIELD", n_frames)):
            words = [frame & 0xFFFF, frame >> 16]
            c3d.add_parameter("TRIAL", name, words)  # (stored as floats: made integers, as readers expect)
            c3d["parameters"]["TRIAL"][name].update(type=ezc3d.ezc3d.INT, value=np.array(words))
        c3d.add_parameter("POINT", "LONG_FRAMES", [float(n_frames)])
    with atomic_path(path, suffix=".c3d") as tmp:
        c3d.write(str(tmp))
        _check_written(tmp, path, n_frames, n_points)


def _check_written(tmp: Path, path, n_frames: int, n_points: int) -> None:
    """ezc3d's writer reports no failed write: on a full disk it left a truncated file, said to be written. The
    file must hold its header's parameter blocks and every frame's points (float storage: four 4-byte words each;
    no analog), else FormatError naming the target (the temp file is then removed, `atomic_path`)."""
    size = tmp.stat().st_size
    with open(tmp, "rb") as handle:
        header = handle.read(512)
    data_start = struct.unpack("<H", header[16:18])[0] if len(header) == 512 else 0
    needed = 512 * max(data_start - 1, 1) + 16 * n_points * n_frames
    if not data_start or size < needed:
        raise FormatError(path, f"cannot write the file: {size} of its {needed} bytes written (is the disk full?)")


FORMATS = [FormatSpec("c3d", ("c3d",), reader=read_c3d, writer=write_c3d,
                      description="C3D marker trajectories (ezc3d; py-c3d for SGI/MIPS files), segfault-isolated")]
