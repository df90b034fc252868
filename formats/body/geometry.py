"""Body geometry on joint positions, in one place: bone lengths, bodies made rigid or put on other bone lengths,
leg ratio and the root path that follows it, joint hierarchies, and units / up-axis conversion. numpy only."""
from __future__ import annotations

import warnings
from collections import deque
from typing import Sequence

import numpy as np

from dlord.formats.body.joints import CMU31_PARENTS
from dlord.formats.body.normalize import up_rotation
from dlord.formats.motion import metres_per_unit


def gaussian_kernel(sigma: float, radius: int | None = None) -> np.ndarray:
    """A normalized Gaussian of `sigma` samples, out to `radius` each side (default: 3 sigma, rounded up)."""
    radius = int(np.ceil(3 * sigma)) if radius is None else radius
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    return kernel / kernel.sum()


def smoothed_clips(values: np.ndarray, sigmas, lengths=None) -> np.ndarray:
    """A Gaussian along the first axis of values [T, k], each clip of `lengths` (`clip_bounds`) alone, of its sigma
    in frames (`sigmas`: one, or one per clip), its ends held; a clip of at most two frames, or whose sigma is under
    half a frame, as it is. The clips of one sigma at once: each edge-padded, laid end to end and convolved once per
    column (a batch of 400 pairs' foot locks had called `np.convolve` 9,000 times, 2.6 ms a pair)."""
    first, end = clip_bounds(len(values), lengths)
    sigmas = np.broadcast_to(np.asarray(sigmas, np.float64), first.shape)
    out = values.copy()
    for sigma in np.unique(sigmas[(end - first > 2) & (sigmas > 0.5)]):
        clips = np.flatnonzero((sigmas == sigma) & (end - first > 2))
        kernel = gaussian_kernel(float(sigma))
        r = len(kernel) // 2
        a, b = first[clips], end[clips]
        padded_owner = np.repeat(np.arange(len(clips)), b - a + 2 * r)  # (each clip's frames, r more each side)
        starts = np.cumsum(b - a + 2 * r) - (b - a + 2 * r)
        step = np.arange(len(padded_owner)) - starts[padded_owner] - r
        padded = np.clip(a[padded_owner] + step, a[padded_owner], b[padded_owner] - 1)
        owner = np.repeat(np.arange(len(clips)), b - a)
        frame = np.arange(len(owner)) - (np.cumsum(b - a) - (b - a))[owner]
        rows, at = a[owner] + frame, starts[owner] + frame
        for c in range(values.shape[1]):
            out[rows, c] = np.convolve(values[padded, c], kernel, mode="valid")[at]
    return out


def median(a, axis=None):
    """np.median, value for value (the same partition and mean), without its NaN check, which imports numpy.ma
    (~30 ms of a one-pair `stylize`); NaN anywhere along the axis still gives NaN."""
    a = np.asarray(a)
    if a.dtype.kind != "f" or a.size == 0:
        return np.median(a, axis=axis)
    if axis is None:
        a, axis = a.reshape(-1), 0
    axis = axis % a.ndim
    half = a.shape[axis] // 2
    kth = [half - 1, half] if a.shape[axis] % 2 == 0 else [half]
    out = np.mean(np.take(np.partition(a, kth, axis=axis), kth, axis=axis), axis=axis)
    nan = np.isnan(a).any(axis=axis)
    return out if not nan.any() else np.where(nan, np.nan, out)[()].astype(out.dtype)


def percentile(a, q: float, axis: int = 0):
    """np.percentile(a, q, axis) for a float q (linear, numpy's own steps: partition, lerp), without np.unique's
    import of numpy.ma; NaN anywhere along the axis gives NaN."""
    a = np.moveaxis(np.asarray(a), axis, 0)
    n = a.shape[0]
    if a.dtype.kind != "f" or n == 0:
        return np.percentile(np.moveaxis(a, 0, axis), q, axis=axis)
    virtual = (n - 1) * float(np.true_divide(q, 100))
    lo = n - 1 if virtual >= n - 1 else 0 if virtual < 0 else int(np.floor(virtual))
    hi = lo + 1 if 0 <= virtual < n - 1 else lo
    gamma = virtual - lo  # (any weight where lo == hi)
    part = np.partition(a, sorted({0, n - 1, lo, hi}), axis=0)
    below, above = part[lo], part[hi]
    diff = above - below
    out = np.asarray(np.add(below, diff * gamma))
    np.subtract(above, diff * (1 - gamma), out=out, where=gamma >= 0.5, casting="unsafe", dtype=type(out.dtype))
    nan = np.isnan(a).any(axis=0)
    if nan.any():
        out = np.where(nan, np.nan, out).astype(out.dtype)
    return out[()] if out.ndim == 0 else out


