"""Feet of outputs on each rig against the rig's own content clip: the foot's pitch and the ankle's and toe's
heights on planted frames, what stood outputs on tiptoe off Bandai-Namco's rig (docs/RESULTS.md (r)).

    python benchmarks/bench_feet.py [--model M] [--style elderly] [--json OUT] [--keep DIR] [CONTENT ...]

Each content clip (default: the external BVH rigs and two Xia clips) is stylized by `dlord stylize --style STYLE`
(the plain command, --skeleton auto = the content's rig), and the written file and the content are read again onto
the canonical body. Per foot, the planted frames are those whose ankle is within the clip's lowest fifth of ankle
heights; reported: the ankle -> toe angle below the horizontal (degrees; median over planted frames and over all
frames), the planted ankle's and toe's heights (cm) above the content clip's floor (where the output is written),
each the mean of both feet. Run it
with PYTHONPATH at another tree's `dlord` to measure that code (the measure reads positions only, which this change
leaves as they were).
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.cli.main import cli as dlord
from dlord.formats.body.humanoid import CANONICAL_NAMES, canonical_body
from dlord.formats.motion import metres_per_unit

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CONTENT = [DATA / "external_bvh" / name for name in (
    "bvhpython_test_freebvh.bvh", "lafan1_gmr_walk1_subject1_cut8.bvh", "pybvh_test1.bvh",
    "fairmotion_pfnn_hierarchy.bvh")] + [DATA / "xia_subset" / name for name in ("neutral_01_000.bvh",
                                                                             "sexy_01_000.bvh")]
PLANTED = 20  # percentile of a foot's ankle heights below which it stands on the floor


def feet(path: Path, floor_of: Path | None = None) -> dict:
    """Planted-foot pitch (degrees) and heights (cm) of a file, and its median pitch over all frames; heights above
    the floor of `floor_of` (an output: its content clip's, the floor it is written on), else its own (its lowest
    ankle or toe)."""
    body, frame = canonical_body(formats.read(path))
    p, cm = body.positions.astype(np.float64), 100 * frame.leg_length * (metres_per_unit(frame.units) or 1.0)
    if floor_of is not None:  # (the canonical frame's offset: the floor in the file's units, Z-up)
        p[..., 2] += (frame.offset[2] - canonical_body(formats.read(floor_of))[1].offset[2]) / frame.leg_length
    rows = []
    for side in ("left", "right"):
        ankle, toe = p[:, CANONICAL_NAMES.index(f"{side}_ankle")], p[:, CANONICAL_NAMES.index(f"{side}_toe")]
        bone = toe - ankle
        pitch = np.degrees(np.arctan2(-bone[:, 2], np.hypot(bone[:, 0], bone[:, 1])))
        planted = ankle[:, 2] <= np.percentile(ankle[:, 2], PLANTED)
        rows.append([np.median(pitch[planted]), np.median(pitch), cm * np.median(ankle[planted, 2]),
                     cm * np.median(toe[planted, 2])])
    planted_pitch, pitch, ankle_cm, toe_cm = np.mean(rows, axis=0)
    return {"planted_pitch_deg": round(planted_pitch, 1), "pitch_deg": round(pitch, 1),
            "planted_ankle_cm": round(ankle_cm, 1), "planted_toe_cm": round(toe_cm, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("content", nargs="*", type=Path, default=CONTENT)
    parser.add_argument("--model", help="model bundle (default: the built-in model)")
    parser.add_argument("--style", default="elderly")
    parser.add_argument("--json", type=Path, help="write the table here")
    parser.add_argument("--keep", type=Path, help="keep the outputs in this folder")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench_feet_"))
    folder.mkdir(parents=True, exist_ok=True)
    table = {}
    for content in args.content:
        out = folder / f"{content.stem}_as_{args.style}.bvh"
        dlord(["stylize", "--style", args.style, "--content", str(content), "-o", str(out), "--force",
               *(["--model", args.model] if args.model else [])], standalone_mode=False)
        table[content.name] = {"content": feet(content), "output": feet(out, floor_of=content)}
        row = table[content.name]
        print(f"{content.name:40s} " + "  ".join(
            f"{k}: pitch {v['planted_pitch_deg']:5.1f} deg planted ({v['pitch_deg']:5.1f} all), ankle "
            f"{v['planted_ankle_cm']:5.1f} cm, toe {v['planted_toe_cm']:5.1f} cm" for k, v in row.items()),
              flush=True)
    if args.json:
        args.json.write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
