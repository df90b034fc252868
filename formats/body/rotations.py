"""Rotation maths, in one place, for BVH, inverse kinematics and glTF alike (numpy only, vectorized over frames).

Euler convention (BVH): the rotation channels of a joint, read left to right, compose as intrinsic
rotations, R = R_first @ R_second @ R_third; e.g. "Zrotation Xrotation Yrotation" gives
R = Rz(z) @ Rx(x) @ Ry(y). Angles are in degrees, column vectors (world = R @ local).
"""
from __future__ import annotations

import numpy as np

from dlord.formats.motion import BvhSkeleton

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_TINY = 1e-9
# Below this ratio of singular values the directions of a best fit are collinear (their roll is undetermined).
_COLLINEAR = 1e-3


EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


_AXIS = {"X": 0, "Y": 1, "Z": 2}


# Below this |cos(middle angle)| the first and third axes line up (gimbal lock): the third angle is set to 0.
_GIMBAL_EPS = 1e-9


def _check_order(order: str) -> tuple[int, int, int]:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise ValueError(f"rotation order must be one of {', '.join(EULER_ORDERS)}, got '{order}'")
    return tuple(_AXIS[a] for a in order)


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """[..., 3] angles in degrees, listed in `order` (e.g. "ZXY": z, x, y), to [..., 3, 3] matrices."""
    axes = _check_order(order)
    radians = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    if radians.shape[-1:] != (3,):
        raise ValueError(f"angles must be [..., 3], got {radians.shape}")
    radians = np.moveaxis(radians, -1, 0)
    cos, sin = np.cos(radians), np.sin(radians)
    # Built element-major, m[row, column] = [...], so that every step works on contiguous arrays.
    m = np.zeros((3, 3) + radians.shape[1:])
    first, i, j = axes[0], (axes[0] + 1) % 3, (axes[0] + 2) % 3
    m[first, first] = 1.0
    m[i, i], m[i, j], m[j, i], m[j, j] = cos[0], -sin[0], sin[0], cos[0]
    for k in (1, 2):  # R @ R_axis only mixes two columns of R: cheaper than a batched matmul
        i, j = (axes[k] + 1) % 3, (axes[k] + 2) % 3
        col_i, col_j = m[:, i].copy(), m[:, j]
        m[:, i] = col_i * cos[k] + col_j * sin[k]
        m[:, j] = col_j * cos[k] - col_i * sin[k]
    return np.ascontiguousarray(np.moveaxis(m, (0, 1), (-2, -1)))


def matrix_to_euler(matrices: np.ndarray, order: str) -> np.ndarray:
    """The inverse of `euler_to_matrix`: [..., 3, 3] rotations to [..., 3] degrees in `order`.

    The middle angle lies in [-90, 90]; at gimbal lock the third angle is 0 and the first takes the whole turn.
    """
    i, j, k = _check_order(order)
    R = np.asarray(matrices, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"matrices must be [..., 3, 3], got {R.shape}")
    # +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others: it flips the signs of the off-diagonal terms.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    cos_middle = np.hypot(R[..., i, i], R[..., i, j])
    middle = np.arctan2(sign * R[..., i, k], cos_middle)
    first = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    third = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    locked = cos_middle < _GIMBAL_EPS
    if np.any(locked):
        first = np.where(locked, np.arctan2(sign * R[..., k, j], R[..., j, j]), first)
        third = np.where(locked, 0.0, third)
    return np.rad2deg(np.stack([first, middle, third], axis=-1))


def full_rotation_order(channels: list[str]) -> str:
    """A joint's Euler order from its rotation channels, completed with the axes it lacks (their angle is 0)."""
    order = "".join(c[0] for c in channels if c in ROTATION_CHANNELS)
    return order + "".join(a for a in "XYZ" if a not in order)


def local_rotation_matrices(skeleton: BvhSkeleton, rotations: np.ndarray) -> np.ndarray:
    """Euler angles [T, J, 3] (each joint in its channel order) to local rotation matrices [T, J, 3, 3]."""
    orders = [full_rotation_order(c) for c in skeleton.channels]
    if len(set(orders)) == 1:
        return euler_to_matrix(rotations, orders[0])
    matrices = np.empty(rotations.shape + (3,))
    for order in set(orders):
        joints = [j for j, o in enumerate(orders) if o == order]
        matrices[:, joints] = euler_to_matrix(rotations[:, joints], order)
    return matrices


