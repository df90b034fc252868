"""Animated glTF 2.0 binary (.glb): a motion that plays in any glTF viewer and imports into Blender, Maya, Unity
or three.js as an armature (skeleton) with a skinned mesh.

One node per joint (named like the joint, parented like the skeleton, parents first) with translation / rotation
animation channels, its +Y along its bone (`_along_bones`: what glTF importers take as the bone); the joints are
the glTF skin's joints, bound in a bind pose (`Rig.bind`). The capsule bone
geometry (trimesh), coloured by body side, is one skinned mesh at the scene root: each capsule weighted 1 to the
joint it rides on (rigid, so the file stays small and the mesh plays exactly as rigid bones would). glTF is Y-up and
in metres: axes go through the cache's Z-up (`normalize.up_rotation`) and then to Y-up; units are converted where
known (else 1 unit is written as 1 m, or give `units=`).

Rotations come from the BVH channels when the motion has them. For joint positions with bones (CSV, NPZ, model
outputs) each joint's rotation is the one aligning its bones with their first-frame directions (swing for one
child, a best fit for several); the per-frame local translations then reproduce the positions exactly, stretch
included. Markers without bones are animated by translation only, each drawn as a small sphere on its node: with
no hierarchy there is nothing to skin.
The GLB container (12-byte header, JSON chunk, BIN chunk) is written here: it is small and needs no dependency.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dlord.formats.draw import plotstyle
from dlord.formats.atomic import atomic_path
from dlord.formats.body.joints import body_side
from dlord.formats.errors import FormatError
from dlord.formats.body.rotations import best_fit_rotation, continuous, local_rotation_matrices, matrix_to_quaternion, swing
from dlord.formats.motion import UNIT_TO_METRES, Motion
from dlord.formats.body.normalize import up_rotation
from dlord.formats.registry import FormatSpec
from dlord.formats.body.geometry import topological_order
from dlord.formats.body.skeleton import longest_chain, static_root_markers

GLB_MAGIC, GLB_VERSION = b"glTF", 2
CHUNK_JSON, CHUNK_BIN = 0x4E4F534A, 0x004E4942
FLOAT, UINT32, UINT16, UINT8 = 5126, 5125, 5123, 5121
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
Y_UP_FROM_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) -> (x, z, -y)
BONE_RADIUS = 0.012  # of the skeleton's longest bone chain
MARKER_RADIUS = 0.01  # of the marker cloud's height
_STILL = 1e-6  # a channel that moves less than this (metres, or quaternion units) is written as a static value
_TINY = 1e-9


@dataclass
class Rig:
    """What the file animates: local TRS per joint per frame, Y-up metres. rotations [T, J, 3, 3] (None for
    markers), translations [T, J, 3]; tips[j]: extra bone ends in joint j's frame (BVH End Sites); bind: the local
    (translations [J, 3], rotations [J, 3, 3]) of the pose the skin is bound in (None for markers)."""

    names: list[str]
    parents: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray | None
    tips: list[list[np.ndarray]]
    fps: float
    mode: str
    bind: tuple[np.ndarray, np.ndarray] | None
    hidden: np.ndarray | None = None  # [J] bool: static root markers, kept as nodes but drawn without a bone


def _bvh_rig(motion: Motion, basis: np.ndarray, scale: float) -> Rig:
    """Bound in the BVH rest pose (the offsets, no rotation): what a DCC's BVH import takes as the armature's rest,
    so the skin's rest is the file's own, whatever pose the first frame holds."""
    skeleton = motion.skeleton
    rotations = basis @ local_rotation_matrices(skeleton, motion.rotations) @ basis.T
    translations = scale * np.asarray(motion.translations, np.float64) @ basis.T
    tips = [[] if site is None else [scale * basis @ np.asarray(site, np.float64)] for site in skeleton.end_sites]
    rest = scale * np.asarray(skeleton.offsets, np.float64) @ basis.T
    return Rig(list(motion.joint_names), motion.parents, translations, rotations, tips, float(motion.fps),
               "rotations from the BVH channels", (rest, np.broadcast_to(np.eye(3), rotations.shape[1:])))


def _filled(motion: Motion) -> np.ndarray:
    from dlord.formats.body.gaps import GapError, fill_gaps

    try:
        return fill_gaps(motion.positions, max_gap=motion.n_frames, names=motion.joint_names)[0]
    except GapError as exc:
        raise FormatError(motion.source or None, f"cannot animate missing markers ({exc})") from None


def _world_rotations(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """[T, J, 3, 3]: each joint turned so its bones point as they do in that frame, starting from the first frame
    (rest pose = frame 0, every rotation the identity there). A joint without bones follows its parent."""
    n_frames, n_joints = positions.shape[:2]
    world = np.empty((n_frames, n_joints, 3, 3))
    for j in range(n_joints):
        p = parents[j]
        children = [c for c in np.flatnonzero(parents == j)
                    if np.linalg.norm(positions[0, c] - positions[0, j]) > _TINY]
        if not children:
            world[:, j] = world[:, p] if p >= 0 else np.eye(3)
            continue
        rest = positions[0, children] - positions[0, j]  # [C, 3]
        now = positions[:, children] - positions[:, j:j + 1]  # [T, C, 3]
        turned = swing(np.broadcast_to(rest[0], now[:, 0].shape), now[:, 0])
        if len(children) > 1:
            unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _TINY)  # noqa: E731
            fitted, collinear = best_fit_rotation(np.broadcast_to(unit(rest), now.shape), unit(now))
            turned = np.where(collinear[:, None, None], turned, fitted)
        world[:, j] = turned
    return world


def _position_rig(motion: Motion, basis: np.ndarray, scale: float) -> Rig:
    """Bound in the first frame: positions have no rest pose of their own, and the rotations are measured from that
    frame (`_world_rotations`)."""
    positions = scale * _filled(motion).astype(np.float64) @ basis.T
    parents = motion.parents
    if len(parents) == 0:
        return Rig(list(motion.joint_names), np.full(motion.n_joints, -1), positions, None,
                   [[] for _ in motion.joint_names], float(motion.fps), "translations only (markers without bones)",
                   None)
    world = _world_rotations(positions, parents)
    rotations = np.empty_like(world)
    translations = np.empty_like(positions)
    for j, p in enumerate(parents):
        if p < 0:
            rotations[:, j], translations[:, j] = world[:, j], positions[:, j]
        else:
            parent_t = np.swapaxes(world[:, p], -1, -2)
            rotations[:, j] = parent_t @ world[:, j]
            translations[:, j] = np.einsum("tab,tb->ta", parent_t, positions[:, j] - positions[:, p])
    return Rig(list(motion.joint_names), parents, translations, rotations, [[] for _ in motion.joint_names],
               float(motion.fps), "rotations from bone directions (first frame = rest pose)",
               (translations[0], rotations[0]))


def _along_bones(r: Rig) -> Rig:
    """`r` with each joint node turned, by a constant turn in its own frame that its animation and bind pose take on,
    so that its +Y runs along its bone, by the smallest turn from +Y (the bone frame Blender's BVH import makes).
    glTF importers take a node's +Y as its bone (Blender's default "Bone Dir"): nodes left in the BVH's
    world-aligned axes came into Blender with every bone pointing up, legs through the body. A bone ends where
    Blender's BVH import ends it: at the End Site, the one child or the children's mean; a leaf or a bone of no
    length goes on as its parent's (a root's: up). Positions and skinning are unchanged."""
    bind_t, bind_r = r.bind
    world = _bind_matrices(r)[:, :3, :3]
    turns = np.empty((len(r.names), 3, 3))  # per joint: its frame -> its node's frame
    for j, p in enumerate(r.parents):  # parents first
        children = np.flatnonzero(r.parents == j)
        end = r.tips[j][0] if r.tips[j] else bind_t[children].mean(0) if len(children) else np.zeros(3)
        along = world[j] @ end
        if np.linalg.norm(along) <= _TINY:
            along = world[p] @ turns[p][:, 1] if p >= 0 else np.array([0.0, 1.0, 0.0])
        turns[j] = world[j].T @ swing(np.array([0.0, 1.0, 0.0]), along)
    outer = np.stack([turns[p] if p >= 0 else np.eye(3) for p in r.parents])  # the parent's turn, per joint
    inverse = np.swapaxes(outer, -1, -2)
    return replace(r, rotations=inverse @ r.rotations @ turns, translations=np.einsum("jab,tjb->tja", inverse,
                                                                                      r.translations),
                   tips=[[turns[j].T @ tip for tip in tips] for j, tips in enumerate(r.tips)],
                   bind=(np.einsum("jab,jb->ja", inverse, bind_t), inverse @ bind_r @ turns))


def _parents_first(motion: Motion) -> Motion:
    """`motion` with its joints reordered parents first, as the joint loops here and `longest_chain` walk them: a
    CSV, C3D, TRC or NPZ may list a valid tree in any order (a BVH or FBX lists it so already). A cycle (joints
    that never reach a root) is refused in one line."""
    parents = motion.parents
    if not len(parents) or (parents < np.arange(len(parents))).all():
        return motion
    order = topological_order(parents)
    if len(order) < len(parents):
        stuck = [motion.joint_names[j] for j in sorted(set(range(len(parents))) - set(order))]
        raise FormatError(motion.source or None, f"the joint tree has a cycle: {len(stuck)} joints never reach a "
                                                 f"root ({', '.join(stuck[:4])}{', ...' if len(stuck) > 4 else ''})")
    return motion.joints_at(order)


def rig(motion: Motion, units: str | None = None) -> Rig:
    """The motion as local TRS in glTF's frame (Y up, metres), its joints parents first."""
    motion = _parents_first(motion)
    if motion.n_frames < 1:
        raise FormatError(motion.source or None, "no frames to export")
    if not motion.fps or not np.isfinite(motion.fps) or motion.fps <= 0:
        raise FormatError(motion.source or None, f"frame rate {motion.fps} is not positive")
    if units is not None and units not in UNIT_TO_METRES:
        raise FormatError(motion.source or None, f"unknown units '{units}' (known: {', '.join(UNIT_TO_METRES)})")
    scale = UNIT_TO_METRES[units] if units else (motion.metres_per_unit() or 1.0)
    basis = Y_UP_FROM_Z_UP @ up_rotation(motion.up_axis)
    skeleton = motion.skeleton
    if (skeleton is not None and motion.rotations is not None and motion.translations is not None
            and list(skeleton.names) == list(motion.joint_names)):
        r = _bvh_rig(motion, basis, scale)
    else:
        r = _position_rig(motion, basis, scale)
    if r.rotations is not None:
        r = _along_bones(r)
    if len(motion.parents):
        r.hidden = static_root_markers(motion.positions, motion.parents)
    return r


