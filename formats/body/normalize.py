"""The paper's normalization (§III-A, DESIGN.md §2) as one reversible transform.

Per clip (`Normalizer.canonicalize`): joint subset -> Z-up -> resample to T frames -> subtract the root of frame 0
-> yaw about z so that at frame 0 the left->right hip line is parallel to y and the subject faces +x.
`ClipTransform` keeps what undoes that. Over the training split (`Normalizer.fit`): a scaling method (`NormStats`);
"paper" = per-axis offset and ONE common scale so training values fill [0, 1]. Methods are looked up in
`SCALINGS`, so another representation is one more entry.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from dlord.formats.body.joints import HIP_CANDIDATES, ROOT_CANDIDATES, find_joint
from dlord.formats.errors import FormatError, JointMismatch
from dlord.formats.motion import Motion


# Proper rotations (det +1) taking a source's up axis to +z.
_TO_Z_UP = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +90 deg about x: (x, y, z) -> (x, -z, y)
    "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),  # -90 deg about y: (x, y, z) -> (-z, y, x)
}


def up_rotation(up_axis: str) -> np.ndarray:
    try:
        return _TO_Z_UP[up_axis.lower()]
    except KeyError:
        raise ValueError(f"unknown up axis '{up_axis}' (x, y or z)") from None


def yaw_matrix(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotated(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """points [..., 3] @ matrix [3, 3] as one matrix product (numpy multiplies a [T, J, 3] stack J rows at a time:
    twice the time on a clip)."""
    points = np.asarray(points)
    return (points.reshape(-1, 3) @ matrix).reshape(points.shape[:-1] + (matrix.shape[-1],))


def facing_yaw(across: np.ndarray) -> float | None:
    """The rotation about z (radians, in [-pi, pi]) that turns `across` (left hip - right hip, Z-up) to +y, so that
    the body faces +x; None when `across` has no ground-plane length."""
    if np.hypot(across[0], across[1]) < 1e-9:
        return None
    yaw = float(np.pi / 2 - np.arctan2(across[1], across[0]))
    return float(np.arctan2(np.sin(yaw), np.cos(yaw)))


def resample(positions: np.ndarray, frames: int) -> np.ndarray:
    """Linear interpolation in time from positions.shape[0] to `frames` frames over the same duration."""
    n = positions.shape[0]
    if n == frames:
        return positions.copy()
    if n == 1:
        return np.repeat(positions, frames, axis=0)
    lo, w = _resample_rows(n, frames, positions.ndim)
    return (1.0 - w) * positions[lo] + w * positions[lo + 1]


def upsample_smooth(positions: np.ndarray, frames: int) -> np.ndarray:
    """`resample` to more frames by a Catmull-Rom spline through the frames, not by straight lines:
    a generated clip's 256 frames over a 10-s output at 120 fps are 25 a second, and lines between them moved every
    joint at one speed for five frames, then turned (a corner in every curve of a curve editor, a judder; the head's
    acceleration zero on 66 % of frames, its 99th percentile 3x real takes'). To as many frames or fewer: `resample`."""
    n = positions.shape[0]
    if frames <= n or n < 3:
        return resample(positions, frames)
    lo, w = _resample_rows(n, frames, positions.ndim)
    ends = np.concatenate([2.0 * positions[:1] - positions[1:2], positions, 2.0 * positions[-1:] - positions[-2:-1]])
    # each span's four frames (the frames beyond either end: lines on from it) and its curve's terms, once a span
    # rather than once an output frame (the same operations on the same values)
    before, p0, p1, after = (ends[k:n - 1 + k] for k in range(4))
    slope, bend = p1 - before, before - 2.5 * p0 + 2.0 * p1 - 0.5 * after
    turn = 1.5 * (p0 - p1) + 0.5 * (after - before)
    w2, w3 = w * w, w * w * w
    return p0[lo] + 0.5 * w * slope[lo] + w2 * bend[lo] + w3 * turn[lo]


def _resample_rows(n: int, frames: int, ndim: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, w) of `resample` from n > 1 frames: frame t of the result is (1 - w[t]) x[lo[t]] + w[t] x[lo[t] + 1]."""
    t = np.linspace(0.0, n - 1, frames)
    lo = np.minimum(np.floor(t).astype(np.int64), n - 2)
    return lo, (t - lo).reshape(-1, *([1] * (ndim - 1)))


def resample_blocks(blocks, n: int, frames: int) -> list[np.ndarray]:
    """`resample` of several arrays of a clip of `n` frames given as consecutive blocks of frames (an iterable of
    tuples of arrays [m, ...], the same m frames each): for each array the same numbers, holding only the rows read
    (two per output frame), so a long clip need never be whole."""
    if n in (1, frames):
        return [rows if n == frames else np.repeat(rows, frames, axis=0)
                for rows in _gather(blocks, n, [np.arange(n)])]
    weight, gathered = resample_pairs(blocks, n, frames)
    out = []
    for k in range(0, len(gathered), 2):
        below, above = gathered[k], gathered[k + 1]
        gathered[k] = gathered[k + 1] = None  # (each array's rows let go of once blended)
        out.append(blend_rows(below, above, weight))
        del below, above
    return out


def resample_pairs(blocks, n: int, frames: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """What `resample_blocks` blends, from n > 1 frames: (the weight [frames] of the frame after, and for each array
    its frames before and after each output frame: [array 0 before, array 0 after, array 1 before, ...])."""
    lo, weight = _resample_rows(n, frames, 1)
    return weight, _gather(blocks, n, [lo, lo + 1])


def blend_rows(below: np.ndarray, above: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(1 - weight) below + weight above along the first axis, a block of rows at a time (into `below` where its
    type holds the result: no whole-length temporaries)."""
    weight = weight.reshape(-1, *([1] * (below.ndim - 1)))
    kind = np.result_type(below, weight)
    blended = below if below.dtype == kind else np.empty(below.shape, kind)
    for start in range(0, len(below), BLEND_FRAMES):
        rows = slice(start, start + BLEND_FRAMES)
        blended[rows] = (1.0 - weight[rows]) * below[rows] + weight[rows] * above[rows]
    return blended


BLEND_FRAMES = 8192  # output frames `resample_blocks` blends at once


def _gather(blocks, n: int, indices: list[np.ndarray]) -> list[np.ndarray]:
    """For each array of the blocks (see `resample_blocks`) and each array of (ascending) frame indices, those
    frames, array by array: [array 0 at indices 0, array 0 at indices 1, ..., array 1 at indices 0, ...]."""
    out, start = None, 0
    for block in blocks:
        if out is None:
            out = [np.empty((len(rows),) + a.shape[1:], a.dtype) for a in block for rows in indices]
        end = start + len(block[0])
        for k, (a, rows) in enumerate((a, rows) for a in block for rows in indices):
            first, last = np.searchsorted(rows, [start, end])
            out[k][first:last] = a[rows[first:last] - start]
        start = end
    if start != n:
        raise ValueError(f"blocks of {start} frames in all, for a clip of {n}")
    return out


@dataclass
class ClipTransform:
    """What undoes `canonicalize` for one clip: positions_source = R_up^T (R_yaw^T p + root_offset), then
    resampled back to n_frames at fps. root_offset is in the Z-up frame, in the source's units; yaw (radians)
    is the rotation about z that was applied."""

    root_offset: np.ndarray
    yaw: float
    n_frames: int
    fps: float
    units: str
    up_axis: str

    def timing(self, frames: int | None = None, fps: float | None = None) -> tuple[int, float]:
        """(frames, fps) of an output: the original by default; a given fps alone keeps the duration; given
        frames play at the given fps, else at the clip's own rate (an animator's scene rate stays)."""
        if frames is None and fps is None:
            return self.n_frames, self.fps
        if frames is None:
            duration = (self.n_frames - 1) / self.fps if self.n_frames > 1 else 0.0
            return max(1, int(round(duration * fps)) + 1), float(fps)
        return int(frames), float(fps if fps is not None else self.fps)


@dataclass
class NormStats:
    """Scaling fitted on the training split. For "paper": x_norm = (x - offset) / scale."""

    method: str
    offset: np.ndarray
    scale: float
    frames: int
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"method": self.method, "offset": [float(v) for v in self.offset], "scale": float(self.scale),
                "frames": int(self.frames), **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> "NormStats":
        known = {"method", "offset", "scale", "frames"}
        return cls(method=str(d["method"]), offset=np.asarray(d["offset"], dtype=np.float64),
                   scale=float(d["scale"]), frames=int(d["frames"]),
                   extra={k: v for k, v in d.items() if k not in known})


@dataclass(frozen=True)
class Scaling:
    """A normalization method over canonical clips: fit(stacked [N,T,J,3], frames) -> NormStats, apply, invert."""

    fit: Callable[[np.ndarray, int], NormStats]
    apply: Callable[[np.ndarray, NormStats], np.ndarray]
    invert: Callable[[np.ndarray, NormStats], np.ndarray]


def _paper_fit(stacked: np.ndarray, frames: int) -> NormStats:
    low = stacked.reshape(-1, 3).min(axis=0).astype(np.float64)
    high = stacked.reshape(-1, 3).max(axis=0).astype(np.float64)
    scale = float((high - low).max())
    return NormStats("paper", low, scale if scale > 0 else 1.0, frames)


SCALINGS: dict[str, Scaling] = {
    "paper": Scaling(
        fit=_paper_fit,
        apply=lambda x, st: ((x - st.offset) / st.scale).astype(np.float32),
        invert=lambda x, st: np.asarray(x, np.float64) * st.scale + st.offset,
    ),
}


def _scaling(method: str) -> Scaling:
    try:
        return SCALINGS[method]
    except KeyError:
        raise ValueError(f"unknown normalization '{method}' (known: {', '.join(SCALINGS)})") from None


class Normalizer:
    """The paper's normalization. `joints`: subset by name (None = all); `hips`: (left, right) names (None =
    search HIP_CANDIDATES); `root`: joint whose frame-0 position becomes the origin (None = Hips/Pelvis if
    present, else the skeleton root, else the hip midpoint); `method`: a key of SCALINGS."""

    def __init__(self, frames: int = 256, joints: Sequence[str] | None = None,
                 hips: tuple[str, str] | None = None, root: str | None = None, method: str = "paper"):
        if frames < 2:
            raise ValueError(f"frames must be at least 2, got {frames}")
        self.frames = int(frames)
        self.joints = list(joints) if joints else None
        self.hips = tuple(hips) if hips else None
        self.root = root
        self.method = method
        _scaling(method)

    # ---------------------------------------------------------------- per clip
    def select(self, motion: Motion) -> Motion:
        """The joint subset, matched by exact name, then ignoring a 'Subject:' prefix."""
        if self.joints is None:
            return motion
        names = []
        for want in self.joints:
            i = find_joint(motion.joint_names, want)
            if i is None:
                missing = [j for j in self.joints if find_joint(motion.joint_names, j) is None]
                raise JointMismatch(motion.source or None,
                                    f"joints not in this file: {', '.join(missing[:8])}"
                                    + (f" (+{len(missing) - 8} more)" if len(missing) > 8 else ""))
            names.append(motion.joint_names[i])
        return motion.subset(names)

    def _hip_indices(self, motion: Motion) -> tuple[int, int]:
        pairs = [self.hips] if self.hips else list(HIP_CANDIDATES)
        for left, right in pairs:
            li, ri = find_joint(motion.joint_names, left), find_joint(motion.joint_names, right)
            if li is not None and ri is not None:
                return li, ri
        tried = ", ".join(f"{l}/{r}" for l, r in pairs)
        raise JointMismatch(motion.source or None,
                            f"no hip joints found to set the facing direction (tried {tried}); give --hips LEFT,RIGHT")

    def _root_position(self, motion: Motion, positions: np.ndarray, hips: tuple[int, int]) -> np.ndarray:
        if self.root is not None:
            i = find_joint(motion.joint_names, self.root)
            if i is None:
                raise JointMismatch(motion.source or None, f"root joint '{self.root}' is not in this file")
            return positions[0, i]
        for name in ROOT_CANDIDATES:
            if (i := find_joint(motion.joint_names, name)) is not None:
                return positions[0, i]
        if len(motion.parents) and (motion.parents < 0).sum() == 1:
            return positions[0, int(np.nonzero(motion.parents < 0)[0][0])]
        return 0.5 * (positions[0, hips[0]] + positions[0, hips[1]])

    def canonicalize(self, motion: Motion) -> tuple[np.ndarray, ClipTransform]:
        """[T, J, 3] float32 in the canonical frame (not yet scaled) and the transform that undoes it."""
        motion = self.select(motion)
        if motion.n_frames < 1:
            raise FormatError(motion.source or None, "no frames")
        if not np.isfinite(motion.positions).all():
            raise FormatError(motion.source or None, "positions contain NaN or infinite values (fill gaps first)")
        if not motion.fps or not np.isfinite(motion.fps) or motion.fps <= 0:
            raise FormatError(motion.source or None, f"frame rate {motion.fps} is not positive")
        hips = self._hip_indices(motion)
        rotation = up_rotation(motion.up_axis).T
        if motion.n_frames in (1, self.frames):
            p = resample(motion.positions.astype(np.float64) @ rotation, self.frames)
        else:  # `resample` of the rotated clip, rotating only the frames it reads (the same numbers, row by row)
            lo, w = _resample_rows(motion.n_frames, self.frames, 3)
            p = ((1.0 - w) * (motion.positions[lo].astype(np.float64) @ rotation)
                 + w * (motion.positions[lo + 1].astype(np.float64) @ rotation))
        root = self._root_position(motion, p, hips).copy()
        p -= root
        yaw = facing_yaw(p[0, hips[0]] - p[0, hips[1]])
        if yaw is None:
            raise FormatError(motion.source or None, "the hips coincide in the ground plane at frame 0")
        p = p @ yaw_matrix(yaw).T
        return p.astype(np.float32), ClipTransform(root, yaw, motion.n_frames, float(motion.fps), motion.units,
                                                   motion.up_axis.lower())

    # ------------------------------------------------------------ over a split
    def fit(self, arrays: Sequence[np.ndarray] | np.ndarray) -> NormStats:
        """Statistics of the TRAINING clips (canonical arrays) for `self.method`."""
        stacked = np.stack(list(arrays)) if not isinstance(arrays, np.ndarray) else arrays
        if stacked.size == 0:
            raise ValueError("no training clips to fit the normalization on")
        return _scaling(self.method).fit(stacked, self.frames)

    @staticmethod
    def apply(array: np.ndarray, stats: NormStats) -> np.ndarray:
        return _scaling(stats.method).apply(array, stats)

    @staticmethod
    def invert(array: np.ndarray, stats: NormStats, transform: ClipTransform, frames: int | None = None,
               fps: float | None = None) -> np.ndarray:
        """Normalized [T, J, 3] -> positions in the source's units, up axis, place and heading, at the original
        length and frame rate (or the `frames` / `fps` given; see ClipTransform.timing)."""
        p = _scaling(stats.method).invert(array, stats)
        p = rotated(p, yaw_matrix(transform.yaw))  # row vectors: p R^T undone by p R
        p = p + transform.root_offset
        out_frames, _ = transform.timing(frames, fps)
        p = upsample_smooth(p, out_frames)
        return rotated(p, up_rotation(transform.up_axis)).astype(np.float32)