def unit_vectors(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directions of the vectors [..., 3] (zero vectors stay ~0) and their lengths [...]."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    norm = np.sqrt(x * x + y * y + z * z)  # np.linalg.norm's sum, without its axis handling
    return v / np.maximum(norm, _TINY)[..., None], norm


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for [..., 3] vectors (np.cross without its axis handling, which costs more than the product); each
    component a contiguous array (`_components_first`)."""
    out = _components_first(np.broadcast_shapes(a.shape, b.shape), 1)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _components_first(shape: tuple, trailing: int) -> np.ndarray:
    """An empty array of `shape` whose last `trailing` axes are outermost in memory: filled and read one component
    at a time over many frames (inverse kinematics walks [3, 3, T] runs of frames), each is a contiguous run."""
    empty = np.empty(shape[-trailing:] + shape[:-trailing])
    return np.moveaxis(empty, tuple(range(trailing)), tuple(range(-trailing, 0)))


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[..., 3, 3]: the smallest rotation taking direction a onto direction b (both [..., 3]).

    Rodrigues with axis v = a x b and cos = a . b (unit a, b): I + [v]x + [v]x^2 / (1 + cos), element by element."""
    a, _ = unit_vectors(a)
    b, _ = unit_vectors(b)
    axis = cross(a, b)
    cos = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    factor = 1.0 / np.maximum(1.0 + cos, _TINY)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y * factor, x * z * factor, y * z * factor
    rot = _components_first(a.shape + (3,), 2)
    rot[..., 0, 0] = 1.0 - (yy + zz) * factor
    rot[..., 1, 1] = 1.0 - (xx + zz) * factor
    rot[..., 2, 2] = 1.0 - (xx + yy) * factor
    rot[..., 0, 1], rot[..., 1, 0] = xy - z, xy + z
    rot[..., 0, 2], rot[..., 2, 0] = xz + y, xz - y
    rot[..., 1, 2], rot[..., 2, 1] = yz - x, yz + x
    opposite = cos < -1.0 + 1e-9
    if np.any(opposite):  # half turn about any axis perpendicular to a
        helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        n, _ = unit_vectors(cross(a, helper))
        half = 2.0 * n[..., :, None] * n[..., None, :] - np.eye(3)
        rot = np.where(opposite[..., None, None], half, rot)
    return rot


def best_fit_rotation(local_dirs: np.ndarray, world_dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch / Wahba: rotations [T, 3, 3] taking local_dirs [T, N, 3] closest onto world_dirs, and a [T] mask
    of the frames where the directions are collinear (the roll about them is then undetermined)."""
    covariance = np.einsum("tni,tnj->tij", world_dirs, local_dirs)
    u, s, vt = np.linalg.svd(covariance)
    flip = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= flip[..., None]
    collinear = s[:, 1] < _COLLINEAR * np.maximum(s[:, 0], _TINY)
    return u @ vt, collinear


def matrix_to_quaternion(matrices: np.ndarray) -> np.ndarray:
    """[..., 3, 3] rotations to unit quaternions [..., 4] in glTF order (x, y, z, w), w >= 0 (Shepperd's method)."""
    m = np.asarray(matrices, dtype=np.float64)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = np.stack([  # each row is 4 * q * (the component it is built around), all exact
        np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1],
                  1 + trace], -1),
        np.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0],
                  m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
        np.stack([m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                  m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]], -1),
    ], axis=-2)
    pivot = np.argmax(np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1), axis=-1)
    q = np.take_along_axis(candidates, pivot[..., None, None], axis=-2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def continuous(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so neighbours are on the same side (q and -q are one rotation): glTF interpolates
    the stored components linearly, and a sign jump would spin the joint the long way round."""
    q = quaternions.copy()
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    q[1:] *= np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)[..., None]
    return q
