"""The one record that flows formats -> cache -> models -> formats."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

# Metres per unit for the unit names readers may report. "xia": the CMU/Xia BVH unit, measured against the same
# motion written in mm (see formats/datasets/layouts.py, XIA_METRES_PER_UNIT).
UNIT_TO_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "xia": 0.06894}


def metres_per_unit(units: str, norm: dict | None = None) -> float | None:
    """Metres per unit of `units` (m, cm, mm, in, xia); for other names the cache's / model's own measure
    (`norm["metres_per_unit"]`, e.g. a layout's); None when unknown."""
    if norm and norm.get("metres_per_unit") and units not in UNIT_TO_METRES:
        return float(norm["metres_per_unit"])
    return UNIT_TO_METRES.get(units)


@dataclass
class BvhSkeleton:
    """A BVH hierarchy, kept so that a motion can be written back on the same skeleton.

    Joints are in file order (a parent always precedes its children). `channels[j]` lists the
    channel names of joint j exactly as in the file (e.g. ["Xposition", "Yposition", "Zposition",
    "Zrotation", "Xrotation", "Yrotation"]); `rotation_orders[j]` is the order of its rotation
    channels ("ZXY"), the intrinsic order in which the rotations are composed.
    `end_sites[j]` is the End Site offset of joint j, or None.
    """

    names: list[str]
    parents: np.ndarray  # int [J], -1 for the root
    offsets: np.ndarray  # float64 [J, 3]
    channels: list[list[str]]
    end_sites: list[np.ndarray | None]

    @property
    def rotation_orders(self) -> list[str]:
        return ["".join(c[0] for c in ch if c.endswith("rotation")) or "ZYX" for ch in self.channels]

    @property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def end_site_name(self, joint: int) -> str:
        """The name a joint's End Site takes as a point of its own, "<joint>_End": `read_bvh(end_sites=True)`, the
        points of a CSV / C3D / TRC output, the floors of the inverse kinematics (`IKClip.floors`)."""
        return f"{self.names[joint]}_End"


@dataclass
class Motion:
    """Joint or marker positions over time plus what is known about where they came from.

    positions: float32 [T, J, 3], NaN where a marker is missing.
    parents:   int [J], -1 for roots; empty array for unconnected markers.
    units:     "m", "cm", "mm", "in" or another name a reader documents ("unknown" when not known).
    up_axis:   "x", "y" or "z".
    For BVH sources, `skeleton` holds the hierarchy and `rotations` [T, J, 3] the local Euler
    angles in degrees (in each joint's rotation channel order), `translations` [T, J, 3] the local
    translations (the offset, or the position channels where a joint has them).
    """

    positions: np.ndarray
    joint_names: list[str]
    parents: np.ndarray
    fps: float
    units: str = "unknown"
    up_axis: str = "y"
    source: str = ""
    skeleton: BvhSkeleton | None = None
    rotations: np.ndarray | None = None
    translations: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        with np.errstate(over="ignore"):  # (a value beyond float32's range is inf, which `formats.read` refuses)
            self.positions = np.asarray(self.positions, dtype=np.float32)
        self.parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        self.joint_names = list(self.joint_names)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise ValueError(f"positions must be [T, J, 3], got {self.positions.shape}")
        if self.positions.shape[1] != len(self.joint_names):
            raise ValueError(
                f"{len(self.joint_names)} joint names for {self.positions.shape[1]} joints"
            )
        if len(self.parents) not in (0, len(self.joint_names)):
            raise ValueError(f"{len(self.parents)} parents for {len(self.joint_names)} joints")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_joints(self) -> int:
        return self.positions.shape[1]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps if self.n_frames > 1 else 0.0

    @property
    def bones(self) -> np.ndarray:
        """[B, 2] (parent, child) index pairs from `parents`."""
        child = np.nonzero(self.parents >= 0)[0]
        return np.stack([self.parents[child], child], axis=1) if len(child) else np.zeros((0, 2), np.int64)

    def metres_per_unit(self) -> float | None:
        return metres_per_unit(self.units)

    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)

    def subset(self, names: list[str]) -> "Motion":
        """Keep only `names` (in that order); parents are re-linked to the nearest kept ancestor."""
        missing = [n for n in names if n not in self.joint_names]
        if missing:
            raise KeyError(f"joints not in motion: {', '.join(missing)}")
        return self.joints_at([self.joint_names.index(n) for n in names])

    def joints_at(self, index: list[int]) -> "Motion":
        """Keep only the joints at `index` (in that order: by index, so that joints of one name stay apart);
        parents are re-linked to the nearest kept ancestor. The BVH skeleton and channels are left out."""
        keep = {old: new for new, old in enumerate(index)}
        parents = []
        for old in index:
            p = int(self.parents[old]) if len(self.parents) else -1
            while p >= 0 and p not in keep:
                p = int(self.parents[p])
            parents.append(keep.get(p, -1))
        return replace(
            self,
            positions=self.positions[:, index],
            joint_names=[self.joint_names[i] for i in index],
            parents=np.array(parents if len(self.parents) else [], dtype=np.int64),
            skeleton=None,
            rotations=None,
            translations=None,
        )