# ------------------------------------------------------------------------------------------------- geometry
@dataclass
class _Geometry:
    """Triangles with their normals (computed here, exactly, rather than by trimesh, which wants scipy); `joints`
    [V], the skin joint of each vertex, once placed in the bind pose (`placed`)."""

    vertices: np.ndarray  # [V, 3]
    normals: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]
    joints: np.ndarray | None = None

    @staticmethod
    def join(parts: list["_Geometry"]) -> "_Geometry":
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        joints = None if parts[0].joints is None else np.concatenate([p.joints for p in parts])
        return _Geometry(np.concatenate([p.vertices for p in parts]), np.concatenate([p.normals for p in parts]),
                         np.concatenate([p.faces + o for p, o in zip(parts, offsets)]), joints)

    def placed(self, world: np.ndarray, joint: int) -> "_Geometry":
        """This geometry, given in `joint`'s frame, moved by that joint's world matrix [4, 4] and bound to it."""
        turn, shift = world[:3, :3], world[:3, 3]
        return _Geometry(self.vertices @ turn.T + shift, self.normals @ turn.T, self.faces,
                         np.full(len(self.vertices), joint))


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _TINY)


def _capsule(end: np.ndarray, radius: float) -> _Geometry:
    """A capsule from the origin to `end` (a bone, in its parent joint's frame), round ends past both joints."""
    import trimesh

    length = float(np.linalg.norm(end))
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[8, 8])  # along z, centred
    vertices = np.asarray(mesh.vertices, np.float64)
    axis_point = np.zeros_like(vertices)
    axis_point[:, 2] = np.clip(vertices[:, 2], -length / 2, length / 2)
    turn = swing(np.array([0.0, 0.0, 1.0]), end)
    return _Geometry(vertices @ turn.T + end / 2, _unit_rows(vertices - axis_point) @ turn.T,
                     np.asarray(mesh.faces, np.int64))


