"""Writing FBX: a Motion on its rig (skeleton + joint rotations) as a binary FBX 7.4 file, which Unity, Unreal,
Maya, MotionBuilder, Blender and ufbx import as a skeleton with its animation.

Binary, not ASCII: Blender's importer refuses ASCII FBX ("ASCII FBX files are not supported"), and the FBX SDK
(Unity, Unreal) reads both. The binary layout (documented by Blender's exporter and ufbx): a 27-byte header, node
records (end offset, property count, property bytes, name, typed properties, nested records, a 13-byte null
record), a footer; arrays are zlib-compressed. No dependency.

What is written, as Mixamo writes a character's take:
- one `Model` of type LimbNode (with its LimbNode `NodeAttribute`) per joint, named as the joint (colons kept:
  `mixamorig:Hips`), parented as the skeleton, the root at the scene root; its rest pose is the rig's, the BVH's
  (`Lcl Translation` the offset, `Lcl Rotation` zero);
- one take (`AnimationStack` named after the file, its `AnimationLayer`) with, per joint, an `AnimationCurveNode`
  on `Lcl Rotation` (and on `Lcl Translation` where the joint moves off its offset: position channels), each
  channel an `AnimationCurve` keyed at every frame (linear). Rotations are FBX's default Euler XYZ
  (R = Rz Ry Rx, every importer's default, with no RotationOrder or RotationActive to honour), in
  `continuous_euler` degrees, so curves do not jump;
- `GlobalSettings`: the motion's own units (UnitScaleFactor: centimetres per unit; a unit dlord does not know is
  written as FBX's default, the cm) and up axis (UpAxis / FrontAxis / CoordAxis, right-handed, as Maya and
  Blender declare them), so offsets and positions are the file's numbers as they are and each importer turns
  them into its own space; the frame rate (`frame_rate`; TimeMode, a custom one with CustomFrameRate where it is
  no standard rate) and the take's time span, so the file has the motion's frames, one key each.
Keys are float32, as FBX stores them (positions read back within ~1e-5 of a unit of a person's size).
End Sites are not written (no joint of the motion: reading the file back gives the same joints).
"""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dlord.formats.atomic import atomic_path
from dlord.formats.body.rotations import continuous_euler_in_blocks, local_rotation_matrices
from dlord.formats.errors import FormatError
from dlord.formats.files.bvh_frames import channel_columns, rig_to_write
from dlord.formats.motion import UNIT_TO_METRES, Motion

TICKS_PER_SECOND = 46186158000  # FBX time unit (KTime)
FBX_VERSION = 7400
_HEADER = b"Kaydara FBX Binary  \x00\x1a\x00" + struct.pack("<I", FBX_VERSION)
# The FBX SDK checks a binary file's FileId and footer against its CreationTime: the three go together (the values
# Blender's exporter writes; the SDK's own writer makes them from the time).
_CREATION_TIME = "1970-01-01 10:00:00:000"
_CREATION_STAMP = (1970, 1, 1, 10, 0, 0, 0)  # the same time, as the header's CreationTimeStamp
_FILE_ID = b"\x28\xb3\x2a\xeb\xb6\x24\xcc\xc2\xbf\xc8\xb0\x2a\xa9\x2b\xfc\xf1"
_FOOTER_ID = b"\xfa\xbc\xab\x09\xd0\xc8\xd4\x66\xb1\x76\xfb\x83\x1c\xf7\x26\x7e"
_FOOTER_MAGIC = b"\xf8\x5a\x8c\x6a\xde\xf5\xd9\x7e\xec\xe9\x0c\xe3\x75\x8f\x29\x0b"
_NULL_RECORD = b"\0" * 13
# FBX TimeMode of the standard rates (the others: 14, custom, with CustomFrameRate)
_TIME_MODES = {120.0: 1, 100.0: 2, 60.0: 3, 50.0: 4, 48.0: 5, 30.0: 6, 25.0: 10, 24.0: 11, 96.0: 15, 72.0: 16}
_CUSTOM_TIME_MODE = 14
_FRAME_TIME_ROUNDING = 5e-7  # s: a BVH's Frame Time written to 6 decimals (0.033333) is 1/30 within this
# up axis -> (UpAxis, FrontAxis, FrontAxisSign, CoordAxis), all other signs +1: Maya's Y up, Blender's Z up
_AXES = {"y": (1, 2, 1, 0), "z": (2, 1, -1, 0), "x": (0, 1, 1, 2)}
_LINEAR_KEYS = 1 << 2 | 1 << 8 | 1 << 13 | 1 << 14  # KeyAttrFlags: linear interpolation (tangents unused)
_KEY_DATA = np.array([0, 0, 255790911, 0], np.int32).view(np.float32)  # KeyAttrDataFloat that goes with it
_COMPRESS_LEVEL = 1  # zlib: most of the gain of a higher level, at a fraction of its time
# A joint whose translations stay within this share of the rig's longest bone of its offset (its rotations within
# this many degrees of none) gets no curves for them: an FBX read back gives them with float noise (1e-14), and
# curves on every joint made a file written from an FBX 1.6x the size.
_STILL, _STILL_DEGREES = 1e-6, 1e-6
_EULER_FRAMES = 8192  # frames whose rotations are converted at a time (working arrays of a block)