def clip_percentiles(values: np.ndarray, q: float, first: np.ndarray, end: np.ndarray) -> np.ndarray:
    """`percentile(values[a:b], q)` of each clip [a, b) (none empty; `clip_bounds`) of values [T, k]: [clips, k],
    the same numbers: each clip's columns partitioned as `percentile` does, on contiguous runs of frames, the rest
    for all clips at once (a batch's clips had taken 30-60 us each through `percentile`)."""
    n = end - first
    virtual = (n - 1) * float(np.true_divide(q, 100))
    lo = np.where(virtual >= n - 1, n - 1, np.where(virtual < 0, 0, np.floor(virtual))).astype(np.int64)
    hi = np.where((virtual >= 0) & (virtual < n - 1), lo + 1, lo)
    columns = np.ascontiguousarray(values.T)  # [k, T]
    below, above = (np.empty((len(n), len(columns)), values.dtype) for _ in range(2))
    for c, (a, b, low, high) in enumerate(zip(first.tolist(), end.tolist(), lo.tolist(), hi.tolist())):
        part = np.partition(columns[:, a:b], sorted({0, b - a - 1, low, high}), axis=-1)  # (`percentile`'s)
        below[c], above[c] = part[:, low], part[:, high]
    gamma = (virtual - lo)[:, None]
    diff = above - below
    weights = (gamma.astype(values.dtype), (1 - gamma).astype(values.dtype))  # (`percentile`'s Python floats)
    out = np.where(gamma >= 0.5, above - diff * weights[1], below + diff * weights[0])
    nan = np.logical_or.reduceat(np.isnan(values), first, axis=0) if np.isnan(values).any() else None
    return out if nan is None else np.where(nan, np.nan, out)


def nanmedian(a, axis=None):
    """np.nanmedian, through `median` where nothing is NaN (the same values; np.nanmedian imports numpy.ma and
    goes row by row for 600 or more rows). A slice of NaN only is NaN, without numpy's warning (a marker or a
    rig's point missing in every frame: no length, no place), which printed a source line on stderr."""
    a = np.asarray(a)
    if a.dtype.kind == "f" and np.isnan(a).any():
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "All-NaN slice encountered", RuntimeWarning)
            return np.nanmedian(a, axis=axis)
    return median(a, axis=axis)


def _prefix_sums(values: np.ndarray) -> np.ndarray:
    """[T + 1, ...] the sums of values [T, ...] over their first 0, 1, ..., T frames (a window's sum: two reads)."""
    return np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)])


def period(features: np.ndarray) -> tuple[int, float]:
    """(lag, r): the lag in frames at which a motion's per-frame features [T, F] repeat once they have turned away
    from themselves (after the autocorrelation first falls below zero, its first peak within `HARMONIC` of the
    highest: a stride, one kick of a take of kicks, not the take's whole round of kicks that repeats a little
    better), up to two thirds of the motion (two repetitions and a pause), and that correlation (the cosine of the
    mean-removed frames a lag apart, 1 = repeated exactly); (0, 0.0) for a motion that never turns away. By FFT: a
    take of thousands of frames in one pass."""
    x = np.asarray(features, np.float64).reshape(len(features), -1)
    x = x - x.mean(0)
    t = len(x)
    last = 2 * t // 3
    if last < 1:
        return 0, 0.0
    spectrum = np.fft.rfft(x, n=2 * t, axis=0)
    products = np.fft.irfft((spectrum * spectrum.conj()).real.sum(axis=1), n=2 * t)[1:last + 1]
    energy = _prefix_sums((x ** 2).sum(axis=1))
    lags = np.arange(1, last + 1)
    r = products / np.maximum(np.sqrt(energy[t - lags] * (energy[t] - energy[lags])), 1e-300)
    away = np.flatnonzero(r < 0.0)
    if not len(away):
        return 0, 0.0
    after = r[away[0]:]
    peaks = np.flatnonzero((after >= np.maximum(np.roll(after, 1), np.roll(after, -1))) & (after >= after.max()
                                                                                         - HARMONIC))
    best = away[0] + (int(peaks[0]) if len(peaks) else int(np.argmax(after)))
    return int(lags[best]), float(r[best])


HARMONIC = 0.1  # correlation: a lag's peak this close to the highest is the motion's period, not a multiple of it


