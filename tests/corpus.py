"""The bad-input and fault corpus of issue #14, generated from the bundled fixtures (nothing large is committed).

    python -m tests.corpus DIR      # writes every file of the corpus into DIR and lists them

`make_corpus(folder)` returns {name: path}. Damaged caches are made from a good cache by `damage_cache`.
"""
from __future__ import annotations

import shutil
import struct
import sys
from pathlib import Path

import numpy as np

FIXTURES = Path(__file__).resolve().parent / "fixtures"
XIA = [FIXTURES / "bvh" / "angry_18_000.bvh", FIXTURES / "bvh" / "neutral_18_000.bvh"]


def _bvh_parts() -> tuple[str, list[str]]:
    head, motion = XIA[0].read_text().split("MOTION", 1)
    return head, [line for line in motion.splitlines()[3:] if line.strip()]


def _with_header(frames: str, frame_time: str, rows: list[str]) -> str:
    head, _ = _bvh_parts()
    return f"{head}MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n" + "\n".join(rows) + "\n"


def deep_chain(depth: int) -> str:
    """A valid BVH whose joints form one chain `depth` deep (one frame)."""
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation "
             "Xrotation Yrotation"]
    for j in range(1, depth):
        lines += [f"JOINT j{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    values = " ".join(["0"] * (6 + 3 * (depth - 1)))
    return "\n".join(lines) + f"\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n{values}\n"


def scale_c3d(path: Path, scale: float) -> Path:
    """A small C3D whose POINT:SCALE parameter is `scale` (e.g. inf)."""
    from dlord import formats
    from dlord.formats.motion import Motion

    motion = Motion(positions=np.arange(30, dtype=np.float32).reshape(5, 2, 3), joint_names=["a", "b"],
                    parents=np.zeros(0, np.int64), fps=100.0, units="mm", up_axis="z", source="corpus")
    formats.write(motion, path)
    raw = bytearray(path.read_bytes())
    at = raw.find(b"SCALE") + len("SCALE") + 4  # name, then offset to next (2), type (1), dimensions (1)
    raw[at:at + 4] = struct.pack("<f", scale)
    path.write_bytes(bytes(raw))
    return path


def joint_position_files(folder: Path) -> dict[str, Path]:
    """A clip of joint positions (NPZ) whose head is missing in every frame, one of no frames (an archive a writer
    could not make), one missing everywhere, and a lab's C3D of its header and parameters only (its data cut off)."""
    from dlord import formats

    clip = formats.read(XIA[0])
    headless = clip.positions.copy()
    headless[:, clip.joint_names.index("Head")] = np.nan
    formats.write(clip.subset(clip.joint_names), folder / "no_head.npz")  # (written, then its positions replaced)
    out = {}
    for name, positions in (("no_head.npz", headless), ("no_frames.npz", clip.positions[:0]),
                            ("all_missing.npz", np.full_like(clip.positions, np.nan))):
        arrays = dict(np.load(folder / "no_head.npz"))
        arrays["positions"] = positions
        np.savez(folder / name, **arrays)
        out[name] = folder / name
    raw = (FIXTURES / "markers" / "pc_real.c3d").read_bytes()  # (a lab's C3D, Intel words)
    data_start = struct.unpack("<H", raw[16:18])[0]
    (folder / "no_frames.c3d").write_bytes(raw[:512 * (data_start - 1)])
    out["no_frames.c3d"] = folder / "no_frames.c3d"
    return out


def make_corpus(folder: Path) -> dict[str, Path]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}

    def put(name: str, data: str | bytes) -> Path:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        files[name] = path
        return path

    for i, source in enumerate(XIA):  # a Xia-layout folder for preprocess, and two clips of one stem
        put(f"src/{source.name}", source.read_bytes())
        put(f"{'ab'[i]}/x.bvh", source.read_bytes())
    _, rows = _bvh_parts()
    put("huge_header.bvh", _with_header("100000000", "0.008333", rows[:3]))
    put("tiny_frame_time.bvh", _with_header(str(len(rows)), "1e-300", rows))
    glitched = [row.split() for row in rows]
    glitched[1][0] = "1e30"  # one root channel of one frame
    put("huge_value.bvh", _with_header(str(len(rows)), "0.008333", [" ".join(row) for row in glitched]))
    put("cr_only.bvh", XIA[0].read_text().replace("\n", "\r"))
    put("deep.bvh", deep_chain(10_000))
    put("duplicate_names.bvh", _with_header(str(len(rows)), "0.008333", rows).replace("JOINT LeftUpLeg",
                                                                                       "JOINT LHipJoint", 1))
    put("random.dlord", np.random.default_rng(0).bytes(4096))
    files["scale_inf.c3d"] = scale_c3d(folder / "scale_inf.c3d", float("inf"))
    files["scale_nan.c3d"] = scale_c3d(folder / "scale_nan.c3d", float("nan"))
    put("file_not_folder", "a file where a folder is expected\n")
    put("duplicate_leg.bvh", XIA[0].read_text().replace("JOINT RightUpLeg", "JOINT LeftUpLeg"))
    files.update(joint_position_files(folder))
    return files


# name -> what is changed in a good cache, and how (h5py path, new value)
DAMAGES = {
    "label_out_of_range": ("labels/class", lambda v: np.full_like(v, 99)),
    "label_negative": ("labels/content", lambda v: np.full_like(v, -1)),
    "cyclic_parents": ("skeleton/parents", lambda v: np.roll(np.arange(len(v)), 1)),
    "joint_count_mismatch": ("skeleton/joint_names", lambda v: v[:-1]),
}


def damage_cache(good: Path, damaged: Path, damage: str) -> Path:
    import h5py

    shutil.copy(good, damaged)
    key, change = DAMAGES[damage]
    with h5py.File(damaged, "a") as f:
        value = change(f[key][()])
        del f[key]
        f[key] = value
    return damaged


if __name__ == "__main__":
    for name, path in make_corpus(Path(sys.argv[1])).items():
        print(f"{name}\t{path.stat().st_size} bytes")
