"""Retargeting onto a person the model never saw, measured on written files against the exact ground truth.

    python benchmarks/bench_retarget.py MODEL [--data ../shared/data/synthetic_rris] [--subject S04] [--pairs 40]

MODEL: a model trained with `--test-subjects SUBJECT` (that body left out). Each pair: style = one of SUBJECT's
clips, content = a clip of another task by another body; the ground truth is SUBJECT's own replay of the content
clip (`SUBJECT/<task>_<trial>.c3d`: the synthetic bodies are classical retargeting of one performance, so that
method is exact here by construction). Every row is written to C3D through the same code as `dlord stylize`
(the library's Stylizer) and read back. Printed per row, all from this run: bone-length error against the ground
truth's body, stride error (root travel over the clip, pairs that travel at least 0.25 x standing height), MPJPE
against the ground truth frame for frame (both clips' frame-0 root moved to the origin in the ground plane; an
output of another length is resampled to the truth's), and the output / truth duration.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.geometry import body_lengths
from dlord.models.engine import Engine
from dlord.models.output import body_parents
from dlord.models.retarget import root_travel, standing_height
from dlord.models.stylizer import Stylizer

ROOT = Path(__file__).resolve().parents[1]
# name -> (Stylizer settings, --au); None = a baseline without the model
ROWS = {
    "copy the content clip": None,
    "classical retargeting (B's motion on A's bones)": None,
    "stylize (defaults)": ({}, "auto"),
    "--transfer decode (defaults otherwise)": ({"transfer": "decode"}, "auto"),
    "--transfer decode --duration predicted --skeleton generated --au sample (the old defaults)":
        ({"transfer": "decode", "duration": "predicted", "skeleton": "generated"}, "sample"),
}


def pairs_of(data: Path, subject: str, count: int, seed: int) -> list[tuple[Path, Path, Path]]:
    """(style clip of `subject`, content clip of another body and another task, ground truth) triples."""
    rng = np.random.default_rng(seed)
    mine = sorted((data / subject).glob("*.c3d"))
    others = sorted(p for p in data.glob("S*/*.c3d") if p.parent.name != subject)
    triples = []
    while len(triples) < count:
        style, content = mine[rng.integers(len(mine))], others[rng.integers(len(others))]
        if style.stem.split("_")[0] != content.stem.split("_")[0]:
            triples.append((style, content, data / subject / content.name))
    return triples


def resampled(x: np.ndarray, frames: int) -> np.ndarray:
    if len(x) == frames:
        return x
    t = np.linspace(0, len(x) - 1, frames)
    i = np.minimum(np.floor(t).astype(int), len(x) - 2)
    w = (t - i)[:, None, None]
    return (1 - w) * x[i] + w * x[i + 1]


def scores(out: np.ndarray, truth: np.ndarray, parents: np.ndarray) -> dict:
    out, truth = np.asarray(out, np.float64), np.asarray(truth, np.float64)
    frames = len(out)
    out = resampled(out, len(truth))
    bone_out, bone_truth = body_lengths(out, parents), body_lengths(truth, parents)
    keep = bone_truth > 0.01 * bone_truth.mean()
    aligned = [x - np.array([x[0, 0, 0], x[0, 0, 1], 0.0]) for x in (out, truth)]
    travel_out, travel_truth = root_travel(out), root_travel(truth)
    return {"bone": float(np.mean(np.abs(bone_out[keep] / bone_truth[keep] - 1))),
            "stride": float(abs(travel_out[0] / travel_truth[0] - 1)),
            "moving": bool(travel_truth[0] >= 0.25 * standing_height(truth)[0]),
            "mpjpe": float(np.linalg.norm(aligned[0] - aligned[1], axis=-1).mean()),
            "duration": frames / len(truth)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "synthetic_rris"))
    parser.add_argument("--subject", default="S04")
    parser.add_argument("--pairs", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    engine = Engine.load(args.model)
    parents = body_parents(engine)
    triples = pairs_of(Path(args.data), args.subject, args.pairs, args.seed)
    plain = Stylizer(engine)
    results: dict[str, list[dict]] = {name: [] for name in ROWS}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (style_path, content_path, truth_path) in enumerate(triples):
            a, b = engine.prepare(formats.read(style_path)), engine.prepare(formats.read(content_path))
            truth = formats.read(truth_path).positions
            results["copy the content clip"].append(scores(b.motion.positions, truth, parents))
            classical = plain.shape(b.motion.positions, body_lengths(a.motion.positions, parents),
                                    b.motion.up_axis)
            results["classical retargeting (B's motion on A's bones)"].append(scores(classical, truth, parents))
            for name, row in ROWS.items():
                if row is None:
                    continue
                settings, au = row
                stylizer = Stylizer(engine, **settings)
                mode = ("content" if engine.class_is_identity else "sample") if au == "auto" else au
                out = stylizer.stylize([([a], None, b)], au=mode, seed=k)[0][0]
                path = Path(tmp) / f"{k}.c3d"
                stylizer.write(out, str(path))
                results[name].append(scores(formats.read(path).positions, truth, parents))
    print(f"{len(triples)} pairs, style body {args.subject} (left out of training), ground truth = its replay of "
          f"the content clip; model {args.model}")
    print(f"| row | bone-length error | stride error ({sum(r['moving'] for r in results['copy the content clip'])} "
          f"moving pairs) | MPJPE vs truth ({engine.bundle.units}) | duration out/truth |")
    print("|---|---|---|---|---|")
    for name, rows in results.items():
        moving = [r["stride"] for r in rows if r["moving"]]
        print(f"| {name} | {100 * np.mean([r['bone'] for r in rows]):.2f} % | "
              f"{100 * np.mean(moving) if moving else float('nan'):.1f} % | "
              f"{np.mean([r['mpjpe'] for r in rows]):.1f} | {np.mean([r['duration'] for r in rows]):.3f} |")


if __name__ == "__main__":
    main()