def occurrences(features: np.ndarray, start: int, length: int, least: float) -> int:
    """How many times the motion's [T, F] window of `length` frames from `start` occurs in it, that one included:
    the peaks, at least half a window apart, of its correlation (Pearson's, over all features, by FFT) with every
    window as long, that reach `least`; a window the motion ends in is compared over the part it holds, half a
    window at least (a take's last kick, which no pause follows); a window that hardly moves (under 1e-6 of the
    first's spread: an actor standing) matches none. A take of kicks with pauses between them holds as many kicks
    as windows match the first, whatever the pauses."""
    x = np.asarray(features, np.float64).reshape(len(features), -1)
    x = x - x.mean(0)
    t = len(x)
    if length < 2 or start < 0 or start + length > t:
        return 0
    template = x[start:start + length]
    n = 1 << int(np.ceil(np.log2(t + length)))
    spectrum = (np.fft.rfft(x, n=n, axis=0) * np.fft.rfft(template, n=n, axis=0).conj()).sum(axis=1)
    starts = np.arange(t - (length + 1) // 2 + 1)
    held = np.minimum(length, t - starts)  # (the frames each window holds)
    products = np.fft.irfft(spectrum, n=n)[starts]
    sums, energy = _prefix_sums(x), _prefix_sums((x ** 2).sum(axis=1))
    own_sums, own_energy = _prefix_sums(template)[held], _prefix_sums((template ** 2).sum(axis=1))[held]
    window_sums = sums[starts + held] - sums[starts]
    covariance = products - (window_sums * own_sums).sum(axis=1) / held
    spread = energy[starts + held] - energy[starts] - (window_sums ** 2).sum(axis=1) / held
    own_spread = own_energy - (own_sums ** 2).sum(axis=1) / held
    moving = spread > 1e-6 * own_spread[0]  # (the first window holds the whole template)
    r = np.where(moving, covariance / np.sqrt(np.maximum(spread, 1e-300) * np.maximum(own_spread, 1e-300)), 0.0)
    peaks: list[int] = []
    for k in np.argsort(-r):
        if r[k] < least:
            break
        if all(abs(int(k) - p) >= length / 2 for p in peaks):
            peaks.append(int(k))
    return len(peaks)


def vector_lengths(vectors: np.ndarray) -> np.ndarray:
    """|v| of vectors [..., 2 or 3], in their precision: np.linalg.norm's sum (the same bits, `dot_products`)."""
    v = np.asarray(vectors)
    return np.sqrt(dot_products(v, v))


def dot_products(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b of vectors [..., 2 or 3] (broadcast): np.sum(a * b, axis=-1), the same bits (its components added
    left to right), without its reduction over so short an axis, which costs ~10x as much on a clip's joints."""
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out += a[..., k] * b[..., k]
    return out


def segment_lengths(positions: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """[..., B] distance between the joints of each pair [B, 2] (a bone: parent, child), from positions [..., J, 3],
    in the positions' own precision."""
    positions = np.asarray(positions)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    return vector_lengths(positions[..., pairs[:, 1], :] - positions[..., pairs[:, 0], :])


def bone_lengths(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """[..., J] distance of each joint to its parent (0 for roots), from positions [..., J, 3], in float64."""
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    pairs = np.stack([np.maximum(parents, 0), np.arange(len(parents))], axis=1)
    return np.where(parents >= 0, segment_lengths(np.asarray(positions, np.float64), pairs), 0.0)


def body_lengths(positions: np.ndarray, parents: np.ndarray, transform=None, lengths=None) -> np.ndarray:
    """The body of a clip [T, J, 3]: the time-median length of each joint's bone to its parent, [J] (0 for roots);
    of clips [..., T, J, 3]: [..., J]; of clips [T, J, 3] laid end to end (`lengths`, `clip_bounds`): [clips, J].
    `transform`: measure transform(a block of frames) [..., n, J, 3] instead, the positions a function of the
    clip's frame by frame (e.g. its joints put back in a source frame), which a long clip then never holds all at
    once."""
    parents = np.asarray(parents)
    child = np.nonzero(parents >= 0)[0]
    positions = np.asarray(positions)
    clips = [slice(None)] if lengths is None else clip_slices(len(positions), lengths)
    out = np.zeros((len(clips),) + positions.shape[:-3] + (positions.shape[-2] if transform is None
                                                            else len(parents),))
    if len(child):  # every bone's lengths [..., T, B] a block of frames at a time (no [..., T, B, 3] difference of
        # a long clip), then their medians over each clip's time, as many bones at once as a block of frames' worth
        # of copy holds (the median copies what it partitions: all bones of a clip of up to FRAME_BLOCK frames)
        pairs = np.stack([parents[child], child], axis=1)
        measured = transform or (lambda block: block)
        bones = None
        for frames in frame_blocks(positions.shape[-3]):
            block = segment_lengths(measured(positions[..., frames, :, :]), pairs)
            if bones is None:
                bones = np.empty(block.shape[:-2] + (positions.shape[-3], len(child)), block.dtype)
            bones[..., frames, :] = block
        for c, rows in enumerate(clips):
            clip = bones[..., rows, :]
            step = max(1, FRAME_BLOCK * len(child) // max(clip[..., 0].size, 1))
            for k in range(0, len(child), step):
                out[c][..., child[k:k + step]] = median(clip[..., k:k + step], axis=-2)
    return out if lengths is not None else out[0]


def median_bone_lengths(clips: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """Time-median length of each bone (pairs [B, 2]) of clips [N, T, J, 3] (or one clip [T, J, 3]) -> [N, B]."""
    x = np.asarray(clips, np.float64)
    return median(segment_lengths(x[None] if x.ndim == 3 else x, bones), axis=1)


def root_joint(parents) -> int:
    """The joint whose channels carry the trajectory: the hierarchy's first root, joint 0 for plain markers."""
    roots = [k for k, p in enumerate(list(parents)) if int(p) < 0]
    return roots[0] if roots else 0


def convert_space(positions: np.ndarray, units: str, up_axis: str, to_units: str, to_up: str,
                  norm: dict | None = None) -> np.ndarray:
    """Positions from (units, up axis) to (to_units, to_up); unknown units are taken as equal."""

    src, dst = metres_per_unit(units, norm), metres_per_unit(to_units, norm)
    if src and dst and units != to_units:
        positions = positions * (src / dst)
    if up_axis != to_up:
        positions = positions @ up_rotation(up_axis).T @ up_rotation(to_up)
    return positions


FRAME_BLOCK = 8192  # frames a long clip's float64 working copies hold at a time (~6 MB each for 31 joints)


def clip_bounds(n_frames: int, lengths=None) -> tuple[np.ndarray, np.ndarray]:
    """(first frame, end) [clips] of clips of `lengths` frames laid end to end along time (None: one clip of
    n_frames): a batch of outputs of different lengths, whose per-frame maths is then a few numpy calls in all."""
    lengths = np.array([n_frames] if lengths is None else lengths, np.int64).reshape(-1)
    end = np.cumsum(lengths)
    if (lengths < 0).any() or (end[-1] if len(end) else 0) != n_frames:
        raise ValueError(f"clips of {lengths.tolist()} frames laid end to end, for {n_frames} frames")
    return end - lengths, end


def clip_slices(n_frames: int, lengths) -> list[slice]:
    """The frames of each of clips of `lengths` frames laid end to end (`clip_bounds`), to take them apart again."""
    return [slice(int(a), int(b)) for a, b in zip(*clip_bounds(n_frames, lengths))]


def frame_blocks(n_frames: int, size: int = FRAME_BLOCK) -> list[slice]:
    """Slices of at most `size` frames covering 0 .. n_frames (one empty slice for no frames): per-frame maths on
    a long clip in float64, one block at a time, without a float64 copy of the whole clip."""
    return [slice(start, start + size) for start in range(0, n_frames, size)] or [slice(0, 0)]


def with_bone_lengths(positions: np.ndarray, parents: np.ndarray, lengths: np.ndarray,
                      in_place: bool = False) -> np.ndarray:
    """Positions [..., T, J, 3] whose bones have `lengths` [J] (or one body per clip: [..., 1, J]; per frame:
    [..., T, J]), keeping every bone's direction per frame and the root's path. in_place: written into `positions`
    (float32 [..., T, J, 3]), for a long clip that must not be held twice."""
    parents = np.asarray(parents)
    lengths = np.asarray(lengths)
    positions = np.asarray(positions)
    order = [j for j in topological_order(parents) if parents[j] >= 0]  # parents placed first (a derived marker
    # tree need not follow joint order)
    if positions.ndim < 3:
        return _with_bone_lengths(positions, parents, lengths, order)
    per_frame = lengths.ndim > 1 and lengths.shape[-2] == positions.shape[-3]
    out = positions if in_place else np.empty(positions.shape, np.float32)
    for frames in frame_blocks(positions.shape[-3]):
        out[..., frames, :, :] = _with_bone_lengths(positions[..., frames, :, :], parents,
                                                    lengths[..., frames, :] if per_frame else lengths, order)
    return out


def _with_bone_lengths(positions: np.ndarray, parents: np.ndarray, lengths: np.ndarray, order) -> np.ndarray:
    """`with_bone_lengths` of a block, on joint-major copies ([J, ..., 3]: each joint's frames one contiguous run,
    which a bone at a time reads and writes whole: 1.7x faster on a batch's outputs than gathering the joints of
    each depth at once)."""
    joints = np.ascontiguousarray(np.moveaxis(positions, -2, 0))
    out = joints.astype(np.float64)  # a copy
    lengths = np.moveaxis(np.broadcast_to(lengths, positions.shape[:-1]), -1, 0)
    for j in order:  # the bone's direction at its length, from its placed parent
        bone = joints[j] - joints[parents[j]]
        norm = vector_lengths(bone)[..., None]
        out[j] = out[parents[j]] + bone / np.maximum(norm, 1e-12) * lengths[j][..., None]
    return np.moveaxis(out, 0, -2).astype(np.float32, order="C")


def leg_ratio(old: np.ndarray, new: np.ndarray, parents: np.ndarray, feet: list[int]) -> float:
    """Leg length of body `new` over body `old` ([J] bone lengths): the two bones above each foot joint with
    two ancestors (`foot_indices`: ankles give thigh + shin, toes shin + foot), summed over both legs; without
    such feet, the median ratio over all bones."""
    parents = np.asarray(parents)
    legs = [(f, parents[f]) for f in feet if parents[f] >= 0 and parents[parents[f]] >= 0]
    if legs:
        return float(sum(new[f] + new[k] for f, k in legs) / max(sum(old[f] + old[k] for f, k in legs), 1e-12))
    bones = (parents >= 0) & (old > 0)
    return float(median(new[bones] / old[bones])) if bones.any() else 1.0


def scale_root_path(positions: np.ndarray, ratio: float, parents: np.ndarray, floor: float,
                    up_axis: str = "z", in_place: bool = False) -> np.ndarray:
    """The whole body moved so that its root travels `ratio` x as far from its first-frame position over the
    ground and stands `ratio` x as high above `floor` (the up coordinate the feet of the motion stood on).
    in_place: written into `positions` (float32 [T, J, 3])."""
    if abs(ratio - 1.0) < 1e-9:
        return positions
    up = "xyz".index(up_axis.lower())
    root = positions[:, root_joint(parents)].astype(np.float64)
    target = root[:1] + (root - root[:1]) * ratio
    target[:, up] = floor + (root[:, up] - floor) * ratio
    shift = target - root
    out = positions if in_place else np.empty(positions.shape, np.float32)
    for frames in frame_blocks(len(positions)):  # float64 a block of frames at a time
        out[frames] = positions[frames] + shift[frames, None]
    return out


_CMU31_WITH_END_SITES = {**CMU31_PARENTS, **{f"{n}_End": n for n in [*CMU31_PARENTS, "Hips"]}}  # (`body_hierarchy`)


def body_hierarchy(joint_names: Sequence[str], parents: np.ndarray | None, bones: np.ndarray) -> np.ndarray:
    """Parent index per joint (-1 root): the file's hierarchy when it has one, else the CMU 31-joint table when
    every name is in it (a name `J_End`, a BVH End Site that a position file writes as a point, hangs from J),
    else the bone tree (cache `bones`) hung from the first joint."""
    names = list(joint_names)
    parents = np.asarray(parents if parents is not None else [], np.int64)
    if len(parents) == len(names) and (parents >= 0).any():
        return parents
    if set(names) - {"Hips"} <= _CMU31_WITH_END_SITES.keys() and "Hips" in names:
        return np.array([names.index(_CMU31_WITH_END_SITES[n]) if _CMU31_WITH_END_SITES.get(n) in names else -1
                         for n in names], np.int64)
    neighbours = {j: [] for j in range(len(names))}
    for a, b in np.asarray(bones, np.int64).reshape(-1, 2):
        neighbours[int(a)].append(int(b))
        neighbours[int(b)].append(int(a))
    out = np.full(len(names), -1, np.int64)
    seen, queue = {0}, deque([0])
    while queue:
        j = queue.popleft()
        for k in neighbours[j]:
            if k not in seen:
                seen.add(k)
                out[k] = j
                queue.append(k)
    return out


def topological_order(hierarchy: np.ndarray) -> list[int]:
    """Joint indices with every parent before its children."""
    children = {j: [] for j in range(len(hierarchy))}
    roots = []
    for j, p in enumerate(hierarchy):
        (roots if p < 0 else children[int(p)]).append(j)
    order, queue = [], deque(roots)
    while queue:
        j = queue.popleft()
        order.append(j)
        queue.extend(children[j])
    return order
