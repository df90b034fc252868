"""What every drawing of motion shares (the stick-figure renderer and the browser viewer): inputs as Z-up clips in
metres where the units are known, sampled on one time axis, and the camera direction that shows them best."""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from dlord.formats.body.geometry import bone_lengths
from dlord.formats.body.humanoid import CANONICAL_NAMES, map_joints
from dlord.formats.body.joints import HIP_CANDIDATES, bare_name, body_side
from dlord.formats.body.normalize import up_rotation
from dlord.formats.body.skeleton import longest_chain
from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion


@dataclass
class DrawingClip:
    """One input, ready to draw: Z-up positions sampled on the output time axis."""

    positions: np.ndarray  # float64 [F, J, 3]
    bones: np.ndarray  # [B, 2]
    sides: list[str]  # per joint
    label: str
    trail: int | None
    source_positions: np.ndarray  # float64 [T, J, 3], Z up, the clip's own frames (for key frames)
    fps: float
    metres_per_unit: float = 1.0  # the scale applied (1 where units are unknown and nothing else is in metres)


# For a clip of unknown units beside clips in metres: an adult's height, and its longest bone chain (toe to
# finger tip; 1.97 m for the 1.77 m Bandai-Namco actor).
ASSUMED_HEIGHT_M = 1.75


ASSUMED_CHAIN_M = 1.95


def _unit_scales(motions: Sequence[Motion]) -> list[float]:
    """Metres per unit for each input. Unknown units stay as they are unless other inputs are in metres: then the
    clip is scaled to an adult body (by its longest bone chain, or by its height when it has no bones)."""
    known = [m.metres_per_unit() for m in motions]
    if all(k is None for k in known):
        return [1.0] * len(motions)
    scales = []
    for motion, k in zip(motions, known):
        if k is not None:
            scales.append(k)
            continue
        first = motion.positions[0].astype(np.float64)
        if len(motion.bones):
            lengths = np.nanmedian(bone_lengths(motion.positions, motion.parents), axis=0)
            size, assumed = longest_chain(motion.parents, np.nan_to_num(lengths)), ASSUMED_CHAIN_M
        else:
            size = float(np.ptp((first @ up_rotation(motion.up_axis).T)[:, 2][np.isfinite(first).all(axis=1)]))
            assumed = ASSUMED_HEIGHT_M
        scales.append(assumed / size if size > 0 else 1.0)
    return scales


def _z_up(motion: Motion, scale: float) -> np.ndarray:
    return motion.positions.astype(np.float64) @ up_rotation(motion.up_axis).T * scale


