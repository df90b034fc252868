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

    The middle angle lies in [-90, 90]; at gimbal lock the third angle is 0 and the first takes the whole turn
    (`continuous_euler` shares it out where angles go on from a frame before).
    """
    return _euler_and_lock(matrices, order)[0]


def _euler_and_lock(matrices: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray]:
    """(`matrix_to_euler`, where its rotations are at gimbal lock [...])."""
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
    return np.rad2deg(np.stack([first, middle, third], axis=-1)), locked


def full_rotation_order(channels: list[str]) -> str:
    """A joint's Euler order from its rotation channels, completed with the axes it lacks (their angle is 0)."""
    order = "".join(c[0] for c in channels if c in ROTATION_CHANNELS)
    return order + "".join(a for a in "XYZ" if a not in order)


def continuous_euler(matrices: np.ndarray, orders: list[str], previous: np.ndarray | None = None,
                     starts: np.ndarray | None = None) -> np.ndarray:
    """Euler degrees [T, J, 3] of rotations [T, J, 3, 3] (joint j's in orders[j]) whose channels step as little as
    these rotations allow, for every writer of Euler channels: a curve editor shows each channel as a curve, and
    `matrix_to_euler` frame by frame jumps where its middle angle would pass 90 degrees or a channel 180. (Near the
    lock, not at it, no triple helps: a rotation passing a small angle from it swings a and c up to ~90 degrees
    while it barely turns, the channel order's own singularity.)

    Each rotation has two Euler triples (a, b, c) and (a + 180, 180 - b, c + 180), each up to turns of 360 on any
    channel; frame by frame the one nearest the frame before is kept (the sum of the channels' steps). Clips lie
    one after another from `starts` (default: one clip); a clip's first frame is `matrix_to_euler`'s, or with
    `previous` [clips, J, 3] (the angles it goes on from: the clip's prior, or the frames before it) the triple
    nearest those. At gimbal lock a rotation fixes only a + c or a - c (`_share_locked_turns`). Vectorized over
    frames and joints (`_nearest_triples`) but for joints at gimbal lock, a few numpy calls per run of such frames.
    """
    n_frames, n_joints = np.shape(matrices)[:2]
    starts = np.zeros(1, np.int64) if starts is None else np.asarray(starts, np.int64)
    principal = np.empty((n_frames, n_joints, 3))
    locked = np.empty((n_frames, n_joints), bool)
    for order in set(orders):
        joints = [j for j, o in enumerate(orders) if o == order]
        principal[:, joints], locked[:, joints] = _euler_and_lock(
            matrices if len(joints) == n_joints else matrices[:, joints], order)
    dual = _dual(principal)
    out = _nearest_triples(principal, dual, previous, starts)
    if locked.any():
        _share_locked_turns(out, principal, dual, locked, orders, previous, starts)
    return out


def continuous_euler_in_blocks(n_frames: int, matrices_of, orders: list[str], block: int) -> np.ndarray:
    """`continuous_euler` [T, J, 3] of a long clip's rotations, `block` frames at a time, each block going on from
    the one before (the whole clip's angles, in working arrays of a block): `matrices_of(rows)` gives the
    rotations [n, J, 3, 3] of a slice of frames."""
    out = np.empty((n_frames, len(orders), 3))
    for start in range(0, n_frames, block):
        rows = slice(start, start + block)
        out[rows] = continuous_euler(matrices_of(rows), orders, out[start - 1][None] if start else None)
    return out


def _dual(principal: np.ndarray) -> np.ndarray:
    """The other Euler triple of each rotation [..., 3]: (a + 180, 180 - b, c + 180)."""
    dual = principal + np.array([180.0, 0.0, 180.0])
    dual[..., 1] = 180.0 - principal[..., 1]
    return dual


