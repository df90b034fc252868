"""Rotation maths, in one place, for BVH, inverse kinematics and glTF alike (numpy only, vectorized over frames).

Euler convention (BVH): the rotation channels of a joint, read left to right, compose as intrinsic
rotations, R = R_first @ R_second @ R_third; e.g. "Zrotation Xrotation Yrotation" gives
R = Rz(z) @ Rx(x) @ Ry(y). Angles are in degrees, column vectors (world = R @ local).
"""
from __future__ import annotations

import numpy as np

from dlord.formats.body.geometry import vector_lengths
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


def local_rotation_matrices(skeleton: BvhSkeleton, rotations: np.ndarray, joints: list[int] | None = None
                            ) -> np.ndarray:
    """Euler angles [T, J, 3] (each joint in its channel order) to local rotation matrices [T, J, 3, 3]; with
    `joints`, the angles and matrices of those joints only ([T, len(joints), ...])."""
    orders = [full_rotation_order(skeleton.channels[j]) for j in (range(len(skeleton.channels)) if joints is None
                                                                    else joints)]
    if len(set(orders)) == 1:
        return euler_to_matrix(rotations, orders[0])
    matrices = np.empty(rotations.shape + (3,))
    for order in set(orders):
        which = [k for k, o in enumerate(orders) if o == order]
        matrices[:, which] = euler_to_matrix(rotations[:, which], order)
    return matrices


def three_channel_joints(skeleton: BvhSkeleton) -> list[int]:
    """The joints that turn freely (three rotation channels): those the inverse kinematics solves."""
    return [j for j, channels in enumerate(skeleton.channels) if sum(c in ROTATION_CHANNELS for c in channels) == 3]


def local_euler(skeleton: BvhSkeleton, matrices: np.ndarray, joints: list[int]) -> np.ndarray:
    """The inverse of `local_rotation_matrices` for some `joints`: matrices [T, len(joints), 3, 3] to Euler angles
    [T, len(joints), 3] in each joint's channel order (the middle angle in [-90, 90])."""
    orders = [full_rotation_order(skeleton.channels[j]) for j in joints]
    angles = np.empty(matrices.shape[:-1])
    for order in set(orders):
        which = [k for k, o in enumerate(orders) if o == order]
        angles[:, which] = matrix_to_euler(matrices[:, which], order)
    return angles