def _sample(positions: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Linear interpolation at `times` (seconds); after the clip's end its last frame is held."""
    frame = np.clip(times * fps, 0.0, positions.shape[0] - 1)
    lo = np.minimum(np.floor(frame).astype(np.int64), max(positions.shape[0] - 2, 0))
    hi = np.minimum(lo + 1, positions.shape[0] - 1)
    w = (frame - lo)[:, None, None]
    return (1.0 - w) * positions[lo] + w * positions[hi]


def _check(motion: Motion, trail: str | None) -> int | None:
    where = motion.source or None
    if motion.n_frames < 1:
        raise FormatError(where, "no frames to render")
    if not np.isfinite(motion.positions).any():
        raise FormatError(where, "no finite positions to render")
    if not motion.fps or not np.isfinite(motion.fps) or motion.fps <= 0:
        raise FormatError(where, f"frame rate {motion.fps} is not positive")
    return None if trail is None else trail_joint(motion, trail)


def trail_joint(motion: Motion, trail: str) -> int:
    """The joint `trail` names in `motion`: one of its own joints (with or without a 'Subject:' prefix), or a
    canonical joint (`left_ankle`, any case) where its rig maps onto the canonical humanoid body, so that one
    `--trail` works on clips of different rigs side by side (a lab marker file: the marker of that joint's rule
    nearest its centre)."""
    for names in (motion.joint_names, [bare_name(n) for n in motion.joint_names]):
        if trail in names:
            return names.index(trail)
    try:
        mapping = map_joints(motion)
    except FormatError:
        mapping = None
    if mapping is None or mapping.markers is None:
        accepted = dict(mapping.indices) if mapping else {}
    else:
        accepted = {c: rule.markers for c, rule in mapping.markers.rules.items() if rule.markers}
    canonical = trail.strip().lower()
    if canonical in accepted:
        at = accepted[canonical]
        return at if mapping.markers is None else _nearest_marker(motion, mapping.markers, at,
                                                                  CANONICAL_NAMES.index(canonical))
    shown = ", ".join(motion.joint_names[:12]) + (f" and {motion.n_joints - 12} more" if motion.n_joints > 12 else "")
    also = (f" or a canonical joint ({', '.join(c for c in CANONICAL_NAMES if c in accepted)})" if mapping else
            "; canonical joint names need a rig that maps onto the humanoid body, and this one does not")
    raise FormatError(motion.source or None, f"no joint '{trail}' for --trail: give one of its joints ({shown})"
                                             f"{also}")


def _nearest_marker(motion: Motion, rules, markers: tuple[int, ...], joint: int) -> int:
    """Of the markers a lab joint-centre rule reads, the one nearest that joint's centre (time median)."""
    centre = rules.centres(motion.positions)[:, joint]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker never seen: all-NaN
        gaps = np.nanmedian(np.linalg.norm(motion.positions[:, list(markers)] - centre[:, None], axis=-1), axis=0)
    return int(markers[int(np.argmin(np.where(np.isfinite(gaps), gaps, np.inf)))])


def default_labels(motions: Sequence[Motion]) -> list[str]:
    """Each input's file name, with its folder where two inputs share a name (a content clip and its output in
    another folder were both captioned 'walk.bvh')."""
    paths = [Path(m.source) if m.source else None for m in motions]
    names = [p.name if p is not None else f"input {i + 1}" for i, p in enumerate(paths)]
    return [str(Path(p.parent.name) / p.name) if p is not None and names.count(p.name) > 1 else name
            for p, name in zip(paths, names)]


def drawing_clips(motions: Sequence[Motion], labels: Sequence[str] | None, fps: float,
                  trail: str | None) -> tuple[list[DrawingClip], np.ndarray]:
    """The inputs checked, Z up, scaled to metres where known, sampled on one time axis at `fps` (the viewer too)."""
    trails = [_check(motion, trail) for motion in motions]
    duration = max(m.duration for m in motions)
    times = np.arange(int(round(duration * fps)) + 1) / fps
    clips = []
    names = labels or default_labels(motions)
    for i, (motion, scale) in enumerate(zip(motions, _unit_scales(motions))):
        source = _z_up(motion, scale)
        label = names[i]
        clips.append(DrawingClip(_sample(source, motion.fps, times), motion.bones, [body_side(n) for n in motion.joint_names],
                           label, trails[i], source, float(motion.fps), scale))
    return clips, times


# ------------------------------------------------------------------------------------------------- camera
def _facing_angle(clip: DrawingClip, names_of: Sequence[str]) -> float | None:
    """Heading (radians about z) the subject faces at frame 0, from its hips; None without known hip names."""
    bare = [bare_name(n).lower() for n in names_of]
    for left, right in HIP_CANDIDATES:
        if left.lower() in bare and right.lower() in bare:
            first = clip.source_positions[0]
            across = first[bare.index(right.lower())] - first[bare.index(left.lower())]
            facing = np.cross([0.0, 0.0, 1.0], across)  # z x (left -> right) points forward
            if np.all(np.isfinite(facing)) and np.hypot(facing[0], facing[1]) > 0:
                return float(np.arctan2(facing[1], facing[0]))
    return None


def horizontal_centre(positions: np.ndarray) -> np.ndarray:
    """[..., 2] mean ground-plane position of the finite joints of each frame (NaN for a frame with none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "mean of empty slice" for a frame where all are missing
        return np.nanmean(positions[..., :2], axis=-2)


def camera_azimuth(clips: list[DrawingClip], motions: Sequence[Motion]) -> float:
    """Where the one shared camera stands (radians about z, seen from the scene centre).

    A clip that travels is seen from the side, moving left to right, turned 25 deg toward its front (the paper's
    gait figure); a clip in place is seen from 30 deg off its front. Falls back to a fixed 3/4 view.
    """
    travels = []
    for clip in clips:
        path = horizontal_centre(clip.source_positions)
        path = path[np.isfinite(path).all(axis=1)]
        height = np.nanmax(clip.source_positions[..., 2]) - np.nanmin(clip.source_positions[..., 2])
        travels.append((float(np.linalg.norm(path[-1] - path[0])) / max(height, 1e-9), path[-1] - path[0]))
    ratio, step = max(travels, key=lambda t: t[0])
    if ratio > 0.5:
        return float(np.arctan2(step[1], step[0]) - np.pi / 2 + np.deg2rad(25.0))
    for clip, motion in zip(clips, motions):
        facing = _facing_angle(clip, motion.joint_names)
        if facing is not None:
            return facing + np.deg2rad(30.0)
    return np.deg2rad(-60.0)


def grid_step(width: float) -> float:
    """A round spacing (1, 2 or 5 x 10^k) giving about six lines across `width`."""
    raw = max(width, 1e-9) / 6.0
    power = 10.0 ** np.floor(np.log10(raw))
    return float(min((s * power for s in (1.0, 2.0, 5.0, 10.0)), key=lambda s: abs(np.log(s / raw))))
