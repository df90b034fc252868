"""FBX skeletal animation (Mixamo downloads, LAFAN1 skeletons, Blender / Maya exports), read with ufbx.

ufbx (https://github.com/ufbx/ufbx, a fuzzed single-file FBX loader; its Python binding is the `ufbx` package,
`pip install 'dlord[fbx]'`) evaluates the scene: every frame of the first animation take is sampled at the file's
frame rate and each joint's node-to-world matrix is read. That keeps everything FBX puts between a bone and the
world (pre-rotations, pivots, a scaled "Armature" above the root) exactly as the FBX SDK composes it.

What the reader returns:
- joints: the skeleton nodes (LimbNode / Root / Limb, "bones"), each hanging off its nearest bone ancestor,
  depth first with siblings in the file's order: the order a BVH lists them (ufbx lists nodes by depth, so a BVH
  written as FBX read back in another order, the Geno FBX unlike its BVH); meshes, cameras, lights and empty
  helper nodes are left out, except the one that joins several bone trees (Blender's "Armature"), which becomes
  the root.
- positions: world positions in the file's units (UnitScaleFactor: cm for Mixamo and Geno, m, mm, in, and "xia"
  for dlord's own FBX of a CMU / Xia take; others "unknown" with meta["unit_meters"]) and its up axis (UpAxis; meta["up_sign"] is -1 for a negative one).
- a BVH skeleton: the root gets 6 channels, every other joint 3 rotations (ZXY); offsets are the bones at the
  first frame, rotations the local rotations (scale removed; `continuous_euler`: channels that do not jump where
  the rotation barely turns), so `dlord convert take.fbx -o take.bvh` works.
  Bones that change length during the take (FBX allows it, BVH does not) are measured in meta["bone_stretch"]
  (largest change / body height); meta["meshes"] counts the meshes (a character's skin), which no output carries.

Why a child process: the binding (0.0.x) crashes when a node's wrapper is created twice; this module creates each
once and keeps it alive, lets every wrapper of a scene go before the scene (`_world_matrices`), and parses in a
forked child like C3D (`parse_isolated`), so a crash fails one file.
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from dlord.formats.body.skeleton import depth_first, longest_chain
from dlord.formats.body.rotations import continuous_euler
from dlord.formats.errors import FormatError
from dlord.formats.files.c3d import unique_labels
from dlord.formats.files.fbx_writer import write_fbx
from dlord.formats.files.isolated import parse_isolated
from dlord.formats.motion import UNIT_TO_METRES, BvhSkeleton, Motion
from dlord.formats.registry import FormatSpec

DEFAULT_TIMEOUT_S = 300.0  # evaluating a scene costs ~3 ms a frame with a mesh: a 30 000-frame take fits
ROTATION_ORDER = "ZXY"
_BONE_TYPE = 5  # ufbx.ElementType.BONE


def _matrix(m) -> list[float]:
    """ufbx's column-major 3x4 affine matrix as 12 numbers, row-major."""
    return [m.c0.x, m.c1.x, m.c2.x, m.c3.x, m.c0.y, m.c1.y, m.c2.y, m.c3.y, m.c0.z, m.c1.z, m.c2.z, m.c3.z]


def _parse(path: Path) -> dict:
    """Names, parents, units, axes, and world matrices [T, J, 3, 4] of the bone nodes (runs in the child)."""
    import ufbx

    scene = ufbx.load_file(str(path), ignore_embedded=True)
    return _read_scene(scene, path)  # its wrappers go before `scene` does (`_world_matrices`)