# ----------------------------------------------------------------------------------------- binary node records
@dataclass
class _Node:
    """One node record: `props` its typed properties already encoded, `children` its nested records (None: no
    nested list, and no null record after it unless it has no properties, as the FBX SDK writes)."""

    name: bytes
    props: list[bytes] = field(default_factory=list)
    children: list["_Node"] | None = None

    def size(self) -> int:
        size = 13 + len(self.name) + sum(map(len, self.props))
        if self.children is not None or not self.props:
            size += sum(child.size() for child in self.children or ()) + len(_NULL_RECORD)
        return size

    def write(self, out, start: int) -> int:
        """Write the record at file offset `start`; returns the offset after it."""
        end = start + self.size()
        out.write(struct.pack("<3IB", end, len(self.props), sum(map(len, self.props)), len(self.name)) + self.name)
        for prop in self.props:
            out.write(prop)
        if self.children is not None or not self.props:
            at = start + 13 + len(self.name) + sum(map(len, self.props))
            for child in self.children or ():
                at = child.write(out, at)
            out.write(_NULL_RECORD)
        return end


def _int(value: int) -> bytes:
    return b"I" + struct.pack("<i", value)


def _long(value: int) -> bytes:
    return b"L" + struct.pack("<q", value)


def _double(value: float) -> bytes:
    return b"D" + struct.pack("<d", value)


def _string(text: str | bytes) -> bytes:
    data = text.encode("utf-8") if isinstance(text, str) else text
    return b"S" + struct.pack("<I", len(data)) + data


def _array(values: np.ndarray) -> bytes:
    """An array property (i, l, f or d by dtype), zlib-compressed past 128 bytes as the FBX SDK writes them."""
    code = {np.dtype("<i4"): b"i", np.dtype("<i8"): b"l", np.dtype("<f4"): b"f", np.dtype("<f8"): b"d"}[values.dtype]
    data = np.ascontiguousarray(values).tobytes()
    return _array_data(code, len(values), data, zlib.compress(data, _COMPRESS_LEVEL) if len(data) > 128 else None)


def _array_data(code: bytes, count: int, data: bytes, compressed: bytes | None) -> bytes:
    if compressed is None:
        return code + struct.pack("<3I", count, 0, len(data)) + data
    return code + struct.pack("<3I", count, 1, len(compressed)) + compressed


def _leaf(name: str, *props: bytes) -> _Node:
    return _Node(name.encode(), list(props))


def _block(name: str, props: list[bytes], children: list[_Node]) -> _Node:
    return _Node(name.encode(), props, children)


def _p(name: str, kind: str, label: str, flags: str, *values: bytes) -> _Node:
    """A Properties70 entry `P: name, type, label, flags, values...`."""
    return _leaf("P", _string(name), _string(kind), _string(label), _string(flags), *values)