def _nearest_triples(principal: np.ndarray, dual: np.ndarray, previous: np.ndarray | None,
                     starts: np.ndarray) -> np.ndarray:
    """`continuous_euler` of the triples [T, J, 3], the gimbal lock aside. Which triple is nearest depends on the
    previous frame's choice only (not on its turns), so each frame's choice is a map of the previous one (keep,
    flip or a constant), solved for all frames at once by a scan; the turns then follow from wrapped differences
    between consecutive choices."""
    n_frames, n_joints = principal.shape[:2]
    # The cost of a step is the sum of its wrapped angle changes. From p[t-1] to p[t] it equals d[t-1] to d[t]
    # (the 180s cancel, the middle angle changes sign), and from p[t-1] to d[t] equals d[t-1] to p[t]: so a frame
    # keeps the previous frame's choice where staying is cheaper and switches where crossing is (ties: principal).
    same = np.abs(_turns_off(principal[1:] - principal[:-1])).sum(-1)  # [T-1, J]
    cross = np.abs(_turns_off(dual[1:] - principal[:-1])).sum(-1)
    after_principal, after_dual = cross < same, same < cross  # the choice at t when t-1 chose principal / dual
    # choice[t] = map_t(choice[t-1]), each map keep, switch or a constant (a clip's first frame: its own choice):
    # scanned for all frames at once
    constant = np.concatenate([np.ones((1, n_joints), bool), after_principal == after_dual])
    value = np.concatenate([np.zeros((1, n_joints), bool), after_principal])  # the choice where the map is constant
    flips = np.concatenate([np.zeros((1, n_joints), np.int64), after_principal & ~after_dual])
    constant[starts] = True
    if previous is not None:
        value[starts] = (np.abs(_wrap(dual[starts] - previous)).sum(-1)
                         < np.abs(_wrap(principal[starts] - previous)).sum(-1))
    else:
        value[starts] = False
    flips[starts] = 0
    switches = flips.cumsum(0)
    last = np.maximum.accumulate(np.where(constant, np.arange(n_frames)[:, None], 0), axis=0)
    columns = np.arange(n_joints)
    use_dual = value[last, columns] ^ ((switches - switches[last, columns]) % 2 == 1)
    chosen = np.where(use_dual[..., None], dual, principal)
    # out[t] = out[t-1] + wrap(chosen[t] - out[t-1]) = chosen[t] + 360 turns[t]; wrap(x) = x - 360 floor((x+180)/360)
    steps = np.empty((n_frames, n_joints, 3))
    steps[1:] = -np.floor((chosen[1:] - chosen[:-1] + 180.0) / 360.0)
    steps[starts] = 0.0 if previous is None else np.round((previous - chosen[starts]) / 360.0)
    turns = steps.cumsum(0)  # whole numbers: exact; each clip's count starts at its first frame
    turns -= np.repeat(turns[starts] - steps[starts], np.diff(np.append(starts, n_frames)), axis=0)
    return chosen + 360.0 * turns


def _share_locked_turns(out: np.ndarray, principal: np.ndarray, dual: np.ndarray, locked: np.ndarray,
                        orders: list[str], previous: np.ndarray | None, starts: np.ndarray) -> None:
    """`continuous_euler` at gimbal lock, in place: there a rotation fixes only a + s c (s = +1 where the middle
    angle is +90 in a cyclic order, XYZ, YZX, ZXY, or -90 in another; else -1), and `matrix_to_euler` puts it all
    on a. Each locked frame takes the (a, c) nearest the frame before: the change of a + s c since then shared
    equally between the two (frames in a run of locks go on turning both by halves); the frames after a run are
    chosen again from its last. A clip's first frame without `previous` stays `matrix_to_euler`'s."""
    n_frames = len(out)
    first = np.zeros(n_frames, bool)
    first[starts] = True
    clip = np.cumsum(first) - 1
    cyclic = np.array([1.0 if ("XYZ".index(o[1]) - "XYZ".index(o[0])) % 3 == 1 else -1.0 for o in orders])
    for j in np.nonzero(locked.any(0))[0]:
        lock, sign = locked[:, j], cyclic[j] * np.sign(principal[:, j, 1])
        begins = lock & (first | ~np.roll(lock, 1) | (sign != np.roll(sign, 1)))  # (a run of s's sign, in a clip)
        ends = np.append(np.nonzero(~lock | begins | first)[0], n_frames)  # (where a run stops)
        stops = np.append(np.nonzero(begins | first)[0], n_frames)  # (where the frames after a run stop)
        for r0 in np.nonzero(begins)[0].tolist():
            r1 = int(ends[np.searchsorted(ends, r0, "right")])
            theta, s = principal[r0:r1, j, 0], sign[r0]
            halves = np.empty(r1 - r0)
            halves[1:] = _wrap(np.diff(theta)) / 2
            if first[r0] and previous is None:
                before = np.array([theta[0], principal[r0, j, 1], 0.0])
                halves[0] = 0.0
            else:
                before = previous[clip[r0], j] if first[r0] else out[r0 - 1, j]
                halves[0] = _wrap(theta[0] - before[0] - s * before[2]) / 2
            shared = np.cumsum(halves)
            out[r0:r1, j, 0] = before[0] + shared
            out[r0:r1, j, 1] = principal[r0:r1, j, 1] + 360.0 * np.round((before[1] - principal[r0:r1, j, 1]) / 360.0)
            out[r0:r1, j, 2] = before[2] + s * shared
            if r1 < n_frames and not first[r1] and not lock[r1]:
                rows = slice(r1, int(stops[np.searchsorted(stops, r1)]))
                out[rows, j] = _nearest_triples(principal[rows, j:j + 1], dual[rows, j:j + 1],
                                                out[r1 - 1, j][None, None], np.zeros(1, np.int64))[:, 0]


def _wrap(degrees: np.ndarray) -> np.ndarray:
    return (degrees + 180.0) % 360.0 - 180.0


def _turns_off(degrees: np.ndarray) -> np.ndarray:
    """`_wrap` by floor (faster than %, the same up to rounding): for costs that are compared."""
    return degrees - 360.0 * np.floor((degrees + 180.0) / 360.0)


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
