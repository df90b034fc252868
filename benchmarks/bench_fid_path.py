"""Where the content FID of decoded outputs comes from (issue #18): `dlord evaluate` run again with the outputs'
root path, one horizontal axis at a time, moved onto the content clip B's own path.

    python benchmarks/bench_fid_path.py CACHE --model M --judges DIR [--pairs 2000] [--sigma 32] [--variants V,..]
        [--json OUT]

Each variant is `stylize`'s decoded output plus the slow part (a Gaussian of `--sigma` generator frames) of what
the generator gets wrong about B's root path, B minus its own reconstruction (both put on the generated clip's
steps first, as the residual transfer does, `models.timewarp`), along the clip's forward axis (x: the canonical
frame faces +x: `forward`), the lateral one (y: `lateral`), or both. Nothing else of B reaches the output.
`lateral-other` is a control: each output takes the lateral path of another pair's B (real drift, not its own).
DIR holds the judges (`classifiers.pt` of an evaluate report folder), so every variant is judged by the same ones;
each variant's report goes to a folder of its own under DIR. Prints every judge's content / style / both, where
all agree, and the content FID of each variant.
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from dlord.formats.body.geometry import root_joint
from dlord.models import stylizer as stylizer_module
from dlord.models.engine import body_parents
from dlord.models.evaluate import protocol
from dlord.models.stylizer import Stylizer, smooth
from dlord.models.timewarp import timing_of, warp

VARIANTS = {"decode": (), "forward": (0,), "lateral": (1,), "both": (0, 1), "lateral-other": (1,)}
DECODE = Stylizer.generate


def on_path_of_content(axes: tuple[int, ...], sigma: float, shuffled: bool = False):
    """`Stylizer.generate` whose decoded output also takes B's root path on `axes` (see the module's text); with
    `shuffled`, each output takes that of another pair's B instead (a control: real drift, but not B's)."""
    def generate(self: Stylizer, codes, chunk: int = 256, sources=None, seconds=None) -> np.ndarray:
        out = DECODE(self, codes, chunk, sources, seconds)
        if sources is None or not axes:
            return out
        clips, own = sources
        root = root_joint(body_parents(self.engine))
        generated, reconstructed = self._decode(codes, chunk), self._decode_distinct(own, chunk)
        frames = timing_of(generated, reconstructed, root, 1.0)
        error = smooth(warp(clips, frames) - smooth(warp(reconstructed, frames), self.sigmas(seconds, len(clips))),
                       sigma)
        shift = np.zeros_like(error[:, :, root:root + 1])
        shift[..., list(axes)] = error[:, :, root:root + 1, list(axes)]
        if shuffled:
            shift = shift[np.random.default_rng(0).permutation(len(shift))]
        return out + shift
    return generate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cache")
    ap.add_argument("--model", required=True)
    ap.add_argument("--judges", type=Path, required=True, help="a folder with evaluate's classifiers.pt")
    ap.add_argument("--pairs", type=int, default=2000)
    ap.add_argument("--sigma", type=float, default=32.0, help="generator frames of the path's slow part")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of: " + ", ".join(VARIANTS))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = {}
    for name in args.variants.split(","):
        axes = VARIANTS[name]
        folder = args.judges / f"variant_{name}"
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy(args.judges / "classifiers.pt", folder / "classifiers.pt")
        stylizer_module.Stylizer.generate = on_path_of_content(axes, args.sigma, name == "lateral-other")
        try:
            report = protocol.evaluate(args.cache, args.model, folder, pairs=args.pairs, seed=args.seed,
                                       transfer="decode", samples=4)
        finally:
            stylizer_module.Stylizer.generate = DECODE
        t = report["transfer"]["dlord"]
        rows[name] = {"judges": t["judges"], "agreed": t["agreed"], "content_fid": t["content_fid"]}
        cells = " | ".join(f"{judge} {s['content_acc']:.3f} / {s['class_acc']:.3f} / {s['joint_acc']:.3f}"
                           for judge, s in [*t["judges"].items(), ("all agree", t["agreed"])])
        print(f"{name:14s} {cells} | content FID {t['content_fid']:.1f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