def _object_name(name: str, cls: str) -> bytes:
    """A binary FBX object name: 'name\\x00\\x01Class' (ASCII writes Class::name); a colon in `name` is kept."""
    return _string(name.encode("utf-8") + b"\x00\x01" + cls.encode())


# --------------------------------------------------------------------------------------------------- the scene
def _fbx_rotations(motion: Motion) -> np.ndarray:
    """Lcl Rotation degrees [T, J, 3] (x, y, z of FBX's Euler XYZ, R = Rz Ry Rx: order "ZYX" here, reversed) of the
    motion's local rotations, `continuous_euler` over the whole take, a block of frames at a time."""
    skeleton, rotations = motion.skeleton, np.asarray(motion.rotations)
    n_frames, n_joints = rotations.shape[:2]

    def matrices_of(rows: slice) -> np.ndarray:
        block = rotations[rows].astype(np.float64)
        return block if block.ndim == 4 else local_rotation_matrices(skeleton, block)

    euler = continuous_euler_in_blocks(n_frames, matrices_of, ["ZYX"] * n_joints, _EULER_FRAMES)
    return euler[..., ::-1].astype(np.float32)


def _checked(path, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """(Lcl Rotation [T, J, 3] float32 degrees, Lcl Translation [T, J, 3] float64) of a motion that an FBX can hold
    (else a one-line FormatError)."""
    skeleton = rig_to_write(path, motion, "an FBX")
    n_joints, shape = len(skeleton.names), np.shape(motion.rotations)
    if not (len(shape) == 3 and shape[1:] == (n_joints, 3) or len(shape) == 4 and shape[1:] == (n_joints, 3, 3)) \
            or not shape[0]:
        raise FormatError(path, f"rotations must be [T, {n_joints}, 3] (or [T, {n_joints}, 3, 3]) for this "
                                f"{n_joints}-joint skeleton, got {list(shape)}")
    if not np.isfinite(motion.fps) or motion.fps <= 0:
        raise FormatError(path, f"fps must be positive, got {motion.fps}")
    if motion.translations is not None:
        translations = np.asarray(motion.translations, np.float64)
        if translations.shape != (shape[0], n_joints, 3):
            raise FormatError(path, f"translations must be [T, {n_joints}, 3], got {list(translations.shape)}")
    elif channel_columns(skeleton)[0]:
        raise FormatError(path, f"the skeleton has position channels, so translations [T, {n_joints}, 3] are needed")
    else:
        translations = np.broadcast_to(np.asarray(skeleton.offsets, np.float64), (shape[0], n_joints, 3))
    rotations = _fbx_rotations(motion)
    if not (np.isfinite(rotations).all() and np.isfinite(translations).all()):
        raise FormatError(path, "the rotations or translations contain NaN or inf")
    return rotations, translations


def frame_rate(fps: float) -> float:
    """The rate an FBX of a `fps` motion is written at: the whole rate a BVH's rounded Frame Time stands for (30 for
    1 / 0.033333 = 30.0003, 120 for 1 / 0.0083333), else `fps` itself. Importers key and play an FBX at a whole
    or standard rate (Blender places keys at its rounded scene rate: a 120.00048 fps take drifted 0.01 frame, 0.4
    mm, by frame 2460); a custom rate stays for any other."""
    whole = round(fps)
    return float(whole) if whole >= 1 and abs(1 / fps - 1 / whole) <= _FRAME_TIME_ROUNDING else float(fps)


def _global_settings(motion: Motion, stop: int) -> _Node:
    up, front, front_sign, coord = _AXES[motion.up_axis.lower()]
    cm = 100.0 * UNIT_TO_METRES[motion.units] if motion.units in UNIT_TO_METRES else 1.0
    fps = frame_rate(motion.fps)
    integer = lambda name, value: _p(name, "int", "Integer", "", _int(value))  # noqa: E731
    number = lambda name, value: _p(name, "double", "Number", "", _double(value))  # noqa: E731
    props = [integer("UpAxis", up), integer("UpAxisSign", 1), integer("FrontAxis", front),
             integer("FrontAxisSign", front_sign), integer("CoordAxis", coord), integer("CoordAxisSign", 1),
             integer("OriginalUpAxis", up), integer("OriginalUpAxisSign", 1),
             number("UnitScaleFactor", cm), number("OriginalUnitScaleFactor", cm),
             _p("TimeMode", "enum", "", "", _int(_TIME_MODES.get(fps, _CUSTOM_TIME_MODE))),
             _p("TimeSpanStart", "KTime", "Time", "", _long(0)), _p("TimeSpanStop", "KTime", "Time", "", _long(stop)),
             number("CustomFrameRate", fps)]
    return _block("GlobalSettings", [], [_leaf("Version", _int(1000)), _block("Properties70", [], props)])


def _vector(name: str, values) -> _Node:
    return _p(name, name, "", "A", *(_double(float(v)) for v in values))


def fbx_nodes(motion: Motion, take: str, path=None) -> list[_Node]:
    """The top-level node records of `motion` as a binary FBX 7.4 scene (see the module docstring)."""
    rotations, translations = _checked(path, motion)
    skeleton = motion.skeleton
    n_frames = len(rotations)
    ticks = np.rint(np.arange(n_frames) * (TICKS_PER_SECOND / frame_rate(motion.fps))).astype(np.int64)
    stop = int(ticks[-1])
    key_data = ticks.tobytes()  # every curve's KeyTime: compressed once
    key_times = _array_data(b"l", n_frames, key_data, zlib.compress(key_data, _COMPRESS_LEVEL)
                            if len(key_data) > 128 else None)
    ids = iter(range(1_000_000, 1 << 62))
    stack, layer = next(ids), next(ids)
    objects = [_block("AnimationStack", [_long(stack), _object_name(take, "AnimStack"), _string("")], [
        _block("Properties70", [], [_p(name, "KTime", "Time", "", _long(value)) for name, value in (
            ("LocalStart", 0), ("LocalStop", stop), ("ReferenceStart", 0), ("ReferenceStop", stop))])]),
        _block("AnimationLayer", [_long(layer), _object_name("BaseLayer", "AnimLayer"), _string("")], [])]
    links = [("OO", layer, stack)]
    models = []
    offsets = np.asarray(skeleton.offsets, np.float64)
    still = _STILL * float(np.linalg.norm(offsets, axis=1).max(initial=0.0))
    for j, name in enumerate(skeleton.names):
        attribute, model = next(ids), next(ids)
        models.append(model)
        objects.append(_block("NodeAttribute", [_long(attribute), _object_name(name, "NodeAttribute"),
                                                _string("LimbNode")], [_leaf("TypeFlags", _string("Skeleton"))]))
        objects.append(_block("Model", [_long(model), _object_name(name, "Model"), _string("LimbNode")], [
            _leaf("Version", _int(232)),
            _block("Properties70", [], [_vector("Lcl Translation", offsets[j]), _vector("Lcl Rotation", (0, 0, 0)),
                                        _p("InheritType", "enum", "", "", _int(1))]),
            _leaf("Shading", b"C\x01"), _leaf("Culling", _string("CullingOff"))]))
        parent = int(skeleton.parents[j])
        links += [("OO", attribute, model), ("OO", model, models[parent] if parent >= 0 else 0)]
        for prop, values, rest, within in (("Lcl Translation", translations[:, j], offsets[j], still),
                                           ("Lcl Rotation", rotations[:, j], np.zeros(3), _STILL_DEGREES)):
            if np.abs(values - rest).max() <= within:
                continue  # the rest value all along: the Model's own property holds it
            node = next(ids)
            objects.append(_block("AnimationCurveNode", [_long(node), _object_name(prop[4], "AnimCurveNode"),
                                                         _string("")], [
                _block("Properties70", [], [_p(f"d|{axis}", "Number", "", "A", _double(float(values[0, k])))
                                            for k, axis in enumerate("XYZ")])]))
            links += [("OO", node, layer), ("OP", node, model, prop)]
            for k, axis in enumerate("XYZ"):
                curve = next(ids)
                objects.append(_block("AnimationCurve", [_long(curve), _object_name("", "AnimCurve"), _string("")], [
                    _leaf("Default", _double(0.0)), _leaf("KeyVer", _int(4008)), _leaf("KeyTime", key_times),
                    _leaf("KeyValueFloat", _array(values[:, k].astype(np.float32))),
                    _leaf("KeyAttrFlags", _array(np.array([_LINEAR_KEYS], np.int32))),
                    _leaf("KeyAttrDataFloat", _array(_KEY_DATA)),
                    _leaf("KeyAttrRefCount", _array(np.array([n_frames], np.int32)))]))
                links.append(("OP", curve, node, f"d|{axis}"))
    counts = {}
    for node in objects:
        counts[node.name.decode()] = counts.get(node.name.decode(), 0) + 1
    definitions = [_leaf("Version", _int(100)), _leaf("Count", _int(1 + len(objects))),
                   _block("ObjectType", [_string("GlobalSettings")], [_leaf("Count", _int(1))])]
    definitions += [_block("ObjectType", [_string(kind)], [_leaf("Count", _int(count))])
                    for kind, count in counts.items()]
    stamp = [_leaf("Version", _int(1000))] + [_leaf(key, _int(value)) for key, value in zip(
        ("Year", "Month", "Day", "Hour", "Minute", "Second", "Millisecond"), _CREATION_STAMP)]
    return [
        _block("FBXHeaderExtension", [], [_leaf("FBXHeaderVersion", _int(1003)), _leaf("FBXVersion", _int(FBX_VERSION)),
                                          _leaf("EncryptionType", _int(0)), _block("CreationTimeStamp", [], stamp),
                                          _leaf("Creator", _string("dlord"))]),
        _leaf("FileId", b"R" + struct.pack("<I", len(_FILE_ID)) + _FILE_ID),
        _leaf("CreationTime", _string(_CREATION_TIME)),
        _leaf("Creator", _string("dlord")),
        _global_settings(motion, stop),
        _block("Documents", [], [_leaf("Count", _int(1)), _block("Document", [_long(next(ids)), _string(""),
                                                                              _string("Scene")], [
            _block("Properties70", [], [_p("ActiveAnimStackName", "KString", "", "", _string(take))]),
            _leaf("RootNode", _long(0))])]),
        _Node(b"References"),
        _block("Definitions", [], definitions),
        _block("Objects", [], objects),
        _block("Connections", [], [_leaf("C", _string(kind), _long(child), _long(parent), *map(_string, prop))
                                   for kind, child, parent, *prop in links]),
        _block("Takes", [], [_leaf("Current", _string(take)), _block("Take", [_string(take)], [
            _leaf("FileName", _string(f"{take}.tak")), _leaf("LocalTime", _long(0), _long(stop)),
            _leaf("ReferenceTime", _long(0), _long(stop))])]),
    ]


def write_fbx_file(nodes: list[_Node], out) -> None:
    """Header, the top-level records, the null record that ends them, and the footer, to a binary file object."""
    out.write(_HEADER)
    at = len(_HEADER)
    for node in nodes:
        at = node.write(out, at)
    out.write(_NULL_RECORD)
    at += len(_NULL_RECORD)
    pad = (-(at + len(_FOOTER_ID) + 4)) % 16 or 16  # the footer's version starts 16-aligned, after 1-16 zeros
    out.write(_FOOTER_ID + b"\0" * 4 + b"\0" * pad + struct.pack("<I", FBX_VERSION) + b"\0" * 120 + _FOOTER_MAGIC)


def write_fbx(motion: Motion, path: str | os.PathLike) -> None:
    """Write `motion` on its own skeleton (motion.skeleton with motion.rotations, as the BVH writer takes them:
    [T, J, 3] Euler degrees in each joint's channel order or [T, J, 3, 3] matrices, and motion.translations where
    the skeleton has position channels) as binary FBX 7.4, atomically; the take is named after the file."""
    if str(path) == "-":
        raise FormatError(path, "fbx cannot be written to stdout (binary file); give a file name")
    nodes = fbx_nodes(motion, Path(path).stem or "Take 001", path)
    with atomic_path(path) as tmp, open(tmp, "wb") as out:
        write_fbx_file(nodes, out)