def _sphere(radius: float) -> _Geometry:
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    vertices = np.asarray(mesh.vertices, np.float64)
    return _Geometry(vertices, _unit_rows(vertices), np.asarray(mesh.faces, np.int64))


def _bone_meshes(r: Rig) -> dict[int, dict[str, _Geometry]]:
    """joint -> {side: geometry} of the bones hanging from it, in its own frame at the first frame."""
    drawn = r.parents >= 0
    if r.hidden is not None:
        drawn &= ~r.hidden[np.maximum(r.parents, 0)]
    lengths = np.linalg.norm(r.translations[0], axis=-1) * drawn
    tip_lengths = [max((float(np.linalg.norm(t)) for t in tips), default=0.0) for tips in r.tips]
    chain = longest_chain(r.parents, lengths) + max(tip_lengths, default=0.0)
    radius = BONE_RADIUS * max(chain, _TINY)
    sides = [body_side(n) for n in r.names]
    parts: dict[int, dict[str, list]] = {}
    for child, parent in enumerate(r.parents):
        if parent >= 0 and lengths[child] > _TINY:
            bone = _capsule(r.translations[0, child], radius)
            parts.setdefault(int(parent), {}).setdefault(sides[child], []).append(bone)
    for joint, tips in enumerate(r.tips):
        for tip in tips:
            if np.linalg.norm(tip) > _TINY:
                parts.setdefault(joint, {}).setdefault(sides[joint], []).append(_capsule(tip, radius))
    return {j: {side: _Geometry.join(meshes) for side, meshes in by_side.items()} for j, by_side in parts.items()}