def unit_vectors(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directions of the vectors [..., 3] (zero vectors stay ~0) and their lengths [...]."""
    norm = vector_lengths(v)
    return v / np.maximum(norm, _TINY)[..., None], norm


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for [..., 3] vectors (np.cross without its axis handling, which costs more than the product); each
    component a contiguous array (`_components_first`)."""
    out = _components_first(np.broadcast_shapes(a.shape, b.shape), 1, np.result_type(a, b, np.float32))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _components_first(shape: tuple, trailing: int, dtype=np.float64) -> np.ndarray:
    """An empty array of `shape` whose last `trailing` axes are outermost in memory: filled and read one component
    at a time over many frames (inverse kinematics walks [3, 3, T] runs of frames), each is a contiguous run."""
    empty = np.empty(shape[-trailing:] + shape[:-trailing], dtype)
    return np.moveaxis(empty, tuple(range(trailing)), tuple(range(-trailing, 0)))


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """[..., 3, 3]: the rotations by `angle` [...] (radians, right-handed) about unit `axis` [..., 3] (Rodrigues:
    cos I + sin [axis]x + (1 - cos) axis axis^T), each component a contiguous array (`_components_first`)."""
    axis = np.asarray(axis)
    cos, sin = np.cos(angle), np.sin(angle)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    rot = _components_first(np.broadcast_shapes(axis.shape[:-1], np.shape(angle)) + (3, 3), 2,
                            np.result_type(axis, angle, np.float32))
    for i in range(3):
        for j in range(3):
            rot[..., i, j] = (1.0 - cos) * axis[..., i] * axis[..., j]
        rot[..., i, i] += cos
    rot[..., 0, 1] -= sin * z
    rot[..., 1, 0] += sin * z
    rot[..., 0, 2] += sin * y
    rot[..., 2, 0] -= sin * y
    rot[..., 1, 2] -= sin * x
    rot[..., 2, 1] += sin * x
    return rot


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
    rot = _components_first(a.shape + (3,), 2, np.result_type(a, b, np.float32))
    rot[..., 0, 0] = 1.0 - (yy + zz) * factor
    rot[..., 1, 1] = 1.0 - (xx + zz) * factor
    rot[..., 2, 2] = 1.0 - (xx + yy) * factor
    rot[..., 0, 1], rot[..., 1, 0] = xy - z, xy + z
    rot[..., 0, 2], rot[..., 2, 0] = xz + y, xz - y
    rot[..., 1, 2], rot[..., 2, 1] = yz - x, yz + x
    opposite = cos < -1.0 + (1e-9 if cos.dtype == np.float64 else 1e-6)  # (float32: -1 + 1e-9 rounds to -1)
    if np.any(opposite):  # half turn about any axis perpendicular to a
        helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        n, _ = unit_vectors(cross(a, helper))
        half = 2.0 * n[..., :, None] * n[..., None, :] - np.eye(3)
        rot = np.where(opposite[..., None, None], half, rot)
    return rot


def best_fit_rotation(local_dirs: np.ndarray, world_dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch / Wahba: rotations [T, 3, 3] taking local_dirs [T, N, 3] closest onto world_dirs, and a [T] mask
    of the frames where the directions are collinear (the roll about them is then undetermined).

    Element by element over frames (np.linalg.svd costs ~5 us a 3x3 matrix): the rotation is the quaternion
    of the largest eigenvalue of Horn's symmetric 4x4 matrix, the eigenvalue found by Newton's method from
    above on its characteristic polynomial (Theobald's QCP), the quaternion a row of the adjugate; collinear
    where the second singular value of the directions' covariance is below `_COLLINEAR` of the first."""
    # [3, 3, T]: sum of world x local^T, in float64 whatever the directions' type (in float32 the eigenvalue, and
    # so the rotation, lose 1e-5 to 1e-4 to the quartic's conditioning)
    m = np.einsum("...ni,...nj->ij...", world_dirs, local_dirs, dtype=np.float64)
    m = m / np.maximum(np.sqrt((m * m).sum((0, 1))), _TINY)  # at unit (Frobenius) size: the fit does not change
    (xx, yx, zx), (xy, yy, zy), (xz, yz, zz) = m  # s_ab = sum of local_a world_b = m[b, a]
    k = np.empty((4, 4) + xx.shape)  # Horn's symmetric matrix, filled in place (np.array of its 16 entries: 2x slower)
    k[0, 0], k[1, 1], k[2, 2], k[3, 3] = xx + yy + zz, xx - yy - zz, yy - xx - zz, zz - xx - yy
    k[0, 1] = k[1, 0] = yz - zy
    k[0, 2] = k[2, 0] = zx - xz
    k[0, 3] = k[3, 0] = xy - yx
    k[1, 2] = k[2, 1] = xy + yx
    k[1, 3] = k[3, 1] = zx + xz
    k[2, 3] = k[3, 2] = yz + zy
    # det(K - x I) = x^4 + c2 x^2 + c1 x + c0 (K is traceless)
    c2 = -2.0 * (m * m).sum((0, 1))
    c1 = -8.0 * _det3(m)
    c0 = _det4(k)
    value = np.full(c0.shape, np.sqrt(3.0))  # above the largest eigenvalue: the sum of m's singular values
    todo, x = np.arange(value.size), value.copy()  # the frames still stepping, their values and coefficients
    for _ in range(_NEWTON_STEPS):  # monotone from above; quadratic once near
        slope = (4.0 * x * x + 2.0 * c2) * x + c1
        step = np.divide(((x * x + c2) * x + c1) * x + c0, slope, out=np.zeros_like(x), where=slope > _TINY)
        going = np.abs(step) > 1e-13 * np.maximum(x, 1.0)
        x = x - step
        value[todo] = x
        if not going.all():  # (the rest kept together: each step then reads contiguous coefficients)
            todo, x, c0, c1, c2 = todo[going], x[going], c0[going], c1[going], c2[going]
        if not len(todo):
            break
    for i in range(4):  # K - value I, in place (off the diagonal K - 0 is K)
        k[i, i] -= value
    rows = _adjugate_rows(k)  # [4, 4, T]: each row parallel to the quaternion (where it is not ~0)
    best = np.argmax((rows * rows).sum(1), axis=0)
    w, x, y, z = np.take_along_axis(rows, best[None, None], axis=0)[0]
    norm = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = (c / np.maximum(norm, _TINY) for c in (w, x, y, z))
    w = np.where(norm > _TINY, w, 1.0)  # (no fit at all: collinear below, the identity here)
    rotation = _components_first(w.shape + (3, 3), 2, w.dtype)
    rotation[..., 0, 0], rotation[..., 1, 1], rotation[..., 2, 2] = (1 - 2 * (y * y + z * z), 1 - 2 * (x * x + z * z),
                                                                   1 - 2 * (x * x + y * y))
    rotation[..., 0, 1], rotation[..., 1, 0] = 2 * (x * y - w * z), 2 * (x * y + w * z)
    rotation[..., 0, 2], rotation[..., 2, 0] = 2 * (x * z + w * y), 2 * (x * z - w * y)
    rotation[..., 1, 2], rotation[..., 2, 1] = 2 * (y * z - w * x), 2 * (y * z + w * x)
    first, second = _top_singular_values(m)
    return rotation, second < _COLLINEAR * np.maximum(first, _TINY)


_NEWTON_STEPS = 60  # at most: a frame whose eigenvalue repeats (collinear directions, whose fit is not used)
# converges only linearly


def _det3(m) -> np.ndarray:
    """det of [3, 3, ...] element-major matrices (or 3 x 3 nested lists of arrays)."""
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def _minor(a: np.ndarray, row: int, column: int) -> list:
    """[a] without `row` and `column`, as nested lists of its elements' arrays (no copies)."""
    return [[a[r, c] for c in range(len(a)) if c != column] for r in range(len(a)) if r != row]


def _adjugate_rows(a: np.ndarray) -> np.ndarray:
    """adj(a) of a symmetric [4, 4, ...] element-major matrix (rows = columns): row i, entry j the cofactor (j, i)."""
    out = np.empty_like(a)
    for i in range(4):
        for j in range(i, 4):  # adj of a symmetric matrix is symmetric: 10 cofactors, not 16
            out[i, j] = (-1) ** (i + j) * _det3(_minor(a, j, i))
            if j != i:
                out[j, i] = out[i, j]
    return out


def _det4(a: np.ndarray) -> np.ndarray:
    """det of [4, 4, ...] element-major matrices (Laplace expansion along the first row)."""
    return sum((-1) ** j * a[0, j] * _det3(_minor(a, 0, j)) for j in range(4))


def _top_singular_values(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two largest singular values of [3, 3, ...] element-major matrices: square roots of the eigenvalues of
    m^T m, by the trigonometric solution of its characteristic cubic."""
    c = np.einsum("ki...,kj...->ij...", m, m)
    mean = (c[0, 0] + c[1, 1] + c[2, 2]) / 3.0
    off = c[0, 1] ** 2 + c[0, 2] ** 2 + c[1, 2] ** 2
    spread = np.sqrt(((c[0, 0] - mean) ** 2 + (c[1, 1] - mean) ** 2 + (c[2, 2] - mean) ** 2 + 2.0 * off) / 6.0)
    for i in range(3):  # c - mean I, in place (off the diagonal c - 0 is c)
        c[i, i] -= mean
    angle = np.arccos(np.clip(_det3(c / np.maximum(spread, _TINY)) / 2.0, -1.0, 1.0)) / 3.0
    largest = mean + 2.0 * spread * np.cos(angle)
    smallest = mean + 2.0 * spread * np.cos(angle + 2.0 * np.pi / 3.0)
    middle = 3.0 * mean - largest - smallest
    return np.sqrt(np.maximum(largest, 0.0)), np.sqrt(np.maximum(middle, 0.0))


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


def quaternion_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """[..., 4] quaternions (x, y, z, w), of any length (normalized here), to [..., 3, 3] rotations."""
    q = np.asarray(quaternions, dtype=np.float64)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    m[..., 2, 0], m[..., 2, 1], m[..., 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return m
