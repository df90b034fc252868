"""Pictures of style transfer beside the real target take: three Bandai-Namco test pairs (content take 003, style
clip of another action from take 004), each as content | decoded (stylize's default for a style) | residual | the
real take 003 of the target cell, as key-frame sheets stacked into one PNG.

    python benchmarks/fig_style_pairs.py [--data DIR] [--model M] [-o docs/style_pairs.png]

DIR: a folder with the Bandai-Namco dataset-2 BVH files of takes 003 and 004 (default: ../shared's copy).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data"
# (content action, content style, style clip's action, target style): the pairs differ in both labels
PAIRS = [("walk", "normal", "run", "elderly"), ("run", "active", "walk", "exhausted"),
         ("raise-up-both-hands", "normal", "walk-turn-left", "feminine")]


def dlord(*args) -> None:
    subprocess.run([sys.executable, "-m", "dlord.cli.main", *map(str, args)], check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--model", default=None)
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "style_pairs.png")
    args = parser.parse_args()
    import matplotlib.image as mpimg

    model = ["--model", args.model] if args.model else []
    sheets = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k, (action, own_style, style_action, target) in enumerate(PAIRS):
            content = args.data / f"dataset-2_{action}_{own_style}_003.bvh"
            style = args.data / f"dataset-2_{style_action}_{target}_004.bvh"
            real = args.data / f"dataset-2_{action}_{target}_003.bvh"
            outputs = []
            for transfer in ("decode", "residual"):
                out = tmp / f"{k}_{transfer}.bvh"
                dlord("stylize", "--style", style, "--content", content, "-o", out, "--transfer", transfer,
                      "--seed", 0, *model)
                outputs.append(out)
            sheet = tmp / f"{k}.png"
            labels = (f"content: {action} {own_style} 003 | decode, the default ({target}) | residual ({target}) | "
                      f"real take: {action} {target} 003")
            dlord("render", content, *outputs, real, "-o", sheet, "--labels", labels, "--keyframes", 6, "-q")
            sheets.append(mpimg.imread(sheet))
    width = max(s.shape[1] for s in sheets)
    padded = [np.pad(s, ((0, 0), (0, width - s.shape[1]), (0, 0)), constant_values=1.0) for s in sheets]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    mpimg.imsave(args.output, np.concatenate(padded, axis=0))
    print(f"wrote {args.output}: {len(PAIRS)} pairs, content | decode | residual | real target take")


if __name__ == "__main__":
    main()