def _read_scene(scene, path: Path) -> dict:
    """`_parse`'s answer from a loaded scene, whose wrappers (nodes, settings, takes) all go when this returns."""
    nodes = list(scene.nodes)  # one wrapper per node, kept alive: a second wrapper of a node crashes the binding
    bones = [i for i, node in enumerate(nodes) if int(node.attrib_type) == _BONE_TYPE]
    if not bones:
        raise FormatError(path, "no skeleton: no bone (LimbNode) nodes in this FBX file")
    index = {node.typed_id: i for i, node in enumerate(nodes)}
    node_parent = [index[node.parent.typed_id] if node.parent is not None else -1 for node in nodes]
    bones = _single_root(bones, node_parent)
    settings = scene.settings
    fps = float(settings.frames_per_second) or 30.0
    stacks = list(scene.anim_stacks)
    times = [0.0]
    if stacks:
        begin, end = float(stacks[0].time_begin), float(stacks[0].time_end)
        times = [begin + k / fps for k in range(max(int(round((end - begin) * fps)), 0) + 1)]
    world = [_world_matrices(scene.evaluate(stacks[0].anim, time) if stacks else scene, bones) for time in times]
    up = int(settings.axes.up)
    return dict(names=[nodes[i].name or "root" for i in bones], bones=bones, node_parent=node_parent,
                unit_meters=float(settings.unit_meters), up_axis="xyz"[up // 2], up_sign=-1 if up % 2 else 1,
                fps=fps, takes=[stack.name for stack in stacks], meshes=len(scene.meshes),
                world=np.asarray(world, np.float64).reshape(len(times), len(bones), 3, 4))


def _world_matrices(scene, bones: list[int]) -> list[list[float]]:
    """The node-to-world matrices of `bones` in one (evaluated) scene. Its node wrappers go here, before the scene:
    where a node wrapper holds a scene's last reference, the binding frees the scene inside that wrapper's
    deallocation and crashes (an evaluated scene let go of before the list of its nodes: `dlord convert` of a
    69-frame Mixamo-like take crashed one run in two)."""
    nodes = list(scene.nodes)
    return [_matrix(nodes[i].node_to_world) for i in bones]


def _single_root(bones: list[int], node_parent: list[int]) -> list[int]:
    """Bone trees that hang off one helper node (Blender's "Armature" above two chains) get it as their root, so the
    skeleton is one tree, as BVH needs."""
    def chain(node: int) -> list[int]:
        out = []
        while node >= 0:
            out.append(node)
            node = node_parent[node]
        return out

    bone_set = set(bones)
    roots = [b for b in bones if not bone_set.intersection(chain(node_parent[b]))]
    if len(roots) < 2:
        return bones
    shared = set.intersection(*(set(chain(r)) for r in roots[1:]))
    common = next(node for node in chain(roots[0]) if node in shared)
    return sorted(bones + [common])  # ufbx lists parents before children


def _joint_parents(bones: list[int], node_parent: list[int]) -> np.ndarray:
    """Each bone's nearest bone ancestor (index into `bones`), -1 for none."""
    position = {node: j for j, node in enumerate(bones)}
    parents = []
    for node in bones:
        parent = node_parent[node]
        while parent >= 0 and parent not in position:
            parent = node_parent[parent]
        parents.append(position.get(parent, -1))
    return np.array(parents, np.int64)


def _units(unit_meters: float) -> str:
    for name, metres in UNIT_TO_METRES.items():
        if math.isclose(unit_meters, metres, rel_tol=1e-6):
            return name
    return "unknown"


def read_fbx(path: Path, *, timeout: float = DEFAULT_TIMEOUT_S) -> Motion:
    """Read the first animation take (or the rest pose, one frame, when there is none); see the module docstring."""
    path = Path(path)
    if importlib.util.find_spec("ufbx") is None:
        raise FormatError(path, "reading FBX needs the ufbx package: pip install 'dlord[fbx]'")
    parsed = parse_isolated(_parse, path, timeout, what="FBX")
    order = depth_first(_joint_parents(parsed["bones"], parsed["node_parent"]))
    bones = [parsed["bones"][j] for j in order]
    world, parents = parsed["world"][:, order], _joint_parents(bones, parsed["node_parent"])
    positions = world[..., 3]
    rotations = world[..., :3] / np.linalg.norm(world[..., :3], axis=-2, keepdims=True)  # scale removed
    parent_rot = np.where((parents >= 0)[None, :, None, None], rotations[:, np.maximum(parents, 0)], np.eye(3))
    parent_pos = np.where((parents >= 0)[None, :, None], positions[:, np.maximum(parents, 0)], 0.0)
    local_rot = np.einsum("tjba,tjbc->tjac", parent_rot, rotations)
    local_pos = np.einsum("tjba,tjb->tja", parent_rot, positions - parent_pos)
    offsets = local_pos[0].copy()
    height = longest_chain(parents, np.linalg.norm(offsets, axis=1))
    names = unique_labels([parsed["names"][j] for j in order])
    rotation_channels = [f"{axis}rotation" for axis in ROTATION_ORDER]
    channels = [(["Xposition", "Yposition", "Zposition"] if p < 0 else []) + rotation_channels for p in parents]
    skeleton = BvhSkeleton(names=names, parents=parents, offsets=offsets, channels=channels,
                           end_sites=[None] * len(names))
    stretch = np.abs(local_pos - offsets).max(axis=(0, 2))[parents >= 0]
    meta = {"takes": parsed["takes"], "unit_meters": parsed["unit_meters"], "up_sign": parsed["up_sign"],
            "height": height, "bone_stretch": float(stretch.max() / height) if len(stretch) and height else 0.0,
            "meshes": parsed["meshes"]}
    return Motion(positions=positions, joint_names=names, parents=parents, fps=parsed["fps"],
                  units=_units(parsed["unit_meters"]), up_axis=parsed["up_axis"], source=str(path), skeleton=skeleton,
                  rotations=continuous_euler(local_rot, [ROTATION_ORDER] * len(names)),
                  translations=local_pos, meta=meta)


FORMATS = [FormatSpec("fbx", ("fbx",), reader=read_fbx, writer=write_fbx,
                      description="FBX skeletal animation: read with ufbx (pip install 'dlord[fbx]'), written as "
                                  "binary FBX 7.4 on the motion's rig (no dependency)")]
