"""Kinematics of joint trees, vectorized over frames (numpy only): parent checks, the BVH order, forward kinematics,
the longest bone chain, rest skeletons from a pose. Rotation maths is in dlord.formats.body.rotations."""
from __future__ import annotations

import numpy as np


def check_parents(parents: np.ndarray) -> np.ndarray:
    """`parents` as int [J], checked to list every parent before its children (what the joint loops rely on)."""
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    bad = np.flatnonzero((parents < -1) | (parents >= np.arange(len(parents))))
    if len(bad):
        raise ValueError(f"joint {bad[0]} has parent {parents[bad[0]]}: parents must precede their children")
    return parents


def depth_first(parents: np.ndarray) -> list[int]:
    """The joints in the order a BVH hierarchy lists them: depth first, each joint's children (and the roots) in
    index order."""
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(int(p), []).append(j)
    order, todo = [], list(reversed(children.get(-1, [])))
    while todo:
        j = todo.pop()
        order.append(j)
        todo.extend(reversed(children.get(j, [])))
    return order


def forward_kinematics(parents: np.ndarray, translations: np.ndarray,
                       rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions [T, J, 3] and world rotations [T, J, 3, 3] of a joint tree.

    translations: [J, 3] offsets or [T, J, 3] per-frame local translations (relative to the parent);
    rotations: [T, J, 3, 3] local rotations. A joint's world transform is its parent's world transform
    times (translate, then rotate); roots are placed in world space directly. Loops over joints only,
    each step a whole-clip numpy operation on joint-major (contiguous per joint) arrays.
    """
    parents = check_parents(parents)
    rotations = np.asarray(rotations, dtype=np.float64)
    n_frames, n_joints = rotations.shape[:2]
    local_t = np.broadcast_to(np.asarray(translations, dtype=np.float64), (n_frames, n_joints, 3)).transpose(1, 0, 2)
    local_r = rotations.transpose(1, 0, 2, 3)
    world_pos = np.empty((n_joints, n_frames, 3))
    world_rot = np.empty((n_joints, n_frames, 3, 3))
    for j, p in enumerate(parents.tolist()):
        if p < 0:
            world_pos[j] = local_t[j]
            world_rot[j] = local_r[j]
        else:
            world_pos[j] = world_pos[p] + np.einsum("tab,tb->ta", world_rot[p], local_t[j])
            np.matmul(world_rot[p], local_r[j], out=world_rot[j])
    return (np.ascontiguousarray(world_pos.transpose(1, 0, 2)),
            np.ascontiguousarray(world_rot.transpose(1, 0, 2, 3)))


def longest_chain(parents: np.ndarray, lengths: np.ndarray) -> float:
    """Length of the longest path along the bones between any two joints (e.g. toe to head, hand to hand).

    `lengths[j]` is the length of the bone from joint j's parent to j (ignored for roots). Unlike a
    bounding box this does not depend on the pose, nor on the direction a rig's rest pose points.
    """
    parents = check_parents(parents).tolist()
    lengths = np.asarray(lengths, dtype=np.float64).tolist()
    down = [0.0] * len(parents)  # the longest path from each joint down into its subtree
    longest = 0.0
    for j in range(len(parents) - 1, -1, -1):  # children come after their parents
        p = parents[j]
        if p >= 0:
            through_parent = down[j] + lengths[j]
            longest = max(longest, down[p] + through_parent)  # joins the best branch found so far at p
            down[p] = max(down[p], through_parent)
    return float(longest)


def skeleton_from_pose(names: list[str], parents: np.ndarray, pose: np.ndarray, order: str = "ZXY"):
    """A BVH skeleton whose rest pose is `pose` [J, 3] (world positions of joints with a known hierarchy).

    For marker / joint-position data that has bones but no BVH (MHAD skeletal CSV, C3D of joint centres): offsets
    are the pose's bone vectors, the root gets 6 channels and every other joint 3 rotations in `order`, so inverse
    kinematics can solve a clip onto it and any BVH tool can open the result."""
    from dlord.formats.motion import BvhSkeleton

    parents = check_parents(parents)
    pose = np.asarray(pose, dtype=np.float64)
    offsets = np.where((parents >= 0)[:, None], pose - pose[np.maximum(parents, 0)], 0.0)
    rotations = [f"{axis}rotation" for axis in order]
    channels = [(["Xposition", "Yposition", "Zposition"] if p < 0 else []) + rotations for p in parents]
    return BvhSkeleton(names=list(names), parents=parents.copy(), offsets=offsets, channels=channels,
                       end_sites=[None] * len(names))


def static_root_markers(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """[J] bool: roots that mark a place, not a body part, so drawings and exports leave their link out.

    Bandai-Namco's `joint_Root` is one: it stays at the world origin while its only child (the hips) walks about,
    so a line from it to the child is a long false bone from the hips to the floor. The rule: a root with exactly
    one child, at the same place in every frame, whose distance to that child changes (no rigid bone does) or
    which sits at the world origin (how a one-frame T-pose shows it)."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    markers = np.zeros(len(parents), dtype=bool)
    for j in np.flatnonzero(parents < 0):
        children = np.flatnonzero(parents == j)
        track = positions[:, j]
        if len(children) != 1 or not np.isfinite(track).all() or np.ptp(track, axis=0).max() > 0:
            continue
        distance = np.linalg.norm(positions[:, children[0]] - track, axis=-1)
        distance = distance[np.isfinite(distance)]
        varies = len(distance) > 1 and np.ptp(distance) > 1e-4 * max(float(np.mean(distance)), 1e-12)
        markers[j] = varies or not np.any(track)
    return markers


def drop_static_roots(motion):
    """`motion` without its `static_root_markers` (the child becomes the root): what drawings show."""
    if not len(motion.parents):
        return motion
    markers = static_root_markers(motion.positions, motion.parents)
    if not markers.any():
        return motion
    return motion.subset([name for name, marker in zip(motion.joint_names, markers) if not marker])