def recorded_tree(values, n_joints: int) -> np.ndarray | None:
    """The joint tree a point file (C3D POINT:DLORD_PARENTS, a TRC's Parents cell) records for the rig it was
    written from, as parents int [J] (-1 for roots), when `values` is one: n_joints integers in -1..J-1, every
    joint reaching a root, some joint with a parent; else None (the file's points are then unconnected markers)."""
    try:
        parents = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    if len(parents) != n_joints or not n_joints or not np.all(np.isfinite(parents)) or np.any(parents % 1):
        return None
    parents = parents.astype(np.int64)
    if np.any((parents < -1) | (parents >= n_joints)) or not (parents >= 0).any() or in_a_cycle(parents) is not None:
        return None
    return parents


def in_a_cycle(parents: np.ndarray) -> int | None:
    """A joint that is its own ancestor (parents each in -1..J-1), or None for a tree (a forest)."""
    parents = np.asarray(parents, np.int64)
    up = parents.copy()
    for _ in range(len(parents)):  # after J steps up every chain must have reached a root, or be on a cycle
        if not (up >= 0).any():
            return None
        up = np.where(up >= 0, parents[np.maximum(up, 0)], -1)
    return int(up[np.flatnonzero(up >= 0)[0]])


# Unit names other tools' C3D and TRC readers know (C3D POINT:UNITS, the TRC Units cell). Positions in another unit
# dlord measures (a dataset's own, "xia") are written in LAB_UNIT by those writers (`in_lab_units`).
LAB_UNITS = ("mm", "cm", "m", "in")
LAB_UNIT = "mm"


def in_lab_units(motion: Motion) -> Motion:
    """`motion` with its positions in a unit other tools' C3D / TRC readers know: as it is when its units are one
    (LAB_UNITS) or are not known to dlord either ("unknown"), else converted into LAB_UNIT by `metres_per_unit`
    (reading the file back gives the same positions in metres)."""
    mpu = metres_per_unit(motion.units)
    if motion.units in LAB_UNITS or mpu is None:
        return motion
    return replace(motion, positions=motion.positions * np.float32(mpu / UNIT_TO_METRES[LAB_UNIT]),
                   units=LAB_UNIT, skeleton=None, rotations=None, translations=None)


# An output's frame rate, as `stylize --fps` takes it and the stylizer checks a computed one (a BVH's Frame Time is
# 0.0001 s to an hour). Here, not in models/, so the command line reads it without importing the models (torch).
MIN_FPS, MAX_FPS = 0.001, 10000

MIN_FRAMES_TO_LABEL = 3  # one or two frames hold a pose (a T-pose), not a motion: no style or action to see
MIN_SECONDS_TO_LABEL = 0.25  # ... nor does less of a motion than a quarter of a second, half a walk's step (a
# 5-frame cut of a 120-fps Xia walk, 0.03 s, was restyled as a 12-s walk without a word)


def too_short_to_label(motion: Motion, guess: str = "its class and content labels are a guess") -> str | None:
    """Why style / action labels of `motion` would be a guess (a 1-2 frame clip, e.g. a T-pose, or a clip of less
    than `MIN_SECONDS_TO_LABEL`), else None; `guess` says what is guessed (stylize: the style a style clip gives,
    the action a content clip gives)."""
    short = too_short(motion)
    return f"{motion.source or 'clip'}: {short}: {guess}" if short else None


def too_short(motion: Motion) -> str | None:
    """What makes `motion` too short to hold a style or an action (`too_short_to_label`), else None: also why
    preprocess keeps no such file as a training clip (a studio's T-pose calibration take, labelled as its folder)."""
    if motion.n_frames < MIN_FRAMES_TO_LABEL:
        frames = f"{motion.n_frames} frame{'s' if motion.n_frames != 1 else ''}"
        return f"only {frames} (a pose such as a T-pose, not a motion)"
    if motion.duration < MIN_SECONDS_TO_LABEL:
        return f"only {motion.duration:.2f} s of motion ({motion.n_frames} frames), less than a step"
    return None