def _bind_matrices(r: Rig) -> np.ndarray:
    """[J, 4, 4] world matrices of the joints in the bind pose (their inverses are the skin's inverse bind
    matrices)."""
    translations, rotations = r.bind
    local = np.zeros((len(r.names), 4, 4))
    local[:, :3, :3], local[:, :3, 3], local[:, 3, 3] = rotations, translations, 1.0
    world = local.copy()
    for j, p in enumerate(r.parents):  # parents first
        if p >= 0:
            world[j] = world[p] @ local[j]
    return world


def _skinned_bones(r: Rig, world: np.ndarray) -> dict[str, _Geometry]:
    """side -> the bones of every joint in bind-pose world coordinates (`world`: `_bind_matrices`), each vertex bound
    to the joint it rides on."""
    by_side: dict[str, list[_Geometry]] = {}
    for joint, meshes in sorted(_bone_meshes(r).items()):
        for side, mesh in meshes.items():
            by_side.setdefault(side, []).append(mesh.placed(world[joint], joint))
    return {side: _Geometry.join(parts) for side, parts in by_side.items()}


class _Buffer:
    """The BIN chunk under construction: every view 4-byte aligned, accessors listed as they are added."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, target: int | None = None, bounds: bool = False) -> int:
        """8- and 16-bit unsigned arrays keep their width (skin joints), other integers are written as 32-bit."""
        if array.dtype not in (np.uint8, np.uint16):
            array = array.astype(np.uint32 if array.dtype.kind in "ui" else np.float32)
        array = np.ascontiguousarray(array)
        component = {np.uint8: UINT8, np.uint16: UINT16, np.uint32: UINT32, np.float32: FLOAT}[array.dtype.type]
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": array.nbytes}
        if target is not None:
            view["target"] = target
        self.data += array.tobytes()
        self.views.append(view)
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        accessor = {"bufferView": len(self.views) - 1, "componentType": component,
                    "count": int(array.size // width), "type": kind}
        if bounds:
            flat = array.reshape(-1, width)
            accessor["min"], accessor["max"] = flat.min(0).tolist(), flat.max(0).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _mesh(buffer: _Buffer, by_side: dict[str, _Geometry], materials: dict[str, int], n_joints: int = 0) -> dict:
    """One primitive per side; skinned (JOINTS_0 / WEIGHTS_0, rigid) where the geometry is bound to joints."""
    primitives = []
    for side, mesh in sorted(by_side.items()):
        attributes = {"POSITION": buffer.add(mesh.vertices, "VEC3", ARRAY_BUFFER, bounds=True),
                      "NORMAL": buffer.add(mesh.normals, "VEC3", ARRAY_BUFFER)}
        if mesh.joints is not None:
            joints = np.zeros((len(mesh.joints), 4), np.uint8 if n_joints <= 256 else np.uint16)
            joints[:, 0] = mesh.joints
            weights = np.zeros((len(mesh.joints), 4))
            weights[:, 0] = 1.0
            attributes["JOINTS_0"] = buffer.add(joints, "VEC4", ARRAY_BUFFER)
            attributes["WEIGHTS_0"] = buffer.add(weights, "VEC4", ARRAY_BUFFER)
        primitives.append({
            "attributes": attributes,
            "indices": buffer.add(mesh.faces.astype(np.uint32).reshape(-1), "SCALAR", ELEMENT_ARRAY_BUFFER),
            "material": materials[side],
        })
    return {"primitives": primitives}


def _skin(buffer: _Buffer, world: np.ndarray, parents: np.ndarray, name: str) -> dict:
    """The skin of every joint node, with the inverses of the bind-pose world matrices `world` [J, 4, 4]: rigid,
    so inverted exactly (R^T, -R^T t), the last row exactly (0, 0, 0, 1) as the glTF validator wants it."""
    inverse = np.zeros_like(world)
    inverse[:, :3, :3] = np.swapaxes(world[:, :3, :3], -1, -2)
    inverse[:, :3, 3] = -np.einsum("jab,jb->ja", inverse[:, :3, :3], world[:, :3, 3])
    inverse[:, 3, 3] = 1.0
    skin = {"name": name, "joints": list(range(len(parents))),
            "inverseBindMatrices": buffer.add(np.swapaxes(inverse, -1, -2), "MAT4")}  # glTF matrices: column-major
    roots = np.flatnonzero(parents < 0)
    if len(roots) == 1:  # several roots have no common root joint to name
        skin["skeleton"] = int(roots[0])
    return skin


def _moves(values: np.ndarray) -> bool:
    return len(values) > 1 and float(np.max(np.abs(values - values[:1]))) > _STILL


def gltf_document(r: Rig, name: str) -> tuple[dict, bytes]:
    """The glTF JSON and its binary buffer."""
    buffer = _Buffer()
    sides = ("centre", "left", "right")
    materials = [{"name": side, "pbrMetallicRoughness": {
        "baseColorFactor": plotstyle.hex_to_rgba(plotstyle.SIDE_COLOURS[side]), "metallicFactor": 0.0,
        "roughnessFactor": 0.8}} for side in sides]
    material_of = {side: i for i, side in enumerate(sides)}
    n_frames = r.translations.shape[0]
    quaternions = continuous(matrix_to_quaternion(r.rotations)) if r.rotations is not None else None

    meshes, mesh_of, skins, skinned = [], {}, [], []
    n_joints = len(r.names)
    if r.rotations is not None:
        world = _bind_matrices(r)
        bones = _skinned_bones(r, world)
        if bones:  # one skinned mesh on a node of its own at the scene root (glTF ignores that node's transform)
            meshes.append(_mesh(buffer, bones, material_of, n_joints))
            skinned = [{"name": f"{name}_bones", "mesh": 0, "skin": 0}]
            skins.append(_skin(buffer, world, r.parents, name))
    else:  # markers: one sphere per side, shared by the nodes
        height = float(np.ptp(r.translations[0, :, 1])) or 1.0
        sphere = _sphere(MARKER_RADIUS * height)
        marker_sides = [body_side(n) for n in r.names]
        for side in sorted(set(marker_sides)):
            meshes.append(_mesh(buffer, {side: sphere}, material_of))
            for j, s in enumerate(marker_sides):
                if s == side:
                    mesh_of[j] = len(meshes) - 1

    nodes = []
    for j, joint_name in enumerate(r.names):
        node = {"name": joint_name, "translation": r.translations[0, j].tolist()}
        if quaternions is not None:
            node["rotation"] = quaternions[0, j].tolist()
        children = np.flatnonzero(r.parents == j).tolist()
        if children:
            node["children"] = children
        if j in mesh_of:
            node["mesh"] = mesh_of[j]
        nodes.append(node)

    document = {
        "asset": {"version": "2.0", "generator": "dlord"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": np.flatnonzero(r.parents < 0).tolist()
                    + list(range(n_joints, n_joints + len(skinned)))}],
        "nodes": nodes + skinned,
        "materials": materials,
        "extras": {"fps": r.fps, "frames": n_frames, "mode": r.mode},
    }
    if meshes:
        document["meshes"] = meshes
    if skins:
        document["skins"] = skins
    if n_frames > 1:
        times = buffer.add(np.arange(n_frames) / r.fps, "SCALAR", bounds=True)
        samplers, channels = [], []
        for j in range(len(r.names)):
            tracks = [("translation", r.translations[:, j], "VEC3")]
            if quaternions is not None:
                tracks.append(("rotation", quaternions[:, j], "VEC4"))
            for path, values, kind in tracks:
                if _moves(values):
                    channels.append({"sampler": len(samplers), "target": {"node": j, "path": path}})
                    samplers.append({"input": times, "output": buffer.add(values, kind), "interpolation": "LINEAR"})
        if channels:
            document["animations"] = [{"name": name, "samplers": samplers, "channels": channels}]
    document["accessors"], document["bufferViews"] = buffer.accessors, buffer.views
    document["buffers"] = [{"byteLength": len(buffer.data)}]
    return document, bytes(buffer.data)


def glb_bytes(document: dict, binary: bytes) -> bytes:
    """The GLB container: header, JSON chunk padded with spaces, BIN chunk padded with zeros."""
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<4sII", GLB_MAGIC, GLB_VERSION, total) + struct.pack("<II", len(text), CHUNK_JSON) + text
            + struct.pack("<II", len(binary), CHUNK_BIN) + binary)


def write_glb(motion: Motion, path, units: str | None = None) -> dict:
    """Write `motion` as an animated GLB; returns {"joints", "frames", "seconds", "mode"} for the caller to report."""
    if str(path) == "-":
        raise FormatError(path, "glb cannot be written to stdout (binary file); give a file name")
    r = rig(motion, units)
    name = Path(motion.source).stem if motion.source else "motion"
    document, binary = gltf_document(r, name)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(glb_bytes(document, binary))
    return {"joints": len(r.names), "frames": int(r.translations.shape[0]), "seconds": motion.duration,
            "mode": r.mode}


FORMATS = [FormatSpec("glb", ("glb",), writer=write_glb,
                      description="animated glTF 2.0 binary (the joints as a skin, capsule bones skinned to "
                                  "them); write only")]
