"""Long takes, restyled in pieces: does the output keep the take's length, steps and route?

    python benchmarks/bench_long_takes.py [--model M] [--styles normal,elderly,proud,sexy] [--json OUT]

Each content is a Bandai-2 test take of walk (normal, take 003, never trained on; 9.3 s) laid end to end eight
times, each lap turned about the vertical by a fixed angle more than the one before (0: a straight 75-s walk; 20: a
140-degree arc). Each is restyled by name into each style, as `dlord stylize` writes it (NPZ, read back). Per
output, against its content: length, steps (swaps of which ankle leads along the path), the root's path length and
how far it ends from its start, and the heading change from its first 3 s to its last 3 s. Restyled in its own
style (normal) a take should keep its length, steps and heading change; in other styles its route at their tempo.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.humanoid import map_joints
from dlord.formats.motion import Motion, metres_per_unit
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
WALK = DATA / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data" / "dataset-2_walk_normal_003.bvh"
LAPS, TURNS = 8, (0, 20)  # laps of the walk; degrees each lap turns more than the one before
EDGE = 3.0  # seconds at each end whose direction of travel the heading change compares


def laps(walk: Motion, turn: float) -> Motion:
    """`walk` laid end to end LAPS times, lap k turned by k * `turn` degrees about the vertical, each starting where
    the one before ended."""
    up = "xyz".index(walk.up_axis)
    a, b = [k for k in range(3) if k != up]
    root = walk.joint_names.index("Hips")
    out = []
    for k in range(LAPS):
        angle = np.deg2rad(turn * k)
        lap = walk.positions.astype(np.float64).copy()
        lap[..., [a, b]] -= lap[0, root, [a, b]]
        x, y = lap[..., a].copy(), lap[..., b].copy()
        lap[..., a], lap[..., b] = np.cos(angle) * x - np.sin(angle) * y, np.sin(angle) * x + np.cos(angle) * y
        if out:
            lap[..., [a, b]] += out[-1][-1, root, [a, b]]
        out.append(lap)
    return Motion(np.concatenate(out).astype(np.float32), list(walk.joint_names), np.asarray(walk.parents), walk.fps,
                  walk.units, walk.up_axis, f"{LAPS} laps turning {turn:g} degrees")


def measure(motion: Motion, engine: Engine) -> dict:
    """Length (s), steps, root path and end-to-start distance (m), heading change (degrees) of a clip."""
    joints = map_joints(motion).indices
    up = "xyz".index(motion.up_axis)
    floor = [k for k in range(3) if k != up]
    scale = metres_per_unit(motion.units, engine.bundle.norm) or 1.0
    root = motion.positions[:, joints["pelvis"]][:, floor].astype(np.float64) * scale
    feet = motion.positions[:, [joints["left_ankle"], joints["right_ankle"]]][..., floor].astype(np.float64) * scale
    ahead = np.gradient(root, axis=0)
    width = max(1, int(round(motion.fps)))
    ahead = np.stack([np.convolve(ahead[:, k], np.ones(width) / width, mode="same") for k in range(2)], axis=1)
    ahead /= np.maximum(np.linalg.norm(ahead, axis=1, keepdims=True), 1e-12)
    apart = np.sum((feet[:, 0] - feet[:, 1]) * ahead, axis=1)
    leg = np.median(np.linalg.norm(motion.positions[:, joints["left_hip"]] - motion.positions[:, joints["left_ankle"]],
                                   axis=1)) * scale
    side = np.sign(apart[np.abs(apart) > 0.1 * leg])
    edge = min(int(EDGE * motion.fps), len(root) // 2)
    first, last = root[edge] - root[0], root[-1] - root[-1 - edge]
    turn = np.degrees(np.arctan2(last[1], last[0]) - np.arctan2(first[1], first[0]))
    return {"seconds": float(motion.duration), "steps": int(np.sum(side[1:] != side[:-1])),
            "path_m": float(np.linalg.norm(np.diff(root, axis=0), axis=1).sum()),
            "net_m": float(np.linalg.norm(root[-1] - root[0])), "turn_deg": float((turn + 180) % 360 - 180)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--styles", default="normal,elderly,proud,sexy")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    engine = Engine.load(args.model)
    stylizer = Stylizer(engine)
    walk = formats.read(WALK)
    contents = {f"walk x{LAPS}, {turn} deg a lap": laps(walk, turn) for turn in TURNS}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, take in contents.items():
            formats.write(take, Path(tmp) / "take.npz")
            content = formats.read(Path(tmp) / "take.npz")
            own = measure(content, engine)
            print(f"{name}: {own['seconds']:.1f} s, {own['steps']} steps, path {own['path_m']:.1f} m, "
                  f"net {own['net_m']:.1f} m, turn {own['turn_deg']:.0f} deg")
            clip = engine.prepare(content)
            for style in args.styles.split(","):
                (out,), = stylizer.stylize([([style], None, clip)])
                info, _ = stylizer.write(out, str(Path(tmp) / "out.npz"))
                got = measure(formats.read(Path(tmp) / "out.npz"), engine)
                rows.append({"content": name, "style": style, **got, "content_measures": own})
                print(f"  {style:10s} length x{got['seconds'] / own['seconds']:.2f}, steps x{got['steps'] / own['steps']:.2f}, "
                      f"path x{got['path_m'] / own['path_m']:.2f}, net {got['net_m']:.1f} m, "
                      f"turn {got['turn_deg']:.0f} deg ({got['turn_deg'] - own['turn_deg']:+.0f})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
